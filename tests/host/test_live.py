"""`dipcal live` on the simulated board: JSON, terminal view and the web page in a real
headless browser (Debian's chromium driven by playwright) track the scripted hand's truth.

The board runs on simulated time (``DIPCAL_SIM_SPEED``, set by tests/host/conftest.py): every
check is on the board's own times (``t_ms``) and on what arrived, never on how long the host
waited."""

import io
import json
import os
import re
import shutil
import subprocess
import sys
import threading
import time
import urllib.request

import pytest

from conftest import DIPCAL, run_dipcal
from dipcal.live import TerminalView, parse_line, simhand

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
ARTIFACTS = os.environ.get("DIPCAL_TEST_ARTIFACTS")
LINE = ("LIVE t_ms=5600 heading_deg=45.12 pitch_deg=0.10 roll_deg=-0.20 dip_deg=54.90 fn=1.0010 bn=0.9990 "
        "flags=2 f=0.0010,0.0020,1.0010 b=0.4000,0.4100,-0.8100 ya=0.0200,-0.0100,1.0300 ym=0.1000,0.2000,-0.3000")


def _signed(a, b):
    """a - b in degrees, wrapped into [-180, 180)."""
    return (a - b + 180.0) % 360.0 - 180.0


def _diff(a, b):
    return abs(_signed(a, b))


# ------------------------------------------------------------------------------ fast checks
def test_parse_line_and_terminal_view(monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    u = parse_line(LINE)
    assert u["heading_deg"] == 45.12 and u["f"] == [0.001, 0.002, 1.001] and u["mag_raw"] == [0.1, 0.2, -0.3]
    assert u["disturbed"] is True and u["disturbance"] == "magnetic" and u["t_ms"] == 5600
    assert parse_line(LINE.replace("heading_deg=45.12", "heading_deg=-"))["heading_deg"] is None
    assert parse_line("LIVE t_ms=1 heading_deg=x") is None
    assert parse_line("DONE reason=seconds n=3")[1] == {"reason": "seconds", "n": "3"}
    out = io.StringIO()
    v = TerminalView(out, tty=True)
    v.on_info({"inclination_deg": "54.925"})
    v.update(u)
    v.update(parse_line(LINE.replace("flags=2", "flags=0").replace("heading_deg=45.12", "heading_deg=46.50")))
    v.end()
    text = out.getvalue()
    # in place: each update returns to the line start and clears it
    assert text.count("\r\x1b[K") == 2 and text.endswith("\n") and text.count("\n") == 1
    assert "heading   45.1 deg" in text and "MAGNETIC" in text and "heading   46.5 deg" in text
    assert "dip  54.9 (fit 54.9)" in text and "|f| 1.001  |b| 0.999" in text
    monkeypatch.setenv("COLUMNS", "60")       # a narrow terminal: cut, never wrapped
    out = io.StringIO()
    TerminalView(out, tty=True).update(u)
    assert len(out.getvalue()) == len("\r\x1b[K") + 59


def test_heading_never_shows_360():
    """Rounded, then wrapped: the terminal view and the page show 359.96 as 0.0."""
    u = parse_line(LINE.replace("heading_deg=45.12", "heading_deg=359.96"))
    assert "heading    0.0 deg" in TerminalView(io.StringIO(), tty=False).format(u)
    u = parse_line(LINE.replace("heading_deg=45.12", "heading_deg=359.94"))
    assert "heading  359.9 deg" in TerminalView(io.StringIO(), tty=False).format(u)


def test_page_rounds_the_heading_as_the_terminal_does():
    """The page's headingText (JavaScript) against the one Python rule (liveline.heading_round
    through dipcal.live.heading_shown): every heading the board prints (2 decimals, halves
    included), headings past 360, and the wrap at 360."""
    node = shutil.which("node")
    if node is None:
        pytest.fail("node is needed to run the page's heading formatter (tools/dev.py setup)")
    from dipcal.live import heading_shown
    from dipcal.live.web import PAGE_DIR
    js = open(os.path.join(PAGE_DIR, "live.js")).read()
    fn = re.search(r"function headingText\(h\) \{.*?\}\n", js).group(0)
    values = ["%.2f" % (i / 100) for i in range(36000)] + ["359.96", "359.95", "-0.04", "-0.05",
                                                           "372.25", "719.99", "0.049999"]
    r = subprocess.run([node, "-e", fn + "console.log(process.argv.slice(1).map(Number).map(headingText).join(' '))",
                        "--"] + values, capture_output=True, text=True, timeout=60)
    page = r.stdout.split()
    assert len(page) == len(values), r.stderr
    want = ["%.1f" % heading_shown(float(v)) for v in values]
    differ = [(v, p, w) for v, p, w in zip(values, page, want) if p != w]
    assert not differ, differ[:10]
    assert page[values.index("359.96")] == "0.0" and page[values.index("0.15")] == "0.2"


def test_wait_page_needs_the_page_and_waits_for_a_listener():
    r = run_dipcal("live", "--wait-page", "--port", "/dev/null-no-board")
    assert r.returncode == 2 and "--wait-page" in r.stderr and "add --web" in r.stderr, r.stderr
    from dipcal.live.web import LiveServer
    with LiveServer() as srv:
        assert srv.pages() == 0 and srv.wait_for_page(timeout_s=0.2) is False   # nobody listens
        q = srv.subscribe()
        assert srv.pages() == 1 and srv.wait_for_page(timeout_s=0) is True
        srv.unsubscribe(q)
        assert srv.pages() == 0


def test_page_server_refuses_a_non_local_bind_unless_asked():
    r = run_dipcal("live", "--web", "--bind", "0.0.0.0", "--port", "/dev/null-no-board")
    assert r.returncode == 2, r.stderr
    assert "--bind 0.0.0.0" in r.stderr and "--bind-any" in r.stderr and "live view:" not in r.stdout
    r = run_dipcal("live", "--hz", "50", "--port", "/dev/null-no-board")
    assert r.returncode == 2 and "10..20" in r.stderr
    from dipcal.errors import DipcalError
    from dipcal.live.web import LiveServer
    with pytest.raises(DipcalError) as e:
        LiveServer("192.168.1.20")
    assert e.value.code == 2
    with LiveServer("0.0.0.0", allow_any=True) as srv:   # asked for: it serves
        page = urllib.request.urlopen("http://127.0.0.1:%d/" % srv.port, timeout=10).read().decode()
        assert 'id="heading"' in page
    with LiveServer() as srv:
        assert srv.url.startswith("http://127.0.0.1:")


def _get(port, path, host=None, family_host="127.0.0.1"):
    """A raw GET (http.client does not normalise the path): (status, body)."""
    import http.client
    c = http.client.HTTPConnection(family_host, port, timeout=10)
    try:
        c.putrequest("GET", path, skip_host=host is not None)
        if host is not None:
            c.putheader("Host", host)
        c.endheaders()
        r = c.getresponse()
        return r.status, r.read()
    finally:
        c.close()


def test_page_server_serves_only_its_page_files():
    from dipcal.live.web import LiveServer
    with LiveServer() as srv:
        assert _get(srv.port, "/")[0] == 200 and _get(srv.port, "/live.js")[0] == 200
        # the package's own files next to page/ exist: a traversal would find them
        here = os.path.dirname(os.path.abspath(sys.modules["dipcal.live.web"].__file__))
        assert os.path.exists(os.path.join(here, "web.py"))
        for path in ("/../web.py", "/..%2fweb.py", "/..%2Fweb.py", "/page/../web.py", "/%2e%2e/web.py",
                     "//etc/passwd", "/../../../pyproject.toml"):
            status, body = _get(srv.port, path)
            assert status in (403, 404), (path, status)
            assert b"LiveServer" not in body, path


def test_page_server_refuses_foreign_host_headers():
    """DNS rebinding: a page on evil.example whose name now resolves to 127.0.0.1 sends
    Host: evil.example; the server answers only its own names."""
    from dipcal.live.web import LiveServer
    with LiveServer() as srv:
        p = srv.port
        for host in ("127.0.0.1:%d" % p, "localhost:%d" % p, "127.0.0.1", "LOCALHOST"):
            assert _get(p, "/", host=host)[0] == 200, host
        for host in ("evil.example:%d" % p, "evil.example", "127.0.0.1.evil.example", "", "10.0.0.5:%d" % p):
            assert _get(p, "/", host=host)[0] == 403, host
            assert _get(p, "/events", host=host)[0] == 403, host


def test_page_server_on_ipv6_loopback():
    import socket
    from dipcal.live.web import LiveServer
    try:
        socket.socket(socket.AF_INET6).close()
    except OSError as e:
        pytest.skip("no IPv6 here: %s" % e)
    with LiveServer("::1") as srv:
        assert srv.url == "http://[::1]:%d/" % srv.port
        assert _get(srv.port, "/", host="[::1]:%d" % srv.port, family_host="::1")[0] == 200
        assert _get(srv.port, "/", host="evil.example", family_host="::1")[0] == 403


def test_page_server_closes_with_a_page_that_stopped_reading():
    """A client opens /events and never reads: its handler blocks in a socket write and its
    queue fills; close() must still return (it drops the oldest update, never blocks)."""
    import socket
    from dipcal.live.web import LiveServer
    srv = LiveServer().start()
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    s.connect(("127.0.0.1", srv.port))
    s.sendall(b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
    try:
        deadline = time.monotonic() + 30
        assert srv.wait_for_page(timeout_s=30), "the page never subscribed"
        q = srv._subs[0]
        big = {"pad": "x" * 65536}
        while not q.full() and time.monotonic() < deadline:   # the socket buffers fill, then the queue
            srv.update(big)
            time.sleep(0.001)
        assert q.full(), "the handler kept reading"
        done = threading.Event()
        threading.Thread(target=lambda: (srv.close(), done.set()), daemon=True).start()
        assert done.wait(5.0), "close() hung on a page that stopped reading"
    finally:
        s.close()


def test_no_board_is_a_clear_error():
    r = run_dipcal("live", "--port", "/dev/no-such-board", "--seconds", "2")
    assert r.returncode == 3 and "no such port /dev/no-such-board" in r.stderr


def test_board_without_the_package_is_told_to_install(board):
    r = run_dipcal("live", "--port", board.port, "--seconds", "2", timeout=60)
    assert r.returncode == 1, r.stderr
    assert "cannot import dipcal_device.live" in r.stderr and "dipcal install" in r.stderr
    r = run_dipcal("install", "--port", board.port, timeout=120)
    assert r.returncode == 0, r.stderr
    r = run_dipcal("live", "--port", board.port, "--seconds", "2", timeout=60)
    assert r.returncode == 1, r.stderr
    assert "no usable calibration calibration.json" in r.stderr and "dipcal push" in r.stderr


# ------------------------------------------------------------------------------ simulated board
def _holds_ok(updates, key_t="t_ms"):
    """Updates inside a hold of the scripted tour, with their truth."""
    out = []
    for u in updates:
        tr = simhand.truth_at(u[key_t], margin_ms=500)
        if tr is not None:
            out.append((u, tr))
    return out


def _assert_headings_track(pairs):
    """``pairs``: (shown heading, (true heading, pitch, roll)) of updates inside clean holds.

    One update is the mean of only 4 samples and carries the sensor's noise (one was 1.04 deg
    off in a fresh-clone run): each within 2.5 deg, each hold's median within 1 deg.  Returns
    {pose: sorted errors}."""
    seen = {}
    for shown, pose in pairs:
        assert _diff(shown, pose[0]) < 2.5, (shown, pose)
        seen.setdefault(pose, []).append(_signed(shown, pose[0]))
    for pose, errs in seen.items():
        errs.sort()
        assert abs(errs[len(errs) // 2]) < 1.0, (pose, errs)
    return seen


def test_live_sim_json_tracks_the_scripted_hand():
    r = subprocess.run([DIPCAL, "live", "--sim", "--json", "--seconds", "72"], capture_output=True, text=True,
                       timeout=400)
    assert r.returncode == 0, r.stderr[-3000:]
    lines = [ln for ln in r.stdout.split("\n") if ln.strip()]
    ups = [json.loads(ln) for ln in lines]          # every stdout line is one JSON object
    for k in ("heading_deg", "dip_deg", "f", "b", "disturbed", "pitch_deg", "roll_deg", "t_ms"):
        assert all(k in u for u in ups), k
    span_s = (ups[-1]["t_ms"] - ups[0]["t_ms"]) / 1000.0
    assert span_s > 65
    rate = (len(ups) - 1) / span_s
    assert 10.0 <= rate <= 20.0, rate
    held = _holds_ok(ups)
    clean_held = []
    events = {"magnet": [], "push": []}
    for u, (h, p, rr, event) in held:
        if event:
            events[event].append(u)
            continue
        assert abs(u["pitch_deg"] - p) < 1.0 and abs(u["roll_deg"] - rr) < 1.0, (u, p, rr)
        assert u["disturbed"] is False, u
        clean_held.append((u["heading_deg"], (h, p, rr)))
    seen = _assert_headings_track(clean_held)
    assert len(seen) == 11, seen          # the whole tour's clean holds
    assert len(held) > 300                # 2 s of each 3 s hold (margins) at 15 Hz
    # the flags: a magnet waved nearby reads magnetic (most of the time: its field sweeps
    # through directions that barely change |b| and dip), a push reads motion, always
    mag = events["magnet"]
    assert len(mag) > 20 and sum(u["disturbance"] == "magnetic" for u in mag) > 0.5 * len(mag), mag
    push = events["push"]
    assert len(push) > 20 and all(u["disturbance"] == "motion" for u in push), push
    clean = [u for u, tr in held if not tr[3]]
    assert max(abs(u["f_norm"] - 1) for u in clean) < 0.01 and max(abs(u["b_norm"] - 1) for u in clean) < 0.02


def _stable_runs(headings, n_min=20, spread=3.0):
    """Medians of runs of >= n_min consecutive headings within `spread` deg of the run's mean.

    A hold's samples scatter by about +-0.8 deg, so a run is judged against its running mean
    (not its first sample, which may be an outlier); the holds are >= 45 deg apart and a turn
    moves about 2 deg per update, so a turn never forms a run, and adjacent runs closer than
    `spread` (one hold cut in two) are merged."""
    runs, cur = [], []
    for h in headings:
        if cur:
            ref = cur[0]
            mean = ref + sum(_signed(x, ref) for x in cur) / len(cur)
            if _diff(h, mean) > spread:
                if len(cur) >= n_min:
                    runs.append(cur)
                cur = []
        cur.append(h)
    if len(cur) >= n_min:
        runs.append(cur)
    out = []
    for run in runs:
        ref = run[0]
        d = sorted(_signed(x, ref) for x in run)
        med = (ref + d[len(d) // 2]) % 360.0
        if out and _diff(med, out[-1]) < spread:
            continue
        out.append(med)
    return out


# Before the page's own script: record what #heading shows each time #t_ms changes (one
# update each; the observer runs after the update's handler has set both).
SHOWN_JS = """
window.dipcalShown = [];
document.addEventListener("DOMContentLoaded", function () {
  var t = document.getElementById("t_ms"), h = document.getElementById("heading");
  new MutationObserver(function () { window.dipcalShown.push([h.textContent, t.textContent]); })
    .observe(t, {childList: true, characterData: true, subtree: true});
});
"""


def _chromium_or_skip():
    if not os.path.exists(CHROMIUM):
        pytest.skip("Debian's chromium is not installed (%s): apt-get install -y chromium "
                    "(tools/dev.py test does it when root)" % CHROMIUM)


def test_live_sim_web_page_in_a_real_browser_and_the_terminal_view(tmp_path):
    _chromium_or_skip()
    from playwright.sync_api import sync_playwright
    # --wait-page: the board's 45 s start once the page listens; on the simulated clock they
    # could otherwise pass while a loaded machine is still starting chromium
    proc = subprocess.Popen([DIPCAL, "live", "--sim", "--web", "--wait-page", "--seconds", "45"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    out_lines, err = [], []
    try:
        first = proc.stdout.readline().rstrip("\n")
        m = re.fullmatch(r"live view: http://127\.0\.0\.1:(\d+)/", first)
        assert m, "first line %r" % first
        t = threading.Thread(target=lambda: out_lines.extend(proc.stdout), daemon=True)
        t.start()
        threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True).start()
        url = "http://127.0.0.1:%s/" % m.group(1)
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.add_init_script(SHOWN_JS)      # keeps every (heading, t_ms) the page shows
            page.goto(url)
            assert page.title() == "dipcal live"
            # calibration first, then the updates stream in until the board's 45 s are over
            page.wait_for_function("window.dipcalLive && window.dipcalLive.count() >= 20", timeout=240000)
            assert proc.wait(timeout=240) == 0, "".join(err)[-3000:]
            samples = page.evaluate("window.dipcalShown")
            count = page.evaluate("window.dipcalLive.count()")
            shot = tmp_path / "live_page.png"
            page.screenshot(path=str(shot), full_page=True)
            if ARTIFACTS:
                os.makedirs(ARTIFACTS, exist_ok=True)
                shutil.copyfile(shot, os.path.join(ARTIFACTS, "live_page.png"))
            assert shot.stat().st_size > 20000
            browser.close()
    finally:
        if proc.poll() is None:
            proc.kill()
    t.join(timeout=30)
    assert count >= 20 and len(samples) == count, (count, len(samples))
    held = [(float(h), simhand.truth_at(int(tm), margin_ms=500)) for h, tm in samples if tm != "-" and h != "---"]
    held = [(h, tr) for h, tr in held if tr is not None and not tr[3]]
    assert len(held) >= 20, samples
    _assert_headings_track([(h, tr[:3]) for h, tr in held])   # the page shows one update each
    # the terminal view of the same run: one line per update (not a terminal), holds in tour order
    heads = [float(m.group(1)) for m in (re.match(r"heading +([\d.]+) deg", ln) for ln in out_lines) if m]
    assert len(heads) > 300
    runs = _stable_runs(heads)
    want = [p[0] for p in simhand.POSES if not p[3]]
    assert len(runs) >= 6, runs
    assert len(runs) <= len(want), runs
    for k, h in enumerate(runs):
        assert _diff(h, want[k]) < 1.0, "hold %d at %.1f deg, want %.1f; all holds seen: %s" % (
            k, h, want[k], ", ".join("%.1f" % x for x in runs))


def test_live_sim_sigterm_cleans_up_its_temporary_folder(tmp_path):
    """SIGTERM (a service manager, `kill`) unwinds like Ctrl-C: the simulated board stops
    and its /tmp/dipcal-live-* folder is removed."""
    import signal
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([DIPCAL, "live", "--sim", "--json"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        first = proc.stdout.readline()               # the first update: the board streams
        assert first.startswith("{"), first + proc.stderr.read()[-2000:]
        found = [p for p in os.listdir(tmp_path) if p.startswith("dipcal-live-")]
        assert len(found) == 1 and os.path.exists(os.path.join(tmp_path, found[0], "truth.json")), found
        folder = os.path.join(tmp_path, found[0])
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err[-2000:]
    assert "live view stopped (SIGTERM)" in err and "Traceback" not in err, err[-2000:]
    assert not os.path.exists(folder), os.listdir(folder)


def test_demo_live_ends_in_the_live_view_and_ctrl_c_ends_it_cleanly(tmp_path):
    import signal
    proc = subprocess.Popen([DIPCAL, "demo", "--live", "--dir", str(tmp_path / "demo")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    lines, err = [], []
    threading.Thread(target=lambda: err.extend(proc.stderr), daemon=True).start()
    url = None
    try:
        deadline = time.monotonic() + 300
        heads = 0
        while time.monotonic() < deadline:
            ln = proc.stdout.readline()
            if not ln:
                break
            lines.append(ln)
            m = re.fullmatch(r"live view: (http://127\.0\.0\.1:\d+/)\n", ln)
            if m:
                url = m.group(1)
            if url and ln.startswith("heading "):
                heads += 1
                if heads == 30:
                    break
        assert url, "".join(lines[-20:]) + "".join(err)[-2000:]
        assert heads == 30, "".join(lines[-20:])
        assert "heading error after calibration" in "".join(lines)   # the demo ran to its end first
        page = urllib.request.urlopen(url, timeout=10).read().decode()
        assert 'id="heading"' in page
        proc.send_signal(signal.SIGINT)                               # Ctrl-C
        threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True).start()
        code = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    e = "".join(err)
    assert code == 130, e[-2000:]
    assert "live view stopped (Ctrl-C)" in e and "Traceback" not in e, e[-2000:]
    # the page server is gone with it
    with pytest.raises(OSError):
        urllib.request.urlopen(url, timeout=5)


def test_stable_runs_keep_a_noisy_hold_whole():
    """The terminal check's hold finder: a hold whose first sample is 0.7 deg low and whose
    later samples scatter 1.6 deg above it is one hold, not two (CI once saw 315 twice)."""
    rng = __import__("random").Random(5)
    hold = [314.3] + [315.0 + rng.uniform(-0.8, 0.9) for _ in range(44)]
    turn = [315.0 + 1.9 * k for k in range(1, 39)]                       # on to 27 deg
    heads = [rng.uniform(-0.8, 0.8) % 360.0 for _ in range(45)] + [1.9 * k for k in range(1, 24)] + \
        [45.0 + rng.uniform(-0.8, 0.8) for _ in range(45)] + hold + turn
    runs = _stable_runs(heads)
    assert len(runs) == 3 and [round(_diff(r, w), 0) for r, w in zip(runs, (0.0, 45.0, 315.0))] == [0, 0, 0], runs
    # and two holds 45 deg apart with no turn between stay two
    assert len(_stable_runs([10.0] * 25 + [55.0] * 25)) == 2
