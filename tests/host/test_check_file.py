"""`dipcal --version` and `dipcal check-file`: summaries and one-line errors."""

import json
import subprocess
import sys

from dipcal import __version__, cli
from dipcal_model import calfile
from _calfixtures import example_cal


def _run(*argv):
    return subprocess.run([sys.executable, "-m", "dipcal.cli", *argv], capture_output=True,
                          text=True, timeout=60)


def test_version():
    r = _run("--version")
    assert r.returncode == 0
    assert r.stdout.strip() == "dipcal %s" % __version__


def test_no_command_prints_help_with_every_command():
    r = _run()
    assert r.returncode == cli.EXIT_USAGE
    for name in cli.COMMANDS:
        assert name in r.stdout


def test_check_good_calibration(tmp_path):
    p = tmp_path / "cal.json"
    p.write_text(calfile.dumps(calfile.validate(example_cal())))
    r = _run("check-file", str(p))
    assert r.returncode == 0, r.stderr
    assert "dipcal-calibration v1" in r.stdout
    assert "(reflected axes)" in r.stdout
    assert "inclination 54.600 deg" in r.stdout


def test_check_bad_calibration_one_line(tmp_path):
    cal = example_cal()
    cal["R"][0][0] = 3.0
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(cal))
    r = _run("check-file", str(p))
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert str(p) in lines[0] and "R is not orthonormal" in lines[0] and "dipcal fit" in lines[0]
    assert "Traceback" not in r.stderr


def test_check_log_reports_bad_lines(tmp_path):
    p = tmp_path / "log.csv"
    p.write_text("# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\nax,ay,az,mx,my,mz\n"
                 "0,0,1,0.2,0,-0.4\n0,0,1\n")
    r = _run("check-file", str(p))
    assert r.returncode == 0, r.stderr
    assert "1 samples, accel g, mag gauss" in r.stdout
    assert "log.csv:6: expected 6 fields, got 3" in r.stdout


def test_check_several_files_counts_failures(tmp_path):
    good = tmp_path / "good.csv"
    good.write_text("0.01,0.02,0.99,0.2,0.1,0.4\n")
    bad = tmp_path / "bad.csv"
    bad.write_text("ax,ay\n")
    missing = tmp_path / "missing.json"
    r = _run("check-file", str(good), str(bad), str(missing))
    assert r.returncode == 1
    assert "headerless 6-column CSV, 1 samples, accel g (inferred), mag gauss (inferred)" in r.stdout
    assert "lacks column(s)" in r.stdout
    assert "missing.json: cannot read" in r.stdout
    assert "2 of 3 files are not valid" in r.stderr


def test_check_binary_file(tmp_path):
    p = tmp_path / "x.json"
    p.write_bytes(b"{\xff\xfe\x00")
    r = _run("check-file", str(p))
    assert r.returncode == 1 and "not UTF-8 text (byte 0xff at 1)" in r.stderr and "erased" not in r.stderr


def test_one_version_string():
    """The version is written once (dipcal_model.__version__); everything else takes it from there."""
    import importlib.metadata
    import os
    import re
    import dipcal_model
    import dipcal_device
    import dipcal
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with open(os.path.join(root, "pyproject.toml")) as fh:
        toml = fh.read()
    assert not re.search(r"^version\s*=\s*\"", toml, re.M), "pyproject.toml must not write the version"
    assert 'dynamic = ["version"]' in toml and 'version = {attr = "dipcal_model.__version__"}' in toml
    assert dipcal.__version__ is dipcal_model.__version__
    assert importlib.metadata.version("dipcal") == dipcal_model.__version__
    with open(os.path.join(root, "package.json")) as fh:
        assert json.load(fh)["version"] == dipcal_model.__version__
    # the board package must agree (it is installed next to dipcal_model on the board)
    assert dipcal_device.__version__ == dipcal_model.__version__
    for init in (("host", "dipcal"), ("device", "dipcal_device")):
        with open(os.path.join(root, *init, "__init__.py")) as fh:
            assert not re.search(r"__version__\s*=\s*['\"]", fh.read()), init


def test_check_file_reads_other_formats_like_fit(tmp_path):
    cap = tmp_path / "cap.txt"
    cap.write_text("Adafruit AHRS - IMU Calibration!\nRaw:10,-20,8190,0,0,0,212,-31,-398\n"
                   "Uni:0.01,-0.02,9.80,0.0,0.0,0.0,21.2,-3.1,-39.8\nRaw:8190,5,-3,1,1,1,150,300,-20\n")
    r = _run("check-file", str(cap))
    assert r.returncode == 0, r.stderr
    assert "MotionCal Raw: stream, 2 samples, accel g, mag uT, no pose column" in r.stdout
    nine = tmp_path / "nine.txt"
    nine.write_text("1 2 1000 0 0 0 200 0 -400\n1000 2 1 0 0 0 100 200 -400\n")
    r = _run("check-file", str(nine))
    assert r.returncode == 0 and "headerless 9-column CSV, 2 samples" in r.stdout, r.stdout + r.stderr
    r = _run("check-file", "--format", "dipcal", str(nine))
    assert r.returncode == 1 and "--format plain" in r.stderr and len(r.stderr.splitlines()) == 1


def test_main_prints_one_line_whatever_the_command_does(monkeypatch, capsys):
    """cli.main's guarantee: numpy warnings before an error are held back; a bug is one line."""
    import numpy as np
    from dipcal.commands import check_file
    from dipcal.errors import DipcalError

    def warns_then_fails(args):
        np.float64(1.0) / np.zeros(3)              # RuntimeWarning: divide by zero
        np.sqrt(-np.ones(2))                       # RuntimeWarning: invalid value
        raise DipcalError("x.csv: the reason and the fix")
    monkeypatch.setattr(check_file, "run", warns_then_fails)
    assert cli.main(["check-file", "x"]) == 1
    err = capsys.readouterr().err
    assert err == "dipcal check-file: error: x.csv: the reason and the fix\n"

    def bug(args):
        raise KeyError("oops")
    monkeypatch.setattr(check_file, "run", bug)
    assert cli.main(["check-file", "x"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error" in err and "KeyError" in err

    def ok_with_warning(args):
        np.float64(1.0) / np.zeros(3)
    monkeypatch.setattr(check_file, "run", ok_with_warning)
    assert cli.main(["check-file", "x"]) == 0
    assert capsys.readouterr().err == ""
