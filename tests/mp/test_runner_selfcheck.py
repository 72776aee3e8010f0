"""Self-check of the portable test helpers; runs on CPython and MicroPython."""

import array
import json
import math
import os
import struct

from _mptest import check, SkipTest, approx, assert_close, raises, tmpdir


def test_stdlib_modules():
    check(approx(math.sqrt(2.0) ** 2, 2.0, 1e-12), "math.sqrt")
    check(json.loads(json.dumps({"a": [1, 2.5]})) == {"a": [1, 2.5]}, "json round trip")
    b = struct.pack("<hf", -3, 1.5)
    h, f = struct.unpack("<hf", b)
    check(h == -3 and f == 1.5, "struct round trip")
    a = array.array("f", [1.0, 2.0, 3.0])
    check(len(a) == 3 and a[2] == 3.0, "array")


def test_approx_and_assert_close():
    check(approx(1.0, 1.0 + 1e-10, 1e-9), "approx(1.0, 1.0 + 1e-10, 1e-9)")
    check(not approx(1.0, 1.1, 1e-3), "not approx(1.0, 1.1, 1e-3)")
    check(approx([1.0, [2.0, 3.0]], (1.0, [2.0, 3.0 + 1e-12]), 1e-9),
          "approx([1.0, [2.0, 3.0]], (1.0, [2.0, 3.0 + 1e-12]), 1e-9)")
    check(not approx([1.0, 2.0], [1.0], 1e-9), "not approx([1.0, 2.0], [1.0], 1e-9)")
    check(not approx(float("nan"), 0.0, 1.0), 'not approx(float("nan"), 0.0, 1.0)')
    assert_close([[1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 1.0 + 1e-7]], 1e-6)
    e = raises(AssertionError, assert_close, [1.0, 2.0], [1.0, 2.5], 0.1, "vec")
    check("[1]" in str(e) and "vec" in str(e), "bad assert_close message: %s", e)


def test_raises():
    e = raises(ValueError, int, "nope")
    check(isinstance(e, ValueError), "raises returned %r", e)
    try:
        raises(ValueError, int, "12")
    except AssertionError:
        pass
    else:
        check(False, "raises did not fail when nothing was raised")


def test_tmpdir_is_fresh_and_writable():
    d1 = tmpdir()
    d2 = tmpdir()
    check(d1 != d2 and not d1.startswith("/"), "tmpdir: %r %r", d1, d2)
    p = d1 + "/x.bin"
    with open(p, "wb") as f:
        f.write(b"\x01\x02")
    with open(p, "rb") as f:
        check(f.read() == b"\x01\x02", "read back")
    os.remove(p)


def test_skiptest_is_exception():
    e = raises(SkipTest, _skip)
    check(isinstance(e, Exception), "SkipTest must be an Exception")


def _skip():
    raise SkipTest("demo")
