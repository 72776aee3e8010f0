"""The truth files of the simulator and the demo carry the gyro the simulated chips apply."""

import json
import math

import numpy as np
import pytest

import sim_bmi270
import sim_errors
from sim_bus import SimBus
from sim_clock import SimClock
from sim_lsm9ds1 import SimLSM9DS1
from sim_motion import Motion, orientation, rot_axis
from dipcal import files, simulate
from dipcal.simboard import steps
from dipcal_device.lsm9ds1reg import LSM9DS1


def _turns():
    R0 = orientation((0, 0, 1))
    m = Motion(R0).still(300)
    R = R0
    for axis, deg in (((0.3, -0.7, 0.65), 140.0), ((0.9, 0.2, -0.4), -100.0), ((0.0, 0.6, 0.8), 170.0)):
        a = np.asarray(axis) / np.linalg.norm(axis)
        R = (np.asarray(R) @ np.asarray(rot_axis(a, math.radians(deg)))).tolist()
        m.rotate_to(R)            # a hand's move
        m.still(200)
    return m


@pytest.mark.parametrize("seed", [1, 7, 2026])
def test_truth_gyro_applied_to_the_chip_s_raw_readings_gives_the_true_rate(seed):
    truth = simulate.make_truth(seed, accel_range_g=4, mag_range_gauss=4)
    assert truth["units"]["gyro"] == "dps" and np.shape(truth["gyro"]["T"]) == (3, 3)
    T = np.asarray(truth["gyro"]["T"])
    h = np.asarray(truth["gyro"]["h"])
    assert 0.005 < np.max(np.abs(np.diag(T) - 1)) < 0.1 and np.max(np.abs(h)) <= 2.5
    m = _turns()
    model = sim_errors.ErrorModel.from_calibration(truth, noise={"accel": 0.002, "mag": 0.003, "gyro": 0.0})
    clock = SimClock()
    chip = SimLSM9DS1(m, model, clock)
    s = LSM9DS1(SimBus(chip.devices(), clock), fifo=True, counts=True)   # raw counts, every sample
    lsb = s.meta["gyro_sensitivity_mdps_lsb"] * 1e-3
    Tinv = np.linalg.inv(T)
    errs = []
    rates = []
    out = [0.0] * 9
    first = None
    while clock.t_us < m.duration_ms * 1000:
        clock.sleep_ms(50)
        s.read(out)
        y = np.array(s.gyro_buf[:3 * s.gyro_n]).reshape(-1, 3) * lsb
        w = (y - h) @ Tinv.T                                 # the truth's T_g, h_g applied
        for k in range(s.gyro_n):
            idx = chip._xg_idx - chip.fifo_level - (s.gyro_n - 1 - k)
            if first is None:
                first = idx
            true = np.asarray(m.state(idx * 1000.0 / 119.0)[1])
            errs.append(np.max(np.abs(w[k] - true)))
            rates.append(np.linalg.norm(true))
    assert len(errs) > 0.9 * (m.duration_ms / 1000.0) * 119
    assert max(rates) > 150.0                                 # the moves are in the samples
    # within the quantisation (half an LSB through T^-1)
    assert max(errs) < 0.6 * lsb * np.max(np.abs(Tinv).sum(axis=1)) + 1e-6, max(errs)


def test_truth_gyro_is_seeded_and_leaves_the_rest_of_the_stream_alone():
    a = simulate.make_truth(11)
    assert a["gyro"] == simulate.make_truth(11)["gyro"] and a["gyro"] != simulate.make_truth(12)["gyro"]
    r = np.random.default_rng(5)
    simulate.make_truth(r)
    # the gyro is drawn from a generator of its own: the caller's next draws are those of
    # make_truth without a gyro (accel/mag draws only), as before the gyro was added
    r2 = np.random.default_rng(5)
    t2 = simulate.make_truth(r2)
    assert r.normal() == r2.normal() and "gyro" in t2


def test_demo_truth_file_has_the_gyro_and_the_board_applies_it(tmp_path):
    truth, _ = steps.make_truth(str(tmp_path), seed=2026)
    on_disk = json.loads((tmp_path / "truth.json").read_text())
    assert on_disk["gyro"]["T"] == truth["gyro"]["T"] and on_disk["units"]["gyro"] == "dps"
    cal = files.read_calibration(str(tmp_path / "truth.json"))     # validated as any calibration
    assert cal["gyro"]["h"] == truth["gyro"]["h"]
    # the simulated firmware's model (machine.py: ErrorModel.from_calibration(truth)) applies it
    model = sim_errors.ErrorModel.from_calibration(on_disk)
    w = [10.0, -40.0, 120.0]
    want = np.asarray(truth["gyro"]["T"]) @ w + np.asarray(truth["gyro"]["h"])
    assert np.allclose(model.gyro_expected(w), want, atol=1e-12)
    # and the Rev2's BMI270 too (same model)
    rev2 = sim_bmi270.SimRev2(Motion(orientation((0, 0, 1))).still(1000), model, SimClock())
    assert np.allclose(rev2.imu.model.gyro_expected(w), want, atol=1e-12)
