"""`dipcal record` against the simulated board: streaming, Ctrl-C keeps the poses, refusals.

The board runs on simulated time (tests/host/conftest.py); a hand that shows only the first
``poses`` targets and then keeps the board shaking makes "what was recorded when the host
acted" exact, however fast the board runs."""

import os
import signal
import subprocess
import time

import pytest

from conftest import DIPCAL, run_dipcal
from dipcal import simulate
from dipcal.simboard import SimBoard
from dipcal_model import logfile


@pytest.fixture
def simboard(tmp_path, request):
    """A simulated board whose hand shows ``request.param`` poses (all when not parametrized)."""
    b = SimBoard(str(tmp_path / "sim"), simulate.make_truth(3, accel_range_g=4, mag_range_gauss=4),
                 plan="12", hold_ms=1300, move_ms=300, first_hold_ms=1500, poses=getattr(request, "param", None))
    b.start()
    yield b
    b.stop()


def _install(simboard):
    r = run_dipcal("install", "--port", simboard.port)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr


@pytest.mark.parametrize("simboard", [3], indirect=True)
def test_ctrl_c_stops_the_session_and_keeps_the_poses(simboard, tmp_path):
    _install(simboard)
    out = tmp_path / "log.csv"
    p = subprocess.Popen([DIPCAL, "record", "--port", simboard.port, "-o", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            seen.append(line)
            if "3/12 poses" in line:
                break
        assert "3/12 poses" in seen[-1], "".join(seen)
        p.send_signal(signal.SIGINT)
        rest, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err  # interrupted, as a shell expects, but the poses are saved
    assert "stopping the board's session" in rest and "(stopped)" in rest
    with open(out) as fh:
        log = logfile.parse(fh, str(out))
    assert len(log.rows) == 3
    assert not os.path.exists(str(out) + ".part")
    # The board kept its own copy, with the same poses.
    with open(os.path.join(simboard.flash, "dipcal_log.csv")) as fh:
        board_log = logfile.parse(fh, "board")
    assert board_log.rows == log.rows


@pytest.mark.parametrize("simboard", [2], indirect=True)
def test_record_keeps_the_poses_when_the_port_goes_away(simboard, tmp_path):
    _install(simboard)
    out = tmp_path / "log.csv"
    p = subprocess.Popen([DIPCAL, "record", "--port", simboard.port, "-o", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and "2/12 poses" not in p.stdout.readline():
            pass
        simboard.pty.pull_cable()
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1
    assert "lost the board" in err and "poses received are saved in" in err, err
    with open(out) as fh:
        assert len(logfile.parse(fh, str(out)).rows) == 2
    assert not os.path.exists(str(out) + ".part")


def test_record_checks_the_output_folder_first(tmp_path):
    r = run_dipcal("record", "--port", "/dev/null", "-o", tmp_path / "nowhere" / "x.csv")
    assert r.returncode == 1 and "no folder" in r.stderr and "Traceback" not in r.stderr


def test_record_refuses_to_overwrite_and_needs_the_package(simboard, tmp_path):
    out = tmp_path / "mine.csv"
    out.write_text("keep me\n")
    r = run_dipcal("record", "--port", simboard.port, "-o", out)
    assert r.returncode == 1 and "exists" in r.stderr and out.read_text() == "keep me\n"
    r = run_dipcal("record", "--port", simboard.port, "-o", tmp_path / "new.csv")
    assert r.returncode == 1 and "run `dipcal install`" in r.stderr
    assert r.stderr.count("\n") == 1
    assert not (tmp_path / "new.csv").exists()


def _start_then(simboard, out, event, act, force=True):
    """Run `dipcal record` to ``out``, call ``act`` once stdout shows ``event``; (rc, out, err)."""
    args = [DIPCAL, "record", "--port", simboard.port, "-o", str(out)] + (["--force"] if force else [])
    p = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = p.stdout.readline()
            seen.append(line)
            if event in line or not line:
                break
        assert event in seen[-1], "".join(seen)
        act(p)
        rest, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    return p.returncode, "".join(seen) + rest, err


@pytest.mark.parametrize("simboard", [0], indirect=True)
@pytest.mark.parametrize("how", ["ctrl-c", "cable"])
def test_record_force_keeps_the_old_log_until_a_pose_arrives(simboard, tmp_path, how):
    """Issue 9 item 3: Ctrl-C or a pulled cable before the first pose leaves EXISTING as it was
    (Ctrl-C exits 130, the cable 1), and no .part file is left."""
    _install(simboard)
    out = tmp_path / "old.csv"
    out.write_text("# my earlier session\n")
    if how == "ctrl-c":
        # at the first prompt: the board's logger runs (and reads its `q`); its hand shows no pose
        rc, text, err = _start_then(simboard, out, "pose 1/12", lambda p: p.send_signal(signal.SIGINT))
        assert rc == 130, err
        assert "old.csv is unchanged" in text + err
    else:
        rc, text, err = _start_then(simboard, out, "pose 1/12", lambda p: simboard.pty.pull_cable())
        assert rc == 1, err
        assert len(err.strip().splitlines()) == 1 and "old.csv is unchanged" in err, err
    assert "Traceback" not in err
    assert out.read_text() == "# my earlier session\n"
    assert not os.path.exists(str(out) + ".part")
