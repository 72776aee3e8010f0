"""Is this sample trustworthy?  Motion and magnetic-disturbance flags from f and b.

With a good calibration, a still board in a clean field gives |f| = 1, |b| = 1 and the
fitted dip.  A sample is flagged when a term leaves the band stored in the calibration
file's optional ``disturbance`` object (from the fit's residual spread: see
docs/live.md); files without one get ``DEFAULTS``::

    MOTION    | |f| - 1 |               > accel_norm     (the board is being moved or shaken)
    MAGNETIC  | |b| - 1 |               > mag_norm       (steel, a magnet, a motor nearby)
              | dip - inclination_deg | > dip_deg        (only when not MOTION: the dip is
                                                          measured against f)
A sideways push that leaves |f| = 1 tilts f and so the dip: it reads as MAGNETIC (f and b
alone cannot tell the two apart; a gyro could).

Example::

    from dipcal_device.apply import Calibrator
    from dipcal_device import disturb
    cal = Calibrator.load()
    cal.apply(imu.accel(), imu.magnet())
    if cal.disturbed():                       # 0, or MOTION | MAGNETIC bits
        s = cal.disturbance()                 # .accel_err, .mag_err, .dip_err_deg, .flags
        print(disturb.describe(s.flags))      # "motion", "magnetic" or "motion+magnetic"
    flags = disturb.flags_batch(F, B, cal.cal, cal.inclination_deg)   # ulab, one per row
"""

import math

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

from dipcal_model.model import dip_deg

MOTION = const(1)
MAGNETIC = const(2)

# For calibration files written before thresholds were stored (same floors as the fit uses).
DEFAULTS = {"accel_norm": 0.03, "mag_norm": 0.05, "dip_deg": 3.0}


def thresholds(cal):
    """(accel_norm, mag_norm, dip_deg) of a calibration dict, DEFAULTS for what it lacks."""
    d = cal.get("disturbance") or {}
    return (float(d.get("accel_norm", DEFAULTS["accel_norm"])), float(d.get("mag_norm", DEFAULTS["mag_norm"])),
            float(d.get("dip_deg", DEFAULTS["dip_deg"])))


def describe(flags):
    if flags == 0:
        return "ok"
    if flags == MOTION:
        return "motion"
    if flags == MAGNETIC:
        return "magnetic"
    return "motion+magnetic"


class State:
    """One sample's state; ``check(f, b)`` updates it in place (floats only, no new objects)."""

    def __init__(self, cal, inclination_deg=None):
        self.limits = thresholds(cal)
        self.inclination_deg = cal["inclination_deg"] if inclination_deg is None else inclination_deg
        self.accel_err = 0.0     # |f| - 1
        self.mag_err = 0.0       # |b| - 1
        self.dip_err_deg = 0.0   # dip - fitted dip
        self.flags = 0

    def check(self, f, b):
        ta, tm, td = self.limits
        self.accel_err = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) - 1.0
        self.mag_err = math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]) - 1.0
        self.dip_err_deg = dip_deg(f, b) - self.inclination_deg
        flags = 0
        if abs(self.accel_err) > ta:
            flags |= MOTION
        # The dip is measured against f: while the board accelerates it says nothing of the field.
        if abs(self.mag_err) > tm or (flags == 0 and abs(self.dip_err_deg) > td):
            flags |= MAGNETIC
        self.flags = flags
        return self

    def as_dict(self):
        return {"flags": self.flags, "state": describe(self.flags), "accel_err": self.accel_err,
                "mag_err": self.mag_err, "dip_err_deg": self.dip_err_deg}


def flags_batch(F, B, cal, inclination_deg=None):
    """Per-row flags (ulab ndarray of 0..3) of batch results F, B (N x 3, from apply_batch)."""
    from ulab import numpy as np
    ta, tm, td = thresholds(cal)
    inc = cal["inclination_deg"] if inclination_deg is None else inclination_deg
    nf = np.sqrt(np.sum(F * F, axis=1))
    nb = np.sqrt(np.sum(B * B, axis=1))
    dip = dip_deg(F.transpose(), B.transpose(), np.sqrt, np.arctan2)   # the model's, on columns
    # (this ulab build has no working np.where: comparisons times 1.0 instead)
    motion = (abs(nf - 1.0) > ta) * 1.0
    mag = np.maximum((abs(nb - 1.0) > tm) * 1.0, (abs(dip - inc) > td) * (1.0 - motion))
    return np.array(motion * MOTION + mag * MAGNETIC, dtype=np.uint8)
