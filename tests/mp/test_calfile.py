"""Calibration file format: round trips and every rejection (portable: CPython + MicroPython)."""

import json

from _mptest import check, raises
from _calfixtures import GYRO_H, GYRO_T, copy_cal, example_cal, gyro_cal
from dipcal_model import calcheck, calfile


def _rejects(cal, *words):
    e = raises(ValueError, calfile.validate, cal, "cal.json")
    msg = str(e)
    check(msg.startswith("cal.json: "), "message does not name the file: %r", msg)
    check("\n" not in msg, "message is not one line: %r", msg)
    for w in words:
        check(w in msg, "%r not in %r", w, msg)
    return msg


def test_round_trip_is_exact_and_deterministic():
    cal = calfile.validate(example_cal())
    text = calfile.dumps(cal)
    back = calfile.loads(text, "x.json")
    check(back == cal, "round trip changed the calibration")
    check(calfile.dumps(back) == text, "dumps is not deterministic")
    check(text.startswith('{\n  "format": "dipcal-calibration",\n  "version": 1,'),
          "format and version must lead the file: %r", text[:60])
    # The text is plain JSON any reader accepts.
    check(json.loads(text)["accel"]["h"] == cal["accel"]["h"], "accel.h not preserved")


def test_unknown_keys_are_kept():
    cal = example_cal()
    cal["quality"] = {"verdict": "good", "heading_rms_deg": 0.12}
    back = calfile.loads(calfile.dumps(calfile.validate(cal)))
    check(back["quality"]["verdict"] == "good", "extra data lost")


def test_rejects_not_an_object_and_bad_json():
    _rejects([1, 2], "expected a JSON object")
    e = raises(ValueError, calfile.loads, "{not json", "c.json")
    check("not valid JSON" in str(e) and str(e).startswith("c.json"), "%s", e)


def test_rejects_foreign_format():
    cal = example_cal()
    cal["format"] = "motioncal"
    _rejects(cal, "not a dipcal calibration", "'motioncal'")
    del cal["format"]
    _rejects(cal, "not a dipcal calibration")


def test_rejects_versions():
    cal = example_cal()
    cal["version"] = 2
    _rejects(cal, "newer", "upgrade")
    cal["version"] = "1"
    _rejects(cal, "version must be an integer")
    cal["version"] = 0
    _rejects(cal, "unknown format version")


def test_rejects_units():
    cal = example_cal()
    cal["units"]["accel"] = "mg"
    _rejects(cal, "units.accel", "'mg'", "m/s2")
    cal = example_cal()
    cal["units"]["mag"] = "nT"
    _rejects(cal, "units.mag")
    cal = example_cal()
    del cal["units"]
    _rejects(cal, "missing 'units'")


def test_rejects_shapes():
    cal = example_cal()
    cal["accel"]["T"] = cal["accel"]["T"][:2]
    _rejects(cal, "accel.T must be a 3x3")
    cal = example_cal()
    cal["mag"]["T"][1] = [1.0, 2.0]
    _rejects(cal, "mag.T row 1 must have 3 numbers")
    cal = example_cal()
    cal["accel"]["h"] = [0.0, 0.0]
    _rejects(cal, "accel.h must be a list of 3")
    cal = example_cal()
    del cal["mag"]
    _rejects(cal, "missing object 'mag'")
    cal = example_cal()
    cal["R"] = "identity"
    _rejects(cal, "R must be a 3x3")


def test_rejects_non_numbers_and_non_finite():
    cal = example_cal()
    cal["accel"]["T"][0][1] = "0.1"
    _rejects(cal, "accel.T[0][1] must be a number")
    cal = example_cal()
    cal["mag"]["h"][2] = float("nan")
    _rejects(cal, "mag.h[2] is not finite")
    cal = example_cal()
    cal["accel"]["T"][2][2] = float("inf")
    _rejects(cal, "accel.T[2][2] is not finite")
    cal = example_cal()
    cal["accel"]["h"][0] = True
    _rejects(cal, "accel.h[0] must be a number")


def test_rejects_singular_models():
    cal = example_cal()
    cal["accel"]["T"] = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]
    _rejects(cal, "accel.T is singular")
    cal = example_cal()
    cal["mag"]["T"] = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    _rejects(cal, "mag.T is singular")


def test_negative_det_mag_is_allowed():
    cal = calfile.validate(example_cal())
    from dipcal_model.linalg3 import det3
    check(det3(cal["mag"]["T"]) < 0, "fixture should carry the LSM9DS1 reflection")


def test_rejects_bad_rotations():
    cal = example_cal()
    cal["R"] = [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    _rejects(cal, "R is not orthonormal")
    cal = example_cal()
    cal["R"] = [[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    _rejects(cal, "reflection belongs in mag.T")
    cal = example_cal()
    cal["R"] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    calfile.validate(cal)  # the identity is fine


def test_rejects_inclination():
    cal = example_cal()
    cal["inclination_deg"] = 95.0
    _rejects(cal, "outside [-90, 90]")
    cal = example_cal()
    del cal["inclination_deg"]
    _rejects(cal, "inclination_deg must be a number")


def test_rejects_bad_optional_fields():
    cal = example_cal()
    cal["gravity"] = -9.8
    _rejects(cal, "gravity must be positive")
    cal = example_cal()
    cal["sensor"] = "LSM9DS1"
    _rejects(cal, "sensor must be an object")


def test_validate_does_not_modify_input():
    cal = example_cal()
    before = calfile.dumps(copy_cal(cal))
    calfile.validate(cal)
    check(calfile.dumps(cal) == before, "validate changed its input")


def test_settings_mismatch():
    cal = calfile.validate(example_cal())
    errors, warnings = calfile.settings_mismatch(cal, {"name": "lsm9ds1", "accel_range_g": 2,
                                                       "mag_range_gauss": 4})
    check(not errors and not warnings, "same settings reported different: %r %r", errors, warnings)
    errors, warnings = calfile.settings_mismatch(cal, {"accel_range_g": 16, "mag_odr_hz": 80})
    check(len(errors) == 1 and "accel_range_g is 2 in the calibration but 16 on the board" in errors[0],
          "%r", errors)
    errors, _ = calfile.settings_mismatch(cal, {"accel_unit": "m/s2"})
    check(len(errors) == 1 and "accel_unit" in errors[0], "%r", errors)
    cal["sensor"]["mag_odr_hz"] = 20
    errors, warnings = calfile.settings_mismatch(cal, {"mag_odr_hz": 80})
    check(not errors and len(warnings) == 1,
          "a data-rate change is a warning only: %r %r", errors, warnings)


def test_dumps_refuses_non_finite():
    raises(ValueError, calfile.dumps, {"x": float("nan")})


def test_sensor_from_meta_and_compare_with_a_board():
    meta = {"sensor": "LSM9DS1", "accel_range_g": "2", "mag_range_gauss": "4", "mag_odr_hz": "80",
            "accel_odr_hz": "59.5", "accel_unit": "g", "mag_unit": "gauss", "plan": "12", "version": "1"}
    s = calfile.sensor_from_meta(meta)
    check(s["name"] == "LSM9DS1" and s["accel_range_g"] == 2 and s["accel_odr_hz"] == 59.5, "%r", s)
    check("plan" not in s and "version" not in s, "only sensor settings are copied: %r", s)
    cal = example_cal()
    cal["sensor"] = s
    cal = calfile.validate(cal)
    board = dict(meta)
    board["mag_range_gauss"] = "16"
    errors, _ = calfile.settings_mismatch(cal, calfile.sensor_from_meta(board))
    check(errors == ["mag_range_gauss is 4 in the calibration but 16 on the board"], "%r", errors)


def test_rejects_models_that_overflow():
    cal = example_cal()
    cal["accel"]["T"] = [[1e200, 0.0, 0.0], [0.0, 1e200, 0.0], [0.0, 0.0, 1e200]]
    _rejects(cal, "accel.T has entries so large")
    cal = example_cal()
    cal["mag"]["T"] = [[1e308, 0.0, 0.0], [0.0, 1e308, 0.0], [0.0, 0.0, 1e308]]
    _rejects(cal, "mag.T")


def test_rejects_non_finite_versions():
    for v in (float("nan"), float("inf"), 1e400):
        cal = example_cal()
        cal["version"] = v
        _rejects(cal, "version must be an integer")


def test_loads_a_bom_and_refuses_deep_nesting():
    text = calfile.dumps(calfile.validate(example_cal()))
    check(calfile.loads("\ufeff" + text, "bom.json")["version"] == 1, "BOM not accepted")
    e = raises(ValueError, calfile.loads, "[" * 3000 + "]" * 3000, "deep.json")
    check(str(e).startswith("deep.json: "), "%s", e)


# --- issue 9: one reading rule on host and board ---------------------------------------

def _text():
    return calfile.dumps(calfile.validate(example_cal()))


def test_rejects_duplicate_keys():
    text = _text().replace('"inclination_deg": 54.6', '"inclination_deg": 54.6, "inclination_deg": 10.0')
    e = raises(ValueError, calfile.loads, text, "dup.json")
    check(str(e).startswith("dup.json: ") and "appears twice" in str(e), "%s", e)


def test_rejects_a_reflected_accelerometer():
    cal = example_cal()
    cal["accel"]["T"][0] = [-x for x in cal["accel"]["T"][0]]
    _rejects(cal, "accel.T has det")


def test_one_json_rule_trailing_comma_nul_padding_and_depth():
    good = _text()
    for bad, word in ((good.replace('"gauss"', '"gauss",', 1), "trailing comma"),
                      (good + "\x00" * 64, "control byte 0x00"),
                      ('{"format": "dipcal-calibration", "x": ' + "[" * 995 + "]" * 995 + "}", "nested"),
                      ('{"a": ' + "[" * 2000 + "]" * 2000 + "}", "nested")):
        e = raises(ValueError, calfile.loads, bad, "c.json")
        check(str(e).startswith("c.json: ") and word in str(e) and "\n" not in str(e), "%s", e)


def test_rejects_non_utf8_and_erased_flash():
    for data in (b"\xff" * 512, _text().encode("utf-8").replace(b"gauss", b"g\xe9uss")):
        e = raises(ValueError, calcheck.loads, data, "cal.json")
        check(str(e).startswith("cal.json: ") and "UTF-8" in str(e) and "dipcal push" in str(e),
              "%s", e)


def test_integers_too_large_for_a_float():
    big = "1" + "0" * 400
    for old, new in (('"inclination_deg": 54.6', '"inclination_deg": ' + big),
                     ('"version": 1', '"version": ' + big),
                     ('"gravity": 1.0', '"gravity": ' + big),
                     ("[1.012,", "[" + big + ",")):
        text = _text()
        check(old in text, "fixture lacks " + old)
        e = raises(ValueError, calfile.loads, text.replace(old, new), "big.json")
        check(str(e).startswith("big.json: ") and "\n" not in str(e) and len(str(e)) <= 300, "%s", e)


def test_disturbance_is_optional_checked_and_kept_in_the_board_copy():
    cal = example_cal()
    cal["disturbance"] = {"accel_norm": 0.05, "mag_norm": 0.1, "dip_deg": 5.0}
    out = calfile.validate(cal)
    check(calfile.board_copy(out)["disturbance"] ==
          {"accel_norm": 0.05, "mag_norm": 0.1, "dip_deg": 5.0}, "%r", out.get("disturbance"))
    check(calfile.loads(calfile.dumps(out))["disturbance"]["dip_deg"] == 5.0,
          "disturbance lost in a round trip")
    full = {"accel_norm": 0.05, "mag_norm": 0.1, "dip_deg": 5.0}
    for bad, word in ((dict(full, accel_norm=-1.0), "must be positive"), (dict(full, dip_deg=0.0), "must be positive"),
                      (dict(full, mag_norm="x"), "must be a number"), ({"accel_norm": 0.05}, "disturbance.mag_norm"),
                      (dict(full, other=1.0), "not one of"), ([1.0], "must be an object")):
        cal = example_cal()
        cal["disturbance"] = bad
        _rejects(cal, word)


def test_dumps_refuses_deep_nesting_with_the_documented_error():
    cal = calfile.validate(example_cal())
    v = []
    for i in range(500):
        v = [v]
    cal["sensor"] = {"deep": v}
    raises(ValueError, calfile.dumps, cal)
    raises(ValueError, calfile.validate, cal)


# --- issue 15: the optional gyro entry -------------------------------------------------

def test_a_file_without_gyro_loads_as_before():
    out = calfile.validate(example_cal())
    check("gyro" not in out and "gyro" not in out["units"], "a gyro appeared: %r" % out.get("units"))
    check("gyro" not in calfile.board_copy(out), "board copy grew a gyro")


def test_gyro_round_trips_and_the_board_copy_keeps_it():
    cal = gyro_cal()
    cal["gyro"]["model"] = "y_g = T w + h"          # extra keys are kept on the host
    out = calfile.validate(cal)
    check(out["units"]["gyro"] == "dps", repr(out["units"]))
    check(out["gyro"]["T"] == GYRO_T and out["gyro"]["h"] == GYRO_H, repr(out["gyro"]))
    back = calfile.loads(calfile.dumps(out), "g.json")
    check(back == out, "round trip changed the gyro entry")
    b = calfile.board_copy(out)
    check(b["gyro"] == {"T": GYRO_T, "h": GYRO_H}, "board copy: %r" % b.get("gyro"))
    check(b["units"]["gyro"] == "dps", "board copy lost units.gyro")
    calfile.validate(b, "board")  # the board copy is itself a valid calibration
    cal = gyro_cal()
    del cal["units"]["gyro"]
    cal["gyro"]["unit"] = "dps"
    before = calfile.dumps(copy_cal(cal))
    calfile.validate(cal)
    check(calfile.dumps(cal) == before, "validate changed its input")
    check(calfile.validate(gyro_cal("rad/s"))["units"]["gyro"] == "rad/s", "rad/s refused")


def test_gyro_unit_inside_the_entry_as_outside_tools_write_it():
    cal = gyro_cal()
    del cal["units"]["gyro"]
    cal["gyro"]["unit"] = "dps"
    out = calfile.validate(cal)
    check(out["units"]["gyro"] == "dps", "gyro.unit not taken: %r" % out["units"])
    cal["units"]["gyro"] = "dps"
    calfile.validate(cal)  # both, agreeing
    cal["units"]["gyro"] = "rad/s"
    _rejects(cal, "gyro.unit 'dps' disagrees with units.gyro 'rad/s'")


_DEL = object()


def _set(cal, path, value):
    """cal[path[0]][path[1]]... = value (or delete it when value is _DEL)."""
    for k in path[:-1]:
        cal = cal[k]
    if value is _DEL:
        del cal[path[-1]]
    else:
        cal[path[-1]] = value


def test_rejects_malformed_gyro_entries():
    cases = (
        (("gyro",), [1, 2, 3], "missing object 'gyro'"),
        (("gyro", "T"), GYRO_T[:2], "gyro.T must be a 3x3"),
        (("gyro", "T", 1), [1.0, 0.0], "gyro.T row 1 must have 3 numbers"),
        (("gyro", "h"), _DEL, "gyro.h must be a list of 3"),
        (("gyro", "h", 2), float("nan"), "gyro.h[2] is not finite"),
        (("gyro", "T", 0, 0), "1.0", "gyro.T[0][0] must be a number"),
        (("gyro", "T"), [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 0.0, 1.0]], "gyro.T is singular"),
        (("units", "gyro"), _DEL, "gyro has no unit"),
        (("units", "gyro"), "deg/s", "units.gyro is 'deg/s'; must be one of dps, rad/s"),
    )
    for path, value, words in cases:
        cal = gyro_cal()
        _set(cal, path, value)
        _rejects(cal, words)
    cal = example_cal()
    cal["units"]["gyro"] = "counts"   # a unit is checked even without an entry
    _rejects(cal, "units.gyro is 'counts'")


def test_a_reflected_gyro_axis_is_allowed():
    # T_g maps into the accelerometer's axes, so it has no gauge freedom: a die whose gyro
    # axis reads reversed against its accelerometer is det < 0 and a valid calibration
    cal = gyro_cal()
    cal["gyro"]["T"][2] = [-x for x in cal["gyro"]["T"][2]]
    from dipcal_model.linalg3 import det3
    check(det3(calfile.validate(cal)["gyro"]["T"]) < 0, "fixture should be reflected")


def test_gyro_standard_errors_are_checked():
    se = {"gyro_T": [[1e-4] * 3] * 3, "gyro_h": [0.01, 0.01, 0.02]}
    cal = gyro_cal()
    cal["quality"] = {"verdict": "good", "std_errors": dict(se)}
    out = calfile.loads(calfile.dumps(calfile.validate(cal)))
    check(out["quality"]["std_errors"]["gyro_h"] == [0.01, 0.01, 0.02], "std errors lost")
    check("quality" not in calfile.board_copy(out) or "std_errors" not in calfile.board_copy(out)["quality"],
          "std errors are host-only")
    for key, bad, words in (("gyro_h", [0.01, -0.01, 0.0], "quality.std_errors.gyro_h has a negative"),
                            ("gyro_T", [0.1, 0.1, 0.1], "quality.std_errors.gyro_T row 0 must have 3"),
                            ("gyro_h", [0.1, 0.1], "quality.std_errors.gyro_h must be a list of 3")):
        cal = gyro_cal()
        cal["quality"] = {"std_errors": dict(se)}
        cal["quality"]["std_errors"][key] = bad
        _rejects(cal, words)
    cal = example_cal()
    cal["quality"] = {"std_errors": {"gyro_h": [0.01, 0.01, 0.01]}}
    _rejects(cal, "quality.std_errors.gyro_h without a gyro entry")
    cal["quality"] = {"std_errors": None}   # a fit without a covariance
    calfile.validate(cal)
