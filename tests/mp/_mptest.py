"""Tiny test helpers usable on MicroPython and CPython.

Portable tests (tests/mp/test_*.py, tests/ulab/test_*.py) are plain modules
with ``def test_*():`` functions.  They run under pytest (CPython) and under
tools/mp_runner.py (MicroPython unix port and the ulab wasm build).

Tests state what they expect with ``check(cond, msg, *args)``, never a bare ``assert``:
mpy-cross -O1 and above (tests/test_ports.py builds with -O3, as ``dipcal install --mpy``
does) drop ``assert`` statements, so a bare assert there checks nothing.

Raise ``SkipTest("reason")`` to skip a test; under pytest it is a
``unittest.SkipTest`` so pytest reports it as skipped.
"""

try:
    import unittest as _unittest

    _SkipBase = _unittest.SkipTest
except Exception:  # MicroPython without unittest
    _SkipBase = Exception

import os


class SkipTest(_SkipBase):
    pass


def check(cond, msg="check failed", *args):
    """Raise AssertionError(msg) unless cond is true; with args the message is msg % args,
    formatted only on failure (no string work in a passing loop on a small heap)."""
    if not cond:
        raise AssertionError(msg % args if args else msg)


def _is_seq(x):
    return isinstance(x, (list, tuple)) or (
        not isinstance(x, (str, bytes)) and hasattr(x, "__len__") and hasattr(x, "__getitem__")
    )


def approx(a, b, tol=1e-9):
    """True if a and b (scalars or nested sequences) agree within abs tol."""
    if _is_seq(a) or _is_seq(b):
        if not (_is_seq(a) and _is_seq(b)):
            return False
        if len(a) != len(b):
            return False
        for i in range(len(a)):
            if not approx(a[i], b[i], tol):
                return False
        return True
    try:
        d = abs(a - b)
    except TypeError:
        return a == b
    # NaN compares False here, which is what we want.
    return d <= tol


def _short(x, n=200):
    s = repr(x)
    if len(s) > n:
        s = s[:n] + "..."
    return s


def _first_diff(a, b, tol, path):
    if _is_seq(a) and _is_seq(b):
        if len(a) != len(b):
            return "%s: length %d != %d" % (path or "value", len(a), len(b))
        for i in range(len(a)):
            r = _first_diff(a[i], b[i], tol, "%s[%d]" % (path, i))
            if r:
                return r
        return None
    if not approx(a, b, tol):
        return "%s: %s != %s (tol %s)" % (path or "value", _short(a), _short(b), tol)
    return None


def assert_close(a, b, tol=1e-9, msg=""):
    """Raise AssertionError if a and b differ by more than tol anywhere."""
    if approx(a, b, tol):
        return
    d = _first_diff(a, b, tol, "") or "%s != %s" % (_short(a), _short(b))
    check(False, (msg + ": " if msg else "") + d)


def raises(exc_type, fn, *args, **kw):
    """Call fn(*args, **kw); return the exc_type instance it raised.

    Raise AssertionError if it raised nothing.  Other exception types
    propagate unchanged.
    """
    try:
        fn(*args, **kw)
    except exc_type as e:
        return e
    check(False, "%s not raised by %s", getattr(exc_type, "__name__", exc_type),
          getattr(fn, "__name__", fn))


_counter = [0]


def _exists(p):
    try:
        os.stat(p)
        return True
    except OSError:
        return False


def tmpdir(prefix="tmp"):
    """Create and return a fresh, writable folder name relative to cwd.

    The runners make cwd a per-run temp dir; under pytest use ``tmp_path``
    via chdir if you need isolation (see tests/conftest.py).
    """
    while True:
        _counter[0] += 1
        name = "%s_%d" % (prefix, _counter[0])
        if not _exists(name):
            try:
                os.mkdir(name)
                return name
            except OSError:
                if not _exists(name):
                    raise
