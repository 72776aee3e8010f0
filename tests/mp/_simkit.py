"""The simulated board for the tests (portable): the simulator's parts under one name, and
the helpers only tests need (a printer that keeps lines, a scripted console, still windows,
a fresh folder).

The simulator itself (host/dipcal/simboard/sensor, on sys.path) is ``sim_clock``,
``sim_motion``, ``sim_errors``, ``sim_bus`` and the chips (``sim_lsm9ds1``); tests write
``import _simkit as sim`` and use ``sim.make_board``, ``sim.Motion``, ``sim.Capture``, ...
"""

import math

from sim_bus import SimBus  # noqa: F401
from sim_clock import SimClock  # noqa: F401
from sim_errors import EXAMPLE, FIGURE1_AXES, ErrorModel, Rng, die_map  # noqa: F401
from sim_lsm9ds1 import SimLSM9DS1, make_board  # noqa: F401
from sim_motion import G_WORLD, Motion, guided_motion, orientation, rot_axis, target_orientation  # noqa: F401


class ScriptedConsole:
    """Console commands at given times: [(t_ms, 'r'), ...]."""

    def __init__(self, clock, events):
        self.clock = clock
        self.events = list(events)

    def read_char(self):
        if self.events and self.clock.ticks_ms() >= self.events[0][0]:
            return self.events.pop(0)[1]
        return None


class Capture:
    """A printer that keeps the logger's lines (bounded by the test's length).  ``MOVE``
    lines (a gyro sample each, most of a stream) are only counted in ``n_moves``, or handed
    to ``moves(line)`` when given (e.g. a file's write): a small heap keeps no transcript
    of them."""

    def __init__(self, echo=False, moves=None):
        self.lines = []
        self.echo = echo
        self.moves = moves
        self.n_moves = 0

    def __call__(self, line):
        if line.startswith("MOVE "):
            self.n_moves += 1
            if self.moves is not None:
                self.moves(line)
            return
        self.lines.append(line)
        if self.echo:
            print(line)

    def tagged(self, tag):
        p = tag + " "
        return [ln[len(p):] for ln in self.lines if ln.startswith(p)]


def tmp_dir(prefix="dipcal"):
    """A fresh writable folder: tempfile under CPython, _mptest.tmpdir (runner's cwd) elsewhere."""
    import sys
    if sys.implementation.name == "cpython":
        import tempfile
        return tempfile.mkdtemp(prefix=prefix + "_")
    from _mptest import tmpdir
    return tmpdir(prefix)


SETTLED_DEG = 0.1       # a hand's move has settled: within this of the pose ...
SETTLED_DPS = 5.0       # ... and turning slower than this


def _settled(motion, t_ms, R):
    # the tail of a hand's move (sim_motion: minimum-jerk) is as still as a pose: the last
    # ~4 % of its time moves the board by less than 0.1 deg
    Rt, w, extra, _ = motion.state(t_ms)
    if extra[0] or extra[1] or extra[2] or w[0] * w[0] + w[1] * w[1] + w[2] * w[2] > SETTLED_DPS ** 2:
        return False
    c = sum(Rt[i][j] * R[i][j] for i in range(3) for j in range(3))   # trace(Rt^T R)
    c = max(-1.0, min(1.0, (c - 1.0) / 2.0))
    return math.degrees(math.acos(c)) < SETTLED_DEG


def window_inside_still(motion, t_end_abs_ms, window_ms, allow_disturbed=False):
    """The still segment (t0, t1, R, disturbed) that contains [t_end - window, t_end], or
    None when the window touches a rotation (before its settled tail, ``_settled``) or a bump."""
    t_start = t_end_abs_ms - window_ms
    for seg in motion.stills:
        t0, t1, R, disturbed = seg
        if (t0 <= t_start or t0 == 0 or (t_end_abs_ms > t0 and _settled(motion, t_start, R))) \
                and t_end_abs_ms <= t1 + 1:
            if disturbed and not allow_disturbed:
                return None
            return seg
    return None
