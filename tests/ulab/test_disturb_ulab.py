"""Per-row disturbance flags of the ulab batch path agree with the per-sample State,
on simulated clean, shaken and magnet-disturbed samples (runs under real ulab)."""

import math

from _mptest import check, SkipTest
from _calfixtures import example_cal
from dipcal_device import disturb
from dipcal_model import calfile
import _simkit as sim
from dipcal_model.linalg3 import norm

try:
    from ulab import numpy as np
except ImportError:
    np = None


def test_batch_flags_match_per_sample_flags():
    if np is None:
        raise SkipTest("ulab not available on this interpreter")
    from dipcal_device.apply import Calibrator
    c0 = example_cal()
    c0["disturbance"] = {"accel_norm": 0.03, "mag_norm": 0.05, "dip_deg": 3.0}
    cal = calfile.validate(c0)
    c = Calibrator(cal)
    m = sim.ErrorModel.from_calibration(cal, seed=7)
    rng = sim.Rng(9)
    acc, mag, want = [], [], []
    for i in range(48):
        v = [rng.gauss(), rng.gauss(), rng.gauss()]
        s = norm(v)
        R = sim.rot_axis([x / s for x in v], 2.0 * math.pi * rng.uniform())
        kind = i % 4           # 0 clean, 1 shaken, 2 magnet, 3 both
        f_true, _ = m.true_f_m(R)
        extra = [0.3 * x for x in f_true] if kind in (1, 3) else (0.0, 0.0, 0.0)   # a bounce
        dist = (0.06, -0.05, 0.06) if kind in (2, 3) else None
        a, _ = m.accel_gyro(R, (0.0, 0.0, 0.0), extra)
        b = m.mag(R, dist)
        acc.append(a)
        mag.append(b)
        c.apply(a, b)
        flags = c.disturbed()
        check(flags == kind, "row %d: per-sample flags %d, simulated %d", i, flags, kind)
        want.append(flags)
    F, B = c.apply_batch(acc, mag)
    got = c.disturbed_batch(F, B)
    check(len(got) == len(want), (len(got), len(want)))
    for i in range(len(want)):
        check(int(got[i]) == want[i], "row %d: batch %r, per sample %d", i, got[i], want[i])
