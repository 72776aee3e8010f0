"""The sensor errors of the simulated board: the truth a calibration should find
(MicroPython and CPython).

* ``ErrorModel``: the errors in the calibration-file convention (``y_a = T_a f + h_a``,
  ``y_m = T_m m + h_m`` with |f| = |m| = 1 at rest, m in magnetometer die axes
  = P^T R^T B_world; ``y_g = T_g w + h_g`` in dps, w the body rate in the accelerometer's
  axes, T_g a full 3x3: scale, cross-axis and the gyro die's misalignment) and Gaussian noise
  (the gyro's from its rate noise density at the chip's ODR); ``from_calibration(cal)``
  injects the truth of another simulator (a dict with accel/mag T and h, like a calibration
  file, and its gyro T and h when it has them); ``gyro_truth(seed)`` draws a gyro.
  The chips quantise, saturate and time the samples; this module only says what a
  perfect converter would read.
* ``DIE_MAPS``: P (v_accel = P v_mag) of each sensor the model knows, by ``params["sensor"]``;
  the LSM9DS1's from the datasheet's Figure 1 (``FIGURE1_AXES``), written here independently
  of dipcal_model.axes so that a test can hold the fit's axis map against it.
* ``Rng``: a tiny xorshift PRNG with normals, the same on every port.
"""

import math

from dipcal_model.linalg3 import mat_vec, transpose3
from sim_motion import G_WORLD

# The LSM9DS1 package as datasheet DocID025715 Figure 1 ("Pin connections") draws it: the
# directions of each die's X, Y, Z axes in one frame fixed to the package (top view, the
# accelerometer/gyro axes drawn as x right, y up, z out of the top face; the magnetometer's X
# arrow points the other way, its Y and Z the same).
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


DIE_MAPS = {"LSM9DS1": die_map(), "IDENTITY": ((1, 0, 0), (0, 1, 0), (0, 0, 1))}  # IDENTITY: dies sharing axes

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


EXAMPLE = {
    "accel": {"T": [[0.982, 0.011, -0.012], [0.004, 1.013, 0.008], [-0.009, 0.005, 0.996]],
              "h": [0.021, -0.013, 0.034]},
    "mag": {"T": [[0.519, 0.0147, -0.0098], [0.0049, 0.4655, 0.0196], [-0.0074, 0.0098, 0.5292]],
            "h": [0.112, -0.071, 0.183]},
    # scale errors of 2-3 %, cross-axis/misalignment terms of 0.5-1 deg (0.009-0.017), the
    # zero-rate level ("bias"; the older name of h, still taken)
    "gyro": {"T": [[1.021, 0.012, -0.009], [-0.015, 0.968, 0.011], [0.008, -0.013, 1.034]],
             "h": [1.2, -2.3, 0.7]},
    # per-sample RMS; the gyro's comes from GYRO_NOISE_DENSITY at the chip's ODR unless
    # "gyro" is given here
    "noise": {"accel": 0.002, "mag": 0.0025},
    "inclination_deg": 64.0,
    "field_gauss": 0.49,
    "sensor": "LSM9DS1",
}


# LSM9DS1 gyro rate noise density, dps/sqrt(Hz): the figure the project uses for the LSM9DS1
# (docs/gyro.md's stream measurement); the per-sample RMS is density * sqrt(ODR / 2), the
# noise band taken as the Nyquist band: 0.082 dps at 59.5 Hz (the 0.08 dps this model used
# before), 0.116 dps at 119 Hz.
GYRO_NOISE_DENSITY = 0.015
IDENTITY3 = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]


def gyro_truth(seed, scale_sd=0.02, misalign_deg=0.8, bias_dps=2.5):
    """A random gyro ``{"T", "h"}`` (dps): per-axis scale errors N(0, scale_sd), every
    off-diagonal term N(0, misalign_deg) (cross-axis and die misalignment together, as small
    angles), bias uniform in +-bias_dps.  The same seed gives the same gyro on every port."""
    rng = Rng(seed * 2654435761 + 97)
    k = math.radians(misalign_deg)
    T = [[0.0] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            T[i][j] = 1.0 + scale_sd * rng.gauss() if i == j else k * rng.gauss()
    h = [bias_dps * (2.0 * rng.uniform() - 1.0) for _ in range(3)]
    return {"T": T, "h": h}


def _gyro_params(g):
    # {"T", "h"} (or the older {"bias"}) -> (T, h)
    if "T" in g:
        T = [[float(x) for x in row] for row in g["T"]]
    else:
        T = [row[:] for row in IDENTITY3]
    h = g["h"] if "h" in g else g["bias"]
    return T, [float(x) for x in h]


def _mat_t_vec(M, v):
    return mat_vec(transpose3(M), v)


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
        self.Tg, self.hg = _gyro_params(p["gyro"])
        self.gbias = self.hg
        self.noise = p["noise"]
        self.gyro_noise_density = p.get("gyro_noise_density", GYRO_NOISE_DENSITY)
        inc = math.radians(p["inclination_deg"])
        self.field_gauss = p["field_gauss"]
        self.b_world = [0.0, math.cos(inc), -math.sin(inc)]  # unit, north and down
        sensor = str(p.get("sensor", "LSM9DS1")).upper()
        if sensor not in DIE_MAPS:
            raise ValueError("the simulator knows the dies of %s, not %r"
                             % (" and ".join(sorted(DIE_MAPS)), sensor))
        self.P = DIE_MAPS[sensor]
        self.rng = Rng(seed)

    @staticmethod
    def from_calibration(cal, noise=None, gyro_bias=None, seed=1):
        """Truth from a calibration-style dict (accel/mag T and h, inclination_deg, and the
        gyro's T and h, dps or rad/s as its units say; ``gyro_bias`` replaces h).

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
        if cal.get("gyro"):
            T, h = _gyro_params(cal["gyro"])
            if (cal.get("units") or {}).get("gyro") == "rad/s":
                h = [math.degrees(x) for x in h]
            p["gyro"] = {"T": T, "h": h}
        if gyro_bias:
            p["gyro"] = {"T": p.get("gyro", EXAMPLE["gyro"])["T"], "h": gyro_bias}
        model = ErrorModel(p, seed)
        if "R" in cal:
            model.P = cal["R"]  # true_f_m computes P^T b = R^T b = m
        return model

    def true_f_m(self, R, extra_f=(0.0, 0.0, 0.0), dist=None):
        """Specific force (accel axes, g) and field direction*scale (mag die axes, |m|=1 at rest)."""
        f = _mat_t_vec(R, G_WORLD)
        f = [f[0] + extra_f[0], f[1] + extra_f[1], f[2] + extra_f[2]]
        b = self.b_world
        if dist is not None:
            k = 1.0 / self.field_gauss
            b = [b[0] + dist[0] * k, b[1] + dist[1] * k, b[2] + dist[2] * k]
        m_acc = _mat_t_vec(R, b)
        m_die = _mat_t_vec(self.P, m_acc)  # P^T v: accel axes -> mag die axes
        return f, m_die

    def expected(self, R):
        """Noise-free (accel, mag) readings for orientation R at rest, in g and gauss."""
        f, m = self.true_f_m(R)
        a = mat_vec(self.Ta, f)
        y = mat_vec(self.Tm, m)
        return ([a[i] + self.ha[i] for i in range(3)], [y[i] + self.hm[i] for i in range(3)])

    def gyro_expected(self, omega):
        """Noise-free gyro reading y_g = T_g w + h_g (dps, gyro die axes) for the body rate
        w (dps, accelerometer axes)."""
        y = mat_vec(self.Tg, omega)
        return [y[i] + self.hg[i] for i in range(3)]

    def gyro_sd(self, odr_hz=None):
        """Per-sample RMS gyro noise (dps): noise["gyro"] when given, else the rate noise
        density over the Nyquist band of the ODR (59.5 Hz when none is said)."""
        if "gyro" in self.noise:
            return self.noise["gyro"]
        return self.gyro_noise_density * math.sqrt((odr_hz or 59.5) / 2.0)

    def accel_gyro(self, R, omega, extra_f, odr_hz=None):
        f, _ = self.true_f_m(R, extra_f)
        a = mat_vec(self.Ta, f)
        na = self.noise["accel"]
        ng = self.gyro_sd(odr_hz)
        g = self.rng.gauss
        acc = [a[i] + self.ha[i] + na * g() for i in range(3)]
        y = self.gyro_expected(omega)
        gyr = [y[i] + ng * g() for i in range(3)]
        return acc, gyr

    def mag(self, R, dist):
        _, m = self.true_f_m(R, (0.0, 0.0, 0.0), dist)
        y = mat_vec(self.Tm, m)
        nm = self.noise["mag"]
        g = self.rng.gauss
        return [y[i] + self.hm[i] + nm * g() for i in range(3)]
