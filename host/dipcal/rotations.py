"""Rotation samplers shared by the simulator and the solver's quality figures.

A rotation is a 3x3 matrix ``C`` body -> world (ENU: x east, y magnetic north, z up).

Example::

    import numpy as np
    from dipcal import rotations
    rng = np.random.default_rng(1)
    C = rotations.random_rotations(rng, 100)          # (100, 3, 3), uniform on SO(3)
    L = rotations.tilted_rotations(rng, 100, 60.0)    # tilt of the body z axis <= 60 deg
    E = rotations.euler_zyx(0.1, 0.0, 0.2)            # yaw, pitch, roll (rad)
"""

import math

import numpy as np


def euler_zyx(yaw, pitch, roll):
    """Rz(yaw) Ry(pitch) Rx(roll)."""
    cz, sz = math.cos(yaw), math.sin(yaw)
    cy, sy = math.cos(pitch), math.sin(pitch)
    cx, sx = math.cos(roll), math.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    Rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


def random_rotations(rng, n):
    """n uniformly distributed rotations (body -> world), from random unit quaternions."""
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1)[:, None]
    w, x, y, z = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1)], 1)


def tilted_rotations(rng, k, max_tilt_deg=60.0):
    """k uniform rotations whose body z axis is within ``max_tilt_deg`` of the vertical
    (a board held level-ish: the orientations a heading is read in)."""
    out = []
    while len(out) < k:
        C = random_rotations(rng, 4 * k)
        tilt = np.degrees(np.arccos(np.clip(C[:, 2, 2], -1, 1)))
        out.extend(list(C[tilt <= max_tilt_deg]))
    return np.array(out[:k])
