"""The Arduino example sketch builds with Debian's Arduino toolchain (arduino-mk, arduino-core-avr,
gcc-avr) against a header exported from a real fit."""

import os
import re
import shutil
import subprocess

import pytest

from conftest import ROOT, run_dipcal
from dipcal_model import calfile

ARDUINO_MK = "/usr/share/arduino/Arduino.mk"


def test_arduino_sketch_builds_for_an_uno(tmp_path):
    if not os.path.exists(ARDUINO_MK) or shutil.which("avr-gcc") is None:
        pytest.skip("no Arduino toolchain (apt-get install arduino-mk arduino-core-avr; "
                    "tools/dev.py test does this when root)")
    r = run_dipcal("simulate", "-o", tmp_path / "log.csv", "--truth", tmp_path / "t.json", "--poses", "12")
    assert r.returncode == 0, r.stderr
    r = run_dipcal("fit", tmp_path / "log.csv", "-o", tmp_path / "cal.json", "--dip", "60")
    assert r.returncode == 0, r.stderr
    sketch = tmp_path / "arduino_lsm9ds1"
    shutil.copytree(os.path.join(ROOT, "examples", "arduino_lsm9ds1"), sketch)
    r = run_dipcal("export", tmp_path / "cal.json", "--to", "c", "-o", sketch / "dipcal_calibration.h")
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["make"], cwd=sketch, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    hexes = [p for p in (sketch / "build-uno").glob("*.hex")]
    assert hexes and hexes[0].stat().st_size > 1000, list((sketch / "build-uno").iterdir())
    assert "Program:" in r.stdout
    # with a gyro calibration: the sketch reads the gyro and prints its calibrated rate
    cal = calfile.loads((tmp_path / "cal.json").read_text(), "cal.json")
    cal["gyro"] = {"T": [[1.02, 0.01, 0.0], [0.0, 0.99, 0.005], [0.0, -0.004, 1.01]], "h": [1.2, -2.3, 0.7]}
    cal["units"]["gyro"] = "dps"
    cal["sensor"] = dict(cal["sensor"], gyro_range_dps=cal["sensor"].get("gyro_range_dps", 245))
    (tmp_path / "cal_gyro.json").write_text(calfile.dumps(calfile.validate(cal)))
    r = run_dipcal("export", tmp_path / "cal_gyro.json", "--to", "c", "-o", sketch / "dipcal_calibration.h", "--force")
    assert r.returncode == 0, r.stderr
    assert "#define DIPCAL_HAS_GYRO 1" in (sketch / "dipcal_calibration.h").read_text()
    shutil.rmtree(sketch / "build-uno")
    r = subprocess.run(["make"], cwd=sketch, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    size = re.search(r"Program:\s+(\d+) bytes", r.stdout)
    assert size and int(size.group(1)) > 1000, r.stdout[-2000:]
    print("Uno build with the gyro: " + " ".join(ln.strip() for ln in r.stdout.splitlines()
                                                  if ln.strip().startswith(("Program:", "Data:"))))
    # the sketch refuses to build without the exported header, saying what to do
    os.remove(sketch / "dipcal_calibration.h")
    shutil.rmtree(sketch / "build-uno")
    r = subprocess.run(["make"], cwd=sketch, capture_output=True, text=True, timeout=600)
    assert r.returncode != 0 and "dipcal_calibration.h" in (r.stdout + r.stderr)
