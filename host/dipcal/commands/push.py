"""``dipcal push CALIB.json``: put a calibration on the board safely, then check it there.

1. The file is validated here; a corrupt or foreign file is refused before anything is written.
2. The board's sensor settings (the logger's ``dipcal_board.json``, else its log header) are
   compared with the calibration's; other ranges or units are refused with the reason.
3. The text is written to ``calibration.json.tmp``, read back and compared, validated on the
   board and only then renamed over ``calibration.json``: the previous calibration survives
   any failure (a cut cable, a full flash).
4. The board loads it with the device package and prints |f|, |m|, dip and heading.
"""

import argparse
import json
import os

from dipcal import files
from dipcal.errors import DipcalError
from dipcal_model import calfile, logfile
from dipcal_model.console import CHECK_PREFIX

DEFAULT_REMOTE = "calibration.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("calibration", metavar="CALIB.json")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--port", default="auto", help="serial port of the board (default: auto)")
    where.add_argument("--circuitpy", metavar="PATH", help="a CIRCUITPY drive to write to")
    p.add_argument("--remote", default=DEFAULT_REMOTE, help="file name on the board (default %(default)s)")
    p.add_argument("--no-check", action="store_true", help="skip the on-board self-check")


# Run on the board: its sensor settings and the state of dipcal_board.json (ok, missing or
# the reason it cannot be read), so a corrupt file is not mistaken for a missing one.
_SETTINGS_CODE = """import json
from dipcal_device import config, selfcheck
try:
    _d = config.load()
    _st = 'ok' if _d is not None else 'missing'
    _s = _d.get('settings') if _d is not None else selfcheck.board_settings()
except ValueError as _e:
    _st = 'unreadable: %s' % _e
    _s = None
print(selfcheck.PREFIX + json.dumps({'settings': _s, 'board_file': _st}))
"""


def board_file_problem(doc, where):
    """Why a parsed dipcal_board.json cannot be used, or None."""
    if not isinstance(doc, dict):
        return "%s: dipcal_board.json is not a JSON object" % where
    if not isinstance(doc.get("settings"), dict):
        return ("%s: dipcal_board.json has settings of type %s, not an object"
                % (where, type(doc.get("settings")).__name__))
    return None


def check_settings(cal, board_meta, where, say=print):
    """Refuse a calibration made under other sensor settings than the board's."""
    if board_meta is not None and not isinstance(board_meta, dict):
        raise DipcalError("%s: the board's sensor settings are a %s, not an object (dipcal_board.json "
                          "damaged?); delete dipcal_board.json on the board and run the logger again"
                          % (where, type(board_meta).__name__))
    if not cal.get("sensor"):
        say("warning: the calibration records no sensor settings (fitted from a log without "
            "them?): only the units can be checked against %s" % where)
    if not board_meta:
        say("warning: %s has no recorded sensor settings (no dipcal_board.json or log); "
            "cannot check ranges and units" % where)
        return
    errors, warnings = calfile.settings_mismatch(cal, calfile.sensor_from_meta(board_meta))
    for w in warnings:
        say("warning: " + w)
    if errors:
        raise DipcalError("refused: the calibration does not match the sensor settings on %s: %s; "
                          "record and fit again at these settings, or set the board back"
                          % (where, "; ".join(errors)))


def _check_lines(text):
    out = []
    for line in text.splitlines():
        if line.startswith(CHECK_PREFIX):
            try:
                out.append(json.loads(line[len(CHECK_PREFIX):]))
            except ValueError:
                out.append({"note": "unreadable answer from the board: %s" % line[len(CHECK_PREFIX):][:120]})
    return out


def describe_check(chk):
    """Human summary of the board's DIPCAL-CHECK record."""
    if "note" in chk:
        return "self-check: %s" % chk["note"]
    if "accel_norm" not in chk:
        return "self-check: %s loads on the board (fitted dip %.2f deg)" % (chk["file"], chk["inclination_deg"])
    lines = ["self-check on the board (%s, %s):" % (chk["file"], "ulab" if chk.get("ulab") else "pure Python"),
             "  |f| = %.4f   |m| = %.4f   (1.0 when calibrated)" % (chk["accel_norm"], chk["mag_norm"]),
             "  dip %.2f deg (fit %.2f, differs by %+.2f)" % (chk["dip_deg"], chk["inclination_deg"],
                                                           chk["dip_error_deg"]),
             "  heading %.1f deg, pitch %.1f deg, roll %.1f deg" % (chk["heading_deg"], chk["pitch_deg"],
                                                                   chk["roll_deg"])]
    for e in chk.get("settings_errors", []):
        lines.append("  warning: " + e)
    return "\n".join(lines)


def push_circuitpy(cal, text, drive, remote, say=print):
    if not os.path.isdir(drive):
        raise DipcalError("%s is not a folder; give the mounted CIRCUITPY drive" % drive)
    meta = {}
    board_file = os.path.join(drive, "dipcal_board.json")
    log_file = os.path.join(drive, "dipcal_log.csv")
    if os.path.exists(board_file):
        try:
            with open(board_file, encoding="utf-8") as fh:
                doc = json.load(fh)
            why = board_file_problem(doc, drive)
        except (OSError, ValueError, RecursionError) as e:
            why = "%s (%s)" % (board_file, e.__class__.__name__)
        if why:
            raise DipcalError("%s is not a readable dipcal board file (%s); delete it and run the "
                              "logger again" % (board_file, why))
        meta = doc["settings"]
    elif os.path.exists(log_file):
        try:
            with open(log_file) as fh:
                meta = logfile.parse_meta(fh, log_file)
        except ValueError:
            meta = {}
    check_settings(cal, meta, drive, say)
    dst = os.path.join(drive, remote)
    files.write_atomic(dst, text, durable=True,
                       hint="; it is untouched (is the drive read-only because boot.py "
                            "remounted it for the board?)")
    say("pushed %s (%d bytes)" % (dst, len(text)))
    say("self-check: on the board run `from dipcal_device import selfcheck; selfcheck.run_board()`")


def push_board(b, cal, text, remote, source, check=True, say=print):
    out = b.exec(_SETTINGS_CODE, what="reading the board's sensor settings")
    recs = _check_lines(out)
    rec = recs[0] if recs else {}
    state = str(rec.get("board_file", "ok"))
    if state.startswith("unreadable"):
        raise DipcalError("%s: dipcal_board.json on the board is %s; nothing was written. Delete it "
                          "(mpremote rm :dipcal_board.json) and run the logger again"
                          % (b.port, state))
    meta = rec.get("settings") or {}
    if state == "ok" and not isinstance(rec.get("settings"), dict):
        raise DipcalError("%s: dipcal_board.json on the board has settings of type %s, not an object; "
                          "nothing was written. Delete it and run the logger again"
                          % (b.port, type(rec.get("settings")).__name__))
    check_settings(cal, meta, b.port, say)
    tmp = remote + ".tmp"
    b.write_file(tmp, text, what="writing %s (the previous %s is untouched)" % (tmp, remote))
    back = b.read_file(tmp, what="reading back %s (the previous %s is untouched)" % (tmp, remote))
    if back != text:
        b.exec("import os\ntry:\n os.remove(%r)\nexcept OSError:\n pass\n" % tmp, what="cleaning up")
        raise DipcalError("read-back of %s on the board differs from what was sent (flash full?); "
                          "the previous %s is untouched" % (tmp, remote))
    b.exec("from dipcal_device import store\nstore.commit(%r, %r)" % (tmp, remote),
           what="installing %s on the board" % remote)
    say("pushed %s to %s:%s (%d bytes, read back and verified)" % (source, b.port, remote, len(text)))
    if not check:
        return None
    # the check runs after a soft reset, as the user's program will: on a fresh heap (the file
    # transfers above fragment it; a Rev2 board's unfrozen bmi270 wants one 8 KB block)
    b.reset("the soft reset before the on-board self-check")
    out = b.exec("from dipcal_device import selfcheck\nselfcheck.run_board(%r)" % remote,
                 timeout=30, what="the on-board self-check")
    recs = _check_lines(out)
    for rec in recs:
        say(describe_check(rec))
    return recs[-1] if recs else None


def board_text(cal, source):
    """The bytes that go to the board: the calibration without host-only records."""
    text = calfile.dumps(calfile.validate(calfile.board_copy(cal), source)).encode("utf-8")
    if len(text) > calfile.BOARD_MAX_BYTES:
        raise DipcalError("%s: %d bytes even without the solver's records; a board calibration is "
                          "at most %d (extra keys in accel/mag/R?)" % (source, len(text), calfile.BOARD_MAX_BYTES))
    return text


def run(args: argparse.Namespace) -> None:
    cal = files.read_calibration(args.calibration)      # refuses before anything is written
    if not args.remote.endswith(".json") or "/" in args.remote.strip("./"):
        raise DipcalError("--remote %s: give a file name ending in .json in the board's top folder "
                          "(default calibration.json)" % args.remote)
    text = board_text(cal, args.calibration)
    if args.circuitpy:
        push_circuitpy(cal, text, args.circuitpy, args.remote)
        return 0
    from dipcal.board import Board
    with Board(args.port) as b:
        try:
            push_board(b, cal, text, args.remote, args.calibration, not args.no_check)
        except DipcalError as e:
            if "No module named" in str(e) or "no module named" in str(e):
                raise DipcalError("the board lacks the dipcal device package; run `dipcal install` first")
            raise
    return 0
