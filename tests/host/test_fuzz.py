"""Property-based tests (hypothesis) of the host's inputs: the log reader, every command's
argument validation, and ``fit`` on random small logs (issue 9, fuzzing in the suite).

Properties: the reader raises only DipcalError (one line, naming the file) or returns
finite arrays; a command exits 0, 1, 2 (3: no board, for the board commands), never with a
traceback or an "internal error", prints exactly one line on stderr when it fails, and a
failed command changes no file that existed before it.

CI runs a fixed number of examples with a fixed seed; ``tools/fuzz.py --examples 20000``
runs the same properties longer (DIPCAL_FUZZ_EXAMPLES, DIPCAL_FUZZ_SEED).
"""

import contextlib
import io
import os
import shutil
import tempfile

import numpy as np
from hypothesis import HealthCheck, event, given, seed, settings, strategies as st

from dipcal import cli, files, poses, simulate as S
from dipcal.errors import DipcalError
from dipcal_model import logfile

EXAMPLES = int(os.environ.get("DIPCAL_FUZZ_EXAMPLES", "100"))
SEED = int(os.environ.get("DIPCAL_FUZZ_SEED", "20261215"))


def fuzz(scale=1.0):
    def deco(fn):
        fn = settings(max_examples=max(1, int(EXAMPLES * scale)), deadline=None, database=None,
                      suppress_health_check=list(HealthCheck), print_blob=True)(fn)
        return seed(SEED)(fn)
    return deco


def _valid_log():
    rng = np.random.default_rng(3)
    truth = S.make_truth(rng)
    sim = S.simulate(truth, S.plan_orientations("12", rng, 20.0), rng, per_pose=20)
    meta = {"accel_unit": "g", "mag_unit": "gauss", "sensor": "LSM9DS1", "accel_range_g": 16,
            "mag_range_gauss": 16, "accel_odr_hz": 238, "mag_odr_hz": 80}
    return S.log_text(sim, meta)


VALID = _valid_log()
VALID_BYTES = VALID.encode("utf-8")
_BASE = tempfile.mkdtemp(prefix="dipcal-fuzz-base-")
with open(os.path.join(_BASE, "log.csv"), "w") as _fh:
    _fh.write(VALID)
with contextlib.redirect_stdout(io.StringIO()):
    assert cli.main(["fit", os.path.join(_BASE, "log.csv"), "-o", os.path.join(_BASE, "cal.json"),
                     "--dip", "54.9"]) == 0


# ------------------------------------------------------------------------------ the reader

def _reader_property(data, name="fuzz.csv"):
    try:
        P = poses.load_bytes(data, name)
    except DipcalError as e:
        text = str(e)
        assert text and "\n" not in text.strip(), text
    else:
        assert len(P) > 0 and P.accel.shape == (len(P), 3) and P.mag.shape == (len(P), 3)
        assert np.isfinite(P.accel).all() and np.isfinite(P.mag).all()
        assert len(P.line) == len(P) and len(P.groups) == len(P)
        assert P.where(len(P) - 1)["file"] == name
    # the shared reader (the board's too) raises only ValueError
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        return
    try:
        logfile.parse(text.splitlines(True), name)
    except ValueError:
        pass


@fuzz()
@given(st.binary(max_size=3000))
def test_reader_on_random_bytes(data):
    _reader_property(data)


_mutation = st.one_of(
    st.tuples(st.just("flip"), st.integers(0, 10 ** 6), st.integers(0, 255)),
    st.tuples(st.just("insert"), st.integers(0, 10 ** 6), st.binary(min_size=1, max_size=20)),
    st.tuples(st.just("delete"), st.integers(0, 10 ** 6), st.integers(1, 200)),
    st.tuples(st.just("truncate"), st.integers(0, 10 ** 6), st.just(0)),
    st.tuples(st.just("dupline"), st.integers(0, 10 ** 6), st.integers(1, 50)),
)


def _mutate(data, ops):
    for op, pos, arg in ops:
        pos = pos % (len(data) + 1)
        if op == "flip" and data:
            pos = min(pos, len(data) - 1)
            data = data[:pos] + bytes([arg]) + data[pos + 1:]
        elif op == "insert":
            data = data[:pos] + arg + data[pos:]
        elif op == "delete":
            data = data[:pos] + data[pos + arg:]
        elif op == "truncate":
            data = data[:pos]
        elif op == "dupline":
            lines = data.split(b"\n")
            k = pos % len(lines)
            data = b"\n".join(lines[:k] + [lines[k]] * arg + lines[k:])
    return data


@fuzz()
@given(st.lists(_mutation, min_size=1, max_size=6))
def test_reader_on_mutated_valid_logs(ops):
    _reader_property(_mutate(VALID_BYTES, ops))


_token = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-10 ** 400, 10 ** 400).map(str),
    st.sampled_from(["", "abc", "0x10", "1e-300", "-1e308", "1e308", "0", "-0", "1_000", " 2 g", "NaN",
                     "\u00e9", "1,2", "#"]),
)


@fuzz()
@given(st.lists(st.tuples(st.integers(0, 10 ** 6), _token), min_size=1, max_size=12))
def test_reader_with_random_numbers_in_every_field(changes):
    lines = VALID.splitlines(True)
    for pos, token in changes:
        k = pos % len(lines)
        ln = lines[k].rstrip("\n")
        if ln.startswith("#") and ":" in ln:
            lines[k] = ln.split(":", 1)[0] + ": " + token + "\n"
        else:
            fields = ln.split(",")
            fields[pos % len(fields)] = token
            lines[k] = ",".join(fields) + "\n"
    _reader_property("".join(lines).encode("utf-8", "surrogatepass"))


def _calibration_property(data, folder):
    path = os.path.join(folder, "c.json")
    with open(path, "wb") as fh:
        fh.write(data)
    try:
        cal = files.read_calibration(path)
    except DipcalError as e:
        assert str(e) and "\n" not in str(e).strip(), str(e)
    else:
        assert cal["version"] == 1 and len(cal["R"]) == 3


_CAL_BYTES = open(os.path.join(_BASE, "cal.json"), "rb").read()


@fuzz()
@given(st.lists(_mutation, min_size=1, max_size=6))
def test_calibration_reader_on_mutated_files(ops):
    folder = tempfile.mkdtemp(prefix="dipcal-fuzz-")
    try:
        _calibration_property(_mutate(_CAL_BYTES, ops), folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@fuzz()
@given(st.lists(st.tuples(st.integers(0, 10 ** 6), _token), min_size=1, max_size=8))
def test_calibration_reader_with_random_numbers(changes):
    import re
    text = _CAL_BYTES.decode("utf-8")
    spans = [m.span() for m in re.finditer(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", text)]
    for pos, token in sorted(changes, reverse=True):
        a, b = spans[pos % len(spans)]
        text = text[:a] + token + text[b:]
        spans = [m.span() for m in re.finditer(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", text)] or [(0, 0)]
    folder = tempfile.mkdtemp(prefix="dipcal-fuzz-")
    try:
        _calibration_property(text.encode("utf-8", "surrogatepass"), folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


# ------------------------------------------------------------------------------ commands

def _snapshot(folder):
    out = {}
    for root, _, names in os.walk(folder):
        for n in names:
            p = os.path.join(root, n)
            with open(p, "rb") as fh:
                out[p] = fh.read()
    return out


def _run_property(argv, folder, board=False):
    """Run ``dipcal argv`` in-process; check the exit code, stderr and the files."""
    before = _snapshot(folder)
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            rc = cli.main(argv)
    finally:
        os.chdir(cwd)
    text = err.getvalue()
    event("exit %s" % rc)
    allowed = (0, 1, 2, 3) if board else (0, 1, 2)
    assert rc in allowed, (rc, argv, text)
    assert "Traceback" not in text and "internal error" not in text, (argv, text)
    if rc != 0:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        assert len(lines) == 1, (argv, text)
        after = _snapshot(folder)
        changed = [p for p in before if after.get(p) != before[p]]
        assert not changed, (argv, changed)
    return rc, out.getvalue(), text


def _folder():
    d = tempfile.mkdtemp(prefix="dipcal-fuzz-")
    shutil.copy(os.path.join(_BASE, "log.csv"), os.path.join(d, "log.csv"))
    shutil.copy(os.path.join(_BASE, "cal.json"), os.path.join(d, "cal.json"))
    os.mkdir(os.path.join(d, "dir"))
    with open(os.path.join(d, "notes.txt"), "w") as fh:
        fh.write("my notes\n")
    return d


_VALUES = ["log.csv", "cal.json", "new.csv", "new.json", "dir", "notes.txt", "./log.csv", "nan", "inf",
           "-inf", "-1", "0", "1", "2", "12", "24", "100", "1e308", "91", "abc", "", "2025-06-01",
           "lsm9ds1", "g,gauss", "counts", "random", "--", "-", "/nonexistent/tty"]


def _options(command):
    parser = cli.build_parser([command])
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    p = sub.choices[command]
    return sorted(s for a in p._actions for s in a.option_strings if s not in ("-h", "--help"))


# What a well-formed call starts with; the strategy keeps it, breaks it or drops it.
_BASE_ARGV = {
    "check-file": ["log.csv", "cal.json"],
    "simulate": ["-o", "new.csv", "--truth", "new.json"],
    "fit": ["log.csv", "-o", "new.json", "--dip", "54.9"],
    "report": ["cal.json", "log.csv", "-o", "rep"],
    "pull": ["-o", "new.csv"],
    "push": ["cal.json"],
    "record": ["-o", "new.csv"],
    "install": [],
}


def _argv(command):
    opts = _options(command)
    value = st.one_of(st.sampled_from(_VALUES), st.text(max_size=8),
                      st.floats(allow_nan=True, allow_infinity=True).map(repr),
                      st.integers(-10 ** 30, 10 ** 30).map(str))
    pair = st.tuples(st.sampled_from(opts), value).map(list)
    extra = st.lists(st.one_of(pair, pair, value.map(lambda v: [v])), max_size=4).map(lambda xs: sum(xs, []))
    base = st.sampled_from(["keep", "keep", "keep", "drop", "shuffle"])

    @st.composite
    def build(draw):
        b = list(_BASE_ARGV.get(command, []))
        how = draw(base)
        if how == "drop" and b:
            del b[draw(st.integers(0, len(b) - 1))]
        elif how == "shuffle":
            b = draw(st.permutations(b))
        return [command] + list(b) + draw(extra)
    return build()


def _fix_port(argv):
    """Board commands get only ports that do not exist (no board here): exit 3 is then right."""
    out = list(argv)
    for i in range(len(out) - 1):
        if out[i] == "--port":
            out[i + 1] = "/nonexistent/tty"
    if "--port" in out[-1:]:
        out.append("/nonexistent/tty")
    if "--port" not in out and "--circuitpy" not in out:
        out += ["--port", "/nonexistent/tty"]
    return out


def _args_test(command, board=False, scale=1.0):
    @fuzz(scale)
    @given(_argv(command))
    def test(argv):
        folder = _folder()
        try:
            _run_property(_fix_port(argv) if board else argv, folder, board)
        finally:
            shutil.rmtree(folder, ignore_errors=True)
    test.__name__ = "test_arguments_of_" + command.replace("-", "_")
    return test


test_arguments_of_check_file = _args_test("check-file")
test_arguments_of_simulate = _args_test("simulate")
test_arguments_of_fit = _args_test("fit")
test_arguments_of_report = _args_test("report", scale=0.5)
test_arguments_of_pull = _args_test("pull", board=True)
test_arguments_of_push = _args_test("push", board=True)
test_arguments_of_record = _args_test("record", board=True)
test_arguments_of_install = _args_test("install", board=True, scale=0.5)


@fuzz()
@given(st.lists(st.one_of(st.sampled_from(_options("demo")), st.sampled_from(_VALUES)), max_size=6))
def test_arguments_of_demo_parse_or_one_line(argv):
    """demo runs a whole simulated board: only its argument parsing is fuzzed here."""
    parser = cli.build_parser(["demo"])
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            parser.parse_args(["demo"] + argv)
        except SystemExit as e:
            assert e.code in (0, 2)
            if e.code == 2:
                assert len(err.getvalue().strip().splitlines()) == 1, err.getvalue()


# ------------------------------------------------------------------------------ fit on random logs

_unit_a = st.sampled_from(["g", "m/s2", "counts", None, "furlongs"])
_unit_m = st.sampled_from(["gauss", "uT", "counts", None])


@st.composite
def _small_log(draw):
    """Mostly well-formed logs of random orientations (so that fits run), with a share of
    wild values, zero reads, bad n/sd and odd metadata."""
    clean = draw(st.integers(0, 9)) < 6
    n = draw(st.integers(12, 40)) if clean else draw(st.integers(0, 40))
    ua, um = (draw(st.sampled_from(["g", "m/s2"])), draw(st.sampled_from(["gauss", "uT"]))) if clean \
        else (draw(_unit_a), draw(_unit_m))
    pose_col = True if clean else draw(st.booleans())
    sd = draw(st.booleans())
    scale_a = {"g": 1.0, "m/s2": 9.8, "counts": 2048.0}.get(ua, 1.0)
    scale_m = {"gauss": 0.5, "uT": 50.0, "counts": 800.0}.get(um, 0.5)
    rows = []
    wild = st.floats(-1e6, 1e6, allow_nan=False)
    physical = clean or draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2 ** 32 - 1)))
    per = draw(st.integers(1, 5))
    # the simulator's sensor model: one truth, random orientations (so a fit can succeed)
    Ya, Ym = S.sensor_reading(S.make_truth(rng), S.random_rotations(rng, max(n, 1)))
    Ya = Ya * {"m/s2": 9.80665}.get(ua, 1.0) + rng.normal(0, 1e-3 * scale_a, Ya.shape)
    Ym = Ym * {"uT": 100.0}.get(um, 1.0) + rng.normal(0, 2e-3 * scale_m, Ym.shape)
    for i in range(n):
        if physical:
            vals = list(Ya[i]) + list(Ym[i])
        else:
            vals = [draw(wild) for _ in range(6)]
        if draw(st.integers(0, 19)) == 0:
            vals[draw(st.integers(0, 5))] = draw(st.sampled_from([0.0, 1e-300, 1e300, -0.0]))
        count = 50 if clean else draw(st.sampled_from([1, 50, 0, -2, 1e308]))
        row = [i * 100, i // per + 1, count] if pose_col else []
        row += vals
        if sd:
            row += ([1e-3 * scale_a] * 3 + [2e-3 * scale_m] * 3 if clean
                    else [draw(st.floats(-1, 1e10, allow_nan=False)) for _ in range(6)])
        rows.append(",".join(repr(float(v)) if isinstance(v, float) or hasattr(v, "dtype") else str(v) for v in row))
    head = ["# dipcal-log 1"]
    if ua:
        head.append("# accel_unit: %s" % ua)
    if um:
        head.append("# mag_unit: %s" % um)
    if not clean and draw(st.booleans()):
        head.append("# accel_range_g: %s" % draw(st.sampled_from(["16", "2", "0", "abc", "1e400"])))
    cols = (["t_ms", "pose", "n"] if pose_col else []) + list(logfile.REQUIRED)
    if sd:
        cols += ["ax_sd", "ay_sd", "az_sd", "mx_sd", "my_sd", "mz_sd"]
    extra = draw(st.lists(st.sampled_from([["--dip", "54.9"], ["--sensor", "lsm9ds1"], ["--no-robust"],
                                           ["--method", "paper"], ["--force"], ["--format", "plain"],
                                           ["--dip", "-20"]]), max_size=3))
    return "\n".join(head + [",".join(cols)] + rows) + "\n", sum(extra, [])


@fuzz(scale=0.7)
@given(_small_log())
def test_fit_on_random_small_logs(case):
    text, extra = case
    folder = _folder()
    try:
        with open(os.path.join(folder, "rand.csv"), "w") as fh:
            fh.write(text)
        _run_property(["fit", "rand.csv", "-o", "cal.json"] + extra, folder)
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_base_files_are_what_the_properties_assume():
    """The fuzz fixtures are a valid log and a calibration fitted to it (else every property
    would only test refusals)."""
    assert len(poses.load([os.path.join(_BASE, "log.csv")])) == 12
    assert files.read_calibration(os.path.join(_BASE, "cal.json"))["version"] == 1


@fuzz(scale=0.5)
@given(st.one_of(st.binary(max_size=2000), st.lists(_mutation, min_size=1, max_size=4).map(
    lambda ops: _mutate(VALID_BYTES, ops))))
def test_pull_force_never_loses_the_local_log(board_bytes):
    """Whatever the board holds, ``pull --force`` either replaces the local log by exactly the
    board's bytes (a usable log) or keeps it and saves the bytes under a side name."""
    folder = _folder()
    try:
        drive = os.path.join(folder, "CIRCUITPY")
        os.mkdir(drive)
        with open(os.path.join(drive, "dipcal_log.csv"), "wb") as fh:
            fh.write(board_bytes)
        rc, _, err = _run_property(["pull", "--circuitpy", "CIRCUITPY", "-o", "log.csv", "--force"], folder)
        with open(os.path.join(folder, "log.csv"), "rb") as fh:
            local = fh.read()
        if rc == 0:
            assert local == board_bytes
        else:
            assert local == VALID_BYTES
            with open(os.path.join(folder, "log.csv.board-unusable"), "rb") as fh:
                assert fh.read() == board_bytes
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def test_tools_fuzz_runs_the_properties_and_reports():
    """tools/fuzz.py (the long run) still runs; nothing is timed here."""
    import subprocess
    import sys
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    r = subprocess.run([sys.executable, "tools/fuzz.py", "--examples", "5", "--seed", "3", "-k", "reader_on_random"],
                       cwd=root, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "fuzz: 5 examples per property, seed 3" in r.stdout
    assert "test_reader_on_random_bytes" in r.stdout and "nothing found" in r.stdout
