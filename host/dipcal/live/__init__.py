"""``dipcal live``: the board's calibrated readings, live, in the terminal or a browser.

The board runs ``dipcal_device.live.run`` (LIVE lines on its console, see that module);
``stream`` reads them over mpremote's serial transport, as ``dipcal record`` reads the
logger, and hands each update (a dict) to the views: ``TerminalView`` (in place),
``JsonView`` (one JSON object per line) and ``web.LiveServer`` (Server-Sent Events to the
page in ``page/``).  With a gyro on the board each update also carries the heading
integrated from the gyro alone, calibrated and raw (``dipcal.live.gyro``).

Example::

    from dipcal.live import stream, TerminalView
    stream("/dev/ttyACM0", [TerminalView()], seconds=30)
"""

import json
import sys

from dipcal.errors import DipcalError
from dipcal_model import console, liveline

# Longest silence allowed from the board while streaming (it prints 10-20 lines a second).
QUIET_S = 15.0
FLAG_NAMES = ("ok", "motion", "magnetic", "motion+magnetic")


def parse_line(line):
    """A LIVE line -> update dict, an INFO/ERROR/DONE line -> (tag, fields/text); else None.

    The line is the console protocol's (dipcal_model.liveline: ``live_line`` writes it, ``live_values`` reads it)."""
    tag, text, kv = console.split(line.strip())
    if tag == "LIVE":
        try:
            v = liveline.live_values(kv)
            flags = v["flags"]
            return {"t_ms": v["t_ms"], "heading_deg": v["heading_deg"],
                    "pitch_deg": v["pitch_deg"], "roll_deg": v["roll_deg"],
                    "dip_deg": v["dip_deg"], "f_norm": v["fn"], "b_norm": v["bn"],
                    "f": v["f"], "b": v["b"], "accel_raw": v["ya"], "mag_raw": v["ym"],
                    "disturbed": flags != 0, "disturbance": FLAG_NAMES[flags & 3], "flags": flags,
                    # the gyro: raw when the sensor has one, calibrated with a gyro calibration
                    "gyro_raw": v["yg"], "w": v["w"],
                    # filled by the stream from the rates (dipcal.live.gyro)
                    "gyro_heading_deg": None, "gyro_raw_heading_deg": None}
        except (KeyError, ValueError, IndexError):
            return None
    if tag in ("INFO", "DONE"):
        return (tag, kv, text)
    if tag in ("ERROR", "WARN"):
        return (tag, {}, text)
    return None


def heading_shown(h_deg):
    """A heading as the terminal and the page show it, one decimal: rounded, then wrapped
    (liveline.heading_round): 359.96 shows 0.0, never 360.0."""
    return liveline.heading_round(h_deg, 1)


class TerminalView:
    """Heading, pitch, roll, dip, |f|, |b| and the disturbance flag, updating in place on a
    terminal (one line per update when the output is not a terminal)."""

    def __init__(self, out=None, tty=None):
        self.out = out or sys.stdout
        self.tty = self.out.isatty() if tty is None else tty
        self.info = {}
        self._shown = False

    def on_info(self, info):
        self.info = info

    def format(self, u):
        h = "  ---  " if u["heading_deg"] is None else "%6.1f" % heading_shown(u["heading_deg"])
        exp = self.info.get("inclination_deg")
        dip = "dip %5.1f" % u["dip_deg"] + (" (fit %.1f)" % float(exp) if exp else "")
        flag = u["disturbance"].upper() if u["disturbed"] else "ok"
        gyro = ""
        if u.get("gyro_heading_deg") is not None:
            gyro += "  gyro %5.1f" % heading_shown(u["gyro_heading_deg"])
        if u.get("gyro_raw_heading_deg") is not None:
            gyro += "  raw gyro %5.1f" % heading_shown(u["gyro_raw_heading_deg"])
        return ("heading %s deg%s  pitch %+5.1f  roll %+6.1f  %s  |f| %.3f  |b| %.3f  %s"
                % (h, gyro, u["pitch_deg"], u["roll_deg"], dip, u["f_norm"], u["b_norm"], flag))

    def update(self, u):
        text = self.format(u)
        if self.tty:
            # one screen line, or the carriage return would not get back to its start
            import shutil
            cols = shutil.get_terminal_size((100, 24)).columns
            self.out.write("\r\x1b[K" + text[:max(20, cols - 1)])
            self._shown = True
        else:
            self.out.write(text + "\n")
        self.out.flush()

    def message(self, text):
        self.end()
        self.out.write(text + "\n")
        self.out.flush()

    def end(self):
        if self._shown:
            self.out.write("\n")
            self.out.flush()
            self._shown = False


class JsonView:
    """One JSON object per update on stdout (messages go to stderr)."""

    def __init__(self, out=None):
        self.out = out or sys.stdout

    def on_info(self, info):
        pass

    def update(self, u):
        self.out.write(json.dumps(u) + "\n")
        self.out.flush()

    def message(self, text):
        print(text, file=sys.stderr)

    def end(self):
        pass


class _Feed:
    """Bytes from the board -> lines -> views."""

    def __init__(self, views):
        self.views = views
        self.partial = b""
        self.n = 0
        self.done = None
        self.errors = []
        self.info = {}
        self.gyro = []   # (update key, GyroHeading) for the rates the INFO line announces

    def __call__(self, data):
        self.partial += data
        while b"\n" in self.partial:
            line, self.partial = self.partial.split(b"\n", 1)
            self.line(line.decode("utf-8", "replace").rstrip("\r"))

    def line(self, line):
        p = parse_line(line)
        if p is None:
            if line.strip() and not line.startswith(("LIVE", "INFO")):
                for v in self.views:
                    v.message("board: " + line)  # a traceback or print of other code, as it is
            return
        if isinstance(p, dict):
            self.n += 1
            for key, g in self.gyro:
                p[key] = g.step(p)
            for v in self.views:
                v.update(p)
            return
        tag, fields, text = p
        if tag == "INFO" and text.startswith("live "):
            self.info = fields
            from dipcal.live.gyro import RAD_PER, GyroHeading
            self.gyro = [(key, GyroHeading(rate, fields[unit])) for key, rate, unit in (
                ("gyro_heading_deg", "w", "gyro_unit"), ("gyro_raw_heading_deg", "gyro_raw", "gyro_raw_unit"))
                if fields.get(unit) in RAD_PER]
            for v in self.views:
                v.on_info(fields)
        elif tag == "DONE":
            self.done = fields
        elif tag == "ERROR":
            self.errors.append(text)
            for v in self.views:
                v.message("board error: " + text)
        else:
            for v in self.views:
                v.message("%s: %s" % (tag.lower(), text))


def _code(hz, seconds, avg):
    return ("from dipcal_device import live\n"
            "live.run(hz=%d, seconds=%s, avg=%d)\n" % (hz, "None" if seconds is None else repr(float(seconds)), avg))


def stream(port, views, seconds=None, hz=15, avg=4):
    """Run the board's live stream until it ends (``seconds``) or Ctrl-C; returns the count."""
    from dipcal.board import Board
    feed = _Feed(views)
    interrupted = False
    with Board(port) as b:
        have = b.exec("try:\n import dipcal_device.live\n print(1)\nexcept ImportError as e:\n print(e)\n",
                      what="looking for dipcal_device.live").strip()
        if have != "1":
            raise DipcalError("the board cannot import dipcal_device.live (%s); run `dipcal install` first" % have)
        try:
            b.exec(_code(hz, seconds, avg), timeout=QUIET_S, what="the live stream", on_output=feed)
        except KeyboardInterrupt:
            interrupted = True
            for send, wait_s in ((b"q\n", 5), (b"\x03", 3)):  # the board's own stop, then Ctrl-C
                try:
                    b.t.serial.write(send)
                    b.t.follow(wait_s, feed)
                    break
                except KeyboardInterrupt:
                    continue
                except Exception:
                    break
    for v in views:
        v.end()
    if feed.n == 0 and feed.errors:
        raise DipcalError("; ".join(feed.errors))
    if interrupted:
        raise KeyboardInterrupt
    return feed.n
