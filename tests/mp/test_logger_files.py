"""Pose logger: files, streaming, power cut, bounds, LED, entry point (pytest and MicroPython unix port).

Same setup as test_logger.py (split so each module compiles in a small heap).

The sensor is dipcal's own reader (``dipcal_device.lsm9ds1reg``), as main_log builds it
when no driver is given.  Time is the simulator's fake clock: no test sleeps.
"""

import math
import os
import sys

import _simkit as sim
from dipcal_device import fs, logfiles, logger, logopen, plans, sensors
from dipcal_model import logfile
from _loggerkit import MICROPYTHON, _board, _reader, _session, _parse, _col, _check_means  # noqa: F401
from _mptest import check


def test_power_cut_truncated_then_append():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:7])
    sess, cap, chip, bus, clock = _session(motion)
    sess.run(max_ms=motion.duration_ms)
    path = sess.path
    with open(path) as fh:
        text = fh.read()
    check(text.endswith("\n"), "the log ends %r", text[-40:])
    cut = text[:len(text) - 25]  # power cut in the middle of the 7th row
    with open(path, "w") as fh:
        fh.write(cut)
    log = _parse(path)
    check(len(log.rows) == 6 and len(log.problems) == 1, (len(log.rows), log.problems))
    # continue the session later: the cut line is closed off, targets 1-6 stay done
    motion2 = sim.guided_motion(targets[6:])
    clock2, chip2, bus2 = _board(motion2, seed=2)
    cap2 = sim.Capture()
    sess2 = logger.Session(_reader(bus2), plan="12", path=path, append=True, clock=clock2, printer=cap2)
    res = sess2.run(max_ms=motion2.duration_ms + 3000)
    check(res["reason"] == "complete", (res, cap2.lines[-6:]))
    check(res["new_poses"] == 6 and res["poses"] == 12,
          "new_poses %r, poses %r", res["new_poses"], res["poses"])
    check(cap2.tagged("PROMPT")[0].startswith("pose 7/12"), cap2.tagged("PROMPT")[0])
    log = _parse(path)
    check(len(log.rows) == 12, (len(log.rows), log.problems))
    check(len(log.problems) == 1 and "skipped" in log.problems[0][1],
          "len(log.problems) %r, log.problems[0][1] %r", len(log.problems), log.problems[0][1])
    check([int(x) for x in log.column("pose")] == list(range(1, 13)),
          "pose column %r", log.column("pose"))


def test_flash_nearly_full_refused():
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(3000)
    d = sim.tmp_dir("full")

    def tiny(path):
        return (4096, 4096, 100, 2, 2, 0, 0, 0, 0, 255)   # 8 KB free

    sess, cap, chip, bus, clock = _session(motion, path=d + "/log.csv", statvfs=tiny)
    try:
        sess.run(max_ms=2000)
    except OSError as e:
        check("flash nearly full" in str(e), "str(e) %r", str(e))
    else:
        check(False, "started with 8 KB free")
    check(cap.tagged("ERROR") and "flash nearly full" in cap.tagged("ERROR")[0],
          "ERROR lines %r", cap.tagged("ERROR"))
    check("log.csv" not in os.listdir(d), "files %r", os.listdir(d))
    # out='auto' streams instead
    sess, cap, chip, bus, clock = _session(motion, plan="free", out="auto", path=d + "/log.csv",
                                           statvfs=tiny)
    res = sess.run(max_ms=2500)
    check([w for w in cap.tagged("WARN") if "streaming instead" in w],
          "no 'streaming instead' WARN in %r", cap.tagged("WARN"))
    check(res["poses"] == 1 and len(cap.tagged("LOG")) > 5, "poses %r", res["poses"])
    # out='both' (what `dipcal record` asks for) keeps streaming too, without the file
    sess, cap, chip, bus, clock = _session(motion, plan="free", out="both", path=d + "/log.csv",
                                           statvfs=tiny)
    res = sess.run(max_ms=2500)
    check([w for w in cap.tagged("WARN") if "streaming instead" in w],
          "no 'streaming instead' WARN in %r", cap.tagged("WARN"))
    check(res["poses"] == 1 and len(cap.tagged("LOG")) > 5, "poses %r", res["poses"])
    check("log.csv" not in os.listdir(d), "files %r", os.listdir(d))


def test_serial_stream_is_a_log():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:4])
    sess, cap, chip, bus, clock = _session(motion, out="serial")
    sess.run(max_ms=motion.duration_ms)
    lines = [x + "\n" for x in cap.tagged("LOG")]
    log = logfile.parse(lines, "stream")
    check(len(log.rows) == 4 and log.meta["format"] == "dipcal-log",
          "len(log.rows) %r, format %r", len(log.rows), log.meta["format"])
    check(not sim.tmp_dir("x") in sess.path and cap.tagged("DONE")[0].endswith("path=-"),
          "path %r, DONE %r", sess.path, cap.tagged("DONE"))
    try:
        os.stat(sess.path)
    except OSError:
        pass
    else:
        check(False, "out='serial' wrote a file")


def test_stop_early_keeps_poses():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets)
    clock, chip, bus = _board(motion)
    cap = sim.Capture()
    t_q = 3 * 4000 + 100  # after the third pose
    sess = logger.Session(_reader(bus), plan="12", path=sim.tmp_dir("stop") + "/log.csv", clock=clock,
                          printer=cap, console=sim.ScriptedConsole(clock, [(t_q, "q")]))
    res = sess.run()
    check(res["reason"] == "stopped" and res["poses"] == 3, res)
    check(len(_parse(sess.path).rows) == 3, "%d rows in the log", len(_parse(sess.path).rows))
    check([i for i in cap.tagged("INFO") if i.startswith("targets not taken: 4,5,")],
          "no 'targets not taken' INFO in %r", cap.tagged("INFO"))


def test_raw_samples_file():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:2])
    sess, cap, chip, bus, clock = _session(motion, raw=True)
    sess.run(max_ms=motion.duration_ms)
    raw = _parse(sess.raw_path)
    check(len(raw.rows) == 2 * sess.window_n,
          "len(raw.rows) %r, 2 * sess.window_n %r", len(raw.rows), 2 * sess.window_n)
    check(raw.column("pose")[0] == 1.0 and raw.column("pose")[-1] == 2.0,
          "raw poses %r to %r", raw.column("pose")[0], raw.column("pose")[-1])
    log = _parse(sess.path)
    # the raw samples average to the pose mean
    ax = raw.column("ax")[:sess.window_n]
    check(abs(sum(ax) / len(ax) - log.column("ax")[0]) < 1e-5,
          "raw mean %r, pose mean %r", sum(ax) / len(ax), log.column("ax")[0])


def test_status_led():
    class Pin:
        def __init__(self):
            self.v = None
            self.changes = 0

        def value(self, v=None):
            if v is not None:
                if v != self.v:
                    self.changes += 1
                self.v = v
            return self.v

    pin = Pin()
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:3])
    sess, cap, chip, bus, clock = _session(motion, led=pin)
    sess.run(max_ms=motion.duration_ms)
    check(pin.changes > 10 and pin.v == 0, "changes %r, v %r", pin.changes, pin.v)


def test_max_bytes_bounds_the_log():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets)
    sess, cap, chip, bus, clock = _session(motion, max_bytes=2200)
    res = sess.run(max_ms=motion.duration_ms)
    check(res["reason"] == "log_full", res)
    check(os.stat(sess.path)[6] <= 2200, "the log is %d bytes", os.stat(sess.path)[6])
    check(len(_parse(sess.path).rows) == res["poses"] >= 1,
          "%d rows, poses %r", len(_parse(sess.path).rows), res["poses"])


def test_main_log_entry_point():
    from dipcal_device import main_log
    motion = sim.guided_motion(plans.get("12").targets[:2])
    clock, chip, bus = _board(motion)
    cap = sim.Capture()
    res = main_log.run(plan="12", i2c=bus, clock=clock,
                       printer=cap, path=sim.tmp_dir("main") + "/log.csv", max_ms=motion.duration_ms,
                       console=False)
    check(res["poses"] == 2 and res["reason"] == "timeout",
          "poses %r, reason %r", res["poses"], res["reason"])
    check(cap.tagged("DONE")[0].startswith("reason=timeout poses=2"),
          "DONE %r", cap.tagged("DONE")[0])


def test_aborted_sessions_never_lose_an_earlier_log():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:2])
    sess, cap, chip, bus, clock = _session(motion)
    path = sess.path
    precious = "# dipcal-log 1\n# accel_unit: g\n# mag_unit: gauss\nax,ay,az,mx,my,mz\n0,0,1,0.2,0,-0.4\n"
    with open(path, "w") as fh:
        fh.write(precious)
    sess.run(max_ms=100)  # stopped before any pose: its log has only a header
    check("previous log kept as" in " ".join(cap.tagged("INFO")),
          "INFO lines %r", cap.tagged("INFO"))
    for _ in range(2):   # and again, twice: the aborted logs are replaced, the old one stays
        s2, cap2, _, _, _ = _session(motion, path=path)
        s2.run(max_ms=100)
    with open(logfiles.old_name(path)) as fh:
        check(fh.read() == precious, "the earlier log was changed")
    check(not fs.exists(logfiles.old_name(path, 2)), "%s exists", logfiles.old_name(path, 2))
    # A session with poses is kept too, under the next free name.
    s3, _, _, _, _ = _session(motion, path=path)
    s3.run(max_ms=motion.duration_ms)
    s4, _, _, _, _ = _session(motion, path=path)
    s4.run(max_ms=100)
    with open(logfiles.old_name(path, 2)) as fh:
        check(len(logfile.parse(fh, "old2").rows) == 2, "the second kept log does not hold its 2 poses")
    with open(logfiles.old_name(path)) as fh:
        check(fh.read() == precious, "the earlier log was changed")


def test_a_bus_error_mid_session_ends_with_error_and_keeps_the_poses():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:5])
    sess, cap, chip, bus, clock = _session(motion)
    real = bus.readfrom_mem_into
    count = [0]

    def flaky(addr, reg, buf, addrsize=8):
        count[0] += 1
        if count[0] > 1500:          # the wire comes loose after a few poses
            raise OSError(5)
        return real(addr, reg, buf, addrsize)

    bus.readfrom_mem_into = flaky
    res = sess.run(max_ms=motion.duration_ms)
    check(res["reason"] == "error", res)
    errors = cap.tagged("ERROR")
    check(errors and "sensor or flash error" in errors[-1], "errors %r", errors)
    check(cap.lines[-1].startswith("DONE reason=error"),
          "last line %r", cap.lines[-1])
    log = _parse(sess.path)
    check(1 <= len(log.rows) == res["poses"] < 5,
          "len(log.rows) %r, poses %r", len(log.rows), res["poses"])


def test_append_on_a_filesystem_code_cannot_write():
    # CircuitPython's drive is read-only to code; here the "log" is a folder, which
    # open() refuses with OSError just the same (issue 9, item 15).
    from dipcal_device import main_log
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(3000)
    d = sim.tmp_dir("ro")
    path = d + "/log.csv"
    os.mkdir(path)
    sess, cap, chip, bus, clock = _session(motion, plan="free", out="auto", append=True, path=path)
    res = sess.run(max_ms=2500)
    check([w for w in cap.tagged("WARN") if "streaming over serial instead" in w], cap.lines[:5])
    check(res["poses"] == 1 and len(cap.tagged("LOG")) > 5 and cap.tagged("DONE"),
          "poses %r", res["poses"])
    sess, cap, chip, bus, clock = _session(motion, plan="free", out="file", append=True, path=path)
    try:
        sess.run(max_ms=2500)
    except OSError:
        pass
    else:
        check(False, "out='file' on a folder did not fail")
    check(cap.tagged("ERROR") and cap.tagged("DONE")[0].startswith("reason=error"), cap.lines)
    clock, chip, bus = _board(motion)
    cap = sim.Capture()
    res = main_log.run(plan="free", sensor=_reader(bus), console=False, max_ms=2500, out="file",
                       append=True, path=path, clock=clock, printer=cap)
    check(isinstance(res, dict) and res["reason"] == "error", res)


def _warned_new_log(cap, why):
    warns = [w for w in cap.tagged("WARN") if w.endswith("; starting a new log")]
    check(len(warns) == 1 and why in warns[0], "expected one WARN ... %r ...; starting a new log, got %r", why,
          cap.lines[:4])


def test_append_refuses_a_log_it_cannot_continue():
    # logappend says why (other settings, not a log, other columns); the session starts a
    # new log and keeps the old file aside, byte for byte.
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(3000)
    path = sim.tmp_dir("refuse") + "/log.csv"
    sess, cap, chip, bus, clock = _session(motion, plan="free", path=path, sensor_kw={"accel_range_g": 8})
    sess.run(max_ms=2500)
    with open(path) as fh:
        first = fh.read()
    sess, cap, chip, bus, clock = _session(motion, plan="free", path=path, append=True)
    res = sess.run(max_ms=2500)
    _warned_new_log(cap, "was made with accel_range_g=8, now 4")
    with open(logfiles.old_name(path)) as fh:
        check(fh.read() == first, "the log that could not be continued was not kept as it was")
    check(res["poses"] == 1 and [int(x) for x in _parse(path).column("pose")] == [1],
          "the new log does not start at pose 1: %r", res)
    with open(path, "w") as fh:
        fh.write("not a log\nat all\n")
    sess, cap, chip, bus, clock = _session(motion, plan="free", path=path, append=True)
    sess.run(max_ms=2500)
    _warned_new_log(cap, "cannot continue %s (" % path)
    with open(logfiles.old_name(path, 2)) as fh:
        check(fh.read() == "not a log\nat all\n", "the foreign file was not kept as it was")
    six = sensors.FunctionSensor(lambda: ((0.0, 0.0, 1.0), (0.2, 0.0, -0.4)))
    clock, chip, bus = _board(motion)
    cap = sim.Capture()
    logger.Session(six, plan="free", path=path, append=True, clock=clock, printer=cap).run(max_ms=200)
    _warned_new_log(cap, "%s has other columns (t_ms,pose,target,n,ax,ay,az,mx,my,mz,gx," % path)
    check(fs.exists(logfiles.old_name(path, 3)), "the 9-column log was not kept")


def test_rows_are_logfile_format_rows():
    # The writer formats rows with templates made by logfile.format_row (logopen.prepare):
    # the same text as logfile.format_row itself, for every kind of number.
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(100)
    sess, cap, chip, bus, clock = _session(motion, plan="free", out="serial", raw=True)
    head, row_fmt, raw_fmt, raw_head = logopen.prepare(sess, sess.writer)
    k = sess.k
    rng = sim.Rng(3)
    for i in range(200):
        floats = [rng.gauss() * 10.0 ** (i % 13 - 6) for c in range(2 * k)]
        vals = [i * 997, i, str(i % 13) if i % 3 else "-", 50] + floats
        check(row_fmt % tuple(vals) == logfile.format_row(vals), vals)
        raw = [i * 20 - 5000, i] + floats[:k]
        check(raw_fmt % tuple(raw) == logfile.format_row(raw), raw)
    check(head.startswith("# dipcal-log 1\n") and "kind: raw samples" not in head, "head %r", head)
    check(raw_head.startswith("# dipcal-log 1\n") and "kind: raw samples" in raw_head, "raw head %r", raw_head)
