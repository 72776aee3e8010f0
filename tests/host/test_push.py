"""`dipcal push`: validated, settings-checked, atomic, verified on the board (real mpremote)."""

import json
import os

import pytest

from conftest import run_dipcal
from board_pty import BoardPty
from dipcal_model import calfile
from _calfixtures import example_cal


def _write_cal(path, **changes):
    cal = example_cal()
    for k, v in changes.items():
        if k == "sensor":
            cal["sensor"].update(v)
        else:
            cal[k] = v
    text = calfile.dumps(calfile.validate(cal))
    path.write_text(text)
    return text


def _board_json(folder, settings):
    """What main_log.run() records on a board (dipcal_device.config)."""
    with open(os.path.join(folder, "dipcal_board.json"), "w") as fh:
        json.dump({"format": "dipcal-board", "version": 1, "open": {"i2c_id": 0},
                   "settings": settings}, fh)


@pytest.fixture
def installed(board):
    r = run_dipcal("install", "--port", board.port)
    assert r.returncode == 0, r.stderr
    return board


def _board_file(board, name="calibration.json"):
    p = os.path.join(board.flash, name)
    if not os.path.exists(p):
        return None
    with open(p) as fh:
        return fh.read()


def test_push_writes_verifies_and_self_checks(installed, tmp_path):
    text = _write_cal(tmp_path / "cal.json")
    r = run_dipcal("push", tmp_path / "cal.json", "--port", installed.port)
    assert r.returncode == 0, r.stderr
    assert _board_file(installed) == text
    assert _board_file(installed, "calibration.json.tmp") is None
    assert "read back and verified" in r.stdout
    assert "calibration.json loads on the board (fitted dip 54.60 deg)" in r.stdout
    assert "no recorded sensor settings" in r.stdout


def test_push_sends_the_board_copy_without_solver_records(installed, tmp_path):
    cal = example_cal()
    cal["solver"] = {"method": "paper", "cost_history": [1.0 / (k + 1) for k in range(500)]}
    cal["quality"] = {"verdict": "good", "heading_error_deg": 0.1, "std_errors": {"x": [[0.1] * 3] * 3}}
    (tmp_path / "big.json").write_text(calfile.dumps(calfile.validate(cal)))
    r = run_dipcal("push", tmp_path / "big.json", "--port", installed.port)
    assert r.returncode == 0, r.stderr
    on_board = calfile.loads(_board_file(installed))
    assert on_board["solver"] == {"method": "paper"}
    assert on_board["quality"] == {"verdict": "good", "heading_error_deg": 0.1}
    assert on_board["accel"] == calfile.validate(cal)["accel"]
    assert len(_board_file(installed)) < 2000


def test_push_refuses_odd_remote_names(installed, tmp_path):
    _write_cal(tmp_path / "cal.json")
    for remote in ("lib", "main.py", "lib/cal.json"):
        r = run_dipcal("push", tmp_path / "cal.json", "--port", installed.port, "--remote", remote)
        assert r.returncode == 1 and "ending in .json" in r.stderr, remote
    assert os.path.isdir(os.path.join(installed.flash, "lib", "dipcal_device"))


def test_push_refuses_corrupt_and_foreign_files_before_writing(installed, tmp_path):
    old = _write_cal(tmp_path / "old.json")
    assert run_dipcal("push", tmp_path / "old.json", "--port", installed.port).returncode == 0
    bad = tmp_path / "corrupt.json"
    bad.write_text(old[: len(old) // 2])
    r = run_dipcal("push", bad, "--port", installed.port)
    assert r.returncode == 1 and "not valid JSON" in r.stderr and str(bad) in r.stderr
    foreign = tmp_path / "motioncal.json"
    foreign.write_text(json.dumps({"hard_iron": [1, 2, 3], "soft_iron": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}))
    r = run_dipcal("push", foreign, "--port", installed.port)
    assert r.returncode == 1 and "not a dipcal calibration" in r.stderr
    assert _board_file(installed) == old
    assert _board_file(installed, "calibration.json.tmp") is None


def test_push_refuses_other_sensor_settings(installed, tmp_path):
    _board_json(installed.flash, {"sensor": "LSM9DS1", "accel_range_g": 16, "mag_range_gauss": 4,
                                  "accel_unit": "g", "mag_unit": "gauss", "mag_odr_hz": 40})
    _write_cal(tmp_path / "cal.json", sensor={"mag_odr_hz": 80})
    r = run_dipcal("push", tmp_path / "cal.json", "--port", installed.port)
    assert r.returncode == 1
    assert "accel_range_g is 2 in the calibration but 16 on the board" in r.stderr
    assert r.stderr.count("\n") == 1
    assert _board_file(installed) is None and _board_file(installed, "calibration.json.tmp") is None
    # Same ranges, other data rate: pushed with a warning.
    _write_cal(tmp_path / "ok.json", sensor={"accel_range_g": 16, "mag_odr_hz": 80})
    r = run_dipcal("push", tmp_path / "ok.json", "--port", installed.port)
    assert r.returncode == 0, r.stderr
    assert "warning: mag_odr_hz is 80 in the calibration but 40 on the board" in r.stdout


def test_push_settings_from_the_log_header(installed, tmp_path):
    with open(os.path.join(installed.flash, "dipcal_log.csv"), "w") as fh:
        fh.write("# dipcal-log 1\n# sensor: LSM9DS1\n# accel_unit: m/s2\n# mag_unit: gauss\n"
                 "ax,ay,az,mx,my,mz\n0,0,9.8,0.2,0,-0.4\n")
    _write_cal(tmp_path / "cal.json")
    r = run_dipcal("push", tmp_path / "cal.json", "--port", installed.port)
    assert r.returncode == 1 and "accel_unit is g in the calibration but m/s2 on the board" in r.stderr


def test_cable_pulled_mid_push_keeps_the_previous_calibration(tmp_path):
    flash = tmp_path / "flash"
    cal_old = tmp_path / "old.json"
    old = _write_cal(cal_old)
    _write_cal(tmp_path / "new.json", inclination_deg=10.0)
    with BoardPty(str(flash)) as port:
        assert run_dipcal("install", "--port", port).returncode == 0
        assert run_dipcal("push", cal_old, "--port", port).returncode == 0
    b = BoardPty(str(flash))
    b.start()
    try:
        # 600 bytes into writing the temporary file: part of it has reached the board.
        b.cut_after(600, after=b"calibration.json.tmp")
        r = run_dipcal("push", tmp_path / "new.json", "--port", b.port, timeout=60)
        assert b.cut_done.is_set()
    finally:
        b.stop()
    assert r.returncode != 0
    assert "lost the board" in r.stderr and "the previous calibration.json is untouched" in r.stderr
    assert (flash / "calibration.json").read_text() == old
    # The cut came while the temporary file was being written: it is there, and partial.
    partial = (flash / "calibration.json.tmp").read_text()
    assert 0 < len(partial) < len((tmp_path / "new.json").read_text())
    # After the 'reboot' the old file still loads on the board, and a new push succeeds.
    with BoardPty(str(flash)) as port:
        r = run_dipcal("push", tmp_path / "new.json", "--port", port)
        assert r.returncode == 0, r.stderr
        assert "fitted dip 10.00 deg" in r.stdout
    assert json.loads((flash / "calibration.json").read_text())["inclination_deg"] == 10.0


def test_push_to_circuitpy_drive(tmp_path):
    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    old = _write_cal(drive / "calibration.json", inclination_deg=40.0)
    text = _write_cal(tmp_path / "cal.json")
    _board_json(drive, {"sensor": "LSM9DS1", "mag_range_gauss": 8})
    r = run_dipcal("push", tmp_path / "cal.json", "--circuitpy", drive)
    assert r.returncode == 1 and "mag_range_gauss is 4 in the calibration but 8" in r.stderr
    assert (drive / "calibration.json").read_text() == old
    _board_json(drive, {"sensor": "LSM9DS1", "mag_range_gauss": 4})
    r = run_dipcal("push", tmp_path / "cal.json", "--circuitpy", drive)
    assert r.returncode == 0, r.stderr
    assert (drive / "calibration.json").read_text() == text
    assert not (drive / "calibration.json.tmp").exists()


@pytest.mark.parametrize("content", ['{"format": "dipcal-board", "version": 1, "open": {}, "settings": [1, 2]}',
                                     '{"format": "dipcal-board", "vers', '\xff\xfe'])
def test_push_refuses_a_damaged_board_file(installed, tmp_path, content):
    """Issue 9 item 7: settings a list, or a corrupt dipcal_board.json: refused with the reason
    and the fix (not 'missing', no traceback); nothing is written."""
    with open(os.path.join(installed.flash, "dipcal_board.json"), "w", encoding="latin-1") as fh:
        fh.write(content)
    _write_cal(tmp_path / "cal.json")
    r = run_dipcal("push", tmp_path / "cal.json", "--port", installed.port)
    assert r.returncode == 1, r.stdout + r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr
    assert "dipcal_board.json" in r.stderr and "run the logger again" in r.stderr
    assert "no dipcal_board.json or log" not in r.stdout
    assert _board_file(installed) is None and _board_file(installed, "calibration.json.tmp") is None


@pytest.mark.parametrize("content", ['{"format": "dipcal-board", "version": 1, "open": {}, "settings": [1, 2]}',
                                     '[1, 2]', '{"format": "dipcal-board", "vers'])
def test_push_circuitpy_refuses_a_damaged_board_file(tmp_path, content):
    drive = tmp_path / "CIRCUITPY"
    drive.mkdir()
    (drive / "dipcal_board.json").write_text(content)
    _write_cal(tmp_path / "cal.json")
    r = run_dipcal("push", tmp_path / "cal.json", "--circuitpy", drive)
    assert r.returncode == 1 and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "not a readable dipcal board file" in r.stderr and "Traceback" not in r.stderr
    assert not (drive / "calibration.json").exists()
