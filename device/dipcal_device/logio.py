"""File and stream output of the logger: write and flush rows, raw samples, close.
Opening (dipcal_device.logopen) and continuing a log (dipcal_device.logappend, with
dipcal_model.logfile, the host's reader) are imported only while a session starts.

Functions take the logger's Session (dipcal_device.logger), whose output state they keep.

Example (what Session.start does)::

    from dipcal_device import logio
    head = logio.open_log(sess)     # the log's header text
    logio.write(sess, head)
"""

import sys

try:
    import os
except ImportError:  # pragma: no cover
    import uos as os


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


def open_log(s):
    """logopen.open_log (room on flash, rotation, appending, read-only drives) and the
    header text (logopen.prepare), imported for the call only: it runs once per session."""
    import dipcal_device
    names = ("dipcal_device.logopen", "dipcal_device.logfiles", "dipcal_model.logfile", "dipcal_device.fs")
    had = dipcal_device.loaded(names)
    from dipcal_device import logopen
    try:
        logopen.open_log(s)
        return logopen.prepare(s)
    finally:
        dipcal_device.unload(names, had)


def close(s):
    for f in (s._file, s._raw_file):
        if f is not None:
            try:
                f.close()
            except OSError:
                pass
    s._file = None
    s._raw_file = None
