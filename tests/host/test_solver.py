"""Numerical tests of the solvers (scipy style): derivatives vs finite differences block by
block, truth recovery, paper vs exact, gauge, axis maps, robustness, degenerate data."""

import math

import numpy as np
import pytest

from dipcal import simulate as S
from dipcal import solver
from dipcal.errors import DipcalError
from dipcal.solver import exact, gauge, init, paper

DIP = S.DEFAULT_DIP


def make_data(seed, plan="24", per_pose=100, **kw):
    rng = np.random.default_rng(seed)
    tkw = {k: kw.pop(k) for k in list(kw) if k in ("axis_map", "mount", "dip_deg", "misalignment_deg")}
    truth = S.make_truth(rng, **tkw)
    C = S.plan_orientations(plan, rng, kw.pop("hand_error_deg", 20.0))
    sim = S.simulate(truth, C, rng, per_pose=per_pose, **kw)
    return truth, sim


def run_fit(sim, **kw):
    kw.setdefault("dip_deg", DIP)
    kw.setdefault("sensor", "LSM9DS1")
    return solver.fit(sim["Ya"], sim["Ym"], units=("g", "gauss"), sd_a=sim["sd_a"], sd_m=sim["sd_m"],
                      n=sim["n"], **kw)


# ------------------------------------------------------------------ derivatives
def _random_state(rng, N):
    F = init.unit_rows(rng.standard_normal((N, 3)))
    M = init.unit_rows(rng.standard_normal((N, 3)))
    A = rng.normal(0, 0.1, (3, 3))
    B = rng.normal(0, 0.1, (3, 3))
    return exact.State(np.eye(3) + A + A.T, rng.normal(0, 0.1, 3), np.eye(3) + B + B.T, np.diag([-1.0, 1, 1]),
                       rng.normal(0, 0.1, 3), gauge.expm_so3(rng.normal(0, 0.3, 3)), -0.7, F, M)


def test_exact_jacobian_matches_finite_differences_block_by_block():
    rng = np.random.default_rng(0)
    N = 6
    st = _random_state(rng, N)
    Ya, Ym = rng.standard_normal((N, 3)), rng.standard_normal((N, 3))
    wa, wm, wl = rng.uniform(0.5, 2, N), rng.uniform(0.5, 2, N), rng.uniform(0.5, 2, N)
    J = exact.dense_jacobian(st, Ya, Ym, wa, wm, wl)
    h = 1e-6
    Jn = np.zeros_like(J)
    for j in range(J.shape[1]):
        cols = []
        for sgn in (1.0, -1.0):
            dl, dg = np.zeros((N, 4)), np.zeros(exact.NG)
            if j < 2 * N:
                dl[j // 2, j % 2] = sgn * h
            elif j < 4 * N:
                dl[(j - 2 * N) // 2, 2 + (j - 2 * N) % 2] = sgn * h
            else:
                dg[j - 4 * N] = sgn * h
            cols.append(exact.stacked_residual(exact.apply_step(st, dl, dg), Ya, Ym, wa, wm, wl))
        Jn[:, j] = (cols[0] - cols[1]) / (2 * h)
    blocks = {"f_k": slice(0, 2 * N), "m_k": slice(2 * N, 4 * N), "H_a": slice(4 * N, 4 * N + 6),
              "v_a": slice(4 * N + 6, 4 * N + 9), "G": slice(4 * N + 9, 4 * N + 15),
              "v_m": slice(4 * N + 15, 4 * N + 18), "R": slice(4 * N + 18, 4 * N + 21),
              "d": slice(4 * N + 21, 4 * N + 22)}
    for name, sl in blocks.items():
        np.testing.assert_allclose(J[:, sl], Jn[:, sl], atol=1e-7, err_msg=name)


def test_exact_normal_equations_match_dense():
    rng = np.random.default_rng(1)
    N = 5
    st = _random_state(rng, N)
    Ya, Ym = rng.standard_normal((N, 3)), rng.standard_normal((N, 3))
    w = [rng.uniform(0.5, 2, N) for _ in range(3)]
    J = exact.dense_jacobian(st, Ya, Ym, *w)
    r = exact.stacked_residual(st, Ya, Ym, *w)
    U, W, V, gl, gg = exact.normal_equations(st, Ya, Ym, *w)
    mu = 0.3
    dl, dg, _ = exact.schur_solve(U, W, V, gl, gg, mu)
    JtJ = J.T @ J
    order = np.concatenate([np.ravel([[2 * k, 2 * k + 1, 2 * N + 2 * k, 2 * N + 2 * k + 1] for k in range(N)]),
                            4 * N + np.arange(exact.NG)])
    A = JtJ[np.ix_(order, order)]
    g = (J.T @ r)[order]
    # damping: each sample's own 4x4 block on its locals, diag(J^T J) on the globals
    Delta = np.zeros_like(A)
    for k in range(N):
        Delta[4 * k:4 * k + 4, 4 * k:4 * k + 4] = A[4 * k:4 * k + 4, 4 * k:4 * k + 4]
    Delta[4 * N:, 4 * N:] = np.diag(np.maximum(np.diag(A)[4 * N:], 1e-12))
    ref = np.linalg.solve(A + mu * Delta, -g)
    np.testing.assert_allclose(np.concatenate([dl.ravel(), dg]), ref, rtol=1e-8, atol=1e-10)
    # Marquardt's diag(J^T J) on the locals as an option of the reference
    dl_m, dg_m, _ = exact.schur_solve(U, W, V, gl, gg, mu, local="diag")
    ref_m = np.linalg.solve(A + mu * np.diag(np.maximum(np.diag(A), 1e-12)), -g)
    np.testing.assert_allclose(np.concatenate([dl_m.ravel(), dg_m]), ref_m, rtol=1e-8, atol=1e-10)
    # the fast path (tangent-space form, Sherman-Morrison, moment sums) takes the same step,
    # as tangent 3-vectors, and predicts the decrease of the linear model
    prob = exact.Problem(Ya, Ym, *w, st.P)
    x = prob.pack(st)
    res = prob.residuals(x)
    np.testing.assert_allclose(prob.cost_of(res), exact.cost(st, Ya, Ym, *w), rtol=1e-12)
    df, dm, dg2, S2, pred = prob.step(prob.system(x, res), mu)
    t1, t2 = exact.tangent_basis(st.F)
    s1, s2 = exact.tangent_basis(st.M)
    L = ref[:4 * N].reshape(N, 4)
    np.testing.assert_allclose(df.T, t1 * L[:, 0:1] + t2 * L[:, 1:2], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(dm.T, s1 * L[:, 2:3] + s2 * L[:, 3:4], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(dg2, ref[4 * N:], rtol=1e-8, atol=1e-10)
    lin = np.sum(r ** 2) - np.sum((r + J[:, order] @ ref) ** 2)     # decrease of the GN model
    np.testing.assert_allclose(pred, lin, rtol=1e-8)
    assert np.any(np.abs(ref - ref_m) > 1e-6)          # the two dampings do differ
    # at mu = 0 the Schur complement is the reference one (the Fisher information of the globals)
    np.testing.assert_allclose(exact.fast_reduced_hessian(st, Ya, Ym, *w), exact.reduced_hessian(st, Ya, Ym, *w),
                               rtol=1e-9, atol=1e-9)
    Sref = A[4 * N:, 4 * N:] - A[4 * N:, :4 * N] @ np.linalg.solve(A[:4 * N, :4 * N], A[:4 * N, 4 * N:])
    np.testing.assert_allclose(exact.reduced_hessian(st, Ya, Ym, *w), Sref, rtol=1e-9, atol=1e-9)


def test_fast_and_reference_solvers_take_the_same_path():
    truth, sim = make_data(3, plan="12")
    res = run_fit(sim)
    sa, sm = res.scale
    ya, ym = sim["Ya"] / sa, sim["Ym"] / sm
    N = len(ya)
    st0 = res.state.copy()
    st0.Ha = st0.Ha + 0.01 * np.eye(3)            # start away from the optimum
    st0.R = gauge.expm_so3([0.02, -0.01, 0.03]) @ st0.R
    w = [np.full(N, 300.0), np.full(N, 200.0), np.full(N, 1000.0)]
    st_r, r_r = exact.solve_reference(st0, ya, ym, *w)
    st_f, r_f = exact.solve(st0, ya, ym, *w)
    assert r_r.success and r_f.success and abs(r_r.nit - r_f.nit) <= 1 and r_f.nit < 10
    n = min(len(r_f.cost_history), len(r_r.cost_history))
    np.testing.assert_allclose(r_f.cost_history[:n], r_r.cost_history[:n], rtol=1e-9)
    np.testing.assert_allclose(r_f.cost, r_r.cost, rtol=1e-12)
    assert r_f.nfev <= r_f.nit + 3          # no run of futile trial steps at convergence
    np.testing.assert_allclose(st_f.Ha, st_r.Ha, atol=1e-10)
    np.testing.assert_allclose(st_f.R, st_r.R, atol=1e-10)
    np.testing.assert_allclose(st_f.F, st_r.F, atol=1e-10)


def test_paper_gradient_matches_finite_differences_block_by_block():
    rng = np.random.default_rng(2)
    N = 5
    Ya, Ym = rng.standard_normal((N, 3)), rng.standard_normal((N, 3))
    x = rng.standard_normal(9 + 3 + 3 * N + 9 + 3 + 3 * N + 9 + 1) * 0.5
    w = {"a": 1.3, "m": 0.7, "al": 2.1, "an": 0.9, "mn": 1.7, "R": 3.1}
    g = paper.gradient(x, Ya, Ym, w)
    h = 1e-6
    gn = np.array([(paper.cost(x + h * e, Ya, Ym, w) - paper.cost(x - h * e, Ya, Ym, w)) / (2 * h)
                   for e in np.eye(len(x))])
    o = np.cumsum([0, 9, 3, 3 * N, 9, 3, 3 * N, 9, 1])
    for name, a, b in zip(("H_a", "v_a", "f", "H_m", "v_m", "m", "R", "d"), o[:-1], o[1:]):
        np.testing.assert_allclose(g[a:b], gn[a:b], rtol=1e-6, atol=1e-6, err_msg=name)


def test_paper_printed_f_gradient_is_wrong():
    # The paper's printed dJ/df (signs of H y and v, lambda_al * 4 f |f|^2) disagrees with
    # finite differences; ours (corrected) agrees -- guards against "fixing" it back.
    rng = np.random.default_rng(3)
    N = 3
    Ya, Ym = rng.standard_normal((N, 3)), rng.standard_normal((N, 3))
    x = rng.standard_normal(9 + 3 + 3 * N + 9 + 3 + 3 * N + 9 + 1) * 0.5
    w = dict(paper.DEFAULT_WEIGHTS, an=2.0, al=3.0)
    Ha, va, F, Hm, vm, M, R, d = paper.unpack(x, N)
    s = d - np.sum(F * (M @ R.T), 1)
    printed = (-2 * w["a"] * (Ya @ Ha.T + F - va) + 4 * w["al"] * F * np.sum(F * F, 1)[:, None]
               - 2 * w["al"] * s[:, None] * (M @ R.T))
    ours = paper.unpack(paper.gradient(x, Ya, Ym, w), N)[2]
    assert np.max(np.abs(printed - ours)) > 0.1


# ------------------------------------------------------------------ recovery
@pytest.mark.parametrize("seed", [11, 12, 13])
def test_truth_recovery_24_poses(seed):
    truth, sim = make_data(seed)
    res = run_fit(sim)
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] <= 0.2, ev
    assert abs(ev["dip_error_deg"]) <= 0.1, ev
    assert ev["accel_TTt_rel"] < 3e-3 and ev["mag_TTt_rel"] < 5e-3, ev
    assert ev["accel_h_err"] < 2e-3 and ev["mag_h_err"] < 2e-3, ev
    assert ev["K_rel"] < 5e-3, ev
    # the gauge convention reproduces the truth's frame (truth is canonical too)
    assert ev["frame_rotation_deg"] < 0.05, ev
    assert res.quality["verdict"] == "good"
    assert res.success and res.nit < 30
    # predicted heading error is honest (same order as the actual one)
    assert 0.2 < res.quality["heading_error_deg"] / max(ev["heading_rms_deg"], 1e-3) < 5


def test_paper_section_5_2_truth_recovered_by_both_methods():
    rng = np.random.default_rng(52)
    truth = S.paper_truth()
    C = S.plan_orientations("12", rng, 20.0)
    # noise in the paper's units (m/s2, gauss), +-16 g / +-16 gauss
    sim = S.simulate(truth, C, rng, per_pose=200, accel_range_g=157, mag_range_gauss=16,
                     noise_g=3.5e-3 * 9.80665, noise_gauss=4.5e-3, quantize=False)
    for method in ("exact", "paper"):
        res = solver.fit(sim["Ya"], sim["Ym"], method=method, dip_deg=54.6025, units=("m/s2", "gauss"),
                         sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"],
                         tol=1e-10 if method == "paper" else None)
        cal = res.calibration
        ev = S.evaluate(cal, truth)
        assert abs(ev["dip_error_deg"]) < 0.15, (method, ev)
        assert ev["heading_rms_deg"] < 0.3, (method, ev)
        np.testing.assert_allclose(cal["accel"]["h"], truth["accel"]["h"], atol=0.01)
        np.testing.assert_allclose(cal["mag"]["h"], truth["mag"]["h"], atol=2e-3)
        tt = gauge.canonicalize(truth, np.eye(3))
        np.testing.assert_allclose(cal["accel"]["T"], tt["accel"]["T"], atol=0.02)
        np.testing.assert_allclose(cal["mag"]["T"], tt["mag"]["T"], atol=3e-3)
        assert abs(gauge.angle_deg(np.asarray(cal["R"])) - gauge.angle_deg(np.asarray(tt["R"]))) < 0.3
        assert np.linalg.det(cal["mag"]["T"]) > 0


def test_paper_and_exact_agree_and_exact_reaches_lower_constrained_cost():
    truth, sim = make_data(21, plan="24")
    w = dict(paper.DEFAULT_WEIGHTS)
    rp = run_fit(sim, method="paper", weights=w, tol=1e-11, robust=False)
    re_ = run_fit(sim, method="exact", weights={"a": w["a"], "m": w["m"], "al": w["al"]}, robust=False)
    # constrained cost (Eq. 12 at a feasible point) of the paper's answer vs the exact optimum
    assert re_.cost <= rp.constrained_cost * (1 + 1e-9)
    # both give the same calibration to the accuracy the GD reaches
    ev = S.evaluate(rp.calibration, re_.calibration)
    assert ev["heading_rms_deg"] < 0.05 and abs(ev["dip_error_deg"]) < 0.02, ev
    assert len(rp.cost_history) == rp.nit + 1
    assert np.all(np.diff(rp.cost_history) <= 0)       # monotone, as in the paper's Fig. 3
    # the convergence curve is in the calibration file, subsampled, first and last kept
    for r in (rp, re_):
        sv = r.calibration["solver"]
        h, every = sv["cost_history"], sv["cost_history_every"]
        assert all(isinstance(x, float) for x in h) and 2 <= len(h) <= 500
        assert h[0] == r.cost_history[0] and h[-1] == r.cost_history[-1] == r.cost
        assert sv["iterations"] == r.nit == len(r.cost_history) - 1
        # point i is iteration i * every, the last one is iteration `iterations`
        np.testing.assert_array_equal(h[:-1], r.cost_history[:-1:every][:len(h) - 1])
        assert (len(h) - 2) * every < sv["iterations"] <= (len(h) - 1) * every
    assert rp.calibration["solver"]["cost_history_every"] > 1 and len(rp.calibration["solver"]["cost_history"]) > 400
    assert re_.calibration["solver"]["cost_history_every"] == 1


def test_history_points_edge_cases():
    from dipcal.solver.core import history_points
    assert history_points([3.0]) == ([3.0], 1)
    for n in (2, 499, 500, 501, 502, 999, 1000, 1001, 123457):
        h = list(np.arange(n, 0, -1.0))
        pts, every = history_points(h)
        assert len(pts) <= 500 and pts[0] == h[0] and pts[-1] == h[-1]
        assert pts[:-1] == h[:-1:every][:len(pts) - 1]
        assert n <= 500 and every == 1 and pts == h or n > 500 and len(pts) >= 250


def test_same_data_same_answer_and_canonical_gauge():
    truth, sim = make_data(5)
    a = run_fit(sim).calibration
    b = run_fit(sim).calibration
    np.testing.assert_array_equal(np.asarray(a["accel"]["T"]), np.asarray(b["accel"]["T"]))
    Ta = np.asarray(a["accel"]["T"])
    np.testing.assert_allclose(Ta, Ta.T, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(Ta) > 0)
    P = np.diag([-1.0, 1, 1])
    TmP = np.asarray(a["mag"]["T"]) @ P
    np.testing.assert_allclose(TmP, TmP.T, atol=1e-12)
    c = gauge.canonicalize(a)
    np.testing.assert_allclose(c["accel"]["T"], a["accel"]["T"], atol=1e-12)
    np.testing.assert_allclose(c["R"], a["R"], atol=1e-12)


def test_canonical_state_undoes_any_gauge_rotation():
    # the standard errors are computed in the file's gauge whatever state the solver ends in
    # (the paper's answer has a general H_a, H_m); canonical_state must map every gauge
    # copy of a fit to the same state, leaving the cost unchanged
    from dipcal.solver import quality
    truth, sim = make_data(8)
    res = run_fit(sim)
    st = res.state
    sa, sm = res.scale
    ya, ym = sim["Ya"][res.idx] / sa, sim["Ym"][res.idx] / sm
    w = [np.full(len(ya), 1.0)] * 3
    Q, G = gauge.expm_so3([0.3, -0.2, 0.1]), gauge.expm_so3([-0.1, 0.25, 0.4])
    rot = exact.State(Q @ st.Ha, Q @ st.va, st.P.T @ G @ st.P @ st.G, st.P, G @ st.vm, Q @ st.R @ G.T, st.d,
                      st.F @ Q.T, st.M @ G.T)
    assert abs(exact.cost(rot, ya, ym, *w) - exact.cost(st, ya, ym, *w)) < 1e-9 * exact.cost(st, ya, ym, *w)
    c0, c1 = quality.canonical_state(st), quality.canonical_state(rot)
    for a in ("Ha", "va", "G", "vm", "R", "F", "M"):
        np.testing.assert_allclose(getattr(c1, a), getattr(c0, a), atol=1e-10, err_msg=a)
        np.testing.assert_allclose(getattr(c0, a), getattr(st, a), atol=1e-10, err_msg=a)   # exact is canonical
    np.testing.assert_allclose(c1.Ha, c1.Ha.T, atol=1e-14)
    assert np.all(np.linalg.eigvalsh(c1.G) > 0)


# ------------------------------------------------------------------ axis maps and signs
def test_lsm9ds1_reflection_is_carried_in_mag_T():
    truth, sim = make_data(31)
    res = run_fit(sim)
    assert np.linalg.det(res.calibration["mag"]["T"]) < 0
    np.testing.assert_array_equal(res.axis_map, np.diag([-1.0, 1, 1]))
    assert any("decided by the LSM9DS1 axis map" in n and "agrees with the expected dip" in n for n in res.notes)
    res = run_fit(sim, sensor=None)                 # no known map: the dip decides
    np.testing.assert_array_equal(res.axis_map, np.diag([-1.0, 1, 1]))
    assert any("decided by the expected dip" in n for n in res.notes)


def test_no_reflection_identity_map():
    truth, sim = make_data(32, axis_map=np.eye(3))
    res = run_fit(sim, sensor=None)
    np.testing.assert_array_equal(res.axis_map, np.eye(3))
    assert np.linalg.det(res.calibration["mag"]["T"]) > 0
    assert S.evaluate(res.calibration, truth)["heading_rms_deg"] < 0.2


def test_sign_decided_by_sensor_map_without_dip():
    truth, sim = make_data(33)
    res = run_fit(sim, dip_deg=None)
    assert any("decided by the LSM9DS1 axis map" in n for n in res.notes)
    assert abs(res.calibration["inclination_deg"] - DIP) < 0.1


def test_sign_undecidable_is_an_error():
    truth, sim = make_data(34)
    with pytest.raises(DipcalError, match="--dip"):
        run_fit(sim, dip_deg=None, sensor=None)


def test_sign_conflict_is_an_error():
    truth, sim = make_data(35)
    with pytest.raises(DipcalError, match="expects"):
        run_fit(sim, dip_deg=-DIP)


def test_southern_hemisphere_dip():
    truth, sim = make_data(36, dip_deg=-64.4)
    res = run_fit(sim, dip_deg=-64.4)
    assert abs(res.calibration["inclination_deg"] + 64.4) < 0.1


def test_180_degree_mount_detected_and_reported():
    # with the sensor named, its map is used and the data's own map is a warning with
    # numbers (R then carries the 180 deg); without it the detection decides
    flip = np.diag([1.0, -1.0, -1.0])
    truth, sim = make_data(37, mount=flip)
    res = run_fit(sim)
    np.testing.assert_array_equal(res.axis_map, np.diag([-1.0, 1, 1]))
    assert any("differs from the LSM9DS1 map by a 180 deg" in n and "fitted with the LSM9DS1 map" in n
               for n in res.notes)
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] < 0.2 and abs(ev["dip_error_deg"]) < 0.1
    assert res.quality["misalignment_deg"] > 170
    res = run_fit(sim, sensor=None)
    np.testing.assert_array_equal(res.axis_map, flip @ np.diag([-1.0, 1, 1]))
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] < 0.2 and abs(ev["dip_error_deg"]) < 0.1


# ------------------------------------------------------------------ robustness
def test_disturbed_poses_are_rejected():
    truth, sim = make_data(41, disturbed=3)
    res = run_fit(sim)
    bad = set(np.nonzero(sim["disturbed"])[0] + 1)
    found = {o["line"] for o in res.outliers}
    assert bad <= found and found <= bad | set(np.nonzero(sim["moving"])[0] + 1)
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] < 0.2 and abs(ev["dip_error_deg"]) < 0.1
    # without rejection the same data give a worse answer
    res2 = run_fit(sim, robust=False)
    assert S.evaluate(res2.calibration, truth)["heading_rms_deg"] > ev["heading_rms_deg"]


def test_moving_samples_are_rejected():
    truth, sim = make_data(42, moving=0.15)
    res = run_fit(sim)
    moving = set(np.nonzero(sim["moving"])[0] + 1)
    found = {o["line"] for o in res.outliers}
    assert found <= moving and len(found) >= 1
    assert all("moving?" in o["reason"] for o in res.outliers)
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] < 0.2 and abs(ev["dip_error_deg"]) < 0.1


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5, 6])
def test_bad_poses_of_the_faces_only_24_plan_are_found_without_swamping(seed):
    # one disturbed pose distorts a faces-only fit enough that good poses of the same face
    # look bad in the same pass (seed 4 lost three good poses that way): only the clearly
    # worst rows go per pass, and rows the refit explains again come back
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng)
    sim = S.simulate(truth, S.plan_orientations("24", rng, 0.0), rng, per_pose=100, disturbed=2, moving=0.1)
    res = run_fit(sim)
    bad = set((np.nonzero(sim["disturbed"] | sim["moving"])[0] + 1).tolist())
    assert {o["line"] for o in res.outliers} == bad
    ev = S.evaluate(res.calibration, truth)
    assert ev["heading_rms_deg"] <= 0.2 and abs(ev["dip_error_deg"]) <= 0.1 and res.quality["verdict"] == "good"


def test_inconsistent_12_pose_data_gets_a_poor_verdict_that_says_why():
    # 2 bad poses of 12 leave too little redundancy to find them: the answer is wrong, and
    # the verdict must say so and why, not look fine
    rng = np.random.default_rng(1)
    truth = S.make_truth(rng)
    sim = S.simulate(truth, S.plan_orientations("12", rng, 20.0), rng, per_pose=100, disturbed=1, moving=0.1)
    res = run_fit(sim)
    assert S.evaluate(res.calibration, truth)["heading_rms_deg"] > 1.0
    q = res.quality
    assert q["verdict"] == "poor" and q["heading_error_deg"] > 2.0
    assert q["reason"].startswith("residuals ") and "some poses disagree" in q["reason"] and "24-pose" in q["reason"]


# ------------------------------------------------------------------ degenerate data
def test_too_few_orientations():
    truth, sim = make_data(51, plan="12")
    idx = np.repeat(np.arange(4), 4)          # 16 rows, 4 orientations
    with pytest.raises(DipcalError, match="only 4 distinct gravity directions in 4 distinct poses: record the 12-pose"):
        solver.fit(sim["Ya"][idx], sim["Ym"][idx], dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))


# ------------------------------------------------------------------ the board's 24 plan on a table
def _faces_on_table(rng, tilt_deg, turn_deg):
    """The 24-pose plan as placed on a table: each face within tilt_deg, turned by hand
    within turn_deg about the vertical (gravity on 6 directions only)."""
    out = []
    for t in S.plan_targets("24"):
        C = S.target_orientation(t)
        y = np.radians(rng.uniform(-turn_deg, turn_deg))
        p, r = np.radians(rng.uniform(-tilt_deg, tilt_deg, 2)) if tilt_deg else (0.0, 0.0)
        out.append(S.euler_zyx(y, 0, 0) @ C @ S.euler_zyx(0, p, r))
    return np.array(out)


@pytest.mark.parametrize("seed", [61, 62, 63])
def test_faces_only_24_plan_is_determined_by_the_joint_fit(seed):
    # Perfectly placed: six gravity directions (an accelerometer-only ellipsoid needs nine).
    # The four headings per face pin each face's gravity direction in magnetometer axes
    # through the constant dip, so the joint fit determines everything.
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng)
    for C in (S.plan_orientations("24", rng, hand_error_deg=0.0), _faces_on_table(rng, 2.0, 20.0)):
        sim = S.simulate(truth, C, rng, per_pose=100)
        res = run_fit(sim)
        ev = S.evaluate(res.calibration, truth)
        assert ev["heading_rms_deg"] <= 0.2 and abs(ev["dip_error_deg"]) <= 0.1, ev
        assert ev["accel_TTt_rel"] < 4e-3 and ev["K_rel"] < 5e-3 and ev["frame_rotation_deg"] < 0.1, ev
        assert res.quality["verdict"] == "good"
        assert 0.2 < res.quality["heading_error_deg"] / max(ev["heading_rms_deg"], 1e-3) < 5
        assert any("axis-aligned ellipsoid" in n for n in res.notes)
        # off-diagonal accelerometer terms (cross-coupling) are recovered, not left at zero
        Ta, Tt = np.asarray(res.calibration["accel"]["T"]), np.asarray(truth["accel"]["T"])
        off = ~np.eye(3, dtype=bool)
        assert np.max(np.abs(Ta - Tt)[off]) < 0.3 * np.max(np.abs(Tt)[off]), (Ta, Tt)


def test_faces_only_without_enough_headings_is_a_clear_error():
    rng = np.random.default_rng(64)
    truth = S.make_truth(rng)
    C = S.plan_orientations("24", rng, hand_error_deg=0.0)
    one_heading = np.repeat(C[::4], 4, 0)                  # six faces, never turned
    sim = S.simulate(truth, one_heading, rng, per_pose=100)
    with pytest.raises(DipcalError, match=r"^only 6 distinct gravity directions in 6 distinct poses: record the "
                                          r"12-pose plan .*, or all six faces with four headings each"):
        run_fit(sim)
    sim = S.simulate(truth, C[:20], rng, per_pose=100)      # five faces
    with pytest.raises(DipcalError, match="only 5 distinct gravity directions in 20 distinct poses"):
        run_fit(sim)


def test_singular_information_is_an_error_not_a_poor_fit(monkeypatch):
    from dipcal.solver import quality
    truth, sim = make_data(65)
    monkeypatch.setattr(quality, "covariance",
                        lambda *a, **k: (np.full((exact.NG, exact.NG), np.inf), 1.0, float("inf")))
    with pytest.raises(DipcalError, match="do not determine all 22 calibration parameters"):
        run_fit(sim)


def test_information_matrix_of_too_few_samples_is_singular():
    from dipcal.solver import quality
    rng = np.random.default_rng(66)
    st = _random_state(rng, 3)                    # 21 residuals, 34 unknowns
    lam = {k: np.ones(3) for k in ("a", "m", "al")}
    cov, chi2, cond = quality.covariance(st, rng.standard_normal((3, 3)), rng.standard_normal((3, 3)),
                                         np.arange(3), lam)
    assert not np.all(np.isfinite(cov)) and cond == float("inf")


def test_rotations_about_one_axis():
    rng = np.random.default_rng(52)
    truth = S.make_truth(rng)
    ang = np.radians(np.arange(0, 360, 15))
    C = np.array([S.euler_zyx(0.0, 0.0, a) for a in ang])     # roll only: gravity in the y-z plane
    sim = S.simulate(truth, C, rng, per_pose=50)
    with pytest.raises(DipcalError, match="about one axis"):
        run_fit(sim)


def test_nan_rows_are_dropped_and_listed():
    truth, sim = make_data(53)
    Ya = sim["Ya"].copy()
    Ya[3, 1] = np.nan
    res = solver.fit(Ya, sim["Ym"], dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))
    assert res.outliers[0]["line"] == 4 and res.outliers[0]["file"] is None and "finite" in res.outliers[0]["reason"]
    Ya[:, 0] = np.nan
    with pytest.raises(DipcalError, match="usable rows"):
        solver.fit(Ya, sim["Ym"], dip_deg=DIP, sensor="LSM9DS1")


def test_saturated_axes():
    truth, sim = make_data(54, per_pose=20)
    Ym = sim["Ym"].copy()
    Ym[:2, 2] = 16.0
    res = solver.fit(sim["Ya"], Ym, dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"), ranges=(16.0, 16.0))
    assert sum("saturated" in o["reason"] for o in res.outliers) == 2
    Ym[:, 2] = np.clip(Ym[:, 2], -0.1, 0.1)
    with pytest.raises(DipcalError, match=r"rows saturate the magnetometer at \+-0.1 counts \(first: row \d+, "):
        solver.fit(sim["Ya"], Ym, dip_deg=DIP, sensor="LSM9DS1", ranges=(16.0, 0.1))


def test_units_mixed_up():
    truth, sim = make_data(55)
    with pytest.raises(DipcalError, match="probably m/s2"):
        solver.fit(sim["Ya"] * 9.80665, sim["Ym"], dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))
    Ya = sim["Ya"].copy()
    Ya[::2] *= 9.80665
    with pytest.raises(DipcalError, match=r"varies from 0\.\d+ \(row \d+\) to 10\.\d \(row \d+\): mixed units"):
        solver.fit(Ya, sim["Ym"], dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))
    # magnetometer: uT data labelled gauss, and the other way round
    with pytest.raises(DipcalError, match="field of 4[0-9.]+ but the log says gauss .* probably uT"):
        solver.fit(sim["Ya"], sim["Ym"] * 100, dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))
    with pytest.raises(DipcalError, match="field of 0.4[0-9]+ but the log says uT .* probably gauss"):
        solver.fit(sim["Ya"], sim["Ym"], dip_deg=DIP, sensor="LSM9DS1", units=("g", "uT"))
    with pytest.raises(DipcalError, match="probably milligauss"):
        solver.fit(sim["Ya"], sim["Ym"] * 1000, dip_deg=DIP, sensor="LSM9DS1", units=("g", "gauss"))
    # counts are not checked (the scale is the sensor's)
    solver.fit(sim["Ya"], sim["Ym"] * 1000, dip_deg=DIP, sensor="LSM9DS1", units=("g", "counts"))


# ------------------------------------------------------------------ honesty of the quality figures
def _mc_honesty(weights, runs=40, plan="12"):
    """Mean predicted standard errors against the Monte Carlo spread of the same fits."""
    rng = np.random.default_rng(77)
    truth = S.make_truth(rng)
    C = S.plan_orientations(plan, rng)
    dips, se_dip, heads, se_head, tas, se_ta = [], [], [], [], [], []
    for r in range(runs):
        sim = S.simulate(truth, C, np.random.default_rng(500 + r), per_pose=100)
        res = run_fit(sim, weights=weights)
        q = res.quality
        dips.append(res.calibration["inclination_deg"] - truth["inclination_deg"])
        se_dip.append(q["dip_se_deg"])
        heads.append(S.evaluate(res.calibration, truth)["heading_rms_deg"])
        se_head.append(q["heading_error_deg"])
        tas.append(np.asarray(res.calibration["accel"]["T"]) - np.asarray(truth["accel"]["T"]))
        se_ta.append(np.asarray(q["std_errors"]["accel_T"]))
    ratio_dip = np.mean(se_dip) / np.sqrt(np.mean(np.square(dips)))
    ratio_head = np.mean(se_head) / np.sqrt(np.mean(np.square(heads)))
    ratio_ta = np.mean(se_ta, 0) / np.sqrt(np.mean(np.square(tas), 0))
    return ratio_dip, ratio_head, ratio_ta


@pytest.mark.parametrize("weights", [None, {"a": 1.0, "m": 1.0, "al": 1.0}], ids=["ml", "given"])
def test_standard_errors_match_monte_carlo(weights):
    # 40 noise draws: the Monte Carlo RMS itself is known to about +-11 %, so 0.7..1.4 is a
    # 3-sigma band.  With given (non-ML) weights the inverse information times chi^2 is off
    # by up to 2.5x for some entries; the sandwich covariance is not.
    ratio_dip, ratio_head, ratio_ta = _mc_honesty(weights)
    assert 0.7 < ratio_dip < 1.4, ratio_dip
    assert 0.7 < ratio_head < 1.4, ratio_head
    assert np.all((ratio_ta > 0.6) & (ratio_ta < 1.5)), ratio_ta


def test_paper_stopped_by_its_time_limit_is_not_rated_good():
    # a descent cut off after its first check (iteration 64): status -2, its message in the
    # result and the file, and the verdict at best "usable" with the reason first
    _, sim = make_data(4, plan="24")
    res = run_fit(sim, method="paper", max_time_s=0.0)
    assert res.status == -2 and res.message.startswith("time limit reached")
    q = res.calibration["quality"]
    assert q["verdict"] in ("usable", "poor") and q["reason"].startswith("not converged (time limit")
    assert q["converged"] is False and res.calibration["solver"]["status"] == -2
    # the same data converged: no such reason
    res = run_fit(sim)
    assert res.status > 0 and "not converged" not in res.calibration["quality"]["reason"]


def test_one_termination_table_with_a_code_per_reason():
    from dipcal.solver import lm
    assert paper.TERMINATION_MESSAGES is lm.TERMINATION_MESSAGES
    assert len(set(lm.TERMINATION_MESSAGES.values())) == len(lm.TERMINATION_MESSAGES)
    _, sim = make_data(3, plan="24")
    res = run_fit(sim, method="paper", tol=1e-6)
    # the paper's window rule is its own code (5), not the LM's ftol-and-small-step (2)
    assert res.status == 5 and res.message == "relative decrease over %d iterations below ftol" % paper.WINDOW
    assert res.success and res.calibration["solver"]["status"] == 5
