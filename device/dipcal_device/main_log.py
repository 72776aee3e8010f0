"""Entry point: log calibration poses on the board with one call.

MicroPython (no driver needed: dipcal_device.lsm9ds1reg reads the LSM9DS1)::

    from dipcal_device import main_log
    main_log.run(plan="12", scl=5, sda=4)          # or i2c=machine.I2C(...)

CircuitPython::

    from dipcal_device import main_log
    main_log.run(plan="12")                        # board.I2C() or SCL1/SDA1; streams if CIRCUITPY is read-only

A driver you have instead: ``sensor_kw={"driver": "lsm9ds1"}`` (or "adafruit_lsm9ds1").
With the gyro moves on (``moves``, the logger's default) dipcal's own LSM9DS1 reader is
opened with its FIFO (``fifo=True``, accel/gyro at 119 Hz), recorded in dipcal_board.json so
the self-check reopens it the same way; the other drivers poll.

Any other IMU: ``main_log.run(sensor=sensors.FunctionSensor(fn, ...))``.
Every other keyword goes to ``logger.Session`` (out, path, still_ms, led, append, raw, ...).
Returns the session summary (dict); the console protocol is dipcal_model.console.
"""

import sys

from dipcal_device import logger, shims
from dipcal_device.sensors import make_sensor  # noqa: F401  (part of this module's API)

BOARD_FILE = "dipcal_board.json"  # config.BOARD_FILE


def _save_config(open_kw, settings):
    """config.save with the module imported for the call only (the session's heap keeps none of it)."""
    import dipcal_device
    had = dipcal_device.loaded(("dipcal_device.config",))
    from dipcal_device import config
    try:
        return config.save(open_kw, settings)
    finally:
        dipcal_device.unload(("dipcal_device.config",), had)


def run(plan="12", sensor=None, i2c=None, scl=None, sda=None, i2c_id=0, sensor_kw=None,
        console=True, max_ms=None, **session_kw):
    if sensor is None:
        try:
            sensor = make_sensor(i2c, scl, sda, i2c_id, moves=session_kw.get("moves") is not False,
                                 **(sensor_kw or {}))
        except (OSError, ImportError, ValueError, TypeError) as e:
            print("ERROR %s" % e)
            return None
        # Remember how to reopen it (not possible for a bus object the caller made) and
        # what the chip reports: push checks the settings, the self-check reopens it.
        open_kw = {}
        if i2c is None:
            open_kw = {"i2c_id": i2c_id, "sensor_kw": dict(sensor_kw or {})}
            if hasattr(sensor, "gyro_n"):   # opened with its FIFO: reopen it so
                open_kw["sensor_kw"]["fifo"] = True
            if scl is not None:
                open_kw["scl"] = scl
                open_kw["sda"] = sda
        if not _save_config(open_kw, sensor.meta):
            print("INFO cannot write %s (flash read-only or full): push cannot check "
                  "the sensor settings" % BOARD_FILE)
    if "out" not in session_kw:
        session_kw["out"] = "auto" if sys.implementation.name == "circuitpython" else "file"
    if console is True:
        console = shims.StdinCommands()
    elif console is False:
        console = None
    sess = logger.Session(sensor, plan=plan, console=console, **session_kw)
    try:
        return sess.run(max_ms)
    except OSError:
        return sess.summary()  # the ERROR and DONE lines were printed; reason 'error'
