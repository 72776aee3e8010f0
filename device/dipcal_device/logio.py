"""File and stream output of the logger: open (a new log, or continue one), write and
flush rows, raw samples, close.  Continuing a log reads it with dipcal_model.logfile,
the same reader the host uses (dipcal_device.logappend, imported only to append).  A filesystem the code cannot write (CircuitPython's
default) turns ``out='auto'|'both'`` into streaming; ``'file'`` gets ERROR and OSError.

Functions take the logger's Session (dipcal_device.logger), whose output state they keep.

Example (what Session.start does)::

    from dipcal_device import logio
    logio.open_log(sess)
    logio.write(sess, "t_ms,pose,...\\n")
"""

import sys

try:
    import os
except ImportError:  # pragma: no cover
    import uos as os

from dipcal_device import logfiles
from dipcal_device.fs import exists as _exists, size as _size

def streaming(s):
    return s.out in ("serial", "both")


def flush(f):
    f.flush()
    sync = getattr(os, "sync", None)
    if sync is not None and sys.implementation.name != "cpython":
        sync()


def write(s, text, raw=False, flush_now=True):
    """Write log text to the file (flushed unless told) and/or stream it."""
    f = s._raw_file if raw else s._file
    if f is not None:
        f.write(text)
        if flush_now:
            flush(f)
        s._bytes += len(text)
    if streaming(s):
        tag = "RAW " if raw else "LOG "
        start = 0
        while start < len(text):
            end = text.find("\n", start)
            if end < 0:
                end = len(text)
            s.printer(tag + text[start:end])
            start = end + 1


def write_raw(s, pid, t_end, n):
    """The pose window's samples, one row each, flushed once per pose (flash wear)."""
    if s._raw_file is None and not streaming(s):
        return
    if not s._raw_header:
        if s._raw_file is None or s._raw_file.tell() == 0:
            write(s, s._raw_head, True)
        s._raw_header = True
        s._raw_head = None
    row = s._raw_row
    fmt = s._raw_fmt
    for j in range(n):
        s.det.sample(j, row)
        vals = [t_end - (n - 1 - j) * s.sample_ms, pid]
        for c in range(s.k):
            vals.append(row[c])
        write(s, fmt % tuple(vals), True, flush_now=False)
    if s._raw_file is not None:
        flush(s._raw_file)


def prepare(s):
    """The log's header text, and the row formats of the log and raw log in the session
    (``s._row_fmt % tuple(values)`` is ``logfile.format_row(values)``).  The format
    module is imported for this call only: a session's heap keeps none of it."""
    import dipcal_device
    names = ("dipcal_model.logfile",)
    had = dipcal_device.loaded(names)
    from dipcal_model import logfile
    try:
        k = s.k
        s._row_fmt = logfile.format_row(["%d", "%d", "%s", "%d"] + ["%.6g"] * (2 * k))
        s._raw_fmt = logfile.format_row(["%d", "%d"] + ["%.6g"] * k)
        if s.raw:
            m = s.header_meta()
            m["kind"] = "raw samples of the pose windows"
            s._raw_head = logfile.header_text(m, ["t_ms", "pose"] + s.columns[4:4 + k])
        return logfile.header_text(s.header_meta(), s.columns)
    finally:
        dipcal_device.unload(names, had)


def estimate_bytes(s):
    per_pose = 11 * len(s.columns) + 8
    if s.raw:
        per_pose += s.window_n * (11 * (s.k + 2) + 2)
    return 2048 + s.max_poses * per_pose


def open_log(s):
    """Check the room on flash and open the log (and raw log); may switch to streaming."""
    if s.out == "serial":
        return
    need = estimate_bytes(s)
    if need > s.max_bytes:
        need = s.max_bytes
    free = logfiles.free_bytes(s.path, s.statvfs)
    if free is not None and free < need + s.reserve_bytes:
        msg = ("flash nearly full: %d bytes free, this session needs up to %d (+%d reserve); "
               "delete old logs (%s) or stream over serial (out='serial')"
               % (free, need, s.reserve_bytes, logfiles.old_name(s.path)))
        if s.out in ("auto", "both"):  # the stream carries the log anyway
            s.say("WARN", msg + "; streaming instead")
            s.out = "serial"
            return
        s.say("ERROR", msg)
        raise OSError(msg)
    appended = False
    try:
        if s.append and _exists(s.path):
            appended = _continue(s)
        elif _exists(s.path):
            old = logfiles.keep_previous(s.path)
            if old:
                s.say("INFO", "previous log kept as %s" % old)
        s._file = open(s.path, "a" if appended else "w")
    except OSError as e:
        return _open_failed(s, e)
    s._bytes = _size(s.path) if appended else 0
    if s.raw:
        try:
            s._raw_file = open(s.raw_path, "a" if (appended and _exists(s.raw_path)) else "w")
        except OSError as e:
            s.say("WARN", "cannot write %s (%s); raw samples not saved" % (s.raw_path, e))


def _continue(s):
    """logappend.load_existing, imported for the call only (most sessions never append)."""
    import dipcal_device
    names = ("dipcal_device.logappend", "dipcal_model.logfile")
    had = dipcal_device.loaded(names)
    from dipcal_device import logappend
    try:
        return logappend.load_existing(s)
    finally:
        dipcal_device.unload(names, had)


def start_new(s):
    """Forget the poses read so far and move the old log aside."""
    s.poses.reset()
    s.pose_id = 0
    old = logfiles.keep_previous(s.path)
    if old:
        s.say("INFO", "previous log kept as %s" % old)
    return False


def _open_failed(s, e):
    s.poses.reset()
    s.pose_id = 0
    if s.out in ("auto", "both"):  # the stream carries the log anyway
        s.say("WARN", "cannot write %s (%s): the drive is read-only to code (CircuitPython "
                      "without a boot.py remount); streaming over serial instead" % (s.path, e))
        s.out = "serial"
        s._file = None
        return
    msg = "cannot write %s: %s" % (s.path, e)
    s.say("ERROR", msg)
    raise OSError(msg)


def close(s):
    for f in (s._file, s._raw_file):
        if f is not None:
            try:
                f.close()
            except OSError:
                pass
    s._file = None
    s._raw_file = None
