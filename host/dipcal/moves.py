"""The gyro moves of a pose session: ``NAME_moves.csv`` beside the log (issue 15).

Format ``dipcal-moves 1`` (``dipcal_model.logfile`` MOVES_*; docs/formats.md)::

    # dipcal-moves 1
    # log: dipcal_log.csv
    # gyro_unit: dps                (dps | rad/s | counts, with # gyro_sensitivity_dps:)
    # gyro_odr_hz: 119
    # gyro_source: fifo             (fifo | poll)
    t_ms,move,gx,gy,gz
    1840,1,0.123,-2.301,0.702

Move k holds the raw gyro samples read after the pose row ``pose = k`` up to the step at
which the next pose row was logged.  ``read`` gives every sample a time:

* ``fifo``: the samples of one drain share its t_ms.  They were made 1/ODR apart, so each
  move's samples are numbered and put on one line ``t = a_move + s / ODR`` with the ODR
  fitted to all drains of the session (each drain's newest sample at or before its t_ms);
  the chip's ODR is only nominal (a percent off is common) and a wrong dt is a wrong gyro
  scale.  The fitted ODR is reported (``odr_fit_hz``, a note).
* ``poll``: one sample per logger step, at its t_ms.

Counts become dps with ``gyro_sensitivity_dps``.  A move that ends with ``# move k
truncated``, or has a line that cannot be read, or whose times run backwards, is dropped
with a note; anything else unreadable refuses the file with ``file:line: reason`` and the fix.

Example::

    from dipcal import moves
    path = moves.find("poses.csv", log_meta)      # None when the log has no moves file
    mv = moves.read(path, log_name="poses.csv")
    mv.t_s, mv.move, mv.y, mv.unit, mv.odr_fit_hz, mv.notes
"""

import math
import os

import numpy as np

from dipcal.errors import DipcalError
from dipcal_model import logfile

MIN_DRAINS_FOR_ODR = 20       # the ODR is fitted from at least 20 drains with 2+ samples between them
ODR_TOLERANCE = 0.05          # a fitted ODR more than 5 % from the stated one is refused


class Moves:
    """The samples of a moves file: ``t_s`` (N,) seconds on the log's clock, ``move`` (N,)
    int, ``y`` (N, 3) raw gyro in ``unit`` (dps or rad/s), ``meta`` (dict), ``source``
    (fifo | poll), ``odr_hz`` (stated), ``odr_fit_hz`` (fitted, fifo) , ``dropped`` ({move:
    reason}), ``notes`` (one line each), ``path``, ``lines`` (N,) source line per sample."""

    def __init__(self, path):
        self.path = path
        self.meta = {}
        self.notes = []
        self.dropped = {}
        self.unit = None
        self.source = None
        self.odr_hz = None
        self.odr_fit_hz = None
        self.sensitivity_dps = None
        self.t_s = np.zeros(0)
        self.move = np.zeros(0, np.int64)
        self.y = np.zeros((0, 3))
        self.lines = np.zeros(0, np.int64)

    def moves(self):
        """The move numbers present, in order."""
        return np.unique(self.move)

    def samples(self, k):
        """(t_s, y) of move k."""
        m = self.move == k
        return self.t_s[m], self.y[m]


def find(log_path, meta=None):
    """The moves file of a log: ``logfile.moves_path`` beside it (where ``dipcal record`` and
    ``dipcal pull`` save it), else the file its ``# moves:`` line names, beside it; None when
    there is none (``missing_text`` says why)."""
    meta = meta or {}
    cands = [logfile.moves_path(log_path)]
    named = meta.get("moves")
    if named:
        cands.append(os.path.join(os.path.dirname(log_path), os.path.basename(str(named))))
    for path in cands:
        if os.path.isfile(path):
            return path
    return None


def missing_text(log_path, meta=None):
    """Why a log has no moves file, and how to get one."""
    meta = meta or {}
    name = os.path.basename(logfile.moves_path(log_path))
    if meta.get("moves"):
        return ("%s names its moves file %s in its header, but neither that nor %s is beside it: copy it "
                "there (dipcal pull and dipcal record save it beside the log)"
                % (os.path.basename(log_path), meta["moves"], name))
    return ("%s has no moves file (%s): the gyroscope is calibrated from the raw gyro samples of the moves "
            "between poses; record with a logger that writes them (docs/gyro.md)" % (os.path.basename(log_path), name))


def _fail(path, line, why):
    raise DipcalError("%s:%d: %s" % (path, line, why))


def read(path, log_name=None, session=None):
    """Read a moves file (see the module's docstring); DipcalError for a file that cannot be used,
    or that is another session's than ``session`` (the log's ``# session:``, when both have one)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise DipcalError("%s: cannot read (%s)" % (path, e.strerror or e))
    if b"\x00" in data:
        raise DipcalError("%s: binary data (NUL bytes), not a moves file; it is CSV text the logger writes" % path)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data.count(b"\n", 0, e.start) + 1
        _fail(path, line, "not UTF-8 text (byte 0x%02x); a moves file is CSV text" % data[e.start])
    mv = Moves(path)
    log = logfile.Log(path)
    header = None
    version_seen = False
    rows, lines, bad = [], [], {}
    truncated = set()
    all_lines = text.splitlines()
    last_line = len(all_lines)
    for ln, raw in enumerate(all_lines, 1):
        s = raw.strip().lstrip("\ufeff")
        if not s:
            continue
        if s.startswith("#"):
            body = s[1:].strip()
            if body.startswith(logfile.MOVES_MARKER):
                rest = body[len(logfile.MOVES_MARKER):].strip().lstrip(":").strip()
                try:
                    ver = int(rest)
                except ValueError:
                    _fail(path, ln, "cannot read the format version in %r; the first line is '# %s %d'"
                          % (s, logfile.MOVES_MARKER, logfile.MOVES_VERSION))
                if ver != logfile.MOVES_VERSION:
                    _fail(path, ln, "moves format version %d; this dipcal reads version %d%s"
                          % (ver, logfile.MOVES_VERSION, " (upgrade dipcal)" if ver > logfile.MOVES_VERSION else ""))
                version_seen = True
                continue
            words = body.split()
            if len(words) == 3 and words[0] == "move" and words[2] == "truncated":
                try:
                    truncated.add(int(words[1]))
                except ValueError:
                    _fail(path, ln, "cannot read the move number in %r" % s)
                continue
            if header is None:
                try:
                    logfile.meta_line(log, s, ln)
                except ValueError as e:
                    raise DipcalError(str(e))
            continue
        if not version_seen:
            _fail(path, ln, "not a dipcal moves file: no '# %s %d' line before the data; it is the "
                  "NAME_moves.csv the logger writes beside NAME.csv" % (logfile.MOVES_MARKER, logfile.MOVES_VERSION))
        fields = logfile.split_fields(s)
        if header is None:
            names = [f.strip().lower() for f in fields]
            if tuple(names) != logfile.MOVES_COLUMNS:
                _fail(path, ln, "header is %s; a moves file's header is %s"
                      % (",".join(names), ",".join(logfile.MOVES_COLUMNS)))
            header = names
            continue
        vals = [logfile.to_float(f) for f in fields] if len(fields) == 5 else None
        if vals is None or None in vals:
            # the move this line belongs to (when its move field reads) is dropped
            k = logfile.to_float(fields[1]) if len(fields) > 1 else None
            why = ("expected 5 fields, got %d" % len(fields)) if len(fields) != 5 else "a field is not a finite number"
            if ln == last_line and not (text.endswith("\n") or text.endswith("\r")):
                why = "last line has no end of line (power cut while logging?)"
            if k is not None and k == int(k):
                bad.setdefault(int(k), "%s:%d: %s" % (path, ln, why))
                continue
            _fail(path, ln, "%s (%s); fix or remove the line" % (why, s[:60]))
        if vals[1] != int(vals[1]) or vals[1] < 0:
            _fail(path, ln, "move is %r; a move number is a whole number (the pose it starts from)" % fields[1])
        rows.append(vals)
        lines.append(ln)
    if not version_seen:
        raise DipcalError("%s: not a dipcal moves file: no '# %s %d' line" % (path, logfile.MOVES_MARKER,
                                                                             logfile.MOVES_VERSION))
    if header is None:
        raise DipcalError("%s: no header line %s; the file is cut short" % (path, ",".join(logfile.MOVES_COLUMNS)))
    meta = log.meta
    mv.meta = dict(meta)
    ml = log.meta_lines
    if session is not None and meta.get("session") is not None and str(meta["session"]) != str(session):
        _fail(path, ml.get("session", 1), "is session %s's, but %s is session %s's; give each log its own moves "
              "file" % (meta["session"], os.path.basename(log_name or "the log"), session))
    unit = meta.get("gyro_unit")
    if unit is None:
        raise DipcalError("%s: no '# gyro_unit:' line (dps, rad/s or counts); add it as the logger writes it" % path)
    src = meta.get("gyro_source")
    if src not in logfile.GYRO_SOURCES:
        _fail(path, ml.get("gyro_source", 1), "gyro_source is %r, not one of %s; add '# gyro_source: fifo' (every "
              "sample of the chip) or 'poll' (one per logger step)" % (src, ", ".join(logfile.GYRO_SOURCES)))
    odr = logfile.meta_number(meta.get("gyro_odr_hz", ""))
    if odr is None:
        _fail(path, ml.get("gyro_odr_hz", 1), "gyro_odr_hz is %r, not a positive number; add '# gyro_odr_hz: 119' "
              "(the rate of the samples)" % meta.get("gyro_odr_hz"))
    mv.source, mv.odr_hz = src, float(odr)
    scale = 1.0
    if unit == "counts":
        sens = logfile.meta_number(meta.get("gyro_sensitivity_dps", ""))
        if sens is None:
            _fail(path, ml.get("gyro_sensitivity_dps", ml.get("gyro_unit", 1)),
                  "gyro_unit is counts but gyro_sensitivity_dps is %r; add '# gyro_sensitivity_dps: 0.00875' (dps "
                  "per count, the LSM9DS1's at 245 dps)" % meta.get("gyro_sensitivity_dps"))
        mv.sensitivity_dps = float(sens)
        scale, unit = float(sens), "dps"
    mv.unit = unit
    arr = np.array(rows, float).reshape(-1, 5)
    ln = np.array(lines, np.int64)
    for k in sorted(truncated):
        mv.dropped[k] = "truncated by the logger's byte budget"
    for k, why in bad.items():
        mv.dropped.setdefault(k, why)
    # times must not run backwards within a move; moves come in order
    keep = ~np.isin(arr[:, 1], list(mv.dropped))
    for k in np.unique(arr[keep, 1]).astype(np.int64):
        m = keep & (arr[:, 1] == k)
        t = arr[m, 0]
        back = np.flatnonzero(np.diff(t) < 0)
        if len(back):
            mv.dropped[int(k)] = "%s:%d: t_ms %g is before the line above (%g)" % (
                path, int(ln[m][back[0] + 1]), t[back[0] + 1], t[back[0]])
    for k in sorted(mv.dropped):
        mv.notes.append("%s: move %d dropped: %s" % (os.path.basename(path), k, mv.dropped[k]))
    keep = ~np.isin(arr[:, 1], list(mv.dropped))
    arr, ln = arr[keep], ln[keep]
    mv.move = arr[:, 1].astype(np.int64)
    mv.y = arr[:, 2:5] * scale
    mv.lines = ln
    if src == "fifo":
        mv.t_s, mv.odr_fit_hz, note = fifo_times(arr[:, 0], mv.move, mv.odr_hz, path)
        if note:
            mv.notes.append(note)
    else:
        mv.t_s = arr[:, 0] * 1e-3
    return mv


def fifo_times(t_ms, move, odr_hz, path="moves"):
    """Sample times (s) of FIFO drains: within each move the samples are numbered s = 0, 1,
    ... and placed on ``a_move + s / ODR``, the ODR fitted by least squares to the drains'
    (newest sample, t_ms) over the whole session with one intercept per move.  Returns
    (t_s, fitted ODR or None, a note)."""
    t_ms = np.asarray(t_ms, float)
    out = np.zeros(len(t_ms))
    per = []                       # (move rows, sample numbers, drain ends)
    for k in np.unique(move):
        idx = np.flatnonzero(move == k)
        s = np.arange(len(idx), dtype=float)
        t = t_ms[idx]
        last = np.flatnonzero(np.r_[np.diff(t) > 0, True])      # the newest sample of each drain
        per.append((idx, s, last, t))
    # slope (ms per sample) common to every move, intercept per move: centre within moves
    sx = sxy = 0.0
    drains = 0
    for idx, s, last, t in per:
        if len(last) >= 2:
            xs, ts = s[last], t[last]
            xs, ts = xs - xs.mean(), ts - ts.mean()
            sx += float(xs @ xs)
            sxy += float(xs @ ts)
            drains += len(last)
    stated = 1000.0 / odr_hz
    fitted = None
    note = None
    if drains >= MIN_DRAINS_FOR_ODR and sx > 0:
        slope = sxy / sx
        fitted = 1000.0 / slope if slope > 0 else float("inf")
        if not abs(fitted / odr_hz - 1.0) <= ODR_TOLERANCE:
            raise DipcalError("%s: the drains' times give a gyro ODR of %.4g Hz, not the %.4g Hz its "
                              "gyro_odr_hz line states (more than %.0f %% off): samples were lost (FIFO "
                              "overruns) or the line is wrong; record again with the logger's FIFO"
                              % (path, fitted, odr_hz, 100 * ODR_TOLERANCE))
        note = ("%s: gyro ODR fitted from %d FIFO drains against the board's clock: %.4f Hz (stated %.4g Hz, "
                "%+.3f %%); the samples are spaced by the fitted rate"
                % (os.path.basename(path), drains, fitted, odr_hz, 100.0 * (fitted / odr_hz - 1.0)))
    else:
        slope = stated
        note = ("%s: too few FIFO drains (%d) to fit the gyro ODR; the stated %.4g Hz is used"
                % (os.path.basename(path), drains, odr_hz))
    for idx, s, last, t in per:
        # intercept: the drains' newest samples on the line, least squares
        a = float(np.mean(t[last] - slope * s[last]))
        out[idx] = (a + slope * s) * 1e-3
    return out, fitted, note


def text(t_ms, move, y, unit="dps", odr_hz=119, source="fifo", log_name="dipcal_log.csv", sensor="LSM9DS1",
         sensitivity_dps=None, truncated=(), digits=6):
    """A moves file's text (the format the board's logger writes): for simulated sessions and tests."""
    meta = {"log": log_name, "gyro_unit": unit, "gyro_odr_hz": odr_hz, "gyro_source": source, "sensor": sensor}
    if sensitivity_dps is not None:
        meta["gyro_sensitivity_dps"] = sensitivity_dps
    out = ["# %s %d\n" % (logfile.MOVES_MARKER, logfile.MOVES_VERSION)]
    out += ["# %s: %s\n" % (k, meta[k]) for k in ("log", "gyro_unit", "gyro_sensitivity_dps", "gyro_odr_hz",
                                                  "gyro_source", "sensor") if k in meta]
    out.append(",".join(logfile.MOVES_COLUMNS) + "\n")
    move = np.asarray(move, np.int64)
    fmt = "%." + str(digits) + "g"
    for i in range(len(move)):
        v = y[i]
        if unit == "counts":
            out.append("%d,%d,%d,%d,%d\n" % (int(t_ms[i]), move[i], int(round(v[0])), int(round(v[1])),
                                             int(round(v[2]))))
        else:
            out.append(("%d,%d," + fmt + "," + fmt + "," + fmt + "\n") % (int(t_ms[i]), move[i], v[0], v[1], v[2]))
        if move[i] in truncated and (i + 1 == len(move) or move[i + 1] != move[i]):
            out.append("# move %d truncated\n" % move[i])
    return "".join(out)
