"""Pose logger: the gyro moves between poses (NAME_moves.csv, MOVE lines; issue 15 item 1),
polled one sample per step (the reader without FIFO), its budget, rotation and appending
(pytest and MicroPython unix port).

The sensor is dipcal's own reader on the simulated bus; time is the simulator's fake clock.
"""

import math

import _simkit as sim
from dipcal_device import fs, logfiles, logger, plans, sensors
from dipcal_model import logfile
from _loggerkit import _board, _reader, _session, _parse
from _mptest import check


def _moves(path, mp=None):
    """The moves file of the log at ``path`` (or the file ``mp``), parsed."""
    mp = mp or logfile.moves_path(path)
    with open(mp) as fh:
        return _parse_moves(fh, mp)


def _parse_moves(lines, what, step_ms=20):
    """(meta, moves, truncated moves) of a moves file's lines, read one at a time (a small
    heap): moves {k: [rows, first t_ms, last t_ms, every step one row, sum gx, gy, gz]}."""
    meta = {}
    moves = {}
    cut = []
    header = None
    first = True
    for ln in lines:
        ln = ln.rstrip("\n")
        if first:
            check(ln == "# %s %d" % (logfile.MOVES_MARKER, logfile.MOVES_VERSION), "%s: first line %r", what, ln)
            first = False
        elif ln.startswith("# move ") and ln.endswith(" truncated"):
            cut.append(int(ln.split()[2]))
        elif ln.startswith("# ") and ":" in ln:
            k, v = ln[2:].split(":", 1)
            meta[k.strip()] = v.strip()
        elif ln.startswith("#"):
            continue
        elif header is None:
            header = ln
        else:
            f = ln.split(",")
            t = int(f[0])
            k = int(f[1])
            m = moves.get(k)
            if m is None:
                m = moves[k] = [0, t, t, True, 0.0, 0.0, 0.0]
            elif t != m[2] + step_ms:
                m[3] = False
            m[0] += 1
            m[2] = t
            for c in range(3):
                m[4 + c] += float(f[2 + c])
    check(header == ",".join(logfile.MOVES_COLUMNS), "%s: header %r", what, header)
    return meta, moves, cut


def _turned_deg(motion, t0_abs, t1_abs):
    """The rotation angle the hand made between two board times (its rotate segments)."""
    ang = 0.0
    for seg in motion.segs:
        if seg[2] == "rotate" and seg[0] >= t0_abs and seg[1] <= t1_abs:
            ang += abs(math.degrees(seg[4][1]))
    return ang


def test_moves_between_poses_polled():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:4])
    sess, cap, chip, bus, clock = _session(motion)
    res = sess.run(max_ms=motion.duration_ms)
    check(res["poses"] == 4, res)
    log = _parse(sess.path)
    check(log.meta["moves"] == "log_moves.csv" and len(log.meta["session"]) == 8, log.meta)
    meta, moves, cut = _moves(sess.path)
    check(meta["log"] == "log.csv" and meta["session"] == log.meta["session"], meta)
    check(meta["gyro_source"] == "poll" and float(meta["gyro_odr_hz"]) == 50.0, meta)
    check(meta["gyro_unit"] == "dps" and meta["sensor"] == "LSM9DS1" and not cut, meta)
    t = [int(x) for x in log.column("t_ms")]
    check(sorted(moves) == [1, 2, 3, 4], "moves %r", sorted(moves))
    for k in (1, 2, 3):
        n, t0, t1, steady = moves[k][:4]
        # after pose k, up to and including the step that logged pose k+1, one row a step
        check(t0 == t[k - 1] + sess.sample_ms and t1 == t[k] and steady
              and n == (t1 - t[k - 1]) // sess.sample_ms,
              "move %d: %d rows at %r..%r, poses at %d, %d", k, n, t0, t1, t[k - 1], t[k])
        # the raw rates, less the still bias of pose k, integrate to the hand's turn
        bias = [log.column(c)[k - 1] for c in ("gx", "gy", "gz")]
        w = [(moves[k][4 + c] - n * bias[c]) * sess.sample_ms * 0.001 for c in range(3)]
        got = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
        want = _turned_deg(motion, t[k - 1] + sess._t0, t[k] + sess._t0)
        check(want > 30 and abs(got - want) < 0.1 * want, "move %d turned %.1f deg, the hand %.1f", k, got, want)
    # the last move runs from pose 4 to the end of the session (the host drops it: no pose ends it)
    check(moves[4][1] > t[3], "move 4 starts at %r", moves[4][1])


def test_moves_streamed_as_move_lines():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:3])
    d = sim.tmp_dir("mstream")
    with open(d + "/stream.txt", "w") as fh:
        sess, cap, chip, bus, clock = _session(motion, out="serial")
        cap.moves = lambda line: fh.write(line[5:] + "\n")   # the stream's MOVE lines, prefix dropped
        sess.run(max_ms=motion.duration_ms)
    with open(d + "/stream.txt") as fh:
        meta, moves, cut = _parse_moves(fh, "stream")
    check(cap.n_moves == sum([m[0] for m in moves.values()]) + 10, "%d MOVE lines", cap.n_moves)
    log = logfile.parse([x + "\n" for x in cap.tagged("LOG")], "stream")
    check(meta["session"] == log.meta["session"] and log.meta["moves"] == "log_moves.csv", meta)
    check(sorted(moves) == [1, 2, 3] and not cut, "moves %r", sorted(moves))
    check(not fs.exists(logfile.moves_path(sess.path)), "out='serial' wrote a moves file")


def test_moves_budget_truncates_and_keeps_every_pose():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:5])
    sess, cap, chip, bus, clock = _session(motion, moves_max_bytes=4096)
    res = sess.run(max_ms=motion.duration_ms)
    check(res["poses"] == 5, res)
    mp = logfile.moves_path(sess.path)
    check(fs.size(mp) <= 4096, "the moves file is %d bytes", fs.size(mp))
    meta, moves, cut = _moves(sess.path)
    last = max(moves)
    check(cut == [last] and last < 4, "truncated %r, last move %r", cut, last)
    infos = [i for i in cap.tagged("INFO") if i.startswith("moves file reached")]
    check(len(infos) == 1 and "no more moves are logged" in infos[0], "INFO %r", infos)
    check(len(_parse(sess.path).rows) == 5, "poses lost")
    # the budget is the flash's: a flash that has not room for one moves file logs none
    d = sim.tmp_dir("mfull")

    def small(path):   # 30 KB free: the 12-pose log's 5 KB and a 24 KB reserve leave 1.6 KB
        return (1024, 1024, 100, 30, 30, 0, 0, 0, 0, 255)

    sess, cap, chip, bus, clock = _session(motion, path=d + "/log.csv", statvfs=small, max_poses=12,
                                           reserve_bytes=24000)
    sess.run(max_ms=motion.duration_ms)
    infos = [i for i in cap.tagged("INFO") if i.startswith("no room on flash for the moves file")]
    check(len(infos) == 1 and infos[0].endswith("moves not logged"), "INFO %r", cap.tagged("INFO"))
    check(not fs.exists(d + "/log_moves.csv") and "moves" not in _parse(d + "/log.csv").meta,
          "a moves file without room")


def test_rotation_keeps_each_log_with_its_moves():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:2])
    sess, cap, chip, bus, clock = _session(motion)
    sess.run(max_ms=motion.duration_ms)
    path = sess.path
    first = _parse(path).meta["session"]
    s2, cap2, _, _, _ = _session(motion, path=path)
    s2.run(max_ms=motion.duration_ms)
    old = logfiles.old_name(path)
    check(_parse(old).meta["session"] == first == _moves(old)[0]["session"], "old pair")
    second = _parse(path).meta["session"]
    check(second != first and _moves(path)[0]["session"] == second, "new pair")
    # a moves file whose log is gone is kept under a name no log pairs with
    import os
    os.remove(path)
    s3, cap3, _, _, _ = _session(motion, path=path)
    s3.run(max_ms=motion.duration_ms)
    orphan = logfiles.old_name(logfile.moves_path(path))
    check(_moves(None, orphan)[0]["session"] == second, "the orphan moves file was not kept")
    check(_moves(path)[0]["session"] == _parse(path).meta["session"] != second, "third pair")
    # an aborted session (no pose, no move) replaces nothing and leaves no moves file
    s4, cap4, _, _, _ = _session(motion, path=path)
    s4.run(max_ms=100)
    check(fs.exists(logfiles.old_name(path, 2)) and fs.exists(logfile.moves_path(logfiles.old_name(path, 2))),
          "the third session's pair was not kept")
    check(not fs.exists(logfiles.old_name(path, 3)), "an aborted session was kept")


def test_append_continues_the_moves_file():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:3])
    sess, cap, chip, bus, clock = _session(motion)
    sess.run(max_ms=motion.duration_ms)
    path = sess.path
    session = _parse(path).meta["session"]
    motion2 = sim.guided_motion(targets[3:5])
    clock2, chip2, bus2 = _board(motion2, seed=2)
    cap2 = sim.Capture()
    res = logger.Session(_reader(bus2), plan="12", path=path, append=True, clock=clock2,
                         printer=cap2).run(max_ms=motion2.duration_ms)
    check(res["poses"] == 5, res)
    meta, moves, cut = _moves(path)
    check(meta["session"] == session, meta)
    check(sorted(moves) == [1, 2, 3, 4, 5], "moves %r", sorted(moves))
    # a moves file of another session beside the log continued is kept aside, a new one started
    with open(logfile.moves_path(path), "w") as fh:
        fh.write("# dipcal-moves 1\n# session: 00000000\nt_ms,move,gx,gy,gz\n1,1,0,0,0\n")
    clock3, chip3, bus3 = _board(motion2, seed=3)
    cap3 = sim.Capture()
    logger.Session(_reader(bus3), plan="12", path=path, append=True, clock=clock3,
                   printer=cap3).run(max_ms=motion2.duration_ms)
    check(_moves(path)[0]["session"] == session, "the moves file does not pair with its log")
    check(_moves(None, logfiles.old_name(logfile.moves_path(path)))[0]["session"] == "00000000",
          "the other session's moves file was not kept")


def test_moves_option():
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(3000)
    six = sensors.FunctionSensor(lambda: ((0.0, 0.0, 1.0), (0.2, 0.0, -0.4)))
    clock, chip, bus = _board(motion)
    d = sim.tmp_dir("mopt")
    s = logger.Session(six, plan="free", path=d + "/log.csv", clock=clock, printer=sim.Capture())
    s.run(max_ms=2500)
    check(not fs.exists(d + "/log_moves.csv") and "moves" not in _parse(d + "/log.csv").meta,
          "moves without a gyro")
    for bad, why in (({"moves": True}, "needs a sensor with a gyro"), ({"moves": 1.5}, "True or False"),
                     ({"moves_max_bytes": 100}, ">= 4096")):
        try:
            logger.Session(six, plan="free", path=d + "/x.csv", clock=clock, **bad)
        except ValueError as e:
            check(why in str(e), "%r: %s", bad, e)
        else:
            check(False, "%r accepted" % (bad,))
    sess, cap, chip, bus, clock = _session(motion, plan="free", moves=False)
    sess.run(max_ms=2500)
    check(not fs.exists(logfile.moves_path(sess.path)) and "moves" not in _parse(sess.path).meta,
          "moves=False logged moves")


def _parse_fifo(path):
    """Per move of a FIFO moves file: [rows, first t_ms, last t_ms, drains, largest drain,
    times never decrease, sum gx, gy, gz]."""
    moves = {}
    meta = {}
    last_t = None
    with open(logfile.moves_path(path)) as fh:
        for ln in fh:
            if ln.startswith("# ") and ":" in ln:
                k, v = ln[2:].split(":", 1)
                meta[k.strip()] = v.strip()
                continue
            if not ln[:1].isdigit():
                continue
            f = ln.split(",")
            t = int(f[0])
            k = int(f[1])
            m = moves.get(k)
            if m is None:
                m = moves[k] = [0, t, t, 1, 0, True, 0.0, 0.0, 0.0]
                run = 0
            elif t != m[2]:
                if t < m[2]:
                    m[5] = False
                m[3] += 1
                run = 0
            run += 1
            if run > m[4]:
                m[4] = run
            m[0] += 1
            m[2] = t
            for c in range(3):
                m[6 + c] += float(f[2 + c])
            last_t = t
    return meta, moves, last_t


def test_moves_from_the_fifo_every_sample():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:4])
    # 119 rows a second: 17 KB a move of this hand, past the default budget after two moves
    sess, cap, chip, bus, clock = _session(motion, sensor_kw={"fifo": True}, moves_max_bytes=1 << 20)
    res = sess.run(max_ms=motion.duration_ms)
    check(res["poses"] == 4 and sess.gyro_fifo, res)
    log = _parse(sess.path)
    check(log.meta["accel_odr_hz"] == "119.0" and log.meta["gyro_source"] == "fifo", log.meta)
    meta, moves, _ = _parse_fifo(sess.path)
    check(meta["gyro_source"] == "fifo" and float(meta["gyro_odr_hz"]) == 119.0, meta)
    check(meta["session"] == log.meta["session"], meta)
    t = [int(x) for x in log.column("t_ms")]
    dt = 1.0 / float(meta["gyro_odr_hz"])
    for k in (1, 2, 3):
        n, t0, t1, drains, most, ordered = moves[k][:6]
        check(ordered and t[k - 1] < t0 and t1 == t[k], "move %d: %r..%r, poses %d, %d", k, t0, t1, t[k - 1], t[k])
        # every sample the chip made in the move: 119 a second, 2 or 3 a 20 ms step, none lost
        span_s = (t1 - t[k - 1]) * 0.001
        check(abs(n - 119.0 * span_s) <= 3 and most <= 4 and drains == (t1 - t[k - 1]) // sess.sample_ms,
              "move %d: %d samples in %.2f s, %d drains, at most %d at once", k, n, span_s, drains, most)
        bias = [log.column(c)[k - 1] for c in ("gx", "gy", "gz")]
        w = [(moves[k][6 + c] - n * bias[c]) * dt for c in range(3)]
        got = math.sqrt(w[0] ** 2 + w[1] ** 2 + w[2] ** 2)
        want = _turned_deg(motion, t[k - 1] + sess._t0, t[k] + sess._t0)
        check(want > 30 and abs(got - want) < 0.05 * want, "move %d turned %.1f deg, the hand %.1f", k, got, want)
    check(sess.sensor.gyro_overruns == 0, "overruns %r", sess.sensor.gyro_overruns)


def test_main_log_opens_the_fifo_when_moves_are_on():
    from dipcal_device import main_log
    motion = sim.guided_motion(plans.get("12").targets[:2])
    for moves, source in ((None, "fifo"), (False, None)):
        clock, chip, bus = _board(motion)
        path = sim.tmp_dir("mainfifo") + "/log.csv"
        kw = {} if moves is None else {"moves": moves}
        res = main_log.run(plan="12", i2c=bus, clock=clock, printer=sim.Capture(), path=path,
                           max_ms=motion.duration_ms, console=False, **kw)
        check(res["poses"] == 2, res)
        meta = _parse(path).meta
        check(meta.get("gyro_source") == source and (meta["accel_odr_hz"] == "119.0") == (source == "fifo"),
              "moves=%r: %r", moves, meta)
        check(fs.exists(logfile.moves_path(path)) == (source == "fifo"), "moves=%r", moves)
