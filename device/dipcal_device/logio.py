"""The logger's output: ``LogWriter`` owns the log and raw-log files, the bytes in the
log, the row formats, the pose numbers and the ``LOG``/``RAW`` stream.  Opening a log
(dipcal_device.logopen: room on flash, rotation, appending, read-only drives) is
imported only while a session starts.

Example (what Session does)::

    from dipcal_device import logio
    w = logio.LogWriter("file", "dipcal_log.csv", None, columns, 9, 65536, print)
    w.open(sess)                                  # header written (or continued)
    pid = w.write_pose(t_ms, "3", n, mean, sd)    # 0: the row would pass max_bytes
    w.close()
"""

import sys

try:
    import os
except ImportError:  # pragma: no cover
    import uos as os

from dipcal_model.buf import zeros


def flush(f):
    f.flush()
    sync = getattr(os, "sync", None)
    if sync is not None and sys.implementation.name != "cpython":
        sync()


class LogWriter:
    """The log of one session.  ``out`` is 'file', 'serial', 'both' or 'auto' (opening
    may turn it into 'serial'); ``raw_path`` None logs no raw samples; ``columns`` are the
    log's (``k`` channels: 6 or 9); ``printer`` takes the streamed LOG/RAW lines."""

    def __init__(self, out, path, raw_path, columns, k, max_bytes, printer):
        self.out = out
        self.path = path
        self.raw_path = raw_path
        self.columns = columns
        self.k = k
        self.max_bytes = max_bytes
        self.printer = printer
        self.pose_id = 0        # the last pose number in the log
        self._file = None
        self._raw_file = None
        self._bytes = 0         # bytes on flash: the log's (appended included) and raw rows
        self._row_fmt = None    # logfile.format_row's line as a % template (logopen.prepare)
        self._raw_fmt = None
        self._raw_head = None   # the raw log's header until it is written
        self._raw_row = zeros(k) if raw_path else None

    def open(self, s):
        """Open the log of session ``s`` and write its header unless continuing one (logopen
        and the log format, imported for this call only: it runs once per session)."""
        import dipcal_device
        names = ("dipcal_device.logopen", "dipcal_device.logfiles", "dipcal_model.logfile", "dipcal_device.fs")
        had = dipcal_device.loaded(names)
        from dipcal_device import logopen
        try:
            self.out, self._file, self._bytes, self._raw_file, self.pose_id = logopen.open_log(s, self)
            head, self._row_fmt, self._raw_fmt, self._raw_head = logopen.prepare(s, self)
        finally:
            dipcal_device.unload(names, had)
        if (self._file is not None and self._bytes == 0) or (self._file is None and self.out != "file"):
            self.write(head)

    def write(self, text, raw=False, flush_now=True):
        """Write log text to the file (flushed unless told) and/or stream it."""
        f = self._raw_file if raw else self._file
        if f is not None:
            f.write(text)
            if flush_now:
                flush(f)
            self._bytes += len(text)
        if self.out in ("serial", "both"):
            tag = "RAW " if raw else "LOG "
            start = 0
            while start < len(text):
                end = text.find("\n", start)
                if end < 0:
                    end = len(text)
                self.printer(tag + text[start:end])
                start = end + 1

    def write_pose(self, t_ms, target, n, mean, sd):
        """Log a pose row, numbered after the last one; returns its number, or 0 (nothing
        written) when the row would take the log past max_bytes."""
        pid = self.pose_id + 1
        vals = [t_ms, pid, target, n]
        for c in range(self.k):
            vals.append(mean[c])
        for c in range(self.k):
            vals.append(sd[c])
        row = self._row_fmt % tuple(vals)
        if self._file is not None and self._bytes + len(row) > self.max_bytes:
            return 0
        self.write(row)
        self.pose_id = pid
        return pid

    def write_raw(self, pid, t_end, n, det, sample_ms):
        """The pose window's samples (``det``'s ring), one row each, flushed once per pose
        (flash wear); nothing without raw samples."""
        f = self._raw_file
        if self._raw_row is None or (f is None and self.out not in ("serial", "both")):
            return
        if self._raw_head is not None:
            if f is None or f.tell() == 0:
                self.write(self._raw_head, True)
            self._raw_head = None
        row = self._raw_row
        fmt = self._raw_fmt
        for j in range(n):
            det.sample(j, row)
            vals = [t_end - (n - 1 - j) * sample_ms, pid]
            for c in range(self.k):
                vals.append(row[c])
            self.write(fmt % tuple(vals), True, flush_now=False)
        if f is not None:
            flush(f)

    def close(self):
        for f in (self._file, self._raw_file):
            if f is not None:
                try:
                    f.close()
                except OSError:
                    pass
        self._file = None
        self._raw_file = None
