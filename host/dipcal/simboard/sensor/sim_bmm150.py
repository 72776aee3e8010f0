"""Register-level BMM150 magnetometer (Nano 33 BLE Sense Rev2) for the simulated board and
the tests (MicroPython and CPython).

* Power control 0x4B (bit 0 power; bits 7 and 1 soft reset, self-clearing): in suspend
  (power bit 0, the power-on state) every other register reads 0x00 and ignores writes.
* CHIP_ID 0x40 = 0x32; OPMODE 0x4C (bits 2:1 mode: 00 normal, 01 forced, 11 sleep, the
  reset value; bits 5:3 data rate 10, 2, 6, 8, 15, 20, 25, 30 Hz); REP_XY 0x51, REP_Z
  0x52 (repetitions 1 + 2 REP_XY and 1 + REP_Z; the noise scales as 1/sqrt(repetitions)
  from ``noise["mag"]``, which holds for the regular preset, 9 and 15).
* Trim registers 0x5D..0x71 with values of the order BMM150 parts carry (``TRIMS``; dig_xy2
  negative, as on many parts).
* DATAX/Y (13 bits << 3), DATAZ (15 bits << 1), RHALL (14 bits << 2, bit 0 data ready, set
  by a new sample and cleared by reading the data registers).  The raw x/y/z are chosen
  for the hall value ``hall`` so that Bosch's float compensation (the formula of the
  BMM150 API, which micropython-lib's ``bmm150`` driver runs) returns the simulated field
  in uT, to the nearest count; beyond +-1300 uT (x/y) or +-2500 uT (z) the chip reports the
  overflow code (-4096 / -16384).  The simulated chip is thus exactly as the compensation
  assumes, at any hall value (temperature); a real part is so only to Bosch's accuracy.

The field comes from the same ``ErrorModel`` and ``Motion`` as the LSM9DS1's
(``sim_lsm9ds1``): true field, hard and soft iron, misalignment, noise, in gauss.
"""

import math

# name: (register, bytes, signed)  (BMM150 API bmm150_defs.h layout)
TRIM_LAYOUT = {
    "dig_x1": (0x5D, 1, True), "dig_y1": (0x5E, 1, True), "dig_z4": (0x62, 2, True),
    "dig_x2": (0x64, 1, True), "dig_y2": (0x65, 1, True), "dig_z2": (0x68, 2, True),
    "dig_z1": (0x6A, 2, False), "dig_xyz1": (0x6C, 2, False), "dig_z3": (0x6E, 2, True),
    "dig_xy2": (0x70, 1, True), "dig_xy1": (0x71, 1, False),
}
TRIMS = {"dig_x1": 0, "dig_y1": 0, "dig_z4": 0, "dig_x2": 26, "dig_y2": 26, "dig_z2": 727,
         "dig_z1": 24137, "dig_xyz1": 6541, "dig_z3": 0, "dig_xy2": -3, "dig_xy1": 29}
HALL = 6700          # RHALL counts at the simulated temperature (dig_xyz1 is its trim value)
ODR_HZ = (10, 2, 6, 8, 15, 20, 25, 30)
RANGE_XY_UT = 1300.0
RANGE_Z_UT = 2500.0
_XY_OVERFLOW = -4096
_Z_OVERFLOW = -16384


def xy_gain(t, hall, axis2):
    """uT per count of x (axis2 = dig_x2) or y (dig_y2) at ``hall``: Bosch's compensation."""
    x = t["dig_xyz1"] * 16384.0 / hall - 16384.0
    x2 = t["dig_xy2"] * (x * x / 268435456.0) + x * t["dig_xy1"] / 16384.0
    return (x2 + 256.0) * (axis2 + 160.0) / 8192.0 / 16.0


def z_gain(t, hall):
    return 131072.0 / ((t["dig_z2"] + t["dig_z1"] * hall / 32768.0) * 4.0) / 16.0


def raw_for(t, hall, b_ut):
    """Raw (x, y, z) counts whose compensation at ``hall`` is nearest to ``b_ut``."""
    out = []
    for i, axis2, x1 in ((0, t["dig_x2"], t["dig_x1"]), (1, t["dig_y2"], t["dig_y1"])):
        if abs(b_ut[i]) > RANGE_XY_UT:
            out.append(_XY_OVERFLOW)
            continue
        r = int(round((b_ut[i] - x1 / 2.0) / xy_gain(t, hall, axis2)))
        out.append(max(-4095, min(4095, r)))
    if abs(b_ut[2]) > RANGE_Z_UT:
        out.append(_Z_OVERFLOW)
    else:
        d = t["dig_z2"] + t["dig_z1"] * hall / 32768.0
        r = (b_ut[2] * 64.0 * d + t["dig_z3"] * (hall - t["dig_xyz1"])) / 131072.0 + t["dig_z4"]
        out.append(max(-16383, min(16383, int(round(r)))))
    return out


def compensate(t, hall, raw):
    """Bosch's float compensation (uT) of raw counts, for the tests' own check."""
    xs = []
    for i, axis2, x1 in ((0, t["dig_x2"], t["dig_x1"]), (1, t["dig_y2"], t["dig_y1"])):
        xs.append(0.0 if raw[i] == _XY_OVERFLOW else raw[i] * xy_gain(t, hall, axis2) + x1 / 2.0)
    if raw[2] == _Z_OVERFLOW:
        xs.append(0.0)
    else:
        z5 = (raw[2] - t["dig_z4"]) * 131072.0 - t["dig_z3"] * (hall - t["dig_xyz1"])
        xs.append(z5 / ((t["dig_z2"] + t["dig_z1"] * hall / 32768.0) * 4.0) / 16.0)
    return xs


class SimBMM150:
    """One BMM150 at ``address`` on the simulated bus (see the module docstring)."""

    def __init__(self, motion, model, clock, address=0x10, trims=None, hall=HALL):
        self.motion = motion
        self.model = model
        self.clock = clock
        self.address = address
        self.trims = dict(TRIMS)
        if trims:
            self.trims.update(trims)
        self.hall = hall
        self.r = bytearray(0x80)
        self.samples = 0
        self.last_field_ut = None
        self._idx = -1
        self.power_on_reset()

    def power_on_reset(self):
        for i in range(0x80):
            self.r[i] = 0
        self.r[0x4C] = 0x06          # sleep mode (reached from suspend with the power bit)
        self._trims_in()
        self._idx = -1

    def _trims_in(self):
        for name in TRIM_LAYOUT:
            reg, n, _ = TRIM_LAYOUT[name]
            v = self.trims[name] & (0xFF if n == 1 else 0xFFFF)
            self.r[reg] = v & 0xFF
            if n == 2:
                self.r[reg + 1] = v >> 8
        self.r[0x40] = 0x32

    def powered(self):
        return bool(self.r[0x4B] & 1)

    def normal(self):
        return self.powered() and (self.r[0x4C] >> 1) & 3 == 0

    def odr_hz(self):
        return ODR_HZ[(self.r[0x4C] >> 3) & 7]

    def repetitions(self):
        return 1 + 2 * self.r[0x51], 1 + self.r[0x52]

    def _update(self):
        if not self.normal():
            return
        odr = self.odr_hz()
        idx = int(self.clock.t_us / 1000.0 * odr / 1000.0)
        if idx == self._idx:
            return
        self._idx = idx
        R, _, _, dist = self.motion.state(idx * 1000.0 / odr)
        y = self.model.mag(R, dist)                     # gauss, with the regular preset's noise
        nxy, nz = self.repetitions()
        nm = self.model.noise["mag"]
        g = self.model.rng.gauss
        extra = (math.sqrt(max(0.0, 9.0 / nxy - 1.0)) * nm, math.sqrt(max(0.0, 15.0 / nz - 1.0)) * nm)
        b = [100.0 * (y[0] + extra[0] * g()), 100.0 * (y[1] + extra[0] * g()),
             100.0 * (y[2] + extra[1] * g())]
        self.last_field_ut = b
        raw = raw_for(self.trims, self.hall, b)
        vals = ((raw[0] & 0x1FFF) << 3, (raw[1] & 0x1FFF) << 3, (raw[2] & 0x7FFF) << 1,
                ((self.hall & 0x3FFF) << 2) | 1)
        for k in range(4):
            self.r[0x42 + 2 * k] = vals[k] & 0xFF
            self.r[0x43 + 2 * k] = (vals[k] >> 8) & 0xFF
        self.samples += 1

    def write(self, addr, reg, data):
        r = reg & 0x7F
        for b in data:
            if r == 0x4B:
                if b & 0x82:           # soft reset: registers to reset values, power bit kept
                    self.power_on_reset()
                    b &= 0x01
                self.r[0x4B] = b & 0x01
                if not b & 1:
                    self.power_on_reset()
            elif self.powered() and r in (0x4C, 0x4D, 0x4E, 0x4F, 0x50, 0x51, 0x52):
                self.r[r] = b
            r = (r + 1) & 0x7F

    def read(self, addr, reg, n):
        self._update()
        out = bytearray(n)
        r = reg & 0x7F
        on = self.powered()
        for i in range(n):
            out[i] = self.r[r] if on or r == 0x4B else 0
            r = (r + 1) & 0x7F
        if on and reg <= 0x48 < reg + n:   # the data were read: data ready clears
            self.r[0x48] &= 0xFE
        return out
