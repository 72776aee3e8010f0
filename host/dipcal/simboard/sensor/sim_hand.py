"""The hand's moves of the simulated board's motion (``sim_motion.Motion.rotate_to`` with
hand=True; MicroPython and CPython): a minimum-jerk angle about the turn's axis, set down on
the table at 3.6 % of its peak rate, times a wobble about the other two axes; the body rate
is the exact derivative of that orientation.  A module of its own, loaded only by a motion
that has hand moves (the simulated firmware's heap)."""

import math

from dipcal_model.linalg3 import cross, matmul3, norm
from sim_motion import rot_axis

HAND_PEAK_DPS = 180.0   # a hand's move: the peak of its main rate (the wobble adds a little)
HAND_MIN_MS = 300       # the shortest hand move
HAND_WOBBLE_DEG = 3.0   # the wobble's size about the other two axes
# The angle follows the minimum-jerk curve g(x) = 10x^3 - 15x^4 + 6x^5 over x in [0, _LAND]:
# the hand lifts the board smoothly (rate and its derivative 0) and sets it down on the table
# while still turning at g'(_LAND)/peak = 3.6 % of its peak rate, so the rate drops to 0 at
# the landing.  (Ending on the curve's own slow tail instead leaves samples turning at a few
# tenths of a dps just before the pose: the logger's still window then restarts late.)
_LAND = 0.95
_G_LAND = _LAND ** 3 * (10.0 - 15.0 * _LAND + 6.0 * _LAND * _LAND)
_MJ_PEAK = 1.875 * _LAND / _G_LAND   # peak rate / mean rate
def hand_ms(angle_rad, peak_dps=HAND_PEAK_DPS):
    """A hand's move duration (ms) for a turn of angle_rad: minimum-jerk at peak_dps."""
    ms = 1000.0 * _MJ_PEAK * math.degrees(abs(angle_rad)) / peak_dps
    return int(max(HAND_MIN_MS, math.ceil(ms)))


def _perp_basis(a):
    # two unit vectors perpendicular to the unit axis a and to each other
    k = 0 if abs(a[0]) < 0.9 else 1
    e = [0.0, 0.0, 0.0]
    e[k] = 1.0
    e1 = cross(a, e)
    n = norm(e1)
    e1 = [x / n for x in e1]
    return e1, cross(a, e1)


def _jr(u):
    """Right Jacobian of SO(3) at the rotation vector u: exp(u + d) ~ exp(u) exp(J_r(u) d)."""
    p = norm(u)
    if p < 1e-8:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    c1 = (1.0 - math.cos(p)) / (p * p)
    c2 = (p - math.sin(p)) / (p * p * p)
    x, y, z = u
    K = [[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]]
    K2 = matmul3(K, K)
    return [[(1.0 if i == j else 0.0) - c1 * K[i][j] + c2 * K2[i][j] for j in range(3)] for i in range(3)]


def _expm(u):
    p = norm(u)
    if p < 1e-12:
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    return rot_axis([u[0] / p, u[1] / p, u[2] / p], p)


def move_data(axis, ang, k, wobble_deg=None):
    """The segment data of hand move number k (its wobble's size and phase change from move to
    move, the same on every run)."""
    f1 = (k * 0.6180339887) % 1.0
    f2 = (k * 0.7548776662) % 1.0
    w = math.radians(HAND_WOBBLE_DEG if wobble_deg is None else wobble_deg)
    e1, e2 = _perp_basis(axis)
    return (axis, ang, "hand", e1, e2, w * (2.0 * f1 - 1.0), w * (2.0 * f2 - 1.0))


def state(t_ms, t0, t1, R0, data):
    # R(s) = R0 exp(a theta(s)) exp(u(s)); body rate w = exp(u)^T a theta' + J_r(u) u'
    axis, ang, _, e1, e2, a1, a2 = data
    T_s = (t1 - t0) / 1000.0
    s = (t_ms - t0) / float(t1 - t0)
    s2 = s * s
    x = _LAND * s
    x2 = x * x
    th = ang * x2 * x * (10.0 - 15.0 * x + 6.0 * x2) / _G_LAND
    thd = ang * 30.0 * x2 * (1.0 - x) * (1.0 - x) * _LAND / (_G_LAND * T_s)   # rad/s
    sp = math.sin(math.pi * s)
    q = sp * sp
    qd = math.pi * math.sin(2.0 * math.pi * s) / T_s              # d(sin^2(pi s))/dt
    r2 = math.sin(2.0 * math.pi * s)
    r2d = 2.0 * math.pi * math.cos(2.0 * math.pi * s) / T_s
    c1 = a1 * q
    c2 = a2 * q * r2
    c1d = a1 * qd
    c2d = a2 * (qd * r2 + q * r2d)
    u = [c1 * e1[i] + c2 * e2[i] for i in range(3)]
    ud = [c1d * e1[i] + c2d * e2[i] for i in range(3)]
    W = _expm(u)
    Rt = matmul3(matmul3(R0, rot_axis(axis, th)), W)
    J = _jr(u)
    k = 180.0 / math.pi
    w = [(W[0][i] * axis[0] + W[1][i] * axis[1] + W[2][i] * axis[2]) * thd
         + J[i][0] * ud[0] + J[i][1] * ud[1] + J[i][2] * ud[2] for i in range(3)]
    return Rt, (w[0] * k, w[1] * k, w[2] * k), (0.0, 0.0, 0.0), None
