"""Device calibration storage: validated load, atomic save that never loses the old file."""

from _mptest import check, raises, tmpdir
from _calfixtures import example_cal
from dipcal_device import store
from dipcal_device.fs import exists as _exists
from dipcal_model import calfile


def test_save_then_load():
    d = tmpdir()
    p = d + "/calibration.json"
    saved = store.save(p, example_cal())
    check(store.load(p) == saved, "load differs from save")
    check(not _exists(p + ".tmp"), "temporary file left behind")


def test_failed_save_keeps_previous_file():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    with open(p) as fh:
        before = fh.read()
    bad = example_cal()
    bad["R"] = [[1.0, 0.5, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
    e = raises(ValueError, store.save, p, bad)
    check("R is not orthonormal" in str(e), "%s", e)
    raises(ValueError, store.save, p, '{"format": "something-else"}')
    with open(p) as fh:
        check(fh.read() == before, "previous calibration was changed by a failed save")
    check(not _exists(p + ".tmp"), "a refused save must not write anything")


def test_power_cut_leftover_tmp_is_harmless():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    # A cut during the write leaves a half-written .tmp; the real file is still whole.
    with open(p + ".tmp", "w") as fh:
        fh.write('{"format": "dipcal-calibration", "vers')
    check(store.load(p)["format"] == calfile.FORMAT, "old calibration unreadable")
    cal = example_cal()
    cal["inclination_deg"] = 60.0
    store.save(p, cal)
    check(store.load(p)["inclination_deg"] == 60.0 and not _exists(p + ".tmp"),
          "new save after a cut failed")


def test_load_errors_name_the_file():
    d = tmpdir()
    e = raises(ValueError, store.load, d + "/missing.json")
    check("missing.json" in str(e) and "dipcal push" in str(e), "%s", e)
    p = d + "/half.json"
    with open(p, "w") as fh:
        fh.write('{"format": "dipcal-calibration", "vers')
    e = raises(ValueError, store.load, p)
    check("half.json" in str(e) and "not valid JSON" in str(e), "%s", e)


def test_commit_refuses_a_bad_tmp_and_keeps_the_file():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    with open(p) as fh:
        before = fh.read()
    with open(p + ".tmp", "w") as fh:
        fh.write('{"format": "dipcal-calibration", "version": 1}')
    e = raises(ValueError, store.commit, p + ".tmp", p)
    check("calibration.json.tmp" in str(e), "%s", e)
    with open(p) as fh:
        check(fh.read() == before, "commit of a bad file changed the calibration")
    check(not _exists(p + ".tmp"), "bad tmp left behind")


def test_commit_installs_a_good_tmp():
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    cal = example_cal()
    cal["inclination_deg"] = -20.0
    with open(p + ".tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(cal)))
    got = store.commit(p + ".tmp", p)
    check(got["inclination_deg"] == -20.0 and store.load(p)["inclination_deg"] == -20.0,
          "commit did not install the new file")


def test_commit_refuses_folders_and_other_names():
    d = tmpdir()
    import os
    os.mkdir(d + "/lib")
    with open(d + "/x.tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(example_cal())))
    e = raises(ValueError, store.commit, d + "/x.tmp", d + "/lib")
    check("not a folder" in str(e) and _exists(d + "/lib") and not _exists(d + "/x.tmp"), "%s", e)
    with open(d + "/y.tmp", "w") as fh:
        fh.write(calfile.dumps(calfile.validate(example_cal())))
    raises(ValueError, store.commit, d + "/y.tmp", d + "/main.py")
    check(not _exists(d + "/main.py"), "a calibration must never become main.py")


def test_load_recovers_from_a_cut_in_a_non_atomic_replace():
    # FAT: commit renamed the old file to .bak, the cut came before .tmp took its place.
    d = tmpdir()
    p = d + "/calibration.json"
    store.save(p, example_cal())
    import os
    os.rename(p, p + ".bak")
    check(store.load(p)["inclination_deg"] == 54.6 and _exists(p), "not recovered from .bak")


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
        check("calibration.json" in str(e) and "UTF-8" in str(e) and "dipcal push" in str(e), "%s", e)
    good = d + "/good.json"
    store.save(good, example_cal())
    _write(good + ".tmp", b"\xff" * 1024)
    e = raises(ValueError, store.commit, good + ".tmp", good)
    check("good.json.tmp" in str(e) and "UTF-8" in str(e) and not _exists(good + ".tmp"), "%s", e)
    check(store.load(good)["inclination_deg"] == 54.6, "the previous calibration was lost")


def test_too_large_files_are_refused_before_reading():
    d = tmpdir()
    p = d + "/calibration.json"
    text = calfile.dumps(calfile.validate(example_cal()))
    _write(p, (text + " " * (calfile.BOARD_MAX_BYTES + 1)).encode())
    e = raises(ValueError, store.load, p)
    check("more than a board calibration has" in str(e) and "calibration.json" in str(e), "%s", e)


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
        check("calibration.json.tmp" in str(e), "%s", e)
    deep = example_cal()
    v = []
    for i in range(500):
        v = [v]
    deep["sensor"] = {"x": v}
    raises(ValueError, store.save, p, deep)
    f, b = cal.apply((0.02, -0.01, 1.0), (0.2, -0.1, -0.4))
    check([list(f), list(b)] == [ref[0], ref[1]] and store.load(p)["inclination_deg"] == 54.6,
          "the loaded calibration changed")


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
    check("dipcal_device.logappend" not in sys.modules and not hasattr(dipcal_device, "logappend"),
          "unload left the module")
    # store is imported by this test module: a load must not unload it
    Calibrator.load(p)
    check("dipcal_device.store" in sys.modules, "unload removed a module that was imported before")
