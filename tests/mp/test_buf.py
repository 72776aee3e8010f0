"""buf.zeros: n zeros in one block, no temporary of the same size (portable)."""

import sys

from dipcal_model.buf import zeros
from _mptest import check


def test_zeros_are_zeros():
    a = zeros(450)
    check(len(a) == 450, "len(a) %r", len(a))
    check([x for x in a if x != 0.0] == [], "nonzero entries %r", [x for x in a if x != 0.0])
    check(len(zeros(0)) == 0, "len(zeros(0)) %r", len(zeros(0)))


def test_zeros_allocates_one_block():
    if sys.implementation.name == "cpython":
        from _mptest import SkipTest
        raise SkipTest("heap accounting is MicroPython's gc.mem_alloc")
    import gc
    n = 2000
    gc.collect()
    gc.disable()  # garbage stays counted: a temporary would show as a second 4n bytes
    try:
        a0 = gc.mem_alloc()
        a = zeros(n)
        used = gc.mem_alloc() - a0
    finally:
        gc.enable()
    check(4 * n <= used < 4 * n + 1024, used)
    check(len(a) == n, "len(a) %r, n %r", len(a), n)
