#!/usr/bin/env python3
"""Developer entry point (stdlib only).

    python3 tools/dev.py test [PYTEST ARGS...]   # set up .venv + node tools, run pytest
    python3 tools/dev.py demo [ARGS...]          # set up .venv, run the demo
    python3 tools/dev.py setup                   # only set up

Setup is idempotent: .venv is (re)installed only when pyproject.toml changed
(stamp file .venv/.dipcal-stamp); tools/node is `npm ci`-ed only when its
package-lock.json changed.  Without node/npm the ulab tests are skipped.
`test` runs pytest on one worker per core (pytest-xdist, at most TEST_WORKERS) unless
the arguments choose (-n N, -p no:xdist).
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


APT_STAMP = VENV / ".dipcal-apt-update"   # when `apt-get update` was last tried
APT_UPDATE_EVERY_S = 6 * 3600             # offline: at most one update attempt per 6 hours
APT_OPTS = ("-o", "Acquire::http::Timeout=15", "-o", "Acquire::Retries=0", "-o", "DPkg::Lock::Timeout=120")
APT_TIMEOUT_S = {"update": 180, "install": 900}


def _apt(*args):
    """One apt-get run, non-interactive, bounded in time; True when it succeeded."""
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    try:
        r = run(["apt-get", *APT_OPTS, *args], stdout=subprocess.DEVNULL, env=env,
                timeout=APT_TIMEOUT_S[args[0]])
    except subprocess.TimeoutExpired:
        say("apt-get %s took over %d s; stopped it" % (args[0], APT_TIMEOUT_S[args[0]]))
        return False
    except OSError as e:
        say("apt-get %s could not run: %s" % (args[0], e))
        return False
    return r.returncode == 0


def _apt_update_due():
    import time
    try:
        return time.time() - APT_STAMP.stat().st_mtime > APT_UPDATE_EVERY_S
    except OSError:
        return True


def setup_apt():
    """Install missing APT_PREREQS with apt when root, one prerequisite at a time; return
    what is still missing.  ``apt-get update`` runs only when an install fails and it was not
    tried in the last APT_UPDATE_EVERY_S (stamp APT_STAMP), so an offline machine does not
    wait for it on every run."""
    need = [x for x in APT_PREREQS if not os.path.exists(x[0])]
    if need and os.name == "posix" and os.geteuid() == 0 and shutil.which("apt-get"):
        updated = False
        for path, pkgs, why in need:
            if _apt("install", "-y", "-q", "--no-install-recommends", *pkgs.split()) and os.path.exists(path):
                continue
            if not updated and _apt_update_due():
                updated = True
                ok = _apt("update", "-q")
                try:
                    APT_STAMP.parent.mkdir(parents=True, exist_ok=True)
                    APT_STAMP.write_text("ok\n" if ok else "failed\n")
                except OSError:
                    pass
                if ok:
                    _apt("install", "-y", "-q", "--no-install-recommends", *pkgs.split())
    return ["%s (apt-get install %s) for %s" % (p, pkg, why) for p, pkg, why in APT_PREREQS if not os.path.exists(p)]


TEST_WORKERS = 4   # pytest-xdist workers at most (one per core below that)


def _workers(args):
    """["-n", N] for pytest, or [] when the arguments already choose (-n, --numprocesses, no:xdist)."""
    for a in args:
        if a.startswith("-n") or a.startswith("--numprocesses") or a.endswith("no:xdist"):
            return []
    return ["-n", str(max(1, min(TEST_WORKERS, os.cpu_count() or 1)))]


def cmd_test(args):
    setup_venv()
    setup_node()
    missing = setup_apt()
    say("running pytest")
    r = run([VPY, "-m", "pytest", "-q", *_workers(args), *args], cwd=ROOT)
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
