"""The README's main command, end to end on the simulated board (real mpremote transport,
real MicroPython running the device code, real solver)."""

import json
import re

from conftest import run_dipcal
from dipcal_model import calfile, logfile


def test_demo_calibrates_the_simulated_board(tmp_path):
    folder = tmp_path / "demo"
    r = run_dipcal("demo", "--dir", folder, timeout=240)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    last = r.stdout.strip().splitlines()[-1]
    m = re.fullmatch(r"heading error after calibration: (\d+\.\d\d) deg RMS", last)
    assert m, last
    after = float(m.group(1))
    assert after < 0.5
    before = float(re.search(r"heading error before calibration: (\d+\.\d\d) deg RMS", r.stdout).group(1))
    assert before > 10 * after  # the raw sensor is far off; the calibration is what fixed it
    summary = json.loads((folder / "summary.json").read_text())
    assert abs(summary["heading_rms_after_deg"] - after) < 0.006
    # Every step left its file: the log from the board, the calibration, the report.
    with open(folder / "poses.csv") as fh:
        log = logfile.parse(fh, "poses.csv")
    assert len(log.rows) == 12 and log.meta["sensor"] == "LSM9DS1" and not log.problems
    assert log.meta["driver"] == "dipcal lsm9ds1reg"   # the own reader: no driver on the board
    for name in ("index.html", "accel_norm.png", "mag_norm.png", "dip.png", "coverage.png", "residuals.png"):
        assert (folder / "report" / name).stat().st_size > 0, name
    # The board holds exactly the fitted calibration (less the solver's records), and its
    # self-check ran on it.
    local = calfile.loads((folder / "calibration.json").read_text())
    assert (folder / "board-flash" / "calibration.json").read_text() == calfile.dumps(calfile.board_copy(local))
    check = re.search(r"\|f\| = ([\d.]+)\s+\|m\| = ([\d.]+)", r.stdout)
    assert check and abs(float(check.group(1)) - 1) < 0.01 and abs(float(check.group(2)) - 1) < 0.01
    assert "no driver to install" in r.stdout and "12/12 poses" in r.stdout
    assert "misalignment R  fit" in r.stdout and "mag   h (gauss)  fit" in r.stdout


def test_demo_refuses_a_folder_in_use(tmp_path):
    (tmp_path / "keep.txt").write_text("mine")
    r = run_dipcal("demo", "--dir", tmp_path)
    assert r.returncode == 1 and "not empty" in r.stderr
    assert (tmp_path / "keep.txt").read_text() == "mine"
