"""Pose plans and coverage (portable: pytest and the MicroPython unix port)."""

from dipcal_device import plans
from _mptest import check, raises


def test_plan12_spread():
    p = plans.get("12")
    t = p.targets
    check(len(t) == 12 and not p.uses_heading, "len(t) %r, uses_heading %r", len(t), p.uses_heading)
    worst = 180.0
    for i in range(12):
        for j in range(i + 1, 12):
            a = plans.angle_deg(t[i].up, t[j].up)
            if a < worst:
                worst = a
    check(worst >= 45.0 - 1e-6, worst)
    # every target has its opposite
    for a in t:
        opp = (-a.up[0], -a.up[1], -a.up[2])
        check(min([plans.angle_deg(opp, b.up) for b in t]) < 1e-3,
              "no opposite of %r", a.up)
    # all 26 cube directions within 45 deg (corners within 35.3)
    cov, tot, gap, missing = plans.coverage([x.up for x in t])
    check((cov, tot) == (26, 26) and missing == [] and gap <= 45.0 + 1e-6, (cov, gap, missing))
    # headings vary: all four used, opposite targets differ
    check(sorted(set([x.heading for x in t])) == [0, 1, 2, 3],
          "headings %r", sorted(set([x.heading for x in t])))


def test_plan12_prompts():
    t = plans.get("12").targets
    s = t[1].prompt(2, 12)
    check(s.startswith("pose 2/12: stand the board on its left edge"), s)
    check(s.endswith(", hold still"), "%r", s)
    for x in t:
        # the heading's reference axis must lie horizontal for that target
        i = "XYZ".index(x.ref_axis)
        check(abs(x.up[i]) < 1e-9, (x.index, x.ref_axis, x.up))


def test_plan24_faces_headings():
    p = plans.get("24")
    check(len(p.targets) == 24 and p.uses_heading,
          "len(p.targets) %r, uses_heading %r", len(p.targets), p.uses_heading)
    for f in range(6):
        ts = [x for x in p.targets if x.face == f]
        check(len(ts) == 4, "len(ts) %r", len(ts))
        check([x.heading for x in ts] == [0, 1, 2, 3], "headings %r", [x.heading for x in ts])
        check(len(set([x.describe() for x in ts])) == 4, "prompts %r", [x.describe() for x in ts])


def test_free_and_unknown():
    check(plans.get("free").targets == (), 'plans.get("free").targets %r', plans.get("free").targets)
    e = raises(ValueError, plans.get, "13")
    check("12" in str(e), "str(e) %r", str(e))


def test_coverage_report():
    cov, tot, gap, missing = plans.coverage([])
    check(cov == 0 and tot == 26 and gap == 180.0 and len(missing) == 26,
          "cov %r, tot %r, gap %r, len(missing) %r", cov, tot, gap, len(missing))
    cov, tot, gap, missing = plans.coverage([(0.0, 0.0, 1.0)])
    # +Z covers itself and its 4 edges at 45 deg and 4 corners at 54.7 > 50: 5
    check(cov == 5, (cov, missing))
    check("+Z" not in missing and "-Z" in missing and "+X+Y+Z" in missing, "missing %r", missing)
    six = [(1.0, 0, 0), (-1.0, 0, 0), (0, 1.0, 0), (0, -1.0, 0), (0, 0, 1.0), (0, 0, -1.0)]
    cov, tot, gap, missing = plans.coverage(six)
    check(cov == 18 and len(missing) == 8 and 54.0 < gap < 55.0, (cov, gap))


def test_angle_deg_robust():
    check(plans.angle_deg((1.0, 0, 0), (1.0, 0, 0)) == 0.0,
          "angle %r", plans.angle_deg((1.0, 0, 0), (1.0, 0, 0)))
    check(abs(plans.angle_deg((1.0, 0, 0), (-1.0, 0, 0)) - 180.0) < 1e-9,
          "angle %r", plans.angle_deg((1.0, 0, 0), (-1.0, 0, 0)))
    check(abs(plans.angle_deg(plans.unit((1, 1, 0)), (1.0, 0, 0)) - 45.0) < 1e-6,
          "angle %r", plans.angle_deg(plans.unit((1, 1, 0)), (1.0, 0, 0)))
