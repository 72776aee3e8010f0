"""Board-side fuzzing of calibration files (issue 9): mutated files fed to store.commit,
store.load and Calibrator.load allow only the documented ValueError, and a calibration
loaded before keeps working.  Fixed seeds and counts; tests/mp/_fuzzcal.py runs longer
by hand (``_fuzzcal.main(seed, count)``)."""

import json
import sys

from _mptest import check, SkipTest, assert_close
from _calfixtures import example_cal
import _fuzzcal

CPYTHON = sys.implementation.name == "cpython"
MPY_HEAP = "64K"
MPY_CASES = 1500


def test_the_corpus_file_is_the_fixture():
    got = json.loads(_fuzzcal.GOOD)
    want = example_cal()
    assert_close(got["R"], want["R"], 1e-15)
    del got["R"], want["R"]
    check(got == want, got)


def test_corpus_in_this_interpreter():
    fails = _fuzzcal.main(seed=11, count=400 if CPYTHON else 150, folder="fuzz_here")
    check(not fails, fails[:5])


def _mpy_tree(dest, root):
    import os
    import subprocess
    exe = os.path.join(os.path.dirname(sys.executable), "mpy-cross")
    for top, pkg in (("shared_model", "dipcal_model"), ("device", "dipcal_device")):
        os.makedirs(os.path.join(dest, pkg))
        for name in sorted(os.listdir(os.path.join(root, top, pkg))):
            if name.endswith(".py"):
                # -s: the name as on a board (the heap does not depend on the checkout's path)
                subprocess.run([exe, "-O3", "-s", pkg + "/" + name, "-o", os.path.join(dest, pkg, name[:-3] + ".mpy"),
                                os.path.join(root, top, pkg, name)], check=True)
    for name in ("_fuzzcal",):
        subprocess.run([exe, "-O3", "-s", name + ".py", "-o", os.path.join(dest, name + ".mpy"),
                        os.path.join(root, "tests", "mp", name + ".py")], check=True)


def _on_the_unix_port(heap, code):
    """Run ``code`` under the MicroPython unix port with ``heap``, from .mpy; its stdout."""
    if not CPYTHON:
        raise SkipTest("started from CPython: it runs the MicroPython unix port itself")
    import os
    import subprocess
    import tempfile
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    mp = os.path.join(os.path.dirname(sys.executable), "micropython")
    check(os.path.exists(mp),
          "micropython not found next to %s (pip install -e .[test])", sys.executable)
    with tempfile.TemporaryDirectory() as tmp:
        tree = os.path.join(tmp, "mpy")
        _mpy_tree(tree, root)
        work = os.path.join(tmp, "work")
        os.mkdir(work)
        env = dict(os.environ, MICROPYPATH=tree)
        r = subprocess.run([mp, "-X", "heapsize=" + heap, "-c", code],
                           cwd=work, env=env, capture_output=True, text=True, timeout=120)
    check(r.returncode == 0, (r.stdout + r.stderr)[-2000:])
    return r.stdout


def test_corpus_on_the_unix_port_at_a_64k_heap_as_mpy():
    out = _on_the_unix_port(MPY_HEAP, "import _fuzzcal\n_fuzzcal.main(1, %d)" % MPY_CASES)
    lines = [ln for ln in out.splitlines() if ln.startswith("fuzz: ")]
    check(lines and lines[-1].endswith(" 0 failures"), out[-2000:])
    check("%d cases" % MPY_CASES in lines[-1], lines[-1])


def test_save_of_a_full_calibration_on_a_small_heap():
    # The host's full file (solver records, ~4 KB): the board writes its board copy or
    # refuses with ValueError, never MemoryError.  80K: on the 64-bit port a 64K heap
    # holds the reader but not a 4 KB calibration dict built beside it by the test.
    for form in ("False", "True"):
        out = _on_the_unix_port("80K", "import _fuzzcal\n_fuzzcal.save_full(%s)" % form)
        check("save_full:" in out and out.strip().splitlines()[-1].endswith(" 0 failures"), out)


def test_host_and_board_give_the_same_verdict_on_every_mutated_file():
    # The one rule (issue 9, item 14): CPython here, MicroPython there, same bytes.
    want = _fuzzcal.verdicts(5, 2000)
    out = _on_the_unix_port("512K", "import _fuzzcal\nprint('V', _fuzzcal.verdicts(5, 2000))")
    got = [ln[2:] for ln in out.splitlines() if ln.startswith("V ")]
    check(got and len(got[0]) == 2000, out[-500:])
    diff = [i for i in range(2000) if got[0][i] != want[i]]
    if diff:  # the message indexes diff[0]: built only when there is one
        check(False, "cases %s differ (host %s, board %s)", diff[:10], want[diff[0]], got[0][diff[0]])
    check(50 < want.count("1") < 1950, want.count("1"))
