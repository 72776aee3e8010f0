"""Platform shims of the logger: real time, a microsecond work timer and single-letter
console commands, on MicroPython, CircuitPython and CPython (the status LED: led.py).

Example::

    from dipcal_device import shims
    clock = shims.Clock()
    t0 = shims.perf_us()
    ...
    work_us = shims.perf_diff(shims.perf_us(), t0)
"""

import sys
import time


class Clock:
    """Real time in ms: time.ticks_ms (MicroPython), supervisor.ticks_ms (CircuitPython) or
    time.monotonic (CPython).  Tests pass a fake with the same four methods."""

    def __init__(self):
        self._mode = 0
        self._sup = None
        if hasattr(time, "ticks_ms"):
            self._mode = 1
        else:
            try:
                import supervisor
                if hasattr(supervisor, "ticks_ms"):
                    self._sup = supervisor
                    self._mode = 2
            except ImportError:
                pass

    def ticks_ms(self):
        if self._mode == 1:
            return time.ticks_ms()
        if self._mode == 2:
            return self._sup.ticks_ms()
        return int(time.monotonic() * 1000)

    def ticks_diff(self, a, b):
        if self._mode == 1:
            return time.ticks_diff(a, b)
        if self._mode == 2:  # supervisor.ticks_ms wraps at 2**29
            return ((a - b + (1 << 28)) & ((1 << 29) - 1)) - (1 << 28)
        return a - b

    def ticks_add(self, a, d):
        if self._mode == 1:
            return time.ticks_add(a, d)
        if self._mode == 2:
            return (a + d) & ((1 << 29) - 1)
        return a + d

    def sleep_ms(self, ms):
        if hasattr(time, "sleep_ms"):
            time.sleep_ms(ms)
        else:
            time.sleep(ms / 1000.0)


def select_perf(tm=time, supervisor=None):
    """(now, diff_us) for the work timer: ``time.ticks_us`` (MicroPython),
    ``time.perf_counter`` (CPython), ``supervisor.ticks_ms`` (CircuitPython: a small int,
    no long integers needed, ms resolution) or ``time.monotonic`` (CircuitPython without
    supervisor.ticks_ms).  Never ``time.monotonic_ns() // 1000``: it needs long integers
    and allocates twice per call.  ``tm`` and ``supervisor`` are for the tests."""
    if hasattr(tm, "ticks_us"):
        return tm.ticks_us, tm.ticks_diff
    if hasattr(tm, "perf_counter"):
        pc = tm.perf_counter
        return pc, lambda a, b: int((a - b) * 1000000)
    if supervisor is None:
        try:
            import supervisor
        except ImportError:
            supervisor = None
    if supervisor is not None and hasattr(supervisor, "ticks_ms"):
        # wraps at 2**29 ms
        return supervisor.ticks_ms, lambda a, b: (((a - b + (1 << 28)) & ((1 << 29) - 1)) - (1 << 28)) * 1000
    mono = tm.monotonic
    return mono, lambda a, b: int((a - b) * 1000000)


perf_us, perf_diff = select_perf()


class StdinCommands:
    """Non-blocking single-letter commands from the USB serial console."""

    def __init__(self):
        self._sup = None
        self._poll = None
        try:
            import supervisor
            if hasattr(supervisor, "runtime"):
                self._sup = supervisor
        except ImportError:
            pass
        if self._sup is None:
            try:
                import select
                p = select.poll()
                p.register(sys.stdin, select.POLLIN)
                self._poll = p
            except Exception:
                self._poll = None

    def read_char(self):
        try:
            if self._sup is not None:
                if not self._sup.runtime.serial_bytes_available:
                    return None
            elif self._poll is not None:
                if not self._poll.poll(0):
                    return None
            else:
                return None
            c = sys.stdin.read(1)
        except Exception:
            self._poll = None
            return None
        if not c:  # EOF: stop polling
            self._poll = None
            return None
        return c
