"""The stream path of issue 14 (``dipcal.solver.stream``, ``core.stream_fit``), each case the
issue names built from simulated data (no shared folder needed): spikes against mixed units,
the sides a refusal names, the known axis map against a wrong start and against a wrong
--dip, the small calibration file of a 60,000-row stream, ``files.within_size``, and the
stream prior in ``exact.Problem`` (scipy-style: derivatives against finite differences,
truths on several seeds)."""

import json
import math
import warnings

import numpy as np
import pytest

from dipcal import files, rotations, simulate as S, solver
from dipcal.errors import DipcalError
from dipcal.solver import core, exact, gauge, init
from dipcal.solver.errors import FitError
from dipcal_model import calcheck, calfile

SIDES_ALL_BUT_Z = ("gravity was seen along +x, -x, +y, -y, +z; never along -z (upside down)")
SIDES_FLAT_ONLY = ("gravity was seen along +z; never along +x (on its -x edge (x up)), -x (on its +x edge "
                   "(x down)), +y (on its -y edge (y up)), -y (on its +y edge (y down)), -z (upside down)")


@pytest.fixture(autouse=True)
def _no_warnings():
    # no numpy RuntimeWarning (or any other) may reach the user
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


def held(seed, n=600, max_tilt_deg=180.0, dip_deg=S.DEFAULT_DIP):
    """A hand-held stream of n rows, every one moving (0.05-0.3 g of hand acceleration), the
    board's z axis within max_tilt_deg of up; LSM9DS1 truth, g and gauss."""
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng, dip_deg=dip_deg)
    C = rotations.random_rotations(rng, n) if max_tilt_deg >= 180 else \
        rotations.tilted_rotations(rng, n, max_tilt_deg)
    sim = S.simulate(truth, C, rng, per_pose=1, moving=1.0)
    return truth, sim["Ya"], sim["Ym"]


def fit(Ya, Ym, dip_deg=S.DEFAULT_DIP, **kw):
    kw.setdefault("sensor", "LSM9DS1")
    return solver.fit(Ya, Ym, units=("g", "gauss"), dip_deg=dip_deg, dip_source="--dip", **kw)


def is_stream(res):
    return any(n.startswith("hand-held stream (") for n in res.notes)


# ------------------------------------------------------------------ spikes are not a unit change
@pytest.mark.parametrize("frac", [0.01, 0.05])
def test_a_few_spikes_in_one_unit_are_outliers_not_mixed_units(frac):
    # taps: a few rows read 9.8x (the size a g log would have in m/s2); the bulk of the rows
    # is in one unit, so the fit goes on and counts them as spikes (magnetometer only)
    truth, Ya, Ym = held(1)
    k = int(round(frac * len(Ya)))
    rows = np.random.default_rng(5).choice(len(Ya), k, replace=False)
    Ya[rows] *= 9.80665
    res = fit(Ya, Ym)
    assert is_stream(res)
    m = res.quality["motion"]
    assert m["rows_spikes"] >= k, m
    assert "%d beyond 2 g or under g/2" % m["rows_spikes"] in res.quality["reason"]
    assert res.quality["verdict"] in ("usable", "good"), res.quality["reason"]
    # the spikes did not pull the fit: the same stream without them gives nearly the same heading
    ev = S.evaluate(res.calibration, truth)["heading_rms_deg"]
    clean = fit(*held(1)[1:])
    assert abs(ev - S.evaluate(clean.calibration, truth)["heading_rms_deg"]) < 0.5 * max(ev, 1.0)


@pytest.mark.parametrize("frac", [0.11, 0.2])
def test_a_tenth_of_the_rows_in_another_unit_is_mixed_units(frac):
    truth, Ya, Ym = held(1)
    rows = np.random.default_rng(5).choice(len(Ya), int(round(frac * len(Ya))), replace=False)
    Ya[rows] *= 9.80665
    with pytest.raises(FitError, match=r"^the accelerometer magnitude varies from [\d.]+ \(row \d+\) to [\d.]+ "
                                       r"\(row \d+\): mixed units in one log"):
        fit(Ya, Ym)


# ------------------------------------------------------------------ the sides a refusal names
@pytest.mark.parametrize("seed", [1, 2])
def test_a_stream_never_upside_down_is_refused_naming_minus_z(seed):
    # tilted at most 50 deg (a board turned in the hand, never turned over) at a dip of 68 deg:
    # neither ellipsoid is determined, and the refusal says which side was never shown
    truth, Ya, Ym = held(seed, max_tilt_deg=50.0, dip_deg=68.1)
    with pytest.raises(FitError) as e:
        fit(Ya, Ym, dip_deg=68.1)
    msg = str(e.value)
    assert msg.startswith("this hand-held stream does not show every side of the board (%s), and " % SIDES_ALL_BUT_Z)
    assert msg.endswith("record again, turning the board slowly through all sides (upside down too), or record "
                        "the 12-pose plan")
    assert "\n" not in msg


def _flat_stream(seed, n=600, yaw=False):
    """A board lying flat, moved about by hand (0.1 g horizontal, no rotation; ``yaw``:
    turned about its z axis too)."""
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng)
    if yaw:
        C = np.array([gauge.expm_so3([0.0, 0.0, a]) for a in np.linspace(0.0, 4 * math.pi, n)])
    else:
        C = np.array([gauge.expm_so3(rng.normal(0.0, math.radians(0.3), 3)) for _ in range(n)])
    acc = np.zeros((n, 3))
    acc[:, :2] = 0.1 * np.sin(0.05 * np.arange(n)[:, None] + np.array([0.0, 1.0]))
    Ya, Ym = S.sensor_reading(truth, C, accel_extra=acc)
    return Ya + rng.normal(0, 3e-3, Ya.shape), Ym + rng.normal(0, 4e-3, Ym.shape)


@pytest.mark.parametrize("yaw", [False, True])
def test_translation_or_one_axis_is_refused_naming_the_coverage(yaw):
    Ya, Ym = _flat_stream(3, yaw=yaw)
    with pytest.raises(FitError) as e:
        fit(Ya, Ym)
    assert str(e.value) == ("all orientations are rotations about one axis (gravity stays on one circle; %s): also "
                            "tilt the board onto its other faces" % SIDES_FLAT_ONLY)


# ------------------------------------------------------------------ the known axis map
@pytest.mark.parametrize("seed", [8, 37])
def test_known_map_with_a_wrong_start_is_not_refused(seed):
    # hand-held poses (half of them moving, noisy) at a dip of 5.5 deg: the start's axis
    # relation gives a dip of the wrong sign; the LSM9DS1 map is right, so the fit starts
    # from R = I and the expected dip, and reaches the true dip
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng, dip_deg=5.5)
    C = S.plan_orientations("12", rng, 20.0)
    sim = S.simulate(truth, C, rng, per_pose=50, moving=0.5, noise_g=0.02, noise_gauss=0.02)
    res = fit(sim["Ya"], sim["Ym"], dip_deg=5.5, sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
    note = [n for n in res.notes if n.startswith("the start's axis relation gives a dip of -")]
    assert note and note[0].endswith("against the expected 5.5 deg: started from R = I and the expected dip instead")
    assert res.calibration["inclination_deg"] > 0 and abs(res.calibration["inclination_deg"] - 5.5) < 1.0
    assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 2.0


@pytest.mark.parametrize("seed", [1, 2])
def test_a_wrong_dip_sign_is_refused_on_still_poses(seed):
    truth, sim = S.session(seed, "12")
    dip = truth["inclination_deg"]
    with pytest.raises(FitError, match=r"^the LSM9DS1 axis map gives a dip of %.1f deg but --dip expects -%.1f deg: "
                                       r"check the location \(south latitudes are negative\)" % (dip, dip)):
        fit(sim["Ya"], sim["Ym"], dip_deg=-dip, sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])


@pytest.mark.parametrize("seed", [1, 2])
def test_a_wrong_dip_sign_is_refused_on_a_stream(seed):
    # the data's dip is +54.9 deg; --dip -54.9 is genuinely wrong (a southern latitude given
    # as northern): the stream must be refused as the poses are, not fitted "usable" at -49.7
    truth, sim = S.session(seed, n_random=300, moving=1.0)
    dip = truth["inclination_deg"]
    with pytest.raises(FitError, match=r"^the LSM9DS1 axis map gives a dip of [\d.]+ deg but --dip expects -%.1f deg"
                                       % dip):
        fit(sim["Ya"], sim["Ym"], dip_deg=-dip)


# ------------------------------------------------------------------ small files
def test_a_60000_row_stream_with_30_percent_outliers_writes_a_small_file(tmp_path):
    # 60,000 hand-held rows: 10 % a serial glitch (not a number), 10 % a failed magnetometer
    # read (zeros), 10 % a tap clipped at the +-2 g full scale -- 18,000 rows left out, each
    # with its reason -- and another 10 % near a magnet (weighted down, not left out)
    truth, Ya, Ym = held(4, n=60000)
    rng = np.random.default_rng(9)
    rows = rng.permutation(len(Ya))
    nan, zero, tap, magnet = np.split(rows[:24000], 4)
    Ya[nan] = np.nan
    Ym[zero] = 0.0
    Ya[tap, 2] = np.where(rng.random(len(tap)) < 0.5, 2.0, -2.0)
    Ym[magnet] += 0.3 * np.array([0.6, -0.8, 0.0])
    res = fit(Ya, Ym, ranges=(2.0, None))
    assert is_stream(res)
    summary = res.calibration["solver"]["outlier_summary"]
    assert summary["count"] == len(res.outliers) == 18000, summary
    by = summary["by_reason"]          # per reason, its numbers left out
    assert sorted(by.values()) == [6000, 6000, 6000], by
    for what in ("not a finite number", "magnetometer reads", "accelerometer saturated"):
        assert sum(v for k, v in by.items() if k.startswith(what)) == 6000, (what, by)
    listed = res.calibration["solver"]["outliers"]
    assert summary["listed"] == len(listed) == core.OUTLIERS_LISTED
    assert all(set(o) == {"file", "line", "pose", "reason", "row"} for o in listed)
    assert [o["row"] for o in listed] == sorted(o["row"] for o in listed)
    path = tmp_path / "cal.json"
    files.write_calibration(str(path), res.calibration)
    size = path.stat().st_size
    assert size < calcheck.MAX_FILE_BYTES / 8, size          # (13 KB on this machine)
    back = calfile.loads(path.read_bytes(), str(path))
    assert back["solver"]["outlier_summary"]["count"] == 18000
    assert back["accel"] == json.loads(json.dumps(res.calibration["accel"]))
    assert "trimmed" not in back["solver"]          # small without trimming


def _small_fit():
    truth, sim = S.session(2, "12")
    return fit(sim["Ya"], sim["Ym"], dip_deg=truth["inclination_deg"], sd_a=sim["sd_a"], sd_m=sim["sd_m"],
               n=sim["n"]).calibration


def test_within_size_trims_a_record_that_would_be_too_large(tmp_path):
    cal = _small_fit()
    rec = {"file": "a-long-log-name-of-a-session.csv", "line": 1, "pose": None, "reason": "x" * 40, "row": 0}
    cal["solver"]["outliers"] = [dict(rec, line=i + 1, row=i) for i in range(20000)]
    cal["solver"]["notes"] = ["note %d: %s" % (i, "y" * 60) for i in range(3000)]
    assert len(calfile.dumps(cal).encode()) > 4 * calcheck.MAX_FILE_BYTES
    text = files.within_size(json.loads(json.dumps(cal)), calfile.dumps)
    assert len(text.encode()) <= calcheck.MAX_FILE_BYTES
    back = calfile.loads(text, "trimmed.json")
    kept, trimmed = back["solver"]["outliers"], back["solver"]["trimmed"]
    assert len(kept) + trimmed["outliers"] == 20000 and 1 <= len(kept) < 20000
    assert kept == cal["solver"]["outliers"][:len(kept)]           # the first ones, unchanged
    assert len(back["solver"]["notes"]) + trimmed.get("notes", 0) == 3000
    for k in ("accel", "mag", "R", "inclination_deg", "quality"):
        assert back[k] == json.loads(json.dumps(cal[k])), k
    # a small file is not touched
    small = _small_fit()
    assert files.within_size(small, calfile.dumps) == calfile.dumps(small)
    # written through the writer: under the limit, and it reads back
    path = tmp_path / "big.json"
    files.write_calibration(str(path), cal)
    assert path.stat().st_size <= calcheck.MAX_FILE_BYTES
    calfile.loads(path.read_bytes(), str(path))


def test_a_file_nothing_can_trim_is_refused_and_the_old_one_kept(tmp_path):
    path = tmp_path / "cal.json"
    files.write_calibration(str(path), _small_fit())
    before = path.read_bytes()
    cal = _small_fit()
    cal["solver"]["message"] = "z" * (calcheck.MAX_FILE_BYTES + 10)      # not a list: nothing to trim
    with pytest.raises(DipcalError, match="far too large for a calibration"):
        files.write_calibration(str(path), cal)
    assert path.read_bytes() == before


# ------------------------------------------------------------------ the prior in exact.Problem
def _problem(seed, N=7, R_identity=True, with_R_prior=True):
    rng = np.random.default_rng(seed)
    F = init.unit_rows(rng.standard_normal((N, 3)))
    M = init.unit_rows(rng.standard_normal((N, 3)))
    A, B = rng.normal(0, 0.1, (3, 3)), rng.normal(0, 0.1, (3, 3))
    R = np.eye(3) if R_identity else gauge.expm_so3(rng.normal(0, 0.3, 3))
    st = exact.State(np.eye(3) + A + A.T, rng.normal(0, 0.1, 3), np.eye(3) + B + B.T, np.diag([-1.0, 1, 1]),
                     rng.normal(0, 0.1, 3), R, -0.7, F, M)
    Ya, Ym = rng.standard_normal((N, 3)), rng.standard_normal((N, 3))
    w = [rng.uniform(0.5, 2, N) for _ in range(3)]
    p0, w2 = exact.stream_prior(0.3, 0.2, -0.8, 0.1, 0.2 if with_R_prior else None)
    p0 = p0 + rng.normal(0, 0.05, exact.NG) * (w2 > 0)        # the prior's centre off the state everywhere
    return exact.Problem(Ya, Ym, *w, st.P, prior=(p0, w2)), st


@pytest.mark.parametrize("seed,R_identity,with_R_prior", [(0, True, True), (1, True, True), (2, False, False),
                                                          (3, False, False)])
def test_prior_gradient_matches_central_differences(seed, R_identity, with_R_prior):
    # the gradient of the globals (J^T r, half the cost's gradient) with the prior's w2 (p - p0)
    # against central differences of Problem.cost along each global step (locals fixed).  The
    # prior on R is on its rotation vector, whose derivative along a step is I at R = I.
    prob, st = _problem(seed, R_identity=R_identity, with_R_prior=with_R_prior)
    x = prob.pack(st)
    gg = prob.system(x)["gg"]
    h = 1e-6
    gn = np.zeros(exact.NG)
    for j in range(exact.NG):
        e = np.zeros(exact.NG)
        e[j] = h
        gn[j] = (prob.cost(prob._globals_after(x, e) + x[6:]) - prob.cost(prob._globals_after(x, -e) + x[6:])) / (4 * h)
    for name, sl in (("H_a", slice(0, 6)), ("v_a", slice(6, 9)), ("G", slice(9, 15)), ("v_m", slice(15, 18)),
                     ("R", slice(18, 21)), ("d", slice(21, 22))):
        np.testing.assert_allclose(gg[sl], gn[sl], rtol=1e-6, atol=1e-6, err_msg=name)
    # the prior is in the cost and the gradient: without it both differ
    bare = exact.Problem(prob.ya.T, prob.ym.T, prob.wa, prob.wm, prob.wl, prob.P)
    assert prob.cost(x) - bare.cost(x) == pytest.approx(float(prob.prior[1] @ prob.prior_residual(x) ** 2))
    assert np.max(np.abs(bare.system(x)["gg"] - gg)) > 1e-3


def _pose_fit(seed):
    truth, sim = S.session(seed, "24")
    res = fit(sim["Ya"], sim["Ym"], dip_deg=truth["inclination_deg"], sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
    sa, sm = res.scale
    lam = res.weights["lambda"]
    N = len(sim["Ya"])
    w = [np.full(N, math.sqrt(lam[k])) for k in ("a", "m", "al")]
    return truth, res, sim["Ya"] / sa, sim["Ym"] / sm, w


@pytest.mark.parametrize("seed", [11, 12, 13])
def test_a_huge_prior_pins_the_accelerometer_and_a_weak_one_keeps_the_truth(seed):
    truth, res, ya, ym, w = _pose_fit(seed)
    st0 = res.state.copy()
    free, _ = exact.solve(st0, ya, ym, *w)
    # the data alone put H_a, v_a away from the nominal part (the truth's scale, offsets)
    assert np.max(np.abs(free.Ha - np.eye(3))) > 3e-3 and np.max(np.abs(free.va)) > 3e-3
    pinned, r = exact.solve(st0, ya, ym, *w, prior=exact.stream_prior(1e-6, 1e-6))
    assert r.success
    # (w2 = 1e12 against the data's information of about 1e7: pinned to within 1e-5)
    np.testing.assert_allclose(pinned.Ha, np.eye(3), atol=1e-5)
    np.testing.assert_allclose(pinned.va, np.zeros(3), atol=1e-5)
    # the stream's weak prior (2 %, 50 mg, R 2 deg) moves a still-pose fit next to nothing
    weak, _ = exact.solve(st0, ya, ym, *w, prior=exact.stream_prior(0.02, 0.05, R_sd=math.radians(2.0)))
    cal = core._cal_from_state(weak, *res.scale, ("g", "gauss"), None)
    assert S.evaluate(cal, truth)["heading_rms_deg"] <= 0.2
    np.testing.assert_allclose(weak.Ha, free.Ha, atol=2e-3)
