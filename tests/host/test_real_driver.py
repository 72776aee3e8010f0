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
_PRELUDE = """
import sys
for p in %r:
    sys.path.insert(0, p)
import _simkit as sim
import lsm9ds1
from dipcal_device import drivers, sensors

def board(ms=2000, up=(0.2, -0.3, 0.93)):
    return sim.make_board(sim.Motion(sim.orientation(up)).still(ms))

def c16(regs, at):
    v = regs[at] | (regs[at + 1] << 8)
    return v - 65536 if v & 0x8000 else v
""" % ([DRIVER_DIR, os.path.join(ROOT, "device"), os.path.join(ROOT, "shared_model"),
        os.path.join(ROOT, "host", "dipcal", "simboard", "sensor"), os.path.join(ROOT, "tests", "mp")],)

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
            assert "sensor_kw" not in out["board_json"]["open"] or not out["board_json"]["open"]["sensor_kw"]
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
