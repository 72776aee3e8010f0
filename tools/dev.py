#!/usr/bin/env python3
"""Developer entry point (stdlib only).

    python3 tools/dev.py test [PYTEST ARGS...]   # set up .venv + node tools, run pytest
    python3 tools/dev.py demo [ARGS...]          # set up .venv, run the demo
    python3 tools/dev.py setup                   # only set up

Setup is idempotent: .venv is (re)installed only when pyproject.toml changed
(stamp file .venv/.dipcal-stamp); tools/node is `npm ci`-ed only when its
package-lock.json changed.  Without node/npm the ulab tests are skipped.
"""

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
VPY = BIN / ("python.exe" if os.name == "nt" else "python")
STAMP = VENV / ".dipcal-stamp"
NODE_DIR = ROOT / "tools" / "node"
NPM_PKG = "@micropython/micropython-webassembly-pyscript"
WASM = NODE_DIR / "node_modules" / NPM_PKG / "micropython-ulab.wasm"
NODE_STAMP = NODE_DIR / "node_modules" / ".dipcal-stamp"


def say(msg):
    print("[dev] " + msg, flush=True)


def run(cmd, **kw):
    say("$ " + " ".join(str(c) for c in cmd))
    return subprocess.run([str(c) for c in cmd], **kw)


def check(cmd, **kw):
    r = run(cmd, **kw)
    if r.returncode != 0:
        say("command failed (exit %d)" % r.returncode)
        sys.exit(r.returncode or 1)
    return r


def _hash(*paths):
    h = hashlib.sha256()
    for p in paths:
        h.update(str(p.name).encode())
        h.update(p.read_bytes() if p.exists() else b"<missing>")
    return h.hexdigest()


def setup_venv():
    want = _hash(ROOT / "pyproject.toml") + " py" + sys.version.split()[0]
    if VPY.exists() and STAMP.exists() and STAMP.read_text().strip() == want:
        say(".venv up to date (pyproject.toml unchanged)")
        return
    if not VPY.exists():
        say("creating .venv")
        check([sys.executable, "-m", "venv", VENV])
    say("installing -e .[test] into .venv (pyproject.toml changed or new venv)")
    check([VPY, "-m", "pip", "install", "-q", "--disable-pip-version-check",
           "-e", ".[test]"], cwd=ROOT)
    STAMP.write_text(want + "\n")
    say(".venv ready")


def setup_node():
    node, npm = shutil.which("node"), shutil.which("npm")
    if not (node and npm):
        say("NOTE: node/npm not found on PATH -> the ulab (MicroPython wasm) tests "
            "will be reported as SKIPPED")
        return
    lock = NODE_DIR / "package-lock.json"
    want = _hash(NODE_DIR / "package.json", lock)
    if WASM.exists() and NODE_STAMP.exists() and NODE_STAMP.read_text().strip() == want:
        say("tools/node up to date")
        return
    cmd = [npm, "ci"] if lock.exists() else [npm, "install", "--save-exact"]
    say("installing %s into tools/node" % NPM_PKG)
    r = run(cmd + ["--no-audit", "--no-fund", "--loglevel=error"], cwd=NODE_DIR)
    if r.returncode != 0 or not WASM.exists():
        say("NOTE: npm install failed -> ulab tests will be reported as SKIPPED")
        return
    NODE_STAMP.write_text(_hash(NODE_DIR / "package.json", lock) + "\n")


# Debian packages some tests need: the live page's browser (driven by playwright) and the
# Arduino toolchain the example sketch is built with.
APT_PREREQS = (("/usr/bin/chromium", "chromium", "the live page's browser test"),
               ("/usr/share/arduino/Arduino.mk", "arduino-mk arduino-core-avr", "the Arduino sketch build"))


def setup_apt():
    """Install missing APT_PREREQS with apt when root; return what is still missing."""
    need = [x for x in APT_PREREQS if not os.path.exists(x[0])]
    if need and os.name == "posix" and os.geteuid() == 0 and shutil.which("apt-get"):
        run(["apt-get", "update", "-q"], stdout=subprocess.DEVNULL)
        run(["apt-get", "install", "-y", "-q", "--no-install-recommends"]
            + " ".join(x[1] for x in need).split(), stdout=subprocess.DEVNULL)
    return ["%s (apt-get install %s) for %s" % (p, pkg, why) for p, pkg, why in APT_PREREQS if not os.path.exists(p)]


def cmd_test(args):
    setup_venv()
    setup_node()
    missing = setup_apt()
    say("running pytest")
    r = run([VPY, "-m", "pytest", "-q", *args], cwd=ROOT)
    for m in missing:
        say("PREREQUISITE NOT MET: %s is missing; those tests were skipped" % m)
    sys.exit(r.returncode)


def _has_demo():
    exe = BIN / "dipcal"
    if not exe.exists():
        return False
    try:
        r = subprocess.run([str(exe), "demo", "--help"], cwd=ROOT, timeout=60,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def cmd_demo(args):
    setup_venv()
    if _has_demo():
        say("running dipcal demo")
        r = run([BIN / "dipcal", "demo", *args], cwd=ROOT)
    else:
        bench = ROOT / "tools" / "bench_apply.py"
        say("`dipcal demo` not available; falling back to tools/bench_apply.py")
        if not bench.exists():
            say("ERROR: %s does not exist either" % bench.relative_to(ROOT))
            sys.exit(1)
        r = run([VPY, bench, *args], cwd=ROOT)
    sys.exit(r.returncode)


def main(argv):
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(__doc__.strip())
        return 0 if argv else 2
    cmd, rest = argv[0], argv[1:]
    if cmd == "test":
        cmd_test(rest)
    elif cmd == "demo":
        cmd_demo(rest)
    elif cmd == "setup":
        setup_venv()
        setup_node()
    else:
        print("unknown command %r\n\n%s" % (cmd, __doc__.strip()), file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
