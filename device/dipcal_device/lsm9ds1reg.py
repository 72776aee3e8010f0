"""dipcal's own LSM9DS1 reader (machine.I2C or busio.I2C): WHO_AM_I checks, reset, the
logger's settings written and read back, datasheet sensitivities, one 6-byte buffer.

Example::

    from machine import I2C, Pin
    from dipcal_device.lsm9ds1reg import LSM9DS1
    imu = LSM9DS1(I2C(0, scl=Pin(5), sda=Pin(4)))   # CircuitPython: LSM9DS1(board.I2C())
    out = [0.0] * 9
    imu.read(out)        # accel g, mag gauss (die axes), gyro dps; no allocation

    imu = LSM9DS1(i2c, fifo=True)   # FIFO in continuous mode, 119 Hz: every gyro sample
    imu.read(out)        # drains the FIFO: out = newest sample; imu.gyro_buf[:3 * imu.gyro_n]
"""

import math
from array import array

# sensors is already loaded (it opens this reader): its defaults cost no heap here
from dipcal_device.sensors import NOISE_ACCEL_G, NOISE_MAG_GAUSS, NOISE_GYRO_DPS

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

# registers: datasheet DocID025715, Tables 21 and 22; sensitivities: Table 3
_WHO_AM_I = const(0x0F)
_CTRL_REG1_G = const(0x10)
_CTRL_REG4 = const(0x1E)
_CTRL_REG5_XL = const(0x1F)
_CTRL_REG6_XL = const(0x20)
_CTRL_REG8 = const(0x22)
_CTRL_REG9 = const(0x23)
_FIFO_CTRL = const(0x2E)
_FIFO_SRC = const(0x2F)
_FIFO_CONTINUOUS = const(0xC0)   # FIFO_CTRL FMODE 110, FTH 0
_FIFO_LEVELS = const(32)
_OUT_G = const(0x18)
_OUT_XL = const(0x28)
_CTRL_REG1_M = const(0x20)
_CTRL_REG2_M = const(0x21)
_CTRL_REG3_M = const(0x22)
_CTRL_REG4_M = const(0x23)
_CTRL_REG5_M = const(0x24)
_OUT_M = const(0x28)
_OFFSET_M = const(0x05)
_AUTO_INC = const(0x80)   # sub-address MSB: magnetometer multi-byte access
_XG_ID = const(0x68)
_MAG_ID = const(0x3D)
_SW_RESET = const(0x05)   # CTRL_REG8: IF_ADD_INC | SW_RESET
_SOFT_RST = const(0x04)   # CTRL_REG2_M: SOFT_RST

# ODR code (bits 7:5 of CTRL_REG1_G / CTRL_REG6_XL) -> Hz; 0 = power down
ODR_XG_HZ = (0.0, 14.9, 59.5, 119.0, 238.0, 476.0, 952.0)
XG_ODR_HZ = 59.5         # the reader's accel/gyro rate (bypass) when none is given
XG_ODR_FIFO_HZ = 119.0   # with fifo=True (issue 15: the moves' gyro samples at >= 119 Hz)
# DO code (bits 4:2 of CTRL_REG1_M) -> Hz
ODR_MAG_HZ = (0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0)
# FS code -> (full scale, datasheet sensitivity)
ACCEL_FS = ((2, 0.061), (16, 0.732), (4, 0.122), (8, 0.244))          # g, mg/LSB
GYRO_FS = ((245, 8.75), (500, 17.5), (None, None), (2000, 70.0))      # dps, mdps/LSB
MAG_FS = ((4, 0.14), (8, 0.29), (12, 0.43), (16, 0.58))               # gauss, mgauss/LSB

# Assumed per-axis RMS noise at the rates set here (typical, conservative); noise= overrides.
# NOISE_ACCEL_G, NOISE_MAG_GAUSS, NOISE_GYRO_DPS: imported above from sensors, their one home.


def _code_of(table, value, what):
    vals = []
    for i in range(len(table)):
        t = table[i]
        v = t[0] if isinstance(t, tuple) else t
        if v is None:
            continue
        if abs(v - value) < 1e-6 * max(1.0, abs(value)):
            return i
        vals.append(v)
    vals.sort()
    raise ValueError("%s %r is not one of %s" % (what, value, ", ".join([str(v) for v in vals])))


def _quant_noise(noise, lsb):
    # noise and quantisation (uniform, lsb^2/12) add in quadrature
    return math.sqrt(noise * noise + lsb * lsb / 12.0)


class MemRegs:
    """Registers through machine.I2C (writeto_mem, readfrom_mem_into)."""

    def __init__(self, i2c):
        self.i2c = i2c
        self._b1 = bytearray(1)

    def write(self, addr, reg, val):
        self._b1[0] = val & 0xFF
        self.i2c.writeto_mem(addr, reg, self._b1)

    def read(self, addr, reg):
        self.i2c.readfrom_mem_into(addr, reg, self._b1)
        return self._b1[0]

    def read_into(self, addr, reg, buf):
        self.i2c.readfrom_mem_into(addr, reg, buf)


def regs_for(i2c):
    """MemRegs for machine.I2C, cpbus.BusioRegs for busio.I2C."""
    if hasattr(i2c, "readfrom_mem_into"):
        return MemRegs(i2c)
    if hasattr(i2c, "writeto_then_readfrom"):
        from dipcal_device.cpbus import BusioRegs
        return BusioRegs(i2c)
    raise TypeError("%r is not an I2C bus (needs readfrom_mem_into or writeto_then_readfrom)" % (i2c,))


XG_ADDRESSES = (0x6B, 0x6A)    # SDO_AG pin high, low
MAG_ADDRESSES = (0x1E, 0x1C)   # SDO_M pin high, low


def _find(regs, addrs, want, die, pin):
    seen = []
    for a in addrs:
        try:
            v = regs.read(a, _WHO_AM_I)
        except OSError:
            seen.append("nothing at 0x%02x" % a)
            continue
        if v == want:
            return a
        seen.append("WHO_AM_I 0x%02x at 0x%02x" % (v, a))
    raise OSError("no LSM9DS1 %s (WHO_AM_I 0x%02x): %s; check power and wiring (the %s"
                  % (die, want, ", ".join(seen), pin))


def check_ids(regs, addr_xg=None, addr_mag=None):
    """(xg, mag) addresses: those given, else which of each pair has the WHO_AM_I."""
    xg = _find(regs, (addr_xg,) if addr_xg else XG_ADDRESSES, _XG_ID, "accel/gyro",
               "SDO_AG pin selects 0x6b or 0x6a)")
    mag = _find(regs, (addr_mag,) if addr_mag else MAG_ADDRESSES, _MAG_ID, "magnetometer",
                "SDO_M pin selects 0x1e or 0x1c)")
    return xg, mag


def _wait_clear(regs, addr, reg, bit, die):
    # the reset bit clears itself when the die is done: poll it, ~50 ms at most
    import time
    for _ in range(50):
        if not regs.read(addr, reg) & bit:
            return
        if hasattr(time, "sleep_ms"):
            time.sleep_ms(1)
        else:
            time.sleep(0.001)
    raise OSError("LSM9DS1 %s at 0x%02x did not finish its reset within 50 ms; check its power "
                  "and wiring" % (die, addr))


def reset(regs, addr_xg, addr_mag):
    """Software reset of both dies, waiting for each."""
    regs.write(addr_xg, _CTRL_REG8, _SW_RESET)
    _wait_clear(regs, addr_xg, _CTRL_REG8, 0x01, "accel/gyro")
    regs.write(addr_mag, _CTRL_REG2_M, _SOFT_RST)
    _wait_clear(regs, addr_mag, _CTRL_REG2_M, _SOFT_RST, "magnetometer")


def configure(regs, addr_xg, addr_mag, xg_odr_hz=59.5, mag_odr_hz=80.0,
              accel_range_g=None, gyro_range_dps=None, mag_range_gauss=None, fifo=False):
    """Write the logger's settings, read them back (OSError if one differs), return them.
    Ranges left None keep what is set (an invalid gyro code 0b10 becomes 2000 dps).
    fifo=True: FIFO_EN and continuous mode (FIFO_CTRL 0xC0), written after the data rates."""
    check_ids(regs, addr_xg, addr_mag)
    odr = _code_of(ODR_XG_HZ, xg_odr_hz, "accel/gyro data rate (Hz)")
    if odr == 0:
        raise ValueError("accel/gyro data rate 0 is power-down; choose 14.9 .. 952 Hz")
    do = _code_of(ODR_MAG_HZ, mag_odr_hz, "magnetometer data rate (Hz)")
    fs_g = (regs.read(addr_xg, _CTRL_REG1_G) >> 3) & 3
    if gyro_range_dps is not None:
        fs_g = _code_of(GYRO_FS, gyro_range_dps, "gyro range (dps)")
    elif fs_g == 2:
        fs_g = 3  # micropython-lib writes 0b10 for 2000 dps
    fs_a = (regs.read(addr_xg, _CTRL_REG6_XL) >> 3) & 3
    if accel_range_g is not None:
        fs_a = _code_of(ACCEL_FS, accel_range_g, "accel range (g)")
    fs_m = (regs.read(addr_mag, _CTRL_REG2_M) >> 5) & 3
    if mag_range_gauss is not None:
        fs_m = _code_of(MAG_FS, mag_range_gauss, "mag range (gauss)")
    reg9 = regs.read(addr_xg, _CTRL_REG9) & ~0x02 & 0xFF
    plan = (
        (addr_xg, _CTRL_REG8, 0x44),              # BDU, register auto-increment
        (addr_xg, _FIFO_CTRL, 0x00),              # FIFO bypass: OUT registers hold the newest sample
        (addr_xg, _CTRL_REG9, reg9),              # FIFO_EN off
        (addr_xg, _CTRL_REG4, 0x38),              # gyro X, Y, Z on
        (addr_xg, _CTRL_REG5_XL, 0x38),           # accel X, Y, Z on, no decimation
        (addr_xg, _CTRL_REG1_G, (odr << 5) | (fs_g << 3)),
        (addr_xg, _CTRL_REG6_XL, (odr << 5) | (fs_a << 3)),
    )
    if fifo:
        # bypass above resets the FIFO; then FIFO_EN and continuous mode, at the rates set:
        # 32 levels of gyro + accel, the oldest dropped (FIFO_SRC OVRN) when not drained
        plan = plan[:1] + plan[3:] + ((addr_xg, _CTRL_REG9, reg9 | 0x02),
                                      (addr_xg, _FIFO_CTRL, _FIFO_CONTINUOUS))
        regs.write(addr_xg, _FIFO_CTRL, 0x00)
    plan += (
        (addr_mag, _CTRL_REG1_M, 0x60 | (do << 2)),   # X/Y ultra-high-performance
        (addr_mag, _CTRL_REG2_M, fs_m << 5),
        (addr_mag, _CTRL_REG3_M, 0x00),           # continuous conversion
        (addr_mag, _CTRL_REG4_M, 0x0C),           # Z ultra-high-performance
        (addr_mag, _CTRL_REG5_M, 0x40),           # BDU
    )
    # hard-iron offset registers OFFSET_X_REG_L_M..OFFSET_Z_REG_H_M cleared: the calibration
    # is dipcal's, a value left there by another program would shift every reading
    for reg in range(_OFFSET_M, _OFFSET_M + 6):
        plan += ((addr_mag, reg, 0),)
    for addr, reg, val in plan:
        regs.write(addr, reg, val)
    for addr, reg, val in plan:
        back = regs.read(addr, reg)
        if back != val:
            raise OSError("LSM9DS1 register 0x%02x at 0x%02x reads 0x%02x after writing 0x%02x; "
                          "check power and wiring, and that no other program uses the bus"
                          % (reg, addr, back, val))
    # settings as read back from the chip
    g1 = regs.read(addr_xg, _CTRL_REG1_G)
    ar, asens = ACCEL_FS[(regs.read(addr_xg, _CTRL_REG6_XL) >> 3) & 3]
    gr, gsens = GYRO_FS[(g1 >> 3) & 3]
    mr, msens = MAG_FS[(regs.read(addr_mag, _CTRL_REG2_M) >> 5) & 3]
    return {
        "accel_range_g": ar, "accel_sensitivity_mg_lsb": asens,
        "accel_odr_hz": ODR_XG_HZ[g1 >> 5], "gyro_odr_hz": ODR_XG_HZ[g1 >> 5],
        "gyro_range_dps": gr, "gyro_sensitivity_mdps_lsb": gsens,
        "mag_range_gauss": mr, "mag_sensitivity_mgauss_lsb": msens,
        "mag_odr_hz": ODR_MAG_HZ[(regs.read(addr_mag, _CTRL_REG1_M) >> 2) & 7],
        "mag_mode": "ultra-high-performance",
    }


def _drain_levels(src):
    # FIFO_SRC: FSS 5:0 unread levels (0..32)
    n = src & 0x3F
    return _FIFO_LEVELS if n > _FIFO_LEVELS else n


class LSM9DS1:
    """The LSM9DS1 on ``i2c`` set up for the logger.  xg_address 0x6B|0x6A, mag_address
    0x1E|0x1C (found when left out); accel_range_g 2|4|8|16, gyro_range_dps 245|500|2000,
    mag_range_gauss 4|8|12|16; xg_odr_hz 14.9..952 (default 59.5, with fifo 119), mag_odr_hz
    0.625..80; counts=True logs raw counts; noise={"accel":, "mag":, "gyro":} per-axis RMS in
    the logged units; fifo=True: the FIFO in continuous mode, every read() drains it (gyro_buf,
    gyro_n, gyro_overruns, gyro_fifo_hz)."""

    has_gyro = True
    driver = "dipcal lsm9ds1reg"

    def __init__(self, i2c, xg_address=None, mag_address=None, accel_range_g=4, gyro_range_dps=245,
                 mag_range_gauss=4, xg_odr_hz=None, mag_odr_hz=80.0, counts=False, noise=None,
                 fifo=False):
        if fifo is not True and fifo is not False:
            raise ValueError("fifo %r: give True (the FIFO in continuous mode, every gyro sample) "
                             "or False (bypass: the newest sample per read)" % (fifo,))
        if xg_odr_hz is None:
            xg_odr_hz = XG_ODR_FIFO_HZ if fifo else XG_ODR_HZ
        regs = regs_for(i2c)
        xg_address, mag_address = check_ids(regs, xg_address, mag_address)
        reset(regs, xg_address, mag_address)
        self._setup(regs, xg_address, mag_address, counts, noise, xg_odr_hz, mag_odr_hz,
                    accel_range_g, gyro_range_dps, mag_range_gauss, fifo)

    def _setup(self, regs, addr_xg, addr_mag, counts, noise, xg_odr_hz, mag_odr_hz,
               accel_range_g, gyro_range_dps, mag_range_gauss, fifo=False):
        self.regs = regs
        self.addr_xg = addr_xg
        self.addr_mag = addr_mag
        self._buf = bytearray(6)
        cfg = configure(regs, addr_xg, addr_mag, xg_odr_hz, mag_odr_hz,
                        accel_range_g, gyro_range_dps, mag_range_gauss, fifo)
        self.settings = cfg
        self._fifo = fifo
        if fifo:
            # only a FIFO reader has these (a sensor without gyro_n is polled by the logger)
            self.gyro_buf = array("f", bytes(4 * 3 * _FIFO_LEVELS))   # x,y,z per sample, oldest first
            self.gyro_n = 0
            self.gyro_overruns = 0
            self.gyro_fifo_hz = cfg["gyro_odr_hz"]
            self._last = array("f", bytes(4 * 6))   # newest accel, gyro drained (for an empty FIFO)
            self._have_last = False
        a_lsb = cfg["accel_sensitivity_mg_lsb"] * 0.001   # g per count
        m_lsb = cfg["mag_sensitivity_mgauss_lsb"] * 0.001  # gauss per count
        g_lsb = cfg["gyro_sensitivity_mdps_lsb"] * 0.001   # dps per count
        if counts:
            self._ka, self._km, self._kg = 1.0, 1.0, 1.0
            units = ("counts", "counts", "counts")
            self.mag_per_gauss = 1.0 / m_lsb
            na, nm, ng = NOISE_ACCEL_G / a_lsb, NOISE_MAG_GAUSS / m_lsb, NOISE_GYRO_DPS / g_lsb
            qa, qm, qg = 1.0, 1.0, 1.0
        else:
            self._ka, self._km, self._kg = a_lsb, m_lsb, g_lsb
            units = ("g", "gauss", "dps")
            self.mag_per_gauss = 1.0
            na, nm, ng = NOISE_ACCEL_G, NOISE_MAG_GAUSS, NOISE_GYRO_DPS
            qa, qm, qg = a_lsb, m_lsb, g_lsb
        if noise:
            na = noise.get("accel", na)
            nm = noise.get("mag", nm)
            ng = noise.get("gyro", ng)
        self.noise = {"accel": _quant_noise(na, qa), "mag": _quant_noise(nm, qm),
                      "gyro": _quant_noise(ng, qg)}
        meta = {"sensor": "LSM9DS1", "driver": self.driver,
                "accel_unit": units[0], "mag_unit": units[1], "gyro_unit": units[2],
                "axes": "raw die axes (LSM9DS1 mag X is opposite accel X; not remapped)",
                "i2c_addresses": "xg=0x%02x mag=0x%02x" % (addr_xg, addr_mag)}
        for k in cfg:
            meta[k] = cfg[k]
        if fifo:
            meta["gyro_source"] = "fifo"
            meta["gyro_fifo_hz"] = cfg["gyro_odr_hz"]
            meta["fifo"] = "continuous, 32 levels, drained by each read"
        self.meta = meta

    def _read3(self, addr, reg, out, i, k):
        buf = self._buf
        self.regs.read_into(addr, reg, buf)
        for j in (0, 2, 4):
            v = buf[j] | (buf[j + 1] << 8)
            if v & 0x8000:
                v -= 0x10000
            out[i] = v * k
            i += 1

    def read(self, out):
        """out[0:3] accel, out[3:6] mag, out[6:9] gyro (with fifo: the newest FIFO sample's,
        and every drained gyro sample in gyro_buf, gyro_n of them)."""
        if self._fifo:
            self._drain(out)
            self._read3(self.addr_mag, _OUT_M | _AUTO_INC, out, 3, self._km)
            return
        self._read3(self.addr_xg, _OUT_XL | _AUTO_INC, out, 0, self._ka)
        self._read3(self.addr_mag, _OUT_M | _AUTO_INC, out, 3, self._km)
        self._read3(self.addr_xg, _OUT_G | _AUTO_INC, out, 6, self._kg)

    def _drain(self, out):
        # FIFO_SRC once, then per unread level OUT_G (6 bytes) and OUT_XL (6 bytes): the accel
        # read reaching OUT_Z_H_XL takes the level off (see sim_lsm9ds1 for the model and its
        # sources).  Samples arriving during the drain stay for the next read.
        regs = self.regs
        xg = self.addr_xg
        src = regs.read(xg, _FIFO_SRC)
        if src & 0x40:
            self.gyro_overruns += 1         # OVRN: the FIFO was full and lost its oldest
        n = _drain_levels(src)
        gb = self.gyro_buf
        last = self._last
        if n == 0 and not self._have_last:
            # nothing drained yet: the OUT registers, as in bypass
            self._read3(xg, _OUT_G | _AUTO_INC, last, 3, self._kg)
            self._read3(xg, _OUT_XL | _AUTO_INC, last, 0, self._ka)
        for i in range(n):
            self._read3(xg, _OUT_G | _AUTO_INC, gb, 3 * i, self._kg)
            if i == n - 1:
                self._read3(xg, _OUT_XL | _AUTO_INC, last, 0, self._ka)
            else:
                regs.read_into(xg, _OUT_XL | _AUTO_INC, self._buf)   # takes the level off
        if n:
            j = 3 * (n - 1)
            last[3] = gb[j]
            last[4] = gb[j + 1]
            last[5] = gb[j + 2]
            self._have_last = True
        self.gyro_n = n
        out[0] = last[0]
        out[1] = last[1]
        out[2] = last[2]
        out[6] = last[3]
        out[7] = last[4]
        out[8] = last[5]
