"""The moves file of a session (the gyro samples between poses, ``dipcal-moves 1``,
docs/formats.md): its room on flash, pairing with its log (a session id in both headers),
continuing it with its log, its header and row format.  Imported by dipcal_device.logopen
only while a session that logs moves starts.

Example (what logopen does)::

    from dipcal_device import logmoves
    name, f, nbytes, budget, session, head, move_fmt = logmoves.open_moves(sess, writer, path, None, room)
"""

import sys

try:
    import os
except ImportError:  # pragma: no cover
    import uos as os

from dipcal_model import logfile
from dipcal_device import logfiles
from dipcal_device.fs import exists as _exists, size as _size

try:
    from dipcal_device import __version__ as _VERSION
except ImportError:  # pragma: no cover
    _VERSION = "?"

# A moves file smaller than this holds no useful move (one 2 s hand move polled at 50 Hz
# is about 3.6 KB): below it the flash is left to the log.
MOVES_MIN_BYTES = 4096


def _g(x):
    return "%.6g" % x


def _base(path):
    return path[path.rfind("/") + 1:]


def prepare_moves(s, w, session):
    """The moves file's header (``dipcal-moves 1``, docs/formats.md) and row format."""
    sm = s.sensor.meta
    unit = sm.get("gyro_unit", "dps")
    m = {"log": _base(w.path), "session": session, "sensor": sm.get("sensor", "?"),
         "gyro_unit": unit, "sample_ms": s.sample_ms,
         "logger": "dipcal_device %s on %s" % (_VERSION, sys.implementation.name)}
    if s.gyro_fifo:   # every sample the chip made, drained from its FIFO at each step
        m["gyro_source"] = logfile.GYRO_SOURCES[0]
        m["gyro_odr_hz"] = _g(s.sensor.gyro_fifo_hz)
    else:             # one sample per logger step
        m["gyro_source"] = logfile.GYRO_SOURCES[1]
        m["gyro_odr_hz"] = _g(1000.0 / s.sample_ms)
    sens = sm.get("gyro_sensitivity_mdps_lsb")
    if unit == "counts" and sens:
        m["gyro_sensitivity_dps"] = _g(sens * 0.001)
    head = logfile.header_text(m, logfile.MOVES_COLUMNS, logfile.MOVES_MARKER, logfile.MOVES_VERSION)
    return head, logfile.format_row(["%d", "%d", "%.6g", "%.6g", "%.6g"])


def _session_id():
    """8 hex digits naming this session in its log and moves file (they pair by it)."""
    try:
        b = os.urandom(4)
    except (AttributeError, NotImplementedError, OSError):
        import time
        t = time.ticks_ms() if hasattr(time, "ticks_ms") else int(time.time() * 1000)
        b = bytes([(t >> 0) & 255, (t >> 8) & 255, (t >> 16) & 255, (t >> 24) & 255])
    return "%02x%02x%02x%02x" % (b[0], b[1], b[2], b[3])


def _session_of(path):
    """The ``session`` of the file's header, or None."""
    try:
        with open(path) as fh:
            for line in fh:
                if not line.startswith("#"):
                    break
                if line.startswith("# session:"):
                    return line[10:].strip()
    except OSError:
        pass
    return None


def open_moves(s, w, path, log_meta, room):
    """The moves of session ``s`` (None when they cannot be logged): (name for the log's
    header, file or None when only streamed, bytes in it, its byte budget, session id,
    header text to stream or None, row format).  A new file gets its header here.  ``path`` None: no file (streaming); ``log_meta`` the header of
    the log continued (None: a new log); ``room`` the flash left after the log's need and
    reserve (None: unknown)."""
    name = logfile.moves_path(_base(w.path))
    if log_meta is None:
        session = _session_id()
    else:
        session = log_meta.get("session")
        if "moves" not in log_meta or not session:
            s.say("INFO", "%s was logged without moves: this session logs none (a new log "
                          "logs them)" % w.path)
            return None
    head, fmt = prepare_moves(s, w, session)
    if path is None:
        return name, None, 0, 0, session, head, fmt
    budget = s.moves_max_bytes
    if room is not None and room < budget:
        budget = room
    if budget < MOVES_MIN_BYTES:
        stream = w.out == "both"
        s.say("INFO", "no room on flash for the moves file (%d bytes left after the log and its "
                      "reserve, %d needed): moves %s" % (max(0, budget), MOVES_MIN_BYTES,
                                                        "only streamed" if stream else "not logged"))
        return (name, None, 0, 0, session, head, fmt) if stream else None
    mp = logfile.moves_path(path)
    try:
        if log_meta is not None and _exists(mp) and _session_of(mp) == session:
            # continued like its log: the header is not streamed again
            return name, open(mp, "a"), _size(mp), budget, session, None, fmt
        if _exists(mp):   # not this log's (its log was continued elsewhere, or is gone)
            s.say("INFO", "%s belongs to another session: kept as %s" % (mp, logfiles.keep_orphan(mp)))
        f = open(mp, "w")
        f.write(head)
        f.flush()
        return name, f, len(head), budget, session, head, fmt
    except OSError as e:
        s.say("WARN", "cannot write %s (%s); moves not saved on flash" % (mp, e))
        return (name, None, 0, 0, session, head, fmt) if w.out == "both" else None
