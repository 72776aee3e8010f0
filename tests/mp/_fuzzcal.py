"""Board-side fuzzing of the calibration path (portable; run by test_board_fuzz.py).

Mutations of a valid calibration file (byte flips, cuts, erased-flash 0xFF, NUL padding,
stray brackets and commas, duplicated keys, huge numbers, deep nesting, oversized
files) are fed to ``store.commit``, ``store.load`` and ``Calibrator.load``.  The only
error allowed is ValueError; a calibration loaded before keeps giving the same result,
and the installed file keeps loading when a commit is refused.

    micropython -X heapsize=64K -c "import _fuzzcal; _fuzzcal.main(1, 300)"
"""

import gc
import json

# MicroPython: each case starts on a collected heap (a 64 KB board's).  CPython needs none, and
# a full collection in a pytest process (numpy, every test module) costs ~20 ms a case.
_COLLECT = hasattr(gc, "mem_free")

class Out:
    """The mutated file, built in one buffer allocated before the run (a 64 KB heap
    fragments: a new 1 KB bytes object per case would soon not fit), plus padding that
    is written in chunks."""

    def __init__(self, size=4096):
        self.buf = bytearray(size)
        self.mv = memoryview(self.buf)
        self.n = 0
        self.pad = b" "
        self.count = 0
        self.chunks = {}
        for p in (b" ", b"\x00", b"\xff"):
            self.chunks[p] = p * 256
        self.back = bytearray(2048)

    def same_file(self, path, good):
        """True if ``path`` holds exactly ``good`` (read into the buffer, no allocation)."""
        with open(path, "rb") as fh:
            k = fh.readinto(self.back)
        if k != len(good):
            return False
        b = self.back
        for i in range(k):
            if b[i] != good[i]:
                return False
        return True

    def add(self, b):
        m = len(b)
        self.mv[self.n:self.n + m] = b
        self.n += m

    def repeat(self, block, times):
        for _ in range(times):
            self.add(block)

    def write(self, path):
        with open(path, "wb") as fh:
            fh.write(self.mv[:self.n])
            chunk = self.chunks[self.pad]
            count = self.count
            while count > 0:
                fh.write(chunk if count >= 256 else memoryview(chunk)[:count])
                count -= 256


# The long-lived buffer first, then the code (a 64 KB heap fragments as modules load).
OUT = Out()

from dipcal_device import store  # noqa: E402
from dipcal_device.apply import Calibrator  # noqa: E402

# _calfixtures.example_cal() as a board has it (test_board_fuzz checks that they agree):
# a literal, because building it would take heap the corpus needs on a 64 KB port.
GOOD = (b'{"format": "dipcal-calibration", "version": 1, "units": {"accel": "g", "mag": "gauss"}, '
        b'"sensor": {"name": "LSM9DS1", "accel_range_g": 2, "mag_range_gauss": 4}, '
        b'"accel": {"T": [[1.012, 0.004, -0.003], [0.0, 0.991, 0.006], [0.0, 0.0, 1.004]], '
        b'"h": [0.021, -0.013, 0.034]}, "mag": {"T": [[-0.47, 0.012, -0.008], [-0.012, 0.452, 0.01], '
        b'[0.008, 0.01, 0.461]], "h": [0.13, -0.22, 0.05]}, "R": [[0.9990483607430192, '
        b'-0.035350753780142616, -0.02554793737001175], [0.0348875375166154, 0.9992226710945481, '
        b'-0.018355198084015867], [0.026176948307873153, 0.01744642593348103, 0.9995050723230146]], '
        b'"inclination_deg": 54.6, "gravity": 1.0, "field": 0.46}')

INSERTS = (b"\xff", b"\x00", b",", b"]", b"}", b"[", b"{", b'"', b"\\", b"1e999", b"-",
           b"9" * 400, b"NaN", b"Infinity", b"\xc3", b" ", b"true", b"null", b'"version": 2,')


class Rand:
    """Small LCG: the same corpus on every port for a seed."""

    def __init__(self, seed):
        self.s = (seed * 2654435761 + 1) & 0x3FFFFFFF

    def below(self, n):
        self.s = (self.s * 1103515245 + 12345) & 0x3FFFFFFF
        return (self.s >> 8) % n if n > 0 else 0


def mutate(good, r, out):
    """One mutated file from the good text ``good`` (bytes) into ``out``."""
    out.n = 0
    out.count = 0
    g = memoryview(good)
    kind = r.below(10)
    n = len(good)
    i = r.below(n)
    if kind == 0:  # flip a byte
        out.add(g[:i])
        out.buf[out.n] = r.below(256)
        out.n += 1
        out.add(g[i + 1:])
    elif kind == 1:  # cut
        out.add(g[:i])
    elif kind == 2:  # insert something
        out.add(g[:i])
        out.add(INSERTS[r.below(len(INSERTS))])
        out.add(g[i:])
    elif kind == 3:  # erased flash / padding after or instead of the text
        out.add(g if r.below(2) else g[:i])
        out.pad = (b"\xff", b"\x00", b" ")[r.below(3)]
        out.count = 1 + r.below(2000)
    elif kind == 4:  # delete a span
        out.add(g[:i])
        out.add(g[min(n, i + r.below(60)):])
    elif kind == 5:  # duplicate a span (duplicate keys, repeated rows)
        j = min(n, i + r.below(80))
        out.add(g[:j])
        out.add(g[i:j])
        out.add(g[j:])
    elif kind == 6:  # deep nesting in an extra key (990-2000 deep: test_calfile)
        d = 1 + r.below(600)
        out.add(g[:1])
        out.add(b'"x": ')
        out.repeat(b"[", d)
        out.repeat(b"]", d)
        out.add(b", ")
        out.add(g[1:])
    elif kind == 7:  # a number made huge or odd
        j = good.find(b".", i)
        if j < 0:
            j = i
        out.add(g[:j])
        k = r.below(4)
        if k == 0:
            out.repeat(b"0", r.below(500))
        else:
            out.add((b"e400", b"e-400", b"E+39")[k - 1])
        out.add(g[j:])
    elif kind == 8:  # too large for a board calibration
        out.add(g)
        out.pad = b" "
        out.count = 16384 + r.below(4000)
    else:  # noise
        for _ in range(r.below(200)):
            out.buf[out.n] = r.below(256)
            out.n += 1


def _try(fn, *args):
    try:
        return fn(*args), None
    except ValueError as e:
        return None, e


def main(seed=1, count=200, folder="fuzzcal", verbose=False):
    """Run the corpus; prints one line and returns the list of failures (strings)."""
    import os
    try:
        os.mkdir(folder)
    except OSError:
        pass
    path = folder + "/calibration.json"
    tmp = path + ".tmp"
    good = GOOD
    with open(path, "wb") as fh:
        fh.write(good)
    cal = Calibrator.load(path)
    ya = (0.02, -0.01, 1.0)
    ym = (0.2, -0.1, -0.4)
    f, b = cal.apply(ya, ym)
    ref = (f[0], f[1], f[2], b[0], b[1], b[2])
    out = OUT
    r = Rand(seed)
    fails = []
    accepted = 0
    refused = 0
    memory = 0
    for case in range(count):
        if _COLLECT:
            gc.collect()
        if verbose:
            print("case %d: %s bytes free, %d failures" % (case, gc.mem_free() if hasattr(gc, "mem_free") else "?", len(fails)))
        mutate(good, r, out)
        try:
            out.write(tmp)
            got, err = _try(store.commit, tmp, path)
            if err is None:
                accepted += 1  # a harmless mutation (whitespace, a digit): still a calibration
                if not isinstance(got, dict):
                    fails.append("case %d: commit returned %r" % (case, got))
                with open(path, "wb") as fh:  # put the good file back
                    fh.write(good)
            else:
                refused += 1
                if "free memory" in str(err):
                    memory += 1
                if len(str(err).splitlines()) != 1 or not str(err).startswith(tmp):
                    fails.append("case %d: commit message %r" % (case, str(err)[:200]))
                try:
                    os.stat(tmp)
                    fails.append("case %d: refused tmp left behind" % case)
                except OSError:
                    pass
            other = folder + "/other.json"
            out.write(other)
            for fn in (store.load, Calibrator.load):
                res, err = _try(fn, other)
                if err is not None and not str(err).startswith(other):
                    fails.append("case %d: %s message %r" % (case, fn.__name__, str(err)[:200]))
            res = None
            if not out.same_file(path, good):
                fails.append("case %d: the installed calibration changed" % case)
        except Exception as e:  # anything but ValueError escaping is a defect
            fails.append("case %d: %s: %s" % (case, type(e).__name__, str(e)[:200]))
            if verbose or isinstance(e, MemoryError):
                import sys
                if hasattr(sys, "print_exception"):
                    sys.print_exception(e)
        f, b = cal.apply(ya, ym)
        if (f[0], f[1], f[2], b[0], b[1], b[2]) != ref:
            fails.append("case %d: the loaded calibration changed" % case)
    print("fuzz: seed %d, %d cases, %d accepted, %d refused (%d for lack of memory), %d failures"
          % (seed, count, accepted, refused, memory, len(fails)))
    for line in fails[:20]:
        print("FUZZFAIL " + line)
    return fails


def _full_calibration():
    cal = json.loads(GOOD)
    cal["quality"] = {"verdict": "good", "heading_error_deg": 0.8,
                      "residuals": [0.001 * i for i in range(120)]}
    cal["solver"] = {"method": "exact", "cost": [1.0 / (i + 1) for i in range(120)]}
    return cal


def save_full(as_text=False, folder="fuzzsave"):
    """store.save of a host's full calibration (solver records, about 4 KB as text):
    it writes the board copy, or refuses with ValueError and leaves the file as it was.
    Run it in a fresh interpreter (it is about the heap)."""
    import os
    cal = _full_calibration()
    if as_text:
        cal = json.dumps(cal)
    try:
        os.mkdir(folder)
    except OSError:
        pass
    path = folder + "/calibration.json"
    with open(path, "wb") as fh:
        fh.write(GOOD)
    fails = []
    gc.collect()
    try:
        saved = store.save(path, cal)
        cal = None
        if "solver" in saved and "cost" in saved["solver"]:
            fails.append("save kept the solver records on the board")
        saved = None
        gc.collect()
        try:
            if store.load(path)["inclination_deg"] != 54.6:
                fails.append("the saved calibration reads back wrong")
        except ValueError as e:
            if "free memory" not in str(e):
                fails.append("the saved calibration does not load: %s" % e)
    except ValueError as e:
        if not str(e).startswith(path):
            fails.append("save message %r" % str(e)[:200])
        if not OUT.same_file(path, GOOD):
            fails.append("a refused save changed the file on flash")
    except Exception as e:
        fails.append("save: %s: %s" % (type(e).__name__, e))
    print("save_full: %s, %d failures" % ("text" if as_text else "dict", len(fails)))
    for line in fails:
        print("FUZZFAIL " + line)
    return fails


def verdicts(seed=5, count=2000):
    """'1' (accepted) or '0' (refused) per mutated file under calcheck.loads, the rule
    both ends apply: the host and the board must print the same string."""
    from dipcal_model import calcheck
    r = Rand(seed)
    out = OUT
    marks = bytearray(count)
    for case in range(count):
        mutate(GOOD, r, out)
        if out.count:  # padding: only the size-independent part matters here
            out.add(out.pad * min(out.count, 600))
        try:
            calcheck.loads(bytes(out.mv[:out.n]), "x")
            marks[case] = 0x31
        except ValueError:
            marks[case] = 0x30
    return marks.decode()
