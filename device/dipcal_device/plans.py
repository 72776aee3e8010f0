"""Pose plans (12 and 24 orientations, free) and gravity-sphere coverage.

Board words used in the prompts, for the sensor's accel/gyro axes (printed on most
LSM9DS1 breakouts):

* chip side = +Z (flat, chip side up: accel reads (0, 0, +1) g)
* front edge = the edge +X points to; back edge opposite
* left edge = the edge +Y points to (X forward, Z up, Y left); right edge opposite

A target is the "up" direction in board axes (what the accelerometer reads at rest,
unit vector) plus a heading: which board axis lying horizontal points away from you,
to your left, toward you or to your right.  Headings matter for the magnetometer:
they turn the field around the vertical in board axes.

12 plan: the 6 faces (+-X, +-Y, +-Z up) and the 6 diagonals +-(X+Y), +-(X+Z), +-(Y+Z)
(45-degree tilts).  Every pair of targets is >= 45 degrees apart, each diagonal comes
with its opposite (the accel sees +-g on each pair of axes), and every one of the 26
cube directions (faces, edges, corners) is within 45 degrees of a target (coverage counts 50, a margin for hand placement), the 8
corners within 35.3.  Headings rotate through the four directions so that opposite
targets have different headings and the field sweeps around each axis.

24 plan: 6 faces x 4 headings (quarter turns on the table).  Poses on the same face
have the same gravity; the logger tells them apart by the turn of the magnetometer
reading about the vertical (see logger.py, ``min_heading_deg``).

Example::

    from dipcal_device import plans
    p = plans.get("12")
    p.targets[4].prompt(5, 12)   # 'pose 5/12: stand the board on its front edge, ...'
    plans.coverage([(0, 0, 1.0)])  # (covered, total, gap_deg, missing_names)
"""

from dipcal_model.linalg3 import angle_deg, unit  # noqa: F401  (plans.unit, plans.angle_deg)

HEADINGS = ("away from you", "to your left", "toward you", "to your right")
_AXIS_WORDS = {"X": "front edge (+X) pointing", "Y": "left edge (+Y) pointing",
               "Z": "chip side (+Z) facing"}

# (up in board axes, placement, horizontal reference axis).  Small integers: a float
# constant is a heap object on most ports; targets get unit vectors (floats) when made.
FACES = (
    ((0, 0, 1), "lay the board flat, chip side up", "X"),
    ((0, -1, 0), "stand the board on its left edge", "Z"),
    ((0, 0, -1), "lay the board flat, chip side down", "X"),
    ((0, 1, 0), "stand the board on its right edge", "Z"),
    ((-1, 0, 0), "stand the board on its front edge", "Z"),
    ((1, 0, 0), "stand the board on its back edge", "Z"),
)

_PLAN12 = (
    (FACES[0], 0), (FACES[1], 1), (FACES[2], 2), (FACES[3], 3), (FACES[4], 0), (FACES[5], 2),
    (((1, 1, 0), "stand the board on its back-right corner, tilted 45 deg", "Z"), 1),
    (((-1, -1, 0), "stand the board on its front-left corner, tilted 45 deg", "Z"), 3),
    (((1, 0, 1), "chip side up, tilted 45 deg resting on its back edge", "Y"), 0),
    (((-1, 0, -1), "chip side down, tilted 45 deg resting on its front edge", "Y"), 2),
    (((0, 1, 1), "chip side up, tilted 45 deg resting on its right edge", "X"), 1),
    (((0, -1, -1), "chip side down, tilted 45 deg resting on its left edge", "X"), 3),
)


class Target:
    """One orientation to take: ``up`` (unit, board axes), ``heading`` (0..3 or None),
    ``ref_axis`` ('X'|'Y'|'Z', the horizontal axis the heading names), ``face`` (index of
    the 24 plan's face or -1), ``text`` (placement words)."""

    def __init__(self, index, up, text, ref_axis, heading, face=-1):
        self.index = index
        self.up = up
        self.text = text
        self.ref_axis = ref_axis
        self.heading = heading
        self.face = face

    def describe(self):
        if self.heading is None:
            return self.text
        return "%s, %s %s" % (self.text, _AXIS_WORDS[self.ref_axis], HEADINGS[self.heading])

    def prompt(self, number, total):
        return "pose %d/%d: %s, hold still" % (number, total, self.describe())


class Plan:
    """``name`` ('12', '24', 'free'), ``targets`` (tuple of Target, empty for free),
    ``uses_heading`` (poses on one gravity direction told apart by heading)."""

    def __init__(self, name, targets, uses_heading):
        self.name = name
        self.targets = targets
        self.uses_heading = uses_heading


def plan12():
    t = []
    for i in range(len(_PLAN12)):
        (up, text, ref), h = _PLAN12[i]
        t.append(Target(i + 1, unit(up), text, ref, h))
    return Plan("12", tuple(t), False)


def plan24():
    t = []
    for f in range(len(FACES)):
        up, text, ref = FACES[f]
        up = unit(up)
        for h in range(4):
            t.append(Target(len(t) + 1, up, text, ref, h, f))
    return Plan("24", tuple(t), True)


def get(name):
    name = str(name)
    if name == "12":
        return plan12()
    if name == "24":
        return plan24()
    if name == "free":
        return Plan("free", (), False)
    raise ValueError("unknown plan %r: use '12', '24' or 'free'" % name)


# --- geometry ---

COVER_DEG = 50.0
N_REFERENCE = 26


def references():
    """The 26 reference directions (6 faces, 12 edges, 8 corners of a cube) as (unit
    vector, components), made on demand: a table would keep 130 objects on the heap."""
    for x in (-1, 0, 1):
        for y in (-1, 0, 1):
            for z in (-1, 0, 1):
                if x or y or z:
                    yield unit((x, y, z)), (x, y, z)


def ref_name(xyz):
    """'+X+Y-Z' for the reference direction with components (1, 1, -1)."""
    name = ""
    for i in range(3):
        if xyz[i]:
            name += ("+" if xyz[i] > 0 else "-") + "XYZ"[i]
    return name


def coverage(ups, count=None, cover_deg=COVER_DEG):
    """Coverage of the gravity sphere by pose directions ``ups`` (unit 3-vectors; the
    first ``count`` are used).  Returns (covered, total, gap_deg, missing): how many of
    the 26 cube directions have a pose within ``cover_deg``, the largest angle from a
    reference direction to its nearest pose (180 with no pose), and the names of the
    uncovered ones (e.g. '+X+Y-Z')."""
    if count is None:
        count = len(ups)
    covered = 0
    gap = 0.0
    missing = []
    for ref, xyz in references():
        best = 180.0
        for i in range(count):
            a = angle_deg(ref, ups[i])
            if a < best:
                best = a
        if best <= cover_deg + 1e-6:
            covered += 1
        else:
            missing.append(ref_name(xyz))
        if best > gap:
            gap = best
    return covered, N_REFERENCE, gap, missing
