"""Minimal portable test runner for MicroPython (unix + wasm) and CPython.

Usage:
    micropython tools/mp_runner.py [--root REPO] [--cwd DIR] [-k SUBSTR] [--mem]
                                   DIR_OR_FILE...

Imports every test_*.py module found (directories are scanned, not
recursively), runs each callable ``test_*`` attribute in sorted name order and
prints ``FAIL name: Type: msg`` (with traceback) / ``SKIP name: reason``.
The last line is exactly ``N passed, N failed`` (plus ``, N skipped``).
Exit code 1 if anything failed (including import errors and "no tests").

Portable tests skip themselves by raising ``_mptest.SkipTest`` (any exception
whose class is named ``SkipTest`` counts as a skip), and fail through
``_mptest.check`` (an ``assert`` statement is gone from mpy-cross -O1+ bytecode).
"""

import sys
import os

try:
    import gc
except ImportError:  # pragma: no cover
    gc = None

IS_MICROPYTHON = sys.implementation.name == "micropython"


# --- tiny os.path replacement (MicroPython has no os.path) -----------------

SENSOR_SIM = "host/dipcal/simboard/sensor"

def _isdir(p):
    try:
        return (os.stat(p)[0] & 0o170000) == 0o040000
    except OSError:
        return False


def _exists(p):
    try:
        os.stat(p)
        return True
    except OSError:
        return False


def _normpath(p):
    absolute = p.startswith("/")
    out = []
    for part in p.split("/"):
        if part in ("", "."):
            continue
        if part == "..":
            if out and out[-1] != "..":
                out.pop()
            elif not absolute:
                out.append("..")
            continue
        out.append(part)
    s = "/".join(out)
    if absolute:
        return "/" + s
    return s or "."


def _abspath(p):
    if not p.startswith("/"):
        cwd = os.getcwd()
        p = (cwd.rstrip("/") or "") + "/" + p
    return _normpath(p)


def _dirname(p):
    p = p.rstrip("/")
    i = p.rfind("/")
    if i < 0:
        return "."
    if i == 0:
        return "/"
    return p[:i]


def _basename(p):
    p = p.rstrip("/")
    return p[p.rfind("/") + 1:]


def _join(*parts):
    s = parts[0]
    for q in parts[1:]:
        if q.startswith("/"):
            s = q
        else:
            s = s.rstrip("/") + "/" + q
    return s


def _listdir(p):
    return sorted(os.listdir(p))


def _print_exc(e):
    if hasattr(sys, "print_exception"):
        sys.print_exception(e)
    else:
        import traceback

        traceback.print_exception(type(e), e, e.__traceback__, file=sys.stdout)


def _is_skip(e):
    t = type(e)
    # walk the class hierarchy (MicroPython has no __mro__)
    stack = [t]
    while stack:
        c = stack.pop()
        if getattr(c, "__name__", "") == "SkipTest":
            return True
        stack.extend(getattr(c, "__bases__", ()))
    return False


def _collect(paths):
    files = []
    for p in paths:
        if _isdir(p):
            for name in _listdir(p):
                # .mpy: the same tests precompiled by mpy-cross, as deployed on small boards
                if name.startswith("test_") and (name.endswith(".py") or name.endswith(".mpy")):
                    files.append(_join(p, name))
        elif _exists(p):
            files.append(p)
        else:
            raise OSError("no such test file or directory: " + p)
    return files


def _fresh_dir(base):
    n = 0
    try:
        import time

        n = int(time.time()) % 100000
    except Exception:
        pass
    while True:
        d = _join(base, "mp_runner_%d" % n)
        if not _exists(d):
            os.mkdir(d)
            return d
        n += 1


def _mem(label):
    if gc is None:
        return
    gc.collect()
    try:
        print("MEM %s: free=%d alloc=%d" % (label, gc.mem_free(), gc.mem_alloc()))
    except AttributeError:
        pass


def _usage():
    print(__doc__)


def main(argv=None):
    if argv is None:
        argv = sys.argv[1:]
    root = None
    cwd = None
    ksub = None
    mem = False
    paths = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a in ("-k", "--root", "--cwd"):
            if i + 1 >= len(argv):
                print("missing value for " + a)
                return 2
            v = argv[i + 1]
            i += 2
            if a == "-k":
                ksub = v
            elif a == "--root":
                root = v
            else:
                cwd = v
            continue
        if a == "--mem":
            mem = True
        elif a in ("-h", "--help"):
            _usage()
            return 0
        else:
            paths.append(a)
        i += 1

    if root is None:
        f = globals().get("__file__") or "tools/mp_runner.py"
        root = _dirname(_dirname(_abspath(f)))
    root = _abspath(root)
    if not paths:
        paths = [_join(root, "tests/mp")]
    # resolve everything before changing directory
    paths = [_abspath(p) for p in paths]
    try:
        files = _collect(paths)
    except OSError as e:
        print("ERROR: %s" % e)
        print("0 passed, 1 failed")
        return 1

    # SENSOR_SIM: the register-level LSM9DS1 simulator, shipped with the host package
    # because the demo board runs it too.
    for sub in ("tests/mp", SENSOR_SIM, "device", "shared_model"):
        d = _join(root, sub)
        if d not in sys.path:
            sys.path.insert(0, d)

    if cwd is None:
        base = "/tmp" if _isdir("/tmp") else "."
        cwd = _fresh_dir(base)
    else:
        cwd = _abspath(cwd)
        if not _isdir(cwd):
            os.mkdir(cwd)
    os.chdir(cwd)

    passed = failed = skipped = 0
    for path in files:
        mdir = _dirname(path)
        mname = _basename(path).rsplit(".", 1)[0]
        label = path[len(root) + 1:] if path.startswith(root + "/") else path
        sys.path.insert(0, mdir)
        sys.modules.pop(mname, None)
        try:
            try:
                mod = __import__(mname)
            except Exception as e:
                if _is_skip(e):
                    print("SKIP %s: %s" % (label, e))
                    skipped += 1
                else:
                    print("FAIL %s (import): %s: %s" % (label, type(e).__name__, e))
                    _print_exc(e)
                    failed += 1
                continue
        finally:
            if sys.path and sys.path[0] == mdir:
                sys.path.pop(0)
        names = []
        for n in dir(mod):
            if n.startswith("test_") and callable(getattr(mod, n)):
                names.append(n)
        names.sort()
        for n in names:
            full = "%s::%s" % (label, n)
            if ksub is not None and ksub not in full:
                continue
            fn = getattr(mod, n)
            try:
                fn()
            except Exception as e:
                if _is_skip(e):
                    skipped += 1
                    print("SKIP %s: %s" % (full, e))
                else:
                    failed += 1
                    print("FAIL %s: %s: %s" % (full, type(e).__name__, e))
                    _print_exc(e)
            else:
                passed += 1
            if gc is not None:
                gc.collect()
        sys.modules.pop(mname, None)
        mod = None
        if mem:
            _mem(label)

    line = "%d passed, %d failed" % (passed, failed)
    if skipped:
        line += ", %d skipped" % skipped
    print(line)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
