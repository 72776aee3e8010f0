"""Log file format dipcal-log 1: reading, problems, writing (portable)."""

from _mptest import check, raises
from dipcal_model import logfile

GOOD = """# dipcal-log 1
# accel_unit: g
# mag_unit: gauss
# sensor: LSM9DS1
# a plain comment: with a colon in prose
t_ms,pose,n,ax,ay,az,mx,my,mz,label
100,1,50,0.01,-0.02,1.00,0.20,-0.05,-0.40,flat
2100,2,50,0.99,0.02,0.01,0.21,0.30,-0.10,edge
"""


def _parse(text, name="log.csv"):
    return logfile.parse(text.splitlines(True), name)


def test_reads_header_meta_and_columns():
    log = _parse(GOOD)
    check(log.meta.get("format") == "dipcal-log" and log.meta.get("version") == "1", "%r", log.meta)
    check(log.unit("accel") == "g" and log.unit("mag") == "gauss" and log.meta["sensor"] == "LSM9DS1",
          "%r", log.meta)
    check("a plain comment" not in log.meta, "prose comment taken as metadata")
    check(len(log.rows) == 2 and log.lines == [7, 8] and not log.problems,
          "rows %r lines %r problems %r", log.rows, log.lines, log.problems)
    check(log.column("ax") == [0.01, 0.99] and log.column("label") == ["flat", "edge"], "columns wrong")
    check(log.column("pose") == [1.0, 2.0], "pose is numeric")
    raises(ValueError, log.column, "gx")


def test_headerless_six_columns():
    text = "0.01, -0.02, 1.00, 0.20, -0.05, -0.40\n0.99,0.02,0.01,0.21,0.30,-0.10\n"
    log = _parse(text)
    check(log.headerless and log.columns == list(logfile.REQUIRED), "%r", log.columns)
    check(log.unit("accel") is None and log.unit("mag") is None, "units must stay unknown")
    check(log.column("mz") == [-0.40, -0.10], "%r", log.column("mz"))


def test_headerless_whitespace_and_crlf():
    log = _parse("1 2 3 4 5 6\r\n7\t8\t9\t10\t11\t12\r\n")
    check(log.column("ax") == [1.0, 7.0] and log.column("mz") == [6.0, 12.0], "%r", log.rows)


def test_headerless_other_widths_refused():
    e = raises(ValueError, _parse, "1,2,3,4,5,6,7,8,9\n")
    m = str(e)
    check("log.csv:1:" in m and "9 numeric columns" in m and "add a header" in m, m)


def test_bad_lines_reported_with_numbers():
    text = GOOD + "3100,3,50,0.5,0.5\n4100,4,50,abc,0,1,0,0,0,x\n5100,5,50,nan,0,1,0,0,0,x\n" \
                  "6100,6,50,0.0,0.0,-1.0,0.1,0.1,0.4,down\n"
    log = _parse(text)
    check(len(log.rows) == 3, "expected 3 good rows, got %d", len(log.rows))
    got = [p[0] for p in log.problems]
    check(got == [9, 10, 11], "problem lines %r", got)
    check("expected 10 fields, got 5" in log.problems[0][1], log.problems[0][1])
    check("ax is 'abc'" in log.problems[1][1] and "ax is 'nan'" in log.problems[2][1],
          "%r", log.problems)
    w = log.warnings()
    check(w[0].startswith("log.csv:9: "), w[0])


def test_power_cut_partial_last_line():
    # The last line lost its tail and its newline.
    log = _parse(GOOD + "3100,3,50,0.5,0.5,0.7,0.1,0.2")
    check(len(log.rows) == 2 and log.problems[0][0] == 9, "%r", log.problems)
    # Full width but no newline: its last field may be cut short, so it is dropped too.
    log = _parse(GOOD + "3100,3,50,0.5,0.5,0.7,0.1,0.2,0.3,x")
    check(len(log.rows) == 2 and "no end of line" in log.problems[0][1], "%r", log.problems)


def test_no_usable_sample_fails():
    e = raises(ValueError, _parse, "# dipcal-log 1\nax,ay,az,mx,my,mz\n1,2,3\n")
    check("no usable sample" in str(e) and "line 3" in str(e), "%s", e)
    e = raises(ValueError, _parse, "# only comments\n\n")
    check("empty log" in str(e), "%s", e)


def test_header_problems():
    e = raises(ValueError, _parse, "ax,ay,az,mx,my\n1,2,3,4,5\n")
    check("lacks column(s) mz" in str(e) and "log.csv:1:" in str(e), "%s", e)
    e = raises(ValueError, _parse, "ax,ay,az,mx,my,mz,ax\n")
    check("appears twice" in str(e), "%s", e)


def test_unknown_unit_and_version_refused():
    e = raises(ValueError, _parse, "# accel_unit: mg\nax,ay,az,mx,my,mz\n1,2,3,4,5,6\n")
    check("log.csv:1: accel_unit 'mg'" in str(e), "%s", e)
    e = raises(ValueError, _parse, "# dipcal-log 2\nax,ay,az,mx,my,mz\n1,2,3,4,5,6\n")
    check("newer" in str(e), "%s", e)


def test_write_then_read_round_trip():
    meta = {"accel_unit": "g", "mag_unit": "gauss", "sensor": "LSM9DS1", "accel_range_g": 2}
    cols = ["t_ms", "pose", "n", "ax", "ay", "az", "mx", "my", "mz"]
    text = logfile.header_text(meta, cols)
    text += logfile.format_row([10, 1, 64, 0.0123456789, -1.5e-5, 1.0, 0.25, -0.125, -0.4])
    log = _parse(text)
    check(log.meta["accel_range_g"] == "2" and log.columns == cols, "%r", log.meta)
    check(abs(log.rows[0][3] - 0.0123457) <= 1e-9 and log.rows[0][1] == 1.0, "%r", log.rows[0])
    raises(ValueError, logfile.header_text, {"bad": "two\nlines"}, cols)


def test_parse_meta_reads_only_the_comment_block():
    meta = logfile.parse_meta(GOOD.splitlines(True), "log.csv")
    check(meta.get("sensor") == "LSM9DS1" and meta.get("accel_unit") == "g", "%r", meta)
    # Stops at the header: a comment after data is not metadata.
    meta = logfile.parse_meta(["# mag_unit: uT\n", "ax,ay,az,mx,my,mz\n", "# late: 1\n"])
    check(meta == {"mag_unit": "uT"}, "%r", meta)
    raises(ValueError, logfile.parse_meta, ["# mag_unit: tesla\n"])


def test_marker_lookalike_comment_is_a_comment():
    log = _parse("# dipcal-logger says hi\nax,ay,az,mx,my,mz\n1,2,3,4,5,6\n")
    check(len(log.rows) == 1 and "version" not in log.meta, "%r", log.meta)


def test_cr_only_line_ends_keep_the_last_line():
    log = _parse("# dipcal-log 1\rax,ay,az,mx,my,mz\r1,2,3,4,5,6\r7,8,9,10,11,12\r")
    check(len(log.rows) == 2 and not log.problems, "%r %r", log.rows, log.problems)


def test_headerless_first_row_with_nan_is_named_as_data():
    e = raises(ValueError, _parse, "1,2,nan,4,5,6\n1,2,3,4,5,6\n")
    check("log.csv:1: looks like a data line" in str(e), "%s", e)


def test_meta_number_one_rule():
    for text, want in (("16", 16), ("0.5", 0.5), ("2e3", 2000.0), (" 80 ", 80)):
        got = logfile.meta_number(text)
        check(got == want and type(got) is type(want), "%r -> %r, want %r", text, got, want)
    for text in ("abc", "", "0x10", "2 g", "nan", "inf", "-inf", "0", "-4", "1_6", "1e999"):
        check(logfile.meta_number(text) is None, "%r accepted", text)


def test_typed_meta_names_the_line():
    log = _parse("# dipcal-log 1\n# accel_range_g: 16\n# mag_odr_hz: fast\nax,ay,az,mx,my,mz\n0,0,1,0.2,0,-0.4\n")
    try:
        logfile.typed_meta(log)
    except ValueError as e:
        check("log.csv:3: mag_odr_hz is 'fast', not a positive number" in str(e), "%s", e)
    else:
        check(False, "accepted")
    ok = logfile.typed_meta(_parse(GOOD.replace("# sensor", "# accel_range_g: 4\n# sensor")))
    check(ok["accel_range_g"] == 4 and ok["sensor"] == "LSM9DS1", "%r", ok)


def test_version_zero_and_negative_refused():
    for ver in ("0", "-1"):
        raises(ValueError, _parse, "# dipcal-log %s\nax,ay,az,mx,my,mz\n0,0,1,0.2,0,-0.4\n" % ver)


def test_column_layout_has_one_home():
    """logfile.columns is the layout the board's logger writes (logsetup.columns, its copy)
    and every column of it that holds a number is one parse() reads as a number."""
    from dipcal_device import logsetup
    plain = logfile.columns()
    check(plain == ["t_ms", "pose", "target", "n", "ax", "ay", "az", "mx", "my", "mz",
                    "ax_sd", "ay_sd", "az_sd", "mx_sd", "my_sd", "mz_sd"], "columns() %r", plain)
    gyro = logfile.columns(True)
    check(gyro[10:13] == ["gx", "gy", "gz"] and gyro[-3:] == ["gx_sd", "gy_sd", "gz_sd"] and len(gyro) == 22,
          "columns(True) %r", gyro)
    check(logfile.columns(target=False, sd=False) == ["t_ms", "pose", "n", "ax", "ay", "az", "mx", "my", "mz"],
          "columns(target=False, sd=False) %r", logfile.columns(target=False, sd=False))
    for g in (False, True):
        check(logsetup.columns(g) == logfile.columns(g), "logsetup.columns(%r) %r", g, logsetup.columns(g))
        for c in logfile.columns(g):
            check(c == "target" or c in logfile.NUMERIC, "column %s not numeric", c)
