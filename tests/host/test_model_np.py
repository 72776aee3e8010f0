"""The numpy wrapper gives the same numbers as the shared pure-Python model."""

import math

import numpy as np
import pytest

from dipcal import model_np
from dipcal_model import calfile, model
from _calfixtures import example_cal


def test_numpy_and_pure_model_agree():
    cal = calfile.validate(example_cal())
    rng = np.random.default_rng(7)
    Ya = rng.normal(size=(50, 3))
    Ym = rng.normal(scale=0.5, size=(50, 3))
    F, B = model_np.apply(cal, Ya, Ym)
    dips = model_np.dip_deg(F, B)
    heads = model_np.heading_deg(F, B)
    pitch, roll = model_np.pitch_roll_deg(F)
    m = model.Model(cal)
    for k in range(50):
        f, b = m.apply(list(Ya[k]), list(Ym[k]))
        # The pure model stores f and b in single precision.
        np.testing.assert_allclose(F[k], list(f), rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B[k], list(b), rtol=1e-6, atol=1e-6)
        assert abs(dips[k] - m.dip_deg()) < 1e-4
        dh = (heads[k] - m.heading_deg() + 180.0) % 360.0 - 180.0
        assert abs(dh) < 1e-3
        p, r = m.pitch_roll_deg()
        assert abs(pitch[k] - p) < 1e-4 and abs(roll[k] - r) < 1e-4


def test_numpy_wrapper_other_axis_and_declination():
    cal = calfile.validate(example_cal())
    Ya = np.array([[0.1, 0.2, 1.0]])
    Ym = np.array([[0.2, -0.1, -0.3]])
    F, B = model_np.apply(cal, Ya, Ym)
    m = model.Model(cal, axis=(0.0, 1.0, 0.0), declination_deg=-7.5)
    m.apply(list(Ya[0]), list(Ym[0]))
    h = model_np.heading_deg(F, B, axis=(0.0, 1.0, 0.0), declination_deg=-7.5)[0]
    assert abs((h - m.heading_deg() + 180) % 360 - 180) < 1e-3


def test_the_solver_uses_the_one_numpy_heading():
    # quality's predicted heading error is taken on model_np.heading_deg (no second copy)
    from dipcal import rotations
    from dipcal.solver import exact, quality
    rng = np.random.default_rng(3)
    C = rotations.tilted_rotations(rng, 20, 60.0)
    F = np.einsum("kji,j->ki", C, [0.0, 0.0, 1.0])
    B = np.einsum("kji,j->ki", C, [0.0, 0.6, -0.8])
    st = exact.State(np.eye(3), np.zeros(3), np.eye(3), np.eye(3), np.zeros(3), np.eye(3), 0.8, F, B)
    np.testing.assert_allclose(quality._headings(st, F, B), model_np.heading_deg(F, B), atol=1e-12)
    assert not hasattr(quality, "heading_deg")
    # the body x axis's heading of C: atan2(east, north) of C's first column
    np.testing.assert_allclose(model_np.heading_deg(F, B),
                               np.degrees(np.arctan2(C[:, 0, 0], C[:, 1, 0])) % 360.0, atol=1e-9)


# One definition of the formulas, run everywhere: the model's functions per sample under
# CPython, the MicroPython unix port and the ulab wasm build, and on columns with numpy
# (model_np) and ulab (the same functions, ulab's sqrt/arctan2; Calibrator.dips_deg).
RUNTIME_SCRIPT = r"""
import json
from dipcal_model import model
F = %(F)s
B = %(B)s
out = {"heading": [], "dip": [], "pitch": [], "roll": [], "tilt": []}
for f, b in zip(F, B):
    try:
        out["heading"].append(model.heading_deg(f, b, (0.0, 1.0, 0.0), -3.5))
    except ValueError:
        out["heading"].append(None)
    out["dip"].append(model.dip_deg(f, b))
    p, r = model.pitch_roll_deg(f)
    out["pitch"].append(p)
    out["roll"].append(r)
    out["tilt"].append(model.tilt_deg(f))
try:
    from ulab import numpy as np
except ImportError:
    np = None
if np is not None:
    Fc = np.array(F).transpose()
    Bc = np.array(B).transpose()
    e, n = model.east_north(Fc, Bc, (0.0, 1.0, 0.0), np.sqrt)
    out["ulab_east_north"] = [list(e), list(n)]
    out["ulab_dip"] = list(model.dip_deg(Fc, Bc, np.sqrt, np.arctan2))
    p, r = model.pitch_roll_deg(Fc, np.sqrt, np.arctan2)
    out["ulab_pitch_roll"] = [list(p), list(r)]
    out["ulab_tilt"] = list(model.tilt_deg(Fc, np.sqrt, np.arctan2))
print("RESULT " + json.dumps(out))
"""


def _in_runtime(runtime, script, tmp_path):
    import json
    import os
    import shutil
    import subprocess
    import sys
    from conftest import ROOT
    path = tmp_path / "formulas.py"
    path.write_text(script)
    if runtime == "cpython":
        cmd = [sys.executable, str(path)]
        env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "shared_model"))
    elif runtime == "unix-port":
        cmd = [os.path.join(os.path.dirname(sys.executable), "micropython"), str(path)]
        env = dict(os.environ, MICROPYPATH=os.path.join(ROOT, "shared_model"))
    else:
        node = shutil.which("node")
        if node is None:
            pytest.skip("node not found: the ulab build not run")
        cmd = [node, os.path.join(ROOT, "tools", "ulab_runner.mjs"), "--exec", str(path)]
        env = None
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    line = [ln for ln in r.stdout.split("\n") if ln.startswith("RESULT ")]
    assert line, r.stdout + r.stderr
    return json.loads(line[0][len("RESULT "):])


@pytest.mark.parametrize("runtime", ["cpython", "unix-port", "ulab-wasm"])
def test_the_formulas_give_the_same_numbers_in_every_runtime(runtime, tmp_path):
    rng = np.random.default_rng(17)
    F = rng.normal(size=(300, 3))
    B = rng.normal(size=(300, 3))
    F[0] = [0.0, 1.0, 0.0]          # the axis (0, 1, 0) vertical: no heading
    got = _in_runtime(runtime, RUNTIME_SCRIPT % {"F": repr(F.tolist()), "B": repr(B.tolist())}, tmp_path)
    h = model_np.heading_deg(F, B, axis=(0.0, 1.0, 0.0), declination_deg=-3.5)
    assert got["heading"][0] is None
    ok = [k for k in range(1, 300) if got["heading"][k] is not None]
    assert len(ok) == 299
    dh = (np.array([got["heading"][k] for k in ok]) - h[ok] + 180.0) % 360.0 - 180.0
    assert np.abs(dh).max() < 1e-9
    p, r = model_np.pitch_roll_deg(F)
    np.testing.assert_allclose(got["dip"], model_np.dip_deg(F, B), atol=1e-9)
    np.testing.assert_allclose(got["pitch"], p, atol=1e-9)
    np.testing.assert_allclose(got["roll"], r, atol=1e-9)
    np.testing.assert_allclose(got["tilt"], model.tilt_deg(F.T, np.sqrt, np.arctan2), atol=1e-9)
    # the numpy batch is the per-sample model, sample by sample (CPython floats)
    np.testing.assert_allclose(model_np.dip_deg(F, B), [model.dip_deg(f, b) for f, b in zip(F, B)], atol=1e-12)
    if runtime != "ulab-wasm":
        assert "ulab_dip" not in got
        return
    e, n = model.east_north(F.T, B.T, (0.0, 1.0, 0.0), np.sqrt)
    np.testing.assert_allclose(got["ulab_east_north"], [e, n], atol=1e-12)
    np.testing.assert_allclose(got["ulab_dip"], got["dip"], atol=1e-9)
    np.testing.assert_allclose(got["ulab_pitch_roll"], [p, r], atol=1e-9)
    np.testing.assert_allclose(got["ulab_tilt"], got["tilt"], atol=1e-9)


def test_the_solvers_d_and_the_dip_are_the_models():
    """The solver's parameter d = f.b/|f||b| = -sin(dip) and back (core, quality): the
    model's dip of a field at that dip, arrays and numbers, clipped outside [-1, 1]."""
    dips = np.linspace(-89.5, 89.5, 37)
    d = model_np.d_of_dip_deg(dips)
    np.testing.assert_allclose(d, -np.sin(np.radians(dips)), atol=1e-15)
    np.testing.assert_allclose(model_np.dip_deg_of_d(d), dips, atol=1e-9)
    for dip in (-60.0, 0.0, 35.5):
        b = [math.cos(math.radians(dip)) * 0.4, 0.0, -math.sin(math.radians(dip)) * 0.4]   # |b| = 0.4
        assert abs(float(model_np.dip_deg_of_d(float(model_np.d_of_dip_deg(dip)))) - model.dip_deg([0.0, 0.0, 2.0], b)) < 1e-9
    assert model_np.dip_deg_of_d(1.5) == -90.0 and model_np.dip_deg_of_d(-1.5) == 90.0
