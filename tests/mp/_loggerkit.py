"""Shared set-up of the logger tests: simulated boards, sessions, log checks (portable).

The sensor is dipcal's own reader (``dipcal_device.lsm9ds1reg``) on the simulated bus, as
``main_log`` builds it when no driver is given (micropython-lib's real driver is exercised
in tests/host/test_real_driver.py).  Time is the simulator's fake clock: no test sleeps.
"""

import math
import os
import sys

import _simkit as sim
from dipcal_device import logger, plans
from dipcal_device.lsm9ds1reg import LSM9DS1
from dipcal_model import logfile
from _mptest import check

MICROPYTHON = sys.implementation.name == "micropython"


def _board(motion, params=None, seed=1):
    clock, chip, bus = sim.make_board(motion, params, seed)
    return clock, chip, bus


def _reader(bus, **kw):
    return LSM9DS1(bus, **kw)


def _session(motion, plan="12", sensor_kw=None, params=None, seed=1, **kw):
    clock, chip, bus = _board(motion, params, seed)
    s = _reader(bus, **(sensor_kw or {}))
    cap = sim.Capture()
    d = sim.tmp_dir("log")
    kw.setdefault("path", d + "/log.csv")
    sess = logger.Session(s, plan=plan, clock=clock, printer=cap, **kw)
    return sess, cap, chip, bus, clock


def _parse(path):
    with open(path) as fh:
        return logfile.parse(fh, path)


def _col(log, name):
    return log.column(name)


def _check_means(sess, log, motion, model, k_sigma=5.0):
    """Every pose window lies in a clean still segment and its mean matches the truth."""
    n = log.column("n")
    t = log.column("t_ms")
    cols = [log.column(c) for c in ("ax", "ay", "az", "mx", "my", "mz")]
    na = model.noise["accel"]
    nm = model.noise["mag"]
    for i in range(len(log.rows)):
        t_abs = t[i] + sess._t0
        # samples span (n-1) periods; each holds the sensor's value at the start of its ODR period
        t_first = t_abs - (n[i] - 1) * sess.sample_ms
        t_data = min(math.floor(t_first * 0.0595) / 0.0595, math.floor(t_first * 0.08) / 0.08)
        seg = sim.window_inside_still(motion, t_abs, t_abs - t_data)
        check(seg is not None, "pose %d at %d ms overlaps motion or a disturbance", i + 1, t_abs)
        acc, mag = model.expected(seg[2])
        for c in range(3):
            tol_a = k_sigma * na / math.sqrt(n[i]) + 0.0002
            tol_m = k_sigma * nm / math.sqrt(n[i]) + 0.0002
            check(abs(cols[c][i] - acc[c]) < tol_a, ("accel", i, c, cols[c][i], acc[c]))
            check(abs(cols[3 + c][i] - mag[c]) < tol_m, ("mag", i, c, cols[3 + c][i], mag[c]))
