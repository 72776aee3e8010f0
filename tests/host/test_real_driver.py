"""micropython-lib's real ``lsm9ds1`` driver, unmodified, on the simulated board.

The driver is loaded from ``../shared/thirdparty/micropython-lib/lsm9ds1/`` beside the repository
(its own folder, with its licence and commit; on a board it comes from ``mpremote mip
install lsm9ds1``).  Nothing of it is in this project, and no other test reads that folder
(tests/host/test_no_shared_reads.py, which always runs, checks that).  Without it, every
test here is skipped with that reason.

* Under the MicroPython unix port, on the simulated bus: ``dipcal_device.drivers.MipLSM9DS1``
  with the real driver, and each of its defects worked around (magnetometer ODR, sensitivities,
  FIFO state, 2000 dps code, ``calibrate_magnet``).
* A whole simulated-board session (install, record 12 poses, fit, push with the on-board
  self-check) with the real driver on the board's ``lib``, once with ``record --driver lsm9ds1``
  and once on the default path (dipcal's own reader), both held to the same accuracy.
"""

import json
import os
import re
import subprocess
import sys
import textwrap

import pytest

from conftest import run_dipcal

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DRIVER_DIR = os.path.normpath(os.path.join(ROOT, "..", "shared", "thirdparty", "micropython-lib", "lsm9ds1"))
DRIVER = os.path.join(DRIVER_DIR, "lsm9ds1.py")

if not os.path.isfile(DRIVER):
    pytest.skip("micropython-lib's lsm9ds1 driver not found at %s (../shared/thirdparty/"
                "micropython-lib/lsm9ds1/ beside the repository)" % DRIVER_DIR, allow_module_level=True)

MICROPYTHON = os.path.join(os.path.dirname(sys.executable), "micropython")

# Run under MicroPython with the driver's folder, the device code and the simulator on sys.path.
_OWN_PATHS = [os.path.join(ROOT, "device"), os.path.join(ROOT, "shared_model"),
              os.path.join(ROOT, "host", "dipcal", "simboard", "sensor"), os.path.join(ROOT, "tests", "mp")]
_C16 = """
def c16(regs, at):
    v = regs[at] | (regs[at + 1] << 8)
    return v - 65536 if v & 0x8000 else v
"""
_PRELUDE = """
import sys
for p in %r:
    sys.path.insert(0, p)
import _simkit as sim
import lsm9ds1
from dipcal_device import drivers, sensors

def board(ms=2000, up=(0.2, -0.3, 0.93)):
    return sim.make_board(sim.Motion(sim.orientation(up)).still(ms))
""" % ([DRIVER_DIR] + _OWN_PATHS,) + _C16

CHECKS = {
    "driver_is_the_real_one": """
        assert lsm9ds1.__file__.startswith(%r), lsm9ds1.__file__
        assert hasattr(lsm9ds1.LSM9DS1, "magent_id")      # upstream's spelling
        print("driver", lsm9ds1.__file__)
    """ % DRIVER_DIR,
    "mag_odr": """
        # Both magnetometer write rules: the datasheet's (no auto-increment without the
        # sub-address MSB, the default) and auto-increment on every multi-byte write.
        for autoinc in (False, True):
            clock, chip, bus = sim.make_board(sim.Motion(sim.orientation((0.2, -0.3, 0.93))).still(2000),
                                              mag_write_autoinc=autoinc)
            # The driver's default magnet_odr=80: 0x40 | (80 << 2) keeps only its low byte, 0x40
            imu = lsm9ds1.LSM9DS1(bus, magnet_scale=8)
            if autoinc:
                assert chip.m[0x20] == 0x40 and chip.mag_odr() == 0.625 and chip.mag_on()
                assert chip.m[0x21] == 0x20                      # its 8 gauss arrived
            else:
                # all five bytes land in CTRL_REG1_M, the last (0x00) stays: 0.625 Hz, and
                # CTRL_REG3_M keeps its reset value 0x03: powered down; range never set
                assert bus.writes_to(0x1E, 0x20) == [0x40, 0x20, 0x00, 0x08, 0x00]
                assert chip.m[0x20] == 0x00 and chip.m[0x22] == 0x03 and not chip.mag_on()
                assert chip.m[0x21] == 0x00
            s = drivers.MipLSM9DS1(imu=imu)
            assert chip.m[0x20] == 0x7C and chip.mag_odr() == 80.0 and chip.m[0x23] == 0x0C
            assert chip.mag_on() and chip.m[0x21] == 0x20 and s.meta["mag_range_gauss"] == 8
            assert s.meta["mag_odr_hz"] == 80.0 and s.meta["mag_mode"] == "ultra-high-performance"
            assert s.meta["accel_odr_hz"] == 59.5 and chip.xg_odr() == 59.5   # the driver's 952 Hz
            # every magnetometer write of the adapter is one byte
            n = len(bus.writes)
            s2 = drivers.MipLSM9DS1(imu=imu)
            assert [w for w in bus.writes[n:] if w[0] == 0x1E and len(w[2]) != 1] == []
            # Built by the adapter: magnet_odr=20 (0x50 fits a byte), then the logger's 0x7C
            clock, chip, bus = sim.make_board(sim.Motion(sim.orientation((0, 0, 1))).still(500),
                                              mag_write_autoinc=autoinc)
            s = drivers.MipLSM9DS1(i2c=bus)
            w = bus.writes_to(0x1E, 0x20)
            assert w[0] == 0x50 and w[-1] == 0x7C, w
            assert s.meta["driver"] == "micropython-lib lsm9ds1" and type(s.imu) is lsm9ds1.LSM9DS1
            print("mag write autoinc", autoinc, "ok")
        # a driver object without the scale attributes (another version): the chip's ranges kept
        class Bare:
            pass
        bare = Bare()
        bare.bus, bare.address_imu, bare.address_magnet = bus, 0x6B, 0x1E
        s = drivers.MipLSM9DS1(imu=bare)
        assert s.meta["mag_range_gauss"] == 4 and s.meta["mag_odr_hz"] == 80.0
    """,
    "sensitivities": """
        clock, chip, bus = board(up=(0.5, -0.4, 0.77))
        s = drivers.MipLSM9DS1(i2c=bus, accel_scale=16, gyro_scale=500, magnet_scale=8)
        assert s.meta["accel_sensitivity_mg_lsb"] == 0.732 and s.meta["gyro_sensitivity_mdps_lsb"] == 17.5
        assert s.meta["mag_sensitivity_mgauss_lsb"] == 0.29
        clock.sleep_ms(100)
        out = [0.0] * 9
        s.read(out)
        for i in range(3):
            assert abs(out[i] - c16(chip.xg, 0x28 + 2 * i) * 0.000732) < 1e-9
            assert abs(out[3 + i] - c16(chip.m, 0x28 + 2 * i) * 0.00029) < 1e-9
            assert abs(out[6 + i] - c16(chip.xg, 0x18 + 2 * i) * 0.0175) < 1e-9
        # the driver's own 32768/full-scale: +-16 g x0.667, gauss x0.842 at 8 gauss, dps x0.872
        a, m, g = s.imu.accel(), s.imu.magnet(), s.imu.gyro()
        # every one of the 9 ratios is checked: the pose and the gyro bias make each value
        # large enough that quantisation does not blur its ratio
        checked = 0
        for i in range(3):
            assert abs(out[i]) > 0.05 and abs(out[3 + i]) > 0.05 and abs(out[6 + i]) > 0.2, out
            assert abs(a[i] / out[i] - (16 / 32.768) / 0.732) < 1e-3, (a[i], out[i])
            assert abs(m[i] / out[3 + i] - (8 / 32.768) / 0.29) < 1e-3, (m[i], out[3 + i])
            assert abs(g[i] / out[6 + i] - (500 / 32.768) / 17.5) < 1e-3, (g[i], out[6 + i])
            checked += 3
        assert checked == 9
        # and the adapter's numbers are the simulated truth
        acc, mag = chip.model.expected(sim.orientation((0.5, -0.4, 0.77)))
        for i in range(3):
            assert abs(out[i] - acc[i]) < 0.03 and abs(out[3 + i] - mag[i]) < 0.03
    """,
    "gyro_2000dps_code": """
        clock, chip, bus = board()
        imu = lsm9ds1.LSM9DS1(bus, magnet_odr=20, gyro_scale=2000)
        assert (chip.xg[0x10] >> 3) & 3 == 2          # the driver's invalid FS_G code
        s = drivers.MipLSM9DS1(imu=imu)
        assert (chip.xg[0x10] >> 3) & 3 == 3 and s.meta["gyro_range_dps"] == 2000
        assert s.meta["gyro_sensitivity_mdps_lsb"] == 70.0
    """,
    "fifo_state": """
        clock, chip, bus = board()
        imu = lsm9ds1.LSM9DS1(bus, magnet_odr=20)
        assert chip.xg[0x2E] == 0xC0 and chip.xg[0x23] & 0x02   # continuous mode, FIFO_EN
        clock.sleep_ms(300)
        queued = bus.readfrom_mem(0x6B, 0x2F, 1)[0] & 0x3F
        assert queued >= 10, queued                              # OUT registers lag behind
        assert len([x for x, _ in zip(imu.iter_accel_gyro(), range(5))]) == 5
        s = drivers.MipLSM9DS1(imu=imu)
        assert chip.xg[0x2E] == 0x00 and chip.xg[0x23] & 0x02 == 0 and chip.xg[0x22] & 0x40
        clock.sleep_ms(300)
        assert bus.readfrom_mem(0x6B, 0x2F, 1)[0] == 0           # bypass: newest sample only
        assert list(imu.iter_accel_gyro()) == []
    """,
    "calibrate_magnet": """
        clock, chip, bus = board()
        imu = lsm9ds1.LSM9DS1(bus, magnet_odr=20)
        try:
            imu.calibrate_magnet((0.1, 0.1, 0.1))
        except TypeError as e:
            assert "list" in str(e), e
            # struct.pack("<HHH", list): MicroPython's message for a list where ints go
            print("calibrate_magnet raises", type(e).__name__, e)
        else:
            raise AssertionError("the driver's calibrate_magnet worked: the adapter may use it")
        # the hard-iron offset registers (0x05..0x0A), set by another program, are cleared by
        # the adapter and read back as zero
        for i in range(6):
            chip.m[0x05 + i] = 0x11 + i
        n = len(bus.writes)
        s = drivers.MipLSM9DS1(imu=imu)
        assert bytes(chip.m[0x05:0x0B]) == bytes(6)
        assert [(w[1], w[2]) for w in bus.writes[n:] if w[0] == 0x1E and w[1] < 0x0B] == \
            [(r, bytes(1)) for r in range(0x05, 0x0B)]
    """,
    "make_sensor_driver_option": """
        clock, chip, bus = board()
        s = sensors.make_sensor(i2c=bus, driver="lsm9ds1", accel_scale=8)
        assert isinstance(s, drivers.MipLSM9DS1) and s.meta["accel_range_g"] == 8
        assert s.meta["driver"] == "micropython-lib lsm9ds1"
        # dipcal's names reach the driver too, translated to its own
        clock, chip, bus = board()
        s = sensors.make_sensor(i2c=bus, driver="lsm9ds1", accel_range_g=16, mag_range_gauss=12,
                                gyro_range_dps=500, xg_address=0x6B)
        assert s.meta["accel_range_g"] == 16 and s.meta["mag_range_gauss"] == 12
        assert s.meta["gyro_range_dps"] == 500 and s.imu.accel_scale == 32768 / 16
        try:
            sensors.make_sensor(i2c=bus, driver="lsm9ds1", lsm=None)
        except ValueError as e:
            assert "sensor keyword 'lsm' unknown; use one of " in str(e) and "driver_class" in str(e), e
        else:
            raise AssertionError("lsm= accepted for the micropython-lib driver")
        # and through main_log, as a board file gives them
        from dipcal_device import main_log
        clock, chip, bus = board(4000)
        r = main_log.run(plan="12", i2c=bus, sensor_kw={"driver": "lsm9ds1", "accel_range_g": 8},
                         clock=clock, console=False, max_ms=200)
        assert r is not None and chip.xg[0x20] >> 3 & 3 == 3, r   # FS_XL 0b11: 8 g
    """,
}


def _micropython(code, tmp_path):
    src = tmp_path / "check.py"
    src.write_text(_PRELUDE + textwrap.dedent(code) + "\nprint('CHECK OK')\n")
    return subprocess.run([MICROPYTHON, "-X", "heapsize=512K", str(src)], capture_output=True,
                          text=True, timeout=120, cwd=str(tmp_path))


@pytest.mark.parametrize("name", sorted(CHECKS))
def test_adapter_with_the_real_driver_under_micropython(name, tmp_path):
    r = _micropython(CHECKS[name], tmp_path)
    assert r.returncode == 0 and "CHECK OK" in r.stdout, r.stdout + r.stderr
    if name == "mag_odr":
        assert "mag write autoinc False ok" in r.stdout and "mag write autoinc True ok" in r.stdout
    if name == "calibrate_magnet":
        assert "calibrate_magnet raises" in r.stdout


def _board_session(folder, driver, seed=2026, dip_deg=62.0):
    """install, record 12 poses, fit, push on a fresh simulated board; (truth, fitted, outputs)."""
    from dipcal import files, simulate
    from dipcal.simboard import SimBoard
    truth = simulate.make_truth(seed, accel_range_g=4, mag_range_gauss=4, dip_deg=dip_deg, field_gauss=0.48)
    os.makedirs(folder)
    log = os.path.join(folder, "poses.csv")
    cal = os.path.join(folder, "calibration.json")
    out = {}
    with SimBoard(folder, truth, plan="12", seed=seed, hold_ms=1500, move_ms=400, first_hold_ms=2000) as board:
        if driver:
            # the driver's file onto the board's lib through mpremote, where `mip install` puts it
            mpremote = os.path.join(os.path.dirname(sys.executable), "mpremote")
            r = subprocess.run([mpremote, "connect", board.port, "fs", "mkdir", ":lib", "+",
                                "fs", "cp", DRIVER, ":lib/lsm9ds1.py"], capture_output=True, text=True,
                               timeout=60)
            assert r.returncode == 0, r.stdout + r.stderr
            with open(DRIVER, "rb") as a, open(os.path.join(board.flash, "lib", "lsm9ds1.py"), "rb") as b:
                assert a.read() == b.read()
        for step, args in (("install", ["install", "--port", board.port]),
                           ("record", ["record", "--port", board.port, "--plan", "12", "-o", log]
                            + (["--driver", driver] if driver else [])),
                           ("fit", ["fit", log, "-o", cal, "--dip", dip_deg]),
                           ("push", ["push", cal, "--port", board.port])):
            r = run_dipcal(*args, timeout=240)
            assert r.returncode == 0, (step, r.stdout[-3000:], r.stderr)
            out[step] = r.stdout
        with open(os.path.join(board.flash, "dipcal_board.json")) as fh:
            out["board_json"] = json.load(fh)
    return truth, files.read_calibration(cal), out, log


def test_whole_session_with_the_real_driver_as_accurate_as_the_default_path(tmp_path):
    from dipcal import simulate
    from dipcal_model import logfile
    results = {}
    for label, driver in (("real driver", "lsm9ds1"), ("own reader", None)):
        truth, fitted, out, log = _board_session(str(tmp_path / label.replace(" ", "_")), driver)
        with open(log) as fh:
            meta = logfile.parse(fh, log).meta
        assert "12/12 poses" in out["record"], out["record"][-2000:]
        assert "no driver to install" in out["install"]
        check = re.search(r"\|f\| = ([\d.]+)\s+\|m\| = ([\d.]+)", out["push"])
        assert check, out["push"][-2000:]
        assert abs(float(check.group(1)) - 1) < 0.01 and abs(float(check.group(2)) - 1) < 0.01
        if driver:
            assert meta["driver"] == "micropython-lib lsm9ds1"
            assert "driver lsm9ds1 is also present" in out["install"]
            # the self-check after push reopened the sensor with the same driver
            assert out["board_json"]["open"]["sensor_kw"] == {"driver": "lsm9ds1"}
        else:
            assert meta["driver"] == "dipcal lsm9ds1reg"
            assert "also present" not in out["install"]   # the simulated firmware has no driver
            # opened with its FIFO for the session's gyro moves: the self-check reopens it so
            assert out["board_json"]["open"]["sensor_kw"] == {"fifo": True}
        assert meta["mag_odr_hz"] == "80.0" and meta["accel_sensitivity_mg_lsb"] == "0.122"
        results[label] = simulate.evaluate(fitted, truth)
    print(json.dumps(results, indent=1))
    for label, e in results.items():
        # the demo test's heading threshold, and the same bounds for both paths
        assert e["heading_rms_deg"] < 0.5, (label, e)
        assert e["accel_TTt_rel"] < 0.01 and e["mag_TTt_rel"] < 0.01, (label, e)
        assert e["accel_h_err"] < 0.002 and e["mag_h_err"] < 0.002, (label, e)
        assert abs(e["dip_error_deg"]) < 0.5, (label, e)
    # same accuracy: the real driver's path is within a factor 2 (+0.05 deg) of the default's
    a, b = results["real driver"], results["own reader"]
    assert a["heading_rms_deg"] < 2 * b["heading_rms_deg"] + 0.05, results


# ---------------------------------------------------------------- Rev2: bmi270 + bmm150
# micropython-lib's bmi270 and bmm150 drivers, unmodified, from the same shared folder (on a
# board they are frozen, or `mpremote mip install bmi270 bmm150`), on the simulated Rev2
# (host/dipcal/simboard/sensor/sim_bmi270.py, sim_bmm150.py).
LIB_DIR = os.path.dirname(DRIVER_DIR)
BMI270_DIR = os.path.join(LIB_DIR, "bmi270")
BMM150_DIR = os.path.join(LIB_DIR, "bmm150")
_HAVE_REV2 = all(os.path.isfile(os.path.join(d, n + ".py")) for d, n in ((BMI270_DIR, "bmi270"), (BMM150_DIR, "bmm150")))
rev2 = pytest.mark.skipif(not _HAVE_REV2, reason="micropython-lib's bmi270/bmm150 drivers not found in %s" % LIB_DIR)


def config_blob():
    """The BMI270 driver's configuration bytes, read from its own file (no copy in the project)."""
    import ast
    with open(os.path.join(BMI270_DIR, "bmi270.py"), encoding="utf-8") as fh:
        tree = ast.parse(fh.read())
    for node in tree.body:
        if isinstance(node, ast.Assign) and getattr(node.targets[0], "id", "") == "_CONFIG_DATA":
            return ast.literal_eval(node.value.args[0])
    raise AssertionError("no _CONFIG_DATA in the bmi270 driver")


_PRELUDE_REV2 = """
import sys
for p in %r:
    sys.path.insert(0, p)
import time
import _simkit as sim
import sim_bmi270 as s2
import sim_bmm150
import bmi270, bmm150
from dipcal_device import sensors
from dipcal_device.bosch import BMI270BMM150

UP = (0.3, -0.5, 0.81)

def board(ms=20000, up=UP, hall=None, trims=None):
    return s2.make_board(sim.Motion(sim.orientation(up)).still(ms), hall=hall, trims=trims)
""" % ([BMI270_DIR, BMM150_DIR] + _OWN_PATHS,) + _C16

CHECKS_REV2 = {
    "bmi270_config_upload_and_status": """
        assert bmi270.__file__.startswith(%r), bmi270.__file__
        clock, chips, bus = board()
        chip = chips.imu
        assert bus.readfrom_mem(0x68, 0x00, 1)[0] == 0x24 and chip.r[0x21] == 0x00   # not_init
        imu = bmi270.BMI270(bus)
        assert chip.r[0x21] == 0x01 and chip.resets == 1        # init_ok after the soft reset
        assert chip.r[0x7D] == 0x0E and chip.r[0x7C] == 0x02    # acc, gyr, temp on; no power save
        # the driver's ACC_CONF for its 100 Hz default: 0xA | 8 = 0x0A (400 Hz, power-optimised)
        assert chip.r[0x40] == 0x0A and s2.odr_hz(chip.r[0x40] & 15) == 400.0
        print("CONFIG", chip.config.hex())
        # an upload that stops short is refused: init_err
        clock2, chips2, bus2 = board()
        bus2.writeto_mem(0x68, 0x7C, b"\\x00")
        bus2.writeto_mem(0x68, 0x59, b"\\x00")
        bus2.writeto_mem(0x68, 0x5B, b"\\x00")
        bus2.writeto_mem(0x68, 0x5C, b"\\x00")
        bus2.writeto_mem(0x68, 0x5E, bytes(16))
        bus2.writeto_mem(0x68, 0x59, b"\\x01")
        assert chips2.imu.r[0x21] == 0x02
        # with power save still on, the same driver cannot load it: its own error
        clock3, chips3, bus3 = board()
        chips3.imu.write = (lambda w: lambda a, r, d: None if r == 0x7C else w(a, r, d))(chips3.imu.write)
        try:
            bmi270.BMI270(bus3)
        except OSError as e:
            assert "Init sequence failed" in str(e), e
        else:
            raise AssertionError("upload with adv_power_save accepted")
    """ % BMI270_DIR,
    "bmi270_bmm150_units_and_settings": """
        for ar, gr in ((4, 500), (8, 2000), (2, 125)):
            clock, chips, bus = board()
            s = BMI270BMM150(bus, accel_range_g=ar, gyro_range_dps=gr, xg_odr_hz=50)
            m = s.meta
            assert m["sensor"] == "NANO33-REV2" and m["driver"] == "micropython-lib bmi270 + bmm150", m
            assert m["accel_range_g"] == ar and m["gyro_range_dps"] == gr and m["mag_range_gauss"] == 13
            assert abs(m["accel_sensitivity_mg_lsb"] - 1000.0 * ar / 32768) < 1e-5
            assert abs(m["gyro_sensitivity_mdps_lsb"] - 1000.0 * gr / 32768) < 1e-3
            # ACC_CONF / GYR_CONF rewritten 0xA0 | odr: 50 Hz, performance mode, normal bandwidth
            assert chips.imu.r[0x40] == 0xA7 and chips.imu.r[0x42] == 0xA7, (chips.imu.r[0x40], chips.imu.r[0x42])
            assert m["accel_odr_hz"] == 50.0 and m["gyro_odr_hz"] == 50.0 and m["mag_odr_hz"] == 30
            # BMM150 regular preset: 9 and 15 repetitions
            assert chips.mag.repetitions() == (9, 15) and "regular preset" in m["mag_mode"]
            assert 3.0 < m["mag_sensitivity_mgauss_lsb"] < 4.0, m        # ~0.36 uT per count
            assert m["mag_hall_at_open"] == sim_bmm150.HALL
            clock.sleep_ms(200)
            out = [0.0] * 9
            s.read(out)
            for i in range(3):
                assert out[i] == c16(chips.imu.r, 0x0C + 2 * i) * ar / 32768.0
                assert out[6 + i] == c16(chips.imu.r, 0x12 + 2 * i) * gr / 32768.0
                # the driver's compensation returns the simulated field to half a count
                assert abs(out[3 + i] * 100.0 - chips.mag.last_field_ut[i]) < 0.2, (i, out, chips.mag.last_field_ut)
            acc, mag = chips.model.expected(sim.orientation(UP))
            for i in range(3):
                assert abs(out[i] - acc[i]) < 0.006 and abs(out[3 + i] - mag[i]) < 0.03, (out, acc, mag)
                assert abs(out[6 + i] - chips.model.gbias[i]) < 0.3
            assert 0.0010 < s.noise["accel"] < 0.0015 and 0.0060 < s.noise["mag"] < 0.0065, s.noise
        # settings the chip cannot take, each a one-line error
        for kw, want in (({"accel_range_g": 3}, "accel range"), ({"xg_odr_hz": 70}, "data rate"),
                         ({"counts": True}, "counts"), ({"mag_range_gauss": 4}, "one range")):
            try:
                BMI270BMM150(board()[2], **kw)
            except ValueError as e:
                assert want in str(e), e
            else:
                raise AssertionError(kw)
        print("units ok")
    """,
    "bmm150_compensation_hall_and_trims": """
        # a part with negative trims: the driver reads them unsigned
        clock, chips, bus = board(trims={"dig_x1": -2, "dig_z4": -70})
        mag = bmm150.BMM150(bus)
        assert chips.mag.powered() and chips.mag.normal()
        assert (mag.trim_x1, mag.trim_z4, mag.trim_xy2) == (254, 65466, 253)
        clock.sleep_ms(100)
        v = mag.magnet()
        want = chips.mag.last_field_ut
        assert abs(v[0] - want[0]) > 100 and abs(v[2] - want[2]) > 100, (v, want)
        s = BMI270BMM150(imu=bmi270.BMI270(bus), mag=mag)
        assert (mag.trim_x1, mag.trim_z4, mag.trim_xy2) == (-2, -70, -3)
        clock.sleep_ms(100)
        v = mag.magnet()
        want = chips.mag.last_field_ut
        for i in range(3):
            assert abs(v[i] - want[i]) < 0.2, (v, want)
        # the default part
        clock, chips, bus = board()
        mag = bmm150.BMM150(bus)
        s = BMI270BMM150(imu=bmi270.BMI270(bus), mag=mag)
        # at other hall values (temperature), the same field gives other counts, and the
        # compensation still returns it
        for hall in (6100, 6700, 7300):
            chips.mag.hall = hall
            clock.sleep_ms(50)
            v = mag.magnet()
            b = chips.mag.last_field_ut
            for i in range(3):
                assert abs(v[i] - b[i]) < 0.2, (hall, v, b)
            clock.sleep_ms(50)
            print("hall", hall, "raw", mag.magnet_raw()[:3])
        # suspend: chip id reads 0, and the driver says what it found
        clock, chips, bus = board()
        chips.mag.write = (lambda w: lambda a, r, d: None if r == 0x4B else w(a, r, d))(chips.mag.write)
        try:
            BMI270BMM150(bus)
        except OSError as e:
            assert "no BMM150 (chip id 0x32)" in str(e) and "0x10: No BMM150 device was found" in str(e), e
        else:
            raise AssertionError("a suspended BMM150 accepted")
    """,
    "bmm150_data_ready_without_sleeping": """
        clock, chips, bus = board()
        s = BMI270BMM150(bus)
        out = [0.0] * 9
        n0 = chips.mag.samples
        t0 = time.ticks_ms()
        seen = []
        for i in range(50):            # 1 s at the logger's 20 ms: the BMM150 gives 30 samples
            clock.sleep_ms(20)
            s.read(out)
            # always the newest sample (the chip's field, to half a count), new or held
            seen.append(max([abs(out[3 + k] * 100.0 - chips.mag.last_field_ut[k]) for k in range(3)]))
        took = time.ticks_diff(time.ticks_ms(), t0)
        assert took < 500, took        # no 30 ms sleeps for data ready
        new = chips.mag.samples - n0
        assert 28 <= new <= 32, new
        assert max(seen) < 0.2, seen
    """,
    "make_sensor_finds_bmi270_and_bmm150": """
        clock, chips, bus = board()
        s = sensors.make_sensor(i2c=bus)
        assert isinstance(s, BMI270BMM150) and s.meta["i2c_addresses"] == "imu=0x68 mag=0x10"
        s = sensors.make_sensor(i2c=board()[2], driver="bmi270", accel_range_g=8)
        assert s.meta["accel_range_g"] == 8
        # an LSM9DS1 board: the own reader, as before
        clock, chip, lbus = sim.make_board(sim.Motion(sim.orientation(UP)).still(2000))
        s = sensors.make_sensor(i2c=lbus)
        assert s.meta["driver"] == "dipcal lsm9ds1reg"
        try:
            sensors.make_sensor(i2c=lbus, driver="bmi270")
        except OSError as e:
            assert "no BMI270 (chip id 0x24) at 0x68 or 0x69" in str(e), e
        else:
            raise AssertionError("bmi270 on an LSM9DS1 board")
        # nothing on the bus: one line naming both revisions' chips
        class Empty:
            def readfrom_mem(self, a, r, n):
                raise OSError(19)
            def readfrom_mem_into(self, a, r, b):
                raise OSError(19)
            def writeto_mem(self, a, r, b):
                raise OSError(19)
        try:
            sensors.make_sensor(i2c=Empty())
        except OSError as e:
            assert "no LSM9DS1" in str(e) and "no BMI270 either" in str(e), e
            print("empty bus:", e)
        else:
            raise AssertionError("empty bus")
        # and through main_log, as `dipcal record` runs it
        from dipcal_device import main_log
        clock, chips, bus = board(8000)
        r = main_log.run(plan="12", i2c=bus, clock=clock, console=False, max_ms=300)
        assert r is not None and chips.imu.r[0x40] == 0xA8, r
    """,
}


@rev2
@pytest.mark.parametrize("name", sorted(CHECKS_REV2))
def test_rev2_adapter_with_the_real_drivers_under_micropython(name, tmp_path):
    src = tmp_path / "check.py"
    src.write_text(_PRELUDE_REV2 + textwrap.dedent(CHECKS_REV2[name]) + "\nprint('CHECK OK')\n")
    r = subprocess.run([MICROPYTHON, "-X", "heapsize=1M", str(src)], capture_output=True, text=True,
                       timeout=180, cwd=str(tmp_path))
    assert r.returncode == 0 and "CHECK OK" in r.stdout, r.stdout[-3000:] + r.stderr
    if name == "bmi270_config_upload_and_status":
        line = [ln for ln in r.stdout.splitlines() if ln.startswith("CONFIG ")][0]
        # the chip holds exactly the driver's blob, uploaded at the addresses it gave
        assert bytes.fromhex(line[7:]) == config_blob() and len(config_blob()) == 8192
    if name == "bmm150_compensation_hall_and_trims":
        raws = [ln for ln in r.stdout.splitlines() if ln.startswith("hall ")]
        assert len(raws) == 3 and len(set(ln.split("raw")[1] for ln in raws)) == 3, raws


@rev2
def test_rev2_demo_with_the_real_bmi270_and_bmm150_drivers(tmp_path):
    """`dipcal demo --board nano33-rev2`: install, record, fit, report, push with the on-board
    check on the simulated Rev2, the drivers built into its firmware as .mpy; then export."""
    folder = tmp_path / "demo"
    r = run_dipcal("demo", "--board", "nano33-rev2", "--drivers", LIB_DIR, "--dir", folder, timeout=300)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr
    lines = r.stdout.strip().splitlines()
    m = re.fullmatch(r"heading error after calibration: (\d+\.\d\d) deg RMS", lines[-1])
    assert m, lines[-1]
    after = float(m.group(1))
    assert after <= 0.3, r.stdout[-3000:]
    crb = re.fullmatch(r"heading error expected from the BMM150's noise \(Cramer-Rao, 6\.\d mgauss, "
                       r"1\.\d mg per sample\): (\d+\.\d\d) deg RMS", lines[-2])
    assert crb, lines[-2]
    # one session's error scatters about the bound (tests/host/test_rev2_crb.py holds the
    # bound against the solver over 40 sessions); it is not far above it
    assert after < 2.0 * float(crb.group(1)) + 0.02, (after, crb.group(1))
    summary = json.loads((folder / "summary.json").read_text())
    assert abs(summary["heading_crb_deg"] - float(crb.group(1))) < 0.006
    before = float(re.search(r"heading error before calibration: (\d+\.\d\d) deg RMS", r.stdout).group(1))
    assert before > 10 * after
    assert "as .mpy" in r.stdout and "12/12 poses" in r.stdout
    assert "drivers bmi270, bmm150 are present: a Rev2 board (BMI270 + BMM150) is read through them" in r.stdout
    assert sorted(os.listdir(folder / "board-firmware")) >= ["bmi270.mpy", "bmm150.mpy"]
    assert not any(n.startswith("bmi270") or n.startswith("bmm150") for n in os.listdir(folder / "board-flash" / "lib"))
    from dipcal_model import logfile
    with open(folder / "poses.csv") as fh:
        text = fh.read()
    assert "# driver: micropython-lib bmi270 + bmm150\n" in text
    log = logfile.parse(text.splitlines(True), "poses.csv")
    assert len(log.rows) == 12 and log.meta["sensor"] == "NANO33-REV2" and not log.problems
    assert log.meta["mag_mode"].startswith("regular preset") and log.meta["accel_odr_hz"] == "100.0"
    # the fit held the board's axis map against the data, and they agree
    assert "axis map: accel (x,y,z) = mag (+x,+y,+z) (NANO33-REV2, det +1); the data agree" in r.stdout
    check = re.search(r"\|f\| = ([\d.]+)\s+\|m\| = ([\d.]+)", r.stdout)
    # the self-check averages 16 reads over 320 ms: about 10 BMM150 samples of 6 mgauss noise
    # per axis, 0.4 % of the field; 0.02 is 5 of those, the LSM9DS1 tests' 0.01 is 2.5
    assert check and abs(float(check.group(1)) - 1) < 0.01 and abs(float(check.group(2)) - 1) < 0.02
    cal = json.loads((folder / "calibration.json").read_text())
    assert cal["sensor"]["name"] == "NANO33-REV2" and cal["sensor"]["mag_range_gauss"] == 13
    for target, name in (("c", "rev2_cal.h"), ("micropython", "rev2_cal.py"), ("mag_cal", "rev2_mag_cal.json")):
        out = tmp_path / name
        e = run_dipcal("export", folder / "calibration.json", "--to", target, "-o", out)
        assert e.returncode == 0 and out.stat().st_size > 0, e.stdout + e.stderr


@rev2
def test_rev2_live_sim_with_the_real_bmi270_and_bmm150_drivers(tmp_path):
    r = run_dipcal("live", "--sim", "--board", "nano33-rev2", "--drivers", LIB_DIR, "--json", "--seconds", "6",
                   "--dir", tmp_path / "live", timeout=300)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-3000:]
    ups = [json.loads(ln) for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert len(ups) >= 30, r.stdout[-2000:]
    for u in ups:
        assert abs(sum(x * x for x in u["f"]) ** 0.5 - 1) < 0.02 and abs(sum(x * x for x in u["b"]) ** 0.5 - 1) < 0.03, u
    assert sum(1 for u in ups if u["heading_deg"] is not None) >= 30


def test_rev2_demo_names_a_wrong_drivers_folder(tmp_path):
    r = run_dipcal("demo", "--board", "nano33-rev2", "--drivers", tmp_path, "--dir", tmp_path / "d")
    assert r.returncode == 1 and "no bmi270.py there" in r.stderr, r.stderr
