"""The console protocol's LIVE line: written by liveline.live_line, read by
liveline.live_values; the heading's rounding rule (portable)."""

from _mptest import check, approx, raises
from dipcal_model import console, liveline

F = [0.0215, -0.0079, 0.9998]
B = [0.41, 0.4, -0.81]
YA = [0.02, -0.01, 1.03]
YM = [0.1, 0.2, -0.3]


def test_heading_round_rounds_then_wraps():
    for h, digits, want in ((359.996, 2, "0.00"), (359.994, 2, "359.99"), (0.004, 2, "0.00"),
                            (123.456, 2, "123.46"), (359.96, 1, "0.0"), (359.94, 1, "359.9"),
                            (12.345, 1, "12.3"), (0.25, 1, "0.3"), (-0.04, 1, "0.0"), (360.0, 2, "0.00")):
        got = ("%.2f" if digits == 2 else "%.1f") % liveline.heading_round(h, digits)
        check(got == want, "heading_round(%r, %d) shows %r, want %r", h, digits, got, want)


def test_live_line_round_trip():
    line = liveline.live_line(1234, 359.996, 1.234, -0.456, 54.612, 1.00021, 0.99874, 2, F, B, YA, YM)
    check(line == "LIVE t_ms=1234 heading_deg=0.00 pitch_deg=1.23 roll_deg=-0.46 dip_deg=54.61 fn=1.0002 "
          "bn=0.9987 flags=2 f=0.0215,-0.0079,0.9998 b=0.4100,0.4000,-0.8100 ya=0.0200,-0.0100,1.0300 "
          "ym=0.1000,0.2000,-0.3000", "live line %r", line)
    tag, text, fields = console.split(line)
    check(tag == "LIVE", "tag %r", tag)
    v = liveline.live_values(fields)
    check(v["t_ms"] == 1234 and v["flags"] == 2 and v["heading_deg"] == 0.0, "values %r", v)
    check(approx(v["dip_deg"], 54.61, 1e-4) and approx(v["fn"], 1.0002, 1e-5) and approx(v["bn"], 0.9987, 1e-5),
          "values %r", v)
    for k, x in (("f", F), ("b", B), ("ya", YA), ("ym", YM)):
        check(approx(v[k], x, 1e-4), "%s %r, want %r", k, v[k], x)
    check(v["yg"] is None and v["w"] is None, "no gyro words: %r %r", v["yg"], v["w"])


def test_live_line_gyro_and_undefined_heading():
    line = liveline.live_line(5, None, 0.0, 0.0, 54.6, 1.0, 1.0, 0, F, B, YA, YM, [1.2, -2.3, 0.7], [0.0, 0.0, -10.0])
    check(" heading_deg=- " in line and line.endswith(" yg=1.2000,-2.3000,0.7000 w=0.0000,0.0000,-10.0000"),
          "line %r", line)
    v = liveline.live_values(console.split(line)[2])
    check(v["heading_deg"] is None, "heading %r", v["heading_deg"])
    check(approx(v["yg"], [1.2, -2.3, 0.7], 1e-4) and approx(v["w"], [0.0, 0.0, -10.0], 1e-4), "gyro %r", v)
    only_raw = liveline.live_line(5, 10.0, 0.0, 0.0, 54.6, 1.0, 1.0, 0, F, B, YA, YM, [1.0, 2.0, 3.0])
    check(" w=" not in only_raw and only_raw.endswith(" yg=1.0000,2.0000,3.0000"), "line %r", only_raw)


def test_live_values_refuses_a_broken_line():
    for bad in ("LIVE t_ms=1 heading_deg=x", "LIVE t_ms=1", "LIVE"):
        fields = console.split(bad)[2]
        raises((KeyError, ValueError), liveline.live_values, fields)
