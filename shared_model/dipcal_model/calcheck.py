"""Reading a ``dipcal-calibration`` file: the one rule the host and the board both apply.

``loads`` takes the file's bytes (or text), refuses what is not a calibration with a
one-line ValueError naming the file and the fix, and returns the validated dict.  The
JSON rule is stricter than either ``json`` module (they differ between CPython and
MicroPython): UTF-8 only, no control bytes (NUL padding, erased flash), no trailing
commas, no duplicate keys, nesting at most MAX_DEPTH.  ``dipcal_model.calfile`` (host)
re-exports these; on the board ``dipcal_device.store`` imports this module only while it
reads a file.

Example::

    from dipcal_model import calcheck
    cal = calcheck.loads(open("calibration.json", "rb").read(), "calibration.json")
"""

import json
import math

from dipcal_model.linalg3 import det3, frobenius, inv3, orthonormality_error

FORMAT = "dipcal-calibration"
VERSION = 1
ACCEL_UNITS = ("g", "m/s2", "counts")
MAG_UNITS = ("gauss", "uT", "counts")
GYRO_UNITS = ("dps", "rad/s")  # the calibrated rate comes out in the same unit
R_TOL = 1e-4  # |R R^T - I|: files carry ~1e-9; allows single-precision round trips
SINGULAR_TOL = 1e-7  # |det T| / |T|_F^3 below this is a singular model
MAX_DEPTH = 16  # a calibration nests 4 deep; host solver records a few more
BOARD_MAX_BYTES = 16384
# The largest calibration file a reader takes; the host's writer keeps every file under it
# (dipcal.files.write_calibration trims the solver's records), so no fit fails its read-back.
MAX_FILE_BYTES = BOARD_MAX_BYTES * 16
# What a board keeps of a calibration (solver records can be tens of KB).
BOARD_KEYS = ("format", "version", "created", "units", "sensor", "accel", "mag", "gyro", "R",
              "inclination_deg", "gravity", "field", "disturbance")
MODEL_SECTIONS = ("accel", "mag", "gyro")  # {"T": 3x3, "h": 3} each; gyro optional
BOARD_QUALITY = ("verdict", "heading_error_deg", "dip_expected_deg")
DISTURBANCE_KEYS = ("accel_norm", "mag_norm", "dip_deg")

_FIX = "; re-run `dipcal fit` to make a new file"


def _fail(source, msg):
    raise ValueError("%s: %s" % (source, msg))


def _describe(v):
    if isinstance(v, list):
        return "a list of %d" % len(v)
    if isinstance(v, dict):
        return "an object"
    return repr(v)[:40]


def _finite(x):
    return not (math.isnan(x) or math.isinf(x))


def _number(source, name, x):
    if not isinstance(x, (int, float)) or isinstance(x, bool):
        _fail(source, "%s must be a number, got %s%s" % (name, _describe(x), _FIX))
    try:
        x = float(x)
    except OverflowError:  # a 400-digit integer
        _fail(source, "%s is too large for a float%s" % (name, _FIX))
    if not _finite(x):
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
        if not isinstance(M[r], list) or len(M[r]) != 3:
            _fail(source, "%s row %d must have 3 numbers, got %s%s" % (name, r, _describe(M[r]), _FIX))
        rows.append(_vector3(source, "%s[%d]" % (name, r), M[r]))
    return rows


def _section(source, cal, key):
    s = cal.get(key)
    if not isinstance(s, dict):
        _fail(source, "missing object %r with 'T' (3x3) and 'h' (3)%s" % (key, _FIX))
    T = _matrix3(source, key + ".T", s.get("T"))
    h = _vector3(source, key + ".h", s.get("h"))
    f = frobenius(T)
    f3 = f * f * f
    d = det3(T)
    if not _finite(f3) or not _finite(d):
        _fail(source, "%s.T has entries so large that its inverse is not representable%s" % (key, _FIX))
    if f == 0.0 or abs(d) < SINGULAR_TOL * f3:
        _fail(source, "%s.T is singular (det %.3g): the sensor model cannot be inverted%s" % (key, d, _FIX))
    # gyro: det < 0 is allowed (a gyro die with a reflected axis against the accelerometer's)
    if key == "accel" and d < 0:
        _fail(source, "accel.T has det %.3g < 0: no accelerometer is reflected (the axis flip "
                      "of a sensor belongs in mag.T)%s" % (d, _FIX))
    for row in inv3(T):
        for x in row:
            if not _finite(x):
                _fail(source, "%s.T cannot be inverted in floating point%s" % (key, _FIX))
    out = dict(s)
    out["T"] = T
    out["h"] = h
    return out


def _gyro(source, cal, out):
    """The optional ``gyro`` entry (y_g = T w + h, w in accel axes, in units.gyro) and its
    standard errors (quality.std_errors gyro_T, gyro_h); fills ``out``."""
    units = out["units"]
    ug = units.get("gyro")
    if "gyro" in cal:
        g = _section(source, cal, "gyro")
        gu = g.get("unit")  # outside tools write the unit inside the entry
        if ug is None:
            ug = gu
        elif gu is not None and gu != ug:
            _fail(source, "gyro.unit %s disagrees with units.gyro %s; keep one of them%s"
                  % (_describe(gu), _describe(ug), _FIX))
        if ug is None:
            _fail(source, "gyro has no unit: add units.gyro, one of %s" % ", ".join(GYRO_UNITS))
        out["gyro"] = g
        units["gyro"] = ug
    if ug is not None and ug not in GYRO_UNITS:
        _fail(source, "units.gyro is %s; must be one of %s" % (_describe(ug), ", ".join(GYRO_UNITS)))
    q = cal.get("quality")
    se = q.get("std_errors") if isinstance(q, dict) else None
    if not isinstance(se, dict):
        return
    for key in ("gyro_T", "gyro_h"):
        if key not in se:
            continue
        name = "quality.std_errors." + key
        if "gyro" not in cal:
            _fail(source, "%s without a gyro entry%s" % (name, _FIX))
        rows = _matrix3(source, name, se[key]) if key == "gyro_T" else [_vector3(source, name, se[key])]
        for row in rows:
            for x in row:
                if x < 0:
                    _fail(source, "%s has a negative standard error %r%s" % (name, x, _FIX))


def _bounded(v, depth):
    if depth > MAX_DEPTH:
        return False
    if isinstance(v, dict):
        v = list(v.values())
    if isinstance(v, (list, tuple)):
        for x in v:
            if not _bounded(x, depth + 1):
                return False
    return True


def validate(cal, source="calibration"):
    """Check a decoded calibration dict; return a normalized copy or raise ValueError.

    Every message names ``source`` and the field, and says how to fix it.
    """
    if not isinstance(cal, dict):
        _fail(source, "not a calibration: expected a JSON object, got %s" % _describe(cal))
    fmt = cal.get("format")
    if fmt != FORMAT:
        _fail(source, "not a dipcal calibration (format is %s, expected %r); "
                      "make one with `dipcal fit`" % (_describe(fmt), FORMAT))
    ver = cal.get("version")
    try:
        ok = isinstance(ver, (int, float)) and not isinstance(ver, bool) and _finite(float(ver)) \
            and int(ver) == ver
    except OverflowError:
        ok = False
    if not ok:
        _fail(source, "version must be an integer, got %s%s" % (_describe(ver), _FIX))
    if ver > VERSION:
        _fail(source, "format version %d is newer than this dipcal understands (%d); "
                      "upgrade dipcal on this side" % (ver, VERSION))
    if ver < 1:
        _fail(source, "unknown format version %r%s" % (ver, _FIX))
    if not _bounded(cal, 1):
        _fail(source, "nested more than %d deep: not a calibration%s" % (MAX_DEPTH, _FIX))
    units = cal.get("units")
    if not isinstance(units, dict):
        _fail(source, "missing 'units' object with 'accel' and 'mag'%s" % _FIX)
    ua = units.get("accel")
    um = units.get("mag")
    if ua not in ACCEL_UNITS:
        _fail(source, "units.accel is %s; must be one of %s" % (_describe(ua), ", ".join(ACCEL_UNITS)))
    if um not in MAG_UNITS:
        _fail(source, "units.mag is %s; must be one of %s" % (_describe(um), ", ".join(MAG_UNITS)))
    out = dict(cal)
    out["version"] = int(ver)
    out["units"] = dict(units)
    out["accel"] = _section(source, cal, "accel")
    out["mag"] = _section(source, cal, "mag")
    _gyro(source, cal, out)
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
        if cal.get(key) is not None:
            v = _number(source, key, cal[key])
            if v <= 0:
                _fail(source, "%s must be positive, got %r%s" % (key, v, _FIX))
            out[key] = v
    for key in ("sensor", "disturbance"):
        if cal.get(key) is not None and not isinstance(cal[key], dict):
            _fail(source, "%s must be an object, got %s%s" % (key, _describe(cal[key]), _FIX))
    dist = cal.get("disturbance")
    if dist is not None:
        d = {}
        for key in dist:
            if key not in DISTURBANCE_KEYS:
                _fail(source, "disturbance.%s is not one of %s%s" % (key, ", ".join(DISTURBANCE_KEYS), _FIX))
        for key in DISTURBANCE_KEYS:
            # all three, each > 0: a zero threshold would flag every sample
            v = _number(source, "disturbance." + key, dist.get(key))
            if v <= 0:
                _fail(source, "disturbance.%s must be positive, got %r%s" % (key, v, _FIX))
            d[key] = v
        out["disturbance"] = d
    return out


def _bad(source, what, i):
    _fail(source, "not valid JSON (%s at byte %d); push the calibration again with "
                  "`dipcal push`, or re-run `dipcal fit`" % (what, i))


_NUM = b"0123456789"


def _number_ok(t):
    """Strict JSON number: -?(0|[1-9][0-9]*)(.[0-9]+)?([eE][+-]?[0-9]+)?"""
    i = 0
    n = len(t)
    if i < n and t[i] == 0x2D:
        i += 1
    if i >= n or t[i] not in _NUM:
        return False
    if t[i] == 0x30:
        i += 1
    else:
        while i < n and t[i] in _NUM:
            i += 1
    if i < n and t[i] == 0x2E:
        i += 1
        if i >= n or t[i] not in _NUM:
            return False
        while i < n and t[i] in _NUM:
            i += 1
    if i < n and t[i] in b"eE":
        i += 1
        if i < n and t[i] in b"+-":
            i += 1
        if i >= n or t[i] not in _NUM:
            return False
        while i < n and t[i] in _NUM:
            i += 1
    return i == n


def scan(data, source="calibration"):
    """Apply the JSON rule to ``data`` (bytes); return it decoded as text, or ValueError.

    Strict RFC 8259 grammar (MicroPython's json accepts missing commas, leading zeros
    and stray colons; CPython's accepts NaN): no trailing commas, no duplicate keys in
    an object, no control bytes, nesting at most MAX_DEPTH.
    """
    try:
        text = data.decode("utf-8")
    except UnicodeError:
        _fail(source, "not UTF-8 text (an erased or damaged flash reads 0xFF); push the "
                      "calibration again with `dipcal push`")
    # state: 0 value, 1 key or '}', 2 key (after ','), 3 ':', 4 ',' or end, 5 value or ']',
    # 6 value (after ',' in an array), 7 done
    state = 0
    stack = []  # per open bracket: list of keys (object) or None (array)
    i = 0
    n = len(data)
    while i < n:
        b = data[i]
        if b == 0x20 or b == 0x0A or b == 0x0D or b == 0x09:
            i += 1
            continue
        if b < 0x20:
            _fail(source, "not valid JSON (control byte 0x%02x at byte %d: padding or a damaged "
                          "file); push the calibration again with `dipcal push`" % (b, i))
        if b == 0x22:  # a string
            j = i + 1
            while True:
                if j >= n:
                    _bad(source, "unterminated string", i)
                c = data[j]
                if c == 0x22:
                    break
                if c < 0x20:
                    _bad(source, "control byte 0x%02x in a string" % c, j)
                if c == 0x5C:
                    e = data[j + 1] if j + 1 < n else 0
                    if e == 0x75:  # \uXXXX
                        h = data[j + 2:j + 6]
                        if len(h) != 4 or [x for x in h if x not in b"0123456789abcdefABCDEF"]:
                            _bad(source, "bad \\u escape", j)
                        j += 6
                        continue
                    if e not in b'"\\/bfnrt':
                        _bad(source, "bad escape", j)
                    j += 2
                    continue
                j += 1
            if state == 1 or state == 2:
                k = data[i + 1:j]
                if k in stack[-1]:
                    _fail(source, "key %s appears twice in one object: a calibration is a "
                                  "contract; remove one%s" % (k.decode("utf-8"), _FIX))
                stack[-1].append(k)
                state = 3
            elif state == 0 or state == 5 or state == 6:
                state = 4 if stack else 7
            else:
                _bad(source, "unexpected string", i)
            i = j + 1
            continue
        if b == 0x7B or b == 0x5B:  # { [
            if not (state == 0 or state == 5 or state == 6):
                _bad(source, "unexpected '%s'" % chr(b), i)
            if len(stack) >= MAX_DEPTH:
                _fail(source, "JSON nested more than %d deep: not a calibration%s" % (MAX_DEPTH, _FIX))
            stack.append([] if b == 0x7B else None)
            state = 1 if b == 0x7B else 5
        elif b == 0x7D or b == 0x5D:  # } ]
            obj = b == 0x7D
            if state == 2 or state == 6:
                _bad(source, "trailing comma", i)
            if not stack or (stack[-1] is not None) != obj or not (state == 4 or state == (1 if obj else 5)):
                _bad(source, "unexpected '%s'" % chr(b), i)
            stack.pop()
            state = 4 if stack else 7
        elif b == 0x3A:  # :
            if state != 3:
                _bad(source, "unexpected ':'", i)
            state = 0
        elif b == 0x2C:  # ,
            if state != 4:
                _bad(source, "unexpected ','", i)
            state = 2 if stack[-1] is not None else 6
        else:  # a number or a literal, up to the next delimiter
            j = i
            while j < n and data[j] not in b' \t\r\n,:[]{}"':
                j += 1
            t = data[i:j]
            if not (state == 0 or state == 5 or state == 6):
                _bad(source, "unexpected value", i)
            if t != b"true" and t != b"false" and t != b"null" and not _number_ok(t):
                _bad(source, "%r is not a JSON value" % t.decode("utf-8")[:20], i)
            state = 4 if stack else 7
            i = j
            continue
        i += 1
    if state != 7:
        _bad(source, "the text ends early", n)
    return text


def loads(data, source="calibration"):
    """Parse and validate calibration JSON (bytes or text) under the one rule."""
    if isinstance(data, str):
        data = data.encode("utf-8")
    if len(data) > MAX_FILE_BYTES:
        _fail(source, "%d bytes is far too large for a calibration" % len(data))
    if data[:3] == b"\xef\xbb\xbf":
        data = data[3:]  # a byte-order mark from a Windows editor
    text = scan(data, source)
    try:
        cal = json.loads(text)
    except ValueError as e:
        _fail(source, "not valid JSON (%s); is this the file `dipcal fit -o` wrote?" % (e,))
    except RuntimeError:  # RecursionError
        _fail(source, "JSON nested too deeply to be a calibration")
    return validate(cal, source)


def board_copy(cal):
    """The calibration without the host-only records, for the board's flash and heap."""
    out = {}
    for k in BOARD_KEYS:
        if k in cal:
            v = cal[k]
            if k in MODEL_SECTIONS:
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
