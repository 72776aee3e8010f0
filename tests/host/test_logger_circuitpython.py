"""The logger with the real ``adafruit-circuitpython-lsm9ds1`` on the simulated bus (CPython),
and dipcal's own reader through the same busio.I2C methods (CircuitPython's default path).

``sim_bus.SimBus`` speaks the busio.I2C methods adafruit_bus_device's I2CDevice uses
(try_lock, unlock, writeto, readfrom_into, writeto_then_readfrom); the library itself is
unmodified and runs its own reset, WHO_AM_I check, range setup and raw reads through it.
"""

import math
import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
for p in ("shared_model", "device", "tests/mp"):
    if os.path.join(ROOT, p) not in sys.path:
        sys.path.insert(0, os.path.join(ROOT, p))

adafruit_lsm9ds1 = pytest.importorskip("adafruit_lsm9ds1")

import _simkit as sim  # noqa: E402
from dipcal_device import drivers, logger, plans, sensors  # noqa: E402
from dipcal_device.lsm9ds1reg import LSM9DS1  # noqa: E402
from dipcal_model import logfile  # noqa: E402


def _board(motion, **kw):
    clock, chip, bus = sim.make_board(motion, **kw)
    return clock, chip, bus


def test_adafruit_driver_on_sim_bus_configured_and_true_units():
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(3000)
    clock, chip, bus = _board(motion)
    s = drivers.AdafruitLSM9DS1(bus)
    # the library's own writes are there: soft resets, then its ranges
    assert (0x6B, 0x22, b"\x05") in bus.writes and (0x1E, 0x21, b"\x0c") in bus.writes
    # its defaults (+-2 g, +-4 gauss, 245 dps) kept; rates set by dipcal (the library leaves the
    # magnetometer at its 10 Hz reset rate)
    assert s.meta["accel_range_g"] == 2 and s.meta["accel_sensitivity_mg_lsb"] == 0.061
    assert s.meta["mag_range_gauss"] == 4 and s.meta["gyro_range_dps"] == 245
    assert s.meta["mag_odr_hz"] == 80.0 and chip.m[0x20] == 0x7C
    assert s.meta["driver"] == "adafruit_lsm9ds1"
    clock.sleep_ms(200)
    out = [0.0] * 9
    s.read(out)
    acc, mag = chip.model.expected(motion.stills[0][2])
    for i in range(3):
        assert abs(out[i] - acc[i]) < 0.012
        assert abs(out[3 + i] - mag[i]) < 0.015
        assert abs(out[6 + i] - chip.model.gbias[i]) < 0.5
    # the library's own units agree (m/s2, gauss): its sensitivities are the datasheet's
    a = list(s.lsm.acceleration)
    m = list(s.lsm.magnetic)
    for i in range(3):
        assert abs(a[i] / 9.80665 - out[i]) < 0.01
        assert abs(m[i] - out[3 + i]) < 0.015


def test_adafruit_guided_session_file_and_parse(tmp_path):
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets)
    clock, chip, bus = _board(motion, xg_address=0x6A, mag_address=0x1C)
    s = drivers.AdafruitLSM9DS1(bus, mag_address=0x1C, xg_address=0x6A, accel_range_g=4)
    cap = sim.Capture()
    path = str(tmp_path / "log.csv")
    sess = logger.Session(s, plan="12", path=path, clock=clock, printer=cap)
    res = sess.run(max_ms=motion.duration_ms + 3000)
    assert res["reason"] == "complete" and res["poses"] == 12
    with open(path) as fh:
        log = logfile.parse(fh, path)
    assert len(log.rows) == 12 and log.problems == []
    assert log.meta["driver"] == "adafruit_lsm9ds1" and log.meta["accel_range_g"] == "4"
    assert log.meta["i2c_addresses"] == "xg=0x6a mag=0x1c"
    ia = log.index("ax")
    for row, seg in zip(log.rows, motion.stills):
        acc, mag = chip.model.expected(seg[2])
        for c in range(3):
            assert abs(row[ia + c] - acc[c]) < 5 * 0.002 / math.sqrt(row[log.index("n")]) + 3e-4
            assert abs(row[ia + 3 + c] - mag[c]) < 5 * 0.0025 / math.sqrt(row[log.index("n")]) + 3e-4


def test_circuitpython_stream_route_when_drive_read_only(tmp_path):
    """CIRCUITPY is read-only to code without a boot.py remount: out='auto' streams."""
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets[:3])
    clock, chip, bus = _board(motion)
    s = drivers.AdafruitLSM9DS1(bus)
    cap = sim.Capture()
    sess = logger.Session(s, plan="12", out="auto", path=str(tmp_path / "no" / "such" / "log.csv"),
                          clock=clock, printer=cap, statvfs=lambda p: (4096, 4096, 1000, 900, 900, 0, 0, 0, 0, 255))
    res = sess.run(max_ms=motion.duration_ms)
    assert [w for w in cap.tagged("WARN") if "read-only" in w]
    assert res["poses"] == 3 and res["path"] is None
    log = logfile.parse([x + "\n" for x in cap.tagged("LOG")], "serial")
    assert len(log.rows) == 3 and log.meta["driver"] == "adafruit_lsm9ds1"


def test_make_sensor_takes_the_adafruit_driver_when_asked():
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(1000)
    clock, chip, bus = _board(motion)
    s = sensors.make_sensor(i2c=bus, driver="adafruit_lsm9ds1", accel_range_g=8)
    assert isinstance(s, drivers.AdafruitLSM9DS1) and s.meta["accel_range_g"] == 8
    assert isinstance(s.lsm, adafruit_lsm9ds1.LSM9DS1_I2C)


def test_own_reader_on_busio_agrees_with_the_adafruit_driver():
    """The default path on CircuitPython: no adafruit_lsm9ds1, the same numbers."""
    motion = sim.Motion(sim.orientation((0.2, 0.5, -0.8))).still(3000)
    clock, chip, bus = _board(motion)
    s = LSM9DS1(bus)
    assert s.regs.__class__.__name__ == "MemRegs"  # SimBus has both; busio-only case below

    class BusioOnly:
        def __init__(self, b):
            self.try_lock, self.unlock, self.writeto = b.try_lock, b.unlock, b.writeto
            self.writeto_then_readfrom, self.readfrom_into = b.writeto_then_readfrom, b.readfrom_into

    clock, chip, bus = _board(motion)
    own = LSM9DS1(BusioOnly(bus), accel_range_g=2)
    ada = drivers.AdafruitLSM9DS1(bus)
    assert own.meta["accel_sensitivity_mg_lsb"] == ada.meta["accel_sensitivity_mg_lsb"] == 0.061
    clock.sleep_ms(100)
    a = [0.0] * 9
    b = [0.0] * 9
    c = [0.0] * 9
    own.read(a)
    ada.read(b)
    own.read(c)
    # the same sample, unless a new one arrived between the two reads (then b is the next)
    assert b in (a, c), (a, b, c)


def test_own_reader_guided_session_over_busio(tmp_path):
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets)
    clock, chip, bus = _board(motion)

    class BusioOnly:
        def __init__(self, b):
            self.try_lock, self.unlock, self.writeto = b.try_lock, b.unlock, b.writeto
            self.writeto_then_readfrom = b.writeto_then_readfrom

    s = LSM9DS1(BusioOnly(bus))
    path = str(tmp_path / "log.csv")
    sess = logger.Session(s, plan="12", path=path, clock=clock, printer=sim.Capture())
    res = sess.run(max_ms=motion.duration_ms + 3000)
    assert res["reason"] == "complete" and res["poses"] == 12
    with open(path) as fh:
        log = logfile.parse(fh, path)
    assert log.meta["driver"] == "dipcal lsm9ds1reg" and len(log.rows) == 12


# --- finding the bus on CircuitPython: a simulated board module (the real ``board``, ``busio``
# and ``digitalio`` exist only in CircuitPython firmware; their API is checked against
# circuitpython-stubs in test_circuitpython_stubs.py).
class _Pin:
    def __init__(self, name):
        self.name = name


class _NanoBoard:
    """The Arduino Nano 33 BLE Sense as CircuitPython shows it: nothing on the header pins
    (board.I2C() finds no pull-ups), the LSM9DS1 on the internal SCL1/SDA1 bus, powered
    through VDD_ENV with pull-ups on R_PULLUP."""

    def __init__(self, bus, header_bus=None):
        for n in ("SCL", "SDA", "SCL1", "SDA1", "VDD_ENV", "R_PULLUP"):
            setattr(self, n, _Pin(n))
        self.high = []
        self._bus = bus
        self._header = header_bus
        outer = self

        class busio:
            @staticmethod
            def I2C(scl, sda, frequency=100000):
                if (scl.name, sda.name) == ("SCL1", "SDA1"):
                    if outer.high != ["VDD_ENV", "R_PULLUP"]:
                        raise RuntimeError("No pull up found on SDA or SCL; check your wiring")
                    return outer._bus
                if (scl.name, sda.name) == ("SCL", "SDA") and outer._header is not None:
                    return outer._header
                raise RuntimeError("No pull up found on SDA or SCL; check your wiring")

        class digitalio:
            class DigitalInOut:
                def __init__(self, pin):
                    self.pin = pin

                def switch_to_output(self, value=False):
                    if value:
                        outer.high.append(self.pin.name)

        self.busio, self.digitalio = busio, digitalio

    def I2C(self):
        return self.busio.I2C(self.SCL, self.SDA)


@pytest.fixture
def cpbus():
    from dipcal_device import cpbus as mod
    mod._cp.clear()
    yield mod
    mod._cp.clear()


def test_nano33_internal_bus_is_found_and_powered(cpbus):
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(1000)
    clock, chip, bus = _board(motion)
    board = _NanoBoard(bus)
    i2c = cpbus.circuitpython_i2c(board, board.busio, board.digitalio)
    assert i2c is bus and board.high == ["VDD_ENV", "R_PULLUP"]
    s = LSM9DS1(i2c)
    assert s.meta["mag_odr_hz"] == 80.0
    # a second make_sensor (the self-check) reuses the bus and the pins it already holds
    assert cpbus.circuitpython_i2c(board, board.busio, board.digitalio) is bus
    assert board.high == ["VDD_ENV", "R_PULLUP"]


def test_lsm9ds1_on_the_header_bus_is_used_as_it_is(cpbus):
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(1000)
    clock, chip, bus = _board(motion)
    clock2, chip2, other = _board(motion)
    board = _NanoBoard(other, header_bus=bus)
    assert cpbus.circuitpython_i2c(board, board.busio, board.digitalio) is bus
    assert board.high == []


def test_pins_by_name_and_what_is_refused(cpbus):
    motion = sim.Motion(sim.orientation((0, 0, 1))).still(1000)
    clock, chip, bus = _board(motion)
    board = _NanoBoard(bus, header_bus=bus)
    assert cpbus.circuitpython_i2c(board, board.busio, board.digitalio, scl="SCL", sda="SDA") is bus
    cpbus._cp.clear()
    with pytest.raises(ValueError, match="board.SCL9 does not exist"):
        cpbus.circuitpython_i2c(board, board.busio, board.digitalio, scl="SCL9", sda="SDA")
    with pytest.raises(ValueError, match="give pin names"):
        cpbus.circuitpython_i2c(board, board.busio, board.digitalio, scl=5, sda=4)
    with pytest.raises(ValueError, match="both scl and sda"):
        cpbus.circuitpython_i2c(board, board.busio, board.digitalio, scl="SCL")
