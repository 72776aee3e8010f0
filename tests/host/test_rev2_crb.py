"""The Rev2's host side: the Cramér–Rao expectation the demo prints (``simulate.heading_crb_deg``)
against the real solver's errors over many simulated sessions, the NANO33-REV2 axis map, and
the simulated boards' options."""

import numpy as np
import pytest

from dipcal import simulate, solver
from dipcal.errors import DipcalError
from dipcal.simboard import boards
from dipcal_model import axes

SD_A, SD_M, N = 0.0012, 0.006, 30      # the Rev2's declared noise; 30 BMM150 samples a pose


def _session(seed):
    rng = np.random.default_rng(seed)
    truth = simulate.make_truth(rng, sensor="NANO33-REV2", accel_range_g=4, mag_range_gauss=13)
    C = simulate.plan_orientations("12", rng)
    return truth, C


def test_crb_is_linear_in_the_noise_and_grows_with_fewer_samples():
    truth, C = _session(3)
    Ya, Ym = simulate.sensor_reading(truth, C)
    n = np.full(len(C), N, float)
    a = simulate.heading_crb_deg(truth, Ya, Ym, n, SD_A, SD_M)
    assert 0.01 < a < 1.0
    assert abs(simulate.heading_crb_deg(truth, Ya, Ym, n, 2 * SD_A, 2 * SD_M) / a - 2.0) < 1e-4
    assert abs(simulate.heading_crb_deg(truth, Ya, Ym, n / 4, SD_A, SD_M) / a - 2.0) < 1e-4
    # the magnetometer's noise dominates the heading: a quieter accelerometer helps little
    assert simulate.heading_crb_deg(truth, Ya, Ym, n, SD_A / 10, SD_M) > 0.6 * a


def test_crb_matches_the_solver_over_simulated_rev2_sessions():
    """RMS over 40 noise draws of the fitted heading error vs the bound (same poses, same truth)."""
    truth, C = _session(11)
    Ya, Ym = simulate.sensor_reading(truth, C)
    bound = simulate.heading_crb_deg(truth, Ya, Ym, np.full(len(C), N, float), SD_A, SD_M)
    sq = []
    for r in range(40):
        sim = simulate.simulate(truth, C, np.random.default_rng(500 + r), per_pose=N, noise_g=SD_A,
                                noise_gauss=SD_M, quantize=False)
        res = solver.fit(sim["Ya"], sim["Ym"], dip_deg=truth["inclination_deg"], sensor="NANO33-REV2",
                         units=("g", "gauss"), sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
        sq.append(simulate.evaluate(res.calibration, truth)["heading_rms_deg"] ** 2)
    rms = float(np.sqrt(np.mean(sq)))
    # an efficient estimator reaches the bound; 40 draws leave about +-15 % of scatter
    assert 0.75 * bound < rms < 1.35 * bound, (rms, bound)


def test_nano33_rev2_map_is_a_rotation_the_fit_can_hold():
    P = np.array(axes.axis_map("nano33-rev2"), float)
    assert np.allclose(P @ P.T, np.eye(3)) and round(np.linalg.det(P)) == 1
    assert np.allclose(P, np.eye(3))
    assert round(np.linalg.det(np.array(axes.axis_map("LSM9DS1"), float))) == -1


def test_board_options(tmp_path):
    assert boards.scenario("nano33-rev2")["board"] == "nano33-rev2"
    assert boards.scenario("nano33-rev2")["first_hold_ms"] > boards.scenario("nano33")["first_hold_ms"]
    assert boards.truth_kwargs("nano33-rev2") == {"sensor": "NANO33-REV2", "mag_range_gauss": 13}
    with pytest.raises(DipcalError, match="no such folder"):
        boards.find_drivers(str(tmp_path / "none"))
    (tmp_path / "bmi270").mkdir()
    (tmp_path / "bmi270" / "bmi270.py").write_text("# stand-in\n")
    with pytest.raises(DipcalError, match=r"no bmm150\.py there \(nor bmm150/bmm150\.py\)"):
        boards.find_drivers(str(tmp_path))
    (tmp_path / "bmm150.py").write_text("# stand-in\n")
    found = boards.find_drivers(str(tmp_path))
    assert found == {"bmi270.py": str(tmp_path / "bmi270" / "bmi270.py"), "bmm150.py": str(tmp_path / "bmm150.py")}
    assert boards.add_drivers(None, "nano33", None) is None and boards.mip_install("x", "nano33") is None


def test_held_samples_widen_the_pose_sd_the_fit_uses(tmp_path):
    """The BMM150 at 30 Hz read every 20 ms: 30 of a pose's 50 samples are new, so the loader
    scales its sd by sqrt(50/30); a sensor at or above the logger's rate is left alone."""
    from dipcal import poses
    assert abs(poses.held_factor({"mag_odr_hz": "30", "sample_ms": "20"}, "mag_odr_hz") - (50 / 30) ** 0.5) < 1e-12
    assert poses.held_factor({"mag_odr_hz": "80.0", "sample_ms": "20"}, "mag_odr_hz") == 1.0
    assert poses.held_factor({"sample_ms": "20"}, "mag_odr_hz") == 1.0
    head = ("# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\n# sample_ms: 20\n# mag_odr_hz: %s\n"
            "t_ms,pose,n,ax,ay,az,mx,my,mz,ax_sd,ay_sd,az_sd,mx_sd,my_sd,mz_sd\n"
            "100,1,50,0,0,1,0.2,0,-0.4,0.001,0.001,0.001,0.006,0.006,0.006\n")
    got = {}
    for odr in ("30", "80"):
        p = tmp_path / ("log%s.csv" % odr)
        p.write_text(head % odr)
        P = poses.load([str(p)])
        got[odr] = (float(P.sd_m[0, 0]), float(P.sd_a[0, 0]))
    assert abs(got["30"][0] - 0.006 * (50 / 30) ** 0.5) < 1e-9 and abs(got["80"][0] - 0.006) < 1e-9
    assert got["30"][1] == got["80"][1] == 0.001
