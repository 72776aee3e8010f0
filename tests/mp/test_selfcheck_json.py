"""The self-check's DIPCAL-CHECK record is JSON even for a dead sensor (issue 9, item 16)."""

import json

from dipcal_device import selfcheck
from dipcal_model import console
from _mptest import check


def test_non_finite_numbers_become_null():
    nan = float("nan")
    inf = float("inf")
    text = selfcheck._json({"accel_norm": nan, "mag_norm": inf, "dip_deg": -inf, "ok": 1.5})
    check("nan" not in text.lower() and "inf" not in text.lower(), text)
    back = json.loads(text)
    check(back == {"accel_norm": None, "mag_norm": None, "dip_deg": None, "ok": 1.5}, back)
    check(selfcheck.PREFIX == console.CHECK_PREFIX == "DIPCAL-CHECK ",
          "PREFIX %r, CHECK_PREFIX %r", selfcheck.PREFIX, console.CHECK_PREFIX)


class _NanSensor:
    """A sensor whose reads are not numbers (a driver that failed mid-read)."""
    has_gyro = False
    meta = {"sensor": "LSM9DS1", "accel_unit": "g", "mag_unit": "gauss"}

    def read(self, out):
        for i in range(len(out)):
            out[i] = float("nan")


def test_a_sensor_reading_nan_gives_a_note_not_numbers():
    from _calfixtures import example_cal
    from _mptest import tmpdir
    from dipcal_device import store
    p = tmpdir() + "/calibration.json"
    store.save(p, example_cal())
    res = selfcheck.run(p, _NanSensor(), n=2, dt_ms=0)
    check("note" in res and "accel_norm" not in res, res)
    check(json.loads(selfcheck._json(dict(res)))["file"] == p,
          "%s", selfcheck._json(dict(res)))
