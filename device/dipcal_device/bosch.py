"""The Nano 33 BLE Sense Rev2's BMI270 (accel/gyro) and BMM150 (mag) as one logger sensor,
read through micropython-lib's ``bmi270`` and ``bmm150`` drivers (frozen in MicroPython's
firmware for that board; elsewhere ``mpremote mip install bmi270 bmm150``).

The drivers construct the chips: the BMI270's 8 KB configuration upload is theirs, and so
is the BMM150's trim compensation.  The adapter then, through the same bus:

* rewrites ``ACC_CONF`` / ``GYR_CONF`` as ``0xA0 | odr`` (performance filter, normal
  bandwidth): the driver writes ``0xA | odr`` (missing nibble shift), which gives 400 Hz
  in power-optimised mode for its own 100 Hz default, and a reserved code for 50 Hz;
* sets the BMM150 "regular" preset (REP_XY 4: 9 repetitions, REP_Z 14: 15), the preset
  whose noise the datasheet gives; the driver leaves the reset value (1 repetition each);
* reads the BMM150's signed trim values as signed: the driver takes dig_x1, dig_y1,
  dig_x2, dig_y2, dig_xy2 (int8) and dig_z2, dig_z3, dig_z4 (int16) as unsigned, so a
  part with a negative one would be compensated wrongly (a dig_x1 of -2 reads 254: 128 uT off);
* reads every value back and records the values *read back* in ``meta``;
* reads accel and gyro counts in one 12-byte transfer into a preallocated buffer
  (datasheet sensitivities: 32768 / full scale per g and per dps), and the BMM150's
  x/y/z/hall in one 8-byte transfer; when its data-ready bit is set the driver's own
  compensation (``_compensate_x/_y/_z``) turns them into uT, otherwise the previous field
  is kept (``BMM150.magnet()`` would sleep 30 ms up to ten times waiting for a sample).

Example::

    from machine import I2C, Pin
    from dipcal_device.bosch import BMI270BMM150
    imu = BMI270BMM150(I2C(1, scl=Pin(15), sda=Pin(14)))
    out = [0.0] * 9
    imu.read(out)       # accel g, mag gauss (chip axes), gyro dps
"""

import math

from dipcal_device.sensors import find_bmi270

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

# BMI270 registers (datasheet BST-BMI270-DS000, section 5)
_BMI_DATA = const(0x0C)      # ACC_X_LSB .. GYR_Z_MSB, 12 bytes
_ACC_CONF = const(0x40)
_ACC_RANGE = const(0x41)
_GYR_CONF = const(0x42)
_GYR_RANGE = const(0x43)
_CONF_PERF = const(0xA0)     # filter_perf 1, bwp normal (2): datasheet reset value 0xA8
# BMM150 registers (datasheet BST-BMM150-DS001, section 5)
_BMM_DATA = const(0x42)      # DATAX_LSB .. RHALL_MSB, 8 bytes
_BMM_OPMODE = const(0x4C)
_BMM_REP_XY = const(0x51)
_BMM_REP_Z = const(0x52)
_REP_XY_REGULAR = const(4)   # nXY = 1 + 2 * 4 = 9
_REP_Z_REGULAR = const(14)   # nZ = 1 + 14 = 15

BMI270_ADDRESSES = (0x68, 0x69)      # SDO low, high (Rev2: 0x68)
BMM150_ADDRESSES = (0x10, 0x11, 0x12, 0x13)   # CSB/SDO straps (Rev2: 0x10)
ACCEL_RANGES_G = (2, 4, 8, 16)                # ACC_RANGE code -> g
GYRO_RANGES_DPS = (2000, 1000, 500, 250, 125)  # GYR_RANGE code -> dps
BMM_ODR_HZ = (10, 2, 6, 8, 15, 20, 25, 30)    # OPMODE bits 5:3 -> Hz
# BMM150 full scale (datasheet Table 2): +-1300 uT on x/y, +-2500 uT on z
MAG_RANGE_GAUSS = 13
# Per-axis RMS noise, from the datasheets: BMI270 accel 160 ug/sqrt(Hz) and gyro
# 0.008 dps/sqrt(Hz) over the ~40 Hz bandwidth of 100 Hz normal mode (1.0 mg, 0.05 dps,
# rounded up); BMM150 regular preset 0.6 uT (x/y and z).  noise= overrides.
NOISE_ACCEL_G = 0.0012
NOISE_GYRO_DPS = 0.06
NOISE_MAG_GAUSS = 0.006


def odr_hz(code):
    """BMI270 ACC_CONF / GYR_CONF odr code (1..13) -> Hz: 100 * 2^(code - 8)."""
    return 100.0 * 2.0 ** (code - 8)


def _odr_code(hz, what):
    for code in range(1, 14):
        if abs(odr_hz(code) - hz) < 0.01 * hz:
            return code
    raise ValueError("%s %r is not a BMI270 data rate; use one of %s" % (
        what, hz, ", ".join(["%g" % odr_hz(c) for c in range(1, 14)])))


def _s16(b, i):
    v = b[i] | (b[i + 1] << 8)
    return v - 0x10000 if v & 0x8000 else v


def _driver(name):
    try:
        return __import__(name)
    except ImportError:
        raise ImportError("micropython-lib driver %s missing: it is frozen in MicroPython's firmware "
                          "for the Nano 33 BLE Sense; on other firmware `mpremote mip install bmi270 "
                          "bmm150`" % name)


def _signed_trims(mag):
    # int8 / int16 trims as the BMM150 API declares them (the driver stores them unsigned)
    for name, bits in (("trim_x1", 8), ("trim_y1", 8), ("trim_x2", 8), ("trim_y2", 8),
                       ("trim_xy2", 8), ("trim_z2", 16), ("trim_z3", 16), ("trim_z4", 16)):
        v = getattr(mag, name, None)
        if v is not None and v >= 1 << (bits - 1):
            setattr(mag, name, v - (1 << bits))


class BMI270BMM150:
    """BMI270 + BMM150 through micropython-lib's drivers.  Give ``i2c`` (machine.I2C: the
    drivers are constructed here) or ``imu`` and ``mag`` (a ``bmi270.BMI270`` and a
    ``bmm150.BMM150`` you made; their bus and addresses are used).  accel_range_g 2|4|8|16,
    gyro_range_dps 125..2000, xg_odr_hz 0.78..1600 (accel and gyro), mag_odr_hz 2..30;
    noise={"accel":, "mag":, "gyro":} per-axis RMS in g, gauss, dps.  ``sensor`` names the
    board for its axis map (dipcal_model.axes)."""

    has_gyro = True
    driver = "micropython-lib bmi270 + bmm150"
    mag_per_gauss = 1.0
    # The logger's default still window for this board: the BMM150 gives 30 samples a second
    # with ~6 mgauss of noise (the LSM9DS1's magnetometer 80, ~3 mgauss), so 1 s windows leave
    # each pose's field mean 3x noisier; 2 s halves its variance (the 12-pose demo's heading
    # error after calibration scattered 0.10-0.42 deg over seeds with 1 s, Cramer-Rao 0.22).
    still_ms = 2000

    def __init__(self, i2c=None, imu=None, mag=None, xg_address=None, mag_address=None,
                 accel_range_g=4, gyro_range_dps=500, mag_range_gauss=None, xg_odr_hz=100.0,
                 mag_odr_hz=30, counts=False, noise=None, sensor="NANO33-REV2"):
        if counts:
            raise ValueError("counts=True: the BMM150 gives compensated uT through its driver, not "
                             "counts; leave counts out")
        if mag_range_gauss not in (None, MAG_RANGE_GAUSS):
            raise ValueError("mag_range_gauss %r: the BMM150 has one range (+-13 gauss x/y, +-25 z); "
                             "leave it out" % (mag_range_gauss,))
        code = _odr_code(xg_odr_hz, "accel/gyro data rate (Hz)")
        if imu is None or mag is None:
            if i2c is None:
                raise ValueError("give i2c= (a machine.I2C) or imu= and mag= (bmi270.BMI270, bmm150.BMM150)")
            if mag_odr_hz not in BMM_ODR_HZ:
                raise ValueError("mag_odr_hz %r is not one of 2, 6, 8, 10, 15, 20, 25, 30" % (mag_odr_hz,))
            if imu is None:
                xg = find_bmi270(i2c, (xg_address,) if xg_address else BMI270_ADDRESSES)
                if xg is None:
                    raise OSError("no BMI270 (chip id 0x24) at %s; check power and wiring (on the Nano 33 "
                                  "BLE Sense Rev2 it is at 0x68 on the internal bus)"
                                  % " or ".join(["0x%02x" % a for a in ((xg_address,) if xg_address
                                                                       else BMI270_ADDRESSES)]))
                if accel_range_g not in ACCEL_RANGES_G:
                    raise ValueError("accel range (g) %r is not one of 2, 4, 8, 16" % (accel_range_g,))
                if gyro_range_dps not in GYRO_RANGES_DPS:
                    raise ValueError("gyro range (dps) %r is not one of 125, 250, 500, 1000, 2000"
                                     % (gyro_range_dps,))
                # the driver's own odr argument is written wrongly (module docstring): its
                # default goes in, and ACC_CONF / GYR_CONF are rewritten below
                imu = _driver("bmi270").BMI270(i2c, address=xg, accel_scale=accel_range_g,
                                               gyro_scale=gyro_range_dps)
            if mag is None:
                mag = self._open_mag(i2c, mag_address, mag_odr_hz)
        self.imu = imu
        self.mag = mag
        _signed_trims(mag)
        self.i2c = imu.bus
        self.addr_imu = imu.address
        self.addr_mag = mag.address
        self._buf = bytearray(12)
        self._mbuf = bytearray(8)
        self._m = [0.0, 0.0, 0.0]
        self.settings = self._configure(code)
        s = self.settings
        self._ka = s["accel_range_g"] / 32768.0
        self._kg = s["gyro_range_dps"] / 32768.0
        self._comp = hasattr(mag, "_compensate_x")
        na, nm, ng = NOISE_ACCEL_G, NOISE_MAG_GAUSS, NOISE_GYRO_DPS
        if noise:
            na = noise.get("accel", na)
            nm = noise.get("mag", nm)
            ng = noise.get("gyro", ng)
        # noise and quantisation (uniform, lsb^2/12) in quadrature
        q = s["mag_sensitivity_mgauss_lsb"] * 0.001
        self.noise = {"accel": math.sqrt(na * na + self._ka * self._ka / 12.0),
                      "mag": math.sqrt(nm * nm + q * q / 12.0),
                      "gyro": math.sqrt(ng * ng + self._kg * self._kg / 12.0)}
        meta = {"sensor": sensor, "driver": self.driver, "chips": "BMI270 + BMM150",
                "accel_unit": "g", "mag_unit": "gauss", "gyro_unit": "dps",
                "axes": "raw chip axes (BMI270 accel/gyro, BMM150 mag; not remapped)",
                "i2c_addresses": "imu=0x%02x mag=0x%02x" % (self.addr_imu, self.addr_mag)}
        for k in s:
            meta[k] = s[k]
        self.meta = meta
        # a first field, so that read() has one before the BMM150's first data-ready: the
        # second sample, the first one made with the regular preset's repetitions
        self._read_mag(True)
        self._read_mag(True)

    @staticmethod
    def _open_mag(i2c, address, odr):
        cls = _driver("bmm150").BMM150
        seen = []
        for a in (address,) if address else BMM150_ADDRESSES:
            try:
                return cls(i2c, address=a, magnet_odr=odr)
            except OSError as e:
                seen.append("0x%02x: %s" % (a, e))
        raise OSError("no BMM150 (chip id 0x32): %s; check power and wiring (on the Nano 33 BLE Sense "
                      "Rev2 it is at 0x10 on the internal bus)" % "; ".join(seen))

    def _wr(self, addr, reg, val):
        self.i2c.writeto_mem(addr, reg, bytes((val,)))
        back = self.i2c.readfrom_mem(addr, reg, 1)[0]
        if back != val:
            raise OSError("register 0x%02x at 0x%02x reads 0x%02x after writing 0x%02x; check power and "
                          "wiring, and that no other program uses the bus" % (reg, addr, back, val))
        return back

    def _configure(self, code):
        xg, mg = self.addr_imu, self.addr_mag
        acc = self._wr(xg, _ACC_CONF, _CONF_PERF | code)
        gyr = self._wr(xg, _GYR_CONF, _CONF_PERF | code)
        self._wr(mg, _BMM_REP_XY, _REP_XY_REGULAR)
        self._wr(mg, _BMM_REP_Z, _REP_Z_REGULAR)
        rd = self.i2c.readfrom_mem
        ar = ACCEL_RANGES_G[rd(xg, _ACC_RANGE, 1)[0] & 3]
        gc = rd(xg, _GYR_RANGE, 1)[0] & 7
        gr = GYRO_RANGES_DPS[gc] if gc < 5 else 125
        mode = rd(mg, _BMM_OPMODE, 1)[0]
        if mode & 0x06:
            raise OSError("BMM150 at 0x%02x is not in normal mode (OPMODE 0x%02x); check its power"
                          % (mg, mode))
        # the field per LSB of the driver's compensation at this chip's trims and hall value
        # (about 0.3 uT), x/y and z, for the quantisation in the noise
        self._read_raw()
        h = self._hall if self._hall else 6000
        m = self.mag
        lsb_xy = lsb_z = 0.3           # datasheet resolution, for a driver without these
        if hasattr(m, "_compensate_x"):
            lsb_xy = abs(m._compensate_x(1000, h) - m._compensate_x(0, h)) / 1000.0
            lsb_z = abs(m._compensate_z(1000, h) - m._compensate_z(0, h)) / 1000.0
        return {
            "accel_range_g": ar, "accel_sensitivity_mg_lsb": round(1000.0 * ar / 32768.0, 6),
            "accel_odr_hz": odr_hz(acc & 15), "gyro_odr_hz": odr_hz(gyr & 15),
            "gyro_range_dps": gr, "gyro_sensitivity_mdps_lsb": round(1000.0 * gr / 32768.0, 4),
            "accel_mode": "performance, normal bandwidth", "mag_range_gauss": MAG_RANGE_GAUSS,
            "mag_odr_hz": BMM_ODR_HZ[(mode >> 3) & 7],
            "mag_mode": "regular preset (nXY 9, nZ 15), Bosch trim compensation",
            "mag_sensitivity_mgauss_lsb": round(10.0 * max(lsb_xy, lsb_z), 4),
            "mag_hall_at_open": self._hall,
        }

    def _read_raw(self):
        # DATAX/Y: 13 bits << 3, DATAZ: 15 bits << 1, RHALL: 14 bits << 2 | data ready
        # (small ints, no allocation: the loop reads this every sample)
        b = self._mbuf
        self.i2c.readfrom_mem_into(self.addr_mag, _BMM_DATA, b)
        self._rx = _s16(b, 0) >> 3
        self._ry = _s16(b, 2) >> 3
        self._rz = _s16(b, 4) >> 1
        self._hall = _s16(b, 6) >> 2
        return b[6] & 1

    def _read_mag(self, wait=False):
        if not self._comp:     # another driver version: its public call
            v = self.mag.magnet()
            for i in range(3):
                self._m[i] = v[i] * 0.01
            return
        for _ in range(20 if wait else 1):
            if self._read_raw() and self._hall:
                h = self._hall
                m = self.mag
                self._m[0] = m._compensate_x(self._rx, h) * 0.01     # uT -> gauss
                self._m[1] = m._compensate_y(self._ry, h) * 0.01
                self._m[2] = m._compensate_z(self._rz, h) * 0.01
                return
            if wait:
                import time
                time.sleep_ms(10)

    def read(self, out):
        """out[0:3] accel g, out[3:6] mag gauss, out[6:9] gyro dps (chip axes)."""
        b = self._buf
        self.i2c.readfrom_mem_into(self.addr_imu, _BMI_DATA, b)
        ka = self._ka
        kg = self._kg
        out[0] = _s16(b, 0) * ka
        out[1] = _s16(b, 2) * ka
        out[2] = _s16(b, 4) * ka
        out[6] = _s16(b, 6) * kg
        out[7] = _s16(b, 8) * kg
        out[8] = _s16(b, 10) * kg
        self._read_mag()
        m = self._m
        out[3] = m[0]
        out[4] = m[1]
        out[5] = m[2]
