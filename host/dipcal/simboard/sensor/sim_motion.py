"""The scripted board motion of the simulated board (MicroPython and CPython).

* ``orientation(up, ref_axis, heading)``: the body-to-world rotation R_bw of a pose (world:
  x east, y north, z up); ``target_orientation(plans.Target)`` the same for a plan's target.
* ``Motion``: still poses (optionally with a changing magnetic disturbance), rotations
  between orientations (a hand's: a minimum-jerk angle profile with a wobble about the other
  axes, the duration from the angle, in ``sim_hand``; or at a constant body rate), bumps;
  ``state(t_ms)`` is what every simulated chip samples.  During a rotation the orientation is the exact
  integral of the body rate ``state`` gives (tests/mp/test_sim_motion.py integrates it).
* ``guided_motion(targets)``: a hand visiting a plan's targets in order.

Example::

    m = Motion(orientation((0, 0, 1))).still(2000).rotate_to(orientation((1, 0, 0)), 800).still(2000)
    R_bw, omega_dps, extra_f_g, disturbance_gauss = m.state(1500)
"""

import math

from dipcal_model.linalg3 import cross, matmul3, norm, transpose3

G_WORLD = (0.0, 0.0, 1.0)  # specific force at rest points up (world: x east, y north, z up)
HEADING_DIRS = ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0))


def rot_axis(axis, angle_rad):
    """Rodrigues rotation matrix about a unit axis."""
    x, y, z = axis
    c = math.cos(angle_rad)
    s = math.sin(angle_rad)
    C = 1.0 - c
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]


def axis_angle(Q):
    """(unit axis, angle rad) of a rotation matrix, robust at 0 and pi."""
    tr = Q[0][0] + Q[1][1] + Q[2][2]
    c = max(-1.0, min(1.0, (tr - 1.0) / 2.0))
    ang = math.acos(c)
    if ang < 1e-9:
        return [1.0, 0.0, 0.0], 0.0
    if ang < math.pi - 1e-3:
        v = [Q[2][1] - Q[1][2], Q[0][2] - Q[2][0], Q[1][0] - Q[0][1]]
        n = norm(v)
        return [v[0] / n, v[1] / n, v[2] / n], ang
    # near pi: (Q + I) / 2 = a a^T
    i = 0
    for k in (1, 2):
        if Q[k][k] > Q[i][i]:
            i = k
    col = [(Q[r][i] + (1.0 if r == i else 0.0)) / 2.0 for r in range(3)]
    n = norm(col)
    return [col[0] / n, col[1] / n, col[2] / n], ang


def hand_ms(angle_rad, peak_dps=None):
    """A hand's move duration (ms) for a turn of angle_rad (sim_hand.hand_ms)."""
    import sim_hand
    return sim_hand.hand_ms(angle_rad) if peak_dps is None else sim_hand.hand_ms(angle_rad, peak_dps)


def orientation(up, ref_axis="X", heading=0):
    """Body-to-world rotation R_bw for a board whose accel reads ``up`` (board axes) at rest,
    with board axis ``ref_axis`` (horizontal) pointing to HEADING_DIRS[heading]
    (0 away from the user = north, 1 left = west, 2 toward = south, 3 right = east)."""
    u = [float(x) for x in up]
    n = norm(u)
    u = [x / n for x in u]
    r = {"X": [1.0, 0.0, 0.0], "Y": [0.0, 1.0, 0.0], "Z": [0.0, 0.0, 1.0]}[ref_axis]
    d = r[0] * u[0] + r[1] * u[1] + r[2] * u[2]
    r = [r[i] - d * u[i] for i in range(3)]
    nr = norm(r)
    if nr < 1e-6:
        raise ValueError("ref axis %s is vertical for up %r" % (ref_axis, up))
    r = [x / nr for x in r]
    body = [r, cross(u, r), u]                       # rows: body vectors
    dw = list(HEADING_DIRS[heading % 4])
    world = [dw, cross([0.0, 0.0, 1.0], dw), [0.0, 0.0, 1.0]]  # rows: matching world vectors
    # R_bw = W^T B  (columns of W^T are the world vectors, rows of B the body ones)
    return matmul3(transpose3(world), body)


def target_orientation(target):
    return orientation(target.up, target.ref_axis, target.heading or 0)


class Motion:
    """Scripted board motion.  Segments (times in ms from 0):

    still(ms, disturb=None)      hold the current orientation; disturb=(amplitude_gauss, period_ms)
                                 adds a changing field (a magnet or tool moved nearby)
    rotate_to(R, ms=None, hand=None, wobble_deg=None)
                                 turn to orientation R (R_bw).  A hand's move (hand=True; the
                                 default when ms is None): the angle about the turn's axis
                                 follows a minimum-jerk profile from rest (peak 1.78x the
                                 mean) that is cut where the board is set down (at 3.6 % of
                                 the peak rate; sim_hand), times a wobble rotation
                                 exp(u(s)) about the two other axes, u = sin^2(pi s) (A1 e1 +
                                 A2 sin(2 pi s) e2), identity at both ends; its duration is
                                 ms, or when None hand_ms(angle) (peak sim_hand.HAND_PEAK_DPS).
                                 hand=False: a constant body rate for ms.
    bump(ms, accel_g, rate_dps)  a knock: extra specific force and rate (body axes)
    ``stills`` lists (t0, t1, R, disturbed) of the still segments, for the assertions.
    """

    def __init__(self, R0):
        self.R = R0
        self.t = 0
        self.segs = []
        self.stills = []
        self.moves = []
        self._i = 0

    def still(self, ms, disturb=None):
        self.segs.append((self.t, self.t + ms, "still", self.R, disturb))
        self.stills.append((self.t, self.t + ms, self.R, disturb is not None))
        self.t += ms
        return self

    def rotate_to(self, R1, ms=None, hand=None, wobble_deg=None):
        axis, ang = axis_angle(matmul3(transpose3(self.R), R1))
        if hand is None:
            hand = ms is None
        if ms is None:
            ms = hand_ms(ang)
        if hand:
            import sim_hand      # its own module: only a motion with hand moves loads it
            data = sim_hand.move_data(axis, ang, len(self.moves) + 1, wobble_deg)
        else:
            data = (axis, ang)
        self.segs.append((self.t, self.t + ms, "rotate", self.R, data))
        self.moves.append((self.t, self.t + ms))
        self.R = R1
        self.t += ms
        return self

    def bump(self, ms=80, accel_g=(0.4, -0.2, 0.3), rate_dps=(30.0, -50.0, 20.0)):
        self.segs.append((self.t, self.t + ms, "bump", self.R, (accel_g, rate_dps)))
        self.moves.append((self.t, self.t + ms))
        self.t += ms
        return self

    @property
    def duration_ms(self):
        return self.t

    def state(self, t_ms):
        """(R_bw, omega_body_dps, extra_f_body_g, disturbance_world_gauss) at time t."""
        segs = self.segs
        if not segs:
            return self.R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None
        i = self._i
        if i >= len(segs) or segs[i][0] > t_ms:
            i = 0
        while i < len(segs) - 1 and segs[i][1] <= t_ms:
            i += 1
        self._i = i
        t0, t1, kind, R, data = segs[i]
        if t_ms >= t1:  # after the script: hold the last orientation
            return self.R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None
        if kind == "still":
            dist = None
            if data is not None:
                amp, period = data
                ph = 2.0 * math.pi * (t_ms - t0) / period
                dist = (amp * math.sin(ph), amp * math.cos(1.3 * ph), 0.5 * amp * math.sin(0.7 * ph))
            return R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dist
        if kind == "rotate" and len(data) > 2:
            import sim_hand
            return sim_hand.state(t_ms, t0, t1, R, data)
        if kind == "rotate":
            axis, ang = data
            s = (t_ms - t0) / float(t1 - t0)
            Rt = matmul3(R, rot_axis(axis, ang * s))
            rate = math.degrees(ang) * 1000.0 / (t1 - t0)
            return Rt, (axis[0] * rate, axis[1] * rate, axis[2] * rate), (0.0, 0.0, 0.0), None
        acc, rate = data
        return R, rate, acc, None

def guided_motion(targets, hold_ms=2500, move_ms=1500, first_hold_ms=None):
    """Motion visiting each target (plans.Target) in order, still for hold_ms at each; the
    moves are a hand's (``Motion.rotate_to`` hand=True) of move_ms each, or when None of
    ``hand_ms`` of their angle."""
    m = Motion(target_orientation(targets[0]))
    m.still(first_hold_ms or hold_ms)
    for t in targets[1:]:
        m.rotate_to(target_orientation(t), move_ms, hand=True)
        m.still(hold_ms)
    return m
