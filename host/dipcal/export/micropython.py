"""``--to micropython``: one self-contained module for boards too small for dipcal_device.

No JSON, no dipcal packages: the 24 coefficients as a tuple of floats and the same
arithmetic as ``dipcal_model.model`` (its ``affine3``, ``east_north``, ``heading_deg``, ``dip_deg``
and ``pitch_roll_deg`` are written into the module, so the numbers are the board package's); with a gyro
entry also its 12 (``_G``) and ``apply_gyro``, the C header's ``dipcal_apply_gyro``.
"""

import inspect

from dipcal.export import Export, dropped, fmt, kept
from dipcal_model import model

_KEPT = ["accel T and h, mag T and h, R (as A, A h_a, B, B h_m)", "fitted dip", "units", "sensor settings"]
_KEYS = ("format", "version", "created", "units", "sensor", "gravity", "field", "disturbance", "gyro")
_SENSOR = ("name", "accel_range_g", "mag_range_gauss", "accel_odr_hz", "mag_odr_hz", "gyro_range_dps",
           "gyro_odr_hz")
_RANGES = ("accel_range_g", "mag_range_gauss", "accel_odr_hz", "mag_odr_hz", "gyro_range_dps", "gyro_odr_hz")

_GYRO = r'''
_w = [0.0, 0.0, 0.0]


def apply_gyro(y_g, w=None):
    """Calibrated angular rate in accel axes, GYRO_UNIT in and out: w = G (y_g - h_g).
    Fills and returns w (the module's own list unless you give yours)."""
    return affine3(_G, 0, y_g, _w if w is None else w)
'''

_BODY = r'''
import math

_RAD = 57.29577951308232
_f = [0.0, 0.0, 1.0]
_b = [1.0, 0.0, 0.0]


%(affine3)s


def apply(y_a, y_m, f=None, b=None):
    """Calibrate one sample: f = A (y_a - h_a), b = B (y_m - h_m). Fills and returns (f, b)
    (the module's own two lists unless you give yours)."""
    return affine3(_C, 0, y_a, _f if f is None else f), affine3(_C, 12, y_m, _b if b is None else b)


%(model)s


def heading_deg(f, b, declination_deg=0.0):
    """Tilt-compensated heading of the board's +x axis, degrees clockwise from magnetic
    north (true north with declination_deg), in [0, 360)."""
    return _heading_deg(f, b, (1.0, 0.0, 0.0), declination_deg)


def norms(f, b):
    """(|f|, |b|): 1.0 each when still, in a clean field."""
    return (math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]),
            math.sqrt(b[0] * b[0] + b[1] * b[1] + b[2] * b[2]))
'''


def _source(fn, name=None):
    """The board's own function (dipcal_model.model), its text written into the module
    (renamed to ``name``): one definition of the heading, dip and tilt maths."""
    text = inspect.getsource(fn).rstrip("\n")
    return text if name is None else text.replace("def %s(" % fn.__name__, "def %s(" % name, 1)


def _tuple(name, comment, c):
    """``name = (...)``: the packed coefficients, one row of four per line."""
    rows = "".join("    %s,\n" % ", ".join(fmt(x) for x in c[k:k + 4]) for k in range(0, len(c), 4))
    return "# %s\n%s = (\n%s)\n" % (comment, name, rows)


def _s(x):
    return repr(str(x))


def render(form, cal, module="dipcal_cal"):
    s = form.sensor
    acc_lsb, mag_lsb, gyro_lsb = form.per_lsb()
    doc = ['"""dipcal calibration as a MicroPython module (`dipcal export --to micropython`); do not edit.', ""]
    doc += form.describe()
    doc += ["", "Example::", "",
            "    import %s as cal" % module,
            "    f, b = cal.apply(accel, mag)         # in ACCEL_UNIT, MAG_UNIT",
            "    cal.heading_deg(f, b), cal.dip_deg(f, b), cal.pitch_roll_deg(f), cal.norms(f, b)"]
    if form.G is not None:
        doc.append("    w = cal.apply_gyro(gyro)             # in GYRO_UNIT (HAS_GYRO)")
    doc.append('"""')
    out = ["\n".join(doc).replace("\\", "/") + "\n"]
    out.append("\nFORMAT = 'dipcal-calibration'\nVERSION = 1\n")
    out.append("SENSOR = %s\nACCEL_UNIT = %s\nMAG_UNIT = %s\n" % (
        _s(s.get("name", "unknown")), _s(form.units["accel"]), _s(form.units["mag"])))
    out.append("HAS_GYRO = %s\n" % (form.G is not None))
    if form.G is not None:
        out.append("GYRO_UNIT = %s\n" % _s(form.gyro_unit))
    for key in _RANGES:
        if isinstance(s.get(key), (int, float)) and not isinstance(s.get(key), bool):
            out.append("%s = %r\n" % (key.upper(), s[key]))
    if acc_lsb is not None:
        out.append("ACCEL_UNITS_PER_LSB = %s  # raw count -> ACCEL_UNIT (datasheet)\n" % fmt(acc_lsb))
    if mag_lsb is not None:
        out.append("MAG_UNITS_PER_LSB = %s  # raw count -> MAG_UNIT\n" % fmt(mag_lsb))
    if gyro_lsb is not None:
        out.append("GYRO_UNITS_PER_LSB = %s  # raw count -> GYRO_UNIT\n" % fmt(gyro_lsb))
    out.append("INCLINATION_DEG = %s\n" % fmt(form.inclination_deg))
    if isinstance(form.gravity, (int, float)):
        out.append("GRAVITY = %s  # |f| = 1 is this much ACCEL_UNIT (fitted)\n" % fmt(form.gravity))
    if isinstance(form.field, (int, float)):
        out.append("FIELD = %s  # |b| = 1 is this much MAG_UNIT: field strength = |b| * FIELD\n" % fmt(form.field))
    if form.disturbance:
        d = form.disturbance
        out.append("# disturbance thresholds on | |f|-1 |, | |b|-1 |, |dip - INCLINATION_DEG|\n")
        out.append("DISTURB_ACCEL_NORM = %s\nDISTURB_MAG_NORM = %s\nDISTURB_DIP_DEG = %s\n" % (
            fmt(d["accel_norm"]), fmt(d["mag_norm"]), fmt(d["dip_deg"])))
    out.append(_tuple("_C", "rows of A | A h_a, then of B | B h_m (f = A y_a - A h_a, b = B y_m - B h_m)",
                      form.coefficients))
    if form.G is not None:
        out.append(_tuple("_G", "rows of G | G h_g (w = G y_g - G h_g, G = T_g^-1)", form.gyro_coefficients))
    out.append(_BODY.replace("%(affine3)s", _source(model.affine3)).replace("%(model)s", "\n\n\n".join(
        [_source(model.east_north), _source(model.heading_deg, "_heading_deg"), _source(model.dip_deg),
         _source(model.pitch_roll_deg)])))
    if form.G is not None:
        out.append(_GYRO)
    return Export("micropython", "".join(out), kept(_KEPT, form), dropped(cal, _KEYS, _SENSOR))
