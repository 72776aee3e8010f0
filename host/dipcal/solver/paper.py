"""``paper``: the cost-plus-penalty function of Eq. 14 minimised by gradient descent.

Variables (as in the paper): x = [vec(H_a), v_a, f_1..f_N, vec(H_m), v_m, m_1..m_N,
vec(R), d], all free (constraints only through the penalties)::

    J(x) = la  sum |f_k - H_a y_a,k + v_a|^2 + lan sum (|f_k|^2 - 1)^2
         + lm  sum |m_k - H_m y_m,k + v_m|^2 + lmn sum (|m_k|^2 - 1)^2
         + lal sum (d - f_k^T R m_k)^2 + lR (|R R^T - I|_F^2 + (det R - 1)^2)

Gradient (derived here and checked against finite differences in the tests; the paper's
printed f and m blocks have two errors, see ../shared/notes/paper-notes.md), with
e_a,k = f_k - H_a y_a,k + v_a, n_k = |f_k|^2 - 1, s_k = d - f_k^T R m_k::

    dJ/dH_a = -2 la sum e_a,k y_a,k^T          dJ/dv_a = 2 la sum e_a,k
    dJ/df_k = 2 la e_a,k + 4 lan n_k f_k - 2 lal s_k R m_k
    (the same on the magnetometer side with R^T f_k)
    dJ/dR   = -2 lal sum s_k f_k m_k^T + 4 lR (R R^T R - R) + 2 lR (det R - 1) adj(R)^T
    dJ/dd   = 2 lal sum s_k

Step rule: Armijo backtracking line search along -grad, c = 1e-4, halving the step; the
trial step starts at twice the last accepted one.  Stopping rule: the relative decrease of
J over the last ``WINDOW`` iterations is below ``ftol`` (default 1e-9 per iteration on
average), or |grad| <= 1e-12 (1 + J); or, unconverged, ``max_iter`` (200,000) iterations
or ``MAX_TIME_S`` (60 s) of wall time, whichever comes first (status 0 / -2, with a
message that says so).  ``progress(iteration, cost)`` is called every ``PROGRESS_EVERY_S``.

Initialisation (paper, Section 3.3): H_a = I on data scaled to |y_a| ~ 1, v_a = 0;
H_m, v_m from the ellipsoid fit (times the detected axis map), d = -sin(expected dip) (the
WMM sign with f pointing up), R = I, f_k and m_k the normalised initial calibrated data.
"""

import time

import numpy as np

from dipcal.solver import exact, init, lm
from dipcal.solver.result import FitResult

DEFAULT_WEIGHTS = {"a": 1.0, "m": 1.0, "al": 1.0, "an": 1.0, "mn": 1.0, "R": 1.0}
MAX_ITER = 200000
FTOL = 1e-9
WINDOW = 20
ARMIJO_C = 1e-4
MAX_TIME_S = 60.0         # wall-clock limit of one descent (status -2 when reached)
PROGRESS_EVERY_S = 0.5
TERMINATION_MESSAGES = lm.TERMINATION_MESSAGES      # one table: 1 gradient, 5 window ftol, 6 line search,
#                                                    0 iteration limit, -2 time limit


def pack(Ha, va, F, Hm, vm, M, R, d):
    """The paper's x, with vec() column-major as in the paper."""
    return np.concatenate([np.asarray(Ha).ravel(order="F"), va, np.asarray(F).ravel(),
                           np.asarray(Hm).ravel(order="F"), vm, np.asarray(M).ravel(),
                           np.asarray(R).ravel(order="F"), [d]])


def unpack(x, N):
    i = 0
    Ha = x[i:i + 9].reshape(3, 3, order="F"); i += 9
    va = x[i:i + 3]; i += 3
    F = x[i:i + 3 * N].reshape(N, 3); i += 3 * N
    Hm = x[i:i + 9].reshape(3, 3, order="F"); i += 9
    vm = x[i:i + 3]; i += 3
    M = x[i:i + 3 * N].reshape(N, 3); i += 3 * N
    R = x[i:i + 9].reshape(3, 3, order="F"); i += 9
    d = x[i]
    return Ha, va, F, Hm, vm, M, R, d


def _adj(R):
    """adj(R) (adjugate), so d det(R)/dR = adj(R)^T."""
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            minor = np.delete(np.delete(R, i, 0), j, 1)
            C[i, j] = (-1) ** (i + j) * (minor[0, 0] * minor[1, 1] - minor[0, 1] * minor[1, 0])
    return C.T


def _terms(x, Ya, Ym):
    """The unpacked x and the residuals of Eq. 14's data and unit-norm terms."""
    Ha, va, F, Hm, vm, M, R, d = unpack(x, len(Ya))
    ea = F - Ya @ Ha.T + va
    em = M - Ym @ Hm.T + vm
    na = np.sum(F * F, 1) - 1.0
    nm = np.sum(M * M, 1) - 1.0
    return Ha, va, F, Hm, vm, M, R, d, ea, em, na, nm


def cost(x, Ya, Ym, w):
    Ha, va, F, Hm, vm, M, R, d, ea, em, na, nm = _terms(x, Ya, Ym)
    s = d - np.sum(F * (M @ R.T), 1)
    E = R @ R.T - np.eye(3)
    return float(w["a"] * np.sum(ea * ea) + w["an"] * np.sum(na * na) + w["m"] * np.sum(em * em)
                 + w["mn"] * np.sum(nm * nm) + w["al"] * np.sum(s * s)
                 + w["R"] * (np.sum(E * E) + (np.linalg.det(R) - 1.0) ** 2))


def gradient(x, Ya, Ym, w):
    """Analytic gradient of Eq. 14 (corrected), same layout as x."""
    Ha, va, F, Hm, vm, M, R, d, ea, em, na, nm = _terms(x, Ya, Ym)
    RM = M @ R.T
    RtF = F @ R
    s = d - np.sum(F * RM, 1)
    gHa = -2.0 * w["a"] * ea.T @ Ya
    gva = 2.0 * w["a"] * ea.sum(0)
    gF = 2.0 * w["a"] * ea + 4.0 * w["an"] * na[:, None] * F - 2.0 * w["al"] * s[:, None] * RM
    gHm = -2.0 * w["m"] * em.T @ Ym
    gvm = 2.0 * w["m"] * em.sum(0)
    gM = 2.0 * w["m"] * em + 4.0 * w["mn"] * nm[:, None] * M - 2.0 * w["al"] * s[:, None] * RtF
    gR = (-2.0 * w["al"] * (F * s[:, None]).T @ M + 4.0 * w["R"] * (R @ R.T @ R - R)
          + 2.0 * w["R"] * (np.linalg.det(R) - 1.0) * _adj(R).T)
    gd = 2.0 * w["al"] * np.sum(s)
    return pack(gHa, gva, gF, gHm, gvm, gM, gR, gd)


def constrained_cost(Ha, va, F, Hm, vm, M, R, d, Ya, Ym, w):
    """Eq. 12 (the constrained cost of Eq. 13) at the feasible point obtained by normalising
    f_k, m_k and projecting R onto SO(3); lambdas a, m, al from ``w`` (scalars or rows)."""
    from dipcal.solver import gauge
    F = init.unit_rows(F)
    M = init.unit_rows(M)
    R = gauge.project_so3(R)
    ea = F - Ya @ Ha.T + va
    em = M - Ym @ Hm.T + vm
    s = d - np.sum(F * (M @ R.T), 1)
    la = np.broadcast_to(w["a"], (len(Ya),))
    lm = np.broadcast_to(w["m"], (len(Ya),))
    ll = np.broadcast_to(w["al"], (len(Ya),))
    return float(np.sum(la * np.sum(ea * ea, 1)) + np.sum(lm * np.sum(em * em, 1)) + np.sum(ll * s * s))


def gradient_descent(x0, Ya, Ym, w, max_iter=MAX_ITER, ftol=FTOL, window=WINDOW, keep_history=True,
                     max_time_s=MAX_TIME_S, progress=None, progress_every_s=PROGRESS_EVERY_S):
    """Armijo-backtracking gradient descent; returns (x, info) with info's status one of
    ``TERMINATION_MESSAGES``.  ``progress(iteration, cost)`` is called about every
    ``progress_every_s`` seconds (and at the end); the descent stops after ``max_iter``
    iterations (status 0) or ``max_time_s`` seconds (status -2)."""
    t_start = time.perf_counter()
    t_report = t_start
    x = np.array(x0, float)
    J = cost(x, Ya, Ym, w)
    hist = [J]
    t = 1e-3
    nfev = 1
    status = 0
    nit = 0
    for it in range(max_iter):
        g = gradient(x, Ya, Ym, w)
        gg = float(g @ g)
        if np.sqrt(gg) <= 1e-12 * (1.0 + J):
            status = 1
            break
        t *= 2.0
        while True:
            xn = x - t * g
            Jn = cost(xn, Ya, Ym, w)
            nfev += 1
            if Jn <= J - ARMIJO_C * t * gg:
                break
            t *= 0.5
            if t < 1e-30:
                break
        if t < 1e-30:
            status = 6
            break
        x, J = xn, Jn
        nit = it + 1
        if keep_history:
            hist.append(J)
        if nit > window and len(hist) > window:
            old = hist[-1 - window]
            if (old - J) <= ftol * window * max(J, 1e-300):
                status = 5
                break
        if nit % 64 == 0:
            now = time.perf_counter()
            if progress is not None and now - t_report >= progress_every_s:
                t_report = now
                progress(nit, J)
            if max_time_s is not None and now - t_start > max_time_s:
                status = -2
                break
    if progress is not None:
        progress(nit, J)
    message = TERMINATION_MESSAGES[status]
    if status == -2:
        message += " (%g s, %d iterations; the paper's gradient descent needs many thousands of iterations: " \
                   "use --method exact)" % (max_time_s, nit)
    elif status == 0:
        message += " (%d)" % max_iter
    elif status == 5:
        message = "relative decrease over %d iterations below ftol" % window
    return x, {"status": status, "message": message, "nit": nit, "nfev": nfev, "cost": J, "history": hist}


def solve(st, Ya, Ym, w=None, max_iter=MAX_ITER, ftol=FTOL, max_time_s=MAX_TIME_S, progress=None):
    """Run the paper's method from an exact.State (its F, M, Ha, ... as the start); limits
    and ``progress`` as in ``gradient_descent``."""
    w = dict(DEFAULT_WEIGHTS if w is None else w)
    t0 = time.perf_counter()
    N = len(Ya)
    x0 = pack(st.Ha, st.va, st.F, st.Hm, st.vm, st.M, st.R, st.d)
    x, info = gradient_descent(x0, Ya, Ym, w, max_iter=max_iter, ftol=ftol, max_time_s=max_time_s,
                              progress=progress)
    el = time.perf_counter() - t0
    Ha, va, F, Hm, vm, M, R, d = unpack(x, N)
    out = exact.State(Ha, va, st.P.T @ Hm, st.P, vm, R, float(np.clip(d, -1, 1)), F, M)
    res = FitResult(method="paper", state=out, cost=info["cost"], cost_history=info["history"],
                    nit=info["nit"], nfev=info["nfev"], status=info["status"], message=info["message"],
                    success=info["status"] > 0, time_s=el, weights=w,
                    constrained_cost=constrained_cost(Ha, va, F, Hm, vm, M, R, d, Ya, Ym, w),
                    penalty_violation={"max_abs_|f|-1": float(np.max(np.abs(np.linalg.norm(F, axis=1) - 1))),
                                       "max_abs_|m|-1": float(np.max(np.abs(np.linalg.norm(M, axis=1) - 1))),
                                       "|RR^T-I|": float(np.linalg.norm(R @ R.T - np.eye(3))),
                                       "det R": float(np.linalg.det(R))})
    return out, res
