"""The LSM9DS1 of the simulated board, at register level (MicroPython and CPython).

``SimLSM9DS1`` is the two I2C devices (accel/gyro 0x6B|0x6A, mag 0x1E|0x1C) with their
register files, reset values, soft reset, WHO_AM_I, auto-increment (XG: IF_ADD_INC; mag:
sub-address MSB, for reads and writes as datasheet section 5.1.1 says;
``mag_write_autoinc=True`` makes every multi-byte mag write auto-increment instead), FS and
ODR bits used for the conversion and the sample rate, the 32-level FIFO (below),
quantisation to counts and saturation at the configured full scale.
It samples a ``sim_motion.Motion`` through a ``sim_errors.ErrorModel`` at the ODR on the
clock's ``t_us``.  It sits on a ``sim_bus.SimBus`` at both its addresses (``make_board``).

The registers are named as in datasheet DocID025715 Tables 21 and 22, written here
independently of dipcal's reader (``dipcal_device.lsm9ds1reg``, which the device side runs on
this chip): a test double that shared the reader's numbers could not catch a wrong one
(tests/host/test_simboard.py holds the two against each other).  The tests also run
micropython-lib's real driver on it (tests/host/test_real_driver.py; no code of that driver
is in this project).

The FIFO, as modelled here.  Sources: datasheet DocID025715 Rev 3, section 3.5 (FIFO: 32
levels of 16-bit data for each gyro and each accelerometer channel; FIFO_CTRL 0x2E FMODE 7:5
000 bypass, 001 FIFO mode, 110 continuous, FTH 4:0 threshold; FIFO_SRC 0x2F FTH bit 7 "unread
samples >= FTH", OVRN bit 6 "the oldest sample was overwritten", FSS 5:0 unread samples,
0..32; CTRL_REG9 0x23 FIFO_EN bit 1 enables it; bypass resets its content; in continuous mode
new data discard the oldest; in FIFO mode it stops collecting when full) and the LSM6DS0
datasheet's identical FIFO section (FTH reads 0 when FTH[4:0] = 0).  Which read advances the
FIFO is not spelled out in the datasheet: this model follows the read order of the drivers
that use it, micropython-lib's lsm9ds1 (``iter_accel_gyro``: FIFO_SRC, then OUT_G, then
OUT_XL per unread sample) and Arduino_LSM9DS1's ``setContinuousMode`` (FSS polled, one
OUT_XL read per sample): a level holds one gyro and one accel sample taken at the same ODR
tick, the OUT_G/OUT_XL registers show the oldest unread level, and a read that reaches
OUT_Z_H_XL (0x2D) takes that level off (the next read shows the next one).  An empty FIFO
leaves the last level in the OUT registers.  OVRN clears when a level is read.  The trigger
modes (011 continuous-to-FIFO, 100 bypass-to-continuous) behave as their untriggered state
(continuous, bypass): no interrupt event is simulated.  STOP_ON_FTH is not modelled.  With the
FIFO on, every ODR tick of the board clock is a sample of the motion through the error model
(at most the last 32 between two reads are computed: older ones are overwritten unread).

Example::

    clock, chip, bus = make_board(Motion(orientation((0, 0, 1))).still(5000))
    LSM9DS1(bus).read(out)          # dipcal_device.lsm9ds1reg
"""

from sim_bus import SimBus
from sim_clock import SimClock
from sim_errors import ErrorModel

try:
    from micropython import const
except ImportError:
    def const(x):
        return x

# accelerometer/gyro die (Table 21)
_WHO_AM_I = const(0x0F)           # both dies
_CTRL_REG1_G = const(0x10)        # ODR_G 7:5, FS_G 4:3
_STATUS_REG_G = const(0x17)       # the copy of STATUS_REG next to the gyro output
_OUT_G = const(0x18)
_CTRL_REG6_XL = const(0x20)       # ODR_XL 7:5, FS_XL 4:3
_CTRL_REG8 = const(0x22)          # IF_ADD_INC bit 2, SW_RESET bit 0
_CTRL_REG9 = const(0x23)          # FIFO_EN bit 1
_STATUS_REG = const(0x27)
_OUT_XL = const(0x28)
_FIFO_CTRL = const(0x2E)          # FMODE 7:5 (0 = bypass), FTH 4:0
_FIFO_SRC = const(0x2F)           # FTH bit 7, OVRN bit 6, FSS 5:0
_OUT_XL_LAST = const(0x2D)        # OUT_Z_H_XL: a read reaching it takes the FIFO's oldest level
_FIFO_LEVELS = const(32)
_XG_ID = const(0x68)
_IF_ADD_INC = const(0x04)
_SW_RESET_BIT = const(0x01)
# magnetometer die (Table 22)
_CTRL_REG1_M = const(0x20)        # DO 4:2
_CTRL_REG2_M = const(0x21)        # FS 6:5, REBOOT bit 3, SOFT_RST bit 2
_CTRL_REG3_M = const(0x22)        # MD 1:0 (0 = continuous)
_STATUS_REG_M = const(0x27)
_OUT_M = const(0x28)
_MAG_ID = const(0x3D)
_SOFT_RST = const(0x04)
_REBOOT = const(0x08)
_AUTO_INC = const(0x80)           # sub-address MSB: magnetometer multi-byte access

_XG_ODR = (0.0, 14.9, 59.5, 119.0, 238.0, 476.0, 952.0, 0.0)
_MAG_ODR = (0.625, 1.25, 2.5, 5.0, 10.0, 20.0, 40.0, 80.0)
_ACC_SENS = (0.061, 0.732, 0.122, 0.244)   # mg/LSB by FS code
_GYR_SENS = (8.75, 17.5, 17.5, 70.0)       # mdps/LSB (code 0b10 is "n.a.": treat as 500)
_MAG_SENS = (0.14, 0.29, 0.43, 0.58)       # mgauss/LSB


def _clamp16(x):
    v = int(round(x))
    if v > 32767:
        return 32767
    if v < -32768:
        return -32768
    return v


def _put16(regs, at, v):
    v &= 0xFFFF
    regs[at] = v & 0xFF
    regs[at + 1] = v >> 8


class SimLSM9DS1:
    """The two LSM9DS1 dies, driven by a Motion, an ErrorModel and a clock (SimClock)."""

    def __init__(self, motion, model=None, clock=None, xg_address=0x6B, mag_address=0x1E,
                 mag_write_autoinc=False, reset_us=60):
        self.motion = motion
        # False: the datasheet (5.1.1): a multi-byte magnetometer write auto-increments only
        # with the sub-address MSB set; without it every byte lands in the same register.
        self.mag_write_autoinc = mag_write_autoinc
        # The reset bits (CTRL_REG8 SW_RESET, CTRL_REG2_M SOFT_RST) read 1 until the reset is
        # done, reset_us after the write; None: a die that never finishes (stuck); a pair
        # (accel/gyro, magnetometer) gives each die its own.
        self.reset_us = reset_us if isinstance(reset_us, tuple) else (reset_us, reset_us)
        self._rst_xg = None
        self._rst_m = None
        self.model = model or ErrorModel()
        self.clock = clock or SimClock()
        self.xg_address = xg_address
        self.mag_address = mag_address
        self.xg = bytearray(128)
        self.m = bytearray(128)
        self._xg_idx = -1
        self._m_idx = -1
        self.xg_samples = 0
        self.mag_samples = 0
        self.fifo_level = 0
        self.fifo_overwritten = 0       # samples lost to overrun since power-up (for the tests)
        self.fifo_stored = 0            # samples that entered the FIFO
        self._fifo = bytearray(12 * _FIFO_LEVELS)   # per level: gyro x,y,z then accel x,y,z (int16 LE)
        self._fifo_head = 0
        self._ovrn = False
        self._fifo_was_on = False
        self.reset_xg()
        self.reset_mag()

    def devices(self):
        """{address: self} for SimBus: the chip answers at both dies' addresses."""
        return {self.xg_address: self, self.mag_address: self}

    def reset_xg(self):
        for i in range(128):
            self.xg[i] = 0
        self.xg[_WHO_AM_I] = _XG_ID
        self.xg[_CTRL_REG8] = _IF_ADD_INC
        self._xg_idx = -1
        self._fifo_reset()

    def _fifo_reset(self):
        self.fifo_level = 0
        self._fifo_head = 0
        self._ovrn = False

    def reset_mag(self):
        for i in range(128):
            self.m[i] = 0
        self.m[_WHO_AM_I] = _MAG_ID
        self.m[_CTRL_REG1_M] = 0x10       # DO = 10 Hz
        self.m[_CTRL_REG3_M] = 0x03       # MD = power down
        self._m_idx = -1

    # settings decoded from the registers
    def xg_odr(self):
        g = _XG_ODR[self.xg[_CTRL_REG1_G] >> 5]
        return g if g else _XG_ODR[self.xg[_CTRL_REG6_XL] >> 5]

    def mag_odr(self):
        return _MAG_ODR[(self.m[_CTRL_REG1_M] >> 2) & 7]

    def fifo_mode(self):
        """0 bypass (or FIFO_EN off), 1 FIFO mode (stops when full), 6 continuous."""
        if not self.xg[_CTRL_REG9] & 0x02:
            return 0
        m = self.xg[_FIFO_CTRL] >> 5
        if m == 3:
            return 6        # continuous-to-FIFO without a trigger event: continuous
        return m if m in (1, 6) else 0   # 100 bypass-to-continuous untriggered, reserved: bypass

    def fifo_on(self):
        return self.fifo_mode() != 0

    def _fifo_src(self):
        n = self.fifo_level
        fth = self.xg[_FIFO_CTRL] & 0x1F
        return n | (0x40 if self._ovrn else 0) | (0x80 if fth and n >= fth else 0)

    def _show_head(self):
        # the OUT registers show the oldest unread level
        at = 12 * self._fifo_head
        f = self._fifo
        for i in range(6):
            self.xg[_OUT_G + i] = f[at + i]
            self.xg[_OUT_XL + i] = f[at + 6 + i]

    def _fifo_push(self, counts_g, counts_a, mode):
        if self.fifo_level >= _FIFO_LEVELS:
            if mode == 1:
                return          # FIFO mode: full, stops collecting
            self._fifo_head = (self._fifo_head + 1) % _FIFO_LEVELS   # continuous: drop the oldest
            self.fifo_level -= 1
            self._ovrn = True
            self.fifo_overwritten += 1
        at = 12 * ((self._fifo_head + self.fifo_level) % _FIFO_LEVELS)
        f = self._fifo
        for i in range(3):
            g = counts_g[i] & 0xFFFF
            a = counts_a[i] & 0xFFFF
            f[at + 2 * i] = g & 0xFF
            f[at + 2 * i + 1] = g >> 8
            f[at + 6 + 2 * i] = a & 0xFF
            f[at + 7 + 2 * i] = a >> 8
        self.fifo_level += 1
        self.fifo_stored += 1

    def _fifo_pop(self):
        if self.fifo_level:
            self._fifo_head = (self._fifo_head + 1) % _FIFO_LEVELS
            self.fifo_level -= 1
            self._ovrn = False
            if self.fifo_level:
                self._show_head()

    def mag_on(self):
        return (self.m[_CTRL_REG3_M] & 3) == 0

    def _reset_clock(self):
        t = self.clock.t_us
        if self._rst_xg is not None and t >= self._rst_xg:
            self.xg[_CTRL_REG8] &= ~_SW_RESET_BIT & 0xFF
            self._rst_xg = None
        if self._rst_m is not None and t >= self._rst_m:
            self.m[_CTRL_REG2_M] &= ~_SOFT_RST & 0xFF
            self._rst_m = None

    def _reset_end(self, die):
        us = self.reset_us[die]
        return float("inf") if us is None else self.clock.t_us + us

    def _sample_counts(self, idx, odr):
        """(gyro counts, accel counts) of ODR tick ``idx``: the motion through the error model."""
        R, omega, extra, _ = self.motion.state(idx * 1000.0 / odr)
        acc, gyr = self.model.accel_gyro(R, omega, extra, odr)
        ka = 1000.0 / _ACC_SENS[(self.xg[_CTRL_REG6_XL] >> 3) & 3]
        kg = 1000.0 / _GYR_SENS[(self.xg[_CTRL_REG1_G] >> 3) & 3]
        self.xg_samples += 1
        return ([_clamp16(gyr[i] * kg) for i in range(3)], [_clamp16(acc[i] * ka) for i in range(3)])

    def _sample_out(self, idx, odr):
        # bypass: the OUT registers hold the newest sample
        self._xg_idx = idx
        g, a = self._sample_counts(idx, odr)
        for i in range(3):
            _put16(self.xg, _OUT_XL + 2 * i, a[i])
            _put16(self.xg, _OUT_G + 2 * i, g[i])

    def _update(self):
        self._reset_clock()
        t_ms = self.clock.t_us / 1000.0
        odr = self.xg_odr()
        mode = self.fifo_mode()
        if mode and not self._fifo_was_on:
            self._fifo_reset()      # switched on: fills from the next tick
        self._fifo_was_on = bool(mode)
        if odr:
            idx = int(t_ms * odr / 1000.0)
            if idx != self._xg_idx:
                if mode and self._xg_idx >= 0 and idx > self._xg_idx:
                    # every tick since the last update enters the FIFO; of more than 32 only
                    # the last 32 can still be unread (continuous) or fit (FIFO mode)
                    new = idx - self._xg_idx
                    first = idx - min(new, _FIFO_LEVELS) + 1
                    if mode == 6 and new > _FIFO_LEVELS:
                        lost = new - _FIFO_LEVELS + self.fifo_level
                        self.fifo_overwritten += lost
                        self.fifo_stored += new - _FIFO_LEVELS
                        self._fifo_reset()
                        self._ovrn = lost > 0
                    if mode == 1:
                        first = idx - new + 1
                        last = min(idx, first + _FIFO_LEVELS - self.fifo_level - 1)
                    else:
                        last = idx
                    for k in range(first, last + 1):
                        g, a = self._sample_counts(k, odr)
                        self._fifo_push(g, a, mode)
                    self._xg_idx = idx
                    if self.fifo_level:
                        self._show_head()
                else:
                    self._sample_out(idx, odr)
                self.xg[_STATUS_REG_G] = self.xg[_STATUS_REG] = 0x03   # XLDA | GDA
        if self.mag_on():
            odr = self.mag_odr()
            idx = int(t_ms * odr / 1000.0)
            if idx != self._m_idx:
                self._m_idx = idx
                ts = idx * 1000.0 / odr
                R, _, _, dist = self.motion.state(ts)
                y = self.model.mag(R, dist)
                km = 1000.0 / _MAG_SENS[(self.m[_CTRL_REG2_M] >> 5) & 3]
                for i in range(3):
                    _put16(self.m, _OUT_M + 2 * i, _clamp16(y[i] * km))
                self.m[_STATUS_REG_M] = 0x08   # ZYXDA
                self.mag_samples += 1

    def write_increments(self, addr, reg):
        """Does a multi-byte write to ``reg`` (as sent) of ``addr`` go on to the next register?"""
        if addr == self.xg_address:
            return bool(self.xg[_CTRL_REG8] & _IF_ADD_INC)
        return bool(self.mag_write_autoinc or reg & _AUTO_INC)

    # the interface of a chip on sim_bus.SimBus
    def writeto_mem(self, addr, reg, data):
        inc = self.write_increments(addr, reg)
        r = reg & 0x7F
        if addr == self.xg_address:
            for b in data:
                self.xg[r] = b
                if r == _CTRL_REG8 and b & _SW_RESET_BIT:  # self-clearing
                    self.reset_xg()
                    self.xg[_CTRL_REG8] = b
                    self._rst_xg = self._reset_end(0)
                if inc:
                    r = (r + 1) & 0x7F
            mode = self.fifo_mode()
            if not mode:
                self._fifo_reset()      # bypass (or FIFO_EN off) resets the FIFO's content
            elif not self._fifo_was_on:
                self._fifo_reset()
                odr = self.xg_odr()
                if odr:                 # the FIFO fills from the next tick on; the OUT
                    idx = int(self.clock.t_us / 1000.0 * odr / 1000.0)   # registers keep the newest
                    if idx != self._xg_idx:
                        self._sample_out(idx, odr)
            self._fifo_was_on = bool(mode)
        else:
            for b in data:
                self.m[r] = b
                if r == _CTRL_REG2_M and b & _SOFT_RST:  # self-clearing
                    self.reset_mag()
                    self.m[_CTRL_REG2_M] = (b & ~_REBOOT) & 0xFF
                    self._rst_m = self._reset_end(1)
                if inc:
                    r = (r + 1) & 0x7F

    def readfrom_mem_into(self, addr, reg, buf):
        self._update()
        r = reg & 0x7F
        if addr == self.xg_address:
            inc = self.xg[_CTRL_REG8] & _IF_ADD_INC
            self.xg[_FIFO_SRC] = self._fifo_src()
            pop = False
            for i in range(len(buf)):
                buf[i] = self.xg[r]
                if r == _OUT_XL_LAST:
                    pop = True
                if inc:
                    r = (r + 1) & 0x7F
            if pop and self.fifo_on():
                self._fifo_pop()
            return
        inc = reg & _AUTO_INC
        regs = self.m
        for i in range(len(buf)):
            buf[i] = regs[r]
            if inc:
                r = (r + 1) & 0x7F


def make_board(motion, params=None, seed=1, xg_address=0x6B, mag_address=0x1E, **chip_kw):
    """(clock, chip, bus) for a motion; ``chip_kw`` go to SimLSM9DS1 (mag_write_autoinc)."""
    clock = SimClock()
    chip = SimLSM9DS1(motion, ErrorModel(params, seed), clock, xg_address, mag_address, **chip_kw)
    return clock, chip, SimBus(chip.devices(), clock)
