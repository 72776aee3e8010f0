"""The scripted hand's moves: smooth rates up to about 200 dps, a wobble, and an orientation
that is the exact integral of the rate the chips sample (pytest and MicroPython unix port)."""

import math

import _simkit as sim
import sim_motion
from _mptest import check
from dipcal_model.linalg3 import matmul3, transpose3


def _angle_deg(A, B):
    Q = matmul3(transpose3(A), B)
    c = max(-1.0, min(1.0, (Q[0][0] + Q[1][1] + Q[2][2] - 1.0) / 2.0))
    return math.degrees(math.acos(c))


def _expm_deg(w_dps, dt_s):
    v = [math.radians(x) * dt_s for x in w_dps]
    p = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if p < 1e-15:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    return sim.rot_axis([x / p for x in v], p)


def _moves():
    R0 = sim.orientation((0, 0, 1))
    m = sim.Motion(R0).still(200)
    m.rotate_to(sim.orientation((1, 0, 0), "Z", 1))          # 90-ish deg, duration from the angle
    m.still(300)
    m.rotate_to(sim.orientation((-1, 0, 0), "Z", 3))         # a half turn
    m.still(300)
    m.rotate_to(sim.orientation((0.7, 0, 0.7), "Y", 0), 1400, hand=True)
    m.still(200)
    return m


def test_the_orientation_is_the_integral_of_the_sampled_rate():
    m = _moves()
    dt_ms = 0.25
    for t0, t1 in m.moves:
        R = m.state(t0)[0]
        t = t0
        worst = 0.0
        checks = 0
        while t < t1 - 1e-9:
            w = m.state(t + 0.5 * dt_ms)[1]          # midpoint rule on SO(3)
            R = matmul3(R, _expm_deg(w, dt_ms / 1000.0))
            t += dt_ms
            if abs((t - t0) % 100.0) < 1e-6 or t >= t1 - 1e-9:
                worst = max(worst, _angle_deg(R, m.state(min(t, t1 - 1e-6))[0]))
                checks += 1
        end = m.state(t1)[0]                          # the still pose after the move
        check(_angle_deg(R, end) < 1e-3, "move %r: integral ends %.5f deg from the pose",
              (t0, t1), _angle_deg(R, end))
        check(worst < 1e-3 and checks >= 4, "move %r: %.5f deg off along the way (%d checks)",
              (t0, t1), worst, checks)


def test_hand_moves_have_smooth_rates_up_to_about_200_dps_and_a_wobble():
    m = _moves()
    durations = [t1 - t0 for t0, t1 in m.moves]
    angles = [[sg for sg in m.segs if sg[0] == t0][0][4][1] for t0, _ in m.moves]
    check(abs(math.degrees(angles[1]) - 180.0) < 1e-6, "not a half turn: %r", angles)
    check(durations[:2] == [sim_motion.hand_ms(a) for a in angles[:2]] and durations[2] == 1400,
          "durations %r for angles %r", durations, angles)
    check(durations[1] > durations[0] * (angles[1] / angles[0]) - 2, "a half turn takes no longer: %r",
          durations)
    for k in range(len(m.moves)):
        t0, t1 = m.moves[k]
        seg = [sg for sg in m.segs if sg[0] == t0][0]
        axis = seg[4][0]
        peak = 0.0
        side = 0.0
        n = 200
        for i in range(n + 1):
            w = m.state(t0 + (t1 - t0) * i / float(n) - (1e-6 if i == n else 0.0))[1]
            mag = math.sqrt(sum(x * x for x in w))
            along = sum(w[j] * axis[j] for j in range(3))
            side = max(side, math.sqrt(max(0.0, mag * mag - along * along)))
            peak = max(peak, mag)
        check(peak <= 215.0, "move %d peaks at %.1f dps", k, peak)
        check(side > 2.0, "move %d has no wobble (%.2f dps off its axis)", k, side)
        if k < 2:
            check(peak > 150.0, "move %d peaks at only %.1f dps", k, peak)
        # the rate starts from zero (the hand lifts the board smoothly); the board is set
        # down still turning a little, at 3.6 % of the peak (the rate then drops to zero)
        w = m.state(t0 + 0.5)[1]
        check(max(abs(x) for x in w) < 1.0, "move %d: %r dps at its start", k, w)
        land = math.sqrt(sum(x * x for x in m.state(t1 - 0.01)[1]))
        check(0.02 * peak < land < 0.06 * peak, "move %d: %.2f dps at the landing (peak %.1f)", k, land, peak)


def test_constant_rate_moves_are_kept():
    R0 = sim.orientation((0, 0, 1))
    R1 = sim.orientation((1, 0, 0), "Z", 1)
    m = sim.Motion(R0).rotate_to(R1, 1000)
    w0 = m.state(100)[1]
    w1 = m.state(800)[1]
    ang = math.degrees(m.segs[0][4][1])
    check(w0 == w1 and abs(math.sqrt(sum(x * x for x in w0)) - ang) < 1e-6, "w %r %r", w0, w1)
