"""Logs from other tools (issue 11 §2): MotionCal ``Raw:`` serial captures and plain 6/9-column
streams, written here in those formats from simulated sessions, detected and fitted."""

import numpy as np
import pytest

from dipcal import cli, files, model_np, poses, simulate as S


def _session(tmp_path, units="g,gauss", seed=5):
    log, truth = tmp_path / "s.csv", tmp_path / "t.json"
    assert cli.main(["simulate", "-o", str(log), "--truth", str(truth), "--seed", str(seed),
                     "--units", units]) == 0
    return log, truth, poses.load([str(log)])


def _raw_lines(P, rng):
    """What Adafruit_AHRS examples/calibration prints: int(a_ms2 * 8192 / 9.8), int(dps * 16),
    int(uT * 10), truncated toward zero by C's int()."""
    a_ms2 = P.accel * 9.80665                     # the log is in g
    m_uT = P.mag * 100.0                          # ... and gauss
    ai = np.trunc(a_ms2 * 8192 / 9.8).astype(int)
    gi = rng.integers(-40, 40, (len(P), 3))
    mi = np.trunc(m_uT * 10).astype(int)
    out = ["Adafruit AHRS - IMU Calibration!", "Calibration filesys test", "Loaded existing calibration"]
    for k in range(len(P)):
        out.append("Raw:" + ",".join(str(v) for v in list(ai[k]) + list(gi[k]) + list(mi[k])))
        out.append("Uni:%.2f,%.2f,%.2f,0.0100,0.0000,-0.0100,%.2f,%.2f,%.2f" % (tuple(a_ms2[k]) + tuple(m_uT[k])))
        if k % 7 == 3:
            out.append("Cal1:0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,0.000,50.000")
    return "\r\n".join(out) + "\r\n"


def _headings(cal, Ya, Ym):
    F, B = model_np.apply(cal, Ya, Ym)
    return model_np.heading_deg(F, B), model_np.dip_deg(F, B)


def test_motioncal_raw_lines_detected_scaled_and_fitted(tmp_path, capsys):
    log, truth, P = _session(tmp_path)
    cap = tmp_path / "capture.txt"
    cap.write_text(_raw_lines(P, np.random.default_rng(1)))
    Q = poses.load([str(cap)])
    assert Q.formats == ["motioncal"] and Q.units == ("g", "uT") and len(Q) == len(P)
    assert (Q.groups == -1).all() and Q.where(0) == {"file": "capture.txt", "line": 4, "pose": None}
    # 8192 per g (the sketch divides by 9.8, not 9.80665) and 10 per uT, within one count
    assert np.allclose(Q.accel, P.accel * 9.80665 / 9.8, atol=1.5 / 8192)
    assert np.allclose(Q.mag, P.mag * 100, atol=0.15)
    ref, cal = tmp_path / "ref.json", tmp_path / "cal.json"
    assert cli.main(["fit", str(log), "-o", str(ref), "--dip", "54.9"]) == 0
    assert cli.main(["fit", str(cap), "-o", str(cal), "--sensor", "lsm9ds1", "--dip", "54.9"]) == 0
    out = capsys.readouterr().out
    assert "capture.txt: motioncal stream read as accel g, mag uT; no pose column" in out
    c = files.read_calibration(str(cal))
    assert c["units"] == {"accel": "g", "mag": "uT"}
    # gauge-free: both calibrations give the same heading and dip on the same poses
    h1, d1 = _headings(files.read_calibration(str(ref)), P.accel, P.mag)
    h2, d2 = _headings(c, Q.accel, Q.mag)
    dh = (h1 - h2 + 180) % 360 - 180
    assert np.sqrt(np.mean(dh ** 2)) < 0.5 and np.max(np.abs(d1 - d2)) < 0.5


def test_motioncal_copied_from_the_arduino_serial_monitor_with_timestamps(tmp_path):
    text = ("14:02:33.101 -> Adafruit AHRS - IMU Calibration!\n"
            "14:02:33.456 -> Raw:10,-20,8190,0,0,0,212,-31,-398\n"
            "14:02:33.457 -> Uni:0.01,-0.02,9.80,0.0,0.0,0.0,21.2,-3.1,-39.8\n"
            "14:02:33.470 -> Raw:8190,5,-3,1,1,1,150,300,-20\n")
    p = tmp_path / "monitor.txt"
    p.write_text(text)
    Q = poses.load([str(p)])
    assert Q.formats == ["motioncal"] and len(Q) == 2 and list(Q.line) == [2, 4]
    assert Q.mag[1, 1] == 30.0 and Q.accel[0, 2] == 8190 / 8192


def test_motioncal_uni_lines_when_there_is_no_raw(tmp_path):
    text = "\n".join("Uni:0.10,0.20,9.81,0.0,0.0,0.0,%d.5,-3.25,-40.0" % k for k in range(10)) + "\n"
    p = tmp_path / "uni.txt"
    p.write_text(text)
    Q = poses.load([str(p)])
    assert Q.units == ("m/s2", "uT") and len(Q) == 10 and Q.accel[0, 2] == 9.81 and Q.mag[3, 0] == 3.5


def test_motioncal_bad_lines_are_reported_by_line(tmp_path):
    p = tmp_path / "cap.txt"
    p.write_text("Raw:1,2,8192,0,0,0,200,0,-400\nRaw:1,2,8192,0,0\nRaw:1,2,x,0,0,0,200,0,-400\n"
                 "Raw:3,2,8190,0,0,0,201,0,-400\n")
    Q = poses.load([str(p)])
    assert len(Q) == 2 and list(Q.line) == [1, 4]
    w = "\n".join(Q.warnings())
    assert "cap.txt:2: expected 9 fields" in w and "cap.txt:3: 'x' is not an integer" in w


@pytest.mark.parametrize("sep", [",", " ", "\t", ";"])
def test_plain_nine_columns_any_separator(tmp_path, sep):
    log, truth, P = _session(tmp_path, units="counts")
    rng = np.random.default_rng(2)
    g = rng.integers(-30, 30, (len(P), 3))
    rows = np.column_stack((P.accel, g, P.mag))
    p = tmp_path / "stream.txt"
    p.write_text("".join(sep.join("%.10g" % v for v in r) + "\n" for r in rows))
    Q = poses.load([str(p)])
    assert Q.formats == ["plain"] and Q.columns[0] == list(poses.PLAIN9)
    assert np.array_equal(Q.accel, P.accel) and np.array_equal(Q.mag, P.mag) and (Q.groups == -1).all()
    assert Q.units == ("counts", "counts")
    if sep == ",":
        cal = tmp_path / "cal.json"
        assert cli.main(["fit", str(p), "-o", str(cal), "--sensor", "lsm9ds1"]) == 0
        ev = S.evaluate(files.read_calibration(str(cal)), files.read_calibration(str(truth)))
        assert ev["heading_rms_deg"] < 0.3


def test_plain_six_columns_with_unit_comments(tmp_path):
    p = tmp_path / "six.csv"
    p.write_text("# accel_unit: g\n# mag_unit: gauss\n0.01 0.02 1.0 0.2 0.0 -0.4\n1.0 0.0 0.01 0.1 0.2 -0.4\n")
    Q = poses.load([str(p)])
    assert Q.units == ("g", "gauss") and list(Q.line) == [3, 4] and Q.formats == ["plain"]


def test_detection_and_forcing(tmp_path):
    assert poses.detect(b"# dipcal-log 1\nax,ay,az,mx,my,mz\n") == "dipcal"
    assert poses.detect(b"hello\nRaw:1,2,3,4,5,6,7,8,9\n") == "motioncal"
    assert poses.detect(b"1 2 3 4 5 6 7 8 9\n") == "plain"
    assert poses.detect(b"1,2,3,4,5,6\n") == "plain"
    assert poses.detect(b"ax,ay,az,mx,my,mz\n1,2,3,4,5,6\n") == "dipcal"
    p = tmp_path / "cap.txt"
    p.write_text("Raw:1,2,8192,0,0,0,200,0,-400\n")
    with pytest.raises(poses.DipcalError) as e:
        poses.load([str(p)], fmt="dipcal")
    assert "cap.txt:1" in str(e.value)
    with pytest.raises(poses.DipcalError) as e:
        poses.load([str(p)], fmt="plain")
    assert "plain stream has 6 numeric columns" in str(e.value)
    q = tmp_path / "nine.csv"
    q.write_text("1,2,3,4,5,6,7,8,9\n")
    with pytest.raises(poses.DipcalError) as e:
        poses.load([str(q)], fmt="dipcal")
    assert "--format plain" in str(e.value)


@pytest.mark.parametrize("body", ["1,2,3,4,5,6\n", "1,2,3,4,5,6\n1,2,3\n"])   # fast and line-by-line path
def test_plain_stream_metadata_errors_name_the_right_line(tmp_path, body):
    p = tmp_path / "p.csv"
    p.write_text("# accel_unit: g\n# accel_range_g: x\n" + body)
    with pytest.raises(poses.DipcalError) as e:
        poses.load([str(p)])
    assert "p.csv:2: accel_range_g is 'x'" in str(e.value)
