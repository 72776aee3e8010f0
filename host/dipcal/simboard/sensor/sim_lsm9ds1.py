"""Register-level LSM9DS1 simulator for the logger tests (MicroPython and CPython).

* ``SimClock``: fake time (ms ticks, µs inside); ``sleep_ms`` advances it, bus transfers
  cost 20 µs + 23 µs/byte (400 kHz I2C), so no test sleeps.
* ``Motion``: a scripted board motion: still poses (optionally with a changing magnetic
  disturbance), rotations between orientations at a constant body rate, bumps.
* ``ErrorModel``: the sensor's errors in the calibration-file convention
  (``y_a = T_a f + h_a``, ``y_m = T_m m + h_m`` with |f| = |m| = 1 at rest, m in
  magnetometer die axes = P^T R^T B_world, P = die_map() from the datasheet's Figure 1,
  written here independently of dipcal_model.axes), gyro bias, Gaussian
  noise from a tiny xorshift PRNG, quantisation to counts and saturation at the configured
  full scale.  ``ErrorModel.from_calibration(cal)`` injects the truth of another simulator
  (a dict with accel/mag T and h, like a calibration file).
* ``SimLSM9DS1``: the two I2C devices (accel/gyro 0x6B|0x6A, mag 0x1E|0x1C) with their
  register files, reset values, soft reset, WHO_AM_I, auto-increment (XG: IF_ADD_INC;
  mag: sub-address MSB, for reads and writes as datasheet section 5.1.1 says;
  ``mag_write_autoinc=True`` makes every multi-byte mag write auto-increment instead),
  FS and ODR bits used for the conversion and the sample
  rate, FIFO_SRC (unread samples while FIFO_EN and a FIFO mode are on, each accel read
  takes one; 0 in bypass mode; the OUT registers always hold the newest sample).
* ``SimBus``: one bus object speaking both machine.I2C (``readfrom_mem_into``,
  ``readfrom_mem``, ``writeto_mem``, ``scan``) and busio.I2C (``try_lock``, ``unlock``,
  ``writeto``, ``readfrom_into``, ``writeto_then_readfrom``); every register write is
  recorded in ``bus.writes`` as (address, register, bytes).
* The device side reads it with dipcal's own ``dipcal_device.lsm9ds1reg``; the tests also
  run micropython-lib's real driver on it (tests/host/test_real_driver.py; no code of that
  driver is in this project).
"""

import math
import struct


# The LSM9DS1 package as datasheet DocID025715 Figure 1 ("Pin connections") draws it: the
# directions of each die's X, Y, Z axes in one frame fixed to the package (top view, the
# accelerometer/gyro axes drawn as x right, y up, z out of the top face; the magnetometer's X
# arrow points the other way, its Y and Z the same).  Written here from the figure, not taken
# from dipcal_model.axes, so that a test can hold the fit's axis map against it.
FIGURE1_AXES = {
    "accel_gyro": ((1, 0, 0), (0, 1, 0), (0, 0, 1)),
    "mag": ((-1, 0, 0), (0, 1, 0), (0, 0, 1)),
}


def die_map(axes=FIGURE1_AXES):
    """P with v_accel = P v_mag: P[i][j] = (accel axis i) . (mag axis j)."""
    A = axes["accel_gyro"]
    M = axes["mag"]
    return tuple(tuple(A[i][0] * M[j][0] + A[i][1] * M[j][1] + A[i][2] * M[j][2] for j in range(3))
                 for i in range(3))

G_WORLD = (0.0, 0.0, 1.0)  # specific force at rest points up (world: x east, y north, z up)
HEADING_DIRS = ((0.0, 1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0))


# ---------------------------------------------------------------- small linear algebra
def mat_vec(M, v):
    return [M[0][0] * v[0] + M[0][1] * v[1] + M[0][2] * v[2],
            M[1][0] * v[0] + M[1][1] * v[1] + M[1][2] * v[2],
            M[2][0] * v[0] + M[2][1] * v[1] + M[2][2] * v[2]]


def mat_t_vec(M, v):
    return [M[0][0] * v[0] + M[1][0] * v[1] + M[2][0] * v[2],
            M[0][1] * v[0] + M[1][1] * v[1] + M[2][1] * v[2],
            M[0][2] * v[0] + M[1][2] * v[1] + M[2][2] * v[2]]


def mat_mul(A, B):
    return [[sum([A[i][k] * B[k][j] for k in range(3)]) for j in range(3)] for i in range(3)]


def transpose(A):
    return [[A[j][i] for j in range(3)] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def norm(v):
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def rot_axis(axis, angle_rad):
    """Rodrigues rotation matrix about a unit axis."""
    x, y, z = axis
    c = math.cos(angle_rad)
    s = math.sin(angle_rad)
    C = 1.0 - c
    return [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]


def axis_angle(Q):
    """(unit axis, angle rad) of a rotation matrix, robust at 0 and pi."""
    tr = Q[0][0] + Q[1][1] + Q[2][2]
    c = max(-1.0, min(1.0, (tr - 1.0) / 2.0))
    ang = math.acos(c)
    if ang < 1e-9:
        return [1.0, 0.0, 0.0], 0.0
    if ang < math.pi - 1e-3:
        v = [Q[2][1] - Q[1][2], Q[0][2] - Q[2][0], Q[1][0] - Q[0][1]]
        n = norm(v)
        return [v[0] / n, v[1] / n, v[2] / n], ang
    # near pi: (Q + I) / 2 = a a^T
    i = 0
    for k in (1, 2):
        if Q[k][k] > Q[i][i]:
            i = k
    col = [(Q[r][i] + (1.0 if r == i else 0.0)) / 2.0 for r in range(3)]
    n = norm(col)
    return [col[0] / n, col[1] / n, col[2] / n], ang


def orientation(up, ref_axis="X", heading=0):
    """Body-to-world rotation R_bw for a board whose accel reads ``up`` (board axes) at rest,
    with board axis ``ref_axis`` (horizontal) pointing to HEADING_DIRS[heading]
    (0 away from the user = north, 1 left = west, 2 toward = south, 3 right = east)."""
    u = [float(x) for x in up]
    n = norm(u)
    u = [x / n for x in u]
    r = {"X": [1.0, 0.0, 0.0], "Y": [0.0, 1.0, 0.0], "Z": [0.0, 0.0, 1.0]}[ref_axis]
    d = r[0] * u[0] + r[1] * u[1] + r[2] * u[2]
    r = [r[i] - d * u[i] for i in range(3)]
    nr = norm(r)
    if nr < 1e-6:
        raise ValueError("ref axis %s is vertical for up %r" % (ref_axis, up))
    r = [x / nr for x in r]
    body = [r, cross(u, r), u]                       # rows: body vectors
    dw = list(HEADING_DIRS[heading % 4])
    world = [dw, cross([0.0, 0.0, 1.0], dw), [0.0, 0.0, 1.0]]  # rows: matching world vectors
    # R_bw = W^T B  (columns of W^T are the world vectors, rows of B the body ones)
    return mat_mul(transpose(world), body)


def target_orientation(target):
    return orientation(target.up, target.ref_axis, target.heading or 0)


# ---------------------------------------------------------------- PRNG
class Rng:
    """xorshift32 with Box-Muller normals; deterministic on every port."""

    def __init__(self, seed=12345):
        self.s = (seed & 0xFFFFFFFF) or 1
        self._spare = None

    def u32(self):
        x = self.s
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self.s = x
        return x

    def uniform(self):
        return (self.u32() + 0.5) / 4294967296.0

    def gauss(self):
        if self._spare is not None:
            g = self._spare
            self._spare = None
            return g
        r = math.sqrt(-2.0 * math.log(self.uniform()))
        t = 2.0 * math.pi * self.uniform()
        self._spare = r * math.sin(t)
        return r * math.cos(t)


# ---------------------------------------------------------------- time
class SimClock:
    """Fake clock with the logger's Clock interface; ``t_us`` advances only when told."""

    def __init__(self, start_ms=0):
        self.t_us = start_ms * 1000

    def ticks_ms(self):
        return self.t_us // 1000

    def ticks_diff(self, a, b):
        return a - b

    def ticks_add(self, a, d):
        return a + d

    def sleep_ms(self, ms):
        if ms > 0:
            self.t_us += int(ms * 1000)

    def advance_us(self, us):
        self.t_us += us


# ---------------------------------------------------------------- motion script
class Motion:
    """Scripted board motion.  Segments (times in ms from 0):

    still(ms, disturb=None)      hold the current orientation; disturb=(amplitude_gauss, period_ms)
                                 adds a changing field (a magnet or tool moved nearby)
    rotate_to(R, ms)             turn at a constant body rate to orientation R (R_bw)
    bump(ms, accel_g, rate_dps)  a knock: extra specific force and rate (body axes)
    ``stills`` lists (t0, t1, R, disturbed) of the still segments, for the assertions.
    """

    def __init__(self, R0):
        self.R = R0
        self.t = 0
        self.segs = []
        self.stills = []
        self.moves = []
        self._i = 0

    def still(self, ms, disturb=None):
        self.segs.append((self.t, self.t + ms, "still", self.R, disturb))
        self.stills.append((self.t, self.t + ms, self.R, disturb is not None))
        self.t += ms
        return self

    def rotate_to(self, R1, ms):
        Q = mat_mul(transpose(self.R), R1)
        axis, ang = axis_angle(Q)
        self.segs.append((self.t, self.t + ms, "rotate", self.R, (axis, ang)))
        self.moves.append((self.t, self.t + ms))
        self.R = R1
        self.t += ms
        return self

    def bump(self, ms=80, accel_g=(0.4, -0.2, 0.3), rate_dps=(30.0, -50.0, 20.0)):
        self.segs.append((self.t, self.t + ms, "bump", self.R, (accel_g, rate_dps)))
        self.moves.append((self.t, self.t + ms))
        self.t += ms
        return self

    @property
    def duration_ms(self):
        return self.t

    def state(self, t_ms):
        """(R_bw, omega_body_dps, extra_f_body_g, disturbance_world_gauss) at time t."""
        segs = self.segs
        if not segs:
            return self.R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None
        i = self._i
        if i >= len(segs) or segs[i][0] > t_ms:
            i = 0
        while i < len(segs) - 1 and segs[i][1] <= t_ms:
            i += 1
        self._i = i
        t0, t1, kind, R, data = segs[i]
        if t_ms >= t1:  # after the script: hold the last orientation
            return self.R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), None
        if kind == "still":
            dist = None
            if data is not None:
                amp, period = data
                ph = 2.0 * math.pi * (t_ms - t0) / period
                dist = (amp * math.sin(ph), amp * math.cos(1.3 * ph), 0.5 * amp * math.sin(0.7 * ph))
            return R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dist
        if kind == "rotate":
            axis, ang = data
            s = (t_ms - t0) / float(t1 - t0)
            Rt = mat_mul(R, rot_axis(axis, ang * s))
            rate = math.degrees(ang) * 1000.0 / (t1 - t0)
            return Rt, (axis[0] * rate, axis[1] * rate, axis[2] * rate), (0.0, 0.0, 0.0), None
        acc, rate = data
        return R, rate, acc, None


# ---------------------------------------------------------------- error model
EXAMPLE = {
    "accel": {"T": [[0.982, 0.011, -0.012], [0.004, 1.013, 0.008], [-0.009, 0.005, 0.996]],
              "h": [0.021, -0.013, 0.034]},
    "mag": {"T": [[0.519, 0.0147, -0.0098], [0.0049, 0.4655, 0.0196], [-0.0074, 0.0098, 0.5292]],
            "h": [0.112, -0.071, 0.183]},
    "gyro": {"bias": [1.2, -2.3, 0.7]},
    "noise": {"accel": 0.002, "mag": 0.0025, "gyro": 0.08},
    "inclination_deg": 64.0,
    "field_gauss": 0.49,
    "sensor": "LSM9DS1",
}


class ErrorModel:
    """Sensor truth.  ``params`` like EXAMPLE (any key may be left out)."""

    def __init__(self, params=None, seed=1):
        p = {}
        for k in EXAMPLE:
            p[k] = EXAMPLE[k]
        if params:
            for k in params:
                p[k] = params[k]
        self.params = p
        self.Ta = p["accel"]["T"]
        self.ha = p["accel"]["h"]
        self.Tm = p["mag"]["T"]
        self.hm = p["mag"]["h"]
        self.gbias = p["gyro"]["bias"]
        self.noise = p["noise"]
        inc = math.radians(p["inclination_deg"])
        self.field_gauss = p["field_gauss"]
        self.b_world = [0.0, math.cos(inc), -math.sin(inc)]  # unit, north and down
        sensor = str(p.get("sensor", "LSM9DS1")).upper()
        if sensor == "LSM9DS1":
            self.P = die_map()
        elif sensor == "IDENTITY":   # dies sharing axes
            self.P = ((1, 0, 0), (0, 1, 0), (0, 0, 1))
        else:
            raise ValueError("the simulator knows the dies of LSM9DS1 (or IDENTITY), not %r" % sensor)
        self.rng = Rng(seed)

    @staticmethod
    def from_calibration(cal, noise=None, gyro_bias=None, seed=1):
        """Truth from a calibration-style dict (accel/mag T and h, inclination_deg).

        With ``R`` (a real calibration file), the file's convention holds exactly:
        ``y_m = T_m m + h_m`` with ``m = R^T b`` (b the field in accel axes), so any
        reflection between the dies is already inside ``mag.T``.  Without ``R``, ``mag.T``
        is taken in die axes and the sensor's axis map is applied, as for EXAMPLE.
        """
        p = {"accel": {"T": cal["accel"]["T"], "h": cal["accel"]["h"]},
             "mag": {"T": cal["mag"]["T"], "h": cal["mag"]["h"]}}
        if "inclination_deg" in cal:
            p["inclination_deg"] = cal["inclination_deg"]
        if cal.get("field"):
            p["field_gauss"] = cal["field"]
        if noise:
            p["noise"] = noise
        if gyro_bias:
            p["gyro"] = {"bias": gyro_bias}
        model = ErrorModel(p, seed)
        if "R" in cal:
            model.P = cal["R"]  # true_f_m computes P^T b = R^T b = m
        return model

    def true_f_m(self, R, extra_f=(0.0, 0.0, 0.0), dist=None):
        """Specific force (accel axes, g) and field direction*scale (mag die axes, |m|=1 at rest)."""
        f = mat_t_vec(R, G_WORLD)
        f = [f[0] + extra_f[0], f[1] + extra_f[1], f[2] + extra_f[2]]
        b = self.b_world
        if dist is not None:
            k = 1.0 / self.field_gauss
            b = [b[0] + dist[0] * k, b[1] + dist[1] * k, b[2] + dist[2] * k]
        m_acc = mat_t_vec(R, b)
        m_die = mat_t_vec(self.P, m_acc)  # P^T v: accel axes -> mag die axes
        return f, m_die

    def expected(self, R):
        """Noise-free (accel, mag) readings for orientation R at rest, in g and gauss."""
        f, m = self.true_f_m(R)
        a = mat_vec(self.Ta, f)
        y = mat_vec(self.Tm, m)
        return ([a[i] + self.ha[i] for i in range(3)], [y[i] + self.hm[i] for i in range(3)])

    def accel_gyro(self, R, omega, extra_f):
        f, _ = self.true_f_m(R, extra_f)
        a = mat_vec(self.Ta, f)
        na = self.noise["accel"]
        ng = self.noise["gyro"]
        g = self.rng.gauss
        acc = [a[i] + self.ha[i] + na * g() for i in range(3)]
        gyr = [omega[i] + self.gbias[i] + ng * g() for i in range(3)]
        return acc, gyr

    def mag(self, R, dist):
        _, m = self.true_f_m(R, (0.0, 0.0, 0.0), dist)
        y = mat_vec(self.Tm, m)
        nm = self.noise["mag"]
        g = self.rng.gauss
        return [y[i] + self.hm[i] + nm * g() for i in range(3)]


# ---------------------------------------------------------------- the chip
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
    """The two LSM9DS1 dies on one bus, driven by a Motion, an ErrorModel and a SimClock."""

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
        self._fifo_idx = -1
        self.reset_xg()
        self.reset_mag()

    def reset_xg(self):
        for i in range(128):
            self.xg[i] = 0
        self.xg[0x0F] = 0x68
        self.xg[0x22] = 0x04
        self._xg_idx = -1
        self.fifo_level = 0
        self._fifo_idx = -1

    def reset_mag(self):
        for i in range(128):
            self.m[i] = 0
        self.m[0x0F] = 0x3D
        self.m[0x20] = 0x10
        self.m[0x22] = 0x03
        self._m_idx = -1

    # settings decoded from the registers
    def xg_odr(self):
        g = _XG_ODR[self.xg[0x10] >> 5]
        return g if g else _XG_ODR[self.xg[0x20] >> 5]

    def mag_odr(self):
        return _MAG_ODR[(self.m[0x20] >> 2) & 7]

    def _fifo_sync(self, idx):
        """FIFO level: samples taken since the FIFO was switched on, at most 32."""
        if self.fifo_on():
            if self._fifo_idx < 0:
                self._fifo_idx = idx
            self.fifo_level = min(32, self.fifo_level + max(0, idx - self._fifo_idx))
            self._fifo_idx = idx
        else:
            self.fifo_level = 0
            self._fifo_idx = -1

    def fifo_on(self):
        return bool(self.xg[0x23] & 0x02) and (self.xg[0x2E] >> 5) != 0

    def mag_on(self):
        return (self.m[0x22] & 3) == 0

    def _reset_clock(self):
        t = self.clock.t_us
        if self._rst_xg is not None and t >= self._rst_xg:
            self.xg[0x22] &= 0xFE
            self._rst_xg = None
        if self._rst_m is not None and t >= self._rst_m:
            self.m[0x21] &= 0xFB
            self._rst_m = None

    def _reset_end(self, die):
        us = self.reset_us[die]
        return float("inf") if us is None else self.clock.t_us + us

    def _update(self):
        self._reset_clock()
        t_ms = self.clock.t_us / 1000.0
        odr = self.xg_odr()
        if odr:
            idx = int(t_ms * odr / 1000.0)
            if idx != self._xg_idx:
                self._xg_idx = idx
                ts = idx * 1000.0 / odr
                R, omega, extra, _ = self.motion.state(ts)
                acc, gyr = self.model.accel_gyro(R, omega, extra)
                ka = 1000.0 / _ACC_SENS[(self.xg[0x20] >> 3) & 3]
                kg = 1000.0 / _GYR_SENS[(self.xg[0x10] >> 3) & 3]
                for i in range(3):
                    _put16(self.xg, 0x28 + 2 * i, _clamp16(acc[i] * ka))
                    _put16(self.xg, 0x18 + 2 * i, _clamp16(gyr[i] * kg))
                self.xg[0x17] = self.xg[0x27] = 0x03
                self.xg_samples += 1
            self._fifo_sync(idx)
        if self.mag_on():
            odr = self.mag_odr()
            idx = int(t_ms * odr / 1000.0)
            if idx != self._m_idx:
                self._m_idx = idx
                ts = idx * 1000.0 / odr
                R, _, _, dist = self.motion.state(ts)
                y = self.model.mag(R, dist)
                km = 1000.0 / _MAG_SENS[(self.m[0x21] >> 5) & 3]
                for i in range(3):
                    _put16(self.m, 0x28 + 2 * i, _clamp16(y[i] * km))
                self.m[0x27] = 0x08
                self.mag_samples += 1

    def write(self, addr, reg, data):
        if addr == self.xg_address:
            r = reg & 0x7F
            inc = self.xg[0x22] & 0x04
            for b in data:
                self.xg[r] = b
                if r == 0x22 and b & 0x01:  # SW_RESET: self-clearing
                    self.reset_xg()
                    self.xg[0x22] = b
                    self._rst_xg = self._reset_end(0)
                if inc:
                    r = (r + 1) & 0x7F
            odr = self.xg_odr()
            self._fifo_sync(int(self.clock.t_us / 1000.0 * odr / 1000.0) if odr else 0)
        else:
            r = reg & 0x7F
            inc = self.mag_write_autoinc or reg & 0x80
            for b in data:
                self.m[r] = b
                if r == 0x21 and b & 0x04:  # SOFT_RST: self-clearing
                    self.reset_mag()
                    self.m[0x21] = (b & ~0x08) & 0xFF
                    self._rst_m = self._reset_end(1)
                if inc:
                    r = (r + 1) & 0x7F

    def read(self, addr, reg, n):
        self._update()
        out = bytearray(n)
        if addr == self.xg_address:
            r = reg & 0x7F
            inc = self.xg[0x22] & 0x04
            regs = self.xg
            if not self.fifo_on():
                self.fifo_level = 0
            elif r == 0x28 and self.fifo_level:  # an accel read takes the oldest FIFO entry
                self.fifo_level -= 1
            self.xg[0x2F] = self.fifo_level | (0x40 if self.fifo_level >= 32 else 0)
        else:
            r = reg & 0x7F
            inc = reg & 0x80
            regs = self.m
        for i in range(n):
            out[i] = regs[r]
            if inc:
                r = (r + 1) & 0x7F
        return out


class SimBus:
    """machine.I2C + busio.I2C look-alike for one or more SimLSM9DS1."""

    def __init__(self, chip, clock=None, us_per_byte=23, us_per_transfer=20):
        self.chip = chip
        self.clock = clock or chip.clock
        self.us_per_byte = us_per_byte
        self.us_per_transfer = us_per_transfer
        self.writes = []
        self.reads = 0
        self._locked = False
        self._ptr = {}

    def _dev(self, addr):
        if addr not in (self.chip.xg_address, self.chip.mag_address):
            raise OSError(19)  # ENODEV, as machine.I2C does for a NACK
        return self.chip

    def _cost(self, n):
        self.clock.advance_us(self.us_per_transfer + self.us_per_byte * n)

    @staticmethod
    def _fill(buf, data, start=0):
        for i in range(len(data)):
            struct.pack_into("B", buf, start + i, data[i])

    # machine.I2C
    def scan(self):
        return sorted([self.chip.mag_address, self.chip.xg_address])

    def writeto_mem(self, addr, reg, buf, addrsize=8):
        self._dev(addr)
        data = bytes(buf)
        self.writes.append((addr, reg, data))
        self._cost(len(data) + 2)
        self.chip.write(addr, reg, data)

    def readfrom_mem(self, addr, reg, n, addrsize=8):
        self._dev(addr)
        self.reads += 1
        self._cost(n + 3)
        return bytes(self.chip.read(addr, reg, n))

    def readfrom_mem_into(self, addr, reg, buf, addrsize=8):
        self._dev(addr)
        self.reads += 1
        n = len(bytes(buf))  # byte length (buf may be a memoryview of array('h'))
        self._cost(n + 3)
        self._fill(buf, self.chip.read(addr, reg, n))

    # busio.I2C
    def try_lock(self):
        if self._locked:
            return False
        self._locked = True
        return True

    def unlock(self):
        self._locked = False

    def _need_lock(self):
        if not self._locked:
            raise RuntimeError("Function requires lock")

    def writeto(self, addr, buf, start=0, end=None):
        self._need_lock()
        self._dev(addr)
        if end is None:
            end = len(buf)
        data = bytes(buf[start:end])
        self._cost(len(data) + 1)
        if not data:
            return  # probe
        self._ptr[addr] = data[0]
        if len(data) > 1:
            self.writes.append((addr, data[0], data[1:]))
            self.chip.write(addr, data[0], data[1:])

    def readfrom_into(self, addr, buf, start=0, end=None):
        self._need_lock()
        self._dev(addr)
        if end is None:
            end = len(buf)
        self.reads += 1
        self._cost(end - start + 1)
        self._fill(buf, self.chip.read(addr, self._ptr.get(addr, 0), end - start), start)

    def writeto_then_readfrom(self, addr, out_buffer, in_buffer, out_start=0, out_end=None,
                              in_start=0, in_end=None):
        self._need_lock()
        self._dev(addr)
        if out_end is None:
            out_end = len(out_buffer)
        if in_end is None:
            in_end = len(in_buffer)
        data = bytes(out_buffer[out_start:out_end])
        if len(data) != 1:
            raise OSError(5)
        self._ptr[addr] = data[0]
        self.reads += 1
        self._cost(in_end - in_start + 3)
        self._fill(in_buffer, self.chip.read(addr, data[0], in_end - in_start), in_start)

    def deinit(self):
        pass

    def writes_to(self, addr, reg):
        """Recorded values landing in register ``reg`` of ``addr``, in order: accel/gyro writes
        taken as auto-incrementing (IF_ADD_INC, on after reset), magnetometer writes as the
        chip's rule says (sub-address MSB, or ``mag_write_autoinc``)."""
        out = []
        chip = self.chip
        for a, r, data in self.writes:
            if a != addr:
                continue
            inc = a != chip.mag_address or chip.mag_write_autoinc or r & 0x80
            r &= 0x7F
            if not inc:
                if r == reg:
                    out.extend(data)
            elif r <= reg < r + len(data):
                out.append(data[reg - r])
        return out


# ---------------------------------------------------------------- sessions
class ScriptedConsole:
    """Console commands at given times: [(t_ms, 'r'), ...]."""

    def __init__(self, clock, events):
        self.clock = clock
        self.events = list(events)

    def read_char(self):
        if self.events and self.clock.ticks_ms() >= self.events[0][0]:
            return self.events.pop(0)[1]
        return None


def guided_motion(targets, hold_ms=2500, move_ms=1500, first_hold_ms=None):
    """Motion visiting each target (plans.Target) in order, still for hold_ms at each."""
    R0 = target_orientation(targets[0])
    m = Motion(R0)
    m.still(first_hold_ms or hold_ms)
    for t in targets[1:]:
        m.rotate_to(target_orientation(t), move_ms)
        m.still(hold_ms)
    return m


def make_board(motion, params=None, seed=1, xg_address=0x6B, mag_address=0x1E, **chip_kw):
    """(clock, chip, bus) for a motion; ``chip_kw`` go to SimLSM9DS1 (mag_write_autoinc)."""
    clock = SimClock()
    chip = SimLSM9DS1(motion, ErrorModel(params, seed), clock, xg_address, mag_address, **chip_kw)
    return clock, chip, SimBus(chip, clock)


class Capture:
    """A printer that keeps the logger's lines (bounded by the test's length)."""

    def __init__(self, echo=False):
        self.lines = []
        self.echo = echo

    def __call__(self, line):
        self.lines.append(line)
        if self.echo:
            print(line)

    def tagged(self, tag):
        p = tag + " "
        return [ln[len(p):] for ln in self.lines if ln.startswith(p)]


# ---------------------------------------------------------------- test helpers
def tmp_dir(prefix="dipcal"):
    """A fresh writable folder: tempfile under CPython, _mptest.tmpdir (runner's cwd) elsewhere."""
    import sys
    if sys.implementation.name == "cpython":
        import tempfile
        return tempfile.mkdtemp(prefix=prefix + "_")
    from _mptest import tmpdir
    return tmpdir(prefix)


def window_inside_still(motion, t_end_abs_ms, window_ms, allow_disturbed=False):
    """The still segment (t0, t1, R, disturbed) that wholly contains [t_end - window, t_end],
    or None when the window touches a rotation or a bump."""
    t_start = t_end_abs_ms - window_ms
    for seg in motion.stills:
        t0, t1, R, disturbed = seg
        if (t0 <= t_start or t0 == 0) and t_end_abs_ms <= t1 + 1:
            if disturbed and not allow_disturbed:
                return None
            return seg
    return None
