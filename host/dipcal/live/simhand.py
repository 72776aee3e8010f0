"""The scripted hand of ``dipcal live --sim``: turns the simulated board slowly and holds it
at known poses, so the live view's figures can be checked against the truth.

Runs on the simulated board (copied beside its ``machine`` module, which builds the motion
from ``scenario.json``'s ``"live"`` entry) and on the host (``schedule()`` for the tests).
No imports but math: the simulator module is handed in.
"""

import math

# (heading of +x deg, pitch deg, roll deg) of each hold, in order; the board is flat unless tilted.
POSES = ((0.0, 0.0, 0.0), (45.0, 0.0, 0.0), (90.0, 0.0, 0.0), (135.0, 0.0, 0.0), (180.0, 0.0, 0.0),
         (225.0, 0.0, 0.0), (270.0, 0.0, 0.0), (315.0, 0.0, 0.0), (30.0, 20.0, 0.0), (120.0, 0.0, -25.0),
         (250.0, -15.0, 15.0))


def schedule(hold_ms=3000, turn_ms=2500, first_ms=3000):
    """[(t0_ms, t1_ms, heading, pitch, roll)] of one tour's holds, board time from the bus
    opening.  The hand repeats the tour for ever, one every ``period_ms()``: a last turn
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
    """(heading, pitch, roll) of the hold at board time ``t_ms``; None while turning or within
    ``margin_ms`` of a turn."""
    t = t_ms % period_ms(**live)
    for t0, t1, h, p, r in schedule(**live):
        if t0 + margin_ms <= t <= t1 - margin_ms:
            return h, p, r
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
    m = sim.Motion(orientation(*sch[0][2:]))
    m.still(sch[0][1])
    for i in range(1, len(sch)):
        t0, t1 = sch[i][0], sch[i][1]
        m.rotate_to(orientation(*sch[i][2:]), t0 - sch[i - 1][1])
        m.still(t1 - t0)
    T = period_ms(**live)
    m.rotate_to(orientation(*sch[0][2:]), T - sch[-1][1])
    return _Loop(m, T)
