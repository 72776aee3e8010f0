"""Sensors for the pose logger: dipcal's own LSM9DS1 reader by default, a driver you have, or a function.

Every sensor has the same small interface used by ``dipcal_device.logger``::

    sensor.read(out)      # fill out[0:3] accel, out[3:6] mag, out[6:9] gyro (if has_gyro)
    sensor.has_gyro       # bool
    sensor.meta           # dict for the log header: units, ranges, rates, sensitivities, driver
    sensor.noise          # dict accel/mag/gyro: per-axis RMS noise in the logged units
    sensor.mag_per_gauss  # logged mag units per gauss (1 for gauss, 100 for uT, 1/LSB for counts)

* ``make_sensor()``: the chip found on the bus.  A BMI270 answering at 0x68/0x69 (the Nano
  33 BLE Sense Rev2: BMI270 + BMM150) is read through micropython-lib's ``bmi270`` and
  ``bmm150`` drivers (``dipcal_device.bosch``); otherwise the LSM9DS1 through
  ``dipcal_device.lsm9ds1reg`` (no driver package needed) on machine.I2C or, on
  CircuitPython, board.I2C() (or the internal SCL1/SDA1 bus of boards such as the Arduino
  Nano 33 BLE Sense, see ``dipcal_device.cpbus``).  ``driver=`` forces one:
  "dipcal" (own LSM9DS1 reader), "bmi270" (BMI270 + BMM150), "lsm9ds1" /
  "adafruit_lsm9ds1" (that driver through its adapter in ``dipcal_device.drivers``).
* ``FunctionSensor``: any other IMU.

Examples::

    from dipcal_device import sensors
    s = sensors.make_sensor(scl=5, sda=4)                     # machine.I2C(0, scl=Pin(5), sda=Pin(4))
    s = sensors.make_sensor()                                 # CircuitPython: board.I2C(), else SCL1/SDA1
    s = sensors.make_sensor(i2c=my_i2c, accel_range_g=8)      # any machine.I2C or busio.I2C
    s = sensors.FunctionSensor(lambda: (imu.accel(), imu.mag()), accel_unit="g", mag_unit="uT")
"""

import math

# Default RMS noise per axis (typical MEMS parts on a table; say noise= for yours): of a
# FunctionSensor and of the LSM9DS1 reader (lsm9ds1reg takes these).
NOISE_ACCEL_G = 0.003
NOISE_MAG_GAUSS = 0.003
NOISE_GYRO_DPS = 0.2
_G0 = 9.80665  # settings.G0: importing it would cost the logger 1.6 KB (tests/mp/test_sensor_constants)
DRIVERS = ("dipcal", "lsm9ds1", "adafruit_lsm9ds1", "bmi270")
# make_sensor's keywords, pairs of dipcal's name and micropython-lib's ("-": none).  Either is
# taken for every driver and handed on under the name that driver's adapter uses (the
# micropython-lib one for driver="lsm9ds1", dipcal's for the others).  One string: split
# only when called.
_KEYWORDS = ("accel_range_g accel_scale gyro_range_dps gyro_scale mag_range_gauss magnet_scale "
             "xg_address address_imu mag_address address_magnet xg_odr_hz - mag_odr_hz - "
             "counts - noise - fifo -")


def _sensor_kw(driver, kw):
    names = _KEYWORDS.split()
    extra = ("imu driver_class" if driver == "lsm9ds1" else
             "lsm" if driver == "adafruit_lsm9ds1" else
             "imu mag sensor" if driver == "bmi270" else "").split()
    out = {}
    for k in kw:
        if k == "fifo" and driver != "dipcal":
            raise ValueError("sensor keyword 'fifo' needs dipcal's own LSM9DS1 reader (driver "
                             "dipcal); the %s driver gives one polled gyro sample per read" % driver)
        if k in extra:
            out[k] = kw[k]
            continue
        if k == "-" or k not in names:
            ok = [n for n in names if n != "-"] + extra
            ok.sort()
            raise ValueError("sensor keyword %r unknown; use one of %s" % (k, ", ".join(ok)))
        i = names.index(k) & ~1
        theirs = names[i + 1]
        out[theirs if driver == "lsm9ds1" and theirs != "-" else names[i]] = kw[k]
    return out


_DEFAULT_NOISE = {
    "accel": {"g": NOISE_ACCEL_G, "m/s2": NOISE_ACCEL_G * _G0},
    "mag": {"gauss": NOISE_MAG_GAUSS, "uT": NOISE_MAG_GAUSS * 100.0},
    "gyro": {"dps": NOISE_GYRO_DPS, "rad/s": NOISE_GYRO_DPS * math.pi / 180.0},
}


class FunctionSensor:
    """Any IMU: ``fn()`` returns (accel, mag) or (accel, mag, gyro), each a 3-sequence.

    Say the units (accel g|m/s2|counts, mag gauss|uT|counts, gyro dps|rad/s|counts); for counts
    give ``noise={"accel": .., "mag": .., "gyro": ..}`` in counts (and the sensitivity in
    ``meta``).  ``meta`` adds header keys (sensor, ranges, rates: please record them).
    """

    def __init__(self, fn, accel_unit="g", mag_unit="gauss", gyro_unit="dps", has_gyro=None,
                 noise=None, meta=None, field_gauss_per_unit=None):
        if not callable(fn):
            raise ValueError("fn must be a function returning (accel, mag[, gyro])")
        self.fn = fn
        first = fn()
        if len(first) < 2:
            raise ValueError("fn() must return (accel, mag) or (accel, mag, gyro), got %d items" % len(first))
        if has_gyro is None:
            has_gyro = len(first) > 2 and first[2] is not None
        self.has_gyro = has_gyro
        noise = noise or {}
        n = {}
        for kind, unit in (("accel", accel_unit), ("mag", mag_unit), ("gyro", gyro_unit)):
            if kind in noise:
                n[kind] = noise[kind]
            elif unit in _DEFAULT_NOISE[kind]:
                n[kind] = _DEFAULT_NOISE[kind][unit]
            elif kind == "gyro" and not has_gyro:
                n[kind] = 1.0
            else:
                raise ValueError("%s unit %r: give noise={'%s': RMS noise per axis in %s}"
                                 % (kind, unit, kind, unit))
        self.noise = n
        if mag_unit == "gauss":
            self.mag_per_gauss = 1.0
        elif mag_unit == "uT":
            self.mag_per_gauss = 100.0
        else:
            self.mag_per_gauss = 1.0 / field_gauss_per_unit if field_gauss_per_unit else 1.0 / 0.00014
        m = {"sensor": "custom", "driver": "function", "accel_unit": accel_unit, "mag_unit": mag_unit}
        if has_gyro:
            m["gyro_unit"] = gyro_unit
        if meta:
            for k in meta:
                m[k] = meta[k]
        self.meta = m

    def read(self, out):
        v = self.fn()
        a = v[0]
        m = v[1]
        out[0] = a[0]
        out[1] = a[1]
        out[2] = a[2]
        out[3] = m[0]
        out[4] = m[1]
        out[5] = m[2]
        if self.has_gyro:
            g = v[2]
            out[6] = g[0]
            out[7] = g[1]
            out[8] = g[2]


def find_bmi270(i2c, addrs=(0x68, 0x69)):
    """The address where a BMI270 (CHIP_ID register 0x00 reads 0x24) answers, or None.
    machine.I2C only: micropython-lib's drivers need readfrom_mem."""
    if not hasattr(i2c, "readfrom_mem"):
        return None
    for a in addrs:
        try:
            if i2c.readfrom_mem(a, 0x00, 1)[0] == 0x24:
                return a
        except OSError:
            pass
    return None


def _circuitpython():
    # the platform test, one place (tests run the CircuitPython branch under CPython with it)
    import sys
    return sys.implementation.name == "circuitpython"


def make_sensor(i2c=None, scl=None, sda=None, i2c_id=0, freq=400000, driver=None, moves=False, **sensor_kw):
    """The IMU on this board's I2C: ``i2c`` if given, else on CircuitPython the bus
    ``dipcal_device.cpbus`` finds (scl/sda pin names), else machine.I2C(i2c_id[, scl, sda]).

    ``driver`` None: the chip found (a BMI270 at 0x68/0x69: "bmi270", else "dipcal");
    "dipcal": dipcal's own LSM9DS1 reader; "bmi270": BMI270 + BMM150 through micropython-lib's
    drivers (``dipcal_device.bosch``); "lsm9ds1" / "adafruit_lsm9ds1": that driver through
    its adapter in ``dipcal_device.drivers``.  Keywords: see _KEYWORDS (either name of a
    pair, for every driver), imu / driver_class ("lsm9ds1"), lsm ("adafruit_lsm9ds1"),
    imu / mag / sensor ("bmi270").  ``moves`` True (a session that logs its gyro moves):
    dipcal's own LSM9DS1 reader opens with fifo=True (every gyro sample, 119 Hz) unless the
    keywords say fifo; the other drivers give one polled sample per read."""
    if driver is not None and driver not in DRIVERS:
        raise ValueError("driver %r is not one of %s" % (driver, ", ".join(DRIVERS)))
    if i2c is None:
        if _circuitpython():
            import board
            import busio
            import digitalio
            from dipcal_device.cpbus import circuitpython_i2c
            i2c = circuitpython_i2c(board, busio, digitalio, scl, sda, freq)
        else:
            from machine import I2C, Pin
            if scl is not None and sda is not None:
                i2c = I2C(i2c_id, scl=Pin(scl), sda=Pin(sda), freq=freq)
            else:
                i2c = I2C(i2c_id, freq=freq)
    found = driver
    if driver is None:
        found = "bmi270" if find_bmi270(i2c) is not None else "dipcal"
    if moves and found == "dipcal" and "fifo" not in sensor_kw:
        sensor_kw["fifo"] = True
    kw = _sensor_kw(found, sensor_kw)
    if found == "bmi270":
        import gc
        gc.collect()   # the driver's import and its 8 KB configuration upload want contiguous blocks
        from dipcal_device.bosch import BMI270BMM150
        return BMI270BMM150(i2c, **kw)
    if driver == "lsm9ds1":
        from dipcal_device.drivers import MipLSM9DS1
        return MipLSM9DS1(i2c=i2c, **kw)
    if driver == "adafruit_lsm9ds1":
        from dipcal_device.drivers import AdafruitLSM9DS1
        return AdafruitLSM9DS1(i2c, **kw)
    from dipcal_device.lsm9ds1reg import LSM9DS1
    try:
        return LSM9DS1(i2c, **kw)
    except OSError as e:
        if driver is None:   # detected: say that the Rev2's chips were looked for too
            raise OSError("%s; no BMI270 either (chip id 0x24 at 0x68/0x69: the Nano 33 BLE Sense "
                          "Rev2)" % e)
        raise


def __getattr__(name):
    # The driver adapters live in dipcal_device.drivers, imported only when asked for:
    # sensors.MipLSM9DS1 / sensors.AdafruitLSM9DS1 keep working (module __getattr__).
    if name in ("MipLSM9DS1", "AdafruitLSM9DS1"):
        from dipcal_device import drivers
        return getattr(drivers, name)
    raise AttributeError("module 'dipcal_device.sensors' has no attribute %r" % name)
