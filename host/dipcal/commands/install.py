"""``dipcal install``: put the shared model and the device package on the board.

MicroPython (``--port``, default auto): files go to the board's ``lib`` folder through
mpremote's transport (as ``mpremote mip install`` would from ``package.json``), then an
import on the board proves them.  CircuitPython (``--circuitpy PATH``): files are copied
into ``PATH/lib``.  No driver package is needed: the device package reads the LSM9DS1
itself (``dipcal_device.lsm9ds1reg``); a micropython-lib or Adafruit driver found on the
board is reported, as it can be used instead (``dipcal record --driver``).

``--mpy`` compiles first, with an mpy-cross whose output the board reads: for MicroPython
the board's ``sys.implementation._mpy`` is compared with ``mpy-cross --version``; for
CircuitPython (whose .mpy files start with ``C``, MicroPython's with ``M``) the version in
``boot_out.txt`` gives the format, and a probe compile shows what the compiler writes.
"""

import argparse
import os
import re
import shutil

from dipcal.errors import DipcalError

OWN_READER = "dipcal's own LSM9DS1 reader (dipcal_device.lsm9ds1reg)"
DRIVERS = {
    # board kind -> (import name, files that provide it in lib/, how to name it to record)
    "micropython": ("lsm9ds1", ("lsm9ds1.py", "lsm9ds1.mpy"), "--driver lsm9ds1"),
    "circuitpython": ("adafruit_lsm9ds1", ("adafruit_lsm9ds1.py", "adafruit_lsm9ds1.mpy"),
                      "driver=\"adafruit_lsm9ds1\""),
}
# CircuitPython major version -> the .mpy format it reads (header bytes).  CircuitPython
# changed the first byte to "C" in 7.0 (its bytecode flags differ from MicroPython's) and
# moved to version 6 in 9.0; 10.x reads the 9.x files.
CIRCUITPY_MPY = {7: b"C\x05", 8: b"C\x05", 9: b"C\x06", 10: b"C\x06"}
# What the registries offer, checked with `pip index versions` / `pip download` (see
# docs/driver.md): MicroPython's compilers only; all write "M" headers.
REGISTRY_NOTE = ("no package registry has CircuitPython's mpy-cross (PyPI's mpy-cross and "
                 "mpy-cross-multi both compile for MicroPython only)")


def add_arguments(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--port", default="auto", help="serial port of a MicroPython board (default: auto)")
    where.add_argument("--circuitpy", metavar="PATH", help="the CIRCUITPY drive of a CircuitPython board")
    p.add_argument("--mpy", action="store_true",
                   help="compile to .mpy bytecode with mpy-cross first (less heap on the board: "
                        "no compiling at import), after checking the board reads what it writes")
    p.add_argument("--mpy-cross", metavar="EXE",
                   help="the mpy-cross to use with --mpy (default: mpy-cross on PATH; for "
                        "CircuitPython it must be CircuitPython's own)")


def board_files():
    """(path under lib/, local file) for every board-side module of this installation."""
    import dipcal_device
    import dipcal_model
    out = []
    for mod in (dipcal_model, dipcal_device):
        base = os.path.dirname(os.path.abspath(mod.__file__))
        pkg = mod.__name__
        for name in sorted(os.listdir(base)):
            if name.endswith(".py"):
                out.append((pkg + "/" + name, os.path.join(base, name)))
    if not out:
        raise DipcalError("this dipcal installation has no board files; reinstall dipcal")
    return out


def check_circuitpy(path):
    if not os.path.isdir(path):
        raise DipcalError("%s is not a folder; give the mounted CIRCUITPY drive, e.g. "
                          "/media/$USER/CIRCUITPY or /Volumes/CIRCUITPY" % path)
    if not (os.path.exists(os.path.join(path, "boot_out.txt"))
            or os.path.exists(os.path.join(path, "code.py")) or os.path.isdir(os.path.join(path, "lib"))):
        raise DipcalError("%s does not look like a CIRCUITPY drive (no boot_out.txt, code.py or lib/)" % path)


def circuitpython_version(path):
    """(major, minor, micro) from the drive's boot_out.txt, which CircuitPython writes at boot."""
    f = os.path.join(path, "boot_out.txt")
    try:
        with open(f, encoding="utf-8", errors="replace") as fh:
            first = fh.readline()
    except OSError:
        raise DipcalError("--mpy: %s has no boot_out.txt, so the CircuitPython version (and the .mpy "
                          "format it reads) is unknown; reset the board once, or leave out --mpy" % path)
    m = re.search(r"CircuitPython (\d+)\.(\d+)\.(\d+)", first)
    if not m:
        raise DipcalError("--mpy: %s line 1 does not name a CircuitPython version (%r); reset the "
                          "board once, or leave out --mpy" % (f, first.strip()[:80]))
    return tuple(int(x) for x in m.groups())


def mpy_header(exe):
    """The first two bytes of what ``exe`` writes (b"M\\x06": MicroPython v6, b"C\\x06": CircuitPython)."""
    import subprocess
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "probe.py")
        out = os.path.join(d, "probe.mpy")
        with open(src, "w") as fh:
            fh.write("x = 1\n")
        try:
            r = subprocess.run([exe, "-o", out, src], capture_output=True, text=True, timeout=60)
        except OSError as e:
            raise DipcalError("cannot run %s (%s)" % (exe, e.strerror or e))
        if r.returncode != 0 or not os.path.exists(out):
            raise DipcalError("%s could not compile a one-line file: %s" % (exe, (r.stderr or r.stdout).strip()))
        with open(out, "rb") as fh:
            return fh.read(2)


def _describe(header):
    kind = {b"M": "MicroPython", b"C": "CircuitPython"}.get(header[:1], "unknown")
    return "%s .mpy v%d" % (kind, header[1]) if len(header) == 2 else "no .mpy"


def circuitpy_compiler(path, exe=None):
    """The mpy-cross whose output this CIRCUITPY drive's CircuitPython reads, or a DipcalError
    saying why there is none."""
    return circuitpython_compiler(circuitpython_version(path), exe)


def circuitpython_compiler(ver, exe=None):
    """The mpy-cross whose output CircuitPython ``ver`` (major, minor, micro) reads."""
    want = CIRCUITPY_MPY.get(ver[0])
    vs = "%d.%d.%d" % ver
    if want is None:
        raise DipcalError("--mpy: dipcal does not know which .mpy format CircuitPython %s reads "
                          "(it knows %s); leave out --mpy" % (vs, ", ".join("%d.x" % k for k in sorted(CIRCUITPY_MPY))))
    if exe is None:
        exe = _mpy_cross(required=False)
        if exe is None:
            raise DipcalError("--mpy: CircuitPython %s reads %s files and no mpy-cross is installed; %s: "
                              "give CircuitPython %d.x's own mpy-cross with --mpy-cross EXE, or leave out --mpy"
                              % (vs, _describe(want), REGISTRY_NOTE, ver[0]))
    have = mpy_header(exe)
    if have != want:
        raise DipcalError("--mpy: CircuitPython %s reads %s files, but %s writes %s, which CircuitPython "
                          "refuses (\"incompatible .mpy file\"); %s: give CircuitPython %d.x's own "
                          "mpy-cross with --mpy-cross EXE, or leave out --mpy (the .py files work as well)"
                          % (vs, _describe(want), exe, _describe(have), REGISTRY_NOTE, ver[0]))
    return exe


def install_circuitpy(path, say=print, mpy=False, mpy_cross=None):
    check_circuitpy(path)
    lib = os.path.join(path, "lib")
    if mpy:
        import tempfile
        exe = circuitpy_compiler(path, mpy_cross)
        with tempfile.TemporaryDirectory() as d:
            payload = compile_mpy(board_files(), exe, d)
    else:
        payload = []
        for rel, src in board_files():
            with open(src, "rb") as fh:
                payload.append((rel, fh.read()))
    n = 0
    for rel, data in payload:
        dst = os.path.join(lib, *rel.split("/"))
        tmp = dst + ".tmp"
        # the other form of the module must go: a stale .py shadows a new .mpy
        other = dst[:-4] + ".py" if mpy else dst[:-3] + ".mpy"
        try:
            os.makedirs(os.path.dirname(dst), exist_ok=True)
            with open(tmp, "wb") as fh:
                fh.write(data)
            os.replace(tmp, dst)
            if os.path.exists(other):
                os.remove(other)
        except OSError as e:
            try:
                os.remove(tmp)
            except OSError:
                pass
            raise DipcalError("cannot write %s (%s); is the drive full, or read-only because "
                              "boot.py remounted it for the board?" % (dst, e.strerror or e))
        n += 1
    say("installed %d %s files into %s" % (n, ".mpy" if mpy else ".py", lib))
    say("sensor: %s, no driver to install" % OWN_READER)
    name, files, how = DRIVERS["circuitpython"]
    if any(os.path.exists(os.path.join(lib, f)) for f in files):
        say("driver %s is also present (use it with make_sensor(%s))" % (name, how))
    return True


def board_lib(b):
    """The board's lib folder: the first sys.path entry ending in /lib, as mpremote mip does."""
    paths = b.eval("__import__('sys').path", what="reading sys.path")
    for p in paths:
        if isinstance(p, str) and p.endswith("/lib") and not p.startswith("/rom"):
            return p
    return "lib"


def _mpy_cross(required=True):
    import sys
    exe = shutil.which("mpy-cross", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    if exe is None and required:
        raise DipcalError("--mpy needs mpy-cross: pip install mpy-cross (the version matching the "
                          "board's MicroPython)")
    return exe


def mpy_cross_version(exe):
    """The .mpy major version this mpy-cross writes ('... emitting mpy v6.3' -> 6)."""
    import re
    import subprocess
    out = subprocess.run([exe, "--version"], capture_output=True, text=True, timeout=60).stdout
    m = re.search(r"mpy v(\d+)", out)
    if not m:
        raise DipcalError("cannot tell which .mpy version %s writes (%r)" % (exe, out.strip()))
    return int(m.group(1))


def compile_mpy(files, exe, dest):
    """(path under lib/ with .mpy, compiled bytes) for each (path, source) in files."""
    import subprocess
    out = []
    for rel, src in files:
        target = os.path.join(dest, rel.replace("/", "_")[:-3] + ".mpy")
        # -s: the board's own path as the source name (tracebacks name lib/..., and the
        # board's heap does not hold the host's folder in every module's name)
        r = subprocess.run([exe, "-O3", "-s", "lib/" + rel, "-o", target, src], capture_output=True,
                           text=True, timeout=120)
        if r.returncode != 0:
            raise DipcalError("mpy-cross failed on %s: %s" % (src, (r.stderr or r.stdout).strip()))
        with open(target, "rb") as fh:
            out.append((rel[:-3] + ".mpy", fh.read()))
    return out


def install_board(b, say=print, mpy=False, mpy_cross=None):
    lib = board_lib(b)
    kind = "circuitpython" if b.eval("__import__('sys').implementation.name",
                                     what="asking the firmware") == "circuitpython" else "micropython"
    payload = []
    for rel, src in board_files():
        with open(src, "rb") as fh:
            payload.append((rel, fh.read()))
    if mpy and kind == "circuitpython":
        import tempfile
        ver = b.eval("tuple(__import__('sys').implementation.version)[:3]",
                     what="asking the CircuitPython version")
        exe = circuitpython_compiler(tuple(ver), mpy_cross)
        with tempfile.TemporaryDirectory() as d:
            payload = compile_mpy(board_files(), exe, d)
    elif mpy:
        import tempfile
        exe = mpy_cross or _mpy_cross()
        header = mpy_header(exe)
        if header[:1] != b"M":
            raise DipcalError("%s writes %s files, not MicroPython's; give MicroPython's mpy-cross, "
                              "or leave out --mpy" % (exe, _describe(header)))
        board_mpy = b.eval("getattr(__import__('sys').implementation, '_mpy', 0) & 0xff",
                           what="asking the firmware's .mpy version")
        have = mpy_cross_version(exe)
        if board_mpy != have:
            raise DipcalError("the board reads .mpy v%s but this mpy-cross writes v%d: install the "
                              "mpy-cross of the board's MicroPython version, or leave out --mpy"
                              % (board_mpy or " (none)", have))
        with tempfile.TemporaryDirectory() as d:
            payload = compile_mpy(board_files(), exe, d)
    made = set()
    for rel, data in payload:
        folder = lib + "/" + rel.rsplit("/", 1)[0]
        if folder not in made:
            b.mkdirs(folder)
            made.add(folder)
        b.write_file(lib + "/" + rel, data, what="installing %s" % rel)
    # The other form of each module must go: a stale .py would shadow a new .mpy (and
    # an old .mpy is dead weight beside a new .py).
    stale = [lib + "/" + (rel[:-4] + ".py" if mpy else rel[:-3] + ".mpy") for rel, _ in payload]
    b.exec("import os\nfor p in %r:\n try:\n  os.remove(p)\n except OSError:\n  pass\n" % stale,
           what="removing the other form of the modules")
    say("installed %d %s files into %s on %s" % (len(payload), ".mpy" if mpy else ".py", lib, b.port))
    version = b.eval("__import__('dipcal_device').__version__", what="importing dipcal_device")
    b.exec("import dipcal_device.apply, dipcal_device.lsm9ds1reg, dipcal_model.calfile",
           what="importing the device package")
    say("dipcal_device %s imports on the board" % version)
    say("sensor: %s, no driver to install" % OWN_READER)
    name, _, how = DRIVERS[kind]
    have = b.exec("try:\n import %s\n print(1)\nexcept ImportError:\n print(0)\n" % name,
                  what="looking for a driver").strip() == "1"
    if have:
        say("driver %s is also present (dipcal record %s uses it instead)" % (name, how))
    if kind == "micropython":
        # the Nano 33 BLE Sense Rev2's chips are read through these (frozen in its firmware)
        rev2 = b.exec("try:\n import bmi270, bmm150\n print(1)\nexcept Exception:\n print(0)\n",
                      what="looking for the Rev2 drivers").strip() == "1"
        if rev2:
            say("drivers bmi270, bmm150 are present: a Rev2 board (BMI270 + BMM150) is read through them")
    return True


def run(args: argparse.Namespace) -> None:
    if args.mpy_cross and not args.mpy:
        raise DipcalError("--mpy-cross is used with --mpy; add --mpy or leave it out")
    if args.circuitpy:
        install_circuitpy(args.circuitpy, mpy=args.mpy, mpy_cross=args.mpy_cross)
        return 0
    from dipcal.board import Board
    with Board(args.port) as b:
        install_board(b, mpy=args.mpy, mpy_cross=args.mpy_cross)
    return 0
