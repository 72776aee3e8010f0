"""``fit``: the calibration pipeline, as named stages, each returning a small result.

Example::

    from dipcal import solver
    res = solver.fit(Ya, Ym, dip_deg=54.9, sensor="LSM9DS1", units=("g", "gauss"),
                     groups=pose_ids)            # or None: still segments are found
    res.calibration, res.quality, res.outliers, res.notes, res.status, res.message

The caller's parameters are one frozen ``FitOptions``; what the fit says as it goes
(notes, the records of rows left out, solver time) is one ``Record``.  Stages (each a
function of this module, in this order) and what they return:

1. ``prepare`` -> ``Rows`` -- checks and scaling.  Non-finite rows, rows whose accelerometer (or
   magnetometer) reads zero (a failed I2C read) and saturated rows are dropped and listed;
   >= 9 rows; accelerometer units against the magnitudes; pose groups: the caller's
   (a pose column) or, for a plain stream, still segments found from the data
   (``segments.still_segments``); rows that stray from their own group's mean beyond the
   group noise are dropped (judged only inside their group); distinct orientations: >= 9
   gravity directions, or -- the 24-pose plan on a table -- >= 6 faces in >= 12 poses
   (then the accelerometer starts from an axis-aligned ellipsoid); gravity not all in one
   plane.  Scaling: y_a / s_a, y_m / s_m (s_a = median |y_a|, s_m = RMS spread of y_m).
   Per-row noise: the log's sd / sqrt(n), else the pooled within-group sd, else (stage 4)
   from a first fit.
   A hand-held stream (no pose column, its still segments too few or too short to carry
   the fit: ``_is_stream``) goes to ``stream_fit`` (stages 2-5 of ``dipcal.solver.stream``).
   ``to_pose_means`` -> ``Rows`` of the means replaces a raw log that has pose groups (noise:
   the within-pose sd / sqrt(n)); a pose whose samples scatter beyond 4x that noise is not
   averaged (its rows are judged one by one), and rows in no pose start outside the fit.
2. ``initial_fit`` -> ``Start`` -- ellipsoid fits of both sensors on the *group means*
   (``init.robust_ellipsoid_fit``: screened with thresholds from the measured noise, RANSAC
   over groups only when a group is out); the field must change direction between poses.
3. ``axes`` -> ``AxisMap`` -- the axis map and the field sign.  A known map (``sensor``) is used; the
   data's own detection (``init.detect_axes``) is then a check that adds a note with numbers.
   Without a known map the detection decides, and the field sign needs the expected dip.
4. ``weights_stage`` -> ``Weights`` (``weights`` is ``fit``'s parameter) -- lambda_a = 1/sigma_a^2,
   lambda_m = 1/sigma_m^2 per row, lambda_al from the robust spread of the dip residuals
   beyond what sensor noise explains (floored at 1 % of the propagated part): the
   maximum-likelihood weights.
5. ``robust_fine_fit`` -> ``FineFit`` -- the exact LM (``exact.solve``) inside iteratively reweighted
   least squares: each row's residual (gravity magnitude, field magnitude, dip), standardised
   by its noise and by the robust scale of all rows (median of t^2 over chi2_3's median,
   each unit counted by its samples, when above 1),
   gives a Cauchy weight 1 / (1 + (t / CAUCHY_C)^2) on the row's three terms; rows beyond the
   gross threshold (``segments.gross_z``: a clean row of N exceeds it with probability 1 %)
   are rejected, per pass only those at least half as far out as the worst (swamping), and
   rejected rows the refit explains again come back.  Above ``SUBSAMPLE`` units the
   intermediate passes fit a fixed random subset (every row still scored); the final
   full pass must reject the same rows with settled weights, else one more full pass
   runs.  ``method="paper"`` then runs the
   paper's gradient descent (Eq. 14, fixed weights) once on the rows kept.
6. ``calibration`` -> ``FitResult`` -- the v1 calibration dict in the canonical gauge, the field-unit check
   (on the *fitted* field), quality (standard errors, predicted heading error, verdict),
   the solver record (method, status, message, weights, IRLS summary, outliers -- at most
   ``OUTLIERS_LISTED``, all counted --, notes, convergence curve of the final pass); its
   four jobs are ``_record_rejections``, ``_assess``, ``_result`` and ``_solver_record``.

Every refusal is a ``FitError`` (a ``DipcalError``) with a one-line message that says what
to record instead; the list is in docs/robust.md with the test that builds each case.
"""

import datetime
import math
import time
from typing import TYPE_CHECKING, Any, Callable, Dict, Optional, Tuple

import numpy as np

from dipcal import model_np, readings
from dipcal.readings import FIELD_RANGE
from dipcal.solver import exact, gauge, init, paper, quality, segments, stream
from dipcal.solver.errors import FitError
from dipcal.solver.result import FitResult
from dipcal_model import axes as axis_maps

if TYPE_CHECKING:                         # annotations only
    from numpy.typing import ArrayLike

MAX_PASSES = 12
HISTORY_POINTS = 500
OUTLIERS_LISTED = 50      # rows left out that a calibration file lists (the rest are counted)
MIN_ROWS = 9
MIN_DISTINCT = 9
CAUCHY_C = 4.0            # Cauchy scale on t (chi_3 standardised): 98 % efficiency on clean rows
GROSS_FLOOR = 5.0         # smallest gross-outlier threshold on t
READMIT = 0.8             # a rejected row comes back below READMIT x the gross threshold
MOTION_SCATTER = 0.02     # robust scatter of |g| above which the verdict says the board moved
CHI2_3_MEDIAN = 2.366
LOOSE_FTOL = 1e-8         # intermediate IRLS passes
SUBSAMPLE = 100000        # intermediate IRLS passes fit at most this many units (a fixed random subset;
                          # every row is still scored); the final pass fits all and checks the rejections
LOOSE_GROUP = 16.0        # a pose whose samples' variance exceeds 16x (sd 4x) the pooled one is not averaged
MIN_GAP, MIN_SV_RATIO = init.MIN_GAP, init.MIN_SV_RATIO   # an ellipsoid fit's determination (init.determined)
STREAM_USABLE_MAX_DEG = 6.0   # a stream whose magnetometer is calibrated but the rest near the prior is
                              # usable while its whole predicted heading error stays within this
MAX_SCALE_RATIO = 2.0     # fitted gravity (field) against the readings' size: beyond, a wrong fit


class FitOptions:
    """What the caller asked for: ``fit``'s parameters, fixed for the whole fit (frozen)."""

    __slots__ = ("method", "dip_deg", "dip_source", "sensor", "units", "sd_a", "sd_m", "n", "groups", "where",
                 "robust", "ranges", "expected_field", "sensor_meta", "progress", "noise", "weights", "max_iter",
                 "tol", "max_time_s", "t_s", "gyro_rad_s")

    def __init__(self, **kw):
        for k in self.__slots__:
            object.__setattr__(self, k, kw.pop(k, None))
        if kw:
            raise TypeError("unknown fit options: %s" % ", ".join(sorted(kw)))

    def __setattr__(self, name, value):
        raise AttributeError("FitOptions are fixed for the fit (%s)" % name)

    @property
    def ml(self):
        """The weights are the maximum-likelihood ones (the exact method, none given)."""
        return self.method == "exact" and self.weights is None


class Record:
    """What the fit says as it goes, shared by every stage: notes, the records of rows left
    out ({file, line, pose, reason, row}), the solver's time and iterations."""

    def __init__(self):
        self.notes = []
        self.outliers = []
        self.sigma = {}              # row -> how far out the fine fit judged it (the file lists the worst)
        self.time_s = 0.0
        self.nit = 0


class Rows:
    """Stage 1's result, and what stages 2-6 work on: the units of the fit -- the log's rows,
    or (``to_pose_means``) its pose means.

    ``Ya``, ``Ym`` raw (N, 3); ``ya``, ``ym`` normalised by ``sa``, ``sm``; ``keep`` the rows
    in play; ``sig_a``, ``sig_m`` per-unit noise (normalised, or None) and ``noise_src``;
    ``groups`` (the log's rows' pose groups), ``gi`` (this object's group index),
    ``group_source``, ``within`` (pooled within-group sd per sensor, or None), ``moving`` /
    ``loose`` (groups scattering beyond LOOSE_GROUP x that noise), ``faces`` (gravity on the
    six faces only), ``stream`` (a hand-held stream); for pose means ``rows_of`` (unit ->
    its rows) and ``root`` (the Rows of the log's rows, which the records name)."""

    def __init__(self, Ya, Ym):
        self.Ya, self.Ym = Ya, Ym
        self.N0 = len(Ya)
        self.keep = np.ones(self.N0, bool)
        self.ya = self.ym = None
        self.sa = self.sm = None
        self.sig_a = self.sig_m = None
        self.noise_src = None
        self.groups = self.gi = None
        self.group_source = None
        self.within = self.moving = self.loose = None
        self.faces = False
        self.stream = False
        self.rows_of = None
        self.root = self

    def counts(self):
        """Samples behind each unit (N,): 1 per row, or each pose mean's row count."""
        if self.rows_of is None:
            return np.ones(self.N0)
        return np.array([len(r) for r in self.rows_of], float)

    def rows(self, j):
        """The log's rows of unit j."""
        return [int(j)] if self.rows_of is None else [int(i) for i in self.rows_of[j]]


class Start:
    """Stage 2: the ellipsoid fits (normalised) and the units screened out of the first fit."""

    def __init__(self, Ha0, va0, Hm0, vm0, screened):
        self.Ha0, self.va0, self.Hm0, self.vm0 = Ha0, va0, Hm0, vm0
        self.screened = screened


class AxisMap:
    """Stage 3: the axis map P, the start of R and d (``R0``, ``d``), the dip the paper
    method starts from."""

    def __init__(self, P, R0, d, dip_init):
        self.P, self.R0, self.d, self.dip_init = P, R0, d, dip_init


class Weights:
    """Stage 4: the per-unit lambdas, where they came from, the dip's variance beyond the
    noise (``info``), the state the fine fit starts from and the per-unit sd used."""

    def __init__(self, lam, src, info, st_start, sig_rows=None):
        self.lam, self.src, self.info, self.st_start, self.sig_rows = lam, src, info, st_start, sig_rows


class FineFit:
    """Stage 5: the fitted state and solver result, the units used (``idx``), the lambdas of
    the final pass (``lam``) and as used with the IRLS weights (``lam_used``), their source
    and dip-variance info, the IRLS record (``irls``: w, passes, scale, threshold, t), and for
    a stream its prior, the rows it held still and its motion summary."""

    def __init__(self, st, result, idx, lam, lam_used, src, info, irls, prior=None, held_rows=None, motion=None):
        self.st, self.result, self.idx = st, result, idx
        self.lam, self.lam_used, self.src, self.info, self.irls = lam, lam_used, src, info, irls
        self.prior, self.held_rows, self.motion = prior, held_rows, motion


# --------------------------------------------------------------------------- helpers of stage 1:
# outlier records, row norms, saturation, the unit and scale checks, noise from sd and n
def _where_record(opts, i, reason):
    """The outlier record of row i: {file, line, pose, reason, row}."""
    i = int(i)
    if opts.where is not None:
        w = dict(opts.where(i) or {})
    else:
        g = opts.groups
        w = {"file": None, "line": i + 1, "pose": int(g[i]) if g is not None and g[i] >= 0 else None}
    return {"file": w.get("file"), "line": w.get("line"), "pose": w.get("pose"), "reason": reason, "row": i}


def _where_text(opts, i):
    """'s.csv:12 (pose 3)', or 'row 12' without a file, for messages."""
    return readings.location(_where_record(opts, i, ""))


def _drop(rows, opts, rec, mask, reason_of):
    for i in np.nonzero(mask & rows.keep)[0]:
        rec.outliers.append(_where_record(opts, i, reason_of(i)))
    rows.keep &= ~mask


def _norms(Y):
    """Row norms without overflow or underflow (|y| = m |y / m|, m the row's max |y_i|)."""
    m = np.max(np.abs(Y), axis=1)
    safe = np.where(m > 0, m, 1.0)
    return m * np.sqrt(np.sum((Y / safe[:, None]) ** 2, 1))


def _saturated(Y, full_scale):
    """Rows with an axis at (or beyond) 99.5 % of full scale, or, without a known range,
    at a clipped extreme: the column's extreme value repeated in 3+ rows (the other axes
    changing), more than twice as often as any of the next three values in (a noisy quantised reading
    near its largest value has a thinning tail instead of a pile-up)."""
    if full_scale:
        return np.any(np.abs(Y) >= 0.995 * full_scale, 1)
    out = np.zeros(len(Y), bool)
    for j in range(3):
        col = Y[:, j]
        for ext, sgn in ((col.max(), 1.0), (col.min(), -1.0)):
            hit = col == ext
            nh = int(hit.sum())
            if nh < 3 or abs(ext) == 0 or len(np.unique(Y[hit], axis=0)) < 3:
                continue
            vals, cnt = np.unique(col[~hit], return_counts=True)
            nxt = cnt[-3:] if sgn > 0 else cnt[:3]
            if len(nxt) and nh <= 2 * int(np.max(nxt)):
                continue
            out |= hit
    return out


def _units_check(rows, opts):
    ua = opts.units[0]
    idx = np.nonzero(rows.keep)[0]
    na = _norms(rows.Ya[idx])
    med = float(np.median(na))
    # judged on the bulk of the rows: a few spikes (a tap, a bump) are outliers of one unit,
    # mixed units show in a tenth of the rows or more
    lo, hi = np.percentile(na, [10, 90])
    if lo > 0 and hi / lo > 4.0:
        i, j = idx[int(np.argmin(na))], idx[int(np.argmax(na))]
        raise FitError("the accelerometer magnitude varies from %.3g (%s) to %.3g (%s): mixed units in one "
                       "log, or the board was moving; record still poses in one unit"
                       % (na.min(), _where_text(opts, i), na.max(), _where_text(opts, j)))
    if ua in readings.ACCEL_MAG:
        ratio = med / readings.ACCEL_MAG[ua]
        if not (0.75 < ratio < 1.33):
            guess = readings.unit_of_size(med, 0)
            raise FitError("the accelerometer reads %.4g at rest but the log says %s; the unit is "
                           "probably %s: fix the '# accel_unit:' line (or the logger's scale)" % (med, ua, guess))


def field_units_check(field, unit):
    """The fitted field strength against the earth's in the log's declared unit: a factor
    100 or 1000 off is a unit mix-up, not a place (WMM: 0.22-0.67 gauss anywhere)."""
    if unit not in FIELD_RANGE or not np.isfinite(field):
        return
    lo, hi = FIELD_RANGE[unit]
    if lo <= field <= hi:
        return
    to_gauss = {"gauss": 1.0, "uT": 0.01, "milligauss": 1e-3, "nT": 1e-5}
    glo, ghi = FIELD_RANGE["gauss"]
    guess = [u for u, f in to_gauss.items() if u != unit and glo <= field * f <= ghi]
    raise FitError("the magnetometer reads a field of %.4g but the log says %s (the earth's field is %g-%g %s)%s: "
                   "fix the '# mag_unit:' line (gauss, uT or counts)"
                   % (field, unit, lo, hi, unit, "; the unit is probably " + guess[0] if guess else ""))


def scale_check(cal, sa, sm):
    """An ellipsoid whose size is off by more than MAX_SCALE_RATIO from the readings' own
    (gravity against the median |y_a|, the field against the RMS spread of y_m about their
    mean, which a sphere of directions puts at the field's radius) is a fit that went
    wrong, not a calibration."""
    u = cal["units"]
    for what, fitted, data, unit in (("gravity", cal["gravity"], sa, u["accel"]),
                                     ("field", cal["field"], sm, u["mag"])):
        r = fitted / data
        if not (1.0 / MAX_SCALE_RATIO <= r <= MAX_SCALE_RATIO):
            raise FitError("the fit went wrong: its %s is %.4g %s but the readings are of size %.4g (%.2gx): "
                           "the poses do not hold still; hold the board still at each orientation "
                           "(the 12-pose plan)" % (what, fitted, unit, data, r))


def _noise_from_sd(sd, n, scale, N):
    """Per-row noise of a pose mean (normalised units): sqrt(mean sd^2 / n) / scale."""
    if sd is None:
        return None
    sd = np.asarray(sd, float)
    n = np.ones(N) if n is None else np.asarray(n, float)
    if sd.shape != (N, 3) or n.shape != (N,) or not np.all(np.isfinite(sd)) or np.any(~np.isfinite(n)) \
            or np.any(n < 2):
        return None
    with np.errstate(over="ignore", under="ignore"):      # sd of 1e308: refused just below
        var = np.mean((sd / scale) ** 2, 1) / n
    if not np.all(np.isfinite(var)) or np.any(var > 1.0) or np.any((var > 0) & (var < 1e-24)):
        return None                  # sd or n beyond anything a sensor gives: not used
    if np.any(var <= 0):
        pos = var[var > 0]
        if not len(pos):
            return None
        var = np.maximum(var, np.min(pos))
    return np.sqrt(var)


# --------------------------------------------------------------------------- stage 1
def prepare(r, opts, rec):
    """Checks, dropped rows, groups, distinct orientations, scaling, per-row noise: fills the
    Rows r (made by the caller, so that a refusal can still say which poses moved)."""
    Ya, Ym = r.Ya, r.Ym
    bad = ~(np.all(np.isfinite(Ya), 1) & np.all(np.isfinite(Ym), 1))
    _drop(r, opts, rec, bad, lambda i: "not a finite number")
    if r.keep.any():
        # a failed I2C read logs zeros (or denormal garbage): the one rule of dipcal.readings
        # (the log reader has applied it already; library callers' arrays meet it here)
        try:
            failed = readings.failed_reads(Ya, Ym, r.keep)
        except ValueError as e:
            raise FitError(str(e)) from None
        for mask, why in failed:
            _drop(r, opts, rec, mask, lambda i, why=why: why)
    na = _norms(np.where(r.keep[:, None], Ya, 0.0))
    nm = _norms(np.where(r.keep[:, None], Ym, 0.0))
    for nn, what in ((na, "accelerometer"), (nm, "magnetometer")):
        if r.keep.any():
            med = float(np.median(nn[r.keep]))
            if not (readings.MIN_READING <= med <= readings.MAX_READING):
                raise FitError(readings.absurd_size(what, med))
    ranges = opts.ranges or (None, None)
    for j, (Y, what, fs) in enumerate(((Ya, "accelerometer", ranges[0]), (Ym, "magnetometer", ranges[1]))):
        sat = _saturated(np.where(r.keep[:, None], Y, 0.0), fs) & r.keep
        if sat.any():
            frac = sat.sum() / max(1, r.keep.sum())
            if frac > 0.3:
                first = int(np.nonzero(sat)[0][0])
                raise FitError("%d of %d rows saturate the %s%s (first: %s, %s): set a larger full-scale "
                               "range and record again"
                               % (sat.sum(), r.keep.sum(), what, " at +-%g %s" % (fs, opts.units[j]) if fs else "",
                                  _where_text(opts, first), " ".join("%.4g" % v for v in Y[first])))
            _drop(r, opts, rec, sat, lambda i, what=what: "%s saturated" % what)
    if r.keep.sum() < MIN_ROWS:
        raise FitError("only %d usable rows: record at least 12 still orientations (see the 12-pose plan)"
                       % r.keep.sum())
    _units_check(r, opts)
    _groups(r, opts, rec)
    idx = np.nonzero(r.keep)[0]
    ua_raw = init.unit_rows(Ya[idx])
    # orientations counted on the group means (a raw stream's rows repeat their pose)
    ga = init.unit_rows(r.gi.means(Ya))
    k_dist = init.distinct_directions(ga)
    r.stream = _is_stream(r, opts)
    if r.stream:
        rec.notes.append("hand-held stream (%s): every row is fitted, weighted by its motion" % r.group_source)
    elif k_dist < MIN_DISTINCT:
        # Gravity on fewer than nine directions: a full accelerometer ellipsoid is not
        # determined by the accelerometer alone.  Six faces with several headings each (the
        # board's 24-pose plan placed on a table) are still enough for the joint fit: the
        # constant dip across the headings of a face pins its gravity direction in
        # magnetometer axes.  Start from an axis-aligned ellipsoid then.
        gm = r.gi.means(Ym)
        k_pose = init.distinct_poses(ga, init.unit_rows(gm - gm.mean(0)))
        axes_ok = False
        if k_dist >= 6 and k_pose >= 12:
            try:
                axes_ok = init.axes_ellipsoid_fit(Ya[idx])[3]["sv_ratio"] > 1e-6
            except FitError:
                axes_ok = False
        if not axes_ok:
            raise FitError("only %d distinct gravity directions in %d distinct poses: record the 12-pose "
                           "plan (faces and 45-degree tilts), or all six faces with four headings each "
                           "(the 24-pose plan)" % (k_dist, k_pose))
        r.faces = True
        rec.notes.append("gravity on only %d directions (%d poses): accelerometer started from an axis-aligned "
                         "ellipsoid, its cross-axis terms determined by the dip across headings" % (k_dist, k_pose))
    # gravity (field) directions on one circle -- a great circle or a cone: every
    # orientation a rotation about one axis -- lie in one plane, the ellipsoid is not
    # determined: the centred directions then have no spread out of that plane
    if min(init.coverage(ua_raw), init.coverage(init.unit_rows(Ya[idx] - Ya[idx].mean(0)))) < 0.02:
        raise FitError("all orientations are rotations about one axis (gravity stays on one circle; %s): "
                       "also tilt the board onto its other faces" % stream.sides_text(stream.faces_seen(ua_raw)))
    dm = Ym[idx] - Ym[idx].mean(0)
    cm = float(np.max(np.abs(dm)))
    if not cm > 1e-9 * float(np.max(np.abs(Ym[idx]))):
        raise FitError("the magnetometer readings do not change between samples: turn the board through "
                       "at least 12 different orientations (is the magnetometer connected?)")
    if init.coverage(init.unit_rows(dm)) < 0.02:
        raise FitError("the field directions lie in one plane (every orientation a rotation about one axis "
                       "relative to the field): also turn the board to other headings and faces")
    r.sa = float(np.median(_norms(Ya[idx])))
    r.sm = cm * float(np.sqrt(np.mean(np.sum((dm / cm) ** 2, 1))))
    # stored column-major: the solver's component-major (3, N) view of them is no copy
    r.ya = np.asfortranarray(np.where(r.keep[:, None], Ya, 0.0) / r.sa)
    r.ym = np.asfortranarray(np.where(r.keep[:, None], Ym, 0.0) / r.sm)
    # per-row noise (normalised units)
    if opts.noise is not None:
        r.sig_a = np.broadcast_to(np.asarray(opts.noise[0], float) / r.sa, (r.N0,)).copy()
        r.sig_m = np.broadcast_to(np.asarray(opts.noise[1], float) / r.sm, (r.N0,)).copy()
        r.noise_src = "given"
    else:
        sa_ = _noise_from_sd(opts.sd_a, opts.n, r.sa, r.N0)
        sm_ = _noise_from_sd(opts.sd_m, opts.n, r.sm, r.N0)
        if sa_ is not None and sm_ is not None:
            r.sig_a, r.sig_m, r.noise_src = sa_, sm_, "log sd/sqrt(n)"
        elif r.within is not None:
            r.sig_a = np.full(r.N0, r.within[0] / r.sa)
            r.sig_m = np.full(r.N0, r.within[1] / r.sm)
            r.noise_src = "within-pose spread of the samples"
    return r


def _is_stream(r, opts):
    """A hand-held stream: no pose column, not pose means, >= MIN_STREAM_ROWS rows, and its
    still segments cannot carry the pose path -- fewer than MIN_DISTINCT distinct gravity
    directions among the segments that last ``stream.MIN_POSE_S`` (``MIN_POSE_ROWS`` rows
    without a time column), or less than half of the rows in them.  (At 285 Hz a hand
    turning the board slowly leaves many still segments of a few ms: they are no poses.)"""
    g0 = opts.groups
    if g0 is not None and np.any(g0[r.keep] >= 0):
        return False
    if not str(r.group_source).startswith("still segments"):
        return False
    n = int(r.keep.sum())
    if n < stream.MIN_STREAM_ROWS:
        return False
    gi = r.gi
    rows = gi.rows()
    g = gi.gid[rows]
    in_seg = r.groups[rows] >= 0
    t, half = stream.time_axis(opts.t_s, r.N0)
    if half == stream.HALF_WINDOW_S:
        tt = t[rows]
        last = np.full(gi.G, -np.inf)
        np.maximum.at(last, g, tt)
        first = np.full(gi.G, np.inf)
        np.minimum.at(first, g, tt)
        long_ = (last - first) >= stream.MIN_POSE_S
    else:
        long_ = gi.counts >= stream.MIN_POSE_ROWS
    long_rows = in_seg & long_[g]
    if long_rows.sum() < 0.5 * n:
        return True
    pose_groups = np.unique(g[long_rows])
    return init.distinct_directions(init.unit_rows(gi.means(r.Ya)[pose_groups])) < MIN_DISTINCT


def _groups(r, opts, rec):
    """Pose groups (given, or still segments), the within-group noise, in-group outliers."""
    g = opts.groups
    pose_means = _noise_from_sd(opts.sd_a, opts.n, 1.0, r.N0) is not None
    if (g is None or not np.any(g[r.keep] >= 0)) and pose_means:
        g = np.arange(r.N0)                 # rows are pose means (sd and n given)
        r.group_source = "one pose per row (pose means)"
    elif g is None or not np.any(g[r.keep] >= 0):
        idx = np.nonzero(r.keep)[0]
        seg, info = segments.still_segments(r.Ya[idx], r.Ym[idx])
        g = np.full(r.N0, -1, int)
        g[idx] = seg
        r.group_source = "still segments found in the data (%d segments, %d of %d rows)" % (
            info["segments"], info["rows_in_segments"], len(idx))
        if info["segments"]:
            rec.notes.append("no pose column: %s" % r.group_source)
    else:
        r.group_source = "pose column"
    r.groups = g
    gi = segments.GroupIndex(g, r.keep)
    wa = segments.within_noise(r.Ya, gi)
    wm = segments.within_noise(r.Ym, gi)
    r.within = (wa, wm) if wa and wm else None
    r.moving = _loose_groups(r, gi)          # before the in-group drop, which may take whole poses
    dropped = False
    if opts.robust and r.within is not None:
        z = segments.gross_z(int(r.keep.sum()), k=3)
        out, t, which = segments.in_group_outliers(r.Ya, r.Ym, gi, wa, wm, z)
        why = {int(i): "%s reading %.1f sigma from its pose's mean (a spike or a bump?)" % (w, s)
               for i, s, w in zip(out, t, which)}
        m = np.zeros(r.N0, bool)
        m[out] = True
        _drop(r, opts, rec, m, lambda i: why[int(i)])
        dropped = bool(len(out))
    r.gi = segments.GroupIndex(g, r.keep) if dropped else gi
    r.loose = _loose_groups(r, r.gi) if dropped else r.moving


def _loose_groups(r, gi):
    """(G,) bool: the groups of ``gi`` whose samples scatter beyond LOOSE_GROUP x the pooled
    noise (moving in the pose, or two poses under one id); None without a within-group noise."""
    if r.within is None or not np.any(gi.counts >= 2):
        return None
    rows = gi.rows()
    g = gi.gid[rows]
    res2 = np.sum((r.Ya[rows] - gi.means(r.Ya)[g]) ** 2, 1) / r.within[0] ** 2 \
        + np.sum((r.Ym[rows] - gi.means(r.Ym)[g]) ** 2, 1) / r.within[1] ** 2
    dof = np.maximum(6.0 * (gi.counts - 1.0), 1.0)
    ratio = np.bincount(g, res2, minlength=gi.G) / dof
    return (gi.counts >= 2) & (ratio > LOOSE_GROUP)


def motion_hint(rows, message=""):
    """'; N of G poses were moving: ...' when the pose groups showed motion, else ''
    (the advice left out when ``message`` already gives it)."""
    loose = None if rows is None else rows.root.moving
    if loose is None or not loose.any():
        return ""
    return "; %d of %d poses were moving%s" % (int(loose.sum()), len(loose), "" if "hold the board still"
                                               in message else ": hold the board still at each pose")


def to_pose_means(r, rec):
    """A raw log with pose groups (given, or still segments) is fitted on its pose means:
    a still pose has one orientation, and a row-by-row fit gives every sample its own (up
    to 2x the heading error on the 12-pose plan, and N-sized work).  Returns the Rows of the
    means (each unit one group: mean, noise = within-pose sd / sqrt(n); a row in no group
    stays a unit of its own), or r itself when no group has two rows or the noise is
    unknown.  The stages after this one work on units; records name the rows."""
    gi = r.gi
    if r.within is None or not np.any(gi.counts >= 2) or gi.G >= int(r.keep.sum()) \
            or r.noise_src == "log sd/sqrt(n)":
        # (rows that are pose means already are never averaged: two logs' "pose 3" are
        # different poses)
        return r
    # a group whose samples scatter far beyond the pooled noise (moving in the pose, or two
    # poses under one id) is not averaged: its rows stay units of their own
    rows = gi.rows()
    g = gi.gid[rows]
    if r.loose.any():
        groups = r.groups.copy()
        groups[rows[r.loose[g]]] = -1
        rec.notes.append("%d of %d poses scatter beyond %.0fx the pooled sample noise (moving?): their rows are "
                         "judged one by one" % (int(r.loose.sum()), gi.G, math.sqrt(LOOSE_GROUP)))
        gi = segments.GroupIndex(groups, r.keep)
        r.gi = gi
        if not np.any(gi.counts >= 2):
            return r
    rows = gi.rows()
    g = gi.gid[rows]
    e = Rows(gi.means(r.Ya), gi.means(r.Ym))
    e.root = r
    order = np.argsort(g, kind="stable")
    bounds = np.cumsum(np.concatenate([[0], gi.counts.astype(int)]))
    e.rows_of = [rows[order[bounds[j]:bounds[j + 1]]] for j in range(gi.G)]
    e.sa, e.sm, e.faces, e.within = r.sa, r.sm, r.faces, r.within
    e.ya, e.ym = e.Ya / r.sa, e.Ym / r.sm
    n = gi.counts
    e.sig_a = np.sqrt(np.bincount(g, r.sig_a[rows] ** 2, minlength=gi.G) / n) / np.sqrt(n)
    e.sig_m = np.sqrt(np.bincount(g, r.sig_m[rows] ** 2, minlength=gi.G) / n) / np.sqrt(n)
    e.noise_src = "pose means of the samples (within-pose sd / sqrt(n))"
    e.groups = r.groups
    e.group_source = r.group_source
    e.gi = segments.GroupIndex(np.arange(gi.G), e.keep)
    rec.notes.append("fitted on %d pose means of %d rows (noise: the within-pose spread)" % (gi.G, len(rows)))
    return e


# --------------------------------------------------------------------------- stage 2
def initial_fit(u, opts, rec):
    """Ellipsoid fits of both sensors (on group means, robust) and the field-direction
    check: the Start, and the unit directions of the units it keeps (for ``axes``)."""
    rows = np.nonzero(u.keep)[0]
    kind = "axes" if u.faces else "full"
    if opts.robust:
        nu = u.counts()
        Ha0, ha0, va0, infa, ina = init.robust_ellipsoid_fit(u.ya, "accelerometer", u.gi, u.sig_a, kind=kind,
                                                             n_units=nu)
        Hm0, hm0, vm0, infm, inm = init.robust_ellipsoid_fit(u.ym, "magnetometer", u.gi, u.sig_m, n_units=nu)
        screened = u.keep & ~(ina & inm)          # initial weight 0; the fine fit may take them back
        if u.rows_of is not None:
            # rows in no still pose (moving between or during poses) start outside the fit
            # when the pose means can carry it alone; each is then judged against that fit
            multi = nu >= 2
            if int(np.sum(multi & u.keep & ~screened)) >= MIN_ROWS:
                screened |= u.keep & ~multi
        for what, inf in (("accelerometer", infa), ("magnetometer", infm)):
            if len(inf.get("groups_out", [])):
                rec.notes.append("%s ellipsoid: %d of %d poses set aside by the screen (|z| > %.1f)"
                                 % (what, len(inf["groups_out"]), inf["groups"], inf["z_threshold"]))
    else:
        efit = init.axes_ellipsoid_fit if u.faces else init.ellipsoid_fit
        Ha0, ha0, va0, infa = efit(u.ya[rows], "accelerometer")
        Hm0, hm0, vm0, infm = init.ellipsoid_fit(u.ym[rows], "magnetometer")
        screened = np.zeros(u.N0, bool)
    for what, inf, Y, H, v in (("accelerometer", infa, u.ya, Ha0, va0), ("magnetometer", infm, u.ym, Hm0, vm0)):
        if not init.determined(inf):
            # a second quadric (a cylinder, a pair of planes) fits the readings within their
            # noise: e.g. rotations about one axis at two tilts, or directions on one cap
            U = init.unit_rows(init.affine(Y[rows], H, v))
            c = U.mean(0)
            cap = float(np.degrees(np.arccos(np.clip(np.min(U @ (c / np.linalg.norm(c))), -1, 1))))
            hint = ""
            if cap < 100:
                hint = ("; the %s directions stay within %.0f deg of one direction: also turn the board over "
                        "(upside down, onto its sides)" % ("gravity" if what[0] == "a" else "field", cap))
            raise FitError("the orientations do not determine the %s ellipsoid (another quadric fits them as "
                           "well: singular values %.3g, %.3g of the fit)%s: record 12 or more poses spread over "
                           "all faces" % (what, inf["sv"][-2] / inf["sv"][0], inf["sv"][-1] / inf["sv"][0], hint))
    use = u.keep & ~screened
    U = init.unit_rows(init.affine(u.ya[use], Ha0, va0))
    W = init.unit_rows(init.affine(u.ym[use], Hm0, vm0))
    return Start(Ha0, va0, Hm0, vm0, screened), U, W


# --------------------------------------------------------------------------- stage 3
def decide_sign(cands, expected_dip=None, dip_source=None, sensor=None):
    """Pick the candidate (field sign) and say who decided.  Returns (cand, note)."""
    by_dip = None
    if expected_dip is not None and abs(expected_dip) >= 5.0:
        want = float(model_np.d_of_dip_deg(expected_dip))     # f.Rm
        by_dip = max(cands, key=lambda c: c["d"] * np.sign(want))
    by_map = None
    P_s = None
    if sensor:
        P_s = np.asarray(axis_maps.axis_map(sensor), float)
        by_map = [c for c in cands if np.sign(c["det"]) == np.sign(np.linalg.det(P_s))][0]
    if by_dip is not None and by_map is not None and by_dip is not by_map:
        raise FitError(_conflict(sensor, by_map["d"], dip_source, expected_dip))
    if by_dip is not None:
        note = "field sign decided by the expected dip (%s, %.2f deg)" % (dip_source or "--dip", expected_dip)
        if by_map is not None:
            note += "; agrees with the %s axis map" % str(sensor).upper()
        return by_dip, note
    if by_map is not None:
        note = "field sign decided by the %s axis map (det %+d)" % (str(sensor).upper(), int(round(np.linalg.det(P_s))))
        if expected_dip is not None:
            note += " (the expected dip %.1f deg is too close to 0 to decide)" % expected_dip
        return by_map, note
    raise FitError("the data fit a reflected magnetometer with dip %+.1f deg equally well as a rotated "
                   "one with dip %+.1f deg: give --dip DEG, or --lat/--lon for the WMM, or --sensor "
                   "(e.g. lsm9ds1)" % (_dip_of(cands[0]["d"]), _dip_of(cands[1]["d"])))


def _dip_of(dd):
    return float(model_np.dip_deg_of_d(dd))


def _conflict(sensor, d_map, dip_source, expected_dip):
    return ("the %s axis map gives a dip of %.1f deg but %s expects %.1f deg: check the location (south "
            "latitudes are negative) and the sensor, or give --dip"
            % (str(sensor).upper(), _dip_of(d_map), dip_source or "the given dip", expected_dip))


def _describe_map(P):
    names = "xyz"
    parts = []
    for r in range(3):
        c = int(np.argmax(np.abs(P[r])))
        parts.append("%s%s" % ("-" if P[r, c] < 0 else "+", names[c]))
    return "accel (x,y,z) = mag (%s)" % ",".join(parts)


def axes(U, W, opts, rec):
    """Axis map and field sign from the start's unit directions U, W: the known map when
    there is one, else the detected one.  Returns the AxisMap."""
    det = init.detect_axes(U, W)
    info = det["info"]
    P_s = np.asarray(axis_maps.axis_map(opts.sensor), float) if opts.sensor else None
    if P_s is None:
        if not info["determined"]:
            raise FitError("the relation between the accelerometer and magnetometer axes is not determined by "
                           "these poses (singular-value spread %.2f, gap %.2f, second solution at %.2g): give "
                           "--sensor (e.g. lsm9ds1), or record the 12- or 24-pose plan again, still and away from "
                           "metal" % (info["m_spread"], info["gap"], info["sv2"]))
        cand, note = decide_sign(det["candidates"], opts.dip_deg, opts.dip_source, None)
        rec.notes.append(note)
        rec.notes.append("axis map detected: %s (det %+d); residual misalignment %.1f deg"
                         % (_describe_map(cand["P"]), int(round(np.linalg.det(cand["P"]))), cand["angle_deg"]))
    else:
        name = str(opts.sensor).upper()
        cand, P_det = init.with_known_map(det, P_s)
        if opts.dip_deg is not None and abs(opts.dip_deg) >= 5.0:
            want = float(model_np.d_of_dip_deg(opts.dip_deg))
            if cand["d"] * want < 0:
                # the known map is right: a start whose dip disagrees with the expected one is
                # suspect, not the map; the fit starts from R = I and the expected dip, and only
                # a fitted dip of the wrong sign is refused (``calibration``)
                rec.notes.append("the start's axis relation gives a dip of %.1f deg against the expected %.1f deg: "
                                 "started from R = I and the expected dip instead"
                                 % (_dip_of(cand["d"]), opts.dip_deg))
                cand = dict(cand, R0=np.eye(3), d=want, angle_deg=0.0)
            rec.notes.append("field sign decided by the %s axis map (det %+d); agrees with the expected dip "
                             "(%s, %.2f deg)" % (name, int(round(np.linalg.det(P_s))), opts.dip_source or "--dip",
                                                 opts.dip_deg))
        else:
            rec.notes.append("field sign decided by the %s axis map (det %+d)%s"
                             % (name, int(round(np.linalg.det(P_s))),
                                "" if opts.dip_deg is None else
                                " (the expected dip %.1f deg is too close to 0 to decide)" % opts.dip_deg))
        if not info["determined"]:
            rec.notes.append("WARNING: these poses determine the axis relation poorly (singular-value spread "
                             "%.2f, gap %.2f); fitted with the %s map" % (info["m_spread"], info["gap"], name))
            if cand["angle_deg"] > 30.0:
                cand = dict(cand, R0=np.eye(3), angle_deg=0.0)
        elif not np.allclose(P_det, P_s):
            rec.notes.append("WARNING: the data's axis map (%s) differs from the %s map by a %.0f deg rotation "
                             "(magnetometer mounted turned/upside down?); fitted with the %s map, R carries "
                             "the %.0f deg" % (_describe_map(P_det), name, gauge.angle_deg(P_det @ P_s.T), name,
                                               cand["angle_deg"]))
        else:
            rec.notes.append("axis map: %s (%s, det %+d); the data agree, residual misalignment %.1f deg"
                             % (_describe_map(P_s), name, int(round(np.linalg.det(P_s))), cand["angle_deg"]))
    dip_init = opts.dip_deg if opts.dip_deg is not None else _dip_of(cand["d"])
    return AxisMap(cand["P"], cand["R0"], cand["d"], dip_init)


# --------------------------------------------------------------------------- stage 4
def _state0(u, start, amap, idx, paper_init=False):
    Hm = amap.P @ start.Hm0
    vm = amap.P @ start.vm0
    if paper_init:
        Ha, va, R, dd = np.eye(3), np.zeros(3), np.eye(3), float(model_np.d_of_dip_deg(amap.dip_init))
    else:
        Ha, va, R, dd = start.Ha0, start.va0, amap.R0, amap.d
    F = _directions(u.ya, idx, Ha, va)
    M = _directions(u.ym, idx, Hm, vm)
    return exact.State(Ha, va, start.Hm0, amap.P, vm, R, dd, F, M)


def _directions(Y, idx, H, v):
    """``init.unit_rows(Y[idx] @ H.T - v)`` laid out column-major (its transpose is the
    solver's (3, n) array, no copy)."""
    X = H @ (Y.T if len(idx) == len(Y) else Y[idx].T)
    X -= np.asarray(v, float)[:, None]
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        X /= np.max(np.abs(X), axis=0)
        X /= np.sqrt(X[0] * X[0] + X[1] * X[1] + X[2] * X[2])
    return X.T


def _state_for(u, st, idx):
    """st's globals with directions for the rows idx (the locals of rows new to the fit
    start from their calibrated readings)."""
    F = _directions(u.ya, idx, st.Ha, st.va)
    M = _directions(u.ym, idx, st.Hm, st.vm)
    return exact.State(st.Ha, st.va, st.G, st.P, st.vm, st.R, st.d, F, M)


def _state_warm(u, st, prev_idx, idx):
    """``_state_for`` whose rows that were in the fit of st (rows prev_idx) keep st's fitted
    directions (a warm start of the locals too, for a refit after a few rows changed)."""
    new = _state_for(u, st, idx)
    pos = np.minimum(np.searchsorted(prev_idx, idx), len(prev_idx) - 1)
    same = prev_idx[pos] == idx
    new.F[same] = st.F[pos[same]]
    new.M[same] = st.M[pos[same]]
    return new


def _run_exact(u, opts, rec, st, idx, lam, loose=False, w=None, ya=None, prior=None):
    """The exact LM on the units idx with weights lam (times the IRLS weights w, if given);
    ``ya``: the accelerometer rows to fit instead of u.ya (a stream's, ``stream_fit``);
    ``prior``: a stream's (``exact.stream_prior``)."""
    wa = np.sqrt(lam["a"][idx] if w is None else lam["a"][idx] * w[idx])
    wm = np.sqrt(lam["m"][idx] if w is None else lam["m"][idx] * w[idx])
    wl = np.sqrt(lam["al"][idx] if w is None else lam["al"][idx] * w[idx])
    cb = None
    if opts.progress is not None and opts.method == "exact":
        base = rec.nit

        def cb(it, c):
            opts.progress(base + it, c)
    # intermediate IRLS passes stop early (their weights change anyway); the final pass
    # converges to the full tolerance
    limit = opts.max_iter if opts.method == "exact" else None      # (paper: max_iter is the descent's)
    # the rows as column-major (n, 3): the solver's (3, n) view of them is no second copy
    st, res = exact.solve(st, quality.take_rows(u.ya if ya is None else ya, idx), quality.take_rows(u.ym, idx),
                          wa, wm, wl, max_iter=limit or (20 if loose else 100),
                          ftol=LOOSE_FTOL if loose else (opts.tol or 1e-12), xtol=1e-6 if loose else 1e-10,
                          callback=cb, prior=prior)
    rec.time_s += res.time_s
    rec.nit += res.nit
    return st, res


def _robust_var(x, w=None):
    """Robust second moment: (1.4826 MAD)^2 + median^2, medians weighted by w."""
    med = segments.wmedian(x, w)
    return (1.4826 * segments.wmedian(np.abs(x - med), w)) ** 2 + med ** 2


def _full(lam, rows, N0):
    """lam defined on every row (rows outside the fit get the median, for scoring)."""
    out = {}
    for k, v in lam.items():
        v = np.array(v, float)
        med = float(np.median(v[rows])) if len(rows) else 1.0
        v[v <= 0] = med
        out[k] = v
    return out


def ml_lambdas(u, st, idx, sa_, sm_):
    """ML weights of every kept row: 1/sigma^2 per sensor; the dip's from the robust spread
    of the dip residual over the rows idx, beyond what the sensor noise explains."""
    c2 = 1.0 - st.d ** 2
    s = np.empty(len(idx))
    for a, b, _, _, dots in _row_geometry(u, st, idx):
        np.subtract(st.d, dots, out=s[a:b])
    # each unit counted by its samples: a few single moving samples must not set the dip's
    # spread for the pose means
    var_obs = _robust_var(s, u.counts()[idx]) * len(s) / max(1, len(s) - 4)
    extra = max(var_obs - float(np.median(c2 * (sa_[idx] ** 2 + sm_[idx] ** 2))), 0.0)
    rows = np.nonzero(u.keep)[0]
    prop = c2 * (sa_[rows] ** 2 + sm_[rows] ** 2)
    sal2 = np.maximum(extra, 0.01 * prop)
    lam = {"a": np.zeros(u.N0), "m": np.zeros(u.N0), "al": np.zeros(u.N0)}
    lam["a"][rows] = 1.0 / sa_[rows] ** 2
    lam["m"][rows] = 1.0 / sm_[rows] ** 2
    lam["al"][rows] = 1.0 / sal2
    return lam, {"sigma_al": float(np.sqrt(np.mean(sal2))), "dip_var_extra": extra}


def weights_stage(u, start, amap, opts, rec):
    """ML weights lambda (per unit), from the known noise or the residuals of a first fit:
    the Weights."""
    idx = np.nonzero(u.keep & ~start.screened)[0]
    st0 = _state0(u, start, amap, idx[:0])     # the globals: each fit starts its rows' directions
    if opts.weights is not None:
        lam = {k: np.full(u.N0, float(opts.weights.get(k, 1.0))) for k in ("a", "m", "al")}
        return Weights(lam, "given", {}, st0)
    if u.sig_a is None or u.sig_m is None:
        # noise unknown: the robust spread (MAD) of the magnitude residuals -- of the
        # ellipsoid fits (each is its sensor's own ML fit), or, when the accelerometer
        # started axis-aligned (cross-axis terms still missing), of a first unit-weight fit
        if u.faces:
            lam1 = {k: np.ones(u.N0) for k in ("a", "m", "al")}
            sub = _subsample(idx)
            stref, _ = _run_exact(u, opts, rec, _state_for(u, st0, sub), sub, lam1, loose=True)
            src = "residuals of a first fit"
        else:
            stref = st0
            src = "residuals of the ellipsoid fits"
        ea = init.magnitude_residuals(u.ya[idx], stref.Ha, stref.va)
        em = init.magnitude_residuals(u.ym[idx], stref.Hm, stref.vm)
        f = math.sqrt(len(idx) / max(1, len(idx) - 9))
        s1 = 1.4826 * float(np.median(np.abs(ea - np.median(ea)))) * f
        s2 = 1.4826 * float(np.median(np.abs(em - np.median(em)))) * f
        sa_rows = np.full(u.N0, max(s1, 1e-7))
        sm_rows = np.full(u.N0, max(s2, 1e-7))
    else:
        sa_rows, sm_rows = u.sig_a, u.sig_m
        stref = st0
        src = u.noise_src
    lam, info = ml_lambdas(u, stref, idx, sa_rows, sm_rows)
    return Weights(lam, src, info, stref, (sa_rows, sm_rows))


# --------------------------------------------------------------------------- stage 5
BLOCK = 65536             # rows per block of the per-row scores (temporaries stay small)


def _row_geometry(u, st, rows):
    """By blocks of the rows: (a, b, |u|, |w|, u.Rw / (|u| |w|)) for rows[a:b], with
    u = H_a y_a - v_a and w = H_m y_m - v_m, component-major (a block of consecutive rows
    is a view of the column-major readings, no gather)."""
    YA, YM = u.ya.T, u.ym.T
    RHm = st.R @ st.Hm
    Rvm = st.R @ st.vm
    for a in range(0, len(rows), BLOCK):
        rb = rows[a:a + BLOCK]
        b = a + len(rb)
        if rb[-1] - rb[0] == len(rb) - 1:
            ya, ym = YA[:, rb[0]:rb[-1] + 1], YM[:, rb[0]:rb[-1] + 1]
        else:
            ya, ym = YA[:, rb], YM[:, rb]
        x = st.Ha @ ya
        x -= st.va[:, None]
        w = RHm @ ym                                  # R w (|R w| = |w|)
        w -= Rvm[:, None]
        nu = np.sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2])
        nw = np.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
        dots = x[0] * w[0] + x[1] * w[1] + x[2] * w[2]
        dots /= nu * nw
        yield a, b, nu, nw, dots


def standardised(u, st, rows, lam, info):
    """Per-row standardised residuals (gravity magnitude, field magnitude, dip) at st for
    the rows, from the ML lambdas (``info``: their dip variance beyond the noise): each
    residual over its sd.  Returns (t (n,), components (n, 3), raw (n, 3))."""
    n = len(rows)
    t, comp, raw = np.empty(n), np.empty((n, 3)), np.empty((n, 3))
    extra = info.get("dip_var_extra", 0.0)
    asin_d = math.asin(st.d)
    for a, b, nu, nw, dots in _row_geometry(u, st, rows):
        rb = rows[a:b]
        va, vm = 1.0 / lam["a"][rb], 1.0 / lam["m"][rb]
        raw[a:b, 0] = nu - 1.0
        raw[a:b, 1] = nw - 1.0
        raw[a:b, 2] = -np.arcsin(np.clip(dots, -1, 1)) + asin_d
        # the dip residual of the readings (not of the fitted directions, which absorb the
        # noise): the sensor noise propagated, plus the dip's own variance beyond it
        vs = (1.0 - st.d ** 2) * (va + vm) + extra
        c = comp[a:b]
        c[:, 0] = raw[a:b, 0] / np.sqrt(va)
        c[:, 1] = raw[a:b, 1] / np.sqrt(vm)
        c[:, 2] = (st.d - dots) / np.sqrt(vs)
        t[a:b] = np.sqrt(c[:, 0] ** 2 + c[:, 1] ** 2 + c[:, 2] ** 2)
    return t, comp, raw


_REASONS = (("gravity magnitude", "%+.1f %%", 100.0, "moving?"),
            ("field magnitude", "%+.1f %%", 100.0, "magnet or steel nearby?"),
            ("dip", "%+.2f deg", 180.0 / math.pi, "magnet or steel nearby, or moving?"))


def _reason(comp, raw, t, thr):
    j = int(np.argmax(np.abs(comp)))
    what, fmt, k, hint = _REASONS[j]
    return "%s off by %s (%s; %.1f sigma, threshold %.1f)" % (what, fmt % (raw[j] * k), hint, t, thr)


def _subsample(idx, size=SUBSAMPLE):
    """idx itself, or a fixed random subset of ``size`` of its entries (sorted), when longer."""
    if len(idx) <= size:
        return idx
    return np.sort(np.random.default_rng(0).choice(idx, size, replace=False))


def robust_fine_fit(u, start, amap, wts, opts, rec):
    """IRLS around the exact LM (Cauchy weights, gross outliers out), then ``paper`` if asked.
    With more than ``SUBSAMPLE`` units the intermediate passes fit a subset (every row is
    scored at each pass); the final pass fits all, and its scores must reject the same rows,
    else one more full pass runs with the weights they give.  Returns the FineFit."""
    lam, info = wts.lam, wts.info
    wts.lam = None                # (the fine fit's lambdas replace them: one set of per-row weights alive)
    cand_rows = np.nonzero(u.keep)[0]                       # rows the fine fit judges
    w = np.where(u.keep & ~start.screened, 1.0, 0.0)
    st = wts.st_start
    wts.st_start = None           # its (N, 3) directions are not kept
    result = None
    thr = max(GROSS_FLOOR, segments.gross_z(len(cand_rows), k=3))
    n_cand = u.counts()[cand_rows]            # the robust scale counts samples, not units
    scale = 1.0
    passes = 0
    last_t = None
    final = not opts.robust
    sub_used = False              # an intermediate pass fitted a subset: the final pass is checked
    warm = None                   # rows of a full fit whose directions start the next one
    for rpass in range(MAX_PASSES):
        passes = rpass + 1
        idx = np.nonzero(w > 0)[0]
        fit_idx = idx if final else _subsample(idx)
        sub_used = sub_used or fit_idx is not idx
        st0 = _state_for(u, st, fit_idx) if warm is None else _state_warm(u, st, warm, fit_idx)
        warm = None
        st, res = _run_exact(u, opts, rec, st0, fit_idx, lam, loose=not final, w=w)
        del st0
        result = res
        if final and not sub_used:
            break
        t, comp, raw = standardised(u, st, cand_rows, _full(lam, cand_rows, u.N0), info)
        inl = w[cand_rows] > 0
        # robust scale: the rows may scatter more than their noise says (poses that disagree
        # a little), never less -- with few poses the fit absorbs part of the noise
        # (36 residuals, 22 unknowns for 12 pose means) and the median would understate it
        scale = max(1.0, math.sqrt(segments.wmedian(t[inl] ** 2, n_cand[inl]) / CHI2_3_MEDIAN))
        t = t / scale
        w_new = np.zeros(u.N0)
        w_new[cand_rows] = 1.0 / (1.0 + (t / CAUCHY_C) ** 2)
        out_now = ~inl                                        # rejected before this pass
        gross = t > thr
        top = float(np.max(t[gross & inl])) if (gross & inl).any() else 0.0
        reject = gross & inl & (t >= 0.5 * top)               # only the clearly worst per pass
        stay_out = out_now & ~(t <= READMIT * thr)
        w_new[cand_rows[reject | stay_out]] = 0.0
        # scores of the rows out (now or before: their reasons), not (n, 3) arrays of all rows
        o = np.nonzero((w_new[cand_rows] <= 0) | ~inl)[0]
        last_t = (cand_rows[o], t[o], comp[o] / scale, raw[o])
        del comp, raw
        if final:
            # exact check of the subsampled passes: the full fit rejects the same rows and its
            # weights agree (the loop's settling test), else one more full pass with them
            if np.array_equal(w_new > 0, w > 0) and float(np.max(np.abs(w_new - w))) < 1e-2:
                break
            sub_used = False
            warm = idx            # the next full pass starts from this one's directions
        if (w_new > 0).sum() < MIN_ROWS:
            final = True
            continue
        al_old = lam["al"]
        if opts.weights is None:
            # the dip's weight from the rows this fit trusts (the first fit saw the bad ones)
            lam, info = ml_lambdas(u, st, np.nonzero(w_new >= 0.5)[0], *wts.sig_rows)
        changed = not np.array_equal(w_new > 0, w > 0)
        dw = float(np.max(np.abs(w_new - w)))
        dal = float(np.max(np.abs(lam["al"] - al_old) / np.maximum(np.abs(al_old), 1e-300)))
        w = w_new
        if (not changed and dw < 1e-2 and dal < 1e-2) or rpass == MAX_PASSES - 2:
            final = True          # weights settled (or pass limit): one converged pass with them
    irls = {"w": w, "passes": passes, "scale": scale, "threshold": thr, "t": last_t}
    idx = np.nonzero(w > 0)[0]
    fine = FineFit(st, result, idx, lam, {k: lam[k] * w for k in lam}, wts.src, info, irls)
    if opts.method == "paper":
        _paper_refit(u, start, amap, opts, rec, fine)
    return fine


def _paper_refit(u, start, amap, opts, rec, fine):
    """``method="paper"``: the paper's gradient descent (Eq. 14, fixed weights) on the units
    ``fine.idx``; it replaces the fine fit's state, result and weights."""
    idx = fine.idx
    pw = dict(paper.DEFAULT_WEIGHTS)
    if opts.weights is not None:
        pw.update(opts.weights)
    fine.st, fine.result = paper.solve(_state0(u, start, amap, idx, paper_init=True), u.ya[idx], u.ym[idx], pw,
                                       max_iter=opts.max_iter or paper.MAX_ITER, ftol=opts.tol or paper.FTOL,
                                       max_time_s=opts.max_time_s if opts.max_time_s is not None
                                       else paper.MAX_TIME_S, progress=opts.progress)
    rec.time_s += fine.result.time_s
    fine.lam_used = {k: np.full(u.N0, float(pw[k])) for k in ("a", "m", "al")}
    fine.src = "paper (fixed constants)"


# --------------------------------------------------------------------------- stages 2-5 of a stream
def _stream_starts(u, t, half, na, spikes):
    """(name, Ha, va) starts of the accelerometer: the motion-weighted ellipsoid of the quiet
    rows when it is plausible for a MEMS part, and always the nominal sphere; and the rows'
    start weights (1 / sd); ``na`` the rows' |y_a| (normalised)."""
    starts = []
    ok = u.keep & ~spikes
    rho2 = stream.motion_level(np.where(ok, na - float(np.median(na[ok])), 0.0), t, half)
    w0 = np.where(ok, 1.0 / np.sqrt(1.0 + rho2 / 0.005 ** 2), 0.0)
    try:
        Ha, _, va, _, _ = stream.robust_ellipsoid(u.ya, w0, "accelerometer")
        if stream.plausible_accel(Ha, va):
            starts.append(("ellipsoid of the quiet rows", Ha, va))
    except FitError:
        pass
    starts.append(("nominal sphere", np.eye(3), np.zeros(3)))
    return starts, w0


def _stream_refusal(u, what):
    """FitError: what failed, after the sides the stream never showed (from the gravity
    directions of every row) when it lacks any."""
    seen = stream.faces_seen(init.unit_rows(u.ya[u.keep]))
    if len(seen) < 6:
        return FitError("this hand-held stream does not show every side of the board (%s), and %s: record "
                        "again, turning the board slowly through all sides (upside down too), or record the "
                        "12-pose plan" % (stream.sides_text(seen), what))
    return FitError("%s: record again, turning the board more slowly and smoothly, or record the 12-pose plan"
                    % what)


def _stream_passes(u, opts, rec, st, t, half, spikes, sig_m, prior):
    """The IRLS passes of a stream from the start st: weights at st, directions of the
    moving rows only, the exact LM.  Returns (st, result, lam, rho2, sig_a)."""
    sig_a = 1e-3
    n_corr = stream.correlated_rows(t, half)
    out = ~u.keep
    for rpass in range(stream.PASSES):
        lam, rho2, moving, sig_a = stream.stream_weights(u.ya, u.ym, st, t, half, sig_a, sig_m, out, spikes,
                                                         opts.gyro_rad_s, n_corr)
        idx = np.nonzero(~out)[0]
        ya_fit = u.ya.copy(order="F")
        mv = (moving | spikes) & ~out
        ya_fit[mv] = stream.onto_ellipsoid(u.ya[mv], st.Ha, st.va)
        # the passes before the last stop early (their weights change anyway)
        st, res = _run_exact(u, opts, rec, _state_for(u, st, idx), idx, lam, loose=rpass < stream.PASSES - 1,
                             ya=ya_fit, prior=prior)
        if not (np.linalg.det(st.Ha) > 0 and np.linalg.det(st.G) > 0):
            raise FitError("a matrix came out reflected")
        # a start that has gone to an absurd gravity or field does not come back: stop it now
        scale_check({"units": {"accel": opts.units[0], "mag": opts.units[1]},
                     "gravity": u.sa / float(np.cbrt(np.linalg.det(st.Ha))),
                     "field": u.sm / float(np.cbrt(abs(np.linalg.det(st.Hm))))}, u.sa, u.sm)
    cal = _cal_from_state(st, u.sa, u.sm, opts.units, opts.sensor_meta)
    scale_check(cal, u.sa, u.sm)
    return st, res, lam, rho2, sig_a


def stream_fit(u, opts, rec):
    """Stages 2-5 for a hand-held stream (``dipcal.solver.stream``): the robust magnetometer
    ellipsoid of every row, accelerometer starts, the axis map, then the exact LM with
    per-row, per-term motion weights and the stream prior, iterated.  Several starts: the
    first that reaches a valid calibration is kept; none -> FitError naming the sides the
    stream never showed.  Returns (AxisMap, FineFit)."""
    t, half = stream.time_axis(opts.t_s, u.N0)
    keep = u.keep
    want = None if opts.dip_deg is None else float(model_np.d_of_dip_deg(opts.dip_deg))
    prior = exact.stream_prior(stream.PRIOR_SCALE_SD, stream.PRIOR_OFFSET_SD, want,
                               math.cos(math.radians(opts.dip_deg or 0.0)) * math.radians(stream.PRIOR_DIP_SD_DEG),
                               math.radians(stream.PRIOR_R_SD_DEG))
    na = init.row_norms(u.ya)
    spikes = keep & ((na > stream.SPIKE_FACTOR) | (na < 1.0 / stream.SPIKE_FACTOR))
    try:
        Hm0, _, vm0, s_m, info_m = stream.robust_ellipsoid(u.ym, keep.astype(float), "magnetometer")
    except FitError:
        raise _stream_refusal(u, "its magnetometer readings do not determine an ellipsoid") from None
    if not init.determined(info_m):
        raise _stream_refusal(u, "its magnetometer readings do not determine their ellipsoid (another quadric "
                                 "fits them as well)")
    starts, w0 = _stream_starts(u, t, half, na, spikes)
    P = None if not opts.sensor else np.asarray(axis_maps.axis_map(opts.sensor), float)
    quiet = keep & ~spikes
    quiet &= w0 >= np.median(w0[quiet])
    sig_m = max(s_m, 1e-4)
    errors = []
    for name, Ha, va in starts:
        det = init.detect_axes(init.unit_rows(init.affine(u.ya[quiet], Ha, va)),
                               init.unit_rows(init.affine(u.ym[quiet], Hm0, vm0)))
        if P is None:
            if not det["info"]["determined"]:
                raise FitError("the relation between the accelerometer and magnetometer axes is not determined by "
                               "this hand-held stream: give --sensor (e.g. lsm9ds1)")
            cand, _ = decide_sign(det["candidates"], opts.dip_deg, opts.dip_source, None)
            Pc = cand["P"]
        else:
            cand, _ = init.with_known_map(det, P)
            Pc = P
        r_starts = [("the data's axis relation", cand["R0"], cand["d"])]
        if want is not None:
            # a stream's quiet rows (often all flat) determine the relation poorly; the
            # known map is right, so R = I (a few degrees off) and the expected dip come
            # first, and a poorly determined relation whose dip disagrees with the expected
            # one is no start -- a well determined one is the data's word: refused
            if cand["d"] * want < 0:
                if P is not None and det["info"]["determined"]:
                    raise FitError(_conflict(opts.sensor, cand["d"], opts.dip_source, opts.dip_deg))
                r_starts = []
            r_starts.insert(0, ("R = I and the expected dip", np.eye(3), want))
        for rname, R0, d0 in r_starts:
            st = exact.State(Ha, va, Hm0, Pc, Pc @ vm0, R0, d0, np.zeros((0, 3)), np.zeros((0, 3)))
            try:
                st, res, lam, rho2, sig_a = _stream_passes(u, opts, rec, st, t, half, spikes, sig_m, prior)
            except (FitError, np.linalg.LinAlgError) as e:
                errors.append("%s, %s: %s" % (name, rname, str(e).split(": the poses")[0].split(" (")[0]))
                continue
            rec.notes.append("hand-held stream: accelerometer started from the %s, %s%s"
                             % (name, rname, "" if not errors else " (%d start(s) failed first: %s)"
                                % (len(errors), "; ".join(errors))))
            moving = rho2 > stream.RHO_MAX ** 2
            still = keep & ~moving & ~spikes
            motion = {"rows_moving": int(np.sum(keep & (moving | spikes))), "rows_spikes": int(np.sum(spikes)),
                      "rows_still": int(np.sum(still)),
                      "motion_rms_pct": 100.0 * float(np.sqrt(np.mean(np.minimum(rho2[keep & ~spikes], 1.0))))}
            src = ("hand-held stream: sensor noise, inflated by the local motion (+-%g %s)%s, and a prior"
                   % (half, "s" if half == stream.HALF_WINDOW_S else "rows",
                      "" if opts.gyro_rad_s is None else " and the gyroscope's rate"))
            irls = {"w": keep.astype(float), "passes": stream.PASSES, "scale": 1.0,
                    "threshold": float(stream.SPIKE_FACTOR), "t": None}
            amap = AxisMap(Pc, R0, d0, opts.dip_deg if opts.dip_deg is not None else _dip_of(d0))
            fine = FineFit(st, res, np.nonzero(keep)[0], lam, lam, src, {}, irls, prior=prior,
                           held_rows=np.nonzero(still)[0], motion=motion)
            if opts.method == "paper":
                _paper_refit(u, Start(Ha, va, Hm0, vm0, np.zeros(u.N0, bool)), amap, opts, rec, fine)
            u.sig_a = u.sig_m = None        # the covariance takes the residuals' own scale
            return amap, fine
    raise _stream_refusal(u, "no fit from it reached a valid calibration (%s)" % "; ".join(errors))


def _cal_from_state(st, sa, sm, units, sensor_meta):
    if not (np.linalg.det(st.Ha) > 0 and np.linalg.det(st.G) > 0 and np.all(np.isfinite(st.Ha))
            and np.all(np.isfinite(st.G))):
        raise FitError("the fit did not reach a valid calibration (a %s matrix came out reflected): the rows "
                       "do not hold still poses; hold the board still at each orientation (the 12-pose plan), or "
                       "turn it slowly and smoothly" % ("accelerometer" if not np.linalg.det(st.Ha) > 0
                                                        else "magnetometer"))
    Ha = st.Ha
    Hm = st.Hm
    Ta = sa * np.linalg.inv(Ha)
    ha = Ta @ st.va
    Tm = sm * np.linalg.inv(Hm)
    hm = Tm @ st.vm
    R = gauge.project_so3(st.R)
    cal = {"format": "dipcal-calibration", "version": 1,
           "created": datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat(),
           "units": {"accel": units[0], "mag": units[1]},
           "sensor": dict(sensor_meta or {}),
           "accel": {"T": Ta.tolist(), "h": ha.tolist()},
           "mag": {"T": Tm.tolist(), "h": hm.tolist()},
           "R": R.tolist(), "inclination_deg": _dip_of(st.d),
           "gravity": float(sa / np.cbrt(abs(np.linalg.det(Ha)))),
           "field": float(sm / np.cbrt(abs(np.linalg.det(Hm))))}
    try:
        return gauge.canonicalize(cal, st.P)
    except ValueError as e:
        raise FitError("the fit did not reach a valid calibration (%s): hold the board still at each "
                       "orientation (the 12-pose plan), or turn it slowly and smoothly" % e)


def _stream_verdict(fine, qual, cal):
    """The verdict of a hand-held stream: at best usable (its motion named), while the
    predicted heading error is within 2 deg -- or its magnetometer part is, the rest held
    by the prior, and the whole within STREAM_USABLE_MAX_DEG (then the reason says what the
    stream did not determine); else poor."""
    m = fine.motion
    qual["motion"] = dict(m, weighted=True)
    motion = ("hand-held stream: %d of %d rows moving (%.1f %% of g RMS), their accelerometer weighted by the "
              "motion (%d beyond 2 g or under g/2, taps, bumps or throws, count for the magnetometer only)"
              % (m["rows_moving"], m["rows_moving"] + m["rows_still"], m["motion_rms_pct"], m["rows_spikes"]))
    h = qual["heading_error_deg"]
    hm = qual.get("heading_error_mag_deg", float("inf"))
    if h <= 2.0:
        qual["verdict"] = "usable"
        qual["reason"] = "%s; predicted heading error %.2f deg" % (motion, h)
    elif hm <= 2.0 and h <= STREAM_USABLE_MAX_DEG:
        se = qual.get("std_errors") or {}
        off_mg = 1000.0 * max(se.get("accel_h") or [0.0]) / cal["gravity"]
        r_deg = math.sqrt(sum(x * x for x in (se.get("R_deg") or [0.0])))
        qual["verdict"] = "usable"
        qual["reason"] = ("%s; the magnetometer is calibrated (its part of the heading error %.2f deg); the "
                          "accelerometer and the alignment stay near a nominal part, which this stream does not "
                          "determine better than +-%.0f mg and +-%.1f deg: held tilted, the heading may be off by "
                          "%.1f deg RMS (record the 12-pose plan for those)" % (motion, hm, off_mg, r_deg, h))
    else:
        qual["verdict"] = "poor"
        qual["reason"] = ("%s; predicted heading error %.2f deg (its magnetometer part %.2f deg): turn the board "
                          "more slowly, through all sides, or record the 12-pose plan" % (motion, h, hm))


# --------------------------------------------------------------------------- stage 6
def _record_rejections(u, fine, opts, rec):
    """Records of the units the fine fit left out, with their reason from the final fit
    (and its sigma, by which the file lists the worst); the records in row order."""
    st = fine.st
    fine_out = np.nonzero(u.keep & (fine.irls["w"] <= 0))[0]
    if len(fine_out):
        cand_rows = np.nonzero(u.keep)[0]
        lt = fine.irls["t"]
        if lt is not None and np.all(np.isin(fine_out, lt[0])):
            pos = np.searchsorted(lt[0], fine_out)
            t, comp, raw = lt[1], lt[2], lt[3]
        else:
            pos = np.arange(len(fine_out))
            t, comp, raw = standardised(u, st, fine_out, _full(fine.lam, cand_rows, u.N0), fine.info)
        for i, j in zip(fine_out, pos):
            why = _reason(comp[j], raw[j], t[j], fine.irls["threshold"])
            if u.rows_of is not None and len(u.rows_of[i]) > 1:
                why = "pose's mean: " + why
            for r in u.rows(i):
                rec.outliers.append(_where_record(opts, r, why))
                rec.sigma[r] = float(t[j])
    rec.outliers.sort(key=lambda o: o["row"])


def _assess(u, fine, cal, opts, rec):
    """quality.assess of the fit, and the reasons of the verdict that only the pipeline
    knows: the dip's scatter beyond the noise, motion (or a stream's verdict), convergence."""
    st, idx, result = fine.st, fine.idx, fine.result
    noise = None if u.sig_a is None or u.sig_m is None else (u.sig_a, u.sig_m)
    try:
        qual = quality.assess(st, u.ya, u.ym, idx, fine.lam_used, u.sa, u.sm, cal, opts.dip_deg, opts.dip_source,
                              opts.expected_field, opts.units, rec.outliers, u.root.N0, opts.method, ml=opts.ml,
                              noise=noise, counts=None if u.rows_of is None else u.counts(), prior=fine.prior,
                              held_rows=fine.held_rows)
    except ValueError as e:
        raise FitError("the fit did not reach a valid calibration (%s): hold the board still at each "
                       "orientation (the 12-pose plan), or turn it slowly and smoothly" % e)
    if u.rows_of is not None:
        qual["poses_used"], qual["poses_rejected"] = int(len(idx)), int(u.N0 - len(idx))
    if not np.isfinite(qual["heading_error_deg"]):
        raise FitError("these poses do not determine all 22 calibration parameters (information matrix "
                       "singular, condition %.2g): record the 12-pose plan, or all six faces with four "
                       "headings each (the 24-pose plan)" % qual["condition"])
    extra = fine.info.get("dip_var_extra", 0.0) if opts.ml else 0.0
    excess_deg = math.degrees(math.sqrt(extra)) / max(math.sqrt(1.0 - st.d ** 2), 1e-3)
    if qual["verdict"] != "good" and noise is not None and excess_deg > 0.5 \
            and not qual["reason"].startswith("residuals"):
        qual["reason"] = ("residuals of the dip %.1f deg RMS beyond the noise of the readings: some poses "
                          "disagree with the others (magnet or steel nearby, or the board moved); record them "
                          "again%s; " % (excess_deg, "" if len(idx) >= 20 else
                                         ", or record the 24-pose plan, whose redundancy finds bad poses")
                          + qual["reason"])
    # motion: a still accelerometer reads |g| within well under 1 %; a robust scatter of
    # the gravity magnitude above MOTION_SCATTER means the rows were not still
    ea = init.magnitude_residuals(u.ya if len(idx) == len(u.ya) else u.ya[idx], st.Ha, st.va)
    scatter = 1.4826 * float(np.median(np.abs(ea - np.median(ea))))
    qual["gravity_scatter_pct"] = 100.0 * scatter
    if fine.motion is not None:
        _stream_verdict(fine, qual, cal)
    elif scatter > MOTION_SCATTER:
        # the motion is scored: it lowers the verdict to usable while the predicted heading
        # error, from the actual scatter, is within 2 deg -- of a converged fit (away from
        # the optimum the scatter may be the fit's, and the prediction says nothing)
        motion = ("the gravity magnitude scatters by %.1f %% between rows (still readings scatter by well under "
                  "1 %%): the board was moving" % (100.0 * scatter))
        if qual["heading_error_deg"] <= 2.0 and qual["verdict"] != "poor" and int(result.status) > 0:
            qual["verdict"] = "usable"
            qual["reason"] = motion + " (predicted heading error %.2f deg); " % qual["heading_error_deg"] \
                + qual["reason"]
        else:
            qual["verdict"] = "poor"
            qual["reason"] = (motion + "; hold it still at each orientation, or turn it slowly and smoothly; "
                              + qual["reason"])
    hint = motion_hint(u, qual["reason"])
    if qual["verdict"] == "poor" and hint:
        # poses that moved are the likely cause: said first (``dipcal fit`` quotes that part)
        qual["reason"] = hint[2:] + "; " + qual["reason"]
    if int(result.status) <= 0:
        # stopped by a limit (iterations, time, the caller): the numbers are not the optimum
        qual["converged"] = False
        if qual["verdict"] == "good":
            qual["verdict"] = "usable"
        qual["reason"] = "not converged (%s); " % result.message + qual["reason"]
    return qual


def _robust_record(u, fine, opts):
    """The IRLS summary of the solver record (None without robust fitting)."""
    if not opts.robust:
        return None
    wk = fine.irls["w"][u.keep]
    return {"loss": "cauchy", "c": CAUCHY_C, "scale": float(fine.irls["scale"]),
            "gross_threshold": float(fine.irls["threshold"]), "passes": int(fine.irls["passes"]),
            "groups": u.group_source, "noise": u.noise_src or fine.src,
            "rows_weighted": int(np.sum(wk > 0)), "rows_rejected": int(np.sum(wk <= 0)),
            "rows_below_half_weight": int(np.sum((wk > 0) & (wk < 0.5))),
            "weight_min": float(np.min(wk[wk > 0])) if np.any(wk > 0) else 0.0,
            "weight_median": float(np.median(wk[wk > 0])) if np.any(wk > 0) else 0.0}


def _result(u, amap, fine, cal, qual, opts, rec):
    """The FitResult: the solver's result with the calibration, quality, records, weights."""
    idx, w = fine.idx, fine.irls["w"]
    res = FitResult(fine.result)
    res.method = opts.method
    res.calibration = cal
    res.quality = qual
    res.outliers = rec.outliers
    res.notes = rec.notes + qual.pop("notes", [])
    lam_out = {k: float(np.median(fine.lam_used[k][idx])) for k in ("a", "m", "al")}
    res.weights = {"lambda": lam_out, "source": fine.src, **fine.info}
    if u.rows_of is not None:
        w_rows = np.zeros(u.root.N0)
        for j in range(u.N0):
            w_rows[u.rows_of[j]] = w[j]
        res.weights_irls = w_rows
        res.pose_weights = w
    else:
        res.weights_irls = w
    res.robust = _robust_record(u, fine, opts)
    res.groups = u.groups
    res.axis_map = amap.P.tolist()
    res.scale = (u.sa, u.sm)
    res.time_s = rec.time_s
    res.rows_used = idx
    res.idx = idx
    res.std_errors = qual.get("std_errors")
    return res


def _solver_record(u, amap, fine, res, opts, rec):
    """The calibration file's ``solver`` entry: method, status, weights, IRLS summary, the
    rows left out (listed and counted), notes, the convergence curve."""
    idx = fine.idx
    outl, summary = outlier_records(res.outliers, rec.sigma)
    rows_used = int(len(idx)) if u.rows_of is None else int(sum(len(u.rows_of[j]) for j in idx))
    hist, every = history_points(res.cost_history)
    return {"method": opts.method, "iterations": int(res.nit), "cost": float(res.cost),
            "time_s": float(res.time_s), "status": int(res.status), "message": res.message,
            "weights": res.weights, "robust": res.robust, "outliers": outl, "outlier_summary": summary,
            "axis_map": amap.P.tolist(), "notes": res.notes, "rows_used": rows_used, "rows": int(u.root.N0),
            "units": "pose means" if u.rows_of is not None else "rows", "units_used": int(len(idx)),
            "cost_history": hist, "cost_history_every": every}


def calibration(u, amap, fine, opts, rec):
    """Stage 6: the calibration dict (canonical gauge; the dip's sign, scale and field-unit
    checks), the rejected rows' records, quality and verdict, the FitResult with the
    solver record in the file."""
    st = fine.st
    cal = _cal_from_state(st, u.sa, u.sm, opts.units, opts.sensor_meta)
    scale_check(cal, u.sa, u.sm)
    if opts.sensor and opts.dip_deg is not None and abs(opts.dip_deg) >= 5.0 \
            and st.d * model_np.d_of_dip_deg(opts.dip_deg) < 0:
        raise FitError(_conflict(opts.sensor, st.d, opts.dip_source, opts.dip_deg))
    field_units_check(cal["field"], opts.units[1])
    _record_rejections(u, fine, opts, rec)
    qual = _assess(u, fine, cal, opts, rec)
    res = _result(u, amap, fine, cal, qual, opts, rec)
    cal["quality"] = {k: v for k, v in qual.items() if k != "std_errors"}
    cal["quality"]["std_errors"] = qual.get("std_errors")
    cal["solver"] = _solver_record(u, amap, fine, res, opts, rec)
    return res


# --------------------------------------------------------------------------- the pipeline
def fit(Ya: "ArrayLike", Ym: "ArrayLike", method: str = "exact", dip_deg: Optional[float] = None,
        dip_source: Optional[str] = None, sensor: Optional[str] = None, units: Tuple[str, str] = ("counts", "counts"),
        sd_a: Optional["ArrayLike"] = None, sd_m: Optional["ArrayLike"] = None, n: Optional["ArrayLike"] = None,
        groups: Optional["ArrayLike"] = None, where: Optional[Callable[[int], dict]] = None, robust: bool = True,
        ranges: Tuple[Optional[float], Optional[float]] = (None, None), expected_field: Optional[float] = None,
        sensor_meta: Optional[dict] = None, progress: Optional[Callable[[int, float], Any]] = None,
        noise: Optional[Tuple["ArrayLike", "ArrayLike"]] = None, weights: Optional[Dict[str, float]] = None,
        max_iter: Optional[int] = None, tol: Optional[float] = None, max_time_s: Optional[float] = None,
        verbose: bool = False, t_s: Optional["ArrayLike"] = None,
        gyro_rad_s: Optional["ArrayLike"] = None) -> FitResult:
    """Fit a calibration.  ``Ya``, ``Ym`` (N,3) raw readings in ``units``.

    dip_deg: expected dip (WMM sign) for the sign decision, the paper's initialisation and
    the sanity gate; dip_source names where it came from.  sensor: name for
    ``dipcal_model.axes.axis_map`` (the axis map used; the data only check it).  sd_a, sd_m,
    n: per-row sd and sample count (row = mean of n samples) for the ML weights; or
    noise=(sigma_a, sigma_m) per row in input units.  groups: (N,) int pose-group ids
    (>= 0; -1 = row in no known pose); None or all -1: still segments are found in the data.
    where: callable where(i) -> {"file", "line", "pose"} naming row i in outlier records
    (default: file None, line i + 1, pose = groups[i]).  weights: dict of explicit lambdas (keys
    a, m, al; for the paper method also an, mn, R) in normalised units instead of the ML
    ones.  ranges: full scale (accel, mag) in input units for the saturation check.
    t_s: (N,) sample times in seconds (a stream's motion window), or None.  gyro_rad_s:
    (N, 3) angular rates (raw, rad/s), or None: a stream's rows turning fast carry a
    centripetal acceleration, weighted in.
    progress: callable(iteration, cost), called during the optimisation.  max_iter: the
    method's iteration limit (exact: each LM solve; paper: the gradient descent, default
    ``paper.MAX_ITER``); max_time_s: the paper method's wall-clock limit (default
    ``paper.MAX_TIME_S``).  A fit stopped by a limit (status <= 0) is rated at best
    "usable", its reason starting "not converged (message)".

    Returns a FitResult (``calibration``, ``quality``, ``outliers``, ``notes``, ``status``,
    ``message``, ``cost_history``, ``nit``, ``time_s``, ``method``, ``weights``,
    ``weights_irls``, ``robust``, ``groups``, ``axis_map``, ``std_errors``).  Raises
    FitError (a DipcalError) for data that cannot be calibrated."""
    if method not in ("exact", "paper"):
        raise FitError("unknown method %r: use exact or paper" % method)
    Ya = np.asarray(Ya, float)
    Ym = np.asarray(Ym, float)
    if Ya.ndim != 2 or Ya.shape[1] != 3 or Ym.shape != Ya.shape:
        raise FitError("accelerometer and magnetometer data must be N x 3 each with the same N")
    g = None
    if groups is not None:
        g = np.asarray(groups).astype(int).reshape(-1)
        if g.shape != (len(Ya),):
            raise FitError("groups must have one id per row (%d), not %d" % (len(Ya), g.size))
    opts = FitOptions(method=method, dip_deg=dip_deg, dip_source=dip_source, sensor=sensor, units=units,
                      sd_a=sd_a, sd_m=sd_m, n=n, groups=g, where=where, robust=robust, ranges=ranges,
                      expected_field=expected_field, sensor_meta=sensor_meta, progress=progress, noise=noise,
                      weights=weights, max_iter=max_iter, tol=tol, max_time_s=max_time_s, t_s=t_s,
                      gyro_rad_s=None if gyro_rad_s is None else np.asarray(gyro_rad_s, float))
    rec = Record()
    t0 = time.perf_counter()
    rows = Rows(Ya, Ym)
    try:
        prepare(rows, opts, rec)
        if rows.stream:
            u = rows
            amap, fine = stream_fit(u, opts, rec)
        else:
            u = to_pose_means(rows, rec)
            start, U, W = initial_fit(u, opts, rec)
            amap = axes(U, W, opts, rec)
            del U, W                  # (N, 3) each: not needed after the axis map
            fine = robust_fine_fit(u, start, amap, weights_stage(u, start, amap, opts, rec), opts, rec)
        res = calibration(u, amap, fine, opts, rec)
    except FitError as e:
        hint = motion_hint(rows, str(e))
        if not hint:
            raise
        raise FitError(str(e) + hint) from None
    res.wall_s = time.perf_counter() - t0
    return res


def _reason_kind(reason):
    """A record's reason without its numbers: 'gravity magnitude off by # % (moving?)'."""
    head = reason.split(" (")[0] if " (" in reason else reason
    out, num = [], False
    for ch in head:
        if ch.isdigit() or (num and ch in ".e+-"):
            if not num:
                out.append("#")
            num = True
        else:
            num = False
            out.append(ch)
    return "".join(out).replace("+#", "#").replace("-#", "#")


def outlier_records(outliers, sigma=None, listed=OUTLIERS_LISTED):
    """The calibration file's record of the rows left out: at most ``listed`` of them (the
    worst by ``sigma`` (row -> how far out), those without a score first: dropped before
    the fit), in row order, and a summary -- the count, the count per reason (numbers left
    out), how many are listed.  Never one entry per row of a long log."""
    keys = ("file", "line", "pose", "reason", "row")
    sigma = sigma or {}
    order = sorted(range(len(outliers)), key=lambda i: -sigma.get(outliers[i]["row"], float("inf")))
    pick = sorted(order[:listed], key=lambda i: outliers[i]["row"])
    by_reason = {}
    for o in outliers:
        k = _reason_kind(o["reason"])
        by_reason[k] = by_reason.get(k, 0) + 1
    summary = {"count": len(outliers), "listed": len(pick), "by_reason": by_reason}
    return [{k: outliers[i][k] for k in keys} for i in pick], summary


def history_points(history, max_points=HISTORY_POINTS):
    """The convergence curve for the calibration file: at most ``max_points`` values of the
    solver's cost, evenly subsampled: iterations 0, every, 2 every, ... and always the last
    one (iteration ``len(history) - 1`` = ``solver.iterations``, which may be closer to its
    predecessor than ``every``).  Returns (list of floats, every)."""
    h = [float(x) for x in history]
    n = len(h)
    if n <= max_points:
        return h, 1
    every = -(-(n - 1) // (max_points - 1))          # ceil
    idx = list(range(0, n - 1, every)) + [n - 1]
    return [h[i] for i in idx], every
