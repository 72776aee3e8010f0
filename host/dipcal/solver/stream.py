"""The stream path: a hand-held log with no still poses to average (MotionCal ``Raw:``
captures, Arduino sketches' 6- or 9-column CSV, a board turned slowly in the hand).

Where the pose path (``core``) averages still segments, a hand-held stream has few of
them: the board is turned continuously, gravity is seen from most sides only *while it
moves*, and every accelerometer row carries some linear acceleration.  So every row is a
unit of its own, and each of its three terms gets its own weight:

* the magnetometer needs no stillness: its term keeps the sensor-noise weight, times a
  Cauchy weight on the field-magnitude residual (a magnet passing by);
* the accelerometer term and the dip term of row k have the variance
  ``sigma^2 + KAPPA * rho_k^2``, where ``rho_k^2`` is the mean squared gravity-magnitude
  residual over the rows within +-``HALF_WINDOW_S`` of it (the local motion level: hand
  motion accelerates the board along and across gravity alike, so the magnitude's
  scatter around a row says how far its direction may be off too);
* gross spikes (taps, bumps: |y_a| beyond ``SPIKE_FACTOR`` of the median) are outliers.

``rho`` comes from the current fit, so the weights and the fit are iterated
(``PASSES``).  Starts: the accelerometer ellipsoid fitted on the rows weighted by their
motion when that is plausible for a MEMS accelerometer (scale within 20 %, offset within
0.2 g), else the nominal sphere (the joint fit then takes the offsets from the dip across
headings); the magnetometer from a robust ellipsoid fit of every row; the known axis map
with R = I when the data's own relation disagrees with the expected dip.  Each start is
tried in turn when a fit ends reflected or with an absurd gravity.

Refusals name what the stream lacks: the six faces gravity was seen on (``faces_seen``).
"""

import math

import numpy as np

from dipcal.solver import init

HALF_WINDOW_S = 0.5       # the local motion level: rows within +-0.5 s
HALF_WINDOW_ROWS = 10     # ... or +-10 rows when the log has no time column
KAPPA = 2.0               # direction error against the magnitude's scatter (two more axes)
PASSES = 4                # weights <-> fit iterations
INIT_BAND = 0.3          # the initial ellipsoid fits take the rows within 30 % of the median size
SPIKE_FACTOR = 2.0        # |y_a| beyond 2x (or below 1/2) the median: a tap, a bump
MAG_CAUCHY = 4.0          # Cauchy scale on the field-magnitude residual, in robust sd
DIP_FLOOR = 0.02          # the dip term's sd floor (rad): a hand-held row is never exact
PLAUSIBLE_SCALE = (0.8, 1.25)
PLAUSIBLE_OFFSET = 0.2    # in g
MIN_STREAM_ROWS = 100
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
    (H, h, v, robust sd of the magnitude residuals)."""
    n0 = init.row_norms(Y)
    med = float(np.median(n0))
    w0 = w0 * (np.abs(n0 / med - 1.0) < INIT_BAND)
    w = w0.copy()
    core = w0 >= np.median(w0[w0 > 0])
    for _ in range(iters):
        H, h, v, _ = init.ellipsoid_fit(Y, what, w=w)
        r = init.magnitude_residuals(Y, H, v)
        s = max(1.4826 * float(np.median(np.abs(r[core]))), 1e-6)
        w = w0 / np.sqrt(1.0 + (r / (c * s)) ** 2)
    return H, h, v, s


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


def faces_seen(U, min_rows=3, cos_lim=math.cos(math.radians(45.0))):
    """The faces (+x ... -z) along which gravity pointed within 45 deg in >= min_rows rows
    of the unit gravity directions U (the accelerometer's axes)."""
    out = []
    for name, j, s in FACES:
        if int(np.sum(s * U[:, j] > cos_lim)) >= min_rows:
            out.append(name)
    return out


def missing_sides_text(seen):
    miss = [f for f, _, _ in FACES if f not in seen]
    return ", ".join("%s (%s)" % (f, FACE_WORDS[f]) for f in miss)


def stream_weights(ya, ym, st, t, half, sig_a, sig_m, spikes):
    """Per-row weights (lambda_a, lambda_m, lambda_al) and rho^2 at the state st."""
    ra = init.magnitude_residuals(ya, st.Ha, st.va)
    rm = init.magnitude_residuals(ym, st.Hm, st.vm)
    rho2 = motion_level(np.where(spikes, 0.0, ra), t, half)
    s_m = max(1.4826 * float(np.median(np.abs(rm))), sig_m)
    wmag = 1.0 / (1.0 + (rm / (MAG_CAUCHY * s_m)) ** 2)
    lam_a = 1.0 / (sig_a ** 2 + KAPPA * rho2)
    lam_m = wmag / sig_m ** 2
    lam_al = wmag / (sig_a ** 2 + sig_m ** 2 + DIP_FLOOR ** 2 + KAPPA * rho2)
    off = spikes
    for lam in (lam_a, lam_m, lam_al):
        lam[off] = 0.0
    return {"a": lam_a, "m": lam_m, "al": lam_al}, rho2, ra, rm
