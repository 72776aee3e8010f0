"""The logger's sensor adapters for a driver object you already have: micropython-lib ``lsm9ds1``
or CircuitPython ``adafruit_lsm9ds1`` (not needed otherwise: ``dipcal_device.lsm9ds1reg`` reads
the chip itself, and nothing on the logger's default path imports this module).

The driver only constructs the chip.  The adapter then writes the configuration itself
through the same I2C bus (``lsm9ds1reg.configure``), reads it back, records the values
*read back* in ``meta``, and reads raw counts into one preallocated buffer, converting them
with the datasheet sensitivities.  That works around the micropython-lib driver's defects
(v1.0.0) from outside:

* it writes the five magnetometer control registers in one transfer without the sub-address
  MSB, which the magnetometer needs to auto-increment (datasheet 5.1.1), and its rate byte
  ``0x40 | (magnet_odr << 2)`` overflows for 80 Hz: the magnetometer ends at 0.625 Hz or
  powered down, depending on the die, with its range unset.  The adapter constructs it with
  ``magnet_odr=20`` (fits a byte) and rewrites all five magnetometer control registers one
  byte at a time, with the ranges the driver was given;
* its sensitivities are 32768/full-scale (gauss x0.872, dps x0.853, +-16 g x0.667): unused,
  counts are converted here;
* its 2000 dps setting writes FS_G=0b10 (not a valid code): rewritten as 0b11;
* it leaves the FIFO on (OUT registers would lag by up to 32 samples): FIFO switched off,
  block data update on;
* ``calibrate_magnet`` raises (``struct.pack`` of a list): never called; the offset
  registers are cleared and read back as zero.

Example::

    import lsm9ds1                                   # mpremote mip install lsm9ds1
    from dipcal_device import drivers, main_log
    imu = lsm9ds1.LSM9DS1(i2c, magnet_odr=20)
    main_log.run(sensor=drivers.MipLSM9DS1(imu=imu))

    import adafruit_lsm9ds1, board                   # circup install adafruit_lsm9ds1
    main_log.run(sensor=drivers.AdafruitLSM9DS1(board.I2C()))
"""

from dipcal_device.lsm9ds1reg import LSM9DS1, MemRegs, check_ids


def _full_scale(imu, name):
    # micropython-lib keeps 32768 / full scale; None (keep the chip's) if this version does not
    k = getattr(imu, name, None)
    return round(32768 / k) if k else None


class MipLSM9DS1(LSM9DS1):
    """micropython-lib ``lsm9ds1`` driver (``mpremote mip install lsm9ds1``).

    Give ``imu`` (an ``lsm9ds1.LSM9DS1`` you made) or ``i2c`` (a machine.I2C; the driver is
    constructed here with the range arguments, ``driver_class`` defaults to ``lsm9ds1.LSM9DS1``).
    Ranges use the driver's names (accel_scale g, gyro_scale dps, magnet_scale gauss);
    the rates are the logger's (accel/gyro ``xg_odr_hz``, mag ``mag_odr_hz``).
    """

    driver = "micropython-lib lsm9ds1"

    def __init__(self, imu=None, i2c=None, driver_class=None, address_imu=0x6B, address_magnet=0x1E,
                 accel_scale=4, gyro_scale=245, magnet_scale=4, xg_odr_hz=59.5, mag_odr_hz=80.0,
                 counts=False, noise=None):
        ranges = (None, None, None)
        if imu is None:
            if i2c is None:
                raise ValueError("give imu= (an lsm9ds1.LSM9DS1) or i2c= (a machine.I2C)")
            if driver_class is None:
                try:
                    from lsm9ds1 import LSM9DS1 as driver_class
                except ImportError:
                    raise ImportError("micropython-lib driver lsm9ds1 missing: mpremote mip install "
                                      "lsm9ds1, or leave out --driver (dipcal's own reader needs none)")
            # magnet_odr=20: the driver's 0x40 | (odr << 2) fits a byte only for odr <= 40;
            # the magnetometer registers are rewritten by configure anyway.
            imu = driver_class(i2c, address_imu=address_imu, address_magnet=address_magnet,
                               gyro_odr=xg_odr_hz, gyro_scale=gyro_scale, accel_odr=xg_odr_hz,
                               accel_scale=accel_scale, magnet_odr=20, magnet_scale=magnet_scale)
            ranges = (accel_scale, gyro_scale, magnet_scale)
        else:
            # the ranges the user gave the driver (its scale factors are 32768/full scale); the
            # magnetometer's may never have reached the chip (see the module docstring)
            ranges = (_full_scale(imu, "accel_scale"), _full_scale(imu, "gyro_scale"),
                      _full_scale(imu, "scale_factor_magnet"))
        self.imu = imu
        self._setup(MemRegs(imu.bus), imu.address_imu, imu.address_magnet, counts, noise,
                    xg_odr_hz, mag_odr_hz, ranges[0], ranges[1], ranges[2])


class AdafruitLSM9DS1(LSM9DS1):
    """CircuitPython ``adafruit_lsm9ds1`` (``circup install adafruit_lsm9ds1``).

    Give ``i2c`` (busio.I2C, e.g. ``board.I2C()``; the dies are looked for at both
    addresses unless xg_address / mag_address are given) or ``lsm`` (an ``LSM9DS1_I2C`` you
    made: its bus and addresses are used).  The driver's own ranges are kept unless
    accel_range_g / mag_range_gauss / gyro_range_dps are given.  Counts are read with the
    driver's ``read_*_raw``.
    """

    driver = "adafruit_lsm9ds1"

    def __init__(self, i2c=None, lsm=None, mag_address=None, xg_address=None, accel_range_g=None,
                 gyro_range_dps=None, mag_range_gauss=None, xg_odr_hz=59.5, mag_odr_hz=80.0,
                 counts=False, noise=None):
        from dipcal_device.cpbus import BusioRegs
        if lsm is None:
            if i2c is None:
                raise ValueError("give i2c= (a busio.I2C, e.g. board.I2C()) or lsm= (an LSM9DS1_I2C)")
            try:
                import adafruit_lsm9ds1
            except ImportError:
                raise ImportError("adafruit_lsm9ds1 missing: circup install adafruit_lsm9ds1, or leave "
                                  "out driver= (dipcal's own reader needs none)")
            # the addresses where the dies answer (both SDO pin settings tried when not given)
            xg_address, mag_address = check_ids(BusioRegs(i2c), xg_address, mag_address)
            lsm = adafruit_lsm9ds1.LSM9DS1_I2C(i2c, mag_address=mag_address, xg_address=xg_address)
        else:
            # the bus and addresses the driver object was made with
            xg_dev = lsm._xg_device
            xg_address = xg_dev.device_address
            mag_address = lsm._mag_device.device_address
            if i2c is None:
                i2c = xg_dev.i2c
        self.lsm = lsm
        self._setup(BusioRegs(i2c), xg_address, mag_address, counts, noise,
                    xg_odr_hz, mag_odr_hz, accel_range_g, gyro_range_dps, mag_range_gauss)

    def read(self, out):
        lsm = self.lsm
        ka, km, kg = self._ka, self._km, self._kg
        x, y, z = lsm.read_accel_raw()
        out[0] = x * ka
        out[1] = y * ka
        out[2] = z * ka
        x, y, z = lsm.read_mag_raw()
        out[3] = x * km
        out[4] = y * km
        out[5] = z * km
        x, y, z = lsm.read_gyro_raw()
        out[6] = x * kg
        out[7] = y * kg
        out[8] = z * kg
