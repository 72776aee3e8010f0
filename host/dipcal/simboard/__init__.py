"""A simulated LSM9DS1 board for the demo and the tests: no hardware needed.

The MicroPython unix port plays the board (``boardpty.BoardPty``: served on a pty, so the
real ``mpremote`` and every ``dipcal`` board command talk to it as to a USB board).  Its
"firmware" adds a simulated ``machine`` module whose I2C bus 0 carries a register-level
LSM9DS1 with known calibration errors, turned through the 12- or 24-pose plan by a
scripted hand in real time.  The simulator is in ``sensor/`` (MicroPython code, copied into
the firmware folder): ``sim_clock`` (time), ``sim_motion`` (the hand), ``sim_errors`` (the
true errors and noise), ``sim_bus`` (the I2C bus: {address: chip}) and the chips
(``sim_lsm9ds1``).  The device code reads it with
dipcal's own register-level reader (``dipcal_device.lsm9ds1reg``), as on a real board
where no driver is installed.

The board's clock is real time (the demo, ``dipcal live --sim``), or, when asked for with
``speed`` (or ``DIPCAL_SIM_SPEED`` in the environment, as the tests do), simulated: a
``time`` module beside ``machine`` (firmware/time.py) whose clock moves only by the board's
sleeps and the bus transfers, so the scripted hand, the chip's samples and the device code
all see the same times however loaded the host is; a sleep waits 1/``speed`` of its length
in real time ("max": none, the board runs as fast as it computes).

Example::

    from dipcal.simboard import SimBoard
    with SimBoard("/tmp/demo", truth_cal, plan="12") as board:
        subprocess.run(["dipcal", "install", "--port", board.port], timeout=60)
"""

import json
import os
import random
import shutil

from dipcal.errors import DipcalError
from dipcal.simboard.boardpty import BoardPty

HERE = os.path.dirname(os.path.abspath(__file__))
FIRMWARE_DIR = os.path.join(HERE, "firmware")
SENSOR_DIR = os.path.join(HERE, "sensor")
SIM_TIME = "time.py"              # in FIRMWARE_DIR: the board's simulated clock, copied when speed != 1
SPEED_ENV = "DIPCAL_SIM_SPEED"    # the speed when none is given: a number >= 1, or "max"
# The board's heap: 512K for the board, plus 64K for the simulator itself, whose modules and
# scripted hand live in the same interpreter but on no real board (the hand's moves of issue
# 15 and the FIFO grew them by a few KB, and the Rev2's self-check after a 12-pose session
# then ran out of 8 KB for the BMI270 driver's configuration blob).
HEAP = "576K"


def board_speed(speed=None):
    """The board clock's speed for scenario.json: 1.0 real time; N > 1 simulated time whose
    sleeps wait 1/N of their length; 0.0 ("max") sleeps that do not wait; None:
    $DIPCAL_SIM_SPEED, else 1."""
    where = "speed"
    if speed is None:
        speed = os.environ.get(SPEED_ENV, "1")
        where = SPEED_ENV
    if str(speed).strip().lower() == "max":
        return 0.0
    try:
        v = float(speed)
    except (TypeError, ValueError):
        v = None
    if v is None or not (v >= 1.0 and v < float("inf")):
        raise DipcalError("%s=%r: the simulated board's clock speed is a number >= 1 (1 = real time) "
                          "or max" % (where, speed))
    return v


def hand_error(n, max_deg, seed):
    """Per-pose small rotations (body axis, degrees) of a hand that places the board."""
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        v = [rng.gauss(0, 1) for _ in range(3)]
        s = sum(x * x for x in v) ** 0.5 or 1.0
        out.append([[x / s for x in v], rng.uniform(-max_deg, max_deg)])
    return out


def write_firmware(dest, truth, plan="12", seed=1, hold_ms=1600, move_ms=500, first_hold_ms=None,
                   hand_error_deg=8.0, noise=None, gyro_bias=None, speed=None, poses=None, board=None):
    """Lay out a firmware folder (machine.py, the sensor/ simulator modules, scenario.json);
    ``board`` "nano33-rev2": the Rev2's BMI270 + BMM150 instead of the LSM9DS1."""
    speed = board_speed(speed)
    os.makedirs(dest, exist_ok=True)
    for folder in (FIRMWARE_DIR, SENSOR_DIR):
        for name in os.listdir(folder):
            if name.endswith(".py") and (speed != 1.0 or folder != FIRMWARE_DIR or name != SIM_TIME):
                shutil.copyfile(os.path.join(folder, name), os.path.join(dest, name))
    if speed == 1.0 and os.path.exists(os.path.join(dest, SIM_TIME)):
        os.remove(os.path.join(dest, SIM_TIME))   # a folder laid out before, at another speed
    scenario = {"truth": truth, "plan": str(plan), "seed": int(seed), "hold_ms": int(hold_ms),
                "move_ms": int(move_ms), "hand_error": hand_error(24, hand_error_deg, seed), "speed": speed}
    if poses is not None:
        scenario["poses"] = int(poses)
    if first_hold_ms is not None:
        scenario["first_hold_ms"] = int(first_hold_ms)
    if noise:
        scenario["noise"] = noise
    if gyro_bias:
        scenario["gyro_bias"] = gyro_bias
    if board:
        scenario["board"] = board
    with open(os.path.join(dest, "scenario.json"), "w") as fh:
        json.dump(scenario, fh, indent=1)
    return dest


class SimBoard:
    """Flash folder + firmware folder + the pty server; ``port`` once started."""

    def __init__(self, workdir, truth, heap=HEAP, log=None, **scenario):
        self.workdir = os.path.abspath(workdir)
        self.flash = os.path.join(self.workdir, "board-flash")
        self.firmware = write_firmware(os.path.join(self.workdir, "board-firmware"), truth, **scenario)
        self.pty = BoardPty(self.flash, self.firmware, heap=heap, log=log)
        self.port = None

    def start(self):
        self.port = self.pty.start()
        return self.port

    def stop(self):
        self.pty.stop()

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc):
        self.stop()
        return False
