"""``dipcal record -o LOG.csv``: run the logger on the board and save its poses as they come.

The board's logger (``dipcal_device.main_log``) prompts for each orientation; its lines
are streamed here as they are printed: prompts and a progress bar on the terminal, log
lines into LOG.csv (flushed at each pose), the gyro moves between poses (``MOVE`` lines)
into LOG_moves.csv (``logfile.moves_path``) beside it.  Ctrl-C stops the board's session
and keeps every pose taken.  The board also keeps its own copy in ``dipcal_log.csv`` (and
``dipcal_log_moves.csv``, up to its flash budget).
"""

import argparse
import os
import sys

from dipcal import files
from dipcal.errors import DipcalError
from dipcal_model import console, logfile

# Longest silence allowed from the board: the logger prints at least every 20 s.
QUIET_S = 60.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, help="log file to write (CSV, dipcal-log 1)")
    p.add_argument("--port", default="auto", help="serial port of the board (default: auto)")
    p.add_argument("--plan", default="12", choices=("12", "24", "free"), help="pose plan (default 12)")
    p.add_argument("--scl", type=int, help="I2C SCL pin (default: the board's I2C bus 0 pins)")
    p.add_argument("--sda", type=int, help="I2C SDA pin")
    p.add_argument("--i2c-id", type=int, default=0, help="I2C bus number (default 0)")
    p.add_argument("--still-ms", type=int, default=None,
                   help="how long a pose must be still (ms; default: the logger's, 1000, or 2000 on the "
                        "Rev2, whose BMM150 is slower and noisier)")
    p.add_argument("--driver", choices=("dipcal", "bmi270", "lsm9ds1", "adafruit_lsm9ds1"), default=None,
                   help="default: the chip found (a BMI270 at 0x68: the Nano 33 BLE Sense Rev2, read with "
                        "micropython-lib's bmi270 + bmm150; else the LSM9DS1 with dipcal's own reader); "
                        "this forces one: dipcal (own LSM9DS1 reader), bmi270 (BMI270 + BMM150), or an "
                        "LSM9DS1 driver on the board (remembered for push's self-check)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")


class Recorder:
    """Turns the logger's console lines into a log file and a live display."""

    def __init__(self, out, tty=None, say=print, moves=None):
        self.out = out
        self.moves = moves      # the moves file being written (MOVE lines), or None
        self.move_lines = 0
        self.tty = sys.stdout.isatty() if tty is None else tty
        self.say = say
        self.partial = b""
        self.done = None
        self.poses = 0
        self.total = None
        self.remaining = ""
        self.errors = []
        self.log_lines = 0
        self._bar = False

    def feed(self, data):
        self.partial += data
        while b"\n" in self.partial:
            line, self.partial = self.partial.split(b"\n", 1)
            self.line(line.decode("utf-8", "replace").rstrip("\r"))

    def _clear_bar(self):
        if self._bar:
            sys.stdout.write("\r" + " " * 78 + "\r")
            self._bar = False

    def _show_bar(self):
        if not self.total:
            return
        width = 24
        done = min(self.poses, self.total)
        bar = "#" * (width * done // self.total) + "." * (width - width * done // self.total)
        text = "[%s] %d/%d poses" % (bar, done, self.total)
        if self.remaining:
            text += "  remaining: " + self.remaining
        if self.tty:
            sys.stdout.write("\r" + text[:78])
            sys.stdout.flush()
            self._bar = True
        else:
            self.say(text)

    def line(self, line):
        tag, text, fields = console.split(line)
        if tag == "LOG":
            self.out.write(text + "\n")
            self.out.flush()
            if self.moves is not None:
                self.moves.flush()
            self.log_lines += 1
            return
        if tag == "MOVE":
            if self.moves is not None:
                self.moves.write(text + "\n")
            self.move_lines += 1
            return
        if tag in ("RAW", "STATS", ""):
            return
        self._clear_bar()
        if tag == "PROMPT":
            self.say(">> " + text)
        elif tag == "POSE":
            self.poses += 1
        elif tag == "PROGRESS":
            self.poses = int(fields.get("done", self.poses))
            self.total = int(fields.get("total", 0)) or self.total
            rem = fields.get("remaining", "")
            self.remaining = "" if rem in ("", "-", "none") else rem
            self._show_bar()
        elif tag == "COVERAGE":
            if self.total is None:  # free mode: coverage is the progress
                self.say("coverage: %s/%s directions, largest gap %s deg"
                         % (fields.get("covered"), fields.get("total"), fields.get("gap_deg")))
        elif tag in ("WARN", "INFO"):
            self.say("%s: %s" % (tag.lower(), text))
        elif tag == "ERROR":
            self.errors.append(text)
            self.say("board error: " + text)
        elif tag == "DONE":
            self.done = fields
        else:
            self.say(line)  # a traceback or a print from other code: show it as it is


def stop_session(b, rec):
    """Ask the logger to stop (its `q` console command: it closes the log and prints DONE);
    Ctrl-C if it does not answer.  Either way every pose taken is kept."""
    for send, wait_s in ((b"q\n", 10), (b"\x03", 5)):
        try:
            b.t.serial.write(send)
            b.t.follow(wait_s, rec.feed)
            return
        except KeyboardInterrupt:
            continue
        except Exception:
            if rec.done is not None:
                return


def _session_code(args):
    kw = ["plan=%r" % args.plan, "out='both'", "i2c_id=%d" % args.i2c_id]
    if args.still_ms is not None:     # else the logger's default for the sensor it finds
        kw.append("still_ms=%d" % args.still_ms)
    if args.scl is not None or args.sda is not None:
        if args.scl is None or args.sda is None:
            raise DipcalError("give both --scl and --sda, or neither")
        kw += ["scl=%d" % args.scl, "sda=%d" % args.sda]
    if getattr(args, "driver", None) not in (None, "dipcal"):
        kw.append("sensor_kw={'driver': %r}" % args.driver)
    return ("from dipcal_device import main_log\n"
            "main_log.run(%s)\n" % ", ".join(kw))


def _count_poses(path):
    try:
        with open(path, encoding="utf-8") as fh:
            return len(logfile.parse(fh, path).rows)
    except (ValueError, OSError):
        return 0


def _save_moves(tmp, path, rec, n):
    """The moves file beside the saved log: the MOVE lines received (one header and rows),
    or, when the board sent none, no file (one left by the log replaced with --force goes:
    it was that log's).  Returns what to say about it."""
    if rec.move_lines > 1:
        try:
            os.replace(tmp, path)
        except OSError as e:
            raise DipcalError("cannot save %s (%s); the moves are in %s" % (path, e.strerror or e, tmp))
        return "; moves: %s (%d lines)" % (path, rec.move_lines)
    _remove(tmp)
    if os.path.exists(path):
        _remove(path)
    return ""


def _remove(path):
    try:
        os.remove(path)
    except OSError:
        pass


def run(args: argparse.Namespace) -> None:
    files.check_output(args.output, force=args.force, what="log")
    moves_out = logfile.moves_path(args.output)
    files.check_output(moves_out, force=args.force, what="moves")
    code = _session_code(args)
    from dipcal.board import Board
    interrupted = False
    lost = None
    rec = None
    tmp = args.output + ".part"
    tmp_moves = moves_out + ".part"
    try:
        with Board(args.port) as b:
            have = b.exec("try:\n import dipcal_device.main_log\n print(1)\nexcept ImportError as e:\n print(e)\n",
                          what="looking for the logger").strip()
            if have != "1":
                raise DipcalError("the board cannot import the logger (%s); run `dipcal install` first"
                                  % have)
            try:
                out = open(tmp, "w", encoding="utf-8")
                moves = open(tmp_moves, "w", encoding="utf-8")
            except OSError as e:
                raise DipcalError("cannot write %s (%s)" % (e.filename, e.strerror or e))
            with out, moves:
                rec = Recorder(out, moves=moves)
                try:
                    print("recording on %s (plan %s); Ctrl-C stops and keeps the poses taken"
                          % (b.port, args.plan))
                    b.exec(code, timeout=QUIET_S, what="the logging session", on_output=rec.feed)
                except KeyboardInterrupt:
                    interrupted = True
                    rec._clear_bar()
                    print("stopping the board's session...")
                    stop_session(b, rec)
                except DipcalError as e:
                    lost = e  # keep what came before the port went away
                rec._clear_bar()
    except KeyboardInterrupt:
        interrupted = True    # Ctrl-C while the session started or while the port closed
    if rec is None:
        rec = Recorder(None)
    # The one output rule: OUTPUT is replaced only by a log with at least one pose.
    n = _count_poses(tmp) if rec.log_lines else 0
    if n == 0:
        _remove(tmp)
        _remove(tmp_moves)
        kept = "%s is unchanged" % args.output if os.path.exists(args.output) else "nothing saved"
        if interrupted:
            print("stopped before the first pose; %s" % kept)
            return 130
        if lost is not None:
            raise DipcalError("%s; no pose had arrived, %s" % (lost, kept))
        why = "; ".join(rec.errors) or ("the session ended before the log header" if not rec.log_lines
                                        else "the session ended before the first pose")
        raise DipcalError("no pose received from the board (%s); %s; hold the board still in each "
                          "orientation for a second" % (why, kept))
    try:
        os.replace(tmp, args.output)
    except OSError as e:
        raise DipcalError("cannot save %s (%s); the poses are in %s" % (args.output, e.strerror or e, tmp))
    said = _save_moves(tmp_moves, moves_out, rec, n)
    if lost is not None:
        raise DipcalError("%s; the %d poses received are saved in %s%s (the board also keeps "
                          "dipcal_log.csv: `dipcal pull`)" % (lost, n, args.output, said))
    reason = (rec.done or {}).get("reason", "interrupted")
    print("saved %s: %d poses (%s)%s" % (args.output, n, reason, said))
    return 130 if interrupted else 0
