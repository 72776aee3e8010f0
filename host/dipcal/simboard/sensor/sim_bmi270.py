"""Register-level BMI270 accelerometer/gyroscope, and the Nano 33 BLE Sense Rev2's chip pair
(BMI270 at 0x68 + BMM150 at 0x10, ``sim_bmm150``) on one simulated bus, for the demo
board and the tests (MicroPython and CPython).

* CHIP_ID 0x00 = 0x24; STATUS 0x03 (drdy_acc bit 7, drdy_gyr bit 6: set by a new sample,
  cleared by reading the data); INTERNAL_STATUS 0x21 (message 0 not_init, 1 init_ok,
  2 init_err).
* The configuration upload: PWR_CONF 0x7C (adv_power_save bit 0, set after reset) must be
  0; INIT_CTRL 0x59 = 0 starts it, each burst to INIT_DATA 0x5E lands at the word address
  of INIT_ADDR_0 0x5B (bits 3:0) / INIT_ADDR_1 0x5C (bits 11:4); INIT_CTRL = 1 ends it:
  ``init_ok`` when 8192 bytes arrived, each at the address following the previous one,
  else ``init_err``.  The bytes are kept in ``config`` (the tests compare them with the
  driver's blob, read from its own file; the simulator holds no copy).
* CMD 0x7E: 0xB6 soft reset, 0xB0 FIFO flush.  PWR_CTRL 0x7D (gyr_en bit 1, acc_en bit 2).
* ACC_CONF 0x40 / GYR_CONF 0x42 (odr bits 3:0, 100 * 2^(odr - 8) Hz; a reserved code
  stops the updates), ACC_RANGE 0x41 (+-2, 4, 8, 16 g), GYR_RANGE 0x43 (2000 .. 125 dps):
  the data registers 0x0C..0x17 (accel x, y, z, gyro x, y, z; int16, little-endian)
  update at that rate, in counts of 32768 / full scale, saturating at the int16 limits.

The specific force and rate come from the same ``ErrorModel`` and ``Motion`` as the
LSM9DS1's (``sim_lsm9ds1``): scale, cross-axis, offsets, the gyro's full T_g (scale,
cross-axis, misalignment) and bias, noise (the gyro's: ``NOISE``, the datasheet's
0.008 dps/sqrt(Hz) over the ~40 Hz band of normal mode, per sample).
"""

import sim_bmm150
from sim_bus import SimBus
from sim_clock import SimClock
from sim_errors import ErrorModel

ACC_RANGE_G = (2, 4, 8, 16)
GYR_RANGE_DPS = (2000, 1000, 500, 250, 125)
CONFIG_BYTES = 8192
# Per-axis RMS noise of the Rev2 chips (datasheets; see dipcal_device.bosch): accel g,
# mag gauss (BMM150 regular preset), gyro dps.
NOISE = {"accel": 0.001, "mag": 0.006, "gyro": 0.05}


def odr_hz(code):
    return 100.0 * 2.0 ** (code - 8) if 1 <= code <= 13 else 0.0


def _clamp16(x):
    v = int(round(x))
    return 32767 if v > 32767 else (-32768 if v < -32768 else v)


class SimBMI270:
    """One BMI270 at ``address`` (see the module docstring)."""

    def __init__(self, motion, model, clock, address=0x68):
        self.motion = motion
        self.model = model
        self.clock = clock
        self.address = address
        self.r = bytearray(0x80)
        self.config = bytearray(CONFIG_BYTES)
        self.samples = 0
        self.resets = 0
        self.reset()

    def reset(self):
        for i in range(0x80):
            self.r[i] = 0
        self.r[0x00] = 0x24
        self.r[0x40] = 0xA8          # ACC_CONF: 100 Hz, normal bandwidth, performance
        self.r[0x41] = 0x02          # ACC_RANGE: +-8 g
        self.r[0x42] = 0xA9          # GYR_CONF: 200 Hz
        self.r[0x7C] = 0x03          # PWR_CONF: adv_power_save, fifo_self_wake_up
        self._next = 0               # byte address the next INIT_DATA burst should land at
        self._loaded = 0
        self._upload_ok = True
        self._idx = -1

    def _init_addr(self):
        return ((self.r[0x5C] << 4) | (self.r[0x5B] & 0x0F)) * 2

    def write(self, addr, reg, data):
        r = reg & 0x7F
        if r == 0x7E:
            if data and data[0] == 0xB6:
                self.reset()
                self.resets += 1
            return
        if r == 0x5E:                 # INIT_DATA burst: no auto-increment of the register
            at = self._init_addr()
            if self.r[0x7C] & 1 or at != self._next or at + len(data) > CONFIG_BYTES:
                self._upload_ok = False
            else:
                self.config[at:at + len(data)] = data     # no copy (see Rev2Bus)
                self._next = at + len(data)
                self._loaded = max(self._loaded, self._next)
            return
        for b in data:
            if r >= 0x40:             # 0x00..0x3F are read-only
                self.r[r] = b
            if r == 0x59:
                if b & 1:
                    ok = self._upload_ok and self._loaded == CONFIG_BYTES
                    self.r[0x21] = 0x01 if ok else 0x02
                else:
                    self.r[0x21] = 0x00
                    self._next = 0
                    self._loaded = 0
                    self._upload_ok = True
            r = (r + 1) & 0x7F

    def _update(self):
        ctrl = self.r[0x7D]
        odr = odr_hz(self.r[0x40] & 0x0F)
        if not ctrl & 0x04 or not odr:
            return
        idx = int(self.clock.t_us / 1000.0 * odr / 1000.0)
        if idx == self._idx:
            return
        self._idx = idx
        R, omega, extra, _ = self.motion.state(idx * 1000.0 / odr)
        acc, gyr = self.model.accel_gyro(R, omega, extra, odr)
        ka = 32768.0 / ACC_RANGE_G[self.r[0x41] & 3]
        kg = 32768.0 / GYR_RANGE_DPS[min(4, self.r[0x43] & 7)]
        for i in range(3):
            self._put(0x0C + 2 * i, _clamp16(acc[i] * ka))
            self._put(0x12 + 2 * i, _clamp16(gyr[i] * kg) if ctrl & 0x02 else 0)
        self.r[0x03] |= 0x80 | (0x40 if ctrl & 0x02 else 0)
        self.samples += 1

    def _put(self, at, v):
        v &= 0xFFFF
        self.r[at] = v & 0xFF
        self.r[at + 1] = v >> 8

    def read(self, addr, reg, n):
        self._update()
        r = reg & 0x7F
        out = bytearray(n)
        for i in range(n):
            out[i] = self.r[r]
            r = (r + 1) & 0x7F
        if reg <= 0x0C < reg + n:
            self.r[0x03] &= 0x7F
        if reg <= 0x12 < reg + n:
            self.r[0x03] &= 0xBF
        return out


class _Port:
    """One chip of the Rev2 on the bus (``sim_bus.SimBus``'s chip interface: writeto_mem,
    readfrom_mem_into; the Bosch chips auto-increment every multi-byte write)."""

    def __init__(self, chip):
        self.chip = chip

    def writeto_mem(self, addr, reg, data):
        self.chip.write(addr, reg, data)

    def readfrom_mem_into(self, addr, reg, buf):
        data = self.chip.read(addr, reg, len(buf))
        for i in range(len(buf)):
            buf[i] = data[i]


class SimRev2:
    """The Rev2's two chips, at ``xg_address`` (BMI270) and ``mag_address`` (BMM150):
    ``devices()`` is their {address: chip} for ``sim_bus.SimBus``."""

    def __init__(self, motion, model, clock, imu_address=0x68, mag_address=0x10, hall=None, trims=None):
        self.motion = motion
        self.model = model
        self.clock = clock
        self.imu = SimBMI270(motion, model, clock, imu_address)
        self.mag = sim_bmm150.SimBMM150(motion, model, clock, mag_address, trims,
                                         hall=sim_bmm150.HALL if hall is None else hall)
        self.xg_address = imu_address
        self.mag_address = mag_address

    def devices(self):
        return {self.xg_address: _Port(self.imu), self.mag_address: _Port(self.mag)}

    def _chip(self, addr):
        return self.imu if addr == self.xg_address else self.mag

    def write(self, addr, reg, data):
        self._chip(addr).write(addr, reg, data)

    def read(self, addr, reg, n):
        return self._chip(addr).read(addr, reg, n)


class Rev2Bus(SimBus):
    """``SimBus`` over the Rev2's chips that records every write but the configuration
    upload's (INIT_ADDR_0/1, INIT_DATA: about 1500 transfers, kept in the chip's ``config``
    instead), so that a board's heap does not hold them."""

    def __init__(self, chips, clock):
        SimBus.__init__(self, chips.devices(), clock)
        self.chip = chips

    def writeto_mem(self, addr, reg, buf, addrsize=8):
        if addr == self.chip.xg_address and reg in (0x5B, 0x5C, 0x5E):
            # the driver's buffer as it is: a copy of an 8 KB burst would need 8 KB of heap in
            # one piece, which a long session's fragmented heap may not have
            self._dev(addr)
            n = len(buf)
            self._cost(n + 2)
            self.chip.write(addr, reg, buf)
            return
        SimBus.writeto_mem(self, addr, reg, buf, addrsize)


def rev2_model(params=None, seed=1):
    """An ErrorModel for the Rev2 chips: the LSM9DS1 example's errors with the Rev2's noise and
    its identity die map (NANO33-REV2 in dipcal_model.axes: the same axes on both chips)."""
    p = {"noise": NOISE, "sensor": "IDENTITY"}
    if params:
        for k in params:
            p[k] = params[k]
    return ErrorModel(p, seed)


def make_board(motion, params=None, seed=1, hall=None, trims=None):
    """(clock, chips, bus) of a simulated Rev2 on a fake clock (``trims``: sim_bmm150.TRIMS changes)."""
    clock = SimClock()
    chips = SimRev2(motion, rev2_model(params, seed), clock, hall=hall, trims=trims)
    return clock, chips, Rev2Bus(chips, clock)
