"""Disturbance flags (dipcal_device.disturb) on samples of the register-level simulator's error
model: clean and still -> 0; a steel part or a magnet nearby -> MAGNETIC; a shake -> MOTION."""

import math

from _mptest import check, assert_close, raises
from _calfixtures import copy_cal, example_cal
from dipcal_device import disturb
from dipcal_device.apply import Calibrator
from dipcal_model import calfile
import _simkit as sim
from dipcal_model.linalg3 import norm

LIMITS = {"accel_norm": 0.03, "mag_norm": 0.05, "dip_deg": 3.0}


def _cal(limits=LIMITS):
    c = example_cal()
    if limits is not None:
        c["disturbance"] = dict(limits)
    return calfile.validate(c)


def _poses(n, seed):
    """n orientations (R_bw) spread over the sphere, deterministic on every port."""
    rng = sim.Rng(seed)
    for _ in range(n):  # a generator: 200 matrices at once would not fit a small board's heap
        v = [rng.gauss(), rng.gauss(), rng.gauss()]
        s = norm(v)
        yield sim.rot_axis([x / s for x in v], 2.0 * math.pi * rng.uniform())


def _model(cal, seed=3):
    return sim.ErrorModel.from_calibration(cal, seed=seed)


def test_clean_still_samples_are_not_flagged():
    cal = _cal()
    c = Calibrator(cal)
    m = _model(cal)
    for R in _poses(200, 1):
        acc, _ = m.accel_gyro(R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        c.apply(acc, m.mag(R, None))
        if c.disturbed():
            s = c.disturbance()
            check(False, "clean sample flagged: %r", s.as_dict())


def test_motion_is_flagged_as_motion_only():
    cal = _cal()
    c = Calibrator(cal)
    m = _model(cal)
    rng = sim.Rng(11)
    n = 0
    for R in _poses(80, 2):
        f_true, _ = m.true_f_m(R)
        if n % 2 == 0:
            extra = [0.3 * x for x in f_true]                 # a bounce: 0.3 g along the vertical
        else:
            extra = [0.3 * rng.gauss(), 0.3 * rng.gauss(), 0.3 * rng.gauss()]   # a shake
        acc, _ = m.accel_gyro(R, (30.0, 0.0, 0.0), extra)
        c.apply(acc, m.mag(R, None))
        s = c.disturbance()
        true_err = norm([f_true[i] + extra[i] for i in range(3)]) - 1.0
        n += 1
        check(abs(true_err) <= 0.04 or s.flags == disturb.MOTION,
              "shake (|f| - 1 = %.3f) not flagged motion only: %r", true_err, s.as_dict())
        check(abs(s.mag_err) <= LIMITS["mag_norm"], "a shake changed |b|: %r", s.as_dict())
    check(n == 80, n)


def test_steel_and_magnets_are_flagged_magnetic():
    cal = _cal()
    c = Calibrator(cal)
    m = _model(cal)
    # a magnet: 0.1 gauss (a fifth of the field) from a fixed world direction
    for R in _poses(60, 4):
        acc, _ = m.accel_gyro(R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        c.apply(acc, m.mag(R, (0.06, -0.05, 0.06)))
        s = c.disturbance()
        check(s.flags == disturb.MAGNETIC, "magnet not flagged (only) magnetic: %r", s.as_dict())


def test_dip_term_catches_a_tilted_field_of_the_right_strength():
    # steel that bends the field by 8 deg without changing its strength: only the dip sees it
    cal = _cal()
    c = Calibrator(cal)
    m = _model(cal)
    inc = math.radians(cal["inclination_deg"] + 8.0)
    F = cal.get("field")
    bent = (0.0, F * math.cos(inc), -F * math.sin(inc))
    clean = (0.0, F * math.cos(math.radians(cal["inclination_deg"])), -F * math.sin(math.radians(cal["inclination_deg"])))
    dist = tuple((bent[i] - clean[i]) * m.field_gauss / F for i in range(3))
    for R in _poses(40, 5):
        acc, _ = m.accel_gyro(R, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        c.apply(acc, m.mag(R, dist))
        s = c.disturbance()
        check(abs(s.mag_err) <= LIMITS["mag_norm"], "field strength changed: %r", s.as_dict())
        check(s.flags & disturb.MAGNETIC and abs(s.dip_err_deg - 8.0) <= 1.5,
              "bent field not flagged by dip: %r", s.as_dict())


def test_numbers_are_the_models():
    cal = _cal()
    c = Calibrator(cal)
    c.apply((0.1, -0.2, 1.1), (0.3, -0.1, -0.4))
    s = c.disturbance()
    fa, fm = c.magnitudes()
    assert_close(s.accel_err, fa - 1.0, 1e-9)
    assert_close(s.mag_err, fm - 1.0, 1e-9)
    assert_close(s.dip_err_deg, c.dip_deg() - cal["inclination_deg"], 1e-9)
    check(disturb.describe(3) == "motion+magnetic" and disturb.describe(0) == "ok", "describe")


def test_thresholds_come_from_the_file_and_old_files_get_defaults():
    tight = {"accel_norm": 0.001, "mag_norm": 0.001, "dip_deg": 0.01}
    c = Calibrator(_cal(tight))
    c.apply((0.1, -0.2, 1.1), (0.3, -0.1, -0.4))
    check(c.disturbed() == disturb.MOTION | disturb.MAGNETIC, "tight thresholds from the file not used")
    old = Calibrator(_cal(None))                      # a file from before the key existed
    check(old.disturbance().limits == (0.03, 0.05, 3.0), old.disturbance().limits)


def test_calfile_keeps_and_checks_the_disturbance_object():
    cal = _cal()
    text = calfile.dumps(cal)
    back = calfile.loads(text, "x.json")
    assert_close([back["disturbance"][k] for k in ("accel_norm", "mag_norm", "dip_deg")], [0.03, 0.05, 3.0])
    check(calfile.board_copy(back).get("disturbance") == back["disturbance"],
          "board copy lost the thresholds")
    bad = copy_cal(example_cal())
    bad["disturbance"] = {"accel_norm": 0.03, "mag_norm": -1, "dip_deg": 3}
    e = raises(ValueError, calfile.validate, bad, "cal.json")
    check("cal.json" in str(e) and "disturbance.mag_norm" in str(e), "%s", e)
    bad["disturbance"] = [1, 2, 3]
    e = raises(ValueError, calfile.validate, bad, "cal.json")
    check("disturbance must be an object" in str(e), "%s", e)
    bad["disturbance"] = {"accel_norm": 0.03, "dip_deg": 3}
    e = raises(ValueError, calfile.validate, bad, "cal.json")
    check("disturbance.mag_norm" in str(e), "%s", e)

