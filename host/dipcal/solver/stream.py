"""The stream path: a hand-held log with no still poses to average (MotionCal ``Raw:``
captures, Arduino sketches' 6- or 9-column CSV, a board turned in the hand).

Where the pose path (``core``) averages still segments, a hand-held stream has few of
them: the board is turned continuously, gravity is seen from most sides only *while it
moves*, and every accelerometer row carries the hand's acceleration.  Every row is a unit
of its own in the exact LM, and each of its three terms has its own weight:

* the magnetometer needs no stillness: the sensor-noise weight, times a Cauchy weight on
  the field-magnitude residual (a magnet passing by);
* the accelerometer and dip terms of row k: the variance ``sigma^2 + KAPPA * rho_k^2``,
  ``rho_k^2`` the local motion level -- the mean squared gravity-magnitude residual of the
  rows within +-``HALF_WINDOW_S`` (plus the centripetal ``(w^2 LEVER_M / g)^2`` when the log
  has a gyroscope);
* a moving row (``rho > RHO_MAX``) gives only its *direction*: its reading is moved onto
  the current ellipsoid along its calibrated direction (``onto_ellipsoid``).  Its
  magnitude is biased (|g + a| > g on average, so a fit that weighs it shrinks the
  ellipsoid: on the BROAD streams to a third of g), its direction much less;
* taps and bumps (|y_a| beyond ``SPIKE_FACTOR`` of the median) count for the magnetometer
  only: their accelerometer term is weighted as moving (rho^2 >= 1) and gives only its
  direction.

What a hand-held stream does not determine -- typically the accelerometer's offsets and
scales and the alignment R, when the board was still only lying flat -- is held by a weak
prior (``PRIOR_*``, ``exact.stream_prior``) near a nominal part, and the covariance (so
the predicted heading error and the verdict) includes it.  On real streams this matters:
without it the joint fit moves exactly those parameters to fit the hand's acceleration.
The weights follow the fit (``PASSES``).  Starts: the accelerometer ellipsoid of the
quiet rows when plausible for a MEMS part, else the nominal sphere; the magnetometer
ellipsoid of every row (robust); R = I with the expected dip first (the known axis map
is right, a poor relation of the still rows is a wrong start), then the data's relation.
Refusals name what the stream lacks: the sides gravity was never seen on (``sides_text``).
"""

import math

import numpy as np

from dipcal import readings
from dipcal.solver import init

HALF_WINDOW_S = 0.5       # the local motion level: rows within +-0.5 s
HALF_WINDOW_ROWS = 10     # ... or +-10 rows when the log has no time column
RHO_MAX = 0.03            # local gravity-magnitude scatter above 3 % of g: the row moves
# a moving row's direction error against the magnitude's scatter: the magnitude sees only
# the acceleration along gravity, and a turning hand adds a centripetal part w^2 r that
# points the same way in the board's axes for a while (a bias, not noise)
KAPPA = 20.0
LEVER_M = 0.1             # ... with a gyroscope: the sensor about 10 cm from the centre of rotation
MOTION_CORR_S = 0.05      # the hand's acceleration: one independent error per 50 ms
PASSES = 4                # weights <-> fit iterations
INIT_BAND = 0.3           # the initial ellipsoid fits take the rows within 30 % of the median size
SPIKE_FACTOR = 2.0        # |y_a| beyond 2x (or below 1/2) the median: a tap, a bump
MAG_CAUCHY = 4.0          # Cauchy scale on the field-magnitude residual, in robust sd
DIP_FLOOR = 0.01          # the dip term's sd floor (rad) ...
DIP_CEIL = math.radians(5.0)   # ... and its ceiling: a start far off must not switch the dip term off
PLAUSIBLE_SCALE = (0.8, 1.25)
PLAUSIBLE_OFFSET = 0.2    # in g
MIN_STREAM_ROWS = 100
MIN_POSE_S = 0.5          # a still segment is a pose when it lasts 0.5 s ...
MIN_POSE_ROWS = 10        # ... or 10 rows, without a time column
# The prior (``exact.stream_prior``): what a hand-held stream leaves open stays near a
# nominal part.  Accelerometer scale and cross-axis terms within 2 %, offsets within 50 mg
# (the LSM9DS1 datasheet: +-90 mg zero-g offset, typical); R = I within 2 deg (both
# sensors in one package); the dip within 1 deg of the expected one (WMM: about 0.3 deg,
# a room's field differs more).  The magnetometer has none: every row determines it.
PRIOR_SCALE_SD = 0.02
PRIOR_OFFSET_SD = 0.05
PRIOR_R_SD_DEG = 2.0
PRIOR_DIP_SD_DEG = 1.0
MIN_FACE_ROWS = 5         # a face counts as seen with gravity within 45 deg of it in >= 5 rows (and 0.5 %)
FACES = (("+x", 0, 1.0), ("-x", 0, -1.0), ("+y", 1, 1.0), ("-y", 1, -1.0),
         ("+z", 2, 1.0), ("-z", 2, -1.0))
FACE_WORDS = {"+z": "flat, chip up", "-z": "upside down", "+x": "on its -x edge (x up)",
              "-x": "on its +x edge (x down)", "+y": "on its -y edge (y up)", "-y": "on its +y edge (y down)"}


def local_mean(x, t, half):
    """Mean of x over the rows whose t lies within +-half of each row's (t sorted)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    lo = np.searchsorted(t, t - half, "left")
    hi = np.searchsorted(t, t + half, "right")
    return (c[hi] - c[lo]) / np.maximum(hi - lo, 1)


def time_axis(t_s, n):
    """(t, half window): the log's time when it is usable (finite, non-decreasing), else
    the row index with HALF_WINDOW_ROWS."""
    if t_s is not None:
        t = np.asarray(t_s, float)
        if len(t) == n and np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0) and t[-1] > t[0]:
            return t, HALF_WINDOW_S
    return np.arange(n, dtype=float), float(HALF_WINDOW_ROWS)


def robust_ellipsoid(Y, w0, what, iters=4, c=3.0):
    """Ellipsoid fit with Cauchy-reweighted algebraic rows (weights 1 / sd), starting from
    the row weights w0 and the rows within INIT_BAND of the median size.  Returns
    (H, h, v, robust sd of the magnitude residuals, the fit's info)."""
    n0 = init.row_norms(Y)
    med = float(np.median(n0))
    w0 = w0 * (np.abs(n0 / med - 1.0) < INIT_BAND)
    w = w0.copy()
    core = w0 >= np.median(w0[w0 > 0])
    for _ in range(iters):
        H, h, v, info = init.ellipsoid_fit(Y, what, w=w)
        r = init.magnitude_residuals(Y, H, v)
        s = max(1.4826 * float(np.median(np.abs(r[core]))), 1e-6)
        w = w0 / np.sqrt(1.0 + (r / (c * s)) ** 2)
    return H, h, v, s, info


def plausible_accel(H, v):
    """A MEMS accelerometer's ellipsoid (normalised units): scale within PLAUSIBLE_SCALE,
    offset within PLAUSIBLE_OFFSET g."""
    ev = np.linalg.eigvalsh(0.5 * (H + H.T))
    lo, hi = PLAUSIBLE_SCALE
    h = np.linalg.solve(H, v)
    return bool(np.all(ev > lo) and np.all(ev < hi) and np.max(np.abs(h)) < PLAUSIBLE_OFFSET)


def motion_level(ra, t, half):
    """rho^2 per row: the local mean of the squared gravity-magnitude residual."""
    return local_mean(ra * ra, t, half)


def faces_seen(U, cos_lim=math.cos(math.radians(45.0))):
    """The faces (+x ... -z) along which gravity pointed within 45 deg, in at least
    MIN_FACE_ROWS rows and 0.5 % of the unit gravity directions U (accelerometer axes)."""
    need = max(MIN_FACE_ROWS, int(0.005 * len(U)))
    return [name for name, j, s in FACES if int(np.sum(s * U[:, j] > cos_lim)) >= need]


def sides_text(seen):
    """'gravity was seen along +z, +x, ...; never along -z (upside down), ...'."""
    miss = [f for f, _, _ in FACES if f not in seen]
    return "gravity was seen along %s; never along %s" % (
        ", ".join(seen) or "no face", ", ".join("%s (%s)" % (f, FACE_WORDS[f]) for f in miss))


def stream_weights(ya, ym, st, t, half, sig_a, sig_m, out, spikes, gyro_rad_s=None, n_corr=1.0):
    """Per-row weights (lambda_a, lambda_m, lambda_al), rho^2, the moving rows and the
    accelerometer's sd at the state st.  ``sig_a``: the sd so far, replaced by the robust
    spread of the still rows' magnitude residuals (at least 1e-3 g) when that differs by
    over 10 %; ``out``: rows not in the fit; ``spikes``: rows whose accelerometer is ignored
    (rho^2 >= 1); n_corr rows sample one correlation time of the motion (``correlated_rows``)."""
    ra = init.magnitude_residuals(ya, st.Ha, st.va)
    rm = init.magnitude_residuals(ym, st.Hm, st.vm)
    still = ~(spikes | out)
    spikes = spikes | out
    rho2 = motion_level(np.where(spikes, 0.0, ra), t, half)
    rho2[spikes] = np.maximum(rho2[spikes], 1.0)
    if gyro_rad_s is not None:
        # a board turned at w about a point LEVER_M away accelerates by w^2 r (in g): a
        # fast turn is motion even when the magnitude happens to stay near g
        w2 = np.einsum("ij,ij->i", gyro_rad_s, gyro_rad_s)
        rho2 = rho2 + (w2 * LEVER_M / readings.G0) ** 2
    s_m = max(1.4826 * float(np.median(np.abs(rm[~out]))), sig_m)
    wmag = 1.0 / (1.0 + (rm / (MAG_CAUCHY * s_m)) ** 2)
    moving = rho2 > RHO_MAX ** 2
    still &= ~moving
    sig_new = max(1.4826 * float(np.median(np.abs(ra[still]))), 1e-3) if still.any() else 0.05
    if abs(sig_new - sig_a) > 0.1 * sig_a:
        sig_a = sig_new
    # the dip's own scatter on the still rows (a room's field is not uniform): the robust
    # spread of f.Rm - d at st, at least the sensors' noise and DIP_FLOOR
    U = init.unit_rows(init.affine(ya, st.Ha, st.va))
    W = init.unit_rows(init.affine(ym, st.Hm, st.vm)) @ st.R.T
    dip_res = st.d - np.einsum("ij,ij->i", U, W)
    quiet = ~moving
    s_al2 = (1.4826 * float(np.median(np.abs(dip_res[quiet])))) ** 2 if quiet.any() else 0.0
    s_al2 = min(max(s_al2, sig_a ** 2 + sig_m ** 2, DIP_FLOOR ** 2), DIP_CEIL ** 2)
    # the hand's acceleration is one error over its correlation time, however many rows
    # sample it: at 285 Hz the motion term counts per MOTION_CORR_S, not per row
    k = KAPPA * rho2 * n_corr
    lam_a = 1.0 / (sig_a ** 2 + k)
    lam_m = wmag / sig_m ** 2
    lam_al = wmag / (s_al2 + k)
    for lam in (lam_a, lam_m, lam_al):
        lam[out] = 0.0
    return {"a": lam_a, "m": lam_m, "al": lam_al}, rho2, moving, sig_a


def correlated_rows(t, half):
    """Rows per MOTION_CORR_S (at least 1): the log's median sample interval against it."""
    if half != HALF_WINDOW_S or len(t) < 2:
        return 1.0
    dt = float(np.median(np.diff(t)))
    return max(1.0, MOTION_CORR_S / dt) if dt > 0 else 1.0


def onto_ellipsoid(Y, H, v):
    """The readings moved along their calibrated direction onto the ellipsoid |H y - v| = 1:
    H^-1 (u / |u| + v), u = H y - v.  A moving row's magnitude is biased (|g + a| > g on
    average, so a fit that weighs it shrinks the ellipsoid), its direction is not (the
    hand's acceleration averages out): the fit takes only the direction of a moving row."""
    U = init.unit_rows(init.affine(Y, H, v))
    return np.linalg.solve(H, (U + v).T).T
