"""The register simulator's truth follows the calibration file's convention exactly (portable)."""

from _mptest import assert_close
from _calfixtures import example_cal, rot_zyx
import _simkit as sim
from dipcal_model import calfile, model
from dipcal_model.linalg3 import mat_vec, transpose3


def test_truth_from_a_calibration_file_inverts_with_the_shared_model():
    cal = calfile.validate(example_cal())   # reflected mag X, 3 deg misalignment, dip 54.6
    truth = sim.ErrorModel.from_calibration(cal)
    m = model.Model(cal)
    for yaw, pitch, roll in ((0, 0, 0), (70, 20, -10), (200, -40, 160), (310, 80, 30)):
        C = rot_zyx(yaw, pitch, roll)          # body -> world (x east, y north, z up)
        ya, ym = truth.expected(C)
        f, b = m.apply(ya, ym)
        assert_close(list(f), mat_vec(transpose3(C), sim.G_WORLD), 2e-6, "f")
        assert_close(m.magnitudes(), [1.0, 1.0], 2e-6, "|f|, |b|")
        assert_close(m.dip_deg(), cal["inclination_deg"], 1e-3, "dip")
