"""The gyro-integrated heading of ``dipcal live``, beside the magnetometer's.

The board's LIVE lines carry the raw gyro (``yg``) and, with a gyro calibration, the
calibrated rate (``w``, accel axes).  ``GyroHeading`` starts from the orientation that f
and b give at the first update (so both headings agree there), then turns it by the rate
alone: ``C <- C exp([w dt]x)``, C body-to-world (east, north, up), w the mean of two
consecutive updates' rates over the time between their ``t_ms``.  The heading of +x is
``atan2(east, north)`` of ``C x``, as ``dipcal_model.model.heading_deg`` reads f and b.
Integrating the raw rate drifts with the gyro's bias (about a degree a second on the
LSM9DS1); the calibrated rate stays with the magnetometer's heading.

Example::

    g = GyroHeading("w", "dps")
    for u in updates:            # parse_line dicts, in order
        g.step(u)                # heading in degrees, or None (no rate, degenerate f, b)
"""

import math

import numpy as np

RAD_PER = {"dps": math.pi / 180.0, "rad/s": 1.0}
# A gap longer than this (a stalled board, a restart) starts again from f and b.
MAX_GAP_S = 2.0


def orientation(f, b):
    """Body-to-world rotation (rows: east, north, up in body axes) from f and b; None when
    the field is (nearly) parallel to gravity."""
    up = np.asarray(f, float)
    n = np.linalg.norm(up)
    if not n > 0:
        return None
    up = up / n
    east = np.cross(np.asarray(b, float), up)
    ne = np.linalg.norm(east)
    if not ne > 1e-6:
        return None
    east = east / ne
    return np.array([east, np.cross(up, east), up])


def rotation(theta):
    """exp([theta]x), Rodrigues: the body turned by the rotation vector ``theta`` (rad)."""
    a = float(np.linalg.norm(theta))
    K = np.array([[0.0, -theta[2], theta[1]], [theta[2], 0.0, -theta[0]], [-theta[1], theta[0], 0.0]])
    if a < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + math.sin(a) / a * K + (1.0 - math.cos(a)) / (a * a) * (K @ K)


def heading_deg(C, axis=(1.0, 0.0, 0.0)):
    """Heading of the body ``axis`` under C, degrees clockwise from north, [0, 360)."""
    v = C @ np.asarray(axis, float)
    return math.degrees(math.atan2(v[0], v[1])) % 360.0


class GyroHeading:
    """Dead-reckoned heading from the rate under ``key`` of each update, in ``unit``."""

    def __init__(self, key, unit="dps"):
        if unit not in RAD_PER:
            raise ValueError("gyro unit %r: the live view knows %s" % (unit, ", ".join(RAD_PER)))
        self.key = key
        self.k = RAD_PER[unit]
        self.C = None
        self.t_ms = None
        self.w = None

    def step(self, u):
        w = u.get(self.key)
        if w is None:
            return None
        w = np.asarray(w, float) * self.k
        dt = None if self.t_ms is None else (u["t_ms"] - self.t_ms) / 1000.0
        if self.C is None or dt is None or not 0.0 <= dt <= MAX_GAP_S:
            self.C = orientation(u["f"], u["b"])
        else:
            self.C = self.C @ rotation(0.5 * (w + self.w) * dt)   # trapezoid over the gap
        self.t_ms = u["t_ms"]
        self.w = w
        return None if self.C is None else heading_deg(self.C)
