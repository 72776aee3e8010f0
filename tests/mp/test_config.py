"""dipcal_board.json: what the board records about its sensor (portable)."""

from _mptest import check, raises, tmpdir
from dipcal_device import config, selfcheck


def test_save_load_round_trip():
    d = tmpdir()
    p = d + "/dipcal_board.json"
    ok = config.save({"i2c_id": 1, "scl": 5, "sda": 4, "sensor_kw": {"accel_scale": 2}},
                     {"sensor": "LSM9DS1", "accel_range_g": 2, "mag_odr_hz": 80.0}, p)
    check(ok, "save failed")
    doc = config.load(p)
    check(doc["open"]["scl"] == 5 and doc["settings"]["accel_range_g"] == 2, "%r", doc)
    raises(ValueError, config.save, {"pins": 3}, {}, p)
    check(config.load(p)["open"]["i2c_id"] == 1, "a refused save changed the file")


def test_load_missing_foreign_and_broken():
    d = tmpdir()
    check(config.load(d + "/none.json") is None, "missing file must give None")
    p = d + "/b.json"
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-calibration", "version": 1}')
    e = raises(ValueError, config.load, p)
    check("not a dipcal board file" in str(e), "%s", e)
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-board", "vers')
    e = raises(ValueError, config.load, p)
    check("not valid JSON" in str(e), "%s", e)


def test_open_sensor_without_record_says_what_to_do():
    d = tmpdir()
    e = raises(ValueError, config.open_sensor, d + "/none.json")
    check("run the logger once" in str(e), "%s", e)


def test_board_settings_prefer_the_board_file():
    # selfcheck.board_settings reads the files in the current folder (the board's flash root).
    import os
    d = tmpdir()
    here = os.getcwd()
    os.chdir(d)
    try:
        check(selfcheck.board_settings() == {}, "no files: settings unknown")
        with open("dipcal_log.csv", "w") as fh:
            fh.write("# dipcal-log 1\n# accel_range_g: 4\nax,ay,az,mx,my,mz\n")
        check(selfcheck.board_settings().get("accel_range_g") == "4", "log header not used")
        config.save({"i2c_id": 0}, {"accel_range_g": 8})
        check(selfcheck.board_settings().get("accel_range_g") == 8,
              "board file must win over the log header")
    finally:
        os.chdir(here)


def test_open_sensor_refuses_a_record_without_bus_description():
    d = tmpdir()
    p = d + "/dipcal_board.json"
    config.save({}, {"sensor": "LSM9DS1"}, p)
    e = raises(ValueError, config.open_sensor, p)
    check("I2C bus object" in str(e), "%s", e)


def test_main_log_names_the_board_file_as_config_does():
    from dipcal_device import main_log
    check(main_log.BOARD_FILE == config.BOARD_FILE,
          "main_log %r, config %r", main_log.BOARD_FILE, config.BOARD_FILE)
