"""Issue 15 in the live view: the board prints the raw and calibrated gyro, the host integrates
them into headings (dipcal.live.gyro) beside the magnetometer's, checked against rotations
computed independently (scipy)."""

import io
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation as Rot

from conftest import ROOT
from dipcal.live import TerminalView, _Feed, parse_line
from dipcal.live import gyro as live_gyro
from dipcal_model import calfile, model

sys.path.insert(0, os.path.join(ROOT, "tests", "mp"))
from _calfixtures import GYRO_H, GYRO_T, example_cal, gyro_cal  # noqa: E402

VBIN = os.path.dirname(sys.executable)
DIP = np.radians(60.0)
M_WORLD = np.array([0.0, np.cos(DIP), -np.sin(DIP)])   # east, north, up: points down by the dip


def _ang(a, b):
    return abs((a - b + 180.0) % 360.0 - 180.0)


def tour(rate_dps, seconds=20.0, hz=15, start=(30.0, 10.0, -5.0)):
    """Updates of a board turning at a constant body rate from a start (heading, pitch, roll):
    t_ms, f and b of the true orientation, w the true rate.  Orientation by scipy, independently
    of dipcal: world (E, N, U) <- body is Rz(90 - heading) Ry(-pitch) Rx(roll), intrinsic."""
    h, p, r = start
    R0 = Rot.from_euler("ZYX", [90.0 - h, -p, r], degrees=True)
    # the body x axis then points at heading h, raised by p
    x = R0.apply([1.0, 0.0, 0.0])
    assert _ang(np.degrees(np.arctan2(x[0], x[1])), h) < 1e-9 and abs(np.degrees(np.arcsin(x[2])) - p) < 1e-9
    out = []
    for k in range(int(seconds * hz)):
        t = k / hz
        R = R0 * Rot.from_rotvec(np.radians(rate_dps) * t)     # body rate: R(t) = R0 exp(w t)
        out.append({"t_ms": int(round(t * 1000)), "f": R.inv().apply([0.0, 0.0, 1.0]).tolist(),
                    "b": R.inv().apply(M_WORLD).tolist(), "w": list(rate_dps), "x": R.apply([1.0, 0.0, 0.0])})
    return out


def test_gyro_heading_follows_the_true_rotation():
    # the true heading of +x, from the true orientation and from f, b via dipcal's model
    ups = tour((-3.0, 4.0, -20.0))
    g = live_gyro.GyroHeading("w", "dps")
    worst = 0.0
    for u in ups:
        h = g.step(u)
        truth = np.degrees(np.arctan2(u["x"][0], u["x"][1])) % 360.0
        assert _ang(model.heading_deg(u["f"], u["b"]), truth) < 1e-6
        worst = max(worst, _ang(h, truth))
    assert worst < 0.05, worst          # 20 s of turning: the integration is exact for a constant rate
    # in rad/s the same numbers
    g = live_gyro.GyroHeading("w", "rad/s")
    for u in ups:
        h = g.step(dict(u, w=list(np.radians(u["w"]))))
    assert _ang(h, np.degrees(np.arctan2(ups[-1]["x"][0], ups[-1]["x"][1])) % 360.0) < 0.05


def test_a_biased_rate_drifts_and_a_gap_restarts():
    # flat and still: a 1.5 dps bias about the vertical turns the gyro heading by -1.5 deg/s
    # (a positive rate about up is counter-clockwise seen from above: heading decreases)
    ups = tour((0.0, 0.0, 0.0), seconds=10.0, start=(90.0, 0.0, 0.0))
    g = live_gyro.GyroHeading("w")
    hs = [g.step(dict(u, w=[0.3, -0.2, 1.5])) for u in ups]
    span = (ups[-1]["t_ms"] - ups[0]["t_ms"]) / 1000.0
    assert hs[0] == pytest.approx(90.0, abs=1e-9)
    assert (hs[0] - hs[-1]) == pytest.approx(1.5 * span, rel=0.02)
    # a gap of more than MAX_GAP_S (a stalled stream) starts again from f and b
    late = dict(ups[-1], t_ms=ups[-1]["t_ms"] + 5000, w=[0.0, 0.0, 1.5])
    assert g.step(late) == pytest.approx(90.0, abs=1e-9)
    # no rate: no heading; a field along gravity: no orientation to start from
    assert live_gyro.GyroHeading("w").step({"t_ms": 0, "f": [0, 0, 1], "b": [0, 0, -1], "w": [0, 0, 0]}) is None
    assert live_gyro.GyroHeading("w").step({"t_ms": 0, "f": [0, 0, 1], "b": [0, 1, -1], "w": None}) is None
    with pytest.raises(ValueError, match="counts"):
        live_gyro.GyroHeading("w", "counts")


LINE = ("LIVE t_ms=%d heading_deg=%.2f pitch_deg=0.00 roll_deg=0.00 dip_deg=60.00 fn=1.0000 bn=1.0000 "
        "flags=0 f=0.0000,0.0000,1.0000 b=%s ya=0.0000,0.0000,1.0000 ym=0.1000,0.2000,-0.3000%s")


def _line(t_ms, h, gyro=""):
    b = M_WORLD @ Rot.from_euler("Z", 90.0 - h, degrees=True).as_matrix()   # body = R^T world, flat
    return LINE % (t_ms, h, "%.6f,%.6f,%.6f" % tuple(b), gyro)


class _Keep:
    def __init__(self):
        self.updates = []
        self.info = None

    def on_info(self, info):
        self.info = info

    def update(self, u):
        self.updates.append(u)

    def message(self, text):
        pass

    def end(self):
        pass


def test_feed_adds_the_gyro_headings_the_info_line_announces():
    u = parse_line(_line(100, 10.0, " yg=1.2000,-2.3000,0.7000 w=0.0000,0.0000,-10.0000"))
    assert u["gyro_raw"] == [1.2, -2.3, 0.7] and u["w"] == [0.0, 0.0, -10.0]
    old = parse_line(_line(100, 10.0))
    assert old["gyro_raw"] is None and old["w"] is None and old["gyro_heading_deg"] is None
    keep = _Keep()
    feed = _Feed([keep])
    feed.line("INFO live hz=10 avg=4 inclination_deg=60.000 accel_norm=0.03 mag_norm=0.05 dip_deg=3.0 "
              "units=g,gauss gyro_raw_unit=dps gyro_unit=dps")
    # turning at 10 dps clockwise (-10 about up), the raw gyro with its bias on top
    for k in range(31):
        raw = (1.2, -2.3, 0.7 - 10.0)
        feed.line(_line(100 * k, 10.0 + k, " yg=%.4f,%.4f,%.4f w=0.0000,0.0000,-10.0000" % raw))
    last = keep.updates[-1]
    assert last["heading_deg"] == 40.0
    assert last["gyro_heading_deg"] == pytest.approx(40.0, abs=1e-3)   # b printed to 6 decimals
    # the raw rate is constant too: its orientation after 3 s is R0 exp(raw t), by scipy
    R = Rot.from_euler("Z", 80.0, degrees=True) * Rot.from_rotvec(np.radians(raw) * 3.0)
    x = R.apply([1.0, 0.0, 0.0])
    want = np.degrees(np.arctan2(x[0], x[1])) % 360.0
    assert abs(want - 40.0) > 1.5                       # the bias shows: it drifted
    assert last["gyro_raw_heading_deg"] == pytest.approx(want, abs=1e-3)
    text = TerminalView(io.StringIO(), tty=False).format(last)
    assert "heading   40.0 deg  gyro  40.0  raw gyro %5.1f" % want in text
    # a board without a gyro calibration: only the raw one
    keep = _Keep()
    feed = _Feed([keep])
    feed.line("INFO live hz=10 avg=4 inclination_deg=60.000 accel_norm=0.03 mag_norm=0.05 dip_deg=3.0 "
              "units=g,gauss gyro_raw_unit=dps")
    feed.line(_line(0, 10.0, " yg=0.0000,0.0000,0.0000"))
    assert keep.updates[-1]["gyro_heading_deg"] is None and keep.updates[-1]["gyro_raw_heading_deg"] == \
        pytest.approx(10.0, abs=1e-3)
    assert "gyro" not in TerminalView(io.StringIO(), tty=False).format(parse_line(_line(0, 10.0)))


# ------------------------------------------------------------------------------ the board's side
LIVE_SCRIPT = r"""
import sys
for p in %(paths)r:
    sys.path.insert(0, p)
import json
from dipcal_device import store, live
with open(%(cal)r) as fh:
    store.save("calibration.json", json.loads(fh.read()))
T = %(T)r
H = %(H)r
W = (12.0, -30.0, 45.0)


class Sensor:
    has_gyro = True
    meta = {"gyro_unit": "dps"}

    def read(self, out):
        for i in range(3):
            out[i] = (0.0, 0.0, 1.0)[i]
            out[3 + i] = (0.1, 0.2, -0.4)[i]
            out[6 + i] = T[i][0] * W[0] + T[i][1] * W[1] + T[i][2] * W[2] + H[i]


live.run(hz=20, seconds=0.5, sensor=Sensor(), console=False)
"""


def _run_live(exe, tmp_path, cal):
    (tmp_path / "cal.json").write_text(json.dumps(cal))
    (tmp_path / "live_gyro.py").write_text(LIVE_SCRIPT % {
        "paths": [os.path.join(ROOT, "device"), os.path.join(ROOT, "shared_model")],
        "cal": str(tmp_path / "cal.json"), "T": GYRO_T, "H": GYRO_H})
    r = subprocess.run(exe + [str(tmp_path / "live_gyro.py")], cwd=tmp_path, capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    return r.stdout.splitlines()


@pytest.mark.parametrize("port", ["cpython", "micropython"])
def test_board_live_prints_raw_and_calibrated_rates(tmp_path, port):
    exe = [sys.executable] if port == "cpython" else [os.path.join(VBIN, "micropython"), "-X", "heapsize=512K"]
    lines = _run_live(exe, tmp_path, gyro_cal())
    assert lines[0].startswith("INFO live ") and " gyro_raw_unit=dps gyro_unit=dps" in lines[0], lines[0]
    live = [parse_line(ln) for ln in lines if ln.startswith("LIVE ")]
    assert len(live) >= 5 and lines[-1].startswith("DONE reason=seconds")
    want_raw = np.array(GYRO_T) @ [12.0, -30.0, 45.0] + GYRO_H
    for u in live:
        assert np.abs(np.array(u["gyro_raw"]) - want_raw).max() < 1e-4 + 1e-4 * 0.5   # printed with 4 decimals
        assert np.abs(np.array(u["w"]) - [12.0, -30.0, 45.0]).max() < 2e-4, u["w"]
    # a calibration without gyro: the raw rate only, no w and no gyro_unit
    lines = _run_live(exe, tmp_path, example_cal())
    assert "gyro_raw_unit=dps" in lines[0] and "gyro_unit" not in lines[0].replace("gyro_raw_unit", "")
    live = [parse_line(ln) for ln in lines if ln.startswith("LIVE ")]
    assert live and all(u["w"] is None and u["gyro_raw"] is not None for u in live)


def test_page_shows_the_gyro_headings():
    """The page's script fills #gyro_heading and #gyro_raw_heading from the update's fields
    (run in node with the page's own code and a minimal DOM)."""
    import shutil
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is needed to run the page's script (tools/dev.py setup)")
    from dipcal.live.web import PAGE_DIR
    html = open(os.path.join(PAGE_DIR, "index.html")).read()
    for el in ('id="gyrobox" hidden', 'id="gyro_heading"', 'id="gyro_raw_heading"', 'id="gyromark"',
               'id="gyromark_raw"'):
        assert el in html
    js = open(os.path.join(PAGE_DIR, "live.js")).read()
    start = js.index("  // a gyro heading as text")         # gyroMark, then show
    body = js[start:js.index("\n  }\n", js.index("  function show(u) {")) + 4]
    assert "gyro_heading_deg" in body
    fn = js[js.index("  function headingText"):js.index("\n", js.index("  function headingText"))]
    harness = """
var els = {};
function $(id) { if (!els[id]) els[id] = {textContent: "", hidden: true, attrs: {},
  setAttribute: function (k, v) { this.attrs[k] = v; }, className: ""}; return els[id]; }
var n = 0, raw = [], cal = [], MAX = 10;
function fix(x, k) { return x === null || x === undefined ? "-" : x.toFixed(k); }
function drawProjections() {}
%s
%s
var u = %s;
show(u);
console.log(JSON.stringify([els.gyrobox.hidden, els.gyro_heading.textContent, els.gyro_raw_heading.textContent,
  els.gyromark.attrs.transform, els.gyromark.attrs.visibility, els.gyromark_raw.attrs.transform]));
u.gyro_heading_deg = null; u.gyro_raw_heading_deg = null; els.gyrobox.hidden = true;
show(u);
console.log(JSON.stringify([els.gyrobox.hidden]));
""" % (fn, body, json.dumps(dict(parse_line(_line(0, 10.0)), gyro_heading_deg=359.96, gyro_raw_heading_deg=12.34)))
    r = subprocess.run([node, "-e", harness], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    out = [json.loads(ln) for ln in r.stdout.split("\n") if ln.strip()]
    # the marks sit where the gyro headings lie, against the magnetometer's 10.0 at the lubber line
    assert out == [[False, "0.0", "12.3", "rotate(349.96)", "visible", "rotate(2.34)"], [True]], out


def test_board_copy_of_a_gyro_calibration_fits_the_board_limit():
    b = calfile.board_copy(calfile.validate(gyro_cal()))
    text = calfile.dumps(calfile.validate(b))
    assert '"gyro"' in text and len(text) < calfile.BOARD_MAX_BYTES


# ------------------------------------------------------------------------------ on the simulated board
def _gyro_truth(truth):
    """The simulated chip's gyro as a calibration entry: the truth file's when it has one, else the
    simulator's example gyro (what the chip applies to a truth without one)."""
    if truth.get("gyro"):
        return {"T": truth["gyro"]["T"], "h": truth["gyro"]["h"]}
    from dipcal.simboard.sensor import sim_errors
    return {"T": [list(r) for r in sim_errors.EXAMPLE["gyro"]["T"]], "h": list(sim_errors.EXAMPLE["gyro"]["h"])}


@pytest.fixture(scope="module")
def gyro_board(tmp_path_factory):
    """The demo's simulated board, calibrated as `dipcal live --sim` does it, and that calibration
    with the gyro's truth added (cal_gyro.json, for `dipcal push`)."""
    from dipcal.live import sim
    folder = tmp_path_factory.mktemp("gyro_board")
    truth, cal_path = sim.calibrate(str(folder), seed=2026, say=lambda *a: None)
    cal = calfile.loads(open(cal_path).read(), cal_path)
    cal["gyro"] = _gyro_truth(truth)
    cal["units"]["gyro"] = "dps"
    (folder / "cal_gyro.json").write_text(calfile.dumps(calfile.validate(cal)))
    return folder, truth, cal


def _push_gyro(folder, board, cal):
    from conftest import run_dipcal
    r = run_dipcal("push", folder / "cal_gyro.json", "--port", board.port, "--no-check", timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    with open(os.path.join(str(folder), "board-flash", "calibration.json")) as fh:
        stored = json.load(fh)               # the board copy keeps the gyro
    assert stored["gyro"] == cal["gyro"] and stored["units"]["gyro"] == "dps"


def _hold_errors(pairs, live):
    """|heading - truth| at the (t_ms, heading) pairs inside the clean holds of the tour."""
    from dipcal.live import simhand
    out = []
    for t_ms, h in pairs:
        t = simhand.truth_at(t_ms, **live)
        if t is not None and t[3] is None and h is not None:
            out.append(_ang(h, t[0]))
    return out


def test_live_on_the_simulated_board_gyro_heading_stays_raw_drifts(gyro_board):
    """`dipcal push` of the calibration with the gyro's truth, then the scripted hand tours its
    poses: the calibrated gyro heading stays with the truth at every hold, the raw one drifts
    away with the bias."""
    from dipcal.live import sim, stream
    folder, truth, cal = gyro_board
    keep = _Keep()
    with sim.LiveBoard(str(folder), truth, seed=2026) as board:
        _push_gyro(folder, board, cal)
        stream(board.port, [keep], seconds=40)
    assert keep.info.get("gyro_unit") == "dps" and keep.info.get("gyro_raw_unit") == "dps", keep.info
    ups = keep.updates
    assert len(ups) > 300 and all(u["w"] is not None for u in ups)
    errs = _hold_errors([(u["t_ms"], u["gyro_heading_deg"]) for u in ups], board.live)
    raw_errs = _hold_errors([(u["t_ms"], u["gyro_raw_heading_deg"]) for u in ups], board.live)
    print("gyro heading error at holds: calibrated max %.2f deg, raw max %.2f deg (%d updates)"
          % (max(errs), max(raw_errs), len(errs)))
    assert len(errs) > 150 and len(raw_errs) == len(errs)
    assert max(errs) < 3.0
    assert max(raw_errs) > max(5.0, 5 * max(errs))   # the bias about the vertical, unremoved


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]


GYRO_SHOWN_JS = """
window.dipcalGyroShown = [];
document.addEventListener("DOMContentLoaded", function () {
  var t = document.getElementById("t_ms");
  new MutationObserver(function () {
    window.dipcalGyroShown.push(['gyrobox', 'gyro_heading', 'gyro_raw_heading', 't_ms', 'gyromark'].map(function (k) {
      var e = document.getElementById(k);
      return k === 'gyrobox' ? e.hidden : k === 'gyromark' ? e.getAttribute('visibility') : e.textContent; }));
  }).observe(t, {childList: true, characterData: true, subtree: true});
});
"""


def test_live_page_shows_the_gyro_heading_in_a_real_browser(gyro_board, tmp_path):
    """The page (served by LiveServer, read by Debian's chromium through playwright) shows the
    gyro box and a calibrated gyro heading that matches the truth at the board time it shows."""
    if not os.path.exists(CHROMIUM):
        pytest.skip("Debian's chromium is not installed (%s): apt-get install -y chromium "
                    "(tools/dev.py test does it when root)" % CHROMIUM)
    import threading
    from playwright.sync_api import sync_playwright
    from dipcal.live import sim, stream
    from dipcal.live.web import LiveServer
    folder, truth, cal = gyro_board
    samples, errors = [], []
    with sim.LiveBoard(str(folder), truth, seed=2026) as board:
        _push_gyro(folder, board, cal)
        with LiveServer() as server:
            def run():
                try:
                    stream(board.port, [server], seconds=35)
                except Exception as e:  # reported below, in the test's thread
                    errors.append(e)
            t = threading.Thread(target=run, daemon=True)
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1280, "height": 900})
                # every update the page shows (the board runs on the simulated clock: sampling
                # the page in wall time would see a few of them only)
                page.add_init_script(GYRO_SHOWN_JS)
                page.goto(server.url)
                # the stream starts once the page listens: on the simulated clock the board's
                # 35 s can pass while a loaded machine is still starting chromium (CI, 2026-12-21)
                assert server.wait_for_page(timeout_s=60), "the page never opened its event stream"
                t.start()
                page.wait_for_function("window.dipcalLive && window.dipcalLive.count() >= 20", timeout=60000)
                t.join(timeout=120)
                samples = page.evaluate("window.dipcalGyroShown")
                page.screenshot(path=str(tmp_path / "live_page_gyro.png"), full_page=True)
                if os.environ.get("DIPCAL_TEST_ARTIFACTS"):
                    import shutil
                    os.makedirs(os.environ["DIPCAL_TEST_ARTIFACTS"], exist_ok=True)
                    shutil.copyfile(tmp_path / "live_page_gyro.png",
                                    os.path.join(os.environ["DIPCAL_TEST_ARTIFACTS"], "live_page_gyro.png"))
                browser.close()
            t.join(timeout=120)
    assert not errors, errors
    assert len(samples) > 40 and all(s[0] is False and s[4] == "visible" for s in samples), samples[:3]
    errs = _hold_errors([(int(s[3]), float(s[1])) for s in samples if s[3] != "-" and s[1] != "-"], board.live)
    raw = _hold_errors([(int(s[3]), float(s[2])) for s in samples if s[3] != "-" and s[2] != "-"], board.live)
    print("page: gyro heading error at holds: calibrated max %.2f deg, raw max %.2f deg (%d samples)"
          % (max(errs), max(raw), len(errs)))
    assert len(errs) >= 20 and max(errs) < 3.0
    assert (tmp_path / "live_page_gyro.png").stat().st_size > 20000


def test_the_formats_page_gyro_example_loads_and_applies():
    """docs/formats.md's gyro fragment, merged into its calibration example, is a valid file whose
    board gives the rate T_g^-1 (y_g - h_g)."""
    import re
    text = open(os.path.join(ROOT, "docs", "formats.md"), encoding="utf-8").read()
    blocks = re.findall(r"```json\n(.*?)```", text, re.S)
    base = json.loads([b for b in blocks if '"dipcal-calibration"' in b][0])
    frag = json.loads([b for b in blocks if '"gyro"' in b and '"dipcal-calibration"' not in b][0])
    cal = dict(base, units=frag["units"], gyro=frag["gyro"])
    cal["quality"] = dict(base["quality"], **frag["quality"])
    cal = calfile.loads(calfile.dumps(cal), "formats.md")
    assert cal["gyro"]["T"] == GYRO_T and cal["gyro"]["h"] == GYRO_H
    from dipcal_device.apply import Calibrator
    c = Calibrator(calfile.board_copy(cal))
    y = [10.0, 20.0, -30.0]
    assert np.allclose(list(c.rate(y)), np.linalg.solve(np.array(GYRO_T), np.subtract(y, GYRO_H)), atol=1e-4)


def test_check_file_shows_the_gyro(tmp_path):
    from conftest import run_dipcal
    (tmp_path / "g.json").write_text(calfile.dumps(calfile.validate(gyro_cal())))
    (tmp_path / "n.json").write_text(calfile.dumps(calfile.validate(example_cal())))
    r = run_dipcal("check-file", tmp_path / "g.json", tmp_path / "n.json")
    assert r.returncode == 0, r.stderr
    det = float(np.linalg.det(GYRO_T))
    assert "  gyro:  det T %.4g, bias |h| %.4g dps" % (det, np.linalg.norm(GYRO_H)) in r.stdout, r.stdout
    assert r.stdout.count("gyro:") == 1
    bad = gyro_cal()
    bad["units"]["gyro"] = "deg/s"
    (tmp_path / "b.json").write_text(json.dumps(bad))
    r = run_dipcal("check-file", tmp_path / "b.json")
    assert r.returncode != 0 and "units.gyro is 'deg/s'" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_bench_board_mem_measures_rate_and_apply_stays_in_budget():
    """tools/bench_board_mem.py on the 32-bit wasm MicroPython: one rate() allocates its 18 float
    results (16 B each there) and nothing else; `import dipcal_device.apply` as .mpy <= 12 KB."""
    import re
    r = subprocess.run([sys.executable, os.path.join(ROOT, "tools", "bench_board_mem.py"), "--no-session",
                        "--form", "mpy"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stdout + r.stderr
    rate = re.search(r"mpy  one rate\(\) call allocates (\d+) bytes", r.stdout)
    imp = re.search(r"mpy  import dipcal_device\.apply\s+(\d+) bytes", r.stdout)
    assert rate and imp, r.stdout
    assert 0 < int(rate.group(1)) <= 18 * 16, r.stdout
    assert int(imp.group(1)) <= 12 * 1024, r.stdout
