"""The self-check's DIPCAL-CHECK record is JSON even for a dead sensor (issue 9, item 16)."""

import json

from dipcal_device import selfcheck
from dipcal_model import console


def test_non_finite_numbers_become_null():
    nan = float("nan")
    inf = float("inf")
    text = selfcheck._json({"accel_norm": nan, "mag_norm": inf, "dip_deg": -inf, "ok": 1.5})
    assert "nan" not in text.lower() and "inf" not in text.lower(), text
    back = json.loads(text)
    assert back == {"accel_norm": None, "mag_norm": None, "dip_deg": None, "ok": 1.5}, back
    assert selfcheck.PREFIX == console.CHECK_PREFIX == "DIPCAL-CHECK "
