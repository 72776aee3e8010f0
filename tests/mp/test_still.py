"""Still detector (portable: pytest and the MicroPython unix port)."""

import array
import math

from dipcal_device import still
from dipcal_model.buf import zeros
from sim_errors import Rng
from _mptest import check

NOISE = {"accel": 0.003, "mag": 0.003, "gyro": 0.2}


def _feed(det, n, base, sd, rng, ramp=None):
    s = array.array("f", [0.0] * 9)
    code = None
    for i in range(n):
        for c in range(det.k):
            v = base[c] + sd[c // 3] * rng.gauss()
            if ramp is not None:
                v += ramp[c] * i
            s[c] = v
        code = det.push(s)
    return code


BASE = (0.02, -0.01, 1.01, 0.21, -0.05, -0.43, 1.5, -2.5, 0.8)
SIM_SD = (0.002, 0.0025, 0.08)


def test_still_noise_only():
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(3)
    check(_feed(det, 49, BASE, SIM_SD, rng) == still.FILLING,
          "_feed(det, 49, BASE, SIM_SD, rng) == still.FILLING")
    ok = 0
    for i in range(300):
        if _feed(det, 1, BASE, SIM_SD, rng) == 0:
            ok += 1
    check(ok == 300, ok)
    mean = array.array("f", [0.0] * 9)
    sd = array.array("f", [0.0] * 9)
    check(det.stats(mean, sd) == 50, "det.stats(mean, sd) == 50")
    for c in range(9):
        check(abs(mean[c] - BASE[c]) < 5 * SIM_SD[c // 3] / math.sqrt(50) + 1e-6, (c, mean[c]))
        check(0.5 * SIM_SD[c // 3] < sd[c] < 1.6 * SIM_SD[c // 3], (c, sd[c]))


def test_step_and_bump_rejected():
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(4)
    _feed(det, 60, BASE, SIM_SD, rng)
    bumped = list(BASE)
    bumped[0] += 0.3
    bumped[6] += 40.0
    s = array.array("f", bumped)
    code = det.push(s)
    check(code & still.ACCEL and code & still.GYRO_VAR, code)
    # stays rejected until the bump leaves the window
    codes = [_feed(det, 1, BASE, SIM_SD, rng) for i in range(49)]
    check(all([c != 0 for c in codes]), "codes %r", codes)
    check(_feed(det, 1, BASE, SIM_SD, rng) == 0, "_feed(det, 1, BASE, SIM_SD, rng) == 0")


def test_magnetic_disturbance_only_mag():
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(5)
    ramp = [0.0] * 9
    ramp[3] = 0.002  # 0.1 gauss drift over the window
    code = _feed(det, 50, BASE, SIM_SD, rng, ramp)
    check(code == still.MAG, code)
    det2 = still.StillDetector(50, NOISE, True, use_mag=False)
    check(_feed(det2, 50, BASE, SIM_SD, Rng(5), ramp) == 0,
          "_feed(det2, 50, BASE, SIM_SD, Rng(5), ramp) == 0")


def _turn_ramp(dps, sample_s=0.02, h_gauss=0.21):
    """Per-sample change of a real slow turn about z: the horizontal field rotates."""
    ramp = [0.0] * 9
    ramp[4] = h_gauss * math.radians(dps) * sample_s   # my grows as mx rotates into it
    return ramp


def test_slow_turn_caught_by_gyro_rate_after_bias():
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(6)
    _feed(det, 50, BASE, SIM_SD, rng)
    det.set_bias(BASE[6], BASE[7], BASE[8])
    turning = list(BASE)
    turning[8] += 3.0  # a steady 3 dps turn about z: tiny variance, mean off the bias
    code = _feed(det, 50, turning, SIM_SD, rng, _turn_ramp(3.0))
    check(code & still.GYRO_RATE and code & still.DRIFT, code)
    check("turning" in still.reason_text(code), "%r", still.reason_text(code))
    check(det.bias_relearned == 0, "bias_relearned %r", det.bias_relearned)


def test_slow_turn_caught_before_the_first_pose():
    # No bias known yet: the gyro rate cannot be judged, the field's drift is.
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(9)
    turning = list(BASE)
    turning[8] += 4.0
    code = _feed(det, 60, turning, SIM_SD, rng, _turn_ramp(4.0))
    check(code == still.DRIFT, code)
    check("slow turn" in still.reason_text(code), "%r", still.reason_text(code))


def test_gyro_bias_that_moved_is_relearned():
    # Still board (accel and mag quiet, no drift) but the zero-rate level moved by 3 dps:
    # before, every later window was refused as "turning" for ever.
    det = still.StillDetector(50, NOISE, True)
    rng = Rng(10)
    _feed(det, 50, BASE, SIM_SD, rng)
    det.set_bias(BASE[6], BASE[7], BASE[8])
    warm = list(BASE)
    warm[6] += 3.0
    code = _feed(det, 50, warm, SIM_SD, rng)
    check(code == 0 and det.bias_relearned == 1, (code, det.bias_relearned))
    check(abs(det.bias[0] - warm[6]) < 0.1, "abs(det.bias[0] - warm[6]) %r", abs(det.bias[0] - warm[6]))


def test_accel_only():
    det = still.StillDetector(50, NOISE, False)
    check(det.k == 6, "k %r", det.k)
    rng = Rng(7)
    check(_feed(det, 50, BASE, SIM_SD, rng) == 0, "_feed(det, 50, BASE, SIM_SD, rng) == 0")
    tilted = list(BASE)
    ramp = [0.0] * 9
    ramp[1] = 0.001  # tilting: 0.05 g over the window
    check(_feed(det, 50, tilted, SIM_SD, rng, ramp) & still.ACCEL,
          "_feed(det, 50, tilted, SIM_SD, rng, ramp) & still.ACCEL")


def test_float32_large_offsets():
    # counts-sized values (x ~ 8000 +- 16): running sums stay exact enough in float32
    noise = {"accel": 16.0, "mag": 20.0, "gyro": 25.0}
    det = still.StillDetector(50, noise, True)
    rng = Rng(8)
    base = (8100.0, -16000.0, 4000.0, 1500.0, -3000.0, 2800.0, 150.0, -260.0, 90.0)
    ok = 0
    for i in range(500):
        if _feed(det, 1, base, (8.0, 10.0, 12.0), rng) == 0:
            ok += 1
    check(ok == 500 - 49, ok)
    v = det.variance(0)
    check(30.0 < v < 110.0, v)


def test_bad_arguments():
    for args in ((2, NOISE), (50, {"accel": 0.0, "mag": 1.0, "gyro": 1.0})):
        try:
            still.StillDetector(*args)
        except ValueError:
            continue
        check(False, "no ValueError for %r", args)


def _direct(det, n_used):
    """Mean, sd and the two half means of the window, straight from its samples."""
    k = det.k
    rows = []
    out = zeros(k)
    for j in range(det.count):
        det.sample(j, out)
        rows.append([out[c] for c in range(k)])
    n = len(rows)
    mean = [sum([r[c] for r in rows]) / n for c in range(k)]
    sd = [math.sqrt(sum([(r[c] - mean[c]) ** 2 for r in rows]) / (n - 1)) for c in range(k)]
    h = n // 2
    ha = [sum([r[c] for r in rows[:h]]) for c in range(6)]
    hb = [sum([r[c] for r in rows[n - h:]]) for c in range(6)]
    return mean, sd, ha, hb


def test_running_sums_match_the_window_at_every_length():
    # Turns, rests and resets, for odd and even windows: whenever the detector can call
    # the window still (its sums hold no sample from before the last move), the
    # O(channels) sums equal a direct pass over the window's samples.
    checked = [0]
    for n in (3, 7, 25, 50, 101):
        rng = Rng(n)
        det = still.StillDetector(n, {"accel": 0.003, "mag": 0.003, "gyro": 0.2}, True)
        x = [0.0, 0.0, 1.0, 0.2, -0.1, -0.4, 1.0, -2.0, 0.5]
        s = zeros(9)
        mean = zeros(9)
        sd = zeros(9)
        for i in range(7 * n + 13):
            moving = (i // n) % 3 == 1
            for c in range(9):
                step = 0.01 if moving else 0.0
                x[c] += step * (c + 1) / 9.0
                s[c] = x[c] + 0.002 * rng.gauss()
            det.push(s)
            if i == 4 * n + 2:
                det.reset()
            if det.count < 2 or not det._clean:
                continue
            checked[0] += 1
            det.stats(mean, sd)
            m2, sd2, ha, hb = _direct(det, det.count)
            for c in range(9):
                check(abs(mean[c] - m2[c]) <= 2e-5 and abs(sd[c] - sd2[c]) <= 2e-4,
                      (n, i, c, mean[c], m2[c], sd[c], sd2[c]))
            if det.count == n:
                for c in range(6):
                    check(abs(det._ha[c] - (ha[c] - (n // 2) * det._ref[c])) <= 1e-3 and
                          abs(det._hb[c] - (hb[c] - (n // 2) * det._ref[c])) <= 1e-3, ("half", n, i, c))
    check(checked[0] > 500, checked)
