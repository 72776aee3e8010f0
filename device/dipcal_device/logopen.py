"""Opening the logger's output: room on flash, an old log kept aside, continuing one
(dipcal_device.logappend), and a filesystem the code cannot write (CircuitPython's
default): ``out='auto'|'both'`` then streams, ``'file'`` gets ERROR and OSError.
Imported by dipcal_device.logio only while a session starts.

Example::

    from dipcal_device import logopen
    logopen.open_log(sess)        # sess: a dipcal_device.logger.Session
"""

from dipcal_device import logfiles
from dipcal_device.fs import exists as _exists, size as _size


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
