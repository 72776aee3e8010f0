"""``drivers.AdafruitLSM9DS1`` with the real ``adafruit-circuitpython-lsm9ds1`` (CPython, on the
simulated bus): keyword names through ``make_sensor``, addresses of a driver object you made,
and dipcal's sensitivities checked against the library's own constants (a second source)."""

import os
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
for p in ("shared_model", "device", os.path.join("host", "dipcal", "simboard", "sensor")):
    if os.path.join(ROOT, p) not in sys.path:
        sys.path.insert(0, os.path.join(ROOT, p))

adafruit_lsm9ds1 = pytest.importorskip("adafruit_lsm9ds1", reason="pip install -e .[test]")

import _simkit as sim  # noqa: E402
import sim_lsm9ds1  # noqa: E402
from dipcal_device import drivers, sensors  # noqa: E402


def _board(**kw):
    return sim.make_board(sim.Motion(sim.orientation((0.2, -0.3, 0.93))).still(2000), **kw)


def test_make_sensor_translates_either_name_for_the_adafruit_adapter():
    clock, chip, bus = _board()
    s = sensors.make_sensor(i2c=bus, driver="adafruit_lsm9ds1", accel_scale=8, magnet_scale=12,
                            gyro_range_dps=500)
    assert isinstance(s, drivers.AdafruitLSM9DS1)
    assert s.meta["accel_range_g"] == 8 and s.meta["mag_range_gauss"] == 12
    assert s.meta["gyro_range_dps"] == 500 and chip.xg[0x20] >> 3 & 3 == 3
    with pytest.raises(ValueError) as e:
        sensors.make_sensor(i2c=bus, driver="adafruit_lsm9ds1", imu=None)
    assert "sensor keyword 'imu' unknown; use one of " in str(e.value) and "lsm" in str(e.value)


def test_a_driver_object_you_made_gives_its_bus_and_addresses():
    clock, chip, bus = _board(xg_address=0x6A, mag_address=0x1C)
    lsm = adafruit_lsm9ds1.LSM9DS1_I2C(bus, mag_address=0x1C, xg_address=0x6A)
    s = drivers.AdafruitLSM9DS1(lsm=lsm)            # no i2c, no addresses given
    assert s.meta["i2c_addresses"] == "xg=0x6a mag=0x1c" and chip.m[0x20] == 0x7C
    s = drivers.AdafruitLSM9DS1(bus, lsm=lsm)
    assert s.meta["i2c_addresses"] == "xg=0x6a mag=0x1c"
    # without a driver object the dies are looked for at both addresses
    s = drivers.AdafruitLSM9DS1(bus)
    assert s.meta["i2c_addresses"] == "xg=0x6a mag=0x1c"
    with pytest.raises(ValueError):
        drivers.AdafruitLSM9DS1()


def test_the_adapter_clears_the_magnetometer_offset_registers():
    clock, chip, bus = _board()
    lsm = adafruit_lsm9ds1.LSM9DS1_I2C(bus)
    for i in range(6):
        chip.m[0x05 + i] = 0x40 + i
    drivers.AdafruitLSM9DS1(lsm=lsm)
    assert bytes(chip.m[0x05:0x0B]) == bytes(6)


def test_sensitivities_and_range_codes_agree_with_adafruits_constants():
    """A second source for the datasheet's Table 3: the library's own constants."""
    from dipcal_device import lsm9ds1reg
    a = adafruit_lsm9ds1
    checked = 0
    for g in (2, 4, 8, 16):
        code = getattr(a, "ACCELRANGE_%dG" % g) >> 3
        assert lsm9ds1reg.ACCEL_FS[code] == (g, getattr(a, "_LSM9DS1_ACCEL_MG_LSB_%dG" % g)), g
        checked += 1
    for gauss in (4, 8, 12, 16):
        code = getattr(a, "MAGGAIN_%dGAUSS" % gauss) >> 5
        assert lsm9ds1reg.MAG_FS[code] == (gauss, getattr(a, "_LSM9DS1_MAG_MGAUSS_%dGAUSS" % gauss)), gauss
        checked += 1
    for dps in (245, 500, 2000):
        code = getattr(a, "GYROSCALE_%dDPS" % dps) >> 3
        rng, mdps = lsm9ds1reg.GYRO_FS[code]
        assert rng == dps and abs(mdps * 0.001 - getattr(a, "_LSM9DS1_GYRO_DPS_DIGIT_%dDPS" % dps)) < 1e-12
        checked += 1
    assert checked == 11
    # and the simulator converts with the same numbers (a third copy, so check it too)
    assert sim_lsm9ds1._ACC_SENS == tuple(s for _, s in lsm9ds1reg.ACCEL_FS)
    assert sim_lsm9ds1._MAG_SENS == tuple(s for _, s in lsm9ds1reg.MAG_FS)
    assert (sim_lsm9ds1._GYR_SENS[0], sim_lsm9ds1._GYR_SENS[1], sim_lsm9ds1._GYR_SENS[3]) == (8.75, 17.5, 70.0)
