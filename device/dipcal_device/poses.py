"""Pose matching of the logger: the table of poses taken, whether a still window repeats
one, which plan target it is, and the coverage of the gravity sphere.

Each pose is kept as its "up" direction (unit, accel axes) and the horizontal part of
the field (the magnetometer reading in accel axes through the named die relation,
dipcal_model.axes, minus its component along up): the 24 plan tells poses on one face
apart by the turn of that horizontal field.

Example::

    from dipcal_device import plans, poses
    t = poses.Poses(plans.get("12"), 24, "LSM9DS1")
    u, hm = t.remember((0.0, 0.0, 1.0), (0.2, 0.0, -0.4))
    t.closest(u, hm, 20.0)       # (0, 0.0): the same orientation as pose 1
"""

import math

from dipcal_model import axes
from dipcal_model.buf import zeros
from dipcal_model.linalg3 import angle_deg, unit
from dipcal_device import plans


class Poses:
    """Up to ``max_poses`` poses of a session on ``plan``; ``done`` marks the plan's
    targets taken.  ``field_h`` is the local horizontal field in the sensor's mag units
    and ``min_heading_deg`` the turn that makes a pose on the same face a new one."""

    def __init__(self, plan, max_poses, sensor_name="IDENTITY", field_h=0.2, min_heading_deg=45.0):
        self.plan = plan
        self.max_poses = max_poses
        self.field_h = field_h
        self.min_heading_deg = min_heading_deg
        try:
            self._P = axes.axis_map(sensor_name)
        except ValueError:
            self._P = axes.axis_map("IDENTITY")  # an IMU whose dies share axes, or unknown
        self._up = zeros(3 * max_poses)
        self._hm = zeros(3 * max_poses)
        self.done = bytearray(len(plan.targets))
        self.n = 0

    def horizontal(self, u, m):
        """The field's horizontal part about up ``u`` in accel axes (mag reading ``m``)."""
        m = axes.map_vector(self._P, m)
        d = m[0] * u[0] + m[1] * u[1] + m[2] * u[2]
        return (m[0] - d * u[0], m[1] - d * u[1], m[2] - d * u[2])

    def remember(self, a, m):
        """Add a pose from its accel and mag means; returns (up, horizontal field)."""
        i = self.n
        u = unit(a)
        hm = self.horizontal(u, m)
        if i < self.max_poses:
            for c in range(3):
                self._up[3 * i + c] = u[c]
                self._hm[3 * i + c] = hm[c]
            self.n = i + 1
        return u, hm

    def up(self, i):
        return (self._up[3 * i], self._up[3 * i + 1], self._up[3 * i + 2])

    def reset(self):
        self.n = 0
        for i in range(len(self.done)):
            self.done[i] = 0

    def closest(self, u, hm, min_angle_deg):
        """(index, angle) of a pose this one would repeat, or None."""
        best = None
        for i in range(self.n):
            a = angle_deg(u, self.up(i))
            if a >= min_angle_deg:
                continue
            if self.plan.uses_heading:
                dx = hm[0] - self._hm[3 * i]
                dy = hm[1] - self._hm[3 * i + 1]
                dz = hm[2] - self._hm[3 * i + 2]
                s = math.sqrt(dx * dx + dy * dy + dz * dz) / (2.0 * self.field_h)
                turn = 2.0 * math.degrees(math.asin(s if s < 1.0 else 1.0))
                if turn >= self.min_heading_deg:
                    continue
            if best is None or a < best[1]:
                best = (i, a)
        return best

    def match(self, u, current, match_deg, any_target=False):
        """(target index, angle) for a pose with up ``u``, or (None, angle to nearest);
        ``current`` is the prompted target, preferred on a 24-plan face."""
        targets = self.plan.targets
        done = self.done
        if self.plan.uses_heading:
            best_face = None
            for f in range(len(plans.FACES)):
                a = angle_deg(u, plans.FACES[f][0])
                if best_face is None or a < best_face[1]:
                    best_face = (f, a)
            f, a = best_face
            if a > match_deg:
                return None, a
            cur = targets[current]
            if cur.face == f and (any_target or not done[current]):
                return current, a
            for t in targets:
                if t.face == f and not done[t.index - 1]:
                    return t.index - 1, a
            if any_target:
                return targets[f * 4].index - 1, a
            return None, a
        best = None
        for i in range(len(targets)):
            if done[i] and not any_target:
                continue
            a = angle_deg(u, targets[i].up)
            if best is None or a < best[1]:
                best = (i, a)
        if best is None:
            return None, 180.0
        if best[1] > match_deg:
            return None, best[1]
        return best

    def coverage(self):
        return plans.coverage([self.up(i) for i in range(self.n)])
