"""The two simulated boards of ``dipcal demo`` / ``dipcal live --sim`` (``--board``):

* ``nano33``: the Arduino Nano 33 BLE Sense (first revision): an LSM9DS1, read by dipcal's
  own register reader; no driver.
* ``nano33-rev2``: the Nano 33 BLE Sense Rev2: a BMI270 (0x68) and a BMM150 (0x10), read
  through micropython-lib's ``bmi270`` and ``bmm150`` drivers, which MicroPython's firmware
  for that board freezes.  The simulated firmware gets them the same way: the two driver
  files (from ``--drivers DIR``) go into its folder of built-in modules; without
  ``--drivers``, ``mpremote mip install bmi270 bmm150`` puts them on the simulated board's
  lib/ (needs micropython.org).  dipcal holds no copy.

Example::

    from dipcal.simboard import boards
    kw = boards.scenario("nano33-rev2")          # SimBoard keywords
    boards.add_drivers(board, "nano33-rev2", "path/to/micropython-lib/micropython/drivers/imu")
"""

import os
import shutil
import subprocess
import sys

from dipcal.errors import DipcalError

BOARDS = ("nano33", "nano33-rev2")
DRIVER_FILES = ("bmi270.py", "bmm150.py")
# Per-axis RMS noise of the Rev2's chips in g, gauss, dps (datasheets; dipcal_device.bosch)
REV2_NOISE = {"accel": 0.001, "mag": 0.006, "gyro": 0.05}


def describe(board):
    return ("Nano 33 BLE Sense Rev2 (BMI270 + BMM150, micropython-lib drivers)" if board == "nano33-rev2"
            else "Nano 33 BLE Sense (LSM9DS1, dipcal's own reader)")


def truth_kwargs(board):
    """simulate.make_truth keywords of the board's sensor."""
    if board == "nano33-rev2":
        return {"sensor": "NANO33-REV2", "mag_range_gauss": 13}
    return {}


# The BMI270 driver's configuration upload takes about 2.1 s of real time (a 1 ms sleep
# after each of its ~1550 register writes, 250 ms after the reset), and the scripted hand
# starts when the bus is opened: the first pose is held that much longer.
REV2_OPEN_MS = 2500


# The logger's still window on the Rev2 is 2 s (bosch.BMI270BMM150.still_ms), 1 s longer than
# on the LSM9DS1: the scripted hand holds each pose that much longer.
REV2_HOLD_EXTRA_MS = 1000


def scenario(board, first_hold_ms=2000, hold_ms=None):
    """SimBoard keywords of the board (the chip set, its noise, the first and later holds)."""
    if board == "nano33-rev2":
        out = {"board": "nano33-rev2", "noise": dict(REV2_NOISE),
               "first_hold_ms": first_hold_ms + REV2_OPEN_MS + REV2_HOLD_EXTRA_MS}
        if hold_ms is not None:
            out["hold_ms"] = hold_ms + REV2_HOLD_EXTRA_MS
        return out
    out = {"first_hold_ms": first_hold_ms}
    if hold_ms is not None:
        out["hold_ms"] = hold_ms
    return out


def _find(folder, name):
    for rel in (name, os.path.join(name[:-3], name)):      # flat, or micropython-lib's layout
        p = os.path.join(folder, rel)
        if os.path.isfile(p):
            return p
    return None


def find_drivers(folder):
    """{file name: path} of bmi270.py and bmm150.py in ``folder``; DipcalError naming what is missing."""
    if not os.path.isdir(folder):
        raise DipcalError("--drivers %s: no such folder" % folder)
    out = {}
    for name in DRIVER_FILES:
        p = _find(folder, name)
        if p is None:
            raise DipcalError("--drivers %s: no %s there (nor %s/%s); give the folder holding "
                              "micropython-lib's bmi270 and bmm150 drivers" % (folder, name, name[:-3], name))
        out[name] = p
    return out


def add_drivers(board_obj, board, drivers=None):
    """Before the simulated board starts: the Rev2 drivers as its built-in modules (from
    ``drivers``).  Returns a note for the user, or None when the board needs none."""
    if board != "nano33-rev2":
        return None
    if drivers:
        for name, path in find_drivers(drivers).items():
            compile_mpy(path, os.path.join(board_obj.firmware, name[:-3] + ".mpy"))
        return ("drivers bmi270, bmm150 built into the simulated firmware as .mpy (from %s), as frozen "
                "on the board" % drivers)
    return None


def mpy_cross():
    """MicroPython's mpy-cross beside this Python (the [demo] extra), else on PATH."""
    exe = os.path.join(os.path.dirname(sys.executable), "mpy-cross")
    return exe if os.path.exists(exe) else (shutil.which("mpy-cross") or "mpy-cross")


def compile_mpy(src, dest):
    """``src`` compiled to ``dest`` (.mpy): precompiled bytecode stands in for a frozen module
    (the BMI270 driver's source, with its 8 KB blob, needs more heap to compile than the board has)."""
    try:
        r = subprocess.run([mpy_cross(), "-o", dest, src], capture_output=True, text=True, timeout=120)
    except OSError as e:
        raise DipcalError("cannot run mpy-cross (%s): pip install mpy-cross, or install dipcal[demo]"
                          % (e.strerror or e))
    if r.returncode != 0:
        raise DipcalError("mpy-cross could not compile %s: %s" % (src, (r.stderr or r.stdout).strip()[:300]))


def mip_install(port, board, drivers=None):
    """Without --drivers: `mpremote mip install bmi270 bmm150` onto the started board."""
    if board != "nano33-rev2" or drivers:
        return None
    mpremote = os.path.join(os.path.dirname(sys.executable), "mpremote")
    if not os.path.exists(mpremote):
        mpremote = "mpremote"
    try:
        r = subprocess.run([mpremote, "connect", port, "mip", "install", "bmi270", "bmm150"],
                           capture_output=True, text=True, timeout=120)
    except (OSError, subprocess.TimeoutExpired) as e:
        r = None
        why = str(e)
    else:
        why = (r.stdout + r.stderr).strip().splitlines()[-1:] or ["exit %d" % r.returncode]
        why = why[0]
    if r is None or r.returncode != 0:
        raise DipcalError("the Rev2 board reads its chips through micropython-lib's bmi270 and bmm150 "
                          "drivers: `mpremote mip install bmi270 bmm150` failed (%s); give --drivers DIR, "
                          "a folder with bmi270.py and bmm150.py (micropython-lib's "
                          "micropython/drivers/imu)" % why)
    return "drivers bmi270, bmm150 installed on the simulated board with mpremote mip"
