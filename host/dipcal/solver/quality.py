"""Quality of a fit: residuals, outliers, standard errors, predicted heading error, verdict.

Standard errors, computed in the file's gauge (``canonical_state``): with the ML weights
(``exact``, the default) the covariance of the 22 global unknowns is the inverse of the
Schur complement S of J^T J (the per-sample directions profiled out), scaled by the reduced
chi-square (cost / (3N - 22)) so it is right even when the noise level was only estimated.
With weights that are not the inverse noise variances (``paper``'s fixed constants, or
weights given by the caller) that formula misstates the spread (by up to 2.5x in Monte
Carlo), so the sandwich form S^-1 (sum Bt^T Cov(r) Bt) S^-1 is used, with each sensor's
noise fitted to the magnitude residuals (``sandwich``).  Both are checked against Monte
Carlo in the tests.  The covariance is propagated to the file's quantities (T, h entries,
R angles, dip) and to the heading of a level-ish board (tilt <= 60 deg, 100 fixed test
orientations) by finite-difference Jacobians.

Verdict:
* good    -- predicted heading error <= 0.5 deg RMS, dip SE <= 0.2 deg, gravity coverage
             >= 0.1, at most 20 % of the rows rejected, fitted dip within 3 deg of the
             expected one (when known);
* usable  -- heading error <= 2 deg and coverage >= 0.03;
* poor    -- otherwise.  The reason names the first failed criterion.
"""

import math

import numpy as np

from dipcal import model_np, rotations
from dipcal.solver import exact, gauge, init

_RAD = 180.0 / math.pi


def row_scores(st, ya, ym):
    """Per-row accel magnitude error, field magnitude error and dip deviation (rad) of
    every row at the fitted state."""
    u = init.affine(ya, st.Ha, st.va)
    w = init.affine(ym, st.Hm, st.vm)
    nu = init.row_norms(u)
    nw = init.row_norms(w)
    dots = np.einsum("ij,ij->i", u, init.affine(w, st.R, np.zeros(3))) / (nu * nw)
    return nu - 1.0, nw - 1.0, np.radians(model_np.dip_deg_of_d(dots) - model_np.dip_deg_of_d(st.d))


def _globals_step(st, dg):
    """State with only the 22 globals moved (directions untouched: not needed here)."""
    new = exact.State(st.Ha + exact.sym_from(dg[0:6]), st.va + dg[6:9], st.G + exact.sym_from(dg[9:15]), st.P,
                      st.vm + dg[15:18], gauge.expm_so3(dg[18:21]) @ st.R, st.d + dg[21], st.F[:0], st.M[:0])
    return new


def _file_quantities(st, sa, sm, R_ref):
    Ta = sa * np.linalg.inv(st.Ha)
    ha = Ta @ st.va
    Tm = sm * np.linalg.inv(st.Hm)
    hm = Tm @ st.vm
    rot = gauge.logm_so3(gauge.project_so3(st.R) @ R_ref.T) * _RAD
    dip = float(model_np.dip_deg_of_d(st.d))
    return np.concatenate([Ta.ravel(), ha, Tm.ravel(), hm, rot, [dip]])


def test_orientations(k=100, max_tilt_deg=60.0, seed=12345):
    return rotations.tilted_rotations(np.random.default_rng(seed), k, max_tilt_deg)


def _headings(st, ya, ym):
    Fc = ya @ st.Ha.T - st.va
    Bc = (ym @ st.Hm.T - st.vm) @ st.R.T
    return model_np.heading_deg(Fc, Bc)


def heading_sd(st, cov, k=100, held=None):
    """Predicted RMS heading error (deg) over test orientations from the covariance of
    the globals: k orientations tilted up to 60 deg, or ``held`` = (F, B) unit gravity and
    field directions (accelerometer axes) of the orientations a log held."""
    if held is None:
        C = test_orientations(k)
        dip = math.radians(model_np.dip_deg_of_d(st.d))
        up = np.array([0.0, 0.0, 1.0])
        bw = np.array([0.0, math.cos(dip), -math.sin(dip)])
        F = np.einsum("kji,j->ki", C, up)
        B = np.einsum("kji,j->ki", C, bw)
    else:
        F, B = (np.asarray(x, float) for x in held)
        k = len(F)
    ya = (F + st.va) @ np.linalg.inv(st.Ha).T
    ym = (B @ st.R + st.vm) @ np.linalg.inv(st.Hm).T
    J = np.empty((k, exact.NG))
    eps = 1e-6
    for j in range(exact.NG):
        dg = np.zeros(exact.NG)
        dg[j] = eps
        hp = _headings(_globals_step(st, dg), ya, ym)
        dg[j] = -eps
        hm = _headings(_globals_step(st, dg), ya, ym)
        J[:, j] = ((hp - hm + 180.0) % 360.0 - 180.0) / (2 * eps)
    var = np.einsum("ki,ij,kj->k", J, cov, J)
    return float(np.sqrt(np.mean(np.maximum(var, 0.0))))


def _on_dip_cone(F, B, d):
    """B turned about F x B onto the cone f . b = d (unit rows)."""
    e = init.unit_rows(np.cross(F, B))
    h = init.unit_rows(np.cross(e, F))             # horizontal, towards the field
    s = math.sqrt(max(0.0, 1.0 - d * d))
    return h * s + F * d


def canonical_state(st):
    """The same fit in the chart's gauge (H_a symmetric positive definite, H_m = P G with G
    symmetric positive definite; f_k, m_k normalised, R projected onto SO(3)): the gauge in
    which the standard errors are computed and the calibration file is written.  Any state
    (the paper's penalised answer included) is moved by the gauge rotations
    H_a -> Q H_a, f -> Q f, R -> Q R and H_m -> G' H_m, m -> G' m, R -> R G'^T."""
    def left_polar(H):                      # H = W S, W orthogonal, S symmetric PSD
        U, sv, Vt = np.linalg.svd(H)
        return U @ Vt, Vt.T @ np.diag(sv) @ Vt
    Wa, Sa = left_polar(np.asarray(st.Ha, float))
    Q = Wa.T
    Wg, Sg = left_polar(np.asarray(st.G, float))
    Gq = st.P @ Wg.T @ st.P.T
    if np.linalg.det(Q) < 0 or np.linalg.det(Gq) < 0:
        raise ValueError("H_a or G has a negative determinant: not a valid calibration state")
    # column-major (N, 3): the solver's (3, N) view of them is no copy
    Ft = np.asarray(st.F, float).T
    Mt = np.asarray(st.M, float).T
    F = (Q @ (Ft / np.sqrt(Ft[0] * Ft[0] + Ft[1] * Ft[1] + Ft[2] * Ft[2]))).T
    M = (Gq @ (Mt / np.sqrt(Mt[0] * Mt[0] + Mt[1] * Mt[1] + Mt[2] * Mt[2]))).T
    R = Q @ gauge.project_so3(st.R) @ Gq.T
    return exact.State((Sa + Sa.T) / 2.0, Q @ st.va, (Sg + Sg.T) / 2.0, st.P, Gq @ st.vm, gauge.project_so3(R),
                       st.d, F, M)


def noise_from_residuals(st, ya, ym, base_a, base_m):
    """Per-row noise (normalised y units) of each sensor: the given per-row levels times one
    factor per sensor fitted to the magnitude residuals (|H y - v| - 1 has variance
    sigma^2 |H^T u|^2, 9 parameters per sensor), and the variance of the dip residual that
    sensor noise does not explain (0 when the dip is constant).  Returns (sig_a, sig_m, extra)."""
    N = len(ya)
    out = []
    for y, H, v, base in ((ya, st.Ha, st.va, base_a), (ym, st.Hm, st.vm, base_m)):
        z = y @ H.T - v
        nz = np.linalg.norm(z, axis=1)
        u = z / nz[:, None]
        h2 = np.sum((u @ H) ** 2, 1)
        rho = nz - 1.0
        kappa = np.sum(rho * rho / (base * base * h2)) / max(1, N - 9)
        out.append(base * math.sqrt(kappa))
    sig_a, sig_m = out
    U = init.unit_rows(ya @ st.Ha.T - st.va)
    Wm = init.unit_rows(ym @ st.Hm.T - st.vm)
    RW = Wm @ st.R.T
    RtU = U @ st.R
    s = st.d - np.sum(U * RW, 1)
    pa = RW - U * np.sum(U * RW, 1)[:, None]
    pm = RtU - Wm * np.sum(Wm * RtU, 1)[:, None]
    prop = sig_a ** 2 * np.sum((pa @ st.Ha) ** 2, 1) + sig_m ** 2 * np.sum((pm @ st.Hm) ** 2, 1)
    # excess over what the noise explains, counted only when significant (the estimate of a
    # zero excess is positive half the time; its sd is about sqrt(2 / N) mean(prop))
    extra = float(np.sum(s * s) / max(1, N - 1) - np.mean(prop))
    if extra < 2.0 * math.sqrt(2.0 / max(1, N - 1)) * float(np.mean(prop)):
        extra = 0.0
    return sig_a, sig_m, extra


def sandwich(st, Ya, Ym, wa, wm, wl, sig_a, sig_m, sig_e, chunk=4096):
    """Covariance of the globals of the weighted estimator when the weights are not the
    inverse noise variances: S^-1 (sum_k Bt_k^T Cov(r_k) Bt_k) S^-1, Bt_k = B_k - A_k U_k^-1 W_k
    the sample's Jacobian with its own unknowns eliminated, Cov(r_k) from the noise of the
    readings (r_a = wa (f - H_a y_a + v_a): wa^2 sigma_a^2 H_a H_a^T; likewise r_m) and of the
    dip (wl^2 sigma_e^2).  Returns (cov, S)."""
    N = len(Ya)
    S = np.zeros((exact.NG, exact.NG))
    meat = np.zeros((exact.NG, exact.NG))
    for a in range(0, N, chunk):
        sl = slice(a, min(N, a + chunk))
        sub = exact.State(st.Ha, st.va, st.G, st.P, st.vm, st.R, st.d, st.F[sl], st.M[sl])
        w_a, w_m, w_l = wa[sl], wm[sl], wl[sl]
        J = exact.jacobian_blocks(sub, Ya[sl], Ym[sl], w_a, w_m, w_l)
        n = sl.stop - sl.start
        A = np.zeros((n, 7, 4))
        A[:, 0:3, 0:2] = w_a[:, None, None] * J["Tf"]
        A[:, 3:6, 2:4] = w_m[:, None, None] * J["Tm"]
        A[:, 6, :] = J["Al"]
        B = np.zeros((n, 7, exact.NG))
        B[:, 0:3, exact.SLICE_A] = J["Ba"]
        B[:, 3:6, exact.SLICE_M] = J["Bm"]
        B[:, 6, exact.SLICE_L] = J["Bl"]
        At = np.transpose(A, (0, 2, 1))
        Bt = B - A @ np.linalg.solve(At @ A, At @ B)
        S += np.einsum("nip,niq->pq", Bt, Bt)
        X = np.empty_like(Bt)
        X[:, 0:3] = (w_a * sig_a[sl])[:, None, None] * np.einsum("ji,njp->nip", st.Ha, Bt[:, 0:3])
        X[:, 3:6] = (w_m * sig_m[sl])[:, None, None] * np.einsum("ji,njp->nip", st.Hm, Bt[:, 3:6])
        X[:, 6] = (w_l * sig_e)[:, None] * Bt[:, 6]
        meat += np.einsum("nip,niq->pq", X, X)
    S = (S + S.T) / 2.0
    Si = np.linalg.inv(S)
    cov = Si @ meat @ Si
    return (cov + cov.T) / 2.0, S


def take_rows(Y, idx):
    """Y[idx] (idx sorted, unique) laid out column-major, so that its (3, n) transpose is
    contiguous; Y itself (no copy) when idx is every row."""
    return Y if len(idx) == len(Y) else np.asarray(Y).T[:, idx].T


_rows = take_rows


def covariance(st, ya, ym, idx, lam, ml=True, noise=None, prior=None):
    """Covariance of the 22 globals at the (canonical) state st.

    ml=True (weights are the inverse noise variances): inverse of the reduced information S
    times the reduced chi-square (right also when the noise level was only estimated).
    ml=False (the paper's fixed constants, or user-given weights): the estimator is not the
    maximum-likelihood one and S^-1 chi^2 misstates its spread; the sandwich form
    (``sandwich``) with the noise of each sensor from the residuals (``noise_from_residuals``,
    scaled from ``noise`` = per-row (sigma_a, sigma_m) when given) is used instead."""
    wa = np.sqrt(lam["a"][idx])
    wm = np.sqrt(lam["m"][idx])
    wl = np.sqrt(lam["al"][idx])
    Ya, Ym = _rows(ya, idx), _rows(ym, idx)
    S, c = exact.fast_information(st, Ya, Ym, wa, wm, wl, prior)
    dof = max(1, 3 * len(idx) - exact.NG)
    if prior is not None:
        # the prior's information is known, not estimated: only the data's is scaled by
        # their reduced chi-square, cov = (S_data / chi2 + S_prior)^-1
        e = exact.Problem(Ya[:0], Ym[:0], wa[:0], wm[:0], wl[:0], st.P, prior).prior_residual(
            [st.Ha, st.va, st.G, st.vm, st.R, st.d])
        P2 = np.diag(prior[1])
        c = c - float(prior[1] @ (e * e))
        S = S - P2
    chi2 = c / dof
    try:
        cond = float(np.linalg.cond(S if prior is None else S + P2))
        if not np.isfinite(cond) or cond > 1e15:
            raise np.linalg.LinAlgError("singular")
        if ml and prior is not None:
            cov = np.linalg.inv(S / max(chi2, 1e-300) + P2)
        elif ml:
            cov = np.linalg.inv(S) * chi2
        else:
            base_a = np.ones(len(idx)) if noise is None else np.asarray(noise[0], float)[idx]
            base_m = np.ones(len(idx)) if noise is None else np.asarray(noise[1], float)[idx]
            sig_a, sig_m, extra = noise_from_residuals(st, Ya, Ym, base_a, base_m)
            cov, _ = sandwich(st, Ya, Ym, wa, wm, wl, sig_a, sig_m, math.sqrt(extra))
    except np.linalg.LinAlgError:
        cov = np.full((exact.NG, exact.NG), np.inf)
        cond = float("inf")
    return cov, chi2, cond


def assess(st, ya, ym, idx, lam, sa, sm, cal, dip_expected, dip_source, expected_field, units,
           outliers, n_rows, method, ml=True, noise=None, counts=None, prior=None, held_rows=None):
    """Quality record of a fit (see the module docstring).  ``noise`` = per-row (sigma_a,
    sigma_m) when the noise level is known (log sd / sqrt(n), or given); with ML weights the
    reduced chi-square then says how far the poses disagree beyond that noise.  ``counts``:
    the rows behind each unit when the units are pose means (n_rows is then the log's rows).
    ``prior``: the prior of the fit (``exact.stream_prior``), part of its information.
    ``held_rows``: rows whose orientations the predicted heading error is also given for
    (``heading_error_held_deg``: a stream's still rows)."""
    notes = []
    Yi, Mi = _rows(ya, idx), _rows(ym, idx)          # (the rows used only: no copies when all)
    ea, em, ed = row_scores(st, Yi, Mi)
    used = int(len(idx)) if counts is None else int(np.sum(np.asarray(counts)[idx]))
    q = {"rows_used": used, "rows_rejected": int(n_rows - used),
         "accel_norm_rms_pct": float(100 * np.sqrt(np.mean(ea ** 2))),
         "mag_norm_rms_pct": float(100 * np.sqrt(np.mean(em ** 2))),
         "dip_rms_deg": float(_RAD * np.sqrt(np.mean(ed ** 2)))}
    del ea, em, ed
    U = init.unit_rows(init.affine(Yi, st.Ha, st.va))
    W = init.unit_rows(init.affine(Mi, st.Hm, st.vm))
    q["gravity_coverage"] = init.coverage(U)
    q["field_coverage"] = init.coverage(W)
    q["distinct_orientations"] = init.distinct_directions(U)
    del U, W
    st2 = canonical_state(st)
    cov, chi2, cond = covariance(st2, ya, ym, idx, lam, ml=ml, noise=noise, prior=prior)
    q["covariance"] = "inverse information x reduced chi-square (ML weights)" if ml else \
        "sandwich (weights are not the inverse noise variances)"
    q["chi2_reduced"] = float(chi2)
    q["condition"] = cond
    ok_cov = np.all(np.isfinite(cov))
    R_ref = gauge.project_so3(st2.R)
    if ok_cov:
        # propagate to file quantities
        base = _file_quantities(st2, sa, sm, R_ref)
        Jq = np.empty((len(base), exact.NG))
        eps = 1e-6
        for j in range(exact.NG):
            dg = np.zeros(exact.NG)
            dg[j] = eps
            a = _file_quantities(_globals_step(st2, dg), sa, sm, R_ref)
            dg[j] = -eps
            b = _file_quantities(_globals_step(st2, dg), sa, sm, R_ref)
            Jq[:, j] = (a - b) / (2 * eps)
        # file quantities are in the canonical gauge only up to the gauge-fixing; report
        # the SEs of the chart (symmetric H_a, P * symmetric G)
        var = np.einsum("ki,ij,kj->k", Jq, cov, Jq)
        sd = np.sqrt(np.maximum(var, 0.0))
        q["std_errors"] = {"accel_T": sd[0:9].reshape(3, 3).tolist(), "accel_h": sd[9:12].tolist(),
                           "mag_T": sd[12:21].reshape(3, 3).tolist(), "mag_h": sd[21:24].tolist(),
                           "R_deg": sd[24:27].tolist(), "inclination_deg": float(sd[27])}
        q["dip_se_deg"] = float(sd[27])
        q["misalignment_se_deg"] = float(np.sqrt(np.sum(sd[24:27] ** 2)))
        q["heading_error_deg"] = heading_sd(st2, cov)
        if prior is not None:
            # the magnetometer's part alone (the rest of the covariance set to 0): what a
            # stream determines well, beside what its prior holds
            cm = np.zeros_like(cov)
            cm[exact.SLICE_M, exact.SLICE_M] = cov[exact.SLICE_M, exact.SLICE_M]
            q["heading_error_mag_deg"] = heading_sd(st2, cm)
        if held_rows is not None and len(held_rows):
            hr = np.asarray(held_rows)[:: max(1, len(held_rows) // 200)]
            Fh = init.unit_rows(init.affine(_rows(ya, hr), st2.Ha, st2.va))
            Bh = init.unit_rows(init.affine(_rows(ym, hr), st2.Hm, st2.vm)) @ st2.R.T
            # the dip of the held rows is the fitted one (the test readings of heading_sd)
            q["heading_error_held_deg"] = heading_sd(st2, cov, held=(Fh, _on_dip_cone(Fh, Bh, st2.d)))
    else:
        q["std_errors"] = None
        q["dip_se_deg"] = float("inf")
        q["heading_error_deg"] = float("inf")
    q["misalignment_deg"] = gauge.angle_deg(np.asarray(cal["R"]))
    dip_fit = cal["inclination_deg"]
    if dip_expected is not None:
        q["dip_expected_deg"] = float(dip_expected)
        q["dip_minus_expected_deg"] = float(dip_fit - dip_expected)
        if abs(dip_fit - dip_expected) > 3.0:
            notes.append("WARNING: fitted dip %.2f deg differs from %s %.2f deg by %.1f deg (magnetic "
                         "disturbance, wrong location, or wrong axis map?)"
                         % (dip_fit, dip_source or "the expected value", dip_expected, dip_fit - dip_expected))
    if expected_field is not None and units[1] in ("gauss", "uT"):
        q["field_expected"] = float(expected_field)
        ratio = cal["field"] / expected_field
        q["field_ratio"] = float(ratio)
        if abs(ratio - 1.0) > 0.15:
            notes.append("WARNING: fitted field strength %.4g %s is %.0f %% of the WMM value %.4g %s "
                         "(disturbed place, or wrong unit?)" % (cal["field"], units[1], 100 * ratio,
                                                               expected_field, units[1]))
    # verdict
    h = q["heading_error_deg"]
    rej = q["rows_rejected"] / max(1, n_rows)
    reasons = []
    if not np.isfinite(h):
        verdict, reasons = "poor", ["parameters not determined (singular information matrix)"]
    else:
        if h > 0.5:
            reasons.append("predicted heading error %.2f deg > 0.5" % h)
        if q["dip_se_deg"] > 0.2:
            reasons.append("dip standard error %.2f deg > 0.2" % q["dip_se_deg"])
        if q["gravity_coverage"] < 0.1:
            reasons.append("gravity directions poorly spread (coverage %.2f < 0.1): add poses on other faces"
                           % q["gravity_coverage"])
        if rej > 0.2:
            reasons.append("%.0f %% of rows rejected as outliers" % (100 * rej))
        if "dip_minus_expected_deg" in q and abs(q["dip_minus_expected_deg"]) > 3.0:
            reasons.append("dip %.1f deg from the expected value" % q["dip_minus_expected_deg"])
        if not reasons:
            verdict = "good"
            reasons = ["heading error %.2f deg, dip SE %.3f deg, coverage %.2f" % (h, q["dip_se_deg"],
                                                                                  q["gravity_coverage"])]
        elif h <= 2.0 and q["gravity_coverage"] >= 0.03:
            verdict = "usable"
        else:
            verdict = "poor"
        if verdict != "good" and ml and noise is not None and chi2 > 25.0:
            reasons.insert(0, "residuals %.0fx the noise of the readings: some poses disagree with the others "
                              "(magnet or steel nearby, or the board moved); record them again%s"
                           % (math.sqrt(chi2), "" if len(idx) >= 20 else
                              ", or record the 24-pose plan, whose redundancy finds bad poses"))
    q["verdict"] = verdict
    q["reason"] = "; ".join(reasons)
    q["notes"] = notes
    return q
