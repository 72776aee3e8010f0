"""The scripted hand of ``dipcal live --sim``: turns the simulated board slowly and holds it
at known poses, so the live view's figures can be checked against the truth.

Runs on the simulated board (copied beside its ``machine`` module, which builds the motion
from ``scenario.json``'s ``"live"`` entry) and on the host (``schedule()`` for the tests).
No imports but math: the simulator module is handed in.
"""

import math

# (heading of +x deg, pitch deg, roll deg, event) of each hold, in order; the board is flat
# unless tilted.  Events, at the end of the tour: a magnet waved near the board (a changing
# 0.15 gauss field), then a push along +x (0.3 g for the whole hold).
POSES = ((0.0, 0.0, 0.0, None), (45.0, 0.0, 0.0, None), (90.0, 0.0, 0.0, None), (135.0, 0.0, 0.0, None),
         (180.0, 0.0, 0.0, None), (225.0, 0.0, 0.0, None), (270.0, 0.0, 0.0, None), (315.0, 0.0, 0.0, None),
         (30.0, 20.0, 0.0, None), (120.0, 0.0, -25.0, None), (250.0, -15.0, 15.0, None),
         (0.0, 0.0, 0.0, "magnet"), (0.0, 0.0, 0.0, "push"))
MAGNET = (0.15, 1500)          # amplitude gauss, period ms (sim.Motion.still's disturb)
PUSH_G = (0.3, 0.0, 0.0)       # body axes, g


def schedule(hold_ms=3000, turn_ms=2500, first_ms=3000):
    """[(t0_ms, t1_ms, heading, pitch, roll, event)] of one tour's holds, board time from the
    bus opening.  The hand repeats the tour for ever, one every ``period_ms()``: a last turn
    leads back to the first pose, held again from each multiple of the period."""
    out = [(0, first_ms) + POSES[0]]
    t = first_ms
    for i in range(1, len(POSES)):
        t += turn_ms
        out.append((t, t + hold_ms) + POSES[i])
        t += hold_ms
    return out


def period_ms(hold_ms=3000, turn_ms=2500, first_ms=3000):
    """Length of one tour, back to the first pose."""
    return schedule(hold_ms, turn_ms, first_ms)[-1][1] + turn_ms


def truth_at(t_ms, margin_ms=400, **live):
    """(heading, pitch, roll, event) of the hold at board time ``t_ms``; None while turning or
    within ``margin_ms`` of a turn."""
    t = t_ms % period_ms(**live)
    for hold in schedule(**live):
        if hold[0] + margin_ms <= t <= hold[1] - margin_ms:
            return hold[2:]
    return None


def orientation(heading_deg, pitch_deg, roll_deg):
    """Body-to-world rotation (world x east, y north, z up): +x at ``heading`` clockwise from
    north, raised by ``pitch`` (nose up +), then rolled about x (right side down +)."""
    h = math.radians(heading_deg)
    p = math.radians(pitch_deg)
    r = math.radians(roll_deg)
    Rh = [[math.sin(h), -math.cos(h), 0.0], [math.cos(h), math.sin(h), 0.0], [0.0, 0.0, 1.0]]
    # pitch: rotate about body y so +x goes up (x -> x cos p + z sin p)
    Ry = [[math.cos(p), 0.0, -math.sin(p)], [0.0, 1.0, 0.0], [math.sin(p), 0.0, math.cos(p)]]
    # roll: about body x, right side (-y... +y is left) down: y -> y cos r + z sin r
    Rx = [[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]]
    return _mul(_mul(Rh, Ry), Rx)


def _mul(A, B):
    return [[A[i][0] * B[0][j] + A[i][1] * B[1][j] + A[i][2] * B[2][j] for j in range(3)] for i in range(3)]


class _Loop:
    """The one-tour motion, repeated: the last turn leads back to the first pose."""

    def __init__(self, m, T):
        self.m = m
        self.T = T
        self.stills = m.stills

    def state(self, t_ms):
        return self.m.state(t_ms % self.T)


def motion(live, sim):
    """A motion (``state(t)`` as ``sim.Motion``) following ``schedule(**live)`` for ever."""
    sch = schedule(**live)
    m = sim.Motion(orientation(*sch[0][2:5]))
    m.still(sch[0][1])
    for i in range(1, len(sch)):
        t0, t1, event = sch[i][0], sch[i][1], sch[i][5]
        m.rotate_to(orientation(*sch[i][2:5]), t0 - sch[i - 1][1])
        if event == "magnet":
            m.still(t1 - t0, disturb=MAGNET)
        elif event == "push":
            m.bump(t1 - t0, accel_g=PUSH_G, rate_dps=(0.0, 0.0, 0.0))
        else:
            m.still(t1 - t0)
    T = period_ms(**live)
    m.rotate_to(orientation(*sch[0][2:5]), T - sch[-1][1])
    return _Loop(m, T)
