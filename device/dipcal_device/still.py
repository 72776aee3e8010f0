"""Still detector: sliding-window variance of accel and mag, plus the gyro rate.

The last ``window_n`` samples (still time / sample period, default 1 s) sit in one
preallocated ring buffer (array 'f', window_n x channels).  Running sums of
(x - ref) and (x - ref)^2 per channel, and of (x - ref) over each half of the window,
give the variance, the mean and the drift test in O(channels) per sample, whatever
the window length.  Shadow sums about a fresh reference accumulate every epoch of
``window_n`` samples and replace them when it ends; an epoch restarts at a sample far
from its reference (the board moved), and the window is called still only on sums
swapped in since, so single-precision floats (RP2040, nRF52840, ESP32) keep their
accuracy: still data sit within a few noise sd of ``ref``.

The window is still when, for every axis c,

    var_c  <=  (k * sigma_c)^2          k = k_var * tolerance  (k_var = 2)

with sigma_c the sensor's per-axis RMS noise at the configured range and rate
(noise and quantisation LSB/sqrt(12) in quadrature, see sensors.py).  For noise alone
the window variance of N = 50 samples scatters by sqrt(2/(N-1)) = 20 % around
sigma^2, so 4 sigma^2 is never reached at rest, while a hand turning the board by 2
degrees during the window (0.035 g of accel change, sd 0.010 g) or a tap already is.
With a gyro also:

    var(gyro_c) <= (k * sigma_g)^2   and   |mean(gyro) - bias| <= k_rate * tolerance * sigma_g * sqrt(3)

(k_rate = 4); the second catches a slow steady turn, whose variance is small.  The
gyro bias (LSM9DS1 zero-rate level: tens of dps) is the mean of the last still
window, set by the logger after each pose; before the first one only the gyro
variance is used.  A slow turn also moves the accel or mag mean across the window
(about any axis not parallel to both gravity and field), so the means of the window's
two halves must agree (``DRIFT``, K_DRIFT standard errors per axis): that catches it
before the first pose too.  When the gyro rate alone fails while accel and mag show
neither variance nor drift, the board is still and the bias has moved (warm-up,
temperature): the bias is re-learned from that window (``bias_relearned`` counts it)
instead of refusing every pose from then on.  Without a gyro the accel and mag windows decide alone (the mag
sees turns about the vertical that the accel cannot).  ``use_mag=False`` drops the
mag test (then a magnetic disturbance is not detected).

Example::

    det = StillDetector(50, {"accel": 0.003, "mag": 0.003, "gyro": 0.2}, has_gyro=True)
    if det.push(sample) == 0: det.stats(mean, sd)     # sample: array('f', 9)
"""

from dipcal_model.buf import zeros
import math

# Bits of the value returned by push() / reason(): why the window is not still.
FILLING = 1
ACCEL = 2
MAG = 4
GYRO_VAR = 8
GYRO_RATE = 16
DRIFT = 32

K_VAR = 2.0
K_RATE = 4.0
# Drift: the means of the window's two halves may differ by K_DRIFT standard errors of that
# difference (sigma * 2 / sqrt(n)) per accel/mag axis.  A slow steady turn has little
# variance but moves the mean; white noise exceeds 4 sd on one of 6 axes once in ~2000 windows.
K_DRIFT = 4.0


def reason_text(code):
    """Human text for a push() code."""
    if code == 0:
        return "still"
    parts = []
    if code & FILLING:
        parts.append("collecting")
    if code & ACCEL:
        parts.append("accel moving")
    if code & MAG:
        parts.append("mag changing")
    if code & GYRO_VAR:
        parts.append("gyro varying")
    if code & GYRO_RATE:
        parts.append("turning")
    if code & DRIFT:
        parts.append("drifting (slow turn?)")
    return ", ".join(parts)


class StillDetector:
    def __init__(self, window_n, noise, has_gyro=True, tolerance=1.0, use_mag=True,
                 k_var=K_VAR, k_rate=K_RATE):
        if window_n < 3:
            raise ValueError("window must hold at least 3 samples, got %d" % window_n)
        if tolerance <= 0:
            raise ValueError("tolerance must be > 0, got %r" % tolerance)
        self.n = window_n
        self.k = 9 if has_gyro else 6
        self.has_gyro = has_gyro
        self.use_mag = use_mag
        k = k_var * tolerance
        self.var_max = zeros(self.k)
        for c in range(self.k):
            s = noise[("accel", "mag", "gyro")[c // 3]]
            if s <= 0:
                raise ValueError("noise for %s must be > 0" % ("accel", "mag", "gyro")[c // 3])
            self.var_max[c] = (k * s) * (k * s)
        self.sd_max = [math.sqrt(self.var_max[0]), math.sqrt(self.var_max[3]),
                       math.sqrt(self.var_max[6]) if has_gyro else 0.0]
        self.rate_max = k_rate * tolerance * noise["gyro"] * math.sqrt(3.0) if has_gyro else 0.0
        # |mean(first half) - mean(second half)| limit per accel/mag axis.
        self.drift_max = zeros(6)
        for c in range(6):
            self.drift_max[c] = K_DRIFT * tolerance * math.sqrt(self.var_max[c]) / k * 2.0 / math.sqrt(window_n)
        self.bias_relearned = 0
        self._vm16 = zeros(self.k)  # (4 * k_var sd)^2: a sample this far off restarts the shadow
        for c in range(self.k):
            self._vm16[c] = 16.0 * self.var_max[c] if (use_mag or not 3 <= c < 6) else 1e30
        self._ring = zeros(window_n * self.k)
        # Running sums about ``_ref`` (per channel): s1 = sum(x - ref), s2 = sum((x - ref)^2),
        # ha / hb = sum(x - ref) over the window's oldest / newest half (accel and mag).
        # A shadow copy (t*) accumulates each epoch of n pushes about a fresh reference and
        # replaces them when the epoch ends: exact again in O(channels) per sample, no loop
        # over the window, so single-precision boards keep their accuracy.
        self._s1 = zeros(self.k)
        self._s2 = zeros(self.k)
        self._ref = zeros(self.k)
        self._ha = zeros(6)
        self._hb = zeros(6)
        self._t1 = zeros(self.k)
        self._t2 = zeros(self.k)
        self._tref = zeros(self.k)
        self._ta = zeros(6)
        self._tb = zeros(6)
        self.bias = zeros(3)
        self.bias_known = False
        self.reset()

    def reset(self):
        """Forget the window (after a pose, a repeat request, or a gap in sampling)."""
        self.count = 0
        self._head = 0
        self._since = 0
        self._clean = True  # the sums hold no sample far from their reference
        for c in range(self.k):
            self._s1[c] = 0.0
            self._s2[c] = 0.0
        for c in range(6):
            self._ha[c] = 0.0
            self._hb[c] = 0.0

    def set_bias(self, gx, gy, gz):
        self.bias[0] = gx
        self.bias[1] = gy
        self.bias[2] = gz
        self.bias_known = True

    def _shadow_restart(self, sample):
        """Start the shadow sums (the next epoch's) again, about ``sample``."""
        tref = self._tref
        t1 = self._t1
        t2 = self._t2
        for c in range(self.k):
            tref[c] = sample[c]
            t1[c] = 0.0
            t2[c] = 0.0
        ta = self._ta
        tb = self._tb
        for c in range(6):
            ta[c] = 0.0
            tb[c] = 0.0

    def push(self, sample):
        """Add one sample (sequence of 6 or 9 floats); return 0 if the window is still,
        else a bit set of FILLING, ACCEL, MAG, GYRO_VAR, GYRO_RATE, DRIFT."""
        k = self.k
        n = self.n
        h = n // 2
        ring = self._ring
        s1 = self._s1
        s2 = self._s2
        ref = self._ref
        ha = self._ha
        hb = self._hb
        t1 = self._t1
        t2 = self._t2
        tref = self._tref
        cnt = self.count
        since = self._since
        head = self._head
        base = head * k
        full = cnt == n
        if cnt == 0:
            for c in range(k):
                ref[c] = sample[c]
        if since == 0:  # a new epoch: the shadow sums start about this sample
            self._shadow_restart(sample)
        # Ring slots of the samples that leave the halves (W[0] leaves the window and the
        # oldest half, W[h] joins the oldest half, W[cnt-h] leaves the newest half).
        i_h = ((head + h) % n) * k
        vm16 = self._vm16
        fresh = True
        i_out = ((head - h) % n) * k
        for c in range(k):
            x = sample[c]
            r = ref[c]
            if c < 6:
                if full:
                    ha[c] += ring[i_h + c] - ring[base + c]
                elif cnt < h:
                    ha[c] += x - r
                if cnt >= h:
                    hb[c] -= ring[i_out + c] - r
                hb[c] += x - r
            if full:
                d = ring[base + c] - r
                s1[c] -= d
                s2[c] -= d * d
            ring[base + c] = x
            d = x - r
            s1[c] += d
            s2[c] += d * d
            d = x - tref[c]
            t1[c] += d
            t2[c] += d * d
            if d * d > vm16[c]:
                fresh = False
            if c < 6:
                if since < h:
                    self._ta[c] += d
                if since >= n - h:
                    self._tb[c] += d
        head += 1
        if head == n:
            head = 0
        self._head = head
        if not full:
            self.count = cnt + 1
        since += 1
        if not fresh:
            # The board moved away from the epoch's reference: start the shadow sums again
            # about this sample, so that the epoch which completes (and is swapped in the
            # moment the window holds only samples after the move) has exact small sums.
            self._shadow_restart(sample)
            since = 1
            self._clean = False
        if since >= n:
            since = 0
            if self.count == n:  # the epoch is exactly the window: swap the sums in
                self._s1, self._t1 = t1, s1
                self._s2, self._t2 = t2, s2
                self._ref, self._tref = tref, ref
                self._ha, self._ta = self._ta, ha
                self._hb, self._tb = self._tb, hb
                self._clean = True
        self._since = since
        return self.reason()

    def variance(self, c):
        n = self.count
        if n < 2:
            return 0.0
        v = (self._s2[c] - self._s1[c] * self._s1[c] / n) / (n - 1)
        return v if v > 0.0 else 0.0

    def reason(self):
        if self.count < self.n:
            return FILLING
        code = 0
        vm = self.var_max
        for c in range(3):
            if self.variance(c) > vm[c]:
                code |= ACCEL
                break
        if self.use_mag:
            for c in range(3, 6):
                if self.variance(c) > vm[c]:
                    code |= MAG
                    break
        if self.has_gyro:
            for c in range(6, 9):
                if self.variance(c) > vm[c]:
                    code |= GYRO_VAR
                    break
        if code == 0 and self._drifting():
            code |= DRIFT
        if code == 0 and not self._clean:
            # Still by sums that still carry a sample from before the last move (their
            # rounding is that of the move): wait until the shadow sums are swapped in.
            return FILLING
        if self.has_gyro and self.bias_known:
            n = self.n
            r2 = 0.0
            for c in range(3):
                d = self._ref[6 + c] + self._s1[6 + c] / n - self.bias[c]
                r2 += d * d
            if r2 > self.rate_max * self.rate_max:
                if code == 0:
                    # Still by every other test: the gyro's zero-rate level moved.
                    self.set_bias(self._ref[6] + self._s1[6] / n, self._ref[7] + self._s1[7] / n,
                                  self._ref[8] + self._s1[8] / n)
                    self.bias_relearned += 1
                else:
                    code |= GYRO_RATE
        return code

    def _drifting(self):
        """True if an accel or mag axis mean differs between the window's two halves."""
        h = self.n // 2
        dm = self.drift_max
        for c in range(6 if self.use_mag else 3):
            if abs(self._ha[c] - self._hb[c]) / h > dm[c]:
                return True
        return False

    def worst_sd(self):
        """(accel, mag, gyro) largest per-axis window sd, for feedback when never still."""
        out = [0.0, 0.0, 0.0]
        for c in range(self.k):
            s = math.sqrt(self.variance(c))
            if s > out[c // 3]:
                out[c // 3] = s
        return out

    def stats(self, mean, sd):
        """Mean and sd (n-1) of the window into ``mean`` / ``sd`` (length k), from the
        running sums (O(channels), whatever the window length)."""
        n = self.count
        for c in range(self.k):
            mean[c] = self._ref[c] + self._s1[c] / n
            sd[c] = math.sqrt(self.variance(c))
        return n

    def sample(self, j, out):
        """Copy the j-th oldest sample of the window into ``out``."""
        k = self.k
        i = ((self._head - self.count + j) % self.n) * k
        for c in range(k):
            out[c] = self._ring[i + c]
