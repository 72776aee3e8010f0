"""Sensor settings of a calibration against a board's: what ``dipcal push`` refuses and
the on-board self-check reports (re-exported by dipcal_model.calfile).

Example::

    from dipcal_model import settings
    errors, warnings = settings.settings_mismatch(cal, settings.sensor_from_meta(log.meta))
"""

import math

G0 = 9.80665  # standard gravity: m/s2 per g (the one definition; the host's dipcal.readings takes it)


def _finite(x):
    return not (math.isnan(x) or math.isinf(x))


def _is_number(x):
    return (isinstance(x, (int, float)) and not isinstance(x, bool))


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
