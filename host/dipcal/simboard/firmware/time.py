"""Simulated time of the simboard: the board's ``time`` module when the tests ask for a fast
board (``SimBoard(..., speed=...)`` copies this file beside ``machine.py``; the demo and
``dipcal live --sim`` run without it, in real time).

Every ``import time`` on the board finds this file first (the unix port lets a file on the
path extend a built-in module); the built-in is ``utime``.  The board's clock moves only
when the board sleeps and when the simulated bus charges a transfer (``advance_us``), plus
1 µs per clock read (a loop that polls the clock without sleeping still ends): the time the
board spends computing, or waiting for a busy machine's CPU, is not on it, so the board sees
the same times however loaded the host is.  A sleep of d ms moves the clock by d and waits
d/``speed`` ms of real time (``speed`` 0, "max": no wait at all).  The simulated chips sample
on this clock (``sim_clock.BoardClock(time)``), so their data-ready follows it.
"""

from utime import *  # noqa: F401,F403  (gmtime, localtime, mktime, ticks_cpu, ticks_diff, ticks_add)
import utime as _t
import json as _json

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
with open(_here + "/scenario.json") as _fh:
    SPEED = float(_json.loads(_fh.read()).get("speed", 1))
del _fh

_now_us = 0                   # board time since boot
_T0_S = _t.time()             # the wall clock at boot: time() goes on from it on board time
_T0_NS = _t.time_ns()


def advance_us(us):
    """Move the clock by ``us`` (the simulated bus: the time a transfer takes)."""
    global _now_us
    _now_us += int(us)


def sleep_us(us):
    if us <= 0:
        return
    if SPEED > 0:
        _t.sleep_us(int(us / SPEED))
    advance_us(us)


def sleep_ms(ms):
    sleep_us(ms * 1000)


def sleep(s):
    sleep_us(s * 1000000)


def ticks_us():
    advance_us(1)
    return _t.ticks_add(0, _now_us)


def ticks_ms():
    advance_us(1)
    return _t.ticks_add(0, _now_us // 1000)


def time():
    return _T0_S + _now_us // 1000000


def time_ns():
    return _T0_NS + _now_us * 1000
