"""On-board check of a calibration: load it, read the sensor, print what a user judges it by.

``dipcal push`` runs this on the board after writing the file; by hand::

    from dipcal_device import selfcheck
    selfcheck.run("calibration.json", sensor)     # sensor: a dipcal_device.sensors adapter

It prints one line ``DIPCAL-CHECK {json}`` with |f| and |m| (1.0 when calibrated), the
measured dip and its difference from the fitted one, heading, pitch and roll, averaged
over a few readings, and returns the same dict.
"""

import json
import time
from dipcal_model.buf import zeros

from dipcal_device.apply import Calibrator
from dipcal_model import logfile, settings
from dipcal_model.console import CHECK_PREFIX as PREFIX

LOG_FILE = "dipcal_log.csv"


def _bad_number(v):
    return isinstance(v, float) and (v != v or v in (float("inf"), float("-inf")))


def _json(d):
    """JSON text of the record; a non-finite number (a dead sensor) becomes null, never
    the bare ``nan`` that MicroPython's json.dumps prints and no JSON reader accepts."""
    for k in d:
        if _bad_number(d[k]):
            d[k] = None
    return json.dumps(d)


def _log_meta(path):
    """Metadata of a log's comment block, {} when there is no readable log."""
    try:
        with open(path) as fh:
            return logfile.parse_meta(fh, path)
    except (OSError, ValueError):
        return {}


def board_settings(log_file=LOG_FILE):
    """The sensor settings this board runs with: those the logger recorded in
    ``dipcal_board.json``, else the on-board log's header, else {} (unknown)."""
    from dipcal_device import config
    try:
        doc = config.load()
    except ValueError:
        doc = None
    if doc is not None:
        return doc["settings"]
    return _log_meta(log_file)


def print_settings():
    print(PREFIX + _json({"settings": board_settings()}))


def run(cal_path="calibration.json", sensor=None, n=16, dt_ms=20):
    """Load ``cal_path``, average ``n`` readings of ``sensor`` ``dt_ms`` apart, each after
    the wait (new samples at the sensor's data rate), print and return the check."""
    c = Calibrator.load(cal_path)
    result = {"file": cal_path, "inclination_deg": c.inclination_deg, "ulab": c.has_ulab()}
    if sensor is not None:
        errors, warnings = settings.settings_mismatch(c.cal, settings.sensor_from_meta(sensor.meta))
        result["settings_errors"] = errors
        result["settings_warnings"] = warnings
        buf = zeros(9)
        acc = zeros(6)
        sleep_ms = getattr(time, "sleep_ms", None)
        for _ in range(n):
            # wait first: a sensor just opened has no sample yet (a FIFO just enabled is empty)
            if sleep_ms is not None:
                sleep_ms(dt_ms)
            else:
                time.sleep(dt_ms / 1000.0)
            sensor.read(buf)
            for i in range(6):
                acc[i] += buf[i]
        for i in range(6):
            acc[i] /= n
        c.apply((acc[0], acc[1], acc[2]), (acc[3], acc[4], acc[5]))
        try:
            chk = c.check()
        except (ValueError, ZeroDivisionError) as e:
            # A dead or unplugged sensor reads zeros: say so instead of failing the push.
            chk = {"note": "the sensor's readings give no direction (%s): is it connected?" % e}
        if [k for k in chk if _bad_number(chk[k])]:
            chk = {"note": "the sensor's readings are not finite numbers: is it connected?"}
        for k in chk:
            result[k] = chk[k]
    print(PREFIX + _json(result))
    return result


def run_board(cal_path="calibration.json", n=16):
    """``run`` with the sensor this board is configured for (``dipcal_device.config``), or
    without a live reading when none is configured (the file is still loaded and checked)."""
    sensor = None
    why = None
    try:
        from dipcal_device import config
        sensor = config.open_sensor()
    except ImportError as e:
        why = "sensor not available (%s)" % e   # e.g. a driver named in dipcal_board.json is gone
    except (OSError, ValueError, TypeError) as e:
        why = "sensor not available (%s)" % e
    if sensor is None and why:
        print(PREFIX + json.dumps({"note": why}))
    return run(cal_path, sensor, n)
