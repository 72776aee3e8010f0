"""Pose groups: still segments found in a raw stream, group means, within-group noise.

A log either says which pose each row belongs to (a pose column: ``groups`` given to
``dipcal.solver.fit``), or it is a plain stream of samples.  For a stream the still
segments are found from the data (``still_segments``): consecutive rows whose
accelerometer reading (direction and magnitude) and magnetometer reading stay within the
measured sample noise of the segment's mean.  (The magnetometer is needed too: turning the
board a quarter on the table changes only the field.)  The noise is measured from the
differences of consecutive rows (their lower decile, so that motion between poses does
not inflate it), every threshold is a multiple of it.  When that noise exceeds 2 % of g
(``MAX_NOISE_REL``: no accelerometer is that noisy) the rows are no stream of samples --
pose means, or a board never still -- and no segments are formed.  Rows in no segment of at least
``MIN_ROWS`` rows get group -1 (moving, or a pose too short to judge on its own).

``GroupIndex`` maps rows to groups for the robust steps; a row of group -1 is a group of
its own.  Example::

    groups, info = segments.still_segments(Ya, Ym)
    gi = segments.GroupIndex(groups, keep)
    means = gi.means(Ya)                       # (G, 3)
    sd = segments.within_noise(Ya, gi)         # pooled within-group sd per axis
"""

import math
from statistics import NormalDist

import numpy as np

MIN_ROWS = 5
# a jump of a 3-vector between consecutive samples: |d| ~ sqrt(2) sigma chi_3; chi_3 > 5.5
# has probability 2e-6, so a still pose of 10^5 samples is split spuriously about once
JUMP_Z = 5.5
# lower decile of chi_3 (sqrt of chi2_3's 10 % quantile 0.5844) and median (sqrt 2.366)
_CHI3_Q10 = math.sqrt(0.5844)
_CHI3_Q50 = math.sqrt(2.3660)
MAX_SEQUENTIAL_ROWS = 300000
# consecutive samples of a still board differ by the sensor noise, well under 1 % of g for
# any MEMS accelerometer; a step "noise" above 2 % of g means the rows are not a stream
MAX_NOISE_REL = 0.02


def chi2_sf(x, k):
    """Survival function of chi-square for k = 1 or 3 (closed forms with erfc)."""
    if x <= 0:
        return 1.0
    r = math.sqrt(x)
    q = math.erfc(r / math.sqrt(2.0))
    if k == 1:
        return q
    if k == 3:
        return q + math.sqrt(2.0 / math.pi) * r * math.exp(-x / 2.0)
    raise ValueError("chi2_sf: k must be 1 or 3")


def chi2_isf(p, k):
    """Upper p quantile of chi-square with k = 1 or 3 degrees of freedom (bisection on the
    closed-form survival function; equal to scipy.stats.chi2.isf to 1e-9, without importing
    scipy.stats, which alone takes 0.7 s)."""
    if k == 1:
        return NormalDist().inv_cdf(p / 2.0) ** 2
    lo, hi = 0.0, 10.0
    while chi2_sf(hi, k) > p:
        hi *= 2.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if chi2_sf(mid, k) > p:
            lo = mid
        else:
            hi = mid
        if hi - lo < 1e-10 * hi:
            break
    return 0.5 * (lo + hi)


def gross_z(n, k=3, alpha=0.01):
    """Threshold on a chi_k standardised residual that a clean sample of n rows exceeds with
    probability alpha (Bonferroni): sqrt(chi2_k.isf(alpha / n))."""
    return math.sqrt(chi2_isf(alpha / max(1, n), k))


def wmedian(x, w=None):
    """Weighted median (w = None: the plain median).  A pose mean of n samples counts n
    times, so a few pose means outweigh many single moving samples."""
    x = np.asarray(x, float)
    if w is None:
        return float(np.median(x))
    w = np.asarray(w, float)
    if len(x) and w[0] > 0 and float(w[0]).is_integer() and np.all(w == w[0]):
        # equal integer weights (raw rows): the same element by a partial sort, O(N)
        k = -(-len(x) // 2) - 1                      # first i with (i + 1) w >= n w / 2
        return float(np.partition(x, k)[k])
    o = np.argsort(x)
    cw = np.cumsum(w[o])
    return float(x[o][np.searchsorted(cw, 0.5 * cw[-1])])


def step_noise(Y):
    """Per-sample sd (one number, per axis) of a 3-vector stream from the differences of
    consecutive rows: their lower decile (or median) over sqrt(2) chi_3's."""
    d = np.sqrt(np.sum(np.diff(Y, axis=0) ** 2, 1))
    d = d[np.isfinite(d)]
    if not len(d):
        return 0.0
    q10, q50 = np.percentile(d, [10, 50])
    if q10 > 0:
        return float(q10 / (math.sqrt(2.0) * _CHI3_Q10))
    if q50 > 0:
        return float(q50 / (math.sqrt(2.0) * _CHI3_Q50))
    pos = d[d > 0]
    return float(np.min(pos) / math.sqrt(6.0)) if len(pos) else 0.0


def _grow(Ya, Ym, thr_a, thr_m):
    """Sequential segments of rows (Python loop, for the pieces the vectorised split could
    not settle): a row joins the current segment while it is within the thresholds of the
    segment's running mean.  Returns segment ids from 0."""
    n = len(Ya)
    out = np.empty(n, int)
    seg = 0
    sa = Ya[0].copy()
    sm = Ym[0].copy()
    k = 1
    out[0] = 0
    ta2, tm2 = thr_a * thr_a, thr_m * thr_m
    for i in range(1, n):
        a, m = Ya[i], Ym[i]
        f = 1.0 + 1.0 / k
        da = a - sa / k
        dm = m - sm / k
        if da @ da <= ta2 * f and dm @ dm <= tm2 * f:
            sa += a
            sm += m
            k += 1
        else:
            seg += 1
            sa = a.copy()
            sm = m.copy()
            k = 1
        out[i] = seg
    return out


def still_segments(Ya, Ym, min_rows=MIN_ROWS, z=JUMP_Z):
    """Still segments of a raw stream (rows in time order).  Returns (groups, info):
    groups (N,) int, segment id >= 0 or -1 (moving / too short); info has the number of
    segments, the rows in them and the measured step noise of each sensor."""
    Ya = np.asarray(Ya, float)
    Ym = np.asarray(Ym, float)
    N = len(Ya)
    groups = np.full(N, -1, int)
    info = {"segments": 0, "rows_in_segments": 0, "noise_a": 0.0, "noise_m": 0.0}
    if N < min_rows:
        return groups, info
    sig_a = step_noise(Ya)
    sig_m = step_noise(Ym)
    scale_a = float(np.median(np.sqrt(np.sum(Ya * Ya, 1)))) or 1.0
    scale_m = float(np.median(np.sqrt(np.sum((Ym - np.median(Ym, 0)) ** 2, 1)))) or 1.0
    sig_a = max(sig_a, 1e-9 * scale_a)
    sig_m = max(sig_m, 1e-9 * scale_m)
    info["noise_a"], info["noise_m"] = sig_a, sig_m
    if sig_a > MAX_NOISE_REL * scale_a:
        # consecutive rows differ by far more than any accelerometer's noise: these rows are
        # not a stream of samples (pose means, or a fast-moving board): no segments
        info["not_a_stream"] = True
        return groups, info
    thr_a, thr_m = z * sig_a, z * sig_m
    # 1. split at jumps between consecutive rows
    ja = np.sum(np.diff(Ya, axis=0) ** 2, 1) > 2.0 * thr_a ** 2
    jm = np.sum(np.diff(Ym, axis=0) ** 2, 1) > 2.0 * thr_m ** 2
    starts = np.concatenate([[0], np.nonzero(ja | jm)[0] + 1])
    piece = np.zeros(N, int)
    piece[starts[1:]] = 1
    piece = np.cumsum(piece)
    cnt = np.diff(np.concatenate([starts, [N]]))
    # 2. a piece is still when no row strays from the piece's mean
    ma = np.add.reduceat(Ya, starts, axis=0) / cnt[:, None]
    mm = np.add.reduceat(Ym, starts, axis=0) / cnt[:, None]
    da = np.sum((Ya - ma[piece]) ** 2, 1)
    dm = np.sum((Ym - mm[piece]) ** 2, 1)
    bad_a = np.maximum.reduceat(da, starts) > thr_a ** 2
    bad_m = np.maximum.reduceat(dm, starts) > thr_m ** 2
    still = ~(bad_a | bad_m) & (cnt >= min_rows)
    seg_of_row = np.full(N, -1, int)
    seg_of_row[still[piece]] = piece[still[piece]]
    # 3. pieces that drift (slow motion, or poses joined without a jump): grow segments
    #    row by row (bounded work; beyond the bound those rows stay "moving")
    drift = np.nonzero(~still & (cnt >= min_rows))[0]
    next_id = int(piece[-1]) + 1
    budget = MAX_SEQUENTIAL_ROWS
    for p in drift:
        a, b = starts[p], starts[p] + cnt[p]
        if b - a > budget:
            continue
        budget -= b - a
        sub = _grow(Ya[a:b], Ym[a:b], thr_a, thr_m)
        sc = np.bincount(sub)
        ok = sc[sub] >= min_rows
        seg_of_row[a:b][ok] = next_id + sub[ok]
        next_id += int(sub[-1]) + 1
    # renumber in time order
    used = seg_of_row >= 0
    if used.any():
        _, inv = np.unique(seg_of_row[used], return_inverse=True)
        groups[used] = inv
    info["segments"] = int(groups.max() + 1) if used.any() else 0
    info["rows_in_segments"] = int(used.sum())
    return groups, info


class GroupIndex:
    """Row -> group map over the kept rows: ``gid`` (N,) in 0..G-1 (-1 for rows not kept),
    ``counts`` (G,), ``label`` (G,) the caller's group id (-1 for the singleton groups of
    rows in no known pose), ``first`` (G,) the first row of each group."""

    def __init__(self, groups, keep):
        keep = np.asarray(keep, bool)
        N = len(keep)
        g = np.full(N, -1, int) if groups is None else np.asarray(groups, int).copy()
        known = keep & (g >= 0)
        lone = keep & (g < 0)
        gid = np.full(N, -1, int)
        labels = []
        if known.any():
            u, inv = np.unique(g[known], return_inverse=True)
            gid[known] = inv
            labels = u                   # an array: no Python object per group
        nk = len(labels)
        gid[lone] = nk + np.arange(int(lone.sum()))
        self.gid = gid
        self.G = nk + int(lone.sum())
        self.label = np.concatenate([np.asarray(labels, int), np.full(int(lone.sum()), -1, int)])
        self.counts = np.bincount(gid[keep], minlength=self.G).astype(float)
        first = np.full(self.G, N, int)
        np.minimum.at(first, gid[keep], np.nonzero(keep)[0])
        self.first = first
        self.keep = keep

    def rows(self):
        return np.nonzero(self.keep)[0]

    def means(self, Y, w=None):
        """Group means (G, 3) of Y over the kept rows (optionally weighted)."""
        r = self.rows()
        g = self.gid[r]
        ww = np.ones(len(r)) if w is None else np.asarray(w, float)[r]
        den = np.bincount(g, ww, minlength=self.G)
        out = np.empty((self.G, Y.shape[1]))
        for j in range(Y.shape[1]):
            out[:, j] = np.bincount(g, ww * Y[r, j], minlength=self.G)
        with np.errstate(invalid="ignore", divide="ignore"):
            return out / den[:, None]


def within_noise(Y, gi, min_rows=3):
    """Pooled within-group sample sd (per axis, one number) over groups of >= min_rows rows,
    groups whose own variance is more than 4x the median left out (motion in a pose);
    None when no group has min_rows rows."""
    r = gi.rows()
    g = gi.gid[r]
    big = gi.counts >= min_rows
    if not big.any():
        return None
    mu = gi.means(Y)
    res2 = np.sum((Y[r] - mu[g]) ** 2, 1)
    ss = np.bincount(g, res2, minlength=gi.G)
    dof = 3.0 * (gi.counts - 1.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        v = ss / dof
    vb = v[big]
    ok = big.copy()
    ok[big] = vb <= 4.0 * np.median(vb)
    tot = float(np.sum(dof[ok]))
    if tot <= 0:
        return None
    return math.sqrt(float(np.sum(ss[ok])) / tot)


def in_group_outliers(Ya, Ym, gi, sig_a, sig_m, z):
    """Rows that stray from their own group's mean by more than z (chi_3 standardised, either
    sensor), in groups of >= MIN_ROWS rows.  Returns (rows, scores, sensor names)."""
    r = gi.rows()
    g = gi.gid[r]
    n = gi.counts[g]
    big = n >= MIN_ROWS
    if not big.any() or not sig_a or not sig_m:
        return np.zeros(0, int), np.zeros(0), []
    f = np.sqrt(np.maximum(1.0 - 1.0 / n, 1e-12))
    ta = np.sqrt(np.sum((Ya[r] - gi.means(Ya)[g]) ** 2, 1)) / (sig_a * f)
    tm = np.sqrt(np.sum((Ym[r] - gi.means(Ym)[g]) ** 2, 1)) / (sig_m * f)
    t = np.maximum(ta, tm)
    hit = big & (t > z)
    rows = r[hit]
    return rows, t[hit], ["accelerometer" if a >= m else "magnetometer" for a, m in zip(ta[hit], tm[hit])]
