"""Opening the logger's output: room on flash, an old log kept aside, continuing one
(dipcal_device.logappend), and a filesystem the code cannot write (CircuitPython's
default): ``out='auto'|'both'`` then streams, ``'file'`` gets ERROR and OSError; the
log's header text and row formats.  Imported by ``LogWriter.open`` (dipcal_device.logio)
only while a session starts: it decides, the writer keeps what it returns.

Example (what LogWriter.open does)::

    from dipcal_device import logopen
    out, f, nbytes, raw_f, pose_id, moves = logopen.open_log(sess, writer)
    head, row_fmt, raw_fmt, raw_head = logopen.prepare(sess, writer)
"""

import sys

from dipcal_model import logfile
from dipcal_device import logfiles
from dipcal_device.fs import exists as _exists, size as _size

try:
    from dipcal_device import __version__ as _VERSION
except ImportError:  # pragma: no cover
    _VERSION = "?"


def _g(x):
    return "%.6g" % x


def header_meta(s):
    """The metadata block of the log: sensor settings, plan, thresholds, versions."""
    m = {}
    sm = s.sensor.meta
    for key in sm:
        m[key] = sm[key]
    d = s.det
    m["plan"] = s.plan.name
    m["still_ms"] = s.still_ms
    m["sample_ms"] = s.sample_ms
    m["window_n"] = s.window_n
    m["min_angle_deg"] = s.min_angle_deg
    m["tolerance"] = s.tolerance
    m["still_accel_sd_max"] = _g(d.sd_max[0])
    m["still_mag_sd_max"] = _g(d.sd_max[1])
    if s.has_gyro:
        m["still_gyro_sd_max"] = _g(d.sd_max[2])
        m["still_gyro_rate_max"] = _g(d.rate_max)
    m["noise_accel"] = _g(s.sensor.noise["accel"])
    m["noise_mag"] = _g(s.sensor.noise["mag"])
    m["logger"] = "dipcal_device %s on %s" % (_VERSION, sys.implementation.name)
    for key in s.meta:
        m[key] = s.meta[key]
    return m


def prepare(s, w):
    """The header text of the log of session ``s``, and the writer ``w``'s row formats
    and raw-log header: (head, row format, raw row format, raw head or None).  A row
    format ``% tuple(values)`` is ``logfile.format_row(values)``, made once here: the
    session's heap keeps no format module."""
    k = w.k
    row_fmt = logfile.format_row(["%d", "%d", "%s", "%d"] + ["%.6g"] * (2 * k))
    raw_fmt = logfile.format_row(["%d", "%d"] + ["%.6g"] * k)
    raw_head = None
    if w.raw_path:
        m = header_meta(s)
        m["kind"] = "raw samples of the pose windows"
        raw_head = logfile.header_text(m, ["t_ms", "pose"] + w.columns[4:4 + k])
    m = header_meta(s)
    if w.moves_name:
        m["moves"] = w.moves_name
        m["session"] = w.session
    return logfile.header_text(m, w.columns), row_fmt, raw_fmt, raw_head


def _open_moves(s, w, path, log_meta, room):
    """logmoves.open_moves, imported for the call only when the session logs moves (a
    session without them opens as before, in as little heap)."""
    if not s.moves:
        return None
    import dipcal_device
    names = ("dipcal_device.logmoves",)
    had = dipcal_device.loaded(names)
    from dipcal_device import logmoves
    try:
        return logmoves.open_moves(s, w, path, log_meta, room)
    finally:
        dipcal_device.unload(names, had)


def estimate_bytes(s, w):
    per_pose = 11 * len(w.columns) + 8
    if w.raw_path:
        per_pose += s.window_n * (11 * (w.k + 2) + 2)
    return 2048 + s.max_poses * per_pose


def open_log(s, w):
    """Check the room on flash and open the log of session ``s`` (and its raw log and moves
    file) for the writer ``w``: returns its (out, file, bytes in the file, raw file, last
    pose number, moves: see logmoves.open_moves); out 'serial' streams instead.  OSError, after an
    ERROR line, when out='file' cannot write."""
    if w.out == "serial":
        return "serial", None, 0, None, 0, _open_moves(s, w, None, None, None)
    path = w.path
    need = estimate_bytes(s, w)
    if need > w.max_bytes:
        need = w.max_bytes
    free = logfiles.free_bytes(path, s.statvfs)
    if free is not None and free < need + s.reserve_bytes:
        msg = ("flash nearly full: %d bytes free, this session needs up to %d (+%d reserve); "
               "delete old logs (%s) or stream over serial (out='serial')"
               % (free, need, s.reserve_bytes, logfiles.old_name(path)))
        if w.out in ("auto", "both"):  # the stream carries the log anyway
            s.say("WARN", msg + "; streaming instead")
            return "serial", None, 0, None, 0, _open_moves(s, w, None, None, None)
        s.say("ERROR", msg)
        raise OSError(msg)
    pose_id = None
    log_meta = None
    try:
        if s.append and _exists(path):
            pose_id, log_meta = _continue(s, w)
        elif _exists(path) or _exists(logfile.moves_path(path)):
            _keep_previous(s, path)
        f = open(path, "a" if pose_id is not None else "w")
    except OSError as e:
        return _open_failed(s, w, e)
    raw_f = None
    if w.raw_path:
        try:
            raw_f = open(w.raw_path, "a" if (pose_id is not None and _exists(w.raw_path)) else "w")
        except OSError as e:
            s.say("WARN", "cannot write %s (%s); raw samples not saved" % (w.raw_path, e))
    room = None if free is None else free - need - s.reserve_bytes
    moves = _open_moves(s, w, path, log_meta, room)
    if pose_id is None:
        return w.out, f, 0, raw_f, 0, moves
    return w.out, f, _size(path), raw_f, pose_id, moves


def _continue(s, w):
    """logappend.load_existing, imported for the call only (most sessions never append):
    the last pose number of the log continued and its header (None, None when a new log
    was started)."""
    import dipcal_device
    names = ("dipcal_device.logappend",)
    had = dipcal_device.loaded(names)
    from dipcal_device import logappend
    try:
        pose_id, log_meta = logappend.load_existing(w.path, w.columns, header_meta(s), s.poses)
    except ValueError as e:  # another sensor setting, other columns, no usable pose
        s.say("WARN", "%s; starting a new log" % e)
        s.poses.reset()
        _keep_previous(s, w.path)
        return None, None
    finally:
        dipcal_device.unload(names, had)
    s.say("INFO", "continuing %s: %d poses already" % (w.path, s.poses.n))
    return pose_id, log_meta


def _keep_previous(s, path):
    old = logfiles.keep_previous(path)
    if old:
        s.say("INFO", "previous log kept as %s" % old)


def _open_failed(s, w, e):
    s.poses.reset()
    if w.out in ("auto", "both"):  # the stream carries the log anyway
        s.say("WARN", "cannot write %s (%s): the drive is read-only to code (CircuitPython "
                      "without a boot.py remount); streaming over serial instead" % (w.path, e))
        return "serial", None, 0, None, 0, _open_moves(s, w, None, None, None)
    msg = "cannot write %s: %s" % (w.path, e)
    s.say("ERROR", msg)
    raise OSError(msg)
