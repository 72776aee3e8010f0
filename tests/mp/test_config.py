"""dipcal_board.json: what the board records about its sensor (portable)."""

from _mptest import raises, tmpdir
from dipcal_device import config, selfcheck


def test_save_load_round_trip():
    d = tmpdir()
    p = d + "/dipcal_board.json"
    ok = config.save({"i2c_id": 1, "scl": 5, "sda": 4, "sensor_kw": {"accel_scale": 2}},
                     {"sensor": "LSM9DS1", "accel_range_g": 2, "mag_odr_hz": 80.0}, p)
    if not ok:
        raise AssertionError("save failed")
    doc = config.load(p)
    if doc["open"]["scl"] != 5 or doc["settings"]["accel_range_g"] != 2:
        raise AssertionError(repr(doc))
    raises(ValueError, config.save, {"pins": 3}, {}, p)
    if config.load(p)["open"]["i2c_id"] != 1:
        raise AssertionError("a refused save changed the file")


def test_load_missing_foreign_and_broken():
    d = tmpdir()
    if config.load(d + "/none.json") is not None:
        raise AssertionError("missing file must give None")
    p = d + "/b.json"
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-calibration", "version": 1}')
    e = raises(ValueError, config.load, p)
    if "not a dipcal board file" not in str(e):
        raise AssertionError(str(e))
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-board", "vers')
    e = raises(ValueError, config.load, p)
    if "not valid JSON" not in str(e):
        raise AssertionError(str(e))


def test_open_sensor_without_record_says_what_to_do():
    d = tmpdir()
    e = raises(ValueError, config.open_sensor, d + "/none.json")
    if "run the logger once" not in str(e):
        raise AssertionError(str(e))


def test_board_settings_prefer_the_board_file():
    # selfcheck.board_settings reads the files in the current folder (the board's flash root).
    import os
    d = tmpdir()
    here = os.getcwd()
    os.chdir(d)
    try:
        if selfcheck.board_settings() != {}:
            raise AssertionError("no files: settings unknown")
        with open("dipcal_log.csv", "w") as fh:
            fh.write("# dipcal-log 1\n# accel_range_g: 4\nax,ay,az,mx,my,mz\n")
        if selfcheck.board_settings().get("accel_range_g") != "4":
            raise AssertionError("log header not used")
        config.save({"i2c_id": 0}, {"accel_range_g": 8})
        if selfcheck.board_settings().get("accel_range_g") != 8:
            raise AssertionError("board file must win over the log header")
    finally:
        os.chdir(here)


def test_open_sensor_refuses_a_record_without_bus_description():
    d = tmpdir()
    p = d + "/dipcal_board.json"
    config.save({}, {"sensor": "LSM9DS1"}, p)
    e = raises(ValueError, config.open_sensor, p)
    if "I2C bus object" not in str(e):
        raise AssertionError(str(e))


def test_main_log_names_the_board_file_as_config_does():
    from dipcal_device import main_log
    assert main_log.BOARD_FILE == config.BOARD_FILE
