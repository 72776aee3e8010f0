"""The device's copies of shared constants agree with their one home (portable).

sensors keeps its own standard gravity: importing dipcal_model.settings for it would cost
the logger 1.6 KB of heap (tools/bench_board_mem.py, main_log 41.3 -> 42.9 KB as .mpy)."""

from _mptest import check
from dipcal_device import lsm9ds1reg, sensors
from dipcal_model import settings


def test_standard_gravity_is_settings_g0():
    check(sensors._G0 == settings.G0, "sensors._G0 %r, settings.G0 %r", sensors._G0, settings.G0)
    ms2 = sensors._DEFAULT_NOISE["accel"]["m/s2"]
    check(ms2 == sensors.NOISE_ACCEL_G * settings.G0, "accel noise in m/s2 %r", ms2)


def test_lsm9ds1_reader_takes_the_sensors_noise_defaults():
    for name in ("NOISE_ACCEL_G", "NOISE_MAG_GAUSS", "NOISE_GYRO_DPS"):
        a = getattr(lsm9ds1reg, name)
        b = getattr(sensors, name)
        check(a is b or a == b, "%s: lsm9ds1reg %r, sensors %r", name, a, b)
