"""Calibration dicts for the portable tests (a plausible LSM9DS1 calibration)."""

import math


def identity3():
    return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def rot_zyx(yaw_deg, pitch_deg, roll_deg):
    """Rotation matrix (rows) Rz(yaw) Ry(pitch) Rx(roll)."""
    y = math.radians(yaw_deg)
    p = math.radians(pitch_deg)
    r = math.radians(roll_deg)
    cy, sy = math.cos(y), math.sin(y)
    cp, sp = math.cos(p), math.sin(p)
    cr, sr = math.cos(r), math.sin(r)
    return [[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr]]


def example_cal():
    """A calibration with real-looking errors, reflected magnetometer X and 3 deg misalignment."""
    return {
        "format": "dipcal-calibration",
        "version": 1,
        "units": {"accel": "g", "mag": "gauss"},
        "sensor": {"name": "LSM9DS1", "accel_range_g": 2, "mag_range_gauss": 4},
        "accel": {"T": [[1.012, 0.004, -0.003], [0.0, 0.991, 0.006], [0.0, 0.0, 1.004]],
                  "h": [0.021, -0.013, 0.034]},
        "mag": {"T": [[-0.47, 0.012, -0.008], [-0.012, 0.452, 0.01], [0.008, 0.01, 0.461]],
                "h": [0.13, -0.22, 0.05]},
        "R": rot_zyx(2.0, -1.5, 1.0),
        "inclination_deg": 54.6,
        "gravity": 1.0,
        "field": 0.46,
    }


def copy_cal(cal):
    out = {}
    for k in cal:
        v = cal[k]
        if isinstance(v, dict):
            v = copy_cal(v)
        elif isinstance(v, list):
            v = [list(r) if isinstance(r, list) else r for r in v]
        out[k] = v
    return out


# A gyro of the size the broad-dev boards show: ~2 % scale, ~0.5 % cross-axis, dps bias.
GYRO_T = [[1.0185, 0.0077, 0.0023], [0.0021, 1.0281, 0.0003], [-0.0088, 0.0039, 0.9955]]
GYRO_H = [1.2, -2.3, 0.7]


def gyro_cal(unit="dps"):
    """example_cal() with a ``gyro`` entry (y_g = T w + h) in ``unit``."""
    cal = example_cal()
    cal["units"]["gyro"] = unit
    cal["gyro"] = {"T": [list(r) for r in GYRO_T], "h": list(GYRO_H)}
    return cal
