"""Initialisation: linear least-squares ellipsoid fit, gross axis detection, data checks.

Ellipsoid fit (the paper's reference [11], Wu & Shi 2015, in its algebraic form): the
quadric y^T A y + b^T y + c = 0 is fitted by linear least squares on the algebraic
distance with the normalisation |(A, b, c)| = 1 (smallest right singular vector of the
design matrix, on data centred and scaled for conditioning).  Then h = -A^-1 b / 2 and
H = sqrtm(A / (h^T A h - c)), symmetric positive definite, so |H (y - h)| = 1.

Gross axis relation: with u_k, w_k the unit vectors of the two ellipsoid fits, the dip
constancy u_k^T M w_k = d is linear and homogeneous in (vec M, d): the smallest right
singular vector gives M (a scaled orthogonal matrix, M ~ R P) and d, up to one common
sign -- the m -> -m ambiguity, decided by the caller.  The nearest signed permutation to
M is the axis map P, the rest R0 = proj_SO3(M P^T) starts the alignment.
"""

import numpy as np

import math
from itertools import combinations

from dipcal.solver import gauge, segments
from dipcal.solver.errors import FitError


def quadric_design(X):
    x, y, z = X.T
    return np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z,
                            2 * x, 2 * y, 2 * z, np.ones(len(X))])


def _normalised(Y, what):
    """Centre c0, RMS radius s0 and the readings scaled to (Y - c0) / s0, for a fit."""
    Y = np.asarray(Y, float)
    c0 = np.mean(Y, axis=0)
    s0 = np.sqrt(np.mean(np.sum((Y - c0) ** 2, 1)))
    if not np.isfinite(s0) or s0 <= 0:
        raise FitError("the %s readings do not change between samples: turn the board through "
                          "at least 12 different orientations" % what)
    return c0, s0, (Y - c0) / s0


def axes_design(X):
    return np.column_stack([X * X, 2 * X, np.ones(len(X))])


def _right_singular(X, w, design):
    """Singular values (descending) and right singular vectors of the tall design
    D = design(X) (rows times w, if given): by SVD, or for many rows from the Gram matrix
    D^T D summed over blocks of rows (one pass, no (N, 10) array; the data are centred and
    scaled, so squaring the condition number costs nothing here)."""
    if len(X) <= 5000:
        D = design(X)
        if w is not None:
            D = D * np.asarray(w, float)[:, None]
        _, s, Vt = np.linalg.svd(D, full_matrices=False)
        return s, Vt
    gram = 0.0
    for a in range(0, len(X), 65536):
        D = design(X[a:a + 65536])
        if w is not None:
            D *= np.asarray(w[a:a + 65536], float)[:, None]
        gram = gram + D.T @ D
    ev, V = np.linalg.eigh(gram)
    order = np.argsort(ev)[::-1]
    return np.sqrt(np.maximum(ev[order], 0.0)), V[:, order].T


MIN_GAP = 4.0             # ellipsoid fit: 2nd-smallest / smallest singular value (noise's) at least,
MIN_SV_RATIO = 0.05       # unless the 2nd-smallest is a sizeable part of the largest (only checked when
                          # the gap is small, which no clean session shows: gap >= 15)


def determined(info):
    """An ellipsoid fit's ``info`` says no second quadric (a cylinder, a pair of planes)
    fits the readings as well: the one rule of the pose path and the stream path."""
    return not (info["sv_ratio"] < 1e-6 or (info["gap"] < MIN_GAP and info["sv_ratio"] < MIN_SV_RATIO))


def ellipsoid_fit(Y, what="sensor", w=None):
    """Symmetric H, offset h (Y units) and v = H h with |H (y - h)| ~ 1; ``w`` optional row
    weights of the algebraic residuals (e.g. 1 / noise of a pose mean).

    Returns (H, h, v, info) where info has 'sv_ratio' (second-smallest / largest singular
    value of the design; small means the points do not determine an ellipsoid) and 'gap'
    (second-smallest / smallest: near 1 when a second quadric fits as well as the ellipsoid,
    the smallest being the noise's; clean sessions show 15-800, see ``MIN_GAP``)."""
    c0, s0, X = _normalised(Y, what)
    s, Vt = _right_singular(X, w, quadric_design)
    th = Vt[-1]
    A = np.array([[th[0], th[3], th[4]], [th[3], th[1], th[5]], [th[4], th[5], th[2]]])
    b = 2.0 * th[6:9]
    c = th[9]
    ev = np.linalg.eigvalsh(A)
    # mixed signs, or a zero eigenvalue (a cylinder: e.g. one axis reads 0 in every row, which
    # hypothesis found) -- no ellipsoid, and no centre to solve for
    if ev[0] < 0 < ev[-1] or np.min(np.abs(ev)) <= 1e-12 * np.max(np.abs(ev)):
        raise FitError("the %s readings do not determine an ellipsoid (the fitted quadric has "
                          "eigenvalues of mixed sign or zero): record the 12-pose plan, or all six faces with four "
                          "headings each; keep the board still and away from magnets" % what)
    if ev[-1] < 0:
        A, b, c = -A, -b, -c
    x0 = -0.5 * np.linalg.solve(A, b)
    k = x0 @ A @ x0 - c
    if k <= 0:
        raise FitError("the %s ellipsoid fit failed (imaginary ellipsoid): record the 12-pose plan, "
                          "or all six faces with four headings each" % what)
    Hn = gauge.sym_sqrt(A / k)
    H = Hn / s0
    h = c0 + s0 * x0
    info = {"sv_ratio": float(s[-2] / s[0]), "sv": s, "gap": float(s[-2] / max(s[-1], 1e-300 * s[0]))}
    return H, h, H @ h, info


def axes_ellipsoid_fit(Y, what="sensor", w=None):
    """Axis-aligned ellipsoid (diagonal H, offset h: 6 parameters) by linear least squares,
    for readings whose directions cluster on the six faces (the 24-pose plan placed on a
    table): sum_i a_i (y_i - h_i)^2 = 1 is determined by six face directions, where a full
    ellipsoid needs nine.  The cross-axis terms are left to the joint fit, which gets them
    from the constant dip across the headings of each face.  Same returns as ellipsoid_fit."""
    c0, s0, X = _normalised(Y, what)
    s, Vt = _right_singular(X, w, axes_design)
    th = Vt[-1]
    a, b, c = th[0:3], th[3:6], th[6]
    if np.any(a <= 0) and np.any(a >= 0):
        raise FitError("the %s readings do not lie on an ellipsoid: record the six faces, keep "
                          "the board still and away from magnets" % what)
    if a[0] < 0:
        a, b, c = -a, -b, -c
    x0 = -b / a
    k = float(np.sum(a * x0 * x0) - c)
    if k <= 0:
        raise FitError("the %s ellipsoid fit failed (imaginary ellipsoid): record the six faces" % what)
    H = np.diag(np.sqrt(a / k)) / s0
    h = c0 + s0 * x0
    info = {"sv_ratio": float(s[-2] / s[0]), "sv": s, "kind": "axes",
            "gap": float(s[-2] / max(s[-1], 1e-300 * s[0]))}
    return H, h, H @ h, info


def distinct_poses(U, W, deg=10.0):
    """Number of clusters of (gravity, field) direction pairs: two rows are the same pose
    when both directions are within ``deg`` (greedy; counts up to 51)."""
    c = np.cos(np.radians(deg))
    cu, cw = [], []
    for u, w in zip(U, W):
        if not cu or not np.any((np.asarray(cu) @ u >= c) & (np.asarray(cw) @ w >= c)):
            cu.append(u)
            cw.append(w)
            if len(cu) > 50:
                break
    return len(cu)


def unit_rows(X):
    """Rows scaled to unit length (scaled by their largest entry first: no overflow for
    huge readings, no underflow for tiny ones; a zero row stays NaN)."""
    X = np.asarray(X, float)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        if X.ndim == 2 and X.shape[1] == 3:          # the columns' maximum: 4x faster than max(axis=1)
            m = np.abs(X[:, 0])
            np.maximum(m, np.abs(X[:, 1]), out=m)
            np.maximum(m, np.abs(X[:, 2]), out=m)
        else:
            m = np.max(np.abs(X), axis=1)
        Xs = X / m[:, None]
        Xs /= row_norms(Xs)[:, None]
        return Xs


def affine(Y, H, v):
    """Y @ H.T - v (each row y -> H y - v), computed as (H Y^T - v)^T: one BLAS product,
    ~3x faster than Y @ H.T for (N, 3) rows here; the result is column-major."""
    X = np.asarray(H, float) @ np.asarray(Y, float).T
    X -= np.asarray(v, float)[:, None]
    return X.T


def row_norms(X):
    """|x| of each row (einsum: ~5x faster than np.linalg.norm(X, axis=1))."""
    return np.sqrt(np.einsum("ij,ij->i", X, X))


def alignment_fit(U, W):
    """Linear fit of u_k^T M w_k = d; returns (M, d, info) with M scaled to unit mean
    singular value and d accordingly (sign arbitrary)."""
    # Z = [u_k w_k^T (9 columns), -1], built by blocks of rows (no (N, 10) or (N, 3, 3)
    # temporaries): its SVD directly for few rows, else from the Gram matrix Z^T Z summed
    # over the blocks (as ``_right_singular``: unit vectors, so squaring the condition
    # number costs nothing here)
    def design(u, w):
        Z = np.empty((len(u), 10))
        for i in range(3):
            np.multiply(u[:, i:i + 1], w, out=Z[:, 3 * i:3 * i + 3])
        Z[:, 9] = -1.0
        return Z
    if len(U) <= 5000:
        _, s, Vt = np.linalg.svd(design(U, W), full_matrices=False)
    else:
        gram = 0.0
        for a in range(0, len(U), 65536):
            Z = design(U[a:a + 65536], W[a:a + 65536])
            gram = gram + Z.T @ Z
        ev, V = np.linalg.eigh(gram)
        order = np.argsort(ev)[::-1]
        s, Vt = np.sqrt(np.maximum(ev[order], 0.0)), V[:, order].T
    z = Vt[-1]
    M = z[:9].reshape(3, 3)
    d = z[9]
    sv = np.linalg.svd(M, compute_uv=False)
    scale = float(np.mean(sv))
    M = M / scale
    d = d / scale
    info = {"gap": float(s[-1] / s[-2]) if s[-2] > 0 else 1.0,
            "m_spread": float(sv[0] / sv[-1]) if sv[-1] > 0 else np.inf,
            "sv2": float(s[-2] / s[0]) if s[0] > 0 else 0.0}
    return M, float(d), info


def detect_axes(U, W):
    """Signed-permutation candidates from the dip constancy of unit vectors U (accel) and
    W (mag, symmetric ellipsoid frame).  Returns a dict with ``info`` (``m_spread``: ratio of
    the singular values of M, 1 for a scaled rotation; ``gap``: smallest / second-smallest
    singular value of the linear system; ``determined``: both small enough to decide the map)
    and, for both signs s = +1, -1, ``candidates``: P (axis map), R0 (rotation), d (= f.Rm),
    the det of P and the angle of R0.  Deciding (or refusing) is the caller's: with a known
    axis map this is only a check (``with_known_map``)."""
    M, d, info = alignment_fit(U, W)
    # a second solution family within the noise (s[-2] tiny: e.g. the field along gravity,
    # where any rotation about it fits) leaves the relation open; clean plans give >= 0.05
    info["determined"] = bool(info["m_spread"] <= 2.0 and info["gap"] <= 0.5 and info["sv2"] >= 0.01)
    out = {"info": info, "candidates": [], "M": M}
    for s in (1.0, -1.0):
        Ms = s * M
        P, ang = gauge.nearest_signed_permutation(Ms, det_sign=np.linalg.det(Ms))
        R0 = gauge.project_so3(Ms @ P.T)
        out["candidates"].append({"sign": s, "P": P, "R0": R0, "d": s * d, "det": float(np.linalg.det(P)),
                                  "angle_deg": gauge.angle_deg(R0)})
    return out


def with_known_map(det, P_known):
    """The candidate of ``detect_axes`` output ``det`` for the known axis map P_known: the
    sign s whose s M is nearest to P_known (trace), R0 = proj_SO3(s M P^T).  Returns
    (candidate, the map detected for that sign)."""
    P_known = np.asarray(P_known, float)
    M = det["M"]
    if det["info"]["determined"]:
        # det(s M) = s det(M) must have the map's handedness (a trace test would fail for a
        # die mounted turned by 180 deg, whose rotation has trace -1)
        s = 1.0 if np.linalg.det(M) * np.linalg.det(P_known) > 0 else -1.0
    else:
        s = 1.0 if float(np.sum(P_known * M)) >= 0 else -1.0
    c = [c for c in det["candidates"] if c["sign"] == s][0]
    R0 = gauge.project_so3(s * M @ P_known.T)
    cand = dict(c, P=P_known, R0=R0, det=float(np.linalg.det(P_known)), angle_deg=gauge.angle_deg(R0))
    return cand, c["P"]


def distinct_directions(U, deg=10.0):
    """Number of clusters of unit vectors more than ``deg`` apart (greedy)."""
    c = np.cos(np.radians(deg))
    U = np.asarray(U, float)
    centres = np.empty((0, 3))
    for a in range(0, len(U), 4096):
        block = U[a:a + 4096]
        if len(centres):                  # rows already covered need no Python loop
            block = block[np.max(block @ centres.T, 1) < c]
        for u in block:
            if not len(centres) or np.max(centres @ u) < c:
                centres = np.vstack([centres, u])
                if len(centres) > 50:
                    return len(centres)
    return len(centres)


def coverage(U):
    """Smallest eigenvalue of the scatter matrix of unit vectors (1/3 = isotropic,
    0 = all in a plane)."""
    return float(np.linalg.eigvalsh(U.T @ U / len(U))[0])


def magnitude_residuals(Y, H, v):
    return row_norms(affine(Y, H, v)) - 1.0


def robust_ellipsoid_fit(Y, what="sensor", gi=None, sig_row=None, kind="full", seed=0, n_units=None):
    """Ellipsoid fit on pose (group) means that survives a minority of bad poses (a magnet
    nearby, moving).

    ``gi`` is a ``segments.GroupIndex`` over the rows of Y (default: every row its own
    group); ``sig_row`` the per-row noise sd (per axis, Y units; None: unknown, then the
    scatter of the groups is the noise).  The least-squares fit on the group means is
    screened: a group is out when its standardised residual (``group_sd``) exceeds
    ``max(Z_FLOOR, sqrt(chi2_1.isf(0.01 / G)))``.  Only then a random-subset search over
    *groups* (``RANSAC_TRIALS`` fits of p + 2 groups, every subset when there are fewer)
    keeps the fit with most samples in groups within the threshold, refitted on those.
    Returns (H, h, v, info, inliers) with ``inliers`` a boolean mask over the rows
    (rows of rejected groups False) and info's ``groups_out`` (group indices), ``z`` and
    ``z_threshold``.  ``kind='axes'``: the axis-aligned ellipsoid (6 parameters).  ``n_units``:
    the samples behind each row (a pose mean of many samples counts that often in the
    robust scale; default 1 per row)."""
    Y = np.asarray(Y, float)
    N = len(Y)
    if gi is None:
        gi = segments.GroupIndex(None, np.ones(N, bool))
    efit = axes_ellipsoid_fit if kind == "axes" else ellipsoid_fit
    p = 6 if kind == "axes" else 9
    Yg = gi.means(Y)
    n_g = gi.counts
    G = gi.G
    if n_units is None:
        n_units = n_g
    else:                       # per-row sample counts -> per group
        rr = gi.rows()
        n_units = np.bincount(gi.gid[rr], np.asarray(n_units, float)[rr], minlength=G)
    if sig_row is None:
        sig_g = None
        w = np.sqrt(n_g)
    else:
        r_ = gi.rows()
        s2 = np.bincount(gi.gid[r_], np.asarray(sig_row, float)[r_] ** 2, minlength=G) / n_g
        sig_g = np.sqrt(s2 / n_g)
        w = 1.0 / np.maximum(sig_g, 1e-300)
    w = w / np.mean(w)
    zthr = max(Z_FLOOR, segments.gross_z(G, k=1))
    try:
        H, h, v, info = efit(Yg, what, w)
    except FitError as e:
        # a few bad poses can make the least-squares quadric no ellipsoid at all
        if G < p + 3:
            raise
        first_error = e
        sd = None
    else:
        first_error = None
        # leverage of each group in the fit (QR); with many groups it is ~p/G for all
        lev = _leverage(Yg, w, kind) if p + 1 < G <= 5000 else np.full(G, min(0.9, p / max(G, 1)))
        r = magnitude_residuals(Yg, H, v) / np.sqrt(np.maximum(1.0 - lev, 0.05))
        sd = group_sd(r, None if sig_g is None else _radial_noise(Yg, H, v, sig_g), p, n=n_units)
        z = r / sd
        info.update({"z": z, "z_threshold": zthr, "groups_out": np.zeros(0, int), "ransac": False, "groups": G})
        if np.all(np.abs(z) <= zthr) or G < p + 3:
            return H, h, v, info, gi.keep.copy()
    rng = np.random.default_rng(seed)
    s = p + 2
    if math.comb(G, s) <= RANSAC_TRIALS:
        subsets = [np.array(c) for c in combinations(range(G), s)]
    else:
        # groups drawn in proportion to their samples: a pose mean of 60 samples is worth
        # more than one single (perhaps moving) sample
        pr = n_units / np.sum(n_units)
        if G <= RANSAC_SCORE_MAX:
            subsets = [rng.choice(G, size=s, replace=False, p=pr) for _ in range(RANSAC_TRIALS)]
        else:
            # many groups: the same weighted draw by inverse CDF (rng.choice with p costs O(G)
            # per subset), repeated draws of a group skipped
            cdf = np.cumsum(pr)
            subsets = []
            for _ in range(RANSAC_TRIALS):
                got = np.unique(np.minimum(np.searchsorted(cdf, rng.random(4 * s) * cdf[-1]), G - 1))
                subsets.append(rng.permutation(got)[:s] if len(got) >= s else
                               rng.choice(G, size=s, replace=False))
    # each subset is scored on at most RANSAC_SCORE_MAX groups (a fixed random subset when
    # there are more); the best one's inliers are then taken on every group
    score_on = None if G <= RANSAC_SCORE_MAX else np.sort(
        np.random.default_rng(seed + 1).choice(G, RANSAC_SCORE_MAX, replace=False))
    best = None
    for idx in subsets:
        try:
            Hs, hs, vs, _ = efit(Yg[idx], what, w[idx])
        except FitError:
            continue
        if sd is None:          # no first fit: the subset's own scatter sets the scale
            rs = magnitude_residuals(Yg, Hs, vs)
            sd = group_sd(rs, None if sig_g is None else _radial_noise(Yg, Hs, vs, sig_g), p, n=n_units)
            zs = np.abs(rs) / sd
            sd = group_sd(rs, None if sig_g is None else _radial_noise(Yg, Hs, vs, sig_g), p,
                          zs <= np.median(zs) * 3, n=n_units)
        if score_on is None:
            rs = np.abs(magnitude_residuals(Yg, Hs, vs)) / sd
            nu_s = n_units
        else:
            rs = np.abs(magnitude_residuals(Yg[score_on], Hs, vs)) / sd[score_on]
            nu_s = n_units[score_on]
        inl = rs <= zthr
        score = (float(np.sum(nu_s[inl])), -float(np.median(rs[inl])) if inl.any() else -1e300)
        if best is None or score > best[0]:
            best = (score, inl, (Hs, vs))
    if best is not None and score_on is not None:
        # the exact check: the best subset's inliers and score over every group
        Hs, vs = best[2]
        rs = np.abs(magnitude_residuals(Yg, Hs, vs)) / sd
        inl = rs <= zthr
        best = ((float(np.sum(n_units[inl])), -float(np.median(rs[inl])) if inl.any() else -1e300), inl, best[2])
    if best is None or int(best[1].sum()) < p + 1 or best[0][0] < 0.5 * float(np.sum(n_units)):
        if first_error is not None:
            raise first_error
        return H, h, v, info, gi.keep.copy()
    inl = best[1]
    for _ in range(3):
        H, h, v, info2 = efit(Yg[inl], what, w[inl])
        n_in = int(inl.sum())
        r = magnitude_residuals(Yg, H, v)
        r[inl] /= math.sqrt(max(1.0 - p / n_in, 0.05))
        sr = None if sig_g is None else _radial_noise(Yg, H, v, sig_g)
        sd = group_sd(r, sr, p, inl, n=n_units)
        z = r / sd
        inl_new = np.abs(z) <= zthr
        if inl_new.sum() < p + 1 or np.array_equal(inl_new, inl):
            break
        inl = inl_new
    H, h, v, info2 = efit(Yg[inl], what, w[inl])
    info2.update({"z": z, "z_threshold": zthr, "groups_out": np.nonzero(~inl)[0], "ransac": True, "groups": G})
    rows = gi.keep.copy()
    rr = gi.rows()
    rows[rr] = inl[gi.gid[rr]]
    return H, h, v, info2, rows


Z_FLOOR = 4.0          # smallest screening threshold (standardised pose-mean residual)
RANSAC_TRIALS = 500
RANSAC_SCORE_MAX = 20000   # groups each RANSAC subset is scored on (a fixed random subset above)


def _radial_noise(Yg, H, v, sig_g):
    """Noise of |H y - v| - 1 for group means of noise sd sig_g (per axis): sig |H^T u|."""
    z = affine(Yg, H, v)
    u = z / row_norms(z)[:, None]
    return sig_g * row_norms(affine(u, H.T, np.zeros(3)))


def _leverage(Yg, w, kind):
    """Leverage of each point in the (weighted) algebraic fit."""
    X = (Yg - Yg.mean(0)) / (np.sqrt(np.mean(np.sum((Yg - Yg.mean(0)) ** 2, 1))) or 1.0)
    D = quadric_design(X) if kind != "axes" else np.column_stack([X * X, 2 * X, np.ones(len(X))])
    Q, _ = np.linalg.qr(D * w[:, None])
    return np.sum(Q * Q, 1)


def group_sd(r, sr, p, use=None, n=None):
    """The sd of each group's magnitude residual r: sqrt(sr^2 + tau^2) with sr the radial
    noise of the group mean and tau^2 the scatter between groups beyond it (robust, from the
    MAD of r / sr over the groups ``use``), so that a real session whose poses disagree a
    little more than their sample noise does not make every pose an outlier; sr None
    (noise unknown): the MAD scale of r itself."""
    use = np.ones(len(r), bool) if use is None else use
    G = int(use.sum())
    corr = math.sqrt(G / max(1.0, G - p)) if G > p else 1.0
    wm = None if n is None else np.asarray(n, float)[use]       # medians weighted by samples
    if sr is None:
        ru = r[use]
        med = segments.wmedian(ru, wm)
        return np.full(len(r), 1.4826 * segments.wmedian(np.abs(ru - med), wm) * corr + 1e-15)
    zr = r[use] / sr[use]
    med = segments.wmedian(zr, wm)
    k = 1.4826 * segments.wmedian(np.abs(zr - med), wm) * corr
    tau2 = max(k * k - 1.0, 0.0) * segments.wmedian(sr[use] ** 2, wm)
    return np.sqrt(sr * sr + tau2) + 1e-15
