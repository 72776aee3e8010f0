"""Apply a calibration: raw readings -> calibrated gravity and field, heading, tilt, dip.

Inverts the paper's model once (Eqs. 2, 4)::

    f = T_a^-1 (y_a - h_a)          specific force, accel axes, |f| ~ 1 (points up at rest)
    b = R T_m^-1 (y_m - h_m)        field direction in accel axes, |b| ~ 1

so each sample costs two 3x3 products.  A calibration with a ``gyro`` entry also gives the
angular rate in the same axes, ``w = T_g^-1 (y_g - h_g)`` in ``units.gyro`` (``rate``).  Everything works on plain lists or
``array('f')`` and is written for single-precision floats (angles via atan2, never
acos of a ratio near 1).  The body frame is the accelerometer frame.

Example::

    from dipcal_model import model
    m = model.Model(cal)                # cal: a validated calibration dict
    m.apply(accel_raw, mag_raw)         # fills m.f and m.b
    m.heading_deg(), m.pitch_roll_deg(), m.dip_deg(), m.magnitudes()
    m.rate(gyro_raw)                    # calibrated angular rate (only with a gyro entry)
"""

import math
from array import array

from dipcal_model.linalg3 import inv3, matmul3, mat_vec, norm

_RAD = 180.0 / math.pi


def coefficients(cal):
    """12+12 floats: the rows of T_a^-1 and its offset, then of R T_m^-1 and its offset.

    ``f = A y_a - a0`` and ``b = B y_m - b0``, packed as
    ``[A00 A01 A02 a0x  A10 ... a0z  B00 ... b0z]`` (24 values).
    """
    B = matmul3(cal["R"], inv3(cal["mag"]["T"]))
    out = _pack(inv3(cal["accel"]["T"]), cal["accel"]["h"], [])
    return _pack(B, cal["mag"]["h"], out)


def gyro_coefficients(cal):
    """12 floats, the rows of T_g^-1 and its offset (``w = G y_g - g0``, packed as in
    ``coefficients``); None when the calibration has no ``gyro`` entry."""
    g = cal.get("gyro")
    if g is None:
        return None
    return _pack(inv3(g["T"]), g["h"], [])


def _pack(M, h, out):
    """Append the rows of M and of its offset M h to ``out`` (12 floats)."""
    o = mat_vec(M, h)
    for r in range(3):
        out.extend([M[r][0], M[r][1], M[r][2], o[r]])
    return out


def affine3(c, k, x, out):
    """out = M x - o for the 12 coefficients in c starting at index k (rows of M|o)."""
    x0 = x[0]
    x1 = x[1]
    x2 = x[2]
    out[0] = c[k] * x0 + c[k + 1] * x1 + c[k + 2] * x2 - c[k + 3]
    out[1] = c[k + 4] * x0 + c[k + 5] * x1 + c[k + 6] * x2 - c[k + 7]
    out[2] = c[k + 8] * x0 + c[k + 9] * x1 + c[k + 10] * x2 - c[k + 11]
    return out


# The formulas below are the one definition of heading, dip, pitch, roll and tilt: the
# board runs them, the exported MicroPython module carries their text, the C header is
# translated from them (dipcal.export.pyc), and the numpy (dipcal.model_np) and ulab
# (dipcal_device.batch) batch versions call them on columns.  So they are written
# elementwise: f[i], b[i] may be floats or equal-length arrays, with ``sqrt`` and ``atan2``
# of the same kind (math's by default, numpy's or ulab's for arrays); no branch on a value
# except in ``heading_deg``, which is per sample only.

def east_north(f, b, axis, sqrt=math.sqrt):
    """(east, north) components of the body ``axis`` in the horizontal plane, for atan2:
    east = b x up, north = up x east / |up| (neither needs normalising for atan2)."""
    u0 = f[0]
    u1 = f[1]
    u2 = f[2]
    # east = b x up
    e0 = b[1] * u2 - b[2] * u1
    e1 = b[2] * u0 - b[0] * u2
    e2 = b[0] * u1 - b[1] * u0
    # north = up x east (scaled by |up|^2: divided by |up| once, like east)
    n0 = u1 * e2 - u2 * e1
    n1 = u2 * e0 - u0 * e2
    n2 = u0 * e1 - u1 * e0
    un = sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    return (axis[0] * e0 + axis[1] * e1 + axis[2] * e2,
            (axis[0] * n0 + axis[1] * n1 + axis[2] * n2) / un)


def heading_deg(f, b, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
    """Tilt-compensated heading of a body ``axis`` (accel frame), degrees clockwise from
    magnetic north (true north when ``declination_deg`` is given), in [0, 360)."""
    east, north = east_north(f, b, axis)
    if north == 0.0 and east == 0.0:
        raise ValueError("heading undefined: the axis is vertical or the field is parallel to gravity")
    h = math.atan2(east, north) * _RAD + declination_deg
    h = h % 360.0
    if h >= 360.0:
        h -= 360.0
    return h


def pitch_roll_deg(f, sqrt=math.sqrt, atan2=math.atan2):
    """Pitch (x axis above the horizon, +nose up) and roll (about x, + right side down)
    of the board from the specific force f (points up at rest), degrees."""
    pitch = atan2(f[0], sqrt(f[1] * f[1] + f[2] * f[2])) * _RAD
    roll = atan2(f[1], f[2]) * _RAD
    return pitch, roll


def tilt_deg(f, sqrt=math.sqrt, atan2=math.atan2):
    """Angle between the board's z axis and the vertical, degrees (0 = lying flat, face up)."""
    return atan2(sqrt(f[0] * f[0] + f[1] * f[1]), f[2]) * _RAD


def dip_deg(f, b, sqrt=math.sqrt, atan2=math.atan2):
    """Measured inclination, WMM sign (+ when the field points down): f . b = -sin(dip)|f||b|."""
    d = f[0] * b[0] + f[1] * b[1] + f[2] * b[2]
    c0 = f[1] * b[2] - f[2] * b[1]
    c1 = f[2] * b[0] - f[0] * b[2]
    c2 = f[0] * b[1] - f[1] * b[0]
    return atan2(-d, sqrt(c0 * c0 + c1 * c1 + c2 * c2)) * _RAD


class Model:
    """A calibration ready to apply: precomputes the inverse model once.

    ``apply(y_a, y_m)`` fills the preallocated ``f`` and ``b`` (``array('f')``) and
    allocates nothing else but the float intermediates (18 per sensor); ``rate(y_g)``
    likewise fills ``w`` (18 floats).
    """

    def __init__(self, cal, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
        self.cal = cal  # on the board: store.load's board copy (no solver records)
        # A tuple of floats: reading a coefficient allocates nothing (array('f') would box it).
        self.c = tuple(coefficients(cal))
        self.f = array("f", [0.0, 0.0, 1.0])
        self.b = array("f", [1.0, 0.0, 0.0])
        self._fb = (self.f, self.b)  # returned by apply(): a new tuple per call would cost heap
        self.axis = axis
        self.declination_deg = declination_deg
        self.inclination_deg = cal["inclination_deg"]
        g = gyro_coefficients(cal)
        self.cg = None if g is None else tuple(g)
        self.gyro_unit = cal["units"].get("gyro") if g is not None else None
        self.w = array("f", [0.0, 0.0, 0.0])

    def apply(self, accel, mag):
        """Calibrate one sample; returns (f, b), the model's own buffers."""
        affine3(self.c, 0, accel, self.f)
        affine3(self.c, 12, mag, self.b)
        return self._fb

    def has_gyro(self):
        return self.cg is not None

    def rate(self, gyro):
        """Calibrated angular rate, accel axes, in ``gyro_unit``: the model's own buffer ``w``."""
        if self.cg is None:
            raise ValueError("this calibration has no gyro entry: rate() needs a calibration "
                             "fitted with gyro data")
        return affine3(self.cg, 0, gyro, self.w)

    def heading_deg(self):
        return heading_deg(self.f, self.b, self.axis, self.declination_deg)

    def pitch_roll_deg(self):
        return pitch_roll_deg(self.f)

    def tilt_deg(self):
        return tilt_deg(self.f)

    def dip_deg(self):
        return dip_deg(self.f, self.b)

    def magnitudes(self):
        """(|f|, |b|): 1.0 each for a good calibration in a clean field."""
        return norm(self.f), norm(self.b)

    def check(self):
        """What a user reads to judge a calibration at the current pose."""
        fa, fm = self.magnitudes()
        dip = self.dip_deg()
        p, r = self.pitch_roll_deg()
        return {"accel_norm": fa, "mag_norm": fm, "dip_deg": dip,
                "dip_error_deg": dip - self.inclination_deg,
                "heading_deg": self.heading_deg(), "pitch_deg": p, "roll_deg": r}
