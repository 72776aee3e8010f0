"""Platform shims: the work timer on each platform branch (portable)."""

from dipcal_device import shims
from _mptest import check


class _Calls:
    def __init__(self):
        self.n = 0


def test_micropython_uses_ticks_us():
    class T:
        def ticks_us(self):
            return 5

        def ticks_diff(self, a, b):
            return a - b - 1000  # recognisably this one

    t = T()
    now, diff = shims.select_perf(t)
    check(now() == 5 and diff(10, 3) == -993, "now() == 5 and diff(10, 3) == -993")


def test_cpython_uses_perf_counter():
    class T:
        def perf_counter(self):
            return 2.5

        def monotonic_ns(self):
            check(False, "monotonic_ns needs long ints and allocates")

    now, diff = shims.select_perf(T())
    check(now() == 2.5 and diff(2.5, 2.25) == 250000, "now() == 2.5 and diff(2.5, 2.25) == 250000")


class _Sup:
    def __init__(self):
        self.t = (1 << 29) - 3  # just before the wrap at 2**29

    def ticks_ms(self):
        return self.t


def test_circuitpython_without_long_ints_uses_supervisor_ticks_ms():
    class T:  # no ticks_us, no perf_counter, no monotonic_ns: a small CircuitPython build
        def monotonic(self):
            check(False, "supervisor.ticks_ms comes first")

    sup = _Sup()
    now, diff = shims.select_perf(T(), sup)
    a = now()
    sup.t = 4  # wrapped: 7 ms later
    check(diff(now(), a) == 7000, diff(now(), a))


def test_circuitpython_without_supervisor_ticks_uses_monotonic():
    class T:
        def monotonic(self):
            return 100.0

        def monotonic_ns(self):
            check(False, "monotonic_ns needs long ints and allocates")

    class NoTicks:
        pass

    now, diff = shims.select_perf(T(), NoTicks())
    check(now() == 100.0 and diff(100.5, 100.0) == 500000,
          "now() == 100.0 and diff(100.5, 100.0) == 500000")


def test_the_module_timer_works_here():
    a = shims.perf_us()
    b = shims.perf_us()
    d = shims.perf_diff(b, a)
    check(isinstance(d, int) and 0 <= d < 1000000, d)
