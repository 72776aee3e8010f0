"""The gyroscope from a pose session: ``y_g = T_g w + h_g`` from the still poses and the raw
gyro samples of the moves between them (issue 15; the moves file, ``dipcal.moves``).

w is the angular rate in the accelerometer's calibrated axes, the frame of the pose fit's
``f`` and ``b = R m``.  Two kinds of term, x = (vec P, h), ``P = T_g^-1``, h in rad/s:

* **still**: each pose's still gx,gy,gz mean ``m_p`` with its standard error
  ``gx_sd / sqrt(n)``: residual ``(m_p - h) / se_p``.  The Earth's rate (below 0.0042 dps)
  is in these means and is not modelled: it is counted as noise of that size.
* **move** a -> b (consecutive usable poses): the calibrated gyro integrated over the move's
  samples (trapezoid, ``G = E_1 ... E_n``, ``E_k = exp([P (ybar_k - h) dt_k]x)``, the scheme
  of ``solver.gyro``) must carry the poses' directions: residual ``[f_b x G^T f_a ; b_b x
  G^T b_a]`` (6 numbers, |r| = sine of the angle missed).

The move residuals are weighted by their full covariance (generalised least squares): the
poses' direction noise (``sd_f``, ``sd_b``: a pose shared by two moves correlates them) and
the gyro's white noise integrated over each move (``sd_g`` per sample, from the still
windows' gx_sd).  With that covariance ``crb`` gives the Cramer-Rao bound of (T_g, h_g) of
this linearised model (``res.crb_T``, ``res.crb_h`` at the estimate); the standard errors are
the same matrix with a weak prior on P (``PRIOR_SD``), times the reduced chi-square when that
is above 1.  Solved by ``lm.levenberg_marquardt`` with
analytic derivatives (``solver.gyro``'s prefix products and right Jacobians).

Robust: a move whose residual is far beyond its noise (a pose logged while the hand still
moved, a bump, a wrong orientation) is resolved by dropping one of its poses (its two moves
become one, the gyro integrates straight through) or the move itself, whichever fits the
rest best; a still mean far beyond its noise is dropped.  Observability: a column c of T_g
is determined only by turning about the accelerometer's c axis; a term whose standard error
is above ``MAX_T_SE`` is refused with the turning per axis (``turning_deg``).

    res = fit_gyro_poses(f, b, pose, g_mean, g_sd, n, moves_t_s, moves_k, moves_y, unit="dps")
    res.success, res.reason, res.T, res.h, res.T_se, res.h_se, res.crb_T, res.crb_h, res.moves
"""

import math
import time

import numpy as np

from dipcal.solver import gauge, lm
from dipcal.solver.gyro import UNITS, LMModel, expm, jac_right, logm, prefix_products
from dipcal.solver.result import FitResult

EARTH_RATE_DPS = 0.0042   # the Earth's rotation, at most (in the still means, not modelled)
MIN_MOVES = 3             # moves needed at all
MAX_T_SE = 0.01           # a T_g term with a standard error above 1 % is not determined
MAX_GAP_S = 0.5           # a step between samples longer than this breaks the integration
CHI2_OUT = 23.5           # a move's chi-square (4 dof) beyond this x the median scale is an outlier
CHI2_OUT_STILL = 21.1     # a still mean's (3 dof, p = 1e-4)
CHI2_MEDIAN_4 = 3.357     # median of chi-square with 4 dof
MAX_DROP_FRACTION = 0.2   # at most 20 % of the poses dropped as outliers
PASSES = 3                # covariance (at the current x) <-> fit
SAT_FRACTION = 0.98       # a session whose largest |sample| reaches 98 % of the gyro's range ...
SAT_CLIP = 0.995          # ... clips there: a move with a sample within 0.5 % of it is dropped
GOOD_T_SE = 0.002         # verdict good: T_g standard errors within 0.2 % ...
GOOD_DRIFT = 1.0          # ... and the bias's heading drift within 1 deg per minute ...
GOOD_MOVES = 6            # ... from 6 moves or more (3 determine T_g exactly: nothing checks them) ...
GOOD_CHI2 = 4.0           # ... that agree with the poses within 2x their noise (reduced chi-square)
PRIOR_SD = 0.1            # a weak prior holds P within 10 % of the start's signed permutation
                          # (what the moves leave open stays defined; it is not in the bound)
POOR_CHI2 = 100.0         # the moves disagree with the poses 10x beyond their noise: poor


def _skew(v):
    z = np.zeros(len(v))
    return np.stack([np.stack([z, -v[:, 2], v[:, 1]], -1), np.stack([v[:, 2], z, -v[:, 0]], -1),
                     np.stack([-v[:, 1], v[:, 0], z], -1)], 1)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v, axis=1, keepdims=True)


class Problem:
    """The samples of the chained moves and the terms.  ``y`` (N, 3) rad/s, ``dt`` (N,) the
    step into each sample (0 where the chain breaks); a move term m joins poses ``a[m]`` ->
    ``b[m]`` integrating the steps into samples ``s0[m]+1 .. s1[m]``; ``fa, fb, ba, bb`` the
    unit directions at its ends.  Still terms: ``still_means`` (K, 3) rad/s, ``still_se``
    (K, 3), ``still_use`` (K,) bool.  ``sd_f, sd_b`` (K,) direction noise (rad) per pose,
    ``sd_g`` (3,) rad/s per sample."""

    def __init__(self, y, dt, f, b, still_means, still_se, sd_f, sd_b, sd_g):
        self.y, self.dt = y, dt
        self.ybar = np.concatenate([y[:1], (y[1:] + y[:-1]) / 2.0])
        self.f, self.b = _unit(f), _unit(b)
        self.still_means, self.still_se = still_means, still_se
        self.still_use = np.ones(len(f), bool)
        self.sd_f, self.sd_b, self.sd_g = sd_f, sd_b, sd_g
        self.set_terms(np.zeros(0, int), np.zeros(0, int), np.zeros(0, int), np.zeros(0, int))
        self.L = np.zeros((0, 0))
        self.P0, self.prior = np.eye(3), True

    def set_terms(self, a, b, s0, s1):
        self.a, self.b_, self.s0, self.s1 = (np.asarray(v, np.int64) for v in (a, b, s0, s1))

    @staticmethod
    def unpack(x):
        return x[:9].reshape(3, 3), x[9:]

    def integrate(self, x):
        P, h = self.unpack(x)
        phi = ((self.ybar - h) @ P.T) * self.dt[:, None]
        return blocked_prefix(expm(phi)), phi

    def rotations(self, Q):
        return np.swapaxes(Q[self.s0], 1, 2) @ Q[self.s1]

    def move_residuals(self, x, Q=None, G=None):
        """(M, 6) raw residuals and the carried directions p = G^T v_a of f and b (M, 3 each)."""
        if G is None:
            G = self.rotations(self.integrate(x)[0] if Q is None else Q)
        pf = np.einsum("kba,kb->ka", G, self.f[self.a])
        pb = np.einsum("kba,kb->ka", G, self.b[self.a])
        r = np.concatenate([np.cross(self.f[self.b_], pf), np.cross(self.b[self.b_], pb)], 1)
        return r, pf, pb

    def move_jacobian(self, x, Q, phi):
        """(M, 6, 12) d r / d x (right perturbation d of G: dr/dd = [v_b]x [p]x)."""
        P, h = self.unpack(x)
        W = Q @ jac_right(phi) * self.dt[:, None, None]
        z = self.ybar - h
        Z = np.einsum("kca,kb->kcab", W, z).reshape(len(W), 3, 9)
        cW = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(W, 0)])
        cZ = np.concatenate([np.zeros((1, 3, 9)), np.cumsum(Z, 0)])
        i, j = self.s0 + 1, self.s1 + 1
        _, pf, pb = self.move_residuals(x, Q)
        D = self.d_of_r(pf, pb)
        QjT = np.swapaxes(Q[self.s1], 1, 2)
        JP = D @ (QjT @ (cZ[j] - cZ[i]))
        Jh = -D @ (QjT @ ((cW[j] - cW[i]) @ P))
        return np.concatenate([JP, Jh], 2)

    def d_of_r(self, pf, pb):
        """(M, 6, 3): the residual's derivative by the right perturbation of G."""
        return np.concatenate([_skew(self.f[self.b_]) @ _skew(pf), _skew(self.b[self.b_]) @ _skew(pb)], 1)

    def move_covariance(self, x):
        """(6M, 6M) covariance of the stacked move residuals: the poses' direction noise (a pose
        shared by two moves correlates them) and the gyro's noise integrated over each move."""
        P, h = self.unpack(x)
        Q, phi = self.integrate(x)
        _, pf, pb = self.move_residuals(x, Q)
        M = len(self.a)
        D = self.d_of_r(pf, pb)
        W = Q @ jac_right(phi) * self.dt[:, None, None] @ P * self.sd_g[None, None, :]
        cWW = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(W @ np.swapaxes(W, 1, 2), 0)])
        i, j = self.s0 + 1, self.s1 + 1
        QjT = np.swapaxes(Q[self.s1], 1, 2)
        cd = QjT @ (cWW[j] - cWW[i]) @ np.swapaxes(QjT, 1, 2)           # (M, 3, 3) cov of d
        S = np.zeros((6 * M, 6 * M))
        for m in range(M):
            S[6 * m:6 * m + 6, 6 * m:6 * m + 6] = D[m] @ cd[m] @ D[m].T
        # direction noise: r_f = [f_b]x G^T df_a - [f_b]x df_b (likewise b); df ~ sd^2 (I - f f^T)
        K = len(self.f)
        B = np.zeros((6 * M, 6 * K))
        G = self.rotations(Q)
        for m in range(M):
            a, b = self.a[m], self.b_[m]
            Fb, Bb = gauge.skew(self.f[b]), gauge.skew(self.b[b])
            B[6 * m:6 * m + 3, 6 * a:6 * a + 3] += Fb @ G[m].T
            B[6 * m + 3:6 * m + 6, 6 * a + 3:6 * a + 6] += Bb @ G[m].T
            B[6 * m:6 * m + 3, 6 * b:6 * b + 3] -= Fb       # -[p]x to first order, normal to f_b
            B[6 * m + 3:6 * m + 6, 6 * b + 3:6 * b + 6] -= Bb
        C = np.zeros((6 * K, 6 * K))
        for p in range(K):
            C[6 * p:6 * p + 3, 6 * p:6 * p + 3] = self.sd_f[p] ** 2 * (np.eye(3) - np.outer(self.f[p], self.f[p]))
            C[6 * p + 3:6 * p + 6, 6 * p + 3:6 * p + 6] = self.sd_b[p] ** 2 * (np.eye(3) - np.outer(self.b[p],
                                                                                                   self.b[p]))
        return S + B @ C @ B.T

    def set_weights(self, x):
        """The whitening L (L^T L = the pseudo-inverse of the move residuals' covariance)."""
        S = self.move_covariance(x)
        val, vec = np.linalg.eigh((S + S.T) / 2.0)
        keep = val > 1e-9 * max(float(val.max()), 1e-300) if len(val) else val > 0
        self.L = (vec[:, keep] / np.sqrt(val[keep])).T
        self.S = S
        self.rank = int(keep.sum())

    def residuals(self, x, with_jacobian=False):
        P, h = self.unpack(x)
        Q, phi = self.integrate(x)
        r, _, _ = self.move_residuals(x, Q)
        u = self.still_use
        rs = ((self.still_means - h) / self.still_se)[u].ravel()
        rp = (P - self.P0).ravel() / PRIOR_SD if self.prior else np.zeros(0)
        res = np.concatenate([self.L @ r.ravel(), rs, rp])
        if not with_jacobian:
            return res, r
        Jm = self.move_jacobian(x, Q, phi).reshape(-1, 12)
        Js = np.zeros((int(u.sum()), 3, 12))
        Js[:, :, 9:] = -np.eye(3)[None] / self.still_se[u][:, :, None]
        Jp = np.hstack([np.eye(9) / PRIOR_SD, np.zeros((9, 3))]) if self.prior else np.zeros((0, 12))
        return res, r, np.concatenate([self.L @ Jm, Js.reshape(-1, 12), Jp])

    def move_chi2(self, r):
        """Each move's chi-square against its own (marginal) covariance (4 dof)."""
        out = np.zeros(len(self.a))
        for m in range(len(self.a)):
            Sm = self.S[6 * m:6 * m + 6, 6 * m:6 * m + 6]
            out[m] = float(r[m] @ np.linalg.pinv(Sm, rcond=1e-9, hermitian=True) @ r[m])
        return out


# ---------------------------------------------------------------- building the problem

def _check(name, a, shape):
    a = np.asarray(a, float)
    if a.shape != shape:
        raise ValueError("fit_gyro_poses: %s has shape %s, expected %s" % (name, a.shape, shape))
    bad = np.flatnonzero(~np.all(np.isfinite(a.reshape(len(a), -1)), axis=1))
    if len(bad):
        raise ValueError("fit_gyro_poses: %s row %d is not finite (%s); drop that pose or sample"
                         % (name, bad[0], a[bad[0]].tolist()))
    return a


def chain(pose, moves_t_s, moves_k, moves_y, scale, range_unit=None):
    """The moves' samples in pose order: (y rad/s, t, dt, first and last sample of each pose's
    move (-1 when absent), notes).  dt is 0 where the chain breaks (a move missing, a gap)."""
    notes = []
    order = []
    first = np.full(len(pose), -1, np.int64)
    last = np.full(len(pose), -1, np.int64)
    known = set(int(p) for p in pose)
    for k in sorted(set(int(v) for v in np.unique(moves_k)) - known):
        notes.append("move %d: no pose %d in the log; its samples are not used" % (k, k))
    n = 0
    # saturation: a clipped axis sits at the chip's digital full scale (the LSM9DS1's 245 dps
    # range reads up to 286.7 dps), the session's largest |sample|; only when that reaches the
    # stated range
    peak = float(np.max(np.abs(moves_y))) if len(moves_y) else 0.0
    clip = peak * SAT_CLIP if range_unit is not None and peak >= SAT_FRACTION * range_unit else None
    for p in range(len(pose) - 1):
        idx = np.flatnonzero(moves_k == pose[p])
        if len(idx) < 2:
            continue
        idx = idx[np.argsort(moves_t_s[idx], kind="stable")]
        if clip is not None and np.any(np.abs(moves_y[idx]) >= clip):
            notes.append("move %d dropped: the gyro saturated (it reads %.4g, its full scale; the range is %.4g); "
                         "turn more slowly" % (pose[p], peak, range_unit))
            continue
        order.append(idx)
        first[p], last[p] = n, n + len(idx) - 1
        n += len(idx)
    if not order:
        z = np.zeros(0)
        return np.zeros((0, 3)), z, z, first, last, notes
    idx = np.concatenate(order)
    t = np.asarray(moves_t_s, float)[idx]
    y = np.asarray(moves_y, float)[idx] * scale
    dt = np.concatenate([[0.0], np.diff(t)])
    dt[(dt <= 0) | (dt > MAX_GAP_S)] = 0.0
    starts = first[first >= 0]
    cut = np.zeros(len(t), bool)
    cut[starts] = True
    # the step into a move's first sample spans the next pose's still window: kept when the
    # previous pose's move is the one before it in the log
    for p in range(1, len(pose) - 1):
        if first[p] >= 0 and first[p - 1] >= 0:
            cut[first[p]] = False
    dt[cut] = 0.0
    return y, t, dt, first, last, notes


def _terms(use, first, last, dt):
    """Move terms between consecutive usable poses whose moves are all present and unbroken."""
    a, b, s0, s1 = [], [], [], []
    brk = np.concatenate([[0], np.cumsum(dt == 0)])        # breaks counted up to each sample
    ids = np.flatnonzero(use)
    for u, v in zip(ids[:-1], ids[1:]):
        if np.any(first[u:v] < 0):
            continue
        i, j = int(first[u]), int(last[v - 1])
        if brk[j + 1] - brk[i + 1] > 0:                    # a break among the steps i+1..j
            continue
        a.append(u)
        b.append(v)
        s0.append(i)
        s1.append(j)
    return a, b, s0, s1


def turning_deg(prob, x):
    """Turning of the moves about each accelerometer axis (deg, root of the sum of squares of
    the rotation vectors' components) and the rotation vectors (M, 3) deg."""
    Q, _ = prob.integrate(x)
    th = np.degrees(logm(prob.rotations(Q))) if len(prob.a) else np.zeros((0, 3))
    return np.sqrt(np.sum(th ** 2, 0)), th


def blocked_prefix(E, block=64):
    """Q_k = E_0 ... E_k (``gyro.prefix_products``'s result) in blocks: a log-depth scan within
    blocks of ``block`` rows, then over the blocks' totals (about half the products)."""
    n = len(E)
    if n <= 2 * block:
        return prefix_products(E)
    m = n // block * block
    Q = np.empty_like(E)
    W = E[:m].reshape(-1, block, 3, 3).copy()            # (blocks, block, 3, 3)
    s = 1
    while s < block:                                     # within each block, all blocks at once
        W[:, s:] = W[:, :-s] @ W[:, s:]
        s *= 2
    tot = prefix_products(W[:, -1].copy())               # prefix of the blocks' totals
    W[1:] = tot[:-1, None] @ W[1:]
    Q[:m] = W.reshape(-1, 3, 3)
    if m < n:
        Q[m:] = prefix_products(E[m:])
        Q[m:] = Q[m - 1] @ Q[m:]
    return Q


def _start(prob, h0):
    """The signed axis permutation (P) that carries the poses best, with h0.  Two integrations
    serve all 48: exp([S v]x) = S exp([v]x) S^T for a rotation S, and an improper S is -S' with
    S' a rotation (the gyro integrated with P = -I)."""
    best = None
    G = {}
    for sign in (1.0, -1.0):
        G[sign] = prob.rotations(prob.integrate(np.concatenate([sign * np.eye(3).ravel(), h0]))[0])
    for S in gauge.signed_permutations():
        x = np.concatenate([S.ravel(), h0])
        sign = 1.0 if np.linalg.det(S) > 0 else -1.0
        R = sign * S
        r, _, _ = prob.move_residuals(x, G=R[None] @ G[sign] @ R.T[None])
        c = float(np.sum(np.log1p(np.sum(r * r, 1) / 0.01)))
        if best is None or c < best[0]:
            best = (c, x)
    return best[1]


def _solve(prob, x):
    info = {"status": 0, "message": "not run", "nit": 0}
    nit = 0
    for _ in range(PASSES):
        prob.set_weights(x)
        x, info = lm.levenberg_marquardt(LMModel(prob), x, max_iter=50, ftol=1e-12, xtol=1e-12)
        nit += info["nit"]
    info["nit"] = nit
    return x, info


def _cost_dof(prob, x):
    res, r = prob.residuals(x)
    if prob.prior:
        res = res[:-9]
    dof = max(1, prob.rank + 3 * int(prob.still_use.sum()) - 12)
    return float(res @ res), dof, r


def information(prob, x, prior=False):
    """J^T J of the whitened terms at x (the Fisher information of (vec P, h) in rad/s), with
    the weak prior or without it (the data's alone)."""
    prob.set_weights(x)
    keep, prob.prior = prob.prior, prior
    try:
        _, _, J = prob.residuals(x, with_jacobian=True)
    finally:
        prob.prior = keep
    return J.T @ J


def _to_T(cov, T, s):
    """Covariance of (vec T, h in unit) from that of (vec P, h rad/s)."""
    K = -np.einsum("ia,bj->ijab", T, T).reshape(9, 9)           # dT = -T dP T
    A = np.zeros((12, 12))
    A[:9, :9] = K
    A[9:, 9:] = np.eye(3) / s
    return A @ cov @ A.T


def crb(prob, x, unit="dps"):
    """Cramer-Rao bound of (T_g, h_g) at x for the problem's noise: (cov 12x12 of vec T and h in
    unit, T sd 3x3, h sd 3)."""
    H = information(prob, x)
    cov = _to_T(np.linalg.pinv(H), np.linalg.inv(x[:9].reshape(3, 3)), UNITS[unit])
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return cov, sd[:9].reshape(3, 3), sd[9:]


def _fail(reason, unit, **extra):
    out = FitResult(method="gyro-poses", success=False, reason=reason, message="gyro not fitted: " + reason,
                    unit=unit, T=None, h=None, T_se=None, h_se=None)
    out.update(extra)
    return out


def build(f, b, pose, g_mean, g_sd, n, moves_t_s, moves_k, moves_y, unit="dps", sd_f=None, sd_b=None,
          use=None, range_unit=None):
    """(Problem, chain, notes) of a session (see ``fit_gyro_poses``); ValueError for bad input."""
    if unit not in UNITS:
        raise ValueError("fit_gyro_poses: unit %r is not one of %s" % (unit, ", ".join(sorted(UNITS))))
    s = UNITS[unit]
    K = len(np.asarray(pose))
    f, b = _check("f", f, (K, 3)), _check("b", b, (K, 3))
    g_mean, g_sd = _check("g_mean", g_mean, (K, 3)), _check("g_sd", g_sd, (K, 3))
    n = _check("n", n, (K,))
    pose = np.asarray(pose, np.int64)
    N = len(np.asarray(moves_k))
    mt, my = _check("moves_t_s", moves_t_s, (N,)), _check("moves_y", moves_y, (N, 3))
    mk = np.asarray(moves_k, np.int64)
    if len(np.unique(pose)) != K:
        raise ValueError("fit_gyro_poses: pose numbers repeat (%s); each pose row has its own number" % pose.tolist())
    if np.any(n < 1):
        raise ValueError("fit_gyro_poses: n below 1 at pose %d" % pose[int(np.argmin(n))])
    if np.any(g_sd <= 0):
        raise ValueError("fit_gyro_poses: g_sd is not positive at pose %d; the still windows' gyro sd "
                         "are needed (the log's gx_sd,gy_sd,gz_sd)" % pose[int(np.argmin(g_sd.min(1)))])
    sd_g = np.sqrt(np.median(g_sd ** 2, 0)) * s                      # rad/s per sample
    se = g_sd * s / np.sqrt(n)[:, None]
    se = np.sqrt(se ** 2 + (math.radians(EARTH_RATE_DPS) ** 2) / 3.0)
    sd_f = np.full(K, 1e-3) if sd_f is None else _check("sd_f", np.broadcast_to(sd_f, (K,)), (K,))
    sd_b = np.full(K, 1e-3) if sd_b is None else _check("sd_b", np.broadcast_to(sd_b, (K,)), (K,))
    y, t, dt, first, last, notes = chain(pose, mt, mk, my, s, range_unit)
    prob = Problem(y, dt, f, b, g_mean * s, se, np.asarray(sd_f, float), np.asarray(sd_b, float), sd_g)
    prob.t, prob.pose = t, pose
    prob.first, prob.last = first, last
    prob.use = np.ones(K, bool) if use is None else np.asarray(use, bool).copy()
    prob.still_use = prob.use.copy()
    prob.set_terms(*_terms(prob.use, first, last, dt))
    return prob, notes


def _refit(prob, x, use, still_use):
    prob.use = use
    prob.still_use = still_use
    prob.set_terms(*_terms(use, prob.first, prob.last, prob.dt))
    if len(prob.a) < MIN_MOVES:
        return None
    x, info = _solve(prob, x)
    c, dof, r = _cost_dof(prob, x)
    return x, info, c, dof, r


def _scaled_chi2(prob, r):
    z = prob.move_chi2(r)
    scale = max(1.0, float(np.median(z)) / CHI2_MEDIAN_4) if len(z) >= 5 else 1.0
    return z, z / scale


def fit_gyro_poses(f, b, pose, g_mean, g_sd, n, moves_t_s, moves_k, moves_y, unit="dps", sd_f=None,
                   sd_b=None, use=None, range_unit=None):
    """Fit ``y_g = T_g w + h_g`` from a pose session (see the module's docstring).

    Per pose (K rows, in the log's order): f, b (K, 3) calibrated gravity and field (any
    length), ``pose`` (K,) numbers, ``g_mean``, ``g_sd`` (K, 3) the still windows' gyro means
    and per-sample sds in ``unit``, ``n`` (K,) their samples, ``sd_f``, ``sd_b`` (K,) the
    direction noise of f and b (rad; default 1e-3), ``use`` (K,) the poses the accel/mag fit
    trusts.  Per sample (N): ``moves_t_s`` seconds, ``moves_k`` the move (= the pose number it
    starts from), ``moves_y`` (N, 3) raw gyro in ``unit``.  ``range_unit``: the gyro's full
    scale (a move with a sample at it is dropped).

    Returns a FitResult: success, reason, message, unit, T, h, T_se, h_se, cov_T_h (12x12),
    crb_T, crb_h, crb_cov_T_h (the Cramer-Rao bound at the estimate: sds and covariance), moves (one record per move term:
    poses, turn_deg, error raw/calibrated deg, chi2, outlier), dropped_poses, dropped_still,
    turning_deg (per axis), chi2_reduced, sd_g (per sample, unit), drift_deg_per_min,
    turn_error_pct, notes, nit, status, time_s."""
    t0 = time.perf_counter()
    s = UNITS[unit]
    prob, notes = build(f, b, pose, g_mean, g_sd, n, moves_t_s, moves_k, moves_y, unit, sd_f, sd_b, use,
                        range_unit)
    pose = np.asarray(pose, np.int64)
    K = len(pose)
    common = dict(notes=notes, n_poses=K, sd_g=(prob.sd_g / s).tolist())
    if len(prob.a) < MIN_MOVES:
        return _fail("only %d moves between usable poses with their gyro samples (need %d): record the session "
                     "with the logger's moves file (every pose's move kept)" % (len(prob.a), MIN_MOVES), unit,
                     n_moves=int(len(prob.a)), **common)
    # still means far beyond their noise around the median (a pose that moved during its
    # window) are dropped first: one of them would pull the bias and spoil every move
    max_drop = max(1, int(MAX_DROP_FRACTION * K))
    u = prob.use
    h_med = np.median(prob.still_means[u], 0)
    zst = np.sum(((prob.still_means - h_med) / prob.still_se) ** 2, 1)
    sc = max(1.0, float(np.median(zst[u])) / 2.366)            # 2.366: median of chi-square, 3 dof
    bad_st = u & (zst / sc > CHI2_OUT_STILL)
    dropped_still = []
    if bad_st.any() and bad_st.sum() <= max_drop:
        dropped_still = [int(p) for p in pose[bad_st]]
        prob.still_use = u & ~bad_st
    su = prob.still_use
    w = 1.0 / prob.still_se[su] ** 2
    h0 = np.sum(prob.still_means[su] * w, 0) / np.sum(w, 0)
    x = _start(prob, h0)
    prob.P0 = x[:9].reshape(3, 3).copy()
    fit = _refit(prob, x, prob.use.copy(), prob.still_use.copy())
    x, info, c, dof, r = fit
    dropped, cut = [], []
    while len(dropped) + len(cut) < max_drop:
        _, zs = _scaled_chi2(prob, r)
        m = int(np.argmax(zs))
        if zs[m] <= CHI2_OUT:
            break
        a, bb = int(prob.a[m]), int(prob.b_[m])
        use0, still0, first0 = prob.use.copy(), prob.still_use.copy(), prob.first.copy()
        best = None
        for drop in (a, bb):            # one of its poses (the gyro integrates straight through) ...
            u = use0.copy()
            u[drop] = False
            got = _refit(prob, x, u, still0 & u)
            if got is not None and (best is None or got[2] / got[3] < best[0]):
                best = (got[2] / got[3], ("pose", drop), got, u, still0 & u, first0)
        # ... or the move itself (the gyro went wrong, not a pose): the chain is cut there
        cut_first = first0.copy()
        cut_first[a:bb] = -1
        prob.first = cut_first
        got = _refit(prob, x, use0, still0)
        if got is not None and (best is None or got[2] / got[3] < best[0]):
            best = (got[2] / got[3], ("move", a), got, use0, still0, cut_first)
        if best is None:
            prob.first = first0
            _refit(prob, x, use0, still0)
            break
        _, what, got, u, sus, prob.first = best
        if what[0] == "pose":
            dropped.append(int(pose[what[1]]))
        else:
            cut.append(int(pose[what[1]]))
        x, info, c, dof, r = _refit(prob, got[0], u, sus)
    # the result
    P = x[:9].reshape(3, 3)
    T = np.linalg.inv(P)
    chi2 = c / dof
    cov_crb = _to_T(np.linalg.pinv(information(prob, x)), T, s)
    cov = _to_T(np.linalg.inv(information(prob, x, prior=True)), T, s) * max(1.0, chi2)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    crb_sd = np.sqrt(np.maximum(np.diag(cov_crb), 0.0))
    T_se, h_se = sd[:9].reshape(3, 3), sd[9:]
    turn, th = turning_deg(prob, x)
    z, zs = _scaled_chi2(prob, r)
    records = move_records(prob, x, T, x[9:] / s, unit, z, zs)
    # heading drift of a level board: the bias's error about the accelerometer's z axis
    cw = P @ (cov[9:, 9:] * s * s) @ P.T
    drift = 60.0 * math.degrees(math.sqrt(max(cw[2, 2], 0.0)))
    turn_err = 100.0 * float(T_se[2, 2] / abs(T[2, 2]))       # the scale of turns about z (heading)
    out = FitResult(method="gyro-poses", unit=unit, T=T, h=x[9:] / s, T_se=T_se, h_se=h_se, cov_T_h=cov,
                    crb_T=crb_sd[:9].reshape(3, 3), crb_h=crb_sd[9:], crb_cov_T_h=cov_crb, chi2_reduced=float(chi2),
                    n_moves=int(len(prob.a)), moves=records, dropped_poses=dropped, cut_moves=cut,
                    dropped_still=dropped_still, turning_deg=turn.tolist(), drift_deg_per_min=drift,
                    turn_error_pct=turn_err, nit=info["nit"], status=info["status"],
                    lm_message=info["message"], **common)
    undetermined = [(i, j) for i in range(3) for j in range(3) if not T_se[i, j] <= MAX_T_SE]
    if undetermined:
        cols = sorted(set(j for _, j in undetermined))
        out.success = False
        out.reason = ("cannot determine T_g%s (standard error above %g %%): the moves turned %s about the "
                      "accelerometer's axes; a column of T_g needs turning about its axis: %s"
                      % (", T_g".join("[%d][%d]" % ij for ij in undetermined), 100 * MAX_T_SE,
                         "/".join("%.0f" % v for v in turn) + " deg",
                         "turn the board about %s between poses (the 24-pose plan's heading turns do)"
                         % " and ".join("xyz"[c] for c in cols)))
    elif info["status"] <= 0:
        out.success, out.reason = False, "the fit did not converge: " + info["message"]
    else:
        out.success, out.reason = True, None
    out.verdict, out.verdict_reason = gyro_verdict(out)
    if out.success:
        out.message = ("gyro fitted from %d moves and %d still poses%s; moves %.3f deg RMS (raw %.2f), "
                       "chi2/dof %.2f" % (out.n_moves, int(prob.still_use.sum()),
                                          (" (dropped: %s)" % ", ".join(
                                              ["pose %d" % p for p in dropped] + ["move %d" % k for k in cut]))
                                          if dropped or cut else "",
                                          _rms([m["error_deg"] for m in records if not m["outlier"]]),
                                          _rms([m["raw_error_deg"] for m in records]), chi2))
    else:
        out.message = "gyro not determined: " + out.reason
    out.time_s = time.perf_counter() - t0
    return out


def _rms(v):
    return float(np.sqrt(np.mean(np.square(v)))) if len(v) else float("nan")


def rotation_errors(prob, x):
    """Each move term's rotation error (deg): the angle between the gyro's turn G and the one
    that carries (f_a, b_a) onto (f_b, b_b) best (least squares over the two directions)."""
    Q, _ = prob.integrate(x)
    G = prob.rotations(Q)
    out = np.zeros(len(prob.a))
    for m in range(len(prob.a)):
        a, b = prob.a[m], prob.b_[m]
        # the rotation R with R^T v_a = v_b for v = f, b (Kabsch): body a -> body b
        A = np.outer(prob.f[a], prob.f[b]) + np.outer(prob.b[a], prob.b[b])
        U, _, Vt = np.linalg.svd(A)
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
        R = U @ D @ Vt
        out[m] = gauge.angle_deg(R.T @ G[m])
    return out


def move_records(prob, x, T, h, unit, z, zs):
    """One record per move term: poses, turn (deg), the rotation error calibrated and raw (T = I,
    h = 0 in the log's unit), chi-square, outlier."""
    raw = np.concatenate([np.eye(3).ravel(), np.zeros(3)])
    e_cal = rotation_errors(prob, x)
    e_raw = rotation_errors(prob, raw)
    _, th = turning_deg(prob, x)
    return [{"from_pose": int(prob.pose[prob.a[m]]), "to_pose": int(prob.pose[prob.b_[m]]), "turn_deg": float(np.linalg.norm(th[m])),
             "error_deg": float(e_cal[m]), "raw_error_deg": float(e_raw[m]), "chi2": float(z[m]),
             "outlier": bool(zs[m] > CHI2_OUT)} for m in range(len(prob.a))]


def gyro_verdict(res):
    """(verdict, reason) of a pose-session gyro fit: good, usable or poor (poor: not written)."""
    if not res.success:
        return "poor", res.reason
    worst = float(np.max(res.T_se))
    if res.chi2_reduced > POOR_CHI2:
        return "poor", ("the moves disagree with the poses' orientations %.0fx beyond their noise (the "
                        "accel/mag calibration, or poses taken while moving); record again"
                        % math.sqrt(res.chi2_reduced))
    text = ("T_g standard error up to %.3f %%, bias %.4f %s; heading drift of a level board %.2f deg/min, "
            "%.2f %% of each turn" % (100 * worst, float(np.max(res.h_se)), res.unit, res.drift_deg_per_min,
                                      res.turn_error_pct))
    if res.n_moves < GOOD_MOVES:
        return "usable", ("only %d moves: T_g rests on them alone, with too few to check each other (%d or more "
                          "for good); %s" % (res.n_moves, GOOD_MOVES, text))
    if res.chi2_reduced > GOOD_CHI2:
        return "usable", ("the moves disagree with the poses %.1fx beyond their noise (the standard errors "
                          "include it); %s" % (math.sqrt(res.chi2_reduced), text))
    if worst <= GOOD_T_SE and res.drift_deg_per_min <= GOOD_DRIFT:
        return "good", text
    return "usable", text


def calibration_entries(res):
    """The calibration file's entries of a successful fit (as ``solver.gyro.calibration_entries``)
    plus ``quality_gyro``: the verdict, its reason and the fit's figures."""
    if not res.success:
        raise ValueError("fit_gyro_poses gave no calibration: " + res.reason)
    q = {"verdict": res.verdict, "reason": res.verdict_reason, "method": "poses",
         "moves": int(res.n_moves), "chi2_reduced": float(res.chi2_reduced),
         "drift_deg_per_min": float(res.drift_deg_per_min), "turn_error_pct": float(res.turn_error_pct),
         "crb_T": np.asarray(res.crb_T).tolist(), "crb_h": np.asarray(res.crb_h).tolist(),
         "move_errors": [{k: m[k] for k in ("from_pose", "to_pose", "turn_deg", "error_deg", "raw_error_deg",
                                             "outlier")} for m in res.moves],
         "dropped_poses": list(res.dropped_poses), "cut_moves": list(res.cut_moves),
         "dropped_still": list(res.dropped_still), "message": str(res.message)}
    return {"gyro": {"T": res.T.tolist(), "h": res.h.tolist()}, "units_gyro": res.unit,
            "std_errors": {"gyro_T": res.T_se.tolist(), "gyro_h": res.h_se.tolist()}, "quality_gyro": q}


# ---------------------------------------------------------------- a synthetic session

def simulate_session(rng, T, h, plan="12", odr_hz=119.0, odr_error=0.0, peak_dps=200.0, noise_dps=0.08,
                     sd_dir=1e-3, still_s=1.2, step_ms=20.0, wobble_deg=15.0, hand_error_deg=20.0,
                     unit="dps", bad_pose=None, abrupt=False, poll=False):
    """A pose session with known gyro truth (``y_g = T w + h`` in ``unit``, w in the body axes
    of f, b): the plan's poses (``simulate.plan_orientations``), each held ``still_s``, joined
    by hand moves (the geodesic turn with a smooth speed profile, peak at most ``peak_dps``,
    plus a ``wobble_deg`` excursion about a random axis that returns to zero).  The gyro
    samples at ``odr_hz * (1 + odr_error)`` with white noise ``noise_dps`` per sample; the
    logger drains the FIFO every ``step_ms`` (+-30 %), each drain's samples stamped with its
    whole-ms time.  ``bad_pose``: that pose (index) is logged while the hand still turns at
    5-10 dps (its f, b are of an orientation 3-6 deg before its end).  ``abrupt``: the hand
    turns at a constant rate that starts and stops at once (no wobble), as no hand does.
    ``poll``: a driver without FIFO access: one sample per logger step, the chip's newest.

    Returns a dict: C (K,3,3) body -> world, f, b (K,3) with direction noise ``sd_dir``,
    pose (K,) numbers 1.., t_s (K,) pose times, g_mean, g_sd (K,3), n (K,), moves_t_ms (N,)
    drain times, moves_k (N,), moves_y (N,3), sample_t_s (N,) the true sample times, unit."""
    from dipcal import simulate
    s = UNITS["dps"] / UNITS[unit]
    C = simulate.plan_orientations(plan, rng, hand_error_deg)
    K = len(C)
    odr = odr_hz * (1.0 + odr_error)
    Cend = C.copy()                      # the orientation each move ends at (a window's start)
    C_log = C.copy()                     # the orientation each pose's f, b show
    bad_ax, bad_rate = None, 0.0
    if bad_pose is not None:
        # the hand still turns (5-10 dps) through pose bad_pose's window, reaching C there at its
        # end: the move ends short of it, the pose's means show the window's middle
        p = int(bad_pose)
        bad_ax = rng.standard_normal(3)
        bad_ax /= np.linalg.norm(bad_ax)
        bad_rate = math.radians(rng.uniform(5.0, 10.0))
        Cend[p] = C[p] @ gauge.expm_so3(-bad_ax * bad_rate * still_s)
        C_log[p] = C[p] @ gauge.expm_so3(-bad_ax * bad_rate * still_s / 2.0)
    sub = 8
    segs_t, segs_w = [], []
    t_pose = np.zeros(K)
    t = 0.0
    for p in range(K):
        t += still_s
        t_pose[p] = t
        if p == K - 1:
            break
        phi = gauge.logm_so3(C[p].T @ Cend[p + 1])
        ang = math.degrees(np.linalg.norm(phi))
        dur = max(1.0, 2.0 * ang / (0.8 * peak_dps))
        react = rng.uniform(0.2, 0.6)
        psi = rng.standard_normal(3)
        psi /= np.linalg.norm(psi)
        amp = math.radians(wobble_deg) * rng.uniform(0.5, 1.0)
        # the path C(u) = C_p exp(s(u) phi) exp(amp sin^2(pi u) psi), u in [0, 1]
        n = int(math.ceil(dur * odr * sub))
        u = np.linspace(0.0, 1.0, n + 1)
        sp = u if abrupt else u - np.sin(2 * np.pi * u) / (2 * np.pi)
        if abrupt:
            amp = 0.0
        A = expm(sp[:, None] * phi[None, :]) @ expm((amp * np.sin(np.pi * u) ** 2)[:, None] * psi[None, :])
        w = logm(np.swapaxes(A[:-1], 1, 2) @ A[1:]) / (dur / n)      # body rate, rad/s, at midpoints
        tm = t + react + (np.arange(n) + 0.5) * dur / n
        segs_t.append(tm)
        segs_w.append(w)
        t += react + dur
    t_end = t
    ts = np.arange(int(t_end * odr) + 1) / odr + rng.uniform(0, 1.0 / odr)
    w = np.zeros((len(ts), 3))
    for tm, ww in zip(segs_t, segs_w):
        m = (ts >= tm[0]) & (ts <= tm[-1])
        for a in range(3):
            w[m, a] = np.interp(ts[m], tm, ww[:, a])
    if bad_ax is not None:
        m = (ts > t_pose[int(bad_pose)] - still_s) & (ts <= t_pose[int(bad_pose)])
        w[m] += bad_rate * bad_ax
    y = np.degrees(w) @ np.asarray(T, float).T + np.asarray(h, float) + rng.standard_normal(w.shape) * noise_dps
    # poses: still windows' means and sds
    g_mean, g_sd, nn = np.zeros((K, 3)), np.zeros((K, 3)), np.zeros(K)
    for p in range(K):
        m = (ts > t_pose[p] - still_s) & (ts <= t_pose[p])
        g_mean[p], g_sd[p], nn[p] = y[m].mean(0), y[m].std(0, ddof=1), m.sum()
    # drains: every step_ms (+-30 %), stamped in whole ms; poses logged at a drain
    steps = [0.0]
    while steps[-1] < t_end + 0.1:
        steps.append(steps[-1] + step_ms * 1e-3 * rng.uniform(0.7, 1.3))
    steps = np.array(steps)
    t_pose = steps[np.searchsorted(steps, t_pose)]
    if poll:                                              # each step reads the newest sample
        ys = y[np.clip(np.searchsorted(ts, steps, "right") - 1, 0, len(ts) - 1)]
        ts, y, drain = steps, ys, steps
    else:
        drain = steps[np.searchsorted(steps, ts)]
    k = np.searchsorted(t_pose, drain, "left")            # samples read after pose k-1 (index) ...
    keep = (k >= 1) & (k <= K - 1)                        # ... up to the next pose's drain
    d = math.radians(simulate.DEFAULT_DIP)
    Ct = np.swapaxes(C_log, 1, 2)
    f = Ct @ np.array([0.0, 0.0, 1.0]) + rng.standard_normal((K, 3)) * sd_dir
    b = Ct @ np.array([0.0, math.cos(d), -math.sin(d)]) + rng.standard_normal((K, 3)) * sd_dir
    return {"C": C_log, "f": f, "b": b, "pose": np.arange(1, K + 1), "t_s": t_pose, "g_mean": g_mean / s,
            "g_sd": g_sd / s, "n": nn, "moves_t_ms": np.floor(drain[keep] * 1000.0), "moves_k": k[keep],
            "moves_y": y[keep] / s, "sample_t_s": ts[keep], "unit": unit, "odr_hz": odr_hz}


def session_texts(truth, S, rng, log_name="dipcal_log.csv", per_pose=None):
    """(log text, moves text) of a simulated session ``S`` (``simulate_session``) for the
    accel/mag calibration ``truth`` (g, gauss; ``dipcal.simulate``): the poses' accel/mag means
    and sds from ``simulate.simulate`` at S's orientations, its gyro means, sds and times, and
    the moves file the logger would write (FIFO, dps)."""
    from dipcal import moves, simulate
    from dipcal_model import logfile
    sim = simulate.simulate(truth, S["C"], rng, per_pose=per_pose or int(np.median(S["n"])))
    cols = logfile.columns(gyro=True, target=False)
    meta = {"accel_unit": "g", "mag_unit": "gauss", "gyro_unit": S["unit"], "sensor": "LSM9DS1",
            "moves": moves.logfile.moves_path(log_name), "gyro_odr_hz": S["odr_hz"]}
    out = [logfile.header_text(meta, cols)]
    for p in range(len(S["pose"])):
        vals = [int(round(S["t_s"][p] * 1000.0)), int(S["pose"][p]), int(sim["n"][p])]
        vals += [float(v) for v in sim["Ya"][p]] + [float(v) for v in sim["Ym"][p]]
        vals += [float(v) for v in S["g_mean"][p]]
        vals += [float(v) for v in sim["sd_a"][p]] + [float(v) for v in sim["sd_m"][p]]
        vals += [float(v) for v in S["g_sd"][p]]
        out.append(logfile.format_row(vals, digits=7))
    mtext = moves.text(S["moves_t_ms"], S["moves_k"], S["moves_y"], unit=S["unit"], odr_hz=S["odr_hz"],
                       log_name=log_name)
    return "".join(out), mtext


def errors_against_truth(cal, truth):
    """Gauge-free errors of a calibration's gyro against the truth's (both ``y_g = T w + h``,
    w in each one's accelerometer axes): T mapped into the truth's frame by the rotation Q
    between the accelerometer frames (f_est = Q f_true, ``gauge.gauge_rotation``), then
    E = T_true^-1 T_est Q - I.  Returns bias_err_dps (largest axis), scale_err_pct (largest
    |diag E|), cross_err_pct (largest |off-diagonal of E's symmetric part|), T_err_pct (largest
    |E|), align_deg (the angle of E's rotation part), frame_deg (the angle of Q)."""
    gs = {"dps": 1.0, "rad/s": 180.0 / math.pi}
    uc, ut = cal["units"].get("gyro", "dps"), truth["units"].get("gyro", "dps")
    Q = gauge.gauge_rotation(cal, truth)
    Te = np.asarray(cal["gyro"]["T"], float) @ Q
    Tt = np.asarray(truth["gyro"]["T"], float)
    E = np.linalg.solve(Tt, Te) - np.eye(3)
    S = (E + E.T) / 2.0
    A = (E - E.T) / 2.0
    dh = np.asarray(cal["gyro"]["h"], float) * gs[uc] - np.asarray(truth["gyro"]["h"], float) * gs[ut]
    off = S - np.diag(np.diag(S))
    return {"bias_err_dps": float(np.max(np.abs(dh))), "scale_err_pct": float(100 * np.max(np.abs(np.diag(E)))),
            "cross_err_pct": float(100 * np.max(np.abs(off))), "T_err_pct": float(100 * np.max(np.abs(E))),
            "align_deg": float(math.degrees(math.sqrt(A[2, 1] ** 2 + A[0, 2] ** 2 + A[1, 0] ** 2))),
            "frame_deg": gauge.angle_deg(Q)}


def errors_text(err):
    """The demo's summary line of ``errors_against_truth``."""
    return ("gyro   bias error %.4f dps, T_g error %.3f %% (scale %.3f %%, cross-axis %.3f %%), alignment "
            "%.3f deg" % (err["bias_err_dps"], err["T_err_pct"], err["scale_err_pct"], err["cross_err_pct"],
                          err["align_deg"]))


def plan_turning(plan):
    """What a pose plan's moves can determine: the turn between consecutive targets placed
    exactly (``simulate.plan_orientations`` without hand error; a hand's path changes the
    path, not the net turn).  Returns (turning per accelerometer axis in deg, the fractions of
    the turning along the principal axes, largest first, the rotation vectors (M, 3) deg)."""
    from dipcal import simulate
    C = simulate.plan_orientations(plan, np.random.default_rng(0), 0.0)
    th = np.degrees([gauge.logm_so3(C[i].T @ C[i + 1]) for i in range(len(C) - 1)])
    val = np.linalg.eigvalsh(th.T @ th)[::-1]
    return np.sqrt(np.sum(th ** 2, 0)), val / val.sum(), th
