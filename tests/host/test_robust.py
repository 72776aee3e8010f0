"""The robust pipeline (issue 8): no clean session refused, Monte Carlo accuracy in every
cell, hand-held streams, pose groups and still segments, and every refusal built from its
degenerate case."""

import itertools
import math
import warnings

import numpy as np
import pytest

from dipcal import rotations, simulate as S, solver
from dipcal.errors import DipcalError
from dipcal.solver import core, exact, gauge, lm, paper, segments
from dipcal.solver.errors import FitError

DIP = S.DEFAULT_DIP
UNITS = (("g", "gauss"), ("m/s2", "uT"), ("g", "uT"))
PLANS = ("12", "24", "random:12")
FORMS = ("means", "raw+pose", "raw stream")


@pytest.fixture(autouse=True)
def _no_warnings():
    # no numpy RuntimeWarning (or any other) may reach the user
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def fit_session(truth, sim, units, form, **kw):
    kw.setdefault("dip_deg", DIP)
    kw.setdefault("sensor", "LSM9DS1")
    return solver.fit(sim["Ya"], sim["Ym"], units=units, sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"],
                      groups=sim["groups"] if form == "raw+pose" else None, **kw)


# ------------------------------------------------------------------ Monte Carlo, every cell
@pytest.mark.parametrize("plan,form,units", list(itertools.product(PLANS, FORMS, UNITS)))
def test_clean_sessions_fit_in_every_cell(plan, form, units):
    # a few seeds per cell, +-20 deg hand error, 100 samples per pose mean or 60 raw samples
    # per pose; each session within 0.2 deg heading and 0.1 deg dip of the truth.  Twelve
    # random orientations are at the noise floor (predicted 0.12-0.30 deg, and the fit
    # without robust steps does the same): there the cell's RMS is within 0.2 deg (dip 0.1)
    # and each session within 0.3 deg (0.15).
    heads, dips = [], []
    for seed in range(3):
        truth, sim = S.session(1000 + 7 * seed, plan, raw=form != "means", units=units,
                               per_pose=60 if form != "means" else 100)
        res = fit_session(truth, sim, units, form)
        ev = S.evaluate(res.calibration, truth)
        heads.append(ev["heading_rms_deg"])
        dips.append(ev["dip_error_deg"])
        if plan.startswith("random"):
            assert ev["heading_rms_deg"] <= 0.3 and abs(ev["dip_error_deg"]) <= 0.15, (seed, ev)
        else:
            assert ev["heading_rms_deg"] <= 0.2 and abs(ev["dip_error_deg"]) <= 0.1, (seed, ev)
        assert res.quality["verdict"] == "good", (seed, res.quality["reason"])
        # clean data: nothing (or next to nothing, a saturated sample) rejected
        assert len(res.outliers) <= 0.01 * len(sim["Ya"]), (seed, res.outliers[:3])
        assert res.calibration["units"] == {"accel": units[0], "mag": units[1]}
    assert math.sqrt(np.mean(np.square(heads))) <= 0.2 and math.sqrt(np.mean(np.square(dips))) <= 0.1, (heads, dips)


def test_issue_8_raw_12_pose_seeds_are_not_refused():
    # seeds 2, 9, 16, 19 of 1-20 were refused ("not determined", "mixed sign"); one lost a
    # third of its rows; one in g and uT met "a field of 112.5 but the log says uT"
    for seed, units in ((2, UNITS[0]), (9, UNITS[0]), (16, UNITS[1]), (19, UNITS[2]), (14, UNITS[2])):
        truth, sim = S.session(seed, "12", raw=True, units=units, per_pose=60)
        res = fit_session(truth, sim, units, "raw stream", dip_deg=truth["inclination_deg"])
        ev = S.evaluate(res.calibration, truth)
        assert ev["heading_rms_deg"] <= 0.2 and len(res.outliers) <= 6, (seed, ev, res.outliers[:3])
        assert any("still segments found in the data (12 segments" in n for n in res.notes)


# ------------------------------------------------------------------ hand-held streams
def _held_out(seed, robust, n=300, moving=0.3):
    truth, sim = S.session(seed, n_random=n, moving=moving)
    tr, te = np.arange(0, n, 2), np.arange(1, n, 2)
    res = solver.fit(sim["Ya"][tr], sim["Ym"][tr], units=("g", "gauss"), dip_deg=DIP, sensor="LSM9DS1",
                     groups=sim["groups"][tr], robust=robust)
    sd, rsd = S.dip_spread(res.calibration, sim["Ya"][te], sim["Ym"][te])
    still = te[~sim["moving"][te]]
    sd_still = S.dip_spread(res.calibration, sim["Ya"][still], sim["Ym"][still])[0]
    return res, truth, sim, rsd, sd_still


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_hand_held_stream_fits_better_than_without_robust_steps(seed):
    # `dipcal simulate --poses random --n 300 --moving 0.3`: fit on every other row, judge
    # the per-sample dip on the rows not used.  Robust spread (1.4826 MAD, the moving
    # samples' own scatter is the same under any calibration) at least 10 % below the
    # --no-robust fit's; and on the held-out still rows the plain sd too.
    res, truth, sim, rsd, sd_still = _held_out(seed, True)
    res0, _, _, rsd0, sd_still0 = _held_out(seed, False)
    assert rsd <= 0.9 * rsd0, (rsd, rsd0)
    assert sd_still <= 0.9 * sd_still0, (sd_still, sd_still0)
    ev, ev0 = S.evaluate(res.calibration, truth), S.evaluate(res0.calibration, truth)
    assert ev["heading_rms_deg"] < ev0["heading_rms_deg"] and ev["heading_rms_deg"] < 0.5
    # the weights are in the solver record; moving rows weigh less than still ones
    rob = res.calibration["solver"]["robust"]
    assert rob["loss"] == "cauchy" and rob["rows_rejected"] + rob["rows_below_half_weight"] > 0
    w = res.weights_irls
    mov = sim["moving"][::2]
    assert np.mean(w[mov]) < 0.5 * np.mean(w[~mov])


@pytest.mark.parametrize("seed", [3, 4, 5])
def test_fast_hand_held_stream_is_fitted_usable_and_named_as_motion(seed):
    # 300 rows, every one moving: the stream path.  The magnetometer is determined, the
    # accelerometer and R stay near the prior; the verdict is usable, names the motion and
    # says what was not determined, and the predicted heading error is honest.
    truth, sim = S.session(seed, n_random=300, moving=1.0)
    res = solver.fit(sim["Ya"], sim["Ym"], units=("g", "gauss"), dip_deg=DIP, sensor="LSM9DS1")
    q = res.quality
    assert q["verdict"] == "usable", q["reason"]
    assert q["reason"].startswith("hand-held stream: 300 of 300 rows moving"), q["reason"]
    assert "the magnetometer is calibrated" in q["reason"] and "record the 12-pose plan" in q["reason"]
    assert q["heading_error_mag_deg"] <= 2.0 < q["heading_error_deg"]
    err = S.evaluate(res.calibration, truth)["heading_rms_deg"]
    assert 0.5 * q["heading_error_deg"] <= err <= 1.5 * q["heading_error_deg"], (err, q["heading_error_deg"])


def test_disturbed_poses_precision_and_recall():
    # --disturbed 3 on the 24 plan: the three poses, and only they, are rejected
    for seed in (5, 6, 7):
        truth, sim = S.session(seed, "24", disturbed=3)
        res = fit_session(truth, sim, ("g", "gauss"), "means")
        bad = set(np.nonzero(sim["disturbed"])[0].tolist())
        found = {o["row"] for o in res.outliers}
        assert found == bad, (seed, found, bad)
        assert S.evaluate(res.calibration, truth)["heading_rms_deg"] <= 0.2


# ------------------------------------------------------------------ groups, segments, records
def test_still_segments_of_a_24_pose_raw_stream_are_its_poses():
    # perfectly placed faces: consecutive poses on one face differ only in the field
    truth, sim = S.session(21, "24", raw=True, per_pose=40, hand_error_deg=0.0)
    g, info = segments.still_segments(sim["Ya"], sim["Ym"])
    assert info["segments"] == 24 and info["rows_in_segments"] == len(g)
    for k in range(24):
        assert len(set(sim["pose"][g == k].tolist())) == 1
    assert 0.7 < info["noise_a"] / sim["noise"][0] < 1.3 and 0.7 < info["noise_m"] / sim["noise"][1] < 1.3


def test_pose_means_are_not_a_stream():
    truth, sim = S.session(22, "24")
    g, info = segments.still_segments(sim["Ya"], sim["Ym"])
    assert info.get("not_a_stream") and np.all(g == -1)


def test_a_spike_is_judged_inside_its_pose():
    truth, sim = S.session(23, "12", raw=True, per_pose=60)
    Ya = sim["Ya"].copy()
    Ya[100] += 0.05                      # one sample bumped by 50 mg (|g| changes by < 5 %)
    res = solver.fit(Ya, sim["Ym"], units=("g", "gauss"), dip_deg=DIP, sensor="LSM9DS1", groups=sim["groups"])
    rec = [o for o in res.outliers if o["row"] == 100]
    assert rec and "from its pose's mean" in rec[0]["reason"] and len(res.outliers) <= 3
    # without the pose column the spike splits its still segment and is left on its own,
    # where the fine fit rejects it
    res = solver.fit(Ya, sim["Ym"], units=("g", "gauss"), dip_deg=DIP, sensor="LSM9DS1")
    assert [o["row"] for o in res.outliers if o["row"] == 100] and len(res.outliers) <= 3


def test_outlier_records_are_structured():
    truth, sim = S.session(24, "24", disturbed=2)
    where = lambda i: {"file": "/logs/s.csv", "line": 10 + i, "pose": i + 1}      # noqa: E731
    res = fit_session(truth, sim, ("g", "gauss"), "means", where=where)
    assert res.outliers
    for o in res.outliers:
        assert o["file"] == "/logs/s.csv" and o["line"] == 10 + o["row"] and o["pose"] == o["row"] + 1
        assert set(o) == {"file", "line", "pose", "reason", "row"} and o["reason"]
    assert res.calibration["solver"]["outliers"] == res.outliers
    # default: line i + 1, pose from the groups
    res = solver.fit(sim["Ya"], sim["Ym"], units=("g", "gauss"), dip_deg=DIP, sensor="LSM9DS1",
                     sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"], groups=np.arange(24) + 100)
    assert all(o["line"] == o["row"] + 1 and o["pose"] == o["row"] + 100 and o["file"] is None
               for o in res.outliers)


def test_a_known_axis_map_is_used_and_a_different_one_only_noted():
    # a 12-pose raw session whose magnetometer die is mounted turned by 180 deg: with the
    # sensor named, the fit uses its map and says what the data show, with numbers
    truth, sim = S.session(25, "12", raw=True, per_pose=60)
    flip = np.diag([1.0, -1.0, -1.0])
    Ym = (sim["Ym"] - np.asarray(truth["mag"]["h"])) @ (np.asarray(truth["mag"]["T"]) @ flip
                                                          @ np.linalg.inv(truth["mag"]["T"])).T
    res = solver.fit(sim["Ya"], Ym + np.asarray(truth["mag"]["h"]), units=("g", "gauss"), dip_deg=DIP,
                     sensor="LSM9DS1")
    np.testing.assert_array_equal(res.axis_map, np.diag([-1.0, 1, 1]))
    assert any(n.startswith("WARNING: the data's axis map") and "180 deg rotation" in n for n in res.notes)


# ------------------------------------------------------------------ refusals: each built
def _fit(Ya, Ym, **kw):
    kw.setdefault("dip_deg", DIP)
    kw.setdefault("sensor", "LSM9DS1")
    kw.setdefault("units", ("g", "gauss"))
    return solver.fit(Ya, Ym, **kw)


def test_refusals_are_fit_errors_and_dipcal_errors():
    assert issubclass(FitError, DipcalError) and solver.FitError is FitError
    with pytest.raises(FitError, match="unknown method 'fast': use exact or paper"):
        _fit(np.ones((12, 3)), np.ones((12, 3)), method="fast")
    with pytest.raises(FitError, match="must be N x 3 each"):
        _fit(np.ones((12, 3)), np.ones((11, 3)))
    with pytest.raises(FitError, match=r"groups must have one id per row \(12\), not 3"):
        _fit(np.ones((12, 3)), np.ones((12, 3)), groups=[1, 2, 3])


def test_refusal_one_rotation_axis():
    rng = np.random.default_rng(31)
    truth = S.make_truth(rng)
    # a cone (gravity on a small circle: rotations about the field vector), not only a plane
    b = np.array([0.0, math.cos(math.radians(DIP)), -math.sin(math.radians(DIP))])
    C = np.array([gauge.expm_so3(b * a) @ rotations.euler_zyx(0.3, 0.2, 0.1) for a in np.radians(range(0, 360, 15))])
    sim = S.simulate(truth, C, rng, per_pose=50)
    with pytest.raises(FitError, match="^all orientations are rotations about one axis .*: also tilt the board"):
        _fit(sim["Ya"], sim["Ym"], sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])


def test_refusal_two_rotation_axes_do_not_determine_the_ellipsoid():
    rng = np.random.default_rng(32)
    truth = S.make_truth(rng)
    C = [rotations.euler_zyx(0, t, 0) @ rotations.euler_zyx(0, 0, a) for t in np.radians([20, -50])
         for a in np.radians(range(0, 360, 30))]
    sim = S.simulate(truth, np.array(C), rng, per_pose=50)
    with pytest.raises(FitError, match="^the (accelerometer readings|orientations) do not determine (an|the "
                                       "accelerometer) ellipsoid"):
        _fit(sim["Ya"], sim["Ym"], sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])


def test_refusal_too_few_distinct_directions():
    truth, sim = S.session(33, "12")
    idx = np.repeat(np.arange(5), 4)
    with pytest.raises(FitError, match="^only 5 distinct gravity directions in 5 distinct poses: record the 12-pose"):
        _fit(sim["Ya"][idx], sim["Ym"][idx])


def test_refusal_coplanar_field():
    # a body axis n kept perpendicular to the field: field directions on a great circle,
    # gravity still spread (coverage > 0.1)
    rng = np.random.default_rng(34)
    truth = S.make_truth(rng)
    b = np.array([0.0, math.cos(math.radians(DIP)), -math.sin(math.radians(DIP))])
    n = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])

    def frame(a):
        t = np.cross(a, [1.0, 0, 0])
        t /= np.linalg.norm(t)
        return np.column_stack([a, t, np.cross(a, t)])
    e1 = np.array([1.0, 0, 0])
    e2 = np.cross(b, e1)
    C = []
    for _ in range(24):
        ph = rng.uniform(0, 2 * np.pi)
        c = math.cos(ph) * e1 + math.sin(ph) * e2
        C.append(gauge.expm_so3(c * rng.uniform(0, 2 * np.pi)) @ frame(c) @ frame(n).T)
    F, B = S.true_directions(np.array(C), DIP)
    assert np.max(np.abs(B @ n)) < 1e-9 and np.linalg.eigvalsh(F.T @ F / 24)[0] > 0.1
    sim = S.simulate(truth, np.array(C), rng, per_pose=50)
    with pytest.raises(FitError, match="^the field directions lie in one plane .*: also turn the board"):
        _fit(sim["Ya"], sim["Ym"], sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])


def test_refusal_constant_field():
    truth, sim = S.session(35, "24")
    with pytest.raises(FitError, match="^the magnetometer readings do not change between samples"):
        _fit(sim["Ya"], np.tile(sim["Ym"][:1], (24, 1)))


def test_refusal_saturation():
    truth, sim = S.session(36, "24")
    with pytest.raises(FitError, match=r"^\d+ of 24 rows saturate the accelerometer at \+-0.9 g \(first: row \d+, "
                                       r".*\): set a larger full-scale range"):
        _fit(np.clip(sim["Ya"], -0.9, 0.9), sim["Ym"], ranges=(0.9, None))


def test_refusal_mixed_units():
    truth, sim = S.session(37, "24")
    Ya = sim["Ya"].copy()
    Ya[1::2] *= 9.80665
    with pytest.raises(FitError, match=r"^the accelerometer magnitude varies from .* mixed units in one log"):
        _fit(Ya, sim["Ym"])
    with pytest.raises(FitError, match="^the accelerometer reads 9.8.* but the log says g; the unit is probably m/s2"):
        _fit(sim["Ya"] * 9.80665, sim["Ym"])
    with pytest.raises(FitError, match="^the magnetometer reads a field of 46.* but the log says gauss .* probably uT"):
        _fit(sim["Ya"], sim["Ym"] * 100)


def test_refusal_zero_readings_and_absurd_sizes():
    truth, sim = S.session(38, "24")
    with pytest.raises(FitError, match="^the magnetometer reads zero in 24 of 24 rows: is it connected"):
        _fit(sim["Ya"], sim["Ym"] * 0)
    with pytest.raises(FitError, match="^the accelerometer reads zero in 24 of 24 rows"):
        _fit(sim["Ya"] * 0, sim["Ym"])
    with pytest.raises(FitError, match="^the accelerometer readings are of size 1e\\+300: no sensor"):
        _fit(sim["Ya"] * 1e300, sim["Ym"] * 1e300, units=("counts", "counts"))
    with pytest.raises(FitError, match="^the magnetometer readings are of size 4.*e-301"):
        _fit(sim["Ya"], sim["Ym"] * 1e-300, units=("g", "counts"))


def test_failed_reads_are_dropped_and_listed_not_a_crash():
    # issue 9 item 5: an accel row 0,0,0 or 1e-300 (a failed I2C read) gave LinAlgError
    truth, sim = S.session(39, "24")
    for bad in (0.0, 1e-300):
        Ya = sim["Ya"].copy()
        Ya[3] = bad
        Ym = sim["Ym"].copy()
        Ym[7] = 0.0
        res = _fit(Ya, Ym)
        # dipcal.readings' rule, the one the log reader applies too
        why = ("accelerometer reads 0, 0, 0 (a failed sensor read?)" if bad == 0.0 else
               "accelerometer magnitude is under 1e-03 of the others' (a failed read?)")
        assert [(o["row"], o["reason"]) for o in res.outliers] == [
            (3, why), (7, "magnetometer reads 0, 0, 0 (a failed sensor read?)")]
        assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.2


def test_most_poses_disturbed_is_a_poor_fit_that_says_why():
    # a majority of bad poses cannot be told from the good ones: no refusal, a poor verdict
    truth, sim = S.session(40, "random:30", disturbed=17, per_pose=50)
    res = _fit(sim["Ya"], sim["Ym"], sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
    assert res.quality["verdict"] == "poor"
    assert res.quality["reason"].startswith("residuals ") and "some poses disagree" in res.quality["reason"]


def test_refusal_axes_not_determined_without_a_known_map():
    # no --sensor: the data must decide the map; a field nearly along gravity cannot
    rng = np.random.default_rng(41)
    truth = S.make_truth(rng, dip_deg=90.0)
    sim = S.simulate(truth, S.plan_orientations("24", rng), rng, per_pose=50)
    with pytest.raises(FitError, match="^the relation between the accelerometer and magnetometer axes is not "
                                       r"determined by these poses \(singular-value spread .*give --sensor"):
        _fit(sim["Ya"], sim["Ym"], sensor=None, dip_deg=90.0, sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
    # with the map known the same data are fitted (and the check is a warning with numbers)
    res = _fit(sim["Ya"], sim["Ym"], dip_deg=90.0, sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
    assert any(n.startswith("WARNING: these poses determine the axis relation poorly") for n in res.notes)


def test_refusal_reflected_state_is_one_line_not_a_traceback():
    # gauge.canonicalize raised "ValueError: accel.T has det <= 0" on hand-held data
    st = exact.State(np.diag([1.0, 1.0, -1.0]), np.zeros(3), np.eye(3), np.eye(3), np.zeros(3), np.eye(3), -0.8,
                     np.eye(3), np.eye(3))
    with pytest.raises(FitError, match="^the fit did not reach a valid calibration .*accelerometer matrix came out "
                                       "reflected"):
        core._cal_from_state(st, 1.0, 1.0, ("g", "gauss"), {})


def test_random_small_logs_only_ever_refuse():
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.integers(1, 40))
        Ya, Ym = rng.normal(0, 1, (n, 3)), rng.normal(0, 1, (n, 3))
        if seed % 3 == 0:
            Ya[rng.integers(0, n)] = 0.0
        if seed % 4 == 0:
            Ym[rng.integers(0, n)] = np.nan
        try:
            res = _fit(Ya, Ym, sensor=None if seed % 2 else "LSM9DS1", units=("counts", "counts"))
        except FitError as e:
            assert "\n" not in str(e) and str(e)
        else:
            assert res.quality["verdict"] in ("good", "usable", "poor")


# ------------------------------------------------------------------ the drivers
def test_lm_status_codes_and_messages():
    truth, sim = S.session(43, "12")
    res = fit_session(truth, sim, ("g", "gauss"), "means")
    assert res.status in (1, 2, 3, 4) and res.message == lm.TERMINATION_MESSAGES[res.status] and res.success
    sa, sm = res.scale
    st0 = res.state.copy()
    st0.Ha = st0.Ha + 0.02 * np.eye(3)
    N = len(sim["Ya"])
    w = [np.full(N, 300.0), np.full(N, 200.0), np.full(N, 1000.0)]
    for solve in (exact.solve, exact.solve_reference):
        st, r = solve(st0, sim["Ya"] / sa, sim["Ym"] / sm, *w, max_iter=1)
        assert r.status == 0 and r.message == "maximum number of iterations reached" and not r.success
        calls = []
        st, r = solve(st0, sim["Ya"] / sa, sim["Ym"] / sm, *w, callback=lambda i, c: calls.append((i, c)) or i >= 2)
        assert r.status == -1 and r.message == lm.TERMINATION_MESSAGES[-1] and [c[0] for c in calls] == [1, 2]
        assert all(b[1] < a[1] for a, b in zip(calls, calls[1:]))


def test_paper_method_reports_progress_and_stops_at_its_time_limit():
    truth, sim = S.session(44, n_random=2000)          # 2000 single-sample rows: a slow descent
    calls = []
    res = fit_session(truth, sim, ("g", "gauss"), "raw+pose", method="paper", max_time_s=1.2,
                      progress=lambda i, c: calls.append((i, c)))
    assert res.status == -2 and res.message.startswith("time limit reached before convergence (1.2 s, ")
    assert "use --method exact" in res.message and res.calibration["solver"]["message"] == res.message
    its = [c[0] for c in calls]
    assert len(calls) >= 2 and its == sorted(its) and its[-1] == res.nit > 0
    res = fit_session(truth, sim, ("g", "gauss"), "means", method="paper", max_iter=50)
    assert res.status == 0 and res.message == "maximum number of iterations reached (50)"
    assert paper.MAX_TIME_S == 60.0 and paper.MAX_ITER == 200000


def test_exact_progress_callback():
    truth, sim = S.session(45, "12")
    calls = []
    res = fit_session(truth, sim, ("g", "gauss"), "means", progress=lambda i, c: calls.append(i))
    assert calls and calls == sorted(calls) and res.status > 0


def test_chi2_quantiles_match_scipy():
    stats = pytest.importorskip("scipy.stats")
    for k in (1, 3):
        for p in (0.5, 1e-2, 1e-5, 1e-8, 1e-12):
            assert abs(segments.chi2_isf(p, k) / stats.chi2.isf(p, k) - 1) < 1e-8
            assert abs(segments.chi2_sf(stats.chi2.isf(p, k), k) / p - 1) < 1e-6
    assert abs(segments.gross_z(600) - math.sqrt(stats.chi2.isf(0.01 / 600, 3))) < 1e-7


def test_bench_robust_runs_and_has_real_options():
    import os
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run([sys.executable, "tools/bench_robust.py", "--help"], cwd=root, capture_output=True, text=True)
    assert r.returncode == 0 and "--seeds" in r.stdout and "--hand-seeds" in r.stdout
    r = subprocess.run([sys.executable, "tools/bench_robust.py", "--seeds", "0"], cwd=root, capture_output=True,
                       text=True)
    assert r.returncode == 2 and "seed counts must be positive" in r.stderr
    r = subprocess.run([sys.executable, "tools/bench_robust.py", "--quick"], cwd=root, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr
    assert "refused 0 (refusal rate 0.0 %)" in r.stdout and "| means | 1.000 | 1.000 |" in r.stdout


def _turned_stream(seed, rate_dps, n=4000, hz=20.0, acc_g=0.02):
    """A hand-held stream: a smooth random turn at rate_dps (no still poses), with a little
    linear acceleration, LSM9DS1 noise."""
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng)
    C = [rotations.random_rotations(rng, 1)[0]]
    w = rng.standard_normal(3)
    for _ in range(n - 1):
        w = 0.95 * w + 0.3 * rng.standard_normal(3)
        C.append(C[-1] @ gauge.expm_so3(math.radians(rate_dps / hz) * w / np.linalg.norm(w)))
    acc = acc_g * rng.standard_normal((n, 3))
    for k in range(1, n):
        acc[k] = 0.9 * acc[k - 1] + 0.3 * acc[k]
    Ya, Ym = S.sensor_reading(truth, np.array(C), accel_extra=acc)
    return truth, Ya + rng.normal(0, 3.5e-3, Ya.shape), Ym + rng.normal(0, 4.5e-3, Ym.shape)


def test_slow_hand_held_stream_fits_and_one_sided_stream_is_refused():
    truth, Ya, Ym = _turned_stream(1, 20.0)            # 200 s at 20 deg/s: all sides seen
    res = _fit(Ya, Ym)
    assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.5 and res.quality["verdict"] != "poor"
    truth, Ya, Ym = _turned_stream(1, 5.0)             # 5 deg/s: gravity stays on one side
    with pytest.raises(FitError, match=r"^the orientations do not determine the accelerometer ellipsoid .*; the "
                                       r"gravity directions stay within \d+ deg of one direction: also turn the "
                                       r"board over"):
        _fit(Ya, Ym)


def test_absurd_sd_and_n_are_not_used_and_warn_nothing():
    # issue 9 item 10: sd or n of 1e308 printed RuntimeWarnings; now the noise comes from the data
    truth, sim = S.session(46, "24")
    for sd_a, n in ((np.full((24, 3), 1e308), sim["n"]), (sim["sd_a"], np.full(24, 1e308))):
        res = _fit(sim["Ya"], sim["Ym"], sd_a=sd_a, sd_m=sim["sd_m"], n=n)
        assert res.weights["source"] != "log sd/sqrt(n)"
        assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.2


def test_raw_log_is_fitted_as_its_pose_means():
    # the same samples as a raw log (pose column) and as a pose-mean log give nearly the same
    # fit (the raw log's noise is the pooled within-pose sd, the mean log's each pose's own)
    t1, means = S.session(47, "12", per_pose=60)
    t2, raw = S.session(47, "12", raw=True, per_pose=60)
    r1 = fit_session(t1, means, ("g", "gauss"), "means")
    r2 = fit_session(t2, raw, ("g", "gauss"), "raw+pose")
    e1, e2 = S.evaluate(r1.calibration, t1), S.evaluate(r2.calibration, t2)
    assert abs(e1["heading_rms_deg"] - e2["heading_rms_deg"]) < 0.03
    assert abs(e1["dip_error_deg"] - e2["dip_error_deg"]) < 0.01
    assert any(n.startswith("fitted on 12 pose means of 7") for n in r2.notes), r2.notes
    assert r2.calibration["solver"]["units"] == "pose means" and r2.calibration["solver"]["rows"] == 720
    assert r2.weights_irls.shape == (720,) and r2.pose_weights.shape == (12,)


@pytest.mark.parametrize("form", ["raw+pose", "raw stream"])
def test_raw_session_with_moving_poses(form):
    # 4 of 24 poses hand-held (their samples wobble), 1 disturbed: without a pose column the
    # moving samples are in no still segment, each is judged against the still poses' fit
    for seed in (0, 1):
        truth, sim = S.session(seed, "24", raw=True, per_pose=60, moving=0.15, disturbed=1)
        res = fit_session(truth, sim, ("g", "gauss"), form)
        assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.2
        bad = set(np.nonzero(sim["moving"] | sim["disturbed"])[0].tolist())
        found = {o["row"] for o in res.outliers}
        assert len(found & bad) >= 0.9 * len(bad) and len(found - bad) <= 0.01 * len(sim["Ya"])


def test_fit_does_not_hide_numpy_warnings():
    # review 12: the autouse _no_warnings fixture above can only see what fit does not
    # silence; fit has no errstate of its own around the stages (only where a zero or an
    # overflow is met on purpose), so a numpy warning raised anywhere in it reaches here
    import inspect
    from dipcal.solver import core
    src = inspect.getsource(core.fit)
    assert "errstate" not in src
    with pytest.raises(RuntimeWarning):           # the fixture turns numpy warnings into errors here
        np.float64(1.0) / np.zeros(1)
    truth, sim = S.session(46, "24")
    with np.errstate(all="raise"):     # every division by zero, overflow, underflow, nan: an error
        res = fit_session(truth, sim, ("g", "gauss"), "means")
        sd = np.full((24, 3), 1e308)
        _fit(sim["Ya"], sim["Ym"], sd_a=sd, sd_m=sim["sd_m"], n=sim["n"])
    assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.2
