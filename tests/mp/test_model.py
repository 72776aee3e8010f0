"""The shared measurement model: exact recovery, heading/tilt/dip conventions (portable)."""

import math

from _mptest import check, assert_close, raises
from _calfixtures import example_cal, identity3, rot_zyx
from dipcal_model import calfile, model
from dipcal_model.linalg3 import mat_vec, transpose3, inv3, matmul3

DIP = 54.6


def _world_field(dip_deg):
    # World frame: x east, y north, z up. The field points north and down for dip > 0.
    d = math.radians(dip_deg)
    return [0.0, math.cos(d), -math.sin(d)]


def _raw(cal, C, dip_deg=DIP):
    """Noise-free raw readings for a board whose body->world rotation is C."""
    Ct = transpose3(C)
    f = mat_vec(Ct, [0.0, 0.0, 1.0])
    b = mat_vec(Ct, _world_field(dip_deg))
    m = mat_vec(transpose3(cal["R"]), b)
    ya = [x + h for x, h in zip(mat_vec(cal["accel"]["T"], f), cal["accel"]["h"])]
    ym = [x + h for x, h in zip(mat_vec(cal["mag"]["T"], m), cal["mag"]["h"])]
    return ya, ym, f, b


def _ident_cal():
    return calfile.validate({"format": "dipcal-calibration", "version": 1,
                             "units": {"accel": "g", "mag": "gauss"},
                             "accel": {"T": identity3(), "h": [0.0, 0.0, 0.0]},
                             "mag": {"T": identity3(), "h": [0.0, 0.0, 0.0]},
                             "R": identity3(), "inclination_deg": DIP})


POSES = [(0, 0, 0), (37, 10, -5), (90, 0, 0), (200, -30, 20), (300, 60, 170), (10, -80, 45),
         (135, 15, 95), (250, 5, -120)]


def test_apply_inverts_the_model_exactly():
    cal = calfile.validate(example_cal())
    m = model.Model(cal)
    for yaw, pitch, roll in POSES:
        C = rot_zyx(yaw, pitch, roll)
        ya, ym, f, b = _raw(cal, C)
        ff, bb = m.apply(ya, ym)
        assert_close(list(ff), f, 2e-6, "f at %r" % ((yaw, pitch, roll),))
        assert_close(list(bb), b, 2e-6, "b at %r" % ((yaw, pitch, roll),))
        fa, fm = m.magnitudes()
        assert_close([fa, fm], [1.0, 1.0], 2e-6)
        assert_close(m.dip_deg(), DIP, 1e-3)


def test_heading_pitch_roll_match_the_pose():
    cal = calfile.validate(example_cal())
    m = model.Model(cal)
    for yaw, pitch, roll in POSES:
        if abs(pitch) > 70:
            continue  # heading of x is ill-conditioned near vertical
        C = rot_zyx(yaw, pitch, roll)
        ya, ym, _, _ = _raw(cal, C)
        m.apply(ya, ym)
        # Body x in world: first column of C; heading clockwise from north.
        want = math.degrees(math.atan2(C[0][0], C[1][0])) % 360.0
        got = m.heading_deg()
        err = (got - want + 180.0) % 360.0 - 180.0
        check(abs(err) <= 1e-3, "heading %.5f, want %.5f at %r", got, want, (yaw, pitch, roll))
        p, r = m.pitch_roll_deg()
        # Rz(yaw)Ry(pitch)Rx(roll) with z up: a positive Ry tips x down.
        assert_close(p, -pitch, 1e-3, "pitch")
        assert_close(r, roll, 1e-3, "roll")


def test_conventions_on_a_flat_board():
    m = model.Model(_ident_cal())
    field = _world_field(DIP)
    # Flat, x to north: specific force +z, field (0 east, cos north, -sin up) -> body (x=N, y=W, z=U).
    m.apply([0.0, 0.0, 1.0], [field[1], 0.0, field[2]])
    assert_close(m.heading_deg(), 0.0, 1e-4)
    assert_close(m.tilt_deg(), 0.0, 1e-4)
    assert_close(m.dip_deg(), DIP, 1e-4)
    # x to east: field comes from the -y side... body y points north.
    m.apply([0.0, 0.0, 1.0], [0.0, field[1], field[2]])
    assert_close(m.heading_deg(), 90.0, 1e-4)
    # x to west
    m.apply([0.0, 0.0, 1.0], [0.0, -field[1], field[2]])
    assert_close(m.heading_deg(), 270.0, 1e-4)
    # Nose up 30 deg: pitch +30; tilt 30
    s, c = math.sin(math.radians(30)), math.cos(math.radians(30))
    m.apply([s, 0.0, c], [1.0, 0.0, 0.0])
    p, r = m.pitch_roll_deg()
    assert_close([p, r], [30.0, 0.0], 1e-4)
    assert_close(m.tilt_deg(), 30.0, 1e-4)
    # Right side down 20 deg: the left (y) side rises, roll +20
    s, c = math.sin(math.radians(20)), math.cos(math.radians(20))
    m.apply([0.0, s, c], [1.0, 0.0, 0.0])
    assert_close(m.pitch_roll_deg()[1], 20.0, 1e-4)


def test_dip_sign_follows_wmm():
    f = [0.0, 0.0, 1.0]
    assert_close(model.dip_deg(f, _world_field(-30.0)), -30.0, 1e-6)  # southern hemisphere
    assert_close(model.dip_deg(f, _world_field(89.0)), 89.0, 1e-6)
    assert_close(model.dip_deg([0.0, 0.0, 2.0], [0.0, 3.0, -3.0]), 45.0, 1e-6)  # scale-free


def test_declination_and_other_axis():
    m = model.Model(_ident_cal(), axis=(0.0, 1.0, 0.0), declination_deg=5.0)
    field = _world_field(DIP)
    m.apply([0.0, 0.0, 1.0], [field[1], 0.0, field[2]])
    # x north -> y points west (270 magnetic) -> 275 true
    assert_close(m.heading_deg(), 275.0, 1e-4)


def test_heading_undefined_raises():
    raises(ValueError, model.heading_deg, [0.0, 0.0, 1.0], [0.0, 0.0, -1.0])
    raises(ValueError, model.heading_deg, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (1.0, 0.0, 0.0))


def test_coefficients_are_the_inverse_model():
    cal = calfile.validate(example_cal())
    c = model.coefficients(cal)
    check(len(c) == 24, len(c))
    A = [[c[0], c[1], c[2]], [c[4], c[5], c[6]], [c[8], c[9], c[10]]]
    assert_close(matmul3(A, cal["accel"]["T"]), identity3(), 1e-12)
    B = [[c[12], c[13], c[14]], [c[16], c[17], c[18]], [c[20], c[21], c[22]]]
    assert_close(B, matmul3(cal["R"], inv3(cal["mag"]["T"])), 1e-12)


def test_check_reports_errors_of_a_wrong_field():
    cal = calfile.validate(example_cal())
    m = model.Model(cal)
    ya, ym, _, _ = _raw(cal, rot_zyx(20, 5, 5), dip_deg=60.0)
    m.apply(ya, ym)
    chk = m.check()
    assert_close(chk["dip_error_deg"], 60.0 - DIP, 1e-3)
    for key in ("accel_norm", "mag_norm", "dip_deg", "heading_deg", "pitch_deg", "roll_deg"):
        check(key in chk, key)
