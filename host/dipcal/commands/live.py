"""``dipcal live``: the calibrated board, live: heading, pitch, roll, dip, |f|, |b| and the
disturbance flag in the terminal (in place), as JSON lines, or in a browser.

    dipcal live [--port P]                 the board with a pushed calibration
    dipcal live --sim                      the simulated board: calibrated first, then turned slowly
    dipcal live --sim --board nano33-rev2  the same on a simulated Rev2 (BMI270 + BMM150)
    dipcal live --web                      also a page at http://127.0.0.1:PORT/ (first line printed)
    dipcal live --web --wait-page          the same, the stream starting once a page has opened
    dipcal live --json                     one JSON object per update (heading_deg, dip_deg, f, b, disturbed, ...)
    dipcal live --seconds 30               end after 30 s (else Ctrl-C)
"""

import argparse
import contextlib
import os
import signal
import sys
import tempfile
import threading
from typing import Optional

from dipcal.errors import DipcalError

EXIT_USAGE = 2


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--port", default="auto", help="serial port of the board (default: auto)")
    p.add_argument("--sim", action="store_true", help="the simulated board (no hardware): calibrated first, "
                   "as `dipcal demo` does, then turned slowly by the scripted hand")
    p.add_argument("--web", action="store_true", help="serve the live page (compass, horizon, dip, field "
                   "directions) on 127.0.0.1")
    p.add_argument("--wait-page", action="store_true", help="with --web: start the board's stream once "
                   "a page has opened the view, so that the page misses none of it")
    p.add_argument("--json", action="store_true", help="print one JSON object per update instead of the view")
    p.add_argument("--seconds", type=float, metavar="S", help="end after S seconds (default: until Ctrl-C)")
    p.add_argument("--hz", type=int, default=15, help="updates per second, 10..20 (default 15)")
    p.add_argument("--http-port", type=int, default=0, help="port of the page (default: any free port)")
    p.add_argument("--bind", default="127.0.0.1", help="address of the page (default 127.0.0.1)")
    p.add_argument("--bind-any", action="store_true", help="allow a --bind that is not this computer's "
                   "loopback (the page has no password: anyone on the network sees the board)")
    p.add_argument("--dir", help="--sim: folder for the simulated board's files (default: a temporary one)")
    p.add_argument("--seed", type=int, default=2026, help="--sim: seed of the simulated sensor's errors")
    p.add_argument("--board", default="nano33", choices=("nano33", "nano33-rev2"),
                   help="--sim: nano33 (LSM9DS1, the default) or nano33-rev2 (BMI270 + BMM150)")
    p.add_argument("--drivers", metavar="DIR", help="--sim --board nano33-rev2: folder with micropython-lib's "
                   "bmi270.py and bmm150.py (default: mpremote mip install)")


def check_args(args):
    if not 10 <= args.hz <= 20:
        raise DipcalError("--hz %d: the live stream runs at 10..20 updates a second" % args.hz, EXIT_USAGE)
    if args.seconds is not None and args.seconds <= 0:
        raise DipcalError("--seconds must be positive, got %g" % args.seconds, EXIT_USAGE)
    if args.wait_page and not args.web:
        raise DipcalError("--wait-page waits for the page of --web; add --web", EXIT_USAGE)
    if args.web:
        from dipcal.live.web import is_local
        if not is_local(args.bind) and not args.bind_any:
            raise DipcalError("--bind %s would show the board to the network; the live view binds to "
                              "127.0.0.1 unless you add --bind-any" % args.bind, EXIT_USAGE)


EXIT_TERMINATED = 128 + 15


class Terminated(SystemExit):
    """SIGTERM, raised in the main thread so that every ``finally`` runs (the simulated
    board stops, the page server closes, the temporary folder goes)."""


@contextlib.contextmanager
def _sigterm_unwinds():
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_term(signum, frame):
        raise Terminated(EXIT_TERMINATED)
    old = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def run(args: argparse.Namespace, folder: Optional[str] = None, truth: Optional[str] = None) -> None:
    """``folder``/``truth``: an already calibrated simulated board (dipcal demo --live)."""
    with _sigterm_unwinds():
        try:
            return _run(args, folder, truth)
        except Terminated:
            print("live view stopped (SIGTERM)", file=sys.stderr)
            raise


def _run(args, folder, truth):
    from dipcal.live import JsonView, TerminalView, stream
    check_args(args)
    server = None
    if args.web:
        from dipcal.live.web import LiveServer
        server = LiveServer(args.bind, args.http_port, allow_any=args.bind_any).start()
        print("live view: %s" % server.url, flush=True)
    views = [JsonView() if args.json else TerminalView()]
    if server is not None:
        views.append(server)
    try:
        if not (args.sim or folder):
            _wait_for_page(args, server)
            n = stream(args.port, views, seconds=args.seconds, hz=args.hz)
            return _end(n)
        from dipcal.live import sim
        tmp = None
        try:
            if folder is None:
                if args.dir:
                    folder = os.path.abspath(args.dir)
                    if os.path.exists(folder) and os.listdir(folder):
                        raise DipcalError("%s exists and is not empty; give another --dir" % folder)
                    os.makedirs(folder, exist_ok=True)
                else:
                    tmp = tempfile.TemporaryDirectory(prefix="dipcal-live-")
                    folder = tmp.name
                if server is not None:
                    server.status("calibrating the simulated board (about a minute)...")
                # the steps' output must not mix with the JSON lines
                with contextlib.redirect_stdout(sys.stderr if args.json else sys.stdout):
                    truth, _ = sim.calibrate(folder, args.seed, board=getattr(args, "board", "nano33"),
                                             drivers=getattr(args, "drivers", None))
            with sim.LiveBoard(folder, truth, seed=args.seed, board=getattr(args, "board", "nano33")) as board:
                if server is not None:
                    server.status("simulated board, turned slowly by the scripted hand")
                msg = "simulated board on %s: the scripted hand turns it slowly; %s" % (
                    board.port, "ends after %g s" % args.seconds if args.seconds else "Ctrl-C ends")
                print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)
                _wait_for_page(args, server)
                n = stream(board.port, views, seconds=args.seconds, hz=args.hz)
        finally:
            if tmp is not None:
                tmp.cleanup()
        return _end(n)
    except KeyboardInterrupt:
        print("live view stopped (Ctrl-C)", file=sys.stderr)
        return 130
    finally:
        if server is not None:
            server.close()


def _wait_for_page(args, server):
    """--wait-page: the board's stream starts once a page listens (a simulated board's
    clock stands still meanwhile: its tour is not half over when the browser arrives)."""
    if server is None or not args.wait_page:
        return
    if server.pages() < 1:
        print("waiting for a page at %s" % server.url, file=sys.stderr if args.json else sys.stdout, flush=True)
        server.wait_for_page()


def _end(n):
    if n == 0:
        raise DipcalError("the board sent no reading")
    return 0
