"""Pose logger against the register-level LSM9DS1 simulator (pytest and MicroPython unix port).

The sensor is dipcal's own reader (``dipcal_device.lsm9ds1reg``; its register tests are in
test_lsm9ds1reg.py, the micropython-lib driver's in tests/host/test_real_driver.py).  Time
is the simulator's fake clock: no test sleeps.
"""

import math
import os
import sys

import _simkit as sim
from dipcal_device import logger, plans, sensors
from dipcal_model import console, logfile
from dipcal_model.linalg3 import matmul3
from _loggerkit import MICROPYTHON, _board, _reader, _session, _parse, _col, _check_means  # noqa: F401
from _mptest import check


def test_guided12_session():
    p = plans.get("12")
    motion = sim.guided_motion(p.targets)
    sess, cap, chip, bus, clock = _session(motion)
    res = sess.run(max_ms=motion.duration_ms + 5000)
    check(res["reason"] == "complete", (res, cap.lines[-5:]))
    check(res["poses"] == 12 and res["remaining"] == [],
          "poses %r, remaining %r", res["poses"], res["remaining"])
    log = _parse(sess.path)
    check(len(log.rows) == 12 and log.problems == [],
          "len(log.rows) %r, problems %r", len(log.rows), log.problems)
    check([int(x) for x in log.column("pose")] == list(range(1, 13)),
          "pose column %r", log.column("pose"))
    check(log.column("target") == [str(i) for i in range(1, 13)],
          "target column %r", log.column("target"))
    check(log.meta["accel_unit"] == "g" and log.meta["mag_unit"] == "gauss",
          "accel_unit %r, mag_unit %r", log.meta["accel_unit"], log.meta["mag_unit"])
    check(log.meta["gyro_unit"] == "dps" and log.meta["sensor"] == "LSM9DS1",
          "gyro_unit %r, sensor %r", log.meta["gyro_unit"], log.meta["sensor"])
    check(log.meta["accel_range_g"] == "4" and log.meta["mag_range_gauss"] == "4",
          "accel_range_g %r, mag_range_gauss %r", log.meta["accel_range_g"],
          log.meta["mag_range_gauss"])
    check(float(log.meta["mag_odr_hz"]) == 80.0 and float(log.meta["accel_odr_hz"]) == 59.5,
          'float(log.meta["mag_odr_hz"]) %r, float(log.meta["accel_odr_hz"]) %r',
          float(log.meta["mag_odr_hz"]), float(log.meta["accel_odr_hz"]))
    check(log.meta["plan"] == "12", "plan %r", log.meta["plan"])
    _check_means(sess, log, motion, chip.model)
    sd = log.column("ax_sd")
    for x in sd:
        check(0.001 < x < 0.0035, x)
    # console: one POSE per row, prompts in the documented form, everything tagged
    check(len(cap.tagged("POSE")) == 12, "%d POSE lines", len(cap.tagged("POSE")))
    prompts = cap.tagged("PROMPT")
    check(prompts[0].startswith("pose 1/12: lay the board flat, chip side up"), prompts[0])
    check(prompts[1].startswith("pose 2/12: stand the board on its left edge"), prompts[1])
    for ln in cap.lines:
        check(ln.split(" ")[0] in console.TAGS, ln)
    check(cap.tagged("DONE")[0].startswith("reason=complete poses=12"),
          "DONE %r", cap.tagged("DONE")[0])
    check(cap.tagged("PROGRESS")[-1].startswith("done=12 total=12"),
          "last PROGRESS %r", cap.tagged("PROGRESS")[-1])
    check(res["late"] == 0, "late %r", res["late"])


def _bumpy_motion():
    up = sim.orientation
    m = sim.Motion(up((0, 0, 1), "X", 0))
    m.still(2500)                                  # pose A
    m.rotate_to(up((0, -1, 0), "Z", 1), 1500)
    m.still(600).bump().still(1800)                # pose B, knocked at 0.6 s
    m.rotate_to(up((0, 0, -1), "X", 2), 1500)
    m.still(3000, disturb=(0.08, 700))             # pose C under a moving magnet: never taken
    m.rotate_to(up((1, 0, 0), "Z", 2), 1500)
    m.still(2500)                                  # pose D
    return m


def test_motion_bump_and_disturbance_rejected():
    motion = _bumpy_motion()
    sess, cap, chip, bus, clock = _session(motion, plan="free", tolerance=1.0, until_complete=False)
    res = sess.run(max_ms=motion.duration_ms)
    log = _parse(sess.path)
    check(len(log.rows) == 3, (len(log.rows), cap.tagged("POSE")))
    _check_means(sess, log, motion, chip.model)
    ups = [plans.unit((r[log.index("ax")], r[log.index("ay")], r[log.index("az")])) for r in log.rows]
    check(plans.angle_deg(ups[0], (0, 0, 1)) < 5 and plans.angle_deg(ups[1], (0, -1, 0)) < 5,
          "poses 1, 2 off target by %.1f, %.1f deg",
          plans.angle_deg(ups[0], (0, 0, 1)), plans.angle_deg(ups[1], (0, -1, 0)))
    check(plans.angle_deg(ups[2], (1, 0, 0)) < 5,
          "pose 3 off target by %.1f deg", plans.angle_deg(ups[2], (1, 0, 0)))
    # pose B taken only after the bump left the window
    bump_end = motion.moves[1][1]
    check(log.column("t_ms")[1] + sess._t0 >= bump_end + sess.still_ms,
          "pose 2 at %r ms, bump end %r + still window %r ms", log.column("t_ms")[1] + sess._t0,
          bump_end, sess.still_ms)
    check([w for w in cap.tagged("WARN") if "magnetic field changing" in w],
          "no magnetic WARN in %r", cap.tagged("WARN"))
    check(res["reason"] == "timeout", "reason %r", res["reason"])


def test_min_angle_and_repeat():
    up = sim.orientation
    R0 = up((0, 0, 1), "X", 0)
    m = sim.Motion(R0)
    m.still(6000)                                            # one pose, not six
    m.rotate_to(matmul3(R0, sim.rot_axis((1, 0, 0), math.radians(10))), 800)
    m.still(2500)                                            # 10 deg: too close
    m.rotate_to(matmul3(R0, sim.rot_axis((1, 0, 0), math.radians(35))), 800)
    m.still(2500)                                            # 35 deg: new
    m.still(2500)                                            # repeat requested here
    clock, chip, bus = _board(m)
    s = _reader(bus)
    cap = sim.Capture()
    t_repeat = m.duration_ms - 2000
    console = sim.ScriptedConsole(clock, [(t_repeat, "r")])
    sess = logger.Session(s, plan="free", path=sim.tmp_dir("rep") + "/log.csv", clock=clock,
                          printer=cap, console=console, until_complete=False)
    sess.run(max_ms=m.duration_ms)
    log = _parse(sess.path)
    poses = cap.tagged("POSE")
    check(len(log.rows) == 3, poses)
    check("repeat=1" in poses[2] and "repeat=1" not in poses[1],
          "poses[2] %r, poses[1] %r", poses[2], poses[1])
    check([i for i in cap.tagged("INFO") if "within" in i and "of pose 1" in i],
          "no 'within ... of pose 1' INFO in %r", cap.tagged("INFO"))
    u = [plans.unit((r[log.index("ax")], r[log.index("ay")], r[log.index("az")])) for r in log.rows]
    check(plans.angle_deg(u[0], u[1]) > 30 and plans.angle_deg(u[1], u[2]) < 2,
          "angles 1-2 %.1f, 2-3 %.1f deg", plans.angle_deg(u[0], u[1]), plans.angle_deg(u[1], u[2]))


def test_free_mode_coverage_and_completion():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:6])
    sess, cap, chip, bus, clock = _session(motion, plan="free")
    res = sess.run(max_ms=motion.duration_ms)
    check(res["poses"] == 6 and res["reason"] == "timeout",
          "poses %r, reason %r", res["poses"], res["reason"])
    cov = cap.tagged("COVERAGE")[-1]
    check(cov.startswith("covered=18 total=26"), cov)
    check("+X+Y+Z" in cov and "-X-Y-Z" in cov, "cov %r", cov)
    check(res["coverage"] == (18, 26) and len(res["missing"]) == 8,
          'coverage %r, len(res["missing"]) %r', res["coverage"], len(res["missing"]))
    # the full 12 directions by hand: covered, ends by itself
    motion = sim.guided_motion(targets, hold_ms=2000)
    sess, cap, chip, bus, clock = _session(motion, plan="free")
    res = sess.run(max_ms=motion.duration_ms + 3000)
    check(res["reason"] == "complete" and res["poses"] == 12, res)
    check(cap.tagged("COVERAGE")[-1].startswith("covered=26 total=26 "),
          "last COVERAGE %r", cap.tagged("COVERAGE")[-1])


def test_plan24_session():
    p = plans.get("24")
    motion = sim.guided_motion(p.targets, hold_ms=2000, move_ms=1200)
    sess, cap, chip, bus, clock = _session(motion, plan="24")
    res = sess.run(max_ms=motion.duration_ms + 3000)
    check(res["reason"] == "complete" and res["poses"] == 24, (res, cap.tagged("INFO")[-5:]))
    log = _parse(sess.path)
    check(len(log.rows) == 24, "len(log.rows) %r", len(log.rows))
    check(sorted([int(x) for x in log.column("target")]) == list(range(1, 25)),
          "target column %r", log.column("target"))
    # Six faces reach 18 of the 26 sphere directions: the line says that is the plan's most.
    last = cap.tagged("COVERAGE")[-1]
    check("covered=18 total=26 plan_max=18" in last, last)


def test_user_function_accel_only():
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:3])
    clock, chip, bus = _board(motion)
    hw = _reader(bus)
    buf = [0.0] * 9

    def read():
        hw.read(buf)
        return (buf[0] * 9.80665, buf[1] * 9.80665, buf[2] * 9.80665), (buf[3] * 100, buf[4] * 100, buf[5] * 100)

    fs = sensors.FunctionSensor(read, accel_unit="m/s2", mag_unit="uT", meta={"sensor": "LSM9DS1"})
    check(not fs.has_gyro, "has_gyro %r", fs.has_gyro)
    cap = sim.Capture()
    sess = logger.Session(fs, plan="12", path=sim.tmp_dir("fn") + "/log.csv", clock=clock, printer=cap)
    res = sess.run(max_ms=motion.duration_ms)
    log = _parse(sess.path)
    check(res["poses"] == 3 and len(log.rows) == 3,
          "poses %r, len(log.rows) %r", res["poses"], len(log.rows))
    check(log.meta["accel_unit"] == "m/s2" and log.meta["mag_unit"] == "uT",
          "accel_unit %r, mag_unit %r", log.meta["accel_unit"], log.meta["mag_unit"])
    check(not log.has("gx") and log.meta["driver"] == "function",
          "has gx %r, driver %r", log.has("gx"), log.meta.get("driver"))
    check(abs(log.column("az")[0] - 9.80665 * chip.model.expected(motion.stills[0][2])[0][2]) < 0.02,
          "az %r m/s2, truth %r", log.column("az")[0],
          9.80665 * chip.model.expected(motion.stills[0][2])[0][2])


def test_injected_truth_from_calibration():
    cal = {"accel": {"T": [[1.02, 0.0, 0.0], [0.0, 0.97, 0.01], [0.0, 0.0, 1.0]], "h": [0.05, 0.0, -0.03]},
           "mag": {"T": [[0.45, 0.0, 0.0], [0.0, 0.52, 0.0], [0.0, 0.01, 0.5]], "h": [-0.2, 0.1, 0.3]},
           "inclination_deg": 50.0}
    model = sim.ErrorModel.from_calibration(cal, noise={"accel": 0.001, "mag": 0.001, "gyro": 0.05})
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:4])
    clock = sim.SimClock()
    chip = sim.SimLSM9DS1(motion, model, clock)
    bus = sim.SimBus(chip.devices(), clock)
    cap = sim.Capture()
    sess = logger.Session(_reader(bus), plan="12", path=sim.tmp_dir("cal") + "/log.csv", clock=clock,
                          printer=cap)
    sess.run(max_ms=motion.duration_ms)
    log = _parse(sess.path)
    check(len(log.rows) == 4, "len(log.rows) %r", len(log.rows))
    _check_means(sess, log, motion, model)


def test_slow_turn_first_is_not_a_pose_and_does_not_lock_the_session():
    # A slow yaw (4 dps for 4 s) on the first target: before, it was logged as pose 1 and
    # its rate became the gyro "bias", after which no still window was ever accepted.
    p = plans.get("12")
    T = p.targets
    R0 = sim.target_orientation(T[0])
    motion = sim.Motion(R0)
    motion.rotate_to(matmul3(sim.rot_axis((0, 0, 1), math.radians(16)), R0), 4000)
    motion.still(2500)
    for t in T[1:]:
        motion.rotate_to(sim.target_orientation(t), 1500)
        motion.still(2500)
    sess, cap, chip, bus, clock = _session(motion)
    res = sess.run(max_ms=motion.duration_ms + 5000)
    check(res["reason"] == "complete" and res["poses"] == 12, (res, cap.tagged("INFO")[-3:]))
    first = [int(x.split("t_ms=")[1].split()[0]) for x in cap.tagged("POSE")][0]
    check(first + sess._t0 >= 4000, "pose 1 was taken during the turn (t=%d ms)", first)
    log = _parse(sess.path)
    _check_means(sess, log, motion, chip.model)
