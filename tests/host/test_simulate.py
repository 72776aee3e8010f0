"""The simulator: plans, the truth model, the log it writes."""

import numpy as np
import pytest

from dipcal import model_np, simulate as S
from dipcal.solver import gauge, init
from dipcal_model import axes, calfile, logfile


def test_plans_are_the_boards_plans():
    from dipcal_device import plans
    rng = np.random.default_rng(0)
    for name in ("12", "24"):
        targets = plans.get(name).targets
        C = S.plan_orientations(name, rng, hand_error_deg=0.0)
        assert len(C) == len(targets) == int(name)
        # the simulated session follows the prompts a user gets on the board
        assert S.plan_labels(name) == [t.prompt(i + 1, len(targets)) for i, t in enumerate(targets)]
        for R, t in zip(C, targets):
            np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
            assert np.linalg.det(R) > 0
            # the accelerometer reads t.up at rest: body t.up points to the zenith
            np.testing.assert_allclose(R @ np.asarray(t.up), [0, 0, 1], atol=1e-12)
            # the named horizontal axis points away / left / toward / right (user facing north)
            ref = R @ np.eye(3)["XYZ".index(t.ref_axis)]
            np.testing.assert_allclose(ref / np.linalg.norm(ref), S.HEADING_DIRS[t.heading or 0], atol=1e-12)
    # no plan tables of the simulator's own
    assert not hasattr(S, "PLAN_12") and not hasattr(S, "PLAN_24") and not hasattr(S, "PLANS")
    assert S.plan_labels("random") is None


def test_target_orientation_matches_the_board_simulator():
    # the logger tests' register-level simulator turns a Target into the same rotation
    import sim_motion  # host/dipcal/simboard/sensor, on pytest's pythonpath
    from dipcal_device import plans
    for name in ("12", "24"):
        for t in plans.get(name).targets:
            np.testing.assert_allclose(S.target_orientation(t), np.asarray(sim_motion.target_orientation(t)), atol=1e-12)


def test_plan_geometry():
    rng = np.random.default_rng(1)
    # 12: twelve gravity directions, the accelerometer ellipsoid is determined by the plan alone
    F, B = S.true_directions(S.plan_orientations("12", rng, 0.0), 60.0)
    assert init.distinct_directions(F, 5.0) == 12 and init.coverage(F) > 0.2 and init.coverage(B) > 0.1
    sv = np.linalg.svd(init.quadric_design(F), compute_uv=False)
    assert sv[-2] / sv[0] > 0.1
    # 24: 6 faces x 4 headings -- six gravity directions only when placed perfectly (a full
    # quadric is not determined by them, an axis-aligned one is), 24 field directions
    F, B = S.true_directions(S.plan_orientations("24", rng, 0.0), 60.0)
    assert init.distinct_directions(F, 5.0) == 6 and init.distinct_poses(F, B, 5.0) == 24
    sv = np.linalg.svd(init.quadric_design(F), compute_uv=False)
    assert sv[-2] / sv[0] < 1e-12
    assert init.axes_ellipsoid_fit(F)[3]["sv_ratio"] > 0.1
    sv = np.linalg.svd(init.quadric_design(B), compute_uv=False)
    assert sv[-2] / sv[0] > 0.05
    # hand placement: +-20 deg per Euler angle about the body axes, by default
    C0 = S.plan_orientations("24", np.random.default_rng(2), 0.0)
    C = S.plan_orientations("24", np.random.default_rng(2))
    ang = [gauge.angle_deg(a.T @ b) for a, b in zip(C0, C)]
    assert 5 < np.mean(ang) < 35 and max(ang) <= 60.0
    assert init.distinct_directions(S.true_directions(C, 60.0)[0], 5.0) > 12


def test_sensor_reading_matches_the_shared_model():
    rng = np.random.default_rng(1)
    truth = S.make_truth(rng)
    calfile.validate(truth)
    C = S.random_rotations(rng, 50)
    Ya, Ym = S.sensor_reading(truth, C)
    F, B = model_np.apply(truth, Ya, Ym)
    np.testing.assert_allclose(np.linalg.norm(F, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(B, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(model_np.dip_deg(F, B), truth["inclination_deg"], atol=1e-9)
    Ft, Bt = S.true_directions(C, truth["inclination_deg"])
    np.testing.assert_allclose(F, Ft, atol=1e-12)
    # single orientation form
    ya, ym = S.sensor_reading(truth, C[0])
    np.testing.assert_allclose(ya, Ya[0])
    # the LSM9DS1 reflection is in mag.T, and the truth is in the canonical gauge
    assert np.linalg.det(truth["mag"]["T"]) < 0
    P = np.asarray(axes.axis_map("LSM9DS1"), float)
    TmP = np.asarray(truth["mag"]["T"]) @ P
    np.testing.assert_allclose(TmP, TmP.T, atol=1e-12)
    assert 0.5 < gauge.angle_deg(np.asarray(truth["R"])) < 5


def test_noise_quantisation_saturation():
    rng = np.random.default_rng(2)
    truth = S.make_truth(rng, accel_range_g=2, mag_range_gauss=4)
    C = S.plan_orientations("24", rng)
    sim = S.simulate(truth, C, rng, per_pose=400)
    np.testing.assert_allclose(np.median(sim["sd_a"]), S.NOISE_G[2], rtol=0.15)
    np.testing.assert_allclose(np.median(sim["sd_m"]), S.NOISE_GAUSS[4], rtol=0.15)
    raw = S.simulate(truth, C[:2], rng, per_pose=5, raw=True)
    q = raw["Ya"] / S.LSB_G[2]
    np.testing.assert_allclose(q, np.round(q), atol=1e-6)
    big = dict(truth, accel={"T": (np.asarray(truth["accel"]["T"]) * 3).tolist(), "h": truth["accel"]["h"]})
    sat = S.simulate(big, C, rng, per_pose=3, raw=True)
    assert np.max(np.abs(sat["Ya"])) <= 2.0


def test_log_round_trip():
    rng = np.random.default_rng(3)
    truth = S.make_truth(rng)
    sim = S.simulate(truth, S.plan_orientations("12", rng), rng, per_pose=10, disturbed=1, moving=0.1)
    assert sim["disturbed"].sum() == 1 and sim["moving"].sum() == 1
    text = S.log_text(sim, {"accel_unit": "g", "mag_unit": "gauss", "sensor": "LSM9DS1"})
    log = logfile.parse(text.splitlines(True), "sim.csv")
    assert not log.problems and len(log.rows) == 12
    np.testing.assert_allclose(log.column("ax"), sim["Ya"][:, 0], rtol=1e-6)
    assert log.unit("accel") == "g" and log.meta["sensor"] == "LSM9DS1"


def test_session_helper_units_groups_and_random_plans():
    truth, sim = S.session(3, "random:12", raw=True, units=("m/s2", "uT"), per_pose=10)
    assert sim["Ya"].shape == (120, 3) and list(sim["groups"][:11]) == [0] * 10 + [1]
    assert truth["units"] == {"accel": "m/s2", "mag": "uT", "gyro": "dps"} and "gyro" in truth
    assert abs(np.median(np.linalg.norm(sim["Ya"], axis=1)) - 9.80665) < 0.8
    assert S.plan_orientations("random:7", np.random.default_rng(0)).shape == (7, 3, 3)
    truth, sim = S.session(3, n_random=50, moving=0.2)
    assert len(sim["Ya"]) == 50 and sim["moving"].sum() == 10 and list(sim["groups"]) == list(range(50))


def test_rotation_samplers_live_in_rotations():
    from dipcal import rotations
    assert S.random_rotations is rotations.random_rotations and S.euler_zyx is rotations.euler_zyx
    C = rotations.tilted_rotations(np.random.default_rng(1), 500, 30.0)
    np.testing.assert_allclose(np.einsum("kij,kil->kjl", C, C), np.broadcast_to(np.eye(3), (500, 3, 3)), atol=1e-12)
    assert np.all(np.linalg.det(C) > 0) and np.degrees(np.arccos(C[:, 2, 2])).max() <= 30.0
    # uniform: the mean of the rotated z axis is near 0 (|mean| ~ 1/sqrt(3N))
    Z = rotations.random_rotations(np.random.default_rng(2), 3000)[:, :, 2]
    assert np.linalg.norm(Z.mean(0)) < 0.05


def test_dip_spread_of_the_truth_is_the_noise_only():
    truth, sim = S.session(4, "24")
    sd, rsd = S.dip_spread(truth, sim["Ya"], sim["Ym"])
    assert sd < 0.05 and rsd < 0.05            # pose means of 100 samples: hundredths of a degree
