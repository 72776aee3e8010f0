"""The benchmark scripts still run (their numbers are quoted in the README; nothing is timed here)."""

import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
BIN = os.path.dirname(sys.executable)


def _run(cmd):
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_bench_apply_runs_in_micropython():
    r = _run([sys.executable, "tools/bench_apply.py", "--n", "500", "--mpy", "--heap", "64K"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "mpy-cross -O3 bytecode" in r.stdout
    for op in ("apply \\(f, b\\)", "apply \\+ heading", "apply \\+ check\\(\\)"):
        assert re.search(op + r"\s+[\d.]+\s+[\d.]+\n", r.stdout), (op, r.stdout)


def test_bench_apply_help_and_bad_options_run_nothing():
    r = _run([sys.executable, "tools/bench_apply.py", "--help"])
    assert r.returncode == 0 and "--heap SIZE" in r.stdout and "us/sample" not in r.stdout, r.stdout
    r = _run([sys.executable, "tools/bench_apply.py", "--n", "ten"])
    assert r.returncode == 2 and "--n: 'ten' is not a whole number" in r.stderr and not r.stdout
    r = _run([os.path.join(BIN, "micropython"), "tools/bench_apply.py", "--nope"])
    assert r.returncode == 2 and "unrecognized or incomplete argument --nope" in r.stdout


def test_bench_sensor_measures_each_module():
    r = _run([sys.executable, "tools/bench_sensor.py", "--no-wasm"])
    assert r.returncode == 0, r.stdout + r.stderr
    for mod in ("lsm9ds1reg", "sensors", "drivers", "cpbus", "main_log"):
        assert re.search(r"dipcal_device\.%s\s+\d+\s" % mod, r.stdout + " "), (mod, r.stdout)
    assert "LSM9DS1(bus) on the simulated bus, unix:" in r.stdout


def test_bench_logger_runs_a_whole_session():
    r = _run([os.path.join(BIN, "micropython"), "-X", "heapsize=512K", "tools/bench_logger.py"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "guided 12-pose session (dipcal lsm9ds1reg reader, moves poll): complete, 12 poses" in r.stdout
    assert "guided 12-pose session (dipcal lsm9ds1reg reader, FIFO at 119 Hz, moves fifo): complete, 12 poses" in r.stdout
    for mode in ("off", "poll", "fifo"):
        assert "window 1.0 s (50 samples), moves %s: median" % mode in r.stdout


def test_bench_broad_help_and_bad_options_run_nothing(tmp_path):
    # (its run on a real trial is in test_broad_dev.py, beside the data it needs)
    r = _run([sys.executable, "tools/bench_broad.py", "--help"])
    assert r.returncode == 0 and "--data DATA" in r.stdout and "| trial |" not in r.stdout, r.stdout
    r = _run([sys.executable, "tools/bench_broad.py", "--data", str(tmp_path)])
    assert r.returncode == 2 and "no broad-dev data at %s (no score.py there): give --data DIR" % tmp_path in r.stderr
    assert not r.stdout
    (tmp_path / "score.py").write_text("")
    (tmp_path / "24.raw.csv").write_text("")
    r = _run([sys.executable, "tools/bench_broad.py", "--data", str(tmp_path), "--forms", "raw,half"])
    assert r.returncode == 2 and "--forms 'raw,half': use raw, full or raw,full" in r.stderr and not r.stdout
    r = _run([sys.executable, "tools/bench_broad.py", "--data", str(tmp_path), "--trials", "24,99"])
    assert r.returncode == 2 and "--trials: no trial 99 in %s (there: 24)" % tmp_path in r.stderr and not r.stdout


def test_bench_gyro_poses_runs_and_refuses_bad_options():
    r = _run([sys.executable, "tools/bench_gyro_poses.py", "--seeds", "2", "--plans", "12"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert re.search(r"\| 12 \| truth \| 2/2 \| 11 \| [\d.]+ \([\d.]+\) \| [\d.]+ \|", r.stdout), r.stdout
    assert "| 12 | dipcal | 2/2 | 11 |" in r.stdout and "plan 12: 11 moves turn" in r.stdout
    r = _run([sys.executable, "tools/bench_gyro_poses.py", "--plans", "12,36"])
    assert r.returncode == 2 and "--plans a list of 12 and 24" in r.stderr and not r.stdout
