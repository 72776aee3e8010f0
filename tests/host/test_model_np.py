"""The numpy wrapper gives the same numbers as the shared pure-Python model."""

import numpy as np

from dipcal import model_np
from dipcal_model import calfile, model
from _calfixtures import example_cal


def test_numpy_and_pure_model_agree():
    cal = calfile.validate(example_cal())
    rng = np.random.default_rng(7)
    Ya = rng.normal(size=(50, 3))
    Ym = rng.normal(scale=0.5, size=(50, 3))
    F, B = model_np.apply(cal, Ya, Ym)
    dips = model_np.dip_deg(F, B)
    heads = model_np.heading_deg(F, B)
    pitch, roll = model_np.pitch_roll_deg(F)
    m = model.Model(cal)
    for k in range(50):
        f, b = m.apply(list(Ya[k]), list(Ym[k]))
        # The pure model stores f and b in single precision.
        np.testing.assert_allclose(F[k], list(f), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B[k], list(b), rtol=1e-6, atol=1e-6)
        assert abs(dips[k] - m.dip_deg()) < 1e-4
        dh = (heads[k] - m.heading_deg() + 180.0) % 360.0 - 180.0
        assert abs(dh) < 1e-3
        p, r = m.pitch_roll_deg()
        assert abs(pitch[k] - p) < 1e-4 and abs(roll[k] - r) < 1e-4


def test_numpy_wrapper_other_axis_and_declination():
    cal = calfile.validate(example_cal())
    Ya = np.array([[0.1, 0.2, 1.0]])
    Ym = np.array([[0.2, -0.1, -0.3]])
    F, B = model_np.apply(cal, Ya, Ym)
    m = model.Model(cal, axis=(0.0, 1.0, 0.0), declination_deg=-7.5)
    m.apply(list(Ya[0]), list(Ym[0]))
    h = model_np.heading_deg(F, B, axis=(0.0, 1.0, 0.0), declination_deg=-7.5)[0]
    assert abs((h - m.heading_deg() + 180) % 360 - 180) < 1e-3


def test_the_solver_uses_the_one_numpy_heading():
    # quality's predicted heading error is taken on model_np.heading_deg (no second copy)
    from dipcal import rotations
    from dipcal.solver import exact, quality
    rng = np.random.default_rng(3)
    C = rotations.tilted_rotations(rng, 20, 60.0)
    F = np.einsum("kji,j->ki", C, [0.0, 0.0, 1.0])
    B = np.einsum("kji,j->ki", C, [0.0, 0.6, -0.8])
    st = exact.State(np.eye(3), np.zeros(3), np.eye(3), np.eye(3), np.zeros(3), np.eye(3), 0.8, F, B)
    np.testing.assert_allclose(quality._headings(st, F, B), model_np.heading_deg(F, B), atol=1e-12)
    assert not hasattr(quality, "heading_deg")
    # the body x axis's heading of C: atan2(east, north) of C's first column
    np.testing.assert_allclose(model_np.heading_deg(F, B),
                               np.degrees(np.arctan2(C[:, 0, 0], C[:, 1, 0])) % 360.0, atol=1e-9)
