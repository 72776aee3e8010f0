"""dipcal.export.pyc: the model's formulas translated to C, compiled by cc and run against
the model itself; what it cannot translate it refuses with the line."""

import math
import shutil
import subprocess

import numpy as np
import pytest

from conftest import run_dipcal
from dipcal.export import c_header, pyc
from dipcal_model import model

CC = ["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
NAMES = {"_RAD": "DIPCAL_RAD_TO_DEG"}


def _need_cc():
    if shutil.which("cc") is None:
        pytest.skip("no system C compiler `cc` on PATH")


def _vectors(n, seed):
    rng = np.random.default_rng(seed)
    F = rng.normal(size=(n, 3)) * rng.uniform(0.2, 3.0, size=(n, 1))
    B = rng.normal(size=(n, 3)) * rng.uniform(0.2, 3.0, size=(n, 1))
    # single precision in, as the C side reads them
    return F.astype(np.float32).astype(float), B.astype(np.float32).astype(float)


PROGRAM = r"""
#include <math.h>
#include <stdio.h>
#define DIPCAL_RAD_TO_DEG 57.29577951308232f
%s
int main(void)
{
    float f[3], b[3], p, r;
    while (scanf("%%f %%f %%f %%f %%f %%f", &f[0], &f[1], &f[2], &b[0], &b[1], &b[2]) == 6) {
        other_pitch_roll(f, &p, &r);
        printf("%%.9g %%.9g %%.9g %%.9g %%.9g\n", other_heading(f, b), other_dip(f, b), p, r, other_tilt(f));
    }
    return 0;
}
"""


def _cc_run(tmp_path, name, source, stdin=""):
    """Compile ``source`` with cc (C99, -Werror), run it on ``stdin``; its stdout."""
    src = tmp_path / (name + ".c")
    src.write_text(source)
    exe = tmp_path / name
    r = subprocess.run(CC + ["-o", str(exe), str(src), "-lm"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr + source
    r = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return r.stdout


def _run(tmp_path, functions, F, B):
    inp = "\n".join(" ".join("%.9g" % v for v in row) for row in np.hstack([F, B])) + "\n"
    out = _cc_run(tmp_path, "t", PROGRAM % functions, inp)
    return np.array([[float(v) for v in ln.split()] for ln in out.split("\n") if ln.strip()])


def _adiff(a, b):
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@pytest.mark.parametrize("axis, decl", [((0.0, 1.0, 0.0), -7.5), ((0.6, 0.0, 0.8), 12.25)])
def test_translated_functions_compile_and_agree_with_the_model(tmp_path, axis, decl):
    """Other bindings than the header's (another axis, a numeric declination) and tilt_deg,
    which the header does not carry: the translation is of the model, not of one case."""
    _need_cc()
    parts = [pyc.c_function(model.heading_deg, "other_heading", arrays=("f", "b"), names=NAMES,
                            bind={"axis": axis, "declination_deg": decl}),
             pyc.c_function(model.dip_deg, "other_dip", arrays=("f", "b"), names=NAMES),
             pyc.c_function(model.pitch_roll_deg, "other_pitch_roll", arrays=("f",), names=NAMES,
                            outs=("pitch_deg", "roll_deg")),
             pyc.c_function(model.tilt_deg, "other_tilt", arrays=("f",), names=NAMES)]
    assert [m for _, m in parts] == [True, False, False, False]
    F, B = _vectors(2000, seed=int(10 * decl) % 97)
    got = _run(tmp_path, pyc.MOD_HELPER + "\n".join(t for t, _ in parts), F, B)
    assert got.shape == (2000, 5)
    e, n = model.east_north(F.T, B.T, axis, np.sqrt)
    ok = np.hypot(e, n) > 0.05 * np.linalg.norm(F, axis=1) * np.linalg.norm(B, axis=1)
    assert ok.sum() > 1500
    want_h = [model.heading_deg(F[k], B[k], axis, decl) for k in range(2000) if ok[k]]
    assert _adiff(got[ok, 0], want_h).max() < 0.01
    assert np.all((got[:, 0] >= 0.0) & (got[:, 0] < 360.0))
    assert np.abs(got[:, 1] - [model.dip_deg(F[k], B[k]) for k in range(2000)]).max() < 0.01
    pr = np.array([model.pitch_roll_deg(F[k]) for k in range(2000)])
    assert _adiff(got[:, 2], pr[:, 0]).max() < 0.01 and _adiff(got[:, 3], pr[:, 1]).max() < 0.01
    assert np.abs(got[:, 4] - [model.tilt_deg(F[k]) for k in range(2000)]).max() < 0.01


def test_the_header_carries_the_translation_and_nan_where_the_model_raises(tmp_path):
    """dipcal export --to c writes exactly the translator's functions; the header's heading is
    NAN where the model's raises (axis vertical) and where |f| = 0."""
    _need_cc()
    text = c_header.formulas()
    for fn in (model.heading_deg, model.dip_deg, model.pitch_roll_deg):
        assert "(dipcal_model.model.%s, translated by dipcal.export.pyc)" % fn.__name__ in text
    assert text.count("atan2f(") == 4 and "dipcal_mod(h, 360.0f)" in text
    out = _cc_run(tmp_path, "nan", "#include <math.h>\n#include <stdio.h>\n#define DIPCAL_RAD_TO_DEG 57.29577951308232f\n"
                   "#define DIPCAL_DECLINATION_DEG 0.0f\n" + text +
                   "\nint main(void)\n{\n    const float up_x[3] = {1.0f, 0.0f, 0.0f}, b[3] = {0.3f, 0.2f, -0.5f};\n"
                   "    const float zero[3] = {0.0f, 0.0f, 0.0f}, flat[3] = {0.0f, 0.0f, 1.0f};\n"
                   "    printf(\"%d %d %.6f\\n\", isnan(dipcal_heading_deg(up_x, b)) != 0,\n"
                   "           isnan(dipcal_heading_deg(zero, b)) != 0, dipcal_heading_deg(flat, b));\n"
                   "    return 0;\n}\n").split()
    with pytest.raises(ValueError):
        model.heading_deg([1.0, 0.0, 0.0], [0.3, 0.2, -0.5])
    assert out[:2] == ["1", "1"]
    assert abs(float(out[2]) - model.heading_deg([0.0, 0.0, 1.0], [0.3, 0.2, -0.5])) < 1e-4


def test_python_remainder_in_c(tmp_path):
    """dipcal_mod is Python's %: the divisor's sign, where fmodf keeps the dividend's."""
    _need_cc()
    xs = [-720.5, -360.0, -1.0e-6, -0.0, 0.0, 1.0e-6, 359.75, 360.0, 725.125, -12.5]
    out = _cc_run(tmp_path, "mod", "#include <math.h>\n#include <stdio.h>\n" + pyc.MOD_HELPER +
                   "int main(void)\n{\n    float x;\n    while (scanf(\"%f\", &x) == 1)\n"
                   "        printf(\"%.9g %.9g\\n\", dipcal_mod(x, 360.0f), dipcal_mod(x, -7.0f));\n"
                   "    return 0;\n}\n", " ".join(repr(x) for x in xs)).split("\n")
    assert len([ln for ln in out if ln]) == len(xs)
    for x, ln in zip(xs, out):
        a, b = (float(v) for v in ln.split())
        # single precision: -1e-6 % 360 is 359.999999 in Python, 360.0f in C (heading_deg then wraps it)
        assert abs(a - x % 360.0) < 1e-3 and 0.0 <= a <= 360.0, (x, a)
        assert abs(b - x % -7.0) < 1e-3 and -7.0 < b <= 0.0, (x, b)


# --- what it refuses -----------------------------------------------------------------------
def _loop(f):
    s = 0.0
    for k in range(3):
        s += f[k]
    return s


def _unknown_call(f):
    return math.exp(f[0])


def _list(f):
    x = [f[0], f[1]]
    return x


def _unbound(f, scale):
    return f[0] * scale


def _late(f):
    if f[0] > 0.0:
        y = 1.0
    return y


@pytest.mark.parametrize("fn, what", [(_loop, "the statement For"), (_unknown_call, "the call math.exp"),
                                      (_list, "the expression [f[0], f[1]]"),
                                      (_unbound, "the parameter scale without a value"),
                                      (_late, "y first set inside an if")])
def test_what_cannot_be_translated_is_refused_with_its_line(fn, what):
    with pytest.raises(pyc.TranslateError) as e:
        pyc.c_function(fn, "x", arrays=("f",))
    msg = str(e.value)
    assert what in msg and "test_pyc.py:" in msg and fn.__name__ in msg, msg
    line = int(msg.split("test_pyc.py:")[1].split(":")[0])
    src = open(__file__).read().split("\n")
    assert fn.__code__.co_firstlineno <= line <= fn.__code__.co_firstlineno + 5, (line, src[line - 1])


def test_export_c_still_names_its_functions(tmp_path):
    """The header's public names and signatures are those of the hand-written header before."""
    cal = tmp_path / "cal.json"
    r = run_dipcal("simulate", "-o", tmp_path / "log.csv", "--truth", tmp_path / "truth.json", "--poses", "24",
                   "--seed", "3")
    assert r.returncode == 0, r.stderr
    r = run_dipcal("fit", tmp_path / "log.csv", "-o", cal, "--dip", "58")
    assert r.returncode == 0, r.stderr
    out = tmp_path / "h.h"
    r = run_dipcal("export", cal, "--to", "c", "-o", out)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    for sig in ("static inline float dipcal_heading_deg(const float f[3], const float b[3])",
                "static inline float dipcal_dip_deg(const float f[3], const float b[3])",
                "static inline void dipcal_pitch_roll_deg(const float f[3], float *pitch_deg, float *roll_deg)",
                "static inline void dipcal_apply(const float y_a[3], const float y_m[3], float f[3], float b[3])"):
        assert sig in text, sig
    assert c_header.formulas() in text
