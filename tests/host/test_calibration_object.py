"""dipcal.calibration.Calibration: the typed calibration (issue 17 §6) against the file form."""

import json

import numpy as np
import pytest

from dipcal import cli, model_np
from dipcal.calibration import Calibration
from dipcal.errors import DipcalError
from dipcal_model import calfile


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    d = tmp_path_factory.mktemp("calobj")
    assert cli.main(["simulate", "-o", str(d / "log.csv"), "--truth", str(d / "truth.json"), "--poses", "24",
                     "--seed", "3"]) == 0
    assert cli.main(["fit", str(d / "log.csv"), "-o", str(d / "cal.json"), "--dip", "54.9"]) == 0
    return d


def test_read_gives_the_file_typed_and_round_trips(fitted):
    path = str(fitted / "cal.json")
    with open(path) as fh:
        raw = json.load(fh)
    cal = Calibration.read(path)
    assert cal.accel_T.shape == (3, 3) and cal.mag_h.shape == (3,) and cal.R.shape == (3, 3)
    np.testing.assert_array_equal(cal.accel_T, np.array(raw["accel"]["T"]))
    np.testing.assert_array_equal(cal.mag_h, np.array(raw["mag"]["h"]))
    assert cal.inclination_deg == raw["inclination_deg"] and cal.units == raw["units"]
    assert not cal.has_gyro and cal.gyro_T is None
    # everything beyond the model is kept and written back: the text is the file's
    assert set(cal.extra) >= {"quality", "solver", "disturbance", "created"}
    assert json.loads(cal.to_json()) == json.loads(calfile.dumps(calfile.validate(raw)))
    assert Calibration.from_json(cal.to_json()) == cal
    with pytest.raises(ValueError):
        cal.accel_T[0, 0] = 1.0                      # read-only arrays: a value, not a state


def test_apply_agrees_with_the_numpy_model(fitted):
    cal = Calibration.read(str(fitted / "cal.json"))
    rng = np.random.default_rng(1)
    Ya, Ym = rng.normal(0, 1, (50, 3)), rng.normal(0, 0.5, (50, 3))
    F, B = cal.apply(Ya, Ym)
    F2, B2 = model_np.apply(json.loads(cal.to_json()), Ya, Ym)
    np.testing.assert_allclose(F, F2, rtol=0, atol=0)
    np.testing.assert_allclose(B, B2, rtol=0, atol=0)
    # and inverts the model: y_a = T_a f + h_a
    np.testing.assert_allclose(F @ cal.accel_T.T + cal.accel_h, Ya, atol=1e-12)


def test_gyro_rate_and_write(fitted, tmp_path):
    raw = json.loads(Calibration.read(str(fitted / "cal.json")).to_json())
    T = [[1.02, 0.01, 0.0], [0.0, 0.98, 0.005], [-0.01, 0.0, 1.01]]
    raw["gyro"] = {"T": T, "h": [1.2, -2.3, 0.7], "model": "y_g = T w + h"}
    raw["units"]["gyro"] = "dps"
    cal = Calibration.from_dict(raw)
    assert cal.has_gyro and cal.gyro_extra == {"model": "y_g = T w + h"}
    w = np.array([[30.0, -12.5, 4.0], [0.0, 0.0, 0.0]])
    y = w @ np.array(T).T + np.array([1.2, -2.3, 0.7])
    np.testing.assert_allclose(cal.rate(y), w, atol=1e-12)
    out = str(tmp_path / "g.json")
    cal.write(out)
    assert Calibration.read(out) == cal
    with pytest.raises(ValueError, match="no gyro entry"):
        Calibration.read(str(fitted / "cal.json")).rate([[0.0, 0.0, 0.0]])


def test_bad_files_are_refused_with_the_readers_reason(tmp_path):
    p = tmp_path / "bad.json"
    p.write_text('{"format": "dipcal-calibration", "version": 2}')
    with pytest.raises(DipcalError, match="bad.json"):
        Calibration.read(str(p))
    with pytest.raises(ValueError):
        Calibration.from_json("[1, 2]", "x.json")
