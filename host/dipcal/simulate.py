"""LSM9DS1-like simulator of still-pose calibration logs, with a known truth.

World frame: ENU (x east, y magnetic north, z up).  An orientation is the rotation
matrix ``C`` body -> world (columns = body axes in world coordinates).  At rest the
accelerometer measures the specific force, which points **up**; the field points north
and down by the dip (WMM sign)::

    f_body = C^T (0, 0, 1)                      |f| = 1
    b_body = C^T (0, cos dip, -sin dip)         |b| = 1,  f.b = -sin(dip)
    y_a = accel.T f_body + accel.h              (g)
    y_m = mag.T (R^T b_body) + mag.h            (gauss)

The truth is a calibration dict (format v1, units g / gauss, in dipcal's gauge) so
``dipcal simulate --truth`` writes exactly what ``dipcal fit`` should find.

Error model (``make_truth``): accelerometer bias (+-60 mg), scale (1 %), cross-coupling
(0.5 %); magnetometer hard iron (+-0.25 gauss), soft iron (3 %), scale (3 %),
cross-coupling (1 %), the die's X reflection (``dipcal_model.axes`` LSM9DS1 map) and a
few degrees of misalignment R.  Noise (per sample, RMS), quantisation (1 LSB of the
range) and saturation (+-range) follow ``NOISE_G`` / ``NOISE_GAUSS`` / ``LSB_*``.

Orientation plans (``plan_orientations``): the board's own, from ``dipcal_device.plans``
(the logger prompts the user through exactly these poses):

* ``"12"``: the 6 faces and the 6 diagonals +-(X+Y), +-(X+Z), +-(Y+Z) (45-degree tilts),
  12 distinct gravity directions, headings rotating through the four quarter turns;
* ``"24"``: 6 faces x 4 headings (quarter turns on the table): only 6 distinct gravity
  directions when placed perfectly -- the joint fit still determines everything, because
  the four headings of a face pin its gravity direction in magnetometer axes through the
  constant dip (see ``dipcal.solver.init.axes_ellipsoid_fit``);
* ``"random"``: uniformly random orientations.

Each placed by hand: a random rotation with each Euler angle uniform in
+-``hand_error_deg`` (default 20, the paper's figure) is applied on top.

Example::

    from dipcal import simulate
    rng = np.random.default_rng(1)
    truth = simulate.make_truth(rng)
    C = simulate.plan_orientations("24", rng)
    sim = simulate.simulate(truth, C, rng, per_pose=100)
    sim["Ya"], sim["Ym"], sim["sd_a"], sim["n"]
"""

import datetime
import hashlib
import json
import math

import numpy as np

from dipcal import readings
from dipcal.rotations import euler_zyx, random_rotations, tilted_rotations  # noqa: F401 (re-exported)
from dipcal.solver import gauge
from dipcal_device import lsm9ds1reg
from dipcal_model import axes, logfile

G0 = readings.G0
# LSM9DS1 sensitivities by full scale, g and gauss per LSB: the board reader's datasheet tables
# (dipcal_device.lsm9ds1reg, in mg and mgauss per LSB).
LSB_G = {g: mg * 1e-3 for g, mg in lsm9ds1reg.ACCEL_FS}
LSB_GAUSS = {gauss: mgauss * 1e-3 for gauss, mgauss in lsm9ds1reg.MAG_FS}
# Per-sample RMS noise.  The LSM9DS1 datasheet gives none for the accelerometer; these are
# typical measured values at 119-238 Hz; magnetometer after LIS3MDL-class dies (~3 mgauss).
NOISE_G = {2: 1.8e-3, 4: 2.0e-3, 8: 2.4e-3, 16: 3.5e-3}
NOISE_GAUSS = {4: 3.0e-3, 8: 3.5e-3, 12: 4.0e-3, 16: 4.5e-3}
DEFAULT_DIP = 54.9       # about Athens in 2025 (WMM2025 54.90 deg, 0.4647 gauss)
DEFAULT_FIELD = 0.4647

# ---------------------------------------------------------------------------------------
# Pose plans: the board's own (``dipcal_device.plans``), so a simulated session follows
# exactly the prompts a user gets.  A target is "up" (what the accelerometer reads at rest,
# board axes) plus a heading: the horizontal board axis ``ref_axis`` points away from the
# user (0), to the left (1), toward the user (2) or to the right (3).  The simulated user
# faces magnetic north (the same convention as the logger tests' register-level simulator).
HEADING_DIRS = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def plan_targets(plan):
    """The ``dipcal_device.plans`` targets of plan '12' or '24'."""
    from dipcal_device import plans
    return plans.get(str(plan)).targets


def target_orientation(target):
    """Body -> world rotation (ENU) of a board placed as ``target`` asks: ``target.up`` at
    the zenith, the horizontal part of ``target.ref_axis`` towards HEADING_DIRS[heading]."""
    u = np.asarray(target.up, float)
    u = u / np.linalg.norm(u)
    r = np.eye(3)["XYZ".index(target.ref_axis)]
    r = r - u * (r @ u)
    if np.linalg.norm(r) < 1e-6:
        raise ValueError("reference axis %s is vertical for up %r" % (target.ref_axis, target.up))
    r = r / np.linalg.norm(r)
    body = np.array([r, np.cross(u, r), u])                     # rows: body vectors
    dw = HEADING_DIRS[(target.heading or 0) % 4]
    world = np.array([dw, np.cross([0.0, 0.0, 1.0], dw), [0.0, 0.0, 1.0]])
    return world.T @ body


def plan_orientations(plan, rng, hand_error_deg=20.0):
    """Orientations (K, 3, 3) body -> world for ``plan`` '12' or '24' (the board's plans,
    ``dipcal_device.plans``), 'random' (24 poses), 'random:K' or an integer K (K random poses).  Planned
    poses get a hand placement error: a rotation about the body axes with each Euler angle
    uniform in +-``hand_error_deg`` (the paper's figure, 20 deg; 0 = placed perfectly)."""
    plan = str(plan)
    if plan in ("12", "24"):
        base = np.array([target_orientation(t) for t in plan_targets(plan)])
    else:
        k = 24 if plan == "random" else int(plan.split(":", 1)[1] if plan.startswith("random:") else plan)
        if k < 1:
            raise ValueError("number of poses must be positive")
        return random_rotations(rng, k)
    if hand_error_deg:
        e = np.radians(hand_error_deg)
        out = []
        for C in base:
            y, p, r = rng.uniform(-e, e, 3)
            out.append(C @ euler_zyx(y, p, r))   # error about the body axes
        base = np.array(out)
    return base


def plan_labels(plan):
    """The prompts of a plan's poses ('pose 5/12: stand the board on its front edge, ...'),
    or None for random poses."""
    if str(plan) not in ("12", "24"):
        return None
    t = plan_targets(plan)
    return [x.prompt(i + 1, len(t)) for i, x in enumerate(t)]


# ---------------------------------------------------------------------------------------
def _rot_small(rng, deg):
    w = rng.standard_normal(3)
    w *= math.radians(deg) / np.linalg.norm(w)
    return gauge.expm_so3(w)


def gyro_truth(rng):
    """A true gyro ``{"T", "h"}`` (dps; ``y_g = T w + h``, w in the accelerometer's axes):
    per-axis scale errors of sd 2 %, every off-diagonal term (cross-axis and the gyro die's
    misalignment) of sd 0.8 deg, a zero-rate level uniform in +-2.5 dps.  Drawn from a
    generator seeded by ``rng``'s state, which it does not advance (the accel/mag truth and
    whatever the caller draws next stay those of the same seed before the gyro was added)."""
    state = json.dumps(rng.bit_generator.state, sort_keys=True, default=str)
    g = np.random.default_rng(int(hashlib.sha256(state.encode()).hexdigest()[:16], 16))
    T = np.eye(3) + np.diag(g.normal(0, 0.02, 3))
    off = g.normal(0, math.radians(0.8), (3, 3))
    np.fill_diagonal(off, 0)
    return {"T": (T + off).tolist(), "h": g.uniform(-2.5, 2.5, 3).tolist()}


def make_truth(rng, sensor="LSM9DS1", accel_range_g=16, mag_range_gauss=16, dip_deg=DEFAULT_DIP,
               field_gauss=DEFAULT_FIELD, misalignment_deg=None, axis_map=None, mount=None):
    """Random LSM9DS1-like true calibration (dict, format v1, units g, gauss and dps, gauge
    canonical), with the gyro's truth (``gyro_truth``; in the axes of the truth's accel.T, as
    the simulated chips apply it).  ``rng`` may be a seed.  ``axis_map`` (3x3) overrides the
    sensor's map; ``mount`` (3x3 rotation) turns the magnetometer die relative to the
    accelerometer (e.g. a 180-degree mount)."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    P = np.asarray(axis_map if axis_map is not None else axes.axis_map(sensor), float)
    Ta = np.eye(3) + np.diag(rng.normal(0, 0.01, 3))
    off = rng.normal(0, 0.005, (3, 3))
    np.fill_diagonal(off, 0)
    Ta = Ta + off
    ha = rng.uniform(-0.06, 0.06, 3)
    scale = np.eye(3) + np.diag(rng.normal(0, 0.03, 3))
    cc = np.eye(3) + np.triu(rng.normal(0, 0.01, (3, 3)), 1)
    A = rng.normal(0, 0.03, (3, 3))
    soft = np.eye(3) + (A + A.T) / 2.0
    K = scale @ cc @ soft
    if mount is not None:
        P = np.asarray(mount, float) @ P      # v_accel = mount P v_mag
    Tm = field_gauss * K @ P.T
    hm = rng.uniform(-0.25, 0.25, 3)
    if misalignment_deg is None:
        misalignment_deg = rng.uniform(1.0, 4.0)
    R = _rot_small(rng, misalignment_deg)
    cal = {
        "format": "dipcal-calibration", "version": 1,
        "created": datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0).isoformat(),
        "units": {"accel": "g", "mag": "gauss"},
        "sensor": {"name": str(sensor).upper(), "accel_range_g": accel_range_g,
                   "mag_range_gauss": mag_range_gauss},
        "accel": {"T": Ta.tolist(), "h": ha.tolist()},
        "mag": {"T": Tm.tolist(), "h": hm.tolist()},
        "R": R.tolist(),
        "inclination_deg": float(dip_deg),
        "gravity": 1.0,
        "field": float(field_gauss),
        "solver": {"method": "truth", "message": "simulation truth"},
    }
    cal = gauge.canonicalize(cal, P)
    # after the gauge is fixed: the gyro's w is in the canonical accelerometer axes, the
    # frame the simulator's body rate is in (y_a = T_a f, f in body axes)
    cal["gyro"] = gyro_truth(rng)
    cal["units"]["gyro"] = "dps"
    return cal


def paper_truth():
    """The paper's Section 5.2 numbers (m/s2, gauss; R projected onto SO(3)), dip 54.6025 deg."""
    Ta = [[9.7710, 0.0018, -0.0030], [0.0019, 9.7032, -0.0011], [-0.0087, -0.0013, 9.6927]]
    ha = [-0.1472, -0.0011, -0.1274]
    Tm = [[0.4620, -0.0293, -0.0370], [0.0686, 0.4379, 0.0303], [0.0427, -0.0336, 0.4369]]
    hm = [-0.1760, 0.2214, 0.0398]
    R = gauge.project_so3(np.array([[0.9980, -0.0524, -0.0837], [0.0592, 0.9936, 0.0597],
                                    [0.0813, -0.0654, 0.9944]]))
    return {"format": "dipcal-calibration", "version": 1, "created": "2020-01-23T00:00:00+00:00",
            "units": {"accel": "m/s2", "mag": "gauss"},
            "sensor": {"name": "LSM9DS1", "accel_range_g": 16, "mag_range_gauss": 16,
                       "accel_odr_hz": 238, "mag_odr_hz": 80},
            "accel": {"T": Ta, "h": ha}, "mag": {"T": Tm, "h": hm}, "R": R.tolist(),
            "inclination_deg": 54.6025, "gravity": 9.7223, "field": 0.4457,
            "solver": {"method": "paper Section 5.2", "message": "Papafotis & Sotiriadis 2020"}}


def true_directions(C, dip_deg):
    """Unit specific force f (up) and field b in body axes for orientations C (K,3,3)."""
    C = np.asarray(C, float).reshape(-1, 3, 3)
    d = math.radians(dip_deg)
    up = np.array([0.0, 0.0, 1.0])
    bw = np.array([0.0, math.cos(d), -math.sin(d)])
    F = np.einsum("kji,j->ki", C, up)
    B = np.einsum("kji,j->ki", C, bw)
    return F, B


def sensor_reading(truth, C, dip_deg=None, disturbance=None, accel_extra=None):
    """True raw readings before noise, in the truth's units (g / gauss for make_truth):
    ``(Ya, Ym)`` each (K, 3) for orientations C (K,3,3) body -> world, or (3,) for one.

    ``disturbance`` (K,3) adds a field in body axes (units of |field| = 1);
    ``accel_extra`` (K,3) adds a specific force in body axes (units of |g| = 1)."""
    single = np.ndim(C) == 2
    dip = truth["inclination_deg"] if dip_deg is None else dip_deg
    F, B = true_directions(C, dip)
    if accel_extra is not None:
        F = F + accel_extra
    if disturbance is not None:
        B = B + disturbance
    Ta = np.asarray(truth["accel"]["T"], float)
    Tm = np.asarray(truth["mag"]["T"], float)
    R = np.asarray(truth["R"], float)
    Ya = F @ Ta.T + np.asarray(truth["accel"]["h"], float)
    Ym = (B @ R) @ Tm.T + np.asarray(truth["mag"]["h"], float)   # m = R^T b
    if single:
        return Ya[0], Ym[0]
    return Ya, Ym


def unit_scale(unit):
    """Multiplier from g / gauss to a log unit (counts handled by the caller)."""
    return {"g": 1.0, "m/s2": G0, "gauss": 1.0, "uT": 100.0}.get(unit)


def simulate(truth, C, rng, per_pose=100, accel_range_g=None, mag_range_gauss=None,
             noise_g=None, noise_gauss=None, disturbed=0, moving=0.0, quantize=True,
             raw=False):
    """Simulate still poses.  ``truth`` in g / gauss; ``C`` (K,3,3) orientations.

    Each pose: ``per_pose`` samples with white noise, quantisation to the LSB of the range
    and saturation at +-range; a row is the pose's mean (``raw=False``) with per-axis sd,
    or every sample (``raw=True``).  ``disturbed`` poses get a magnet/steel field (10-40 %
    of the earth field, random direction); a fraction ``moving`` of poses were hand-held
    (0.05-0.3 g of extra specific force, changing during the pose).

    Returns a dict of arrays: Ya, Ym (rows, 3), sd_a, sd_m, n, pose (1-based), C (the
    pose orientation of each row), disturbed, moving (bool per row), t_ms."""
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    C = np.asarray(C, float).reshape(-1, 3, 3)
    K = len(C)
    sensor = truth.get("sensor") or {}
    ar = accel_range_g or sensor.get("accel_range_g", 16)
    mr = mag_range_gauss or sensor.get("mag_range_gauss", 16)
    sig_a = NOISE_G.get(ar, 2.5e-3) if noise_g is None else noise_g
    sig_m = NOISE_GAUSS.get(mr, 4e-3) if noise_gauss is None else noise_gauss
    lsb_a = LSB_G.get(ar, 0.732e-3)
    lsb_m = LSB_GAUSS.get(mr, 0.58e-3)
    field = float(truth.get("field") or 1.0)
    dist = np.zeros((K, 3))
    is_dist = np.zeros(K, bool)
    if disturbed:
        idx = rng.choice(K, size=min(int(disturbed), K), replace=False)
        v = rng.standard_normal((len(idx), 3))
        v *= (rng.uniform(0.1, 0.4, len(idx)) / np.linalg.norm(v, axis=1))[:, None]
        dist[idx] = v
        is_dist[idx] = True
    is_mov = np.zeros(K, bool)
    if moving:
        nm = int(round(moving * K))
        if nm:
            is_mov[rng.choice(K, size=nm, replace=False)] = True
    n = max(1, int(per_pose))
    Ya0, Ym0 = sensor_reading(truth, C, disturbance=dist)
    # Samples: (K, n, 3)
    Ya = np.repeat(Ya0[:, None, :], n, 1)
    Ym = np.repeat(Ym0[:, None, :], n, 1)
    if is_mov.any():
        Ta = np.asarray(truth["accel"]["T"], float)
        km = np.nonzero(is_mov)[0]
        base = rng.standard_normal((len(km), 1, 3))
        base *= (rng.uniform(0.05, 0.3, len(km)) / np.linalg.norm(base[:, 0], axis=1))[:, None, None]
        wobble = 0.5 * np.linalg.norm(base, axis=2, keepdims=True) * rng.standard_normal((len(km), n, 3))
        Ya[km] += (base + wobble) @ Ta.T
    Ya = Ya + rng.normal(0.0, sig_a, Ya.shape)
    Ym = Ym + rng.normal(0.0, sig_m, Ym.shape)
    if quantize:
        Ya = np.round(Ya / lsb_a) * lsb_a
        Ym = np.round(Ym / lsb_m) * lsb_m
    Ya = np.clip(Ya, -ar, ar)
    Ym = np.clip(Ym, -mr, mr)
    t0 = np.arange(K) * (n / 50.0 + 3.0) * 1000.0
    if raw:
        t = (t0[:, None] + np.arange(n)[None, :] * 20.0).reshape(-1)
        rows = K * n
        return {"Ya": Ya.reshape(rows, 3), "Ym": Ym.reshape(rows, 3), "sd_a": None, "sd_m": None,
                "n": np.ones(rows, int), "pose": np.repeat(np.arange(1, K + 1), n),
                "C": np.repeat(C, n, 0), "disturbed": np.repeat(is_dist, n), "moving": np.repeat(is_mov, n),
                "t_ms": t, "noise": (sig_a, sig_m), "field": field}
    sd_a = Ya.std(axis=1, ddof=1) if n > 1 else None
    sd_m = Ym.std(axis=1, ddof=1) if n > 1 else None
    return {"Ya": Ya.mean(axis=1), "Ym": Ym.mean(axis=1), "sd_a": sd_a, "sd_m": sd_m,
            "n": np.full(K, n), "pose": np.arange(1, K + 1), "C": C, "disturbed": is_dist,
            "moving": is_mov, "t_ms": t0 + n * 10.0, "noise": (sig_a, sig_m), "field": field}


def convert_units(sim, accel_unit, mag_unit, accel_range_g=16, mag_range_gauss=16):
    """Scale the arrays of a ``simulate`` result from g / gauss to the given units."""
    out = dict(sim)
    sa = G0 if accel_unit == "m/s2" else (1.0 / LSB_G[accel_range_g] if accel_unit == "counts" else 1.0)
    sm = 100.0 if mag_unit == "uT" else (1.0 / LSB_GAUSS[mag_range_gauss] if mag_unit == "counts" else 1.0)
    for k, s in (("Ya", sa), ("sd_a", sa), ("Ym", sm), ("sd_m", sm)):
        if out.get(k) is not None:
            out[k] = out[k] * s
    return out, sa, sm


def scale_truth(truth, sa, sm, accel_unit, mag_unit):
    """The truth calibration expressed in other units (T, h, gravity, field scaled)."""
    t = dict(truth)
    t["accel"] = {"T": (np.asarray(truth["accel"]["T"]) * sa).tolist(),
                  "h": (np.asarray(truth["accel"]["h"]) * sa).tolist()}
    t["mag"] = {"T": (np.asarray(truth["mag"]["T"]) * sm).tolist(), "h": (np.asarray(truth["mag"]["h"]) * sm).tolist()}
    t["units"] = {"accel": accel_unit, "mag": mag_unit}
    if "gyro" in truth:     # the gyro keeps its unit (dps): only accel and mag are rescaled
        t["units"]["gyro"] = truth["units"]["gyro"]
    t["gravity"] = float(truth.get("gravity", 1.0)) * sa
    t["field"] = float(truth.get("field", 1.0)) * sm
    return t


def log_text(sim, meta):
    """The log file text for a ``simulate`` result (units already converted)."""
    have_sd = sim.get("sd_a") is not None
    cols = logfile.columns(target=False, sd=have_sd)
    out = [logfile.header_text(meta, cols)]
    Ya, Ym = sim["Ya"], sim["Ym"]
    for i in range(len(Ya)):
        vals = [int(round(sim["t_ms"][i])), int(sim["pose"][i]), int(sim["n"][i])]
        vals += [float(x) for x in Ya[i]] + [float(x) for x in Ym[i]]
        if have_sd:
            vals += [float(x) for x in sim["sd_a"][i]] + [float(x) for x in sim["sd_m"][i]]
        out.append(logfile.format_row(vals, digits=7))
    return "".join(out)


def evaluate(cal, truth, k=200, seed=7, max_tilt_deg=60.0):
    """Gauge-free errors of a fitted calibration against the truth (same units).

    Heading (body x axis) and dip errors over ``k`` random test orientations with tilt
    <= ``max_tilt_deg``, after removing the one constant rotation Q of the accelerometer
    frame (f_est = Q f_true, ``solver.gauge.gauge_rotation``); plus relative errors of
    T T^T and h of each sensor and of K = T_a R T_m^-1 (gauge-free combinations)."""
    from dipcal import model_np
    C = tilted_rotations(np.random.default_rng(seed), k, max_tilt_deg)
    Ya, Ym = sensor_reading(truth, C)
    F, B = model_np.apply(cal, Ya, Ym)
    Q = gauge.gauge_rotation(cal, truth)
    F = F @ Q            # rows: Q^T f
    B = B @ Q
    Ft, Bt = true_directions(C, truth["inclination_deg"])
    h = model_np.heading_deg(F, B)
    ht = model_np.heading_deg(Ft, Bt)
    dh = (h - ht + 180.0) % 360.0 - 180.0
    out = {"heading_rms_deg": float(np.sqrt(np.mean(dh ** 2))), "heading_max_deg": float(np.max(np.abs(dh))),
           "dip_error_deg": float(cal["inclination_deg"] - truth["inclination_deg"]),
           "frame_rotation_deg": gauge.angle_deg(Q)}
    for s in ("accel", "mag"):
        Te = np.asarray(cal[s]["T"])
        Tt = np.asarray(truth[s]["T"])
        out[s + "_TTt_rel"] = float(np.linalg.norm(Te @ Te.T - Tt @ Tt.T) / np.linalg.norm(Tt @ Tt.T))
        out[s + "_h_err"] = float(np.linalg.norm(np.asarray(cal[s]["h"]) - np.asarray(truth[s]["h"])))
    Ke = np.asarray(cal["accel"]["T"]) @ np.asarray(cal["R"]) @ np.linalg.inv(np.asarray(cal["mag"]["T"]))
    Kt = np.asarray(truth["accel"]["T"]) @ np.asarray(truth["R"]) @ np.linalg.inv(np.asarray(truth["mag"]["T"]))
    out["K_rel"] = float(np.linalg.norm(Ke - Kt) / np.linalg.norm(Kt))
    return out


def session(seed, plan="12", raw=False, units=("g", "gauss"), per_pose=None, hand_error_deg=20.0,
            disturbed=0, moving=0.0, n_random=None):
    """One simulated session as ``dipcal simulate`` makes it, in the log's units: returns
    (truth, sim) with the truth scaled to ``units`` and ``sim`` converted (``sim["groups"]``
    = pose - 1 per row).  ``plan`` as ``plan_orientations`` ('random:12': 12 random poses);
    ``n_random``: that many random rows of one sample each (``--n``), ``plan`` ignored."""
    rng = np.random.default_rng(seed)
    truth = make_truth(rng)
    if n_random is not None:
        C = random_rotations(rng, int(n_random))
        per_pose = per_pose or 1
    else:
        C = plan_orientations(plan, rng, hand_error_deg)
        per_pose = per_pose or 100
    sim = simulate(truth, C, rng, per_pose=per_pose, disturbed=disturbed, moving=moving, raw=raw)
    sim, sa, sm = convert_units(sim, units[0], units[1])
    sim["groups"] = np.asarray(sim["pose"], int) - 1
    return scale_truth(truth, sa, sm, units[0], units[1]), sim


def dip_spread(cal, Ya, Ym):
    """Spread of the per-sample dip (deg) of readings under a calibration: (sd, robust sd
    = 1.4826 MAD).  Held-out rows of a hand-held stream measure how well a fit generalises;
    the robust sd is the one not set by the moving samples themselves."""
    from dipcal import model_np
    F, B = model_np.apply(cal, Ya, Ym)
    dd = model_np.dip_deg(F, B)
    return float(np.std(dd)), float(1.4826 * np.median(np.abs(dd - np.median(dd))))


# ---------------------------------------------------------------------------------------
def _sym(v):
    return np.array([[v[0], v[1], v[2]], [v[1], v[3], v[4]], [v[2], v[4], v[5]]])


_IU = (np.array([0, 0, 0, 1, 1, 2]), np.array([0, 1, 2, 1, 2, 2]))


def heading_crb_deg(truth, Ya, Ym, n, sd_a, sd_m, k=200, seed=7, max_tilt_deg=60.0):
    """Cramér–Rao expectation of ``evaluate``'s heading RMS error (deg) for a calibration
    fitted from still poses whose readings (means) are ``Ya``, ``Ym`` (K,3, the log's), each
    the mean of ``n`` (K,) samples with per-axis RMS noise ``sd_a``, ``sd_m`` (truth units).

    The model's 22 parameters in dipcal's gauge (T_a and T_m P symmetric, h_a, h_m, the
    rotation R, the dip) and the unknown orientation of every pose (3 each, started from the
    truth's reading of the pose) give the Fisher information of the pose means; the
    parameter block of its inverse, carried through the heading of ``evaluate``'s test
    orientations by finite differences, gives the expected mean squared heading error."""
    from dipcal import model_np
    P = np.asarray(gauge.axis_map_from_T(np.asarray(truth["mag"]["T"], float)), float)
    Ta0 = np.asarray(truth["accel"]["T"], float)
    S0 = np.asarray(truth["mag"]["T"], float) @ P          # symmetric in the gauge
    R0 = np.asarray(truth["R"], float)
    th0 = np.concatenate([Ta0[_IU], truth["accel"]["h"], S0[_IU], truth["mag"]["h"], np.zeros(3),
                          [truth["inclination_deg"]]])
    # each pose's true orientation from its readings through the truth (triad: up, field)
    F, B = model_np.apply(truth, Ya, Ym)
    C0 = []
    for f, b in zip(F, B):
        u = f / np.linalg.norm(f)
        e = np.cross(b, u)
        e /= np.linalg.norm(e)
        C0.append(np.stack([e, np.cross(u, e), u], axis=1).T)   # body -> world
    C0 = np.array(C0)
    K = len(C0)

    def cal_of(th):
        return {"accel": {"T": _sym(th[0:6]), "h": th[6:9]}, "mag": {"T": _sym(th[9:15]) @ P.T, "h": th[15:18]},
                "R": R0 @ gauge.expm_so3(th[18:21]), "inclination_deg": th[21]}

    def means(x):
        c = cal_of(x[:22])
        C = np.array([C0[i] @ gauge.expm_so3(x[22 + 3 * i:25 + 3 * i]) for i in range(K)])
        a, m = sensor_reading(c, C)
        return np.concatenate([a.ravel(), m.ravel()])

    x0 = np.concatenate([th0, np.zeros(3 * K)])
    w = np.concatenate([np.repeat(np.sqrt(n) / sd_a, 3), np.repeat(np.sqrt(n) / sd_m, 3)])
    J = np.empty((6 * K, len(x0)))
    for j in range(len(x0)):
        h = 1e-6 * max(1.0, abs(x0[j]))
        d = np.zeros_like(x0)
        d[j] = h
        J[:, j] = (means(x0 + d) - means(x0 - d)) / (2 * h)
    Jw = J * w[:, None]
    crb = np.linalg.inv(Jw.T @ Jw)[:22, :22]
    # heading of evaluate()'s test orientations under a parameter change
    Ct = tilted_rotations(np.random.default_rng(seed), k, max_tilt_deg)
    Yat, Ymt = sensor_reading(truth, Ct)
    Ft, Bt = true_directions(Ct, truth["inclination_deg"])
    ht = model_np.heading_deg(Ft, Bt)

    def headings(th):
        c = cal_of(th)
        Q = gauge.gauge_rotation(c, truth)
        Fe, Be = model_np.apply(c, Yat, Ymt)
        return (model_np.heading_deg(Fe @ Q, Be @ Q) - ht + 180.0) % 360.0 - 180.0

    Jh = np.empty((k, 22))
    for j in range(22):
        h = 1e-6 * max(1.0, abs(th0[j]))
        d = np.zeros(22)
        d[j] = h
        Jh[:, j] = (headings(th0 + d) - headings(th0 - d)) / (2 * h)
    return float(np.sqrt(np.mean(np.einsum("ij,jk,ik->i", Jh, crb, Jh))))
