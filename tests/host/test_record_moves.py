"""`dipcal record` and `dipcal pull` carry the gyro moves between poses (issue 15 item 1):
a whole session on the simulated board (MicroPython unix port behind a pty, simulated time),
its MOVE stream saved beside the recorded log, the board's moves file pulled beside the
pulled one."""

import json
import os
import subprocess
import sys

import pytest

from conftest import run_dipcal
from dipcal import simulate
from dipcal.simboard import SimBoard
from dipcal_model import logfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
# micropython-lib's lsm9ds1 driver (no FIFO access: the logger polls it), as test_real_driver
DRIVER = os.path.normpath(os.path.join(ROOT, "..", "shared", "thirdparty", "micropython-lib", "lsm9ds1",
                                       "lsm9ds1.py"))


@pytest.fixture
def simboard(tmp_path):
    b = SimBoard(str(tmp_path / "sim"), simulate.make_truth(3, accel_range_g=4, mag_range_gauss=4),
                 plan="12", hold_ms=1300, move_ms=400, first_hold_ms=1500)
    b.start()
    yield b
    b.stop()


def _read_moves(path):
    """(meta, rows [(t_ms, move, gx, gy, gz)], truncated moves) of a moves file."""
    with open(path, encoding="utf-8") as fh:
        lines = fh.read().splitlines()
    assert lines[0] == "# %s %d" % (logfile.MOVES_MARKER, logfile.MOVES_VERSION)
    meta = logfile.parse_meta(lines, path)
    body = [ln for ln in lines if not ln.startswith("#")]
    assert body[0] == ",".join(logfile.MOVES_COLUMNS)
    rows = []
    for ln in body[1:]:
        f = ln.split(",")
        rows.append((int(f[0]), int(f[1]), float(f[2]), float(f[3]), float(f[4])))
    cut = [int(ln.split()[2]) for ln in lines if ln.startswith("# move ") and ln.endswith(" truncated")]
    return meta, rows, cut


def _check_pairs(log_path, moves_path, source, complete=True):
    """Every move between consecutive poses has rows, in time order between its poses' t_ms."""
    with open(log_path, encoding="utf-8") as fh:
        log = logfile.parse(fh, log_path)
    meta, rows, cut = _read_moves(moves_path)
    assert meta["session"] == log.meta["session"] and log.meta["moves"] == "dipcal_log_moves.csv"
    assert meta["gyro_source"] == source and meta["gyro_unit"] == "dps"
    step = int(log.meta["sample_ms"])
    t = log.column("t_ms")
    by = {}
    for r in rows:
        by.setdefault(r[1], []).append(r[0])
    last = len(t) - 1 if complete else max(by)
    for k in range(1, last + 1):
        if k in cut:
            break
        ts = by.get(k)
        assert ts, "move %d has no rows (moves %s)" % (k, sorted(by))
        assert ts == sorted(ts) and t[k - 1] < ts[0] and ts[-1] == t[k], (k, ts[0], ts[-1], t[k - 1], t[k])
        span = t[k] - t[k - 1]
        if source == "poll":   # one sample a logger step: no step skipped
            assert len(ts) == span // step and float(meta["gyro_odr_hz"]) == 1000.0 / step
        else:                  # every sample the chip made: 119 a second, drained at each step
            assert abs(len(ts) - 0.119 * span) <= 3 and len(set(ts)) == span // step, (k, len(ts), span)
    return log, meta, rows, cut


@pytest.mark.parametrize("driver", [None, "lsm9ds1"])
def test_record_then_pull_carry_the_moves(simboard, tmp_path, driver):
    """dipcal's own reader drains the chip's FIFO (119 Hz); micropython-lib's driver is polled."""
    if driver:
        if not os.path.isfile(DRIVER):
            pytest.skip("micropython-lib's lsm9ds1 driver not found at %s" % DRIVER)
        mpremote = os.path.join(os.path.dirname(sys.executable), "mpremote")
        r = subprocess.run([mpremote, "connect", simboard.port, "fs", "mkdir", ":lib", "+",
                            "fs", "cp", DRIVER, ":lib/lsm9ds1.py"], capture_output=True, text=True, timeout=60)
        assert r.returncode == 0, r.stdout + r.stderr
    source = "poll" if driver else "fifo"
    r = run_dipcal("install", "--port", simboard.port)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr
    out = tmp_path / "rec.csv"
    r = run_dipcal("record", "--port", simboard.port, "-o", out, *(["--driver", driver] if driver else []),
                   timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    rec_moves = tmp_path / "rec_moves.csv"
    assert "saved %s: 12 poses (complete); moves: %s" % (out, rec_moves) in r.stdout
    assert not os.path.exists(str(rec_moves) + ".part")
    log, meta, rows, cut = _check_pairs(str(out), str(rec_moves), source)
    assert not cut and len(log.rows) == 12          # the stream is not bounded by the flash
    assert {r[1] for r in rows} == set(range(1, 12))  # the session ends at pose 12: no move 12
    # the board's own copy, pulled beside the pulled log
    got = tmp_path / "pulled.csv"
    r = run_dipcal("pull", "--port", simboard.port, "-o", got)
    assert r.returncode == 0, r.stderr
    got_moves = tmp_path / "pulled_moves.csv"
    assert "-> %s:" % got_moves in r.stdout and "gyro samples" in r.stdout
    plog, pmeta, prows, pcut = _check_pairs(str(got), str(got_moves), source, complete=False)
    assert plog.rows == log.rows and pmeta["session"] == meta["session"]
    # the board's file is the stream up to its flash budget
    assert prows == rows[:len(prows)] and (pcut or prows == rows)
    assert os.path.getsize(got_moves) <= 32768
    if source == "fifo":   # 119 rows a second pass the board's 32 KB within the session
        assert pcut == [max(r[1] for r in prows)]
    # the self-check after a push reopens the sensor as the session did
    with open(os.path.join(simboard.flash, "dipcal_board.json")) as fh:
        opened = json.load(fh)["open"]["sensor_kw"]
    assert opened == ({"driver": "lsm9ds1"} if driver else {"fifo": True})
    # again: the outputs exist, refused without --force, nothing changed
    before = got_moves.read_bytes()
    r = run_dipcal("pull", "--port", simboard.port, "-o", got)
    assert r.returncode == 1 and "exists" in r.stderr and got_moves.read_bytes() == before
    # a moves file of another session is not pulled as this log's
    flash_moves = os.path.join(simboard.flash, "dipcal_log_moves.csv")
    with open(flash_moves, "w") as fh:
        fh.write("# dipcal-moves 1\n# session: 00000000\nt_ms,move,gx,gy,gz\n1,1,0,0,0\n")
    other = tmp_path / "other.csv"
    r = run_dipcal("pull", "--port", simboard.port, "-o", other)
    assert r.returncode == 0 and other.exists() and not (tmp_path / "other_moves.csv").exists()
    assert "session 00000000's, the log is session %s's" % meta["session"] in r.stdout
    os.remove(flash_moves)
    r = run_dipcal("pull", "--port", simboard.port, "-o", tmp_path / "third.csv")
    assert r.returncode == 0 and "is not there: only the poses are pulled" in r.stdout
    # a log without moves pulled over one with them: the moves file left there is flagged
    with open(os.path.join(simboard.flash, "dipcal_log.csv"), "w") as fh:
        fh.write("# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\nax,ay,az,mx,my,mz\n0,0,1,0.2,0,-0.4\n"
                 "1,0,0,0.1,0.2,-0.4\n")
    r = run_dipcal("pull", "--port", simboard.port, "-o", got, "--force")
    assert r.returncode == 0 and "belongs to another log" in r.stdout and got_moves.read_bytes() == before
