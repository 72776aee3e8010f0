"""Time of the simulated board (MicroPython and CPython).

* ``SimClock``: simulated time with the logger's Clock interface (ms ticks, µs inside). It
  moves only when told: ``sleep_ms`` and ``advance_us`` (the bus charges each transfer),
  so a test that sleeps waits for nothing and every run sees the same times.
* ``BoardClock``: the same interface on the simboard's ``time`` module: milliseconds since
  the bus was opened, in real time (the demo, ``live --sim``: transfers cost real time
  already) or on the simulated time of firmware/time.py (the tests), which the transfers
  move through ``advance_us``.

The chips sample on ``clock.t_us``: their data-ready follows whichever clock they are given.
"""


class SimClock:
    """Simulated clock; ``t_us`` advances only through ``sleep_ms`` and ``advance_us``."""

    def __init__(self, start_ms=0):
        self.t_us = start_ms * 1000

    def ticks_ms(self):
        return self.t_us // 1000

    def ticks_us(self):
        return self.t_us

    def ticks_diff(self, a, b):
        return a - b

    def ticks_add(self, a, d):
        return a + d

    def sleep_ms(self, ms):
        if ms > 0:
            self.t_us += int(ms * 1000)

    def advance_us(self, us):
        self.t_us += us


class BoardClock:
    """Time since construction, through the board's ``time`` module ``tm``."""

    def __init__(self, tm):
        self.tm = tm
        self.t0 = tm.ticks_ms()
        self.t0_us = tm.ticks_us()
        self._advance = getattr(tm, "advance_us", None)   # simulated time only

    @property
    def t_us(self):
        return self.tm.ticks_diff(self.tm.ticks_us(), self.t0_us)

    def ticks_ms(self):
        return self.tm.ticks_diff(self.tm.ticks_ms(), self.t0)

    def ticks_diff(self, a, b):
        return a - b

    def ticks_add(self, a, d):
        return a + d

    def sleep_ms(self, ms):
        self.tm.sleep_ms(ms)

    def advance_us(self, us):
        if self._advance is not None:
            self._advance(us)
