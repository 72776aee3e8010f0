"""Simulated time of the simboard: the board's ``time`` module when the tests ask for a fast
board (``SimBoard(..., speed=...)`` copies this file beside ``machine.py``; the demo and
``dipcal live --sim`` run without it, in real time).

Every ``import time`` on the board finds this file first (the unix port lets a file on the
path extend a built-in module); the built-in is ``utime``.  The board's clock is real time
plus the sleeps it skipped: a sleep of d ms waits d/speed ms of real time and moves the
clock by d, so the board's time runs ``speed`` times faster while it waits, and at the
speed of its own computing while it works (``speed`` 0: no sleep waits at all).  The
simulated chips sample on this clock (``sim_clock.BoardClock(time)``), so their data-ready
follows it.
"""

from utime import *  # noqa: F401,F403  (gmtime, localtime, mktime, ticks_cpu, ticks_diff, ...)
import utime as _t
import json as _json

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
with open(_here + "/scenario.json") as _fh:
    SPEED = float(_json.loads(_fh.read()).get("speed", 1))
del _fh

_skip_us = 0   # sleep time the board did not wait for


def _sleep_us(us):
    global _skip_us
    if us <= 0:
        return
    wait = int(us / SPEED) if SPEED > 0 else 0
    if wait > 0:
        _t.sleep_us(wait)
    _skip_us += int(us) - wait


def sleep_us(us):
    _sleep_us(us)


def sleep_ms(ms):
    _sleep_us(ms * 1000)


def sleep(s):
    _sleep_us(s * 1000000)


def ticks_us():
    return _t.ticks_add(_t.ticks_us(), _skip_us)


def ticks_ms():
    return _t.ticks_add(_t.ticks_ms(), _skip_us // 1000)


def time():
    return _t.time() + _skip_us // 1000000


def time_ns():
    return _t.time_ns() + _skip_us * 1000
