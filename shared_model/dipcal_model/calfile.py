"""Calibration file format ``dipcal-calibration`` version 1 (JSON, data only, never executed).

Paper convention (Papafotis & Sotiriadis 2020, Eqs. 2 and 4)::

    y_a = accel.T f + accel.h     |f| = 1, f = specific force (up at rest), accel axes
    y_m = mag.T   m + mag.h       |m| = 1, m in magnetometer axes (det mag.T may be < 0)
    R m                           field direction in accelerometer axes, R in SO(3)
    f . (R m) = -sin(inclination_deg)   (WMM sign: dip > 0 when the field points down)
    y_g = gyro.T w + gyro.h       optional; w = angular rate in accel axes, in units.gyro

Example::

    from dipcal_model import calfile
    cal = calfile.loads(text, "calib.json")   # validated dict, or ValueError saying why
    text = calfile.dumps(cal)                 # deterministic, pretty JSON
"""

import json
import math

# The reading rule (JSON, validation, board copy) is shared with the board: calcheck.
from dipcal_model.calcheck import (  # noqa: F401  (this module's API)
    ACCEL_UNITS, BOARD_KEYS, BOARD_MAX_BYTES, BOARD_QUALITY, DISTURBANCE_KEYS, FORMAT, GYRO_UNITS,
    MAG_UNITS, MAX_DEPTH, R_TOL, SINGULAR_TOL, VERSION, board_copy, loads, validate)

# Sensor settings: shared with the board's self-check, which needs nothing else.
from dipcal_model.settings import (  # noqa: F401  (this module's API)
    SENSOR_KEYS, STRICT_SETTINGS, sensor_from_meta, settings_mismatch)

# Key order used by dumps(); keys not listed follow in sorted order.
_KEY_ORDER = ("format", "version", "created", "units", "sensor", "accel", "mag", "R",
              "inclination_deg", "gravity", "field", "gyro", "disturbance", "T", "h", "unit",
              "quality", "solver")


def _key_rank(k):
    for i in range(len(_KEY_ORDER)):
        if _KEY_ORDER[i] == k:
            return "%02d" % i
    return "99" + k


def _dump(v, indent, out):
    if indent > MAX_DEPTH:  # bounded: never a RecursionError on a board's small stack
        raise ValueError("cannot write a calibration nested more than %d deep" % MAX_DEPTH)
    pad = "  " * indent
    if isinstance(v, dict):
        keys = sorted(v.keys(), key=_key_rank)
        if not keys:
            out.append("{}")
            return
        out.append("{\n")
        for i in range(len(keys)):
            k = keys[i]
            out.append(pad + "  " + json.dumps(str(k)) + ": ")
            _dump(v[k], indent + 1, out)
            out.append(",\n" if i < len(keys) - 1 else "\n")
        out.append(pad + "}")
    elif isinstance(v, (list, tuple)):
        flat = True
        for x in v:
            if isinstance(x, (dict, list, tuple)):
                flat = False
        if flat:
            out.append("[" + ", ".join([_scalar(x) for x in v]) + "]")
            return
        out.append("[\n")
        for i in range(len(v)):
            out.append(pad + "  ")
            _dump(v[i], indent + 1, out)
            out.append(",\n" if i < len(v) - 1 else "\n")
        out.append(pad + "]")
    else:
        out.append(_scalar(v))


def _scalar(x):
    if isinstance(x, float):
        if math.isnan(x) or math.isinf(x):
            raise ValueError("cannot write non-finite number %r to a calibration file" % x)
        return repr(x)
    return json.dumps(x)


def dumps(cal):
    """Deterministic, human-readable JSON text (same key order on every port)."""
    out = []
    _dump(cal, 0, out)
    out.append("\n")
    return "".join(out)
