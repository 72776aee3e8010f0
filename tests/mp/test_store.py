"""Device calibration storage: validated load, atomic save that never loses the old file."""

from _mptest import raises, tmpdir
from _calfixtures import example_cal
from dipcal_device import store
from dipcal_device.fs import exists as _exists
from dipcal_model import calfile


def test_save_then_load():
    d = tmpdir()
    p = d + "/calibration.json"
    saved = store.save(p, example_cal())
    if store.load(p) != saved:
        raise AssertionError("load differs from save")
    if _exists(p + ".tmp"):
        raise AssertionError("temporary file left behind")


def test_failed_save_keeps_previous_file():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    with open(p) as fh:
        before = fh.read()
    bad = example_cal()
    bad["R"] = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    e = raises(ValueError, store.save, p, bad)
    if "R is not orthonormal" not in str(e):
        raise AssertionError(str(e))
    raises(ValueError, store.save, p, '{"format": "something-else"}')
    with open(p) as fh:
        if fh.read() != before:
            raise AssertionError("previous calibration was changed by a failed save")
    if _exists(p + ".tmp"):
        raise AssertionError("a refused save must not write anything")


def test_power_cut_leftover_tmp_is_harmless():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    # A cut during the write leaves a half-written .tmp; the real file is still whole.
    with open(p + ".tmp", "w") as fh:
        fh.write('{"format": "dipcal-calibration", "vers')
    if store.load(p)["format"] != calfile.FORMAT:
        raise AssertionError("old calibration unreadable")
    cal = example_cal()
    cal["inclination_deg"] = 60.0
    store.save(p, cal)
    if store.load(p)["inclination_deg"] != 60.0 or _exists(p + ".tmp"):
        raise AssertionError("new save after a cut failed")


def test_load_errors_name_the_file():
    d = tmpdir()
    e = raises(ValueError, store.load, d + "/missing.json")
    if "missing.json" not in str(e) or "dipcal push" not in str(e):
        raise AssertionError(str(e))
    p = d + "/half.json"
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-calibration", "vers')
    e = raises(ValueError, store.load, p)
    if "half.json" not in str(e) or "not valid JSON" not in str(e):
        raise AssertionError(str(e))


def test_commit_refuses_a_bad_tmp_and_keeps_the_file():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    with open(p) as fh:
        before = fh.read()
    with open(p + ".tmp", "w") as fh:
        fh.write('{"format": "dipcal-calibration", "version": 1}')
    e = raises(ValueError, store.commit, p + ".tmp", p)
    if "calibration.json.tmp" not in str(e):
        raise AssertionError(str(e))
    with open(p) as fh:
        if fh.read() != before:
            raise AssertionError("commit of a bad file changed the calibration")
    if _exists(p + ".tmp"):
        raise AssertionError("bad tmp left behind")


def test_commit_installs_a_good_tmp():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    cal = example_cal()
    cal["inclination_deg"] = -20.0
    with open(p + ".tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(cal)))
    got = store.commit(p + ".tmp", p)
    if got["inclination_deg"] != -20.0 or store.load(p)["inclination_deg"] != -20.0:
        raise AssertionError("commit did not install the new file")


def test_commit_refuses_folders_and_other_names():
    d = tmpdir()
    import os
    os.mkdir(d + "/lib")
    with open(d + "/x.tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(example_cal())))
    e = raises(ValueError, store.commit, d + "/x.tmp", d + "/lib")
    if "not a folder" not in str(e) or not _exists(d + "/lib") or _exists(d + "/x.tmp"):
        raise AssertionError(str(e))
    with open(d + "/y.tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(example_cal())))
    raises(ValueError, store.commit, d + "/y.tmp", d + "/main.py")
    if _exists(d + "/main.py"):
        raise AssertionError("a calibration must never become main.py")


def test_load_recovers_from_a_cut_in_a_non_atomic_replace():
    # FAT: commit renamed the old file to .bak, the cut came before .tmp took its place.
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    import os
    os.rename(p, p + ".bak")
    if store.load(p)["inclination_deg"] != 54.6 or not _exists(p):
        raise AssertionError("not recovered from .bak")


# --- issue 9: erased flash, oversized and deeply nested files ---------------------------

def _write(path, data):
    with open(path, "wb") as fh:
        fh.write(data)


def test_erased_flash_names_the_file_and_the_fix_everywhere():
    from dipcal_device.apply import Calibrator
    d = tmpdir()
    p = d + "/calibration.json"
    _write(p, b"\xff" * 1024)
    for fn, args in ((store.load, (p,)), (Calibrator.load, (p,))):
        e = raises(ValueError, fn, *args)
        if "calibration.json" not in str(e) or "UTF-8" not in str(e) or "dipcal push" not in str(e):
            raise AssertionError(str(e))
    good = d + "/good.json"
    store.save(good, example_cal())
    _write(good + ".tmp", b"\xff" * 1024)
    e = raises(ValueError, store.commit, good + ".tmp", good)
    if "good.json.tmp" not in str(e) or "UTF-8" not in str(e) or _exists(good + ".tmp"):
        raise AssertionError(str(e))
    if store.load(good)["inclination_deg"] != 54.6:
        raise AssertionError("the previous calibration was lost")


def test_too_large_files_are_refused_before_reading():
    d = tmpdir()
    p = d + "/calibration.json"
    text = calfile.dumps(calfile.validate(example_cal()))
    _write(p, (text + " " * (calfile.BOARD_MAX_BYTES + 1)).encode())
    e = raises(ValueError, store.load, p)
    if "more than a board calibration has" not in str(e) or "calibration.json" not in str(e):
        raise AssertionError(str(e))


def test_nesting_and_trailing_garbage_refused_and_the_loaded_one_keeps_working():
    from dipcal_device.apply import Calibrator
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    cal = Calibrator.load(p)
    f0, b0 = cal.apply((0.02, -0.01, 1.0), (0.2, -0.1, -0.4))
    ref = (list(f0), list(b0))
    text = calfile.dumps(calfile.validate(example_cal()))
    for bad in ('{"a": ' + "[" * 500 + "]" * 500 + "}", text + "\x00" * 100, text.replace("]", ",]", 1)):
        _write(p + ".tmp", bad.encode())
        e = raises(ValueError, store.commit, p + ".tmp", p)
        if "calibration.json.tmp" not in str(e):
            raise AssertionError(str(e))
    deep = example_cal()
    v = []
    for i in range(500):
        v = [v]
    deep["sensor"] = {"x": v}
    raises(ValueError, store.save, p, deep)
    f, b = cal.apply((0.02, -0.01, 1.0), (0.2, -0.1, -0.4))
    if [list(f), list(b)] != [ref[0], ref[1]] or store.load(p)["inclination_deg"] != 54.6:
        raise AssertionError("the loaded calibration changed")


def test_loading_leaves_no_reader_behind():
    import sys
    import dipcal_device
    from dipcal_device.apply import Calibrator
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    names = ("dipcal_device.logappend",)
    had = dipcal_device.loaded(names)
    from dipcal_device import logappend  # noqa: F401
    dipcal_device.unload(names, had)
    if "dipcal_device.logappend" in sys.modules or hasattr(dipcal_device, "logappend"):
        raise AssertionError("unload left the module")
    # store is imported by this test module: a load must not unload it
    Calibrator.load(p)
    if "dipcal_device.store" not in sys.modules:
        raise AssertionError("unload removed a module that was imported before")
