"""What a sensor reading can be: sanity limits, units by size, failed reads, where a row is.

One home for the rules that the log reader (``dipcal.poses``) and the solver
(``dipcal.solver.core``, which library callers reach with bare arrays) both apply:

* ``MIN_READING``/``MAX_READING``: the typical |reading| of any sensor in any unit;
* ``ZERO_REL``: a row whose largest |y_i| is under this fraction of the log's typical one
  is a failed I2C read (zeros, denormal garbage); ``failed_reads`` finds such rows;
* ``ACCEL_SIZES``/``MAG_SIZES``/``unit_of_size``: the unit a sensor's readings are in,
  from their median size; ``ACCEL_MAG``/``FIELD_RANGE``: what a still board reads in each;
* ``location``: 's.csv:12 (pose 3)' for a row's {file, line, pose}.
"""

import os

import numpy as np

from dipcal_model.settings import G0
MIN_READING, MAX_READING = 1e-9, 1e9
ZERO_REL = {"accelerometer": 1e-3, "magnetometer": 1e-6}
ACCEL_MAG = {"g": 1.0, "m/s2": G0}
FIELD_RANGE = {"gauss": (0.15, 0.8), "uT": (15.0, 80.0)}
# The unit of a sensor whose file states none, from the median size |y| of its readings
# (the earth's field is 0.22-0.67 gauss; hard-iron offsets add up to about as much again);
# anything else is raw counts (LSM9DS1: ~1400 counts per g, ~850+ for the earth's field).
ACCEL_SIZES = (("g", 0.75, 1.33), ("m/s2", 7.0, 13.0))
MAG_SIZES = (("gauss", 0.1, 2.0), ("uT", 10.0, 200.0))
COUNTS_MIN = (16.0, 200.0)       # accel, mag: a median |y| below this is not raw counts
SENSORS = ("accelerometer", "magnetometer")


def unit_of_size(size, sensor):
    """'g' / 'm/s2' / 'counts' (sensor 0) or 'gauss' / 'uT' / 'counts' (sensor 1)."""
    for u, lo, hi in (ACCEL_SIZES, MAG_SIZES)[sensor]:
        if lo <= size <= hi:
            return u
    return "counts"


def zero_majority(what, k, n):
    """The message for a sensor that reads zero in most rows (k of n)."""
    return ("the %s reads zero in %d of %d rows: is it connected and enabled? (check the wiring, the I2C "
            "address and the logger's sensor setup)" % (what, k, n))


def absurd_size(what, size):
    """The message for readings whose typical size no sensor gives in any unit."""
    return ("the %s readings are of size %.3g: no sensor reads that in g, m/s2, gauss, uT or counts; check the "
            "log's columns and units" % (what, size))


def failed_reads(Ya, Ym, keep=None):
    """Rows that are no sensor reading: [(mask, reason), ...] in the order they are judged
    (zeros, a tiny magnitude against the log's median, beyond MAX_READING), each mask (N,)
    over the rows ``keep`` (default all).  Raises ValueError (``zero_majority``'s or
    ``absurd_size``'s text) when most rows of a sensor read zero, or beyond MAX_READING."""
    n = len(Ya)
    keep = np.ones(n, bool) if keep is None else np.asarray(keep, bool)
    out = []
    for Y, what in ((Ya, SENSORS[0]), (Ym, SENSORS[1])):
        with np.errstate(all="ignore"):
            mx = np.where(keep, np.abs(np.asarray(Y, float)).max(axis=1), np.nan)
        pos = mx[keep & (mx > 0)]
        if not len(pos):
            raise ValueError(zero_majority(what, int(keep.sum()), int(keep.sum())))
        tiny = keep & (mx > 0) & (mx < ZERO_REL[what] * float(np.median(pos)))
        zero = keep & (mx == 0)
        k = int(np.sum(zero | tiny))
        if k > 0.5 * int(keep.sum()):
            raise ValueError(zero_majority(what, k, int(keep.sum())))
        huge = keep & (mx > MAX_READING)
        if huge.sum() > 0.5 * int(keep.sum()):
            Yk = np.asarray(Y, float)[keep]
            m = mx[keep][:, None]
            raise ValueError(absurd_size(what, float(np.median(m[:, 0] * np.sqrt(np.sum((Yk / m) ** 2, 1))))))
        out.append((zero, "%s reads 0, 0, 0 (a failed sensor read?)" % what))
        out.append((tiny, "%s magnitude is under %.0e of the others' (a failed read?)" % (what, ZERO_REL[what])))
        out.append((huge, "%s value beyond %.0e is not a sensor reading" % (what, MAX_READING)))
    return out


def location(where):
    """'s.csv:12 (pose 3)' from {file, line, pose} (file None: 'row 12')."""
    f, ln, p = where.get("file"), where.get("line"), where.get("pose")
    s = "%s:%s" % (os.path.basename(str(f)), ln) if f else "row %s" % ln
    return s + (" (pose %s)" % p if p is not None else "")
