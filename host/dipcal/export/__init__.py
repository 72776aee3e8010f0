"""Calibrations for firmware that is not dipcal's: one internal form, one writer per target.

Every target is generated from the same precomputed inverse model (``LinearForm``)::

    f = A (y_a - h_a)      specific force, accel axes, |f| = 1 at rest (points up)
    b = B (y_m - h_m)      field direction in accel axes, |b| = 1; B = R T_m^-1 (alignment folded in)

``A`` and ``B`` come from ``dipcal_model.model.coefficients``, the very numbers
``dipcal_device.apply.Calibrator`` applies on the board.

Example::

    from dipcal import export, files
    cal = files.read_calibration("calibration.json")
    out = export.render(cal, "c", source="calibration.json")
    out.text        # the file's contents
    out.dropped     # what the target cannot carry (printed by `dipcal export`)
"""

import importlib

from dipcal import readings
from dipcal_model import model

# target -> (module, default file name, one-line description)
TARGETS = {
    "c": ("dipcal.export.c_header", "dipcal_calibration.h",
          "one C99 header: dipcal_apply, dipcal_heading_deg, dipcal_dip_deg, dipcal_pitch_roll_deg"),
    "micropython": ("dipcal.export.micropython", "dipcal_cal.py",
                    "one self-contained MicroPython module (apply, heading_deg, dip_deg, pitch_roll_deg)"),
    "mag_cal": ("dipcal.export.mag_cal", "mag_cal.json",
                "the JSON that circuitpython-mag-cal's Calibration.from_dict loads"),
}

# What no target carries: the host's records of how the fit went.
HOST_RECORDS = ("quality", "solver")


class LinearForm:
    """The calibration as two affine maps (plain floats, rows), plus what describes them."""

    def __init__(self, cal, source="calibration"):
        c = model.coefficients(cal)
        self.A = [[c[4 * r], c[4 * r + 1], c[4 * r + 2]] for r in range(3)]
        self.a0 = [c[4 * r + 3] for r in range(3)]                 # A h_a
        self.B = [[c[12 + 4 * r], c[13 + 4 * r], c[14 + 4 * r]] for r in range(3)]
        self.b0 = [c[12 + 4 * r + 3] for r in range(3)]            # B h_m
        self.coefficients = c                                      # model's packed 24 floats
        self.h_a = [float(x) for x in cal["accel"]["h"]]
        self.h_m = [float(x) for x in cal["mag"]["h"]]
        self.units = dict(cal["units"])
        self.sensor = dict(cal.get("sensor") or {})
        self.inclination_deg = float(cal["inclination_deg"])
        self.gravity = cal.get("gravity")
        self.field = cal.get("field")
        self.created = cal.get("created")
        self.disturbance = cal.get("disturbance")
        q = cal.get("quality") or {}
        self.verdict = q.get("verdict")
        self.heading_error_deg = q.get("heading_error_deg")
        self.source = source

    def per_lsb(self):
        """(accel units per count, mag units per count) from the LSM9DS1 datasheet table for
        the recorded ranges, as ``dipcal_device.lsm9ds1reg`` converts them; None where unknown."""
        from dipcal_device import lsm9ds1reg as sensors
        out = []
        for unit, key, table, scale in (
                (self.units["accel"], "accel_range_g", sensors.ACCEL_FS, {"g": 1e-3, "m/s2": readings.G0 * 1e-3}),
                (self.units["mag"], "mag_range_gauss", sensors.MAG_FS, {"gauss": 1e-3, "uT": 0.1})):
            if unit == "counts":
                out.append(1.0)
                continue
            rng = self.sensor.get(key)
            sens = None
            if str(self.sensor.get("name", "")).upper() == "LSM9DS1" and rng is not None:
                for fs, s in table:
                    if fs == rng:
                        sens = s * scale[unit]
            out.append(sens)
        return tuple(out)

    def describe(self):
        """Lines saying what the numbers mean (used as comments by the text targets)."""
        s = self.sensor
        lines = ["made by dipcal from %s%s" % (self.source, " (fit %s)" % self.created if self.created else ""),
                 "sensor %s, accel range %s g, mag range %s gauss" % (
                     s.get("name", "unknown"), s.get("accel_range_g", "?"), s.get("mag_range_gauss", "?")),
                 "input units: accel %s, mag %s (as the calibration's log was recorded)" % (
                     self.units["accel"], self.units["mag"]),
                 "f = A (y_a - h_a): specific force in accel axes, |f| = 1 at rest, points up",
                 "b = B (y_m - h_m): field direction in accel axes, |b| = 1 (alignment folded into B)",
                 "fitted dip %.3f deg (WMM sign: + when the field points down)" % self.inclination_deg]
        if self.verdict:
            lines.append("fit verdict: %s; predicted heading error %s deg" % (
                self.verdict, "%.2f" % self.heading_error_deg if self.heading_error_deg is not None else "?"))
        return lines


class Export:
    """One rendered target: ``text`` to write, ``dropped`` (what it cannot hold), ``kept``."""

    def __init__(self, target, text, kept, dropped):
        self.target = target
        self.text = text
        self.kept = kept
        self.dropped = dropped


# What each top-level key of a calibration is, for the "drops" line.
_KEY_TEXT = {"format": "format name", "version": "format version", "created": "created (when it was fitted)",
             "units": "units", "sensor": "sensor settings", "disturbance": "disturbance thresholds",
             "gravity": "gravity magnitude", "field": "field magnitude", "inclination_deg": "fitted dip"}
# The keys every target carries, as numbers: the model itself.
MODEL_KEYS = ("accel", "mag", "R", "inclination_deg")


def dropped(cal, keys, sensor_keys=None):
    """Exactly what a target that carries the top-level ``keys`` (and, of ``sensor``, the
    ``sensor_keys``; None: all of it) leaves out of ``cal``: host records, other known keys,
    and any extra key the file has, by name."""
    keys = set(keys) | set(MODEL_KEYS)
    out = []
    for k in sorted(cal, key=lambda k: (k in HOST_RECORDS, k)):
        if k in keys:
            continue
        if k in HOST_RECORDS:
            out.append("%s record (host-only: how the fit went)" % k)
        elif k in _KEY_TEXT:
            out.append(_KEY_TEXT[k])
        else:
            out.append("extra key %r (not dipcal's)" % k)
    if "sensor" in keys and sensor_keys is not None and isinstance(cal.get("sensor"), dict):
        extra = sorted(k for k in cal["sensor"] if k not in sensor_keys)
        if extra:
            out.append("sensor settings %s" % ", ".join(extra))
    return out


def render(cal, target, source="calibration", **options):
    """Render a validated calibration for ``target`` (a key of TARGETS); ``options`` go to the
    target (``module=`` for micropython: the name its docstring imports)."""
    if target not in TARGETS:
        raise ValueError("unknown export target %r; choose one of %s" % (target, ", ".join(TARGETS)))
    mod = importlib.import_module(TARGETS[target][0])
    return mod.render(LinearForm(cal, source), cal, **options)


def fmt(x):
    """A float as text that reads back to the same double (repr) and is valid C and Python."""
    s = repr(float(x))
    if "e" not in s and "." not in s and "inf" not in s and "nan" not in s:
        s += ".0"
    return s
