"""``dipcal.poses``: the one loader of fit, report and check-file (issue 8 §1, issue 9 items)."""

import os

import numpy as np
import pytest

from dipcal import poses
from dipcal.errors import DipcalError

HEAD = "# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\n# sensor: LSM9DS1\n"
COLS = "t_ms,pose,n,ax,ay,az,mx,my,mz,ax_sd,ay_sd,az_sd,mx_sd,my_sd,mz_sd\n"


def _rows(k, pose0=1, per=1):
    rng = np.random.default_rng(k)
    out = []
    for i in range(k * per):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        m = rng.normal(size=3)
        m *= 0.5 / np.linalg.norm(m)
        out.append("%d,%d,50,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,0.001,0.001,0.001,0.002,0.002,0.002\n"
                   % ((i * 100, pose0 + i // per) + tuple(a) + tuple(m)))
    return out


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_bytes(text.encode("utf-8") if isinstance(text, str) else text)
    return str(p)


def test_arrays_sources_and_groups_across_files(tmp_path):
    a = _write(tmp_path, "a.csv", HEAD + COLS + "".join(_rows(4, per=3)))
    b = _write(tmp_path, "b.csv", HEAD + COLS + "".join(_rows(2, per=2)))
    P = poses.load([a, b])
    assert P.accel.shape == (16, 3) and P.mag.shape == (16, 3) and P.sd_a.shape == (16, 3)
    assert P.n.shape == (16,) and P.units == ("g", "gauss") and P.formats == ["dipcal", "dipcal"]
    # pose 1 of a.csv and pose 1 of b.csv are different groups
    assert list(P.groups) == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 5, 5]
    assert list(P.file_index) == [0] * 12 + [1] * 4
    assert list(P.line[:2]) == [6, 7] and P.line[12] == 6
    assert P.where(12) == {"file": "b.csv", "line": 6, "pose": 1}
    assert P.label(3) == "a.csv:9 (pose 2)"
    assert P.meta["sensor"] == "LSM9DS1" and P.has_poses


def test_fast_and_line_by_line_paths_agree(tmp_path):
    rows = _rows(30)
    clean = _write(tmp_path, "clean.csv", HEAD + COLS + "".join(rows))
    # a comment, a blank line and a short line force the line-by-line reader
    messy = _write(tmp_path, "messy.csv", HEAD + COLS + "".join(rows[:10]) + "# moved the board\n\n"
                   + "1,2,3\n" + "".join(rows[10:]))
    P, Q = poses.load([clean]), poses.load([messy])
    assert np.array_equal(P.accel, Q.accel) and np.array_equal(P.sd_m, Q.sd_m) and np.array_equal(P.n, Q.n)
    assert list(Q.line[9:12]) == [15, 19, 20] and list(P.line[9:11]) == [15, 16]
    assert Q.warnings() == ["%s:18: expected 15 fields, got 3; line skipped" % messy]


def test_truncated_last_line_is_dropped_as_the_shared_reader_does(tmp_path):
    text = HEAD + COLS + "".join(_rows(5))
    p = _write(tmp_path, "cut.csv", text.rstrip("\n"))
    P = poses.load([p])
    assert len(P) == 4 and "last line has no end of line" in P.warnings()[0]


def test_failed_reads_are_dropped_and_named(tmp_path):
    rows = _rows(10)
    rows[3] = "300,4,50,0,0,0,0.2,0.1,-0.4,0.001,0.001,0.001,0.002,0.002,0.002\n"
    rows[5] = "500,6,50,1e-300,0,0,0.2,0.1,-0.4,0.001,0.001,0.001,0.002,0.002,0.002\n"
    rows[7] = "700,8,50,0.1,0,1,0,0,0,0.001,0.001,0.001,0.002,0.002,0.002\n"
    p = _write(tmp_path, "z.csv", HEAD + COLS + "".join(rows))
    P = poses.load([p])
    assert len(P) == 7 and 9 not in P.line and 11 not in P.line and 13 not in P.line
    w = P.warnings()
    assert w[0] == "%s:9: accelerometer reads 0, 0, 0 (a failed sensor read?); row dropped" % p
    assert "z.csv:11: accelerometer magnitude is under" in w[1] and "z.csv:13: magnetometer reads 0" in w[2]


def test_all_zero_magnetometer_is_one_clear_error(tmp_path):
    rows = "".join("%d,%d,50,0,0,1,0,0,0,0.001,0.001,0.001,0.002,0.002,0.002\n" % (i, i) for i in range(12))
    with pytest.raises(DipcalError) as e:
        poses.load([_write(tmp_path, "m.csv", HEAD + COLS + rows)])
    assert "the magnetometer reads zero in" in str(e.value) and "is it connected and enabled?" in str(e.value)


@pytest.mark.parametrize("value", ["abc", "", "0x10", "2 g", "nan", "inf", "0", "-4", "1_6"])
def test_non_numeric_sensor_metadata_is_refused_by_line(tmp_path, value):
    p = _write(tmp_path, "meta.csv", "# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\n"
               "# accel_range_g: %s\n" % value + COLS + "".join(_rows(3)))
    with pytest.raises(DipcalError) as e:
        poses.load([p])
    assert ("meta.csv:4: accel_range_g is %r, not a positive number" % value) in str(e.value)


def test_numeric_metadata_becomes_numbers(tmp_path):
    p = _write(tmp_path, "meta.csv", HEAD + "# accel_range_g: 16\n# mag_odr_hz: 80.5\n" + COLS + "".join(_rows(3)))
    P = poses.load([p])
    assert P.meta["accel_range_g"] == 16 and isinstance(P.meta["accel_range_g"], int)
    assert P.meta["mag_odr_hz"] == 80.5


@pytest.mark.parametrize("ver", ["0", "-1"])
def test_format_version_zero_or_negative_is_refused(tmp_path, ver):
    p = _write(tmp_path, "v.csv", "# dipcal-log %s\n" % ver + COLS + "".join(_rows(3)))
    with pytest.raises(DipcalError) as e:
        poses.load([p])
    assert "v.csv:1: log format version %s does not exist" % ver in str(e.value)


@pytest.mark.parametrize("col,value,why", [("n", "-3", "it must be at least 1"), ("n", "0", "at least 1"),
                                           ("n", "1e308", "at most"), ("mx_sd", "-0.1", "0 or more"),
                                           ("ax_sd", "1e308", "at most"), ("pose", "2.5", "whole number")])
def test_negative_or_absurd_n_sd_and_pose_are_refused(tmp_path, col, value, why):
    rows = _rows(5)
    names = COLS.strip().split(",")
    fields = rows[2].strip().split(",")
    fields[names.index(col)] = value
    rows[2] = ",".join(fields) + "\n"
    with pytest.raises(DipcalError) as e:
        poses.load([_write(tmp_path, "n.csv", HEAD + COLS + "".join(rows))])
    assert "n.csv:8: %s is" % col in str(e.value) and why in str(e.value)


def test_counts_label_on_g_data_is_refused(tmp_path):
    head = "# dipcal-log 1\n# accel_unit: counts\n# mag_unit: counts\n"
    with pytest.raises(DipcalError) as e:
        poses.load([_write(tmp_path, "c.csv", head + COLS + "".join(_rows(5)))])
    assert "says accel_unit counts, but the accelerometer reads about" in str(e.value)


def test_the_same_log_twice_is_refused(tmp_path):
    a = _write(tmp_path, "a.csv", HEAD + COLS + "".join(_rows(4)))
    os.symlink(a, str(tmp_path / "link.csv"))
    for other in (a, str(tmp_path / "link.csv"), os.path.join(str(tmp_path), ".", "a.csv")):
        with pytest.raises(DipcalError) as e:
            poses.load([a, other])
        assert "are the same log; give each log once" in str(e.value)


def test_logs_of_different_settings_are_refused(tmp_path):
    a = _write(tmp_path, "a.csv", HEAD + "# accel_range_g: 16\n" + COLS + "".join(_rows(4)))
    b = _write(tmp_path, "b.csv", HEAD + "# accel_range_g: 8\n" + COLS + "".join(_rows(4)))
    with pytest.raises(DipcalError) as e:
        poses.load([a, b])
    assert "b.csv has accel_range_g 8 but" in str(e.value)


@pytest.mark.parametrize("data,why", [(b"", "empty log"), (b"\x00" * 100, "NUL bytes"),
                                      (b"\xff" * 100, "not UTF-8 text"), (b"1,2," * 3000, "longer than 4096"),
                                      (b"# dipcal-log 1\nax,ay,az,mx,my,mz\n" + b"9" * 5000 + b"\n", "x.csv:3: line of 5000 bytes")])
def test_not_a_log(tmp_path, data, why):
    with pytest.raises(DipcalError) as e:
        poses.load([_write(tmp_path, "x.csv", data)])
    assert why in str(e.value) and "x.csv" in str(e.value)


def test_dev_zero_and_a_folder_are_refused_quickly(tmp_path):
    with pytest.raises(DipcalError) as e:
        poses.load(["/dev/zero"])
    assert "/dev/zero: binary data (NUL bytes)" in str(e.value)
    with pytest.raises(DipcalError) as e:
        poses.load([str(tmp_path)])
    assert "is a folder" in str(e.value)


def test_size_limit_is_stated(tmp_path, monkeypatch):
    monkeypatch.setattr(poses, "MAX_LOG_BYTES", 1000)
    p = _write(tmp_path, "big.csv", HEAD + COLS + "".join(_rows(20)))
    with pytest.raises(DipcalError) as e:
        poses.load([p])
    assert "larger than a log can be here (limit" in str(e.value)


def test_describe_outlier_reads_both_record_shapes():
    assert poses.describe_outlier({"file": "a.csv", "line": 7, "pose": 3, "reason": "r", "row": 2}) == \
        "a.csv:7 (pose 3): r"
    assert poses.describe_outlier({"file": "a.csv", "line": 7, "pose": None, "reason": "r"}) == "a.csv:7: r"
    assert poses.describe_outlier({"where": "a.csv:7 (pose 3)", "reason": "r"}) == "a.csv:7 (pose 3): r"


def test_bench_io_runs():
    """tools/bench_io.py still runs (its numbers are quoted in docs/io.md; nothing is timed here)."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run([sys.executable, "tools/bench_io.py", "--sizes", "2000,4000"], cwd=root,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "load average" in r.stdout and "growth 2000 -> 4000 rows (x2)" in r.stdout
    assert r.stdout.count("verdict:") == 2
