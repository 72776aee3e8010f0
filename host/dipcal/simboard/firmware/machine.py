"""Simulated ``machine`` module of the dipcal demo board (MicroPython unix port).

The board's "hardware" is an LSM9DS1 on I2C bus 0 (``sim_lsm9ds1``: register-level, with
the true calibration errors, noise, quantisation and saturation), turned by a scripted
hand: the motion in ``scenario.json`` beside this file, on the board's clock from the moment
the I2C bus is first opened in this boot.  That clock is real time, or the simulated time of
``time.py`` when the simboard put one beside this file (``SimBoard(..., speed=...)``).
Nothing here is used on a real board.
"""

import json
import time

import sim_errors
import sim_motion
from dipcal_device import plans as _plans
from dipcal_model.linalg3 import matmul3, transpose3
from sim_bus import SimBus
from sim_clock import BoardClock

_here = __file__.rsplit("/", 1)[0] if "/" in __file__ else "."
with open(_here + "/scenario.json") as _fh:
    SCENARIO = json.loads(_fh.read())
del _fh

_bus = None


def _motion(sc):
    if "live" in sc:  # dipcal live --sim: slow turns through known poses (dipcal/live/simhand.py)
        import simhand
        return simhand.motion(sc["live"], sim_motion)
    plan = _plans.get(sc.get("plan", "12"))
    hold = sc.get("hold_ms", 1600)
    move = sc.get("move_ms", 500)
    tilt = sc.get("hand_error", [])
    n = min(sc.get("poses", len(plan.targets)), len(plan.targets))  # the hand shows the first n
    m = sim_motion.Motion(_orient(plan.targets[0], tilt, 0))
    if n > 0:
        m.still(sc.get("first_hold_ms", hold + 1000))
    for i in range(1, n):
        # a hand's move (smooth rates, a wobble): move_ms, or longer for a large turn, so
        # that its rate stays within about 200 dps (sim_motion.hand_ms)
        R = _orient(plan.targets[i], tilt, i)
        ang = sim_motion.axis_angle(matmul3(transpose3(m.R), R))[1]
        m.rotate_to(R, max(move, sim_motion.hand_ms(ang)), hand=True)
        m.still(hold)
    rest = sc.get("rest_ms", 600000)
    if n < len(plan.targets):
        # a hand that stops early waves a magnet by the board: no window is still, so no
        # further pose, however long the board runs
        m.still(rest, disturb=(0.2, 700))
    else:
        m.still(rest)  # then the board lies still on the table
    return m


def _orient(target, tilt, i):
    R = sim_motion.target_orientation(target)
    if i < len(tilt):
        # A hand never places the board exactly: a small rotation about a body axis.
        axis, deg = tilt[i]
        R = matmul3(R, sim_motion.rot_axis(axis, deg * 3.141592653589793 / 180.0))
    return R


def _make_bus():
    sc = SCENARIO
    clock = BoardClock(time)   # the board's time module: real, or simulated (time.py beside)
    model = sim_errors.ErrorModel.from_calibration(sc["truth"], noise=sc.get("noise"),
                                                   gyro_bias=sc.get("gyro_bias"), seed=sc.get("seed", 1))
    if sc.get("board") == "nano33-rev2":  # BMI270 0x68 + BMM150 0x10 (sim_bmi270, sim_bmm150)
        import sim_bmi270
        return sim_bmi270.Rev2Bus(sim_bmi270.SimRev2(_motion(sc), model, clock, hall=sc.get("hall")), clock)
    from sim_lsm9ds1 import SimLSM9DS1   # imported only for this board: the Rev2 needs the heap
    chip = SimLSM9DS1(_motion(sc), model, clock)
    return SimBus(chip.devices(), clock)


class I2C:
    """machine.I2C: bus 0 has the simulated LSM9DS1 (0x6B accel/gyro, 0x1E magnetometer)."""

    def __init__(self, id=0, scl=None, sda=None, freq=400000, timeout=50000):
        global _bus
        if id != 0:
            raise ValueError("I2C(%r) doesn't exist on this board (only 0)" % (id,))
        if _bus is None:
            _bus = _make_bus()
        self._b = _bus

    def scan(self):
        return self._b.scan()

    def readfrom_mem(self, addr, reg, n, addrsize=8):
        return self._b.readfrom_mem(addr, reg, n, addrsize)

    def readfrom_mem_into(self, addr, reg, buf, addrsize=8):
        return self._b.readfrom_mem_into(addr, reg, buf, addrsize)

    def writeto_mem(self, addr, reg, buf, addrsize=8):
        return self._b.writeto_mem(addr, reg, buf, addrsize)


SoftI2C = I2C


class Pin:
    IN = 0
    OUT = 1
    PULL_UP = 2

    def __init__(self, id, mode=-1, pull=-1, value=None):
        self.id = id
        self._v = 0 if value is None else int(bool(value))

    def value(self, v=None):
        if v is None:
            return self._v
        self._v = int(bool(v))

    def on(self):
        self._v = 1

    def off(self):
        self._v = 0


def freq():
    return 125000000


def unique_id():
    return b"dipcal-sim"


def soft_reset():
    raise SystemExit(0)  # the pty harness restarts the interpreter, as a board reboots
