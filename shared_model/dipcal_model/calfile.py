"""Calibration file format ``dipcal-calibration`` version 1 (JSON, data only, never executed).

Paper convention (Papafotis & Sotiriadis 2020, Eqs. 2 and 4)::

    y_a = accel.T f + accel.h     |f| = 1, f = specific force (up at rest), accel axes
    y_m = mag.T   m + mag.h       |m| = 1, m in magnetometer axes (det mag.T may be < 0)
    R m                           field direction in accelerometer axes, R in SO(3)
    f . (R m) = -sin(inclination_deg)   (WMM sign: dip > 0 when the field points down)

Example::

    from dipcal_model import calfile
    cal = calfile.loads(text, "calib.json")   # validated dict, or ValueError saying why
    text = calfile.dumps(cal)                 # deterministic, pretty JSON
"""

import json
import math

from dipcal_model.linalg3 import det3, frobenius, inv3, orthonormality_error

FORMAT = "dipcal-calibration"
VERSION = 1
ACCEL_UNITS = ("g", "m/s2", "counts")
MAG_UNITS = ("gauss", "uT", "counts")

# Tolerances for R: files carry ~1e-9 accurate rotations; 1e-4 allows hand-edited or
# single-precision round trips while still catching a matrix that is not a rotation.
R_TOL = 1e-4
# |det T| / |T|_F^3 below this is a (numerically) singular model.
SINGULAR_TOL = 1e-7

_FIX = "; re-run `dipcal fit` to make a new file"

# Key order used by dumps(); keys not listed follow in sorted order.
_KEY_ORDER = ("format", "version", "created", "units", "sensor", "accel", "mag", "R",
              "inclination_deg", "gravity", "field", "T", "h", "quality", "solver")


def _fail(source, msg):
    raise ValueError("%s: %s" % (source, msg))


def _finite(x):
    return not (math.isnan(x) or math.isinf(x))


def _is_number(x):
    return (isinstance(x, (int, float)) and not isinstance(x, bool))


def _number(source, name, x):
    if not _is_number(x):
        _fail(source, "%s must be a number, got %r%s" % (name, x, _FIX))
    x = float(x)
    if math.isnan(x) or math.isinf(x):
        _fail(source, "%s is not finite (%r)%s" % (name, x, _FIX))
    return x


def _vector3(source, name, v):
    if not isinstance(v, list) or len(v) != 3:
        _fail(source, "%s must be a list of 3 numbers, got %s%s" % (name, _describe(v), _FIX))
    return [_number(source, "%s[%d]" % (name, i), v[i]) for i in range(3)]


def _matrix3(source, name, M):
    if not isinstance(M, list) or len(M) != 3:
        _fail(source, "%s must be a 3x3 list of rows, got %s%s" % (name, _describe(M), _FIX))
    rows = []
    for r in range(3):
        row = M[r]
        if not isinstance(row, list) or len(row) != 3:
            _fail(source, "%s row %d must have 3 numbers, got %s%s" % (name, r, _describe(row), _FIX))
        rows.append([_number(source, "%s[%d][%d]" % (name, r, c), row[c]) for c in range(3)])
    return rows


def _describe(v):
    if isinstance(v, list):
        return "a list of %d" % len(v)
    if isinstance(v, dict):
        return "an object"
    return repr(v)


def _section(source, cal, key):
    s = cal.get(key)
    if not isinstance(s, dict):
        _fail(source, "missing object %r with 'T' (3x3) and 'h' (3)%s" % (key, _FIX))
    T = _matrix3(source, key + ".T", s.get("T"))
    h = _vector3(source, key + ".h", s.get("h"))
    scale = frobenius(T)
    d = det3(T)
    if not _finite(scale) or not _finite(d) or not _finite(scale * scale * scale):
        _fail(source, "%s.T has entries so large that its inverse is not representable%s" % (key, _FIX))
    if scale == 0.0 or abs(d) < SINGULAR_TOL * scale * scale * scale:
        _fail(source, "%s.T is singular (det %.3g): the sensor model cannot be inverted%s" % (key, d, _FIX))
    for row in inv3(T):
        for x in row:
            if not _finite(x):
                _fail(source, "%s.T cannot be inverted in floating point%s" % (key, _FIX))
    out = dict(s)
    out["T"] = T
    out["h"] = h
    return out


def validate(cal, source="calibration"):
    """Check a decoded calibration dict; return a normalized copy or raise ValueError.

    Every message names ``source`` and the field, and says how to fix it.
    """
    if not isinstance(cal, dict):
        _fail(source, "not a calibration: expected a JSON object, got %s" % _describe(cal))
    fmt = cal.get("format")
    if fmt != FORMAT:
        _fail(source, "not a dipcal calibration (format is %r, expected %r); "
                      "make one with `dipcal fit`" % (fmt, FORMAT))
    ver = cal.get("version")
    if not _is_number(ver) or not _finite(float(ver)) or int(ver) != ver:
        _fail(source, "version must be an integer, got %r%s" % (ver, _FIX))
    if ver > VERSION:
        _fail(source, "format version %d is newer than this dipcal understands (%d); "
                      "upgrade dipcal on this side" % (ver, VERSION))
    if ver < 1:
        _fail(source, "unknown format version %r%s" % (ver, _FIX))
    units = cal.get("units")
    if not isinstance(units, dict):
        _fail(source, "missing 'units' object with 'accel' and 'mag'%s" % _FIX)
    ua = units.get("accel")
    um = units.get("mag")
    if ua not in ACCEL_UNITS:
        _fail(source, "units.accel is %r; must be one of %s" % (ua, ", ".join(ACCEL_UNITS)))
    if um not in MAG_UNITS:
        _fail(source, "units.mag is %r; must be one of %s" % (um, ", ".join(MAG_UNITS)))
    out = dict(cal)
    out["version"] = int(ver)
    out["units"] = dict(units)
    out["accel"] = _section(source, cal, "accel")
    out["mag"] = _section(source, cal, "mag")
    R = _matrix3(source, "R", cal.get("R"))
    err = orthonormality_error(R)
    if err > R_TOL:
        _fail(source, "R is not orthonormal (|R R^T - I| = %.2g > %.0e)%s" % (err, R_TOL, _FIX))
    dR = det3(R)
    if dR < 0:
        _fail(source, "R has det %.4f: a reflection belongs in mag.T (det < 0), R must be a "
                      "rotation%s" % (dR, _FIX))
    if abs(dR - 1.0) > R_TOL:
        _fail(source, "R has det %.6f, not 1%s" % (dR, _FIX))
    out["R"] = R
    dip = _number(source, "inclination_deg", cal.get("inclination_deg"))
    if dip < -90.0 or dip > 90.0:
        _fail(source, "inclination_deg %.3f is outside [-90, 90]%s" % (dip, _FIX))
    out["inclination_deg"] = dip
    for key in ("gravity", "field"):
        if key in cal and cal[key] is not None:
            v = _number(source, key, cal[key])
            if v <= 0:
                _fail(source, "%s must be positive, got %r%s" % (key, v, _FIX))
            out[key] = v
    if "sensor" in cal and cal["sensor"] is not None and not isinstance(cal["sensor"], dict):
        _fail(source, "sensor must be an object of settings, got %s%s" % (_describe(cal["sensor"]), _FIX))
    if cal.get("disturbance") is not None:  # optional: thresholds of the board's disturbance flags
        d = cal["disturbance"]
        if not isinstance(d, dict):
            _fail(source, "disturbance must be an object {accel_norm, mag_norm, dip_deg}, got %s%s"
                  % (_describe(d), _FIX))
        out["disturbance"] = dict(d)
        for k in DISTURBANCE_KEYS:
            v = _number(source, "disturbance." + k, d.get(k))
            if v <= 0:
                _fail(source, "disturbance.%s must be positive, got %r%s" % (k, v, _FIX))
            out["disturbance"][k] = v
    return out


# Thresholds on | |f|-1 |, | |b|-1 | and |dip - inclination_deg| (degrees).
DISTURBANCE_KEYS = ("accel_norm", "mag_norm", "dip_deg")


def loads(text, source="calibration"):
    """Parse and validate calibration JSON text."""
    if text.startswith("\ufeff"):
        text = text[1:]  # a byte-order mark from a Windows editor
    try:
        cal = json.loads(text)
    except ValueError as e:
        _fail(source, "not valid JSON (%s); is this the file `dipcal fit -o` wrote?" % (e,))
    except RuntimeError:  # RecursionError: nesting no calibration has
        _fail(source, "JSON nested too deeply to be a calibration")
    return validate(cal, source)


def _key_rank(k):
    for i in range(len(_KEY_ORDER)):
        if _KEY_ORDER[i] == k:
            return "%02d" % i
    return "99" + k


def _dump(v, indent, out):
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


def units_line(cal):
    """Short description of the file's units, e.g. 'accel g, mag gauss'."""
    return "accel %s, mag %s" % (cal["units"]["accel"], cal["units"]["mag"])


# Sensor settings that change what a raw reading means: a calibration made under other
# values does not apply.  Data rates only change noise, so they are reported, not refused.
STRICT_SETTINGS = ("name", "accel_range_g", "mag_range_gauss", "accel_unit", "mag_unit")


# Log metadata keys that describe the sensor's configuration (copied into "sensor").
SENSOR_KEYS = ("accel_range_g", "mag_range_gauss", "gyro_range_dps", "accel_odr_hz", "mag_odr_hz",
               "gyro_odr_hz", "accel_unit", "mag_unit", "driver")


def sensor_from_meta(meta):
    """The calibration's ``sensor`` object from a log's (or a board's) metadata.

    ``sensor: LSM9DS1`` becomes ``name``; numbers stay numbers.  Used by ``dipcal fit`` to
    record the settings and by ``dipcal push`` to read the board's, so both compare alike.
    """
    out = {}
    if meta.get("sensor"):
        out["name"] = str(meta["sensor"])
    for key in SENSOR_KEYS:
        if key in meta and meta[key] not in (None, ""):
            v = meta[key]
            if isinstance(v, str):
                try:
                    f = float(v)
                    if _finite(f):
                        v = int(f) if f == int(f) and "." not in v else f
                except ValueError:
                    pass
            out[key] = v
    return out


def settings_mismatch(cal, board):
    """Compare a calibration's ``sensor`` settings with a board's; return (errors, warnings).

    ``board`` is a dict like the log metadata or the logger's settings, e.g.
    ``{"name": "LSM9DS1", "accel_range_g": 2, "mag_range_gauss": 4, "accel_unit": "g"}``.
    Keys missing on either side are not compared.
    """
    errors = []
    warnings = []
    sensor = dict(cal.get("sensor") or {})
    sensor.setdefault("accel_unit", cal["units"]["accel"])
    sensor.setdefault("mag_unit", cal["units"]["mag"])
    for key in sorted(board.keys()):
        if key not in sensor:
            continue
        a = sensor[key]
        b = board[key]
        same = (str(a).upper() == str(b).upper())
        if not same and _is_number(a) and _is_number(b):
            same = abs(float(a) - float(b)) <= 1e-6 * max(1.0, abs(float(a)))
        if same:
            continue
        line = "%s is %s in the calibration but %s on the board" % (key, a, b)
        if key in STRICT_SETTINGS:
            errors.append(line)
        else:
            warnings.append(line)
    return errors, warnings


# What a board needs of a calibration: the model, its units and settings, and a verdict.
# Solver records (cost history, covariances) can be tens of KB: a board's heap is not.
BOARD_KEYS = ("format", "version", "created", "units", "sensor", "accel", "mag", "R",
              "inclination_deg", "gravity", "field", "disturbance")
BOARD_QUALITY = ("verdict", "heading_error_deg", "dip_expected_deg")
BOARD_MAX_BYTES = 16384


def board_copy(cal):
    """The calibration without the host-only records, for the board's flash and heap."""
    out = {}
    for k in BOARD_KEYS:
        if k in cal:
            v = cal[k]
            if k in ("accel", "mag"):
                v = {"T": v["T"], "h": v["h"]}
            out[k] = v
    q = cal.get("quality")
    if isinstance(q, dict):
        out["quality"] = {}
        for k in BOARD_QUALITY:
            if k in q:
                out["quality"][k] = q[k]
    s = cal.get("solver")
    if isinstance(s, dict) and "method" in s:
        out["solver"] = {"method": s["method"]}
    return out
