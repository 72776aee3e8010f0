"""The documents' examples are real: the file-format examples of docs/formats.md load with
the real readers, and the README's on-board snippet runs on the example calibration."""

import ast
import io
import math
import os
import re

import numpy as np

from dipcal_model import calfile, logfile

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FORMATS = "docs/formats.md"


def blocks(doc, lang):
    """Bodies of the fenced blocks of ROOT/doc opened with ```LANG (pairs of fences, in order)."""
    out, body, opened = [], None, None
    with open(os.path.join(ROOT, doc), encoding="utf-8") as fh:
        for line in fh:
            s = line.strip()
            if s.startswith("```"):
                if body is None:
                    body, opened = [], s[3:].strip()
                else:
                    if opened == lang:
                        out.append("".join(body))
                    body = None
            elif body is not None:
                body.append(line)
    assert body is None, "%s: a fenced block is not closed" % doc
    return out


def _calibration_examples():
    found = [b for b in blocks(FORMATS, "json") if '"dipcal-calibration"' in b]
    assert found, "%s has no calibration example" % FORMATS
    return found


def test_calibration_example_validates():
    for b in _calibration_examples():
        cal = calfile.loads(b, FORMATS)
        assert cal["units"] == {"accel": "g", "mag": "gauss"}
        assert cal["format"] == calfile.FORMAT and cal["version"] == calfile.VERSION
        # The LSM9DS1's reflection between the dies lives in mag.T, as the page says.
        assert np.linalg.det(np.array(cal["mag"]["T"])) < 0
        # Its board copy is what `dipcal push` would send, and it fits the board's limit.
        assert len(calfile.dumps(calfile.board_copy(cal)).encode()) <= calfile.BOARD_MAX_BYTES


def test_log_example_parses():
    found = [b for b in blocks(FORMATS, "") if b.startswith("# dipcal-log 1")]
    assert found, "%s has no log example" % FORMATS
    for b in found:
        log = logfile.parse(b.splitlines(True), FORMATS)
        assert not log.problems and len(log.rows) >= 1
        assert log.unit("accel") == "g" and log.unit("mag") == "gauss"


def test_board_file_example_loads(tmp_path):
    from dipcal_device import config
    found = [b for b in blocks(FORMATS, "json") if '"dipcal-board"' in b]
    assert found, "%s has no board file example" % FORMATS
    for b in found:
        path = tmp_path / config.BOARD_FILE
        path.write_text(b)
        doc = config.load(str(path))
        assert set(doc["open"]) <= set(config._OPEN_KEYS)
        assert doc["settings"]["sensor"] == "LSM9DS1"


class _Imu:
    """Raw readings the example calibration's model predicts for one known pose, offered as
    dipcal's own reader does (``read``) and as micropython-lib's driver does (``accel``,
    ``magnet``)."""

    def __init__(self, cal, f, b):
        Ta, ha = np.array(cal["accel"]["T"]), np.array(cal["accel"]["h"])
        Tm, hm = np.array(cal["mag"]["T"]), np.array(cal["mag"]["h"])
        R = np.array(cal["R"])
        self._a = list(Ta @ f + ha)
        self._m = list(Tm @ (R.T @ b) + hm)

    def accel(self):
        return self._a

    def magnet(self):
        return self._m

    def read(self, out):
        """dipcal_device.lsm9ds1reg.LSM9DS1.read: out[0:3] accel, out[3:6] mag, out[6:9] gyro."""
        out[0:6] = self._a + self._m
        out[6:9] = [0.0, 0.0, 0.0]


def _run_snippet(doc, tmp_path, heading_deg):
    """Run the ```python blocks of doc that load calibration.json, on the formats example,
    with the board lying flat and its +x axis at heading_deg; return what they printed."""
    code = [b for b in blocks(doc, "python") if "Calibrator.load" in b]
    assert code, "%s has no Calibrator example" % doc
    cal = calfile.loads(_calibration_examples()[0], FORMATS)
    (tmp_path / "calibration.json").write_text(calfile.dumps(cal))
    dip = math.radians(cal["inclination_deg"])
    psi = math.radians(heading_deg)
    f = np.array([0.0, 0.0, 1.0])                          # flat, chip up: specific force up
    b = np.array([math.cos(dip) * math.cos(psi), math.cos(dip) * math.sin(psi), -math.sin(dip)])
    printed = io.StringIO()
    old = os.getcwd()
    os.chdir(tmp_path)
    try:
        for c in code:
            env = {"imu": _Imu(cal, f, b),
                   "print": lambda *a: printed.write(" ".join(map(str, a)) + "\n")}
            exec(compile(c, doc, "exec"), env)
    finally:
        os.chdir(old)
    return cal, printed.getvalue()


def _numbers(text):
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", text)]


def test_readme_snippet_gives_heading_and_dip(tmp_path):
    cal, out = _run_snippet("README.md", tmp_path, 30.0)
    # print(cal.heading_deg(), cal.pitch_roll_deg(), cal.dip_deg())
    h, pitch, roll, dip = _numbers(out.splitlines()[0])
    assert abs(h - 30.0) < 0.01 and abs(pitch) < 0.01 and abs(roll) < 0.01
    assert abs(dip - cal["inclination_deg"]) < 0.01


def test_apply_page_snippet_runs(tmp_path):
    cal, out = _run_snippet("docs/apply.md", tmp_path, 200.0)
    lines = out.splitlines()
    assert len(lines) == 2, out
    # print(cal.heading_deg(), cal.pitch_roll_deg(), cal.dip_deg(), cal.magnitudes())
    h, pitch, roll, dip, fa, fm = _numbers(lines[0])
    assert abs(h - 200.0) < 0.01 and abs(dip - cal["inclination_deg"]) < 0.01
    assert abs(fa - 1.0) < 1e-5 and abs(fm - 1.0) < 1e-5
    # print(cal.check())
    check = ast.literal_eval(lines[1])
    assert abs(check["heading_deg"] - 200.0) < 0.01 and abs(check["dip_error_deg"]) < 0.01
    assert abs(check["accel_norm"] - 1.0) < 1e-5 and abs(check["mag_norm"] - 1.0) < 1e-5
