"""Disturbance thresholds for the calibration file, from the fit's residual spread.

The board flags a sample (``dipcal_device.disturb``) when one term leaves its band:

    motion     | |f| - 1 |            > accel_norm
    magnetic   | |b| - 1 |            > mag_norm
               | dip - inclination |  > dip_deg

Each threshold is ``K`` times the fit's residual RMS of that term (quality record:
``accel_norm_rms_pct``, ``mag_norm_rms_pct``, ``dip_rms_deg``), but never below a floor:
the fit's residuals are of pose means, a live sample carries the sensor's full noise
(LSM9DS1: about 0.003 g and 0.003 gauss per axis, so | |b| - 1 | of ~1 % and dip of ~0.5 deg
at one sigma) and a hand's tremor.

Example::

    from dipcal.export.disturbance import thresholds
    cal["disturbance"] = thresholds(result.quality)   # {"accel_norm": .., "mag_norm": .., "dip_deg": ..}
"""

K = 4.0
FLOOR = {"accel_norm": 0.03, "mag_norm": 0.05, "dip_deg": 3.0}


def thresholds(quality, k=K, floor=FLOOR):
    """The ``disturbance`` object of a calibration file from its ``quality`` record."""
    q = quality or {}
    spread = {"accel_norm": q.get("accel_norm_rms_pct", 0.0) / 100.0,
              "mag_norm": q.get("mag_norm_rms_pct", 0.0) / 100.0,
              "dip_deg": q.get("dip_rms_deg", 0.0)}
    return {key: round(max(k * float(spread[key]), floor[key]), 6) for key in floor}
