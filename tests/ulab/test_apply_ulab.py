"""ulab batch apply: same numbers as the per-sample pure path (runs under real ulab)."""

from _mptest import SkipTest, assert_close, check, raises
from _calfixtures import example_cal, gyro_cal
from dipcal_model import calfile

try:
    from ulab import numpy as np
except ImportError:
    np = None

ACC = [[0.02, -0.01, 1.03], [1.01, 0.03, 0.05], [-0.3, 0.7, -0.6], [0.0, -1.0, 0.02]]
MAG = [[0.32, -0.1, -0.35], [0.1, 0.2, -0.4], [-0.2, -0.3, 0.1], [0.05, 0.4, 0.3]]


def _need_ulab():
    if np is None:
        raise SkipTest("ulab not available on this interpreter")


def test_batch_matches_pure_path():
    _need_ulab()
    from dipcal_device.apply import Calibrator
    c = Calibrator(calfile.validate(example_cal()))
    check(c.has_ulab(), "ulab imported but the Calibrator did not use it")
    F, B = c.apply_batch(ACC, MAG)
    check(F.shape == (4, 3) and B.shape == (4, 3), "shapes %r %r", F.shape, B.shape)
    dips = c.dips_deg(F, B)
    for k in range(len(ACC)):
        f, b = c.apply(ACC[k], MAG[k])
        assert_close([F[k, i] for i in range(3)], list(f), 1e-6, "F row %d" % k)
        assert_close([B[k, i] for i in range(3)], list(b), 1e-6, "B row %d" % k)
        assert_close(dips[k], c.dip_deg(), 1e-4, "dip row %d" % k)


def test_batch_accepts_ndarrays_and_checks_shapes():
    _need_ulab()
    from dipcal_device.apply import Calibrator
    c = Calibrator(calfile.validate(example_cal()))
    F, _ = c.apply_batch(np.array(ACC), np.array(MAG))
    check(F.shape == (4, 3), F.shape)
    e = raises(ValueError, c.apply_batch, ACC, MAG[:3])
    check("N x 3" in str(e), "%s", e)


GYRO = [[1.2, -2.3, 0.7], [31.5, -15.0, 4.6], [-180.0, 95.0, 200.0], [0.0, 0.0, 0.0]]


def test_rate_batch_matches_pure_rate():
    _need_ulab()
    from dipcal_device.apply import Calibrator
    c = Calibrator(calfile.validate(gyro_cal()))
    W = c.rate_batch(GYRO)
    check(W.shape == (4, 3), "shape %r", W.shape)
    for k in range(len(GYRO)):
        w = c.rate(GYRO[k])
        assert_close([W[k, i] for i in range(3)], list(w), 1e-4, "W row %d" % k)
    assert_close([W[0, i] for i in range(3)], [0.0, 0.0, 0.0], 1e-5, "the bias reads as zero rate")
    e = raises(ValueError, c.rate_batch, [[1.0, 2.0]])
    check("N x 3" in str(e), "%s", e)
    e = raises(ValueError, Calibrator(calfile.validate(example_cal())).rate_batch, GYRO)
    check("no gyro entry" in str(e), "%s", e)
