"""Opening the logger's output: room on flash, an old log kept aside, continuing one
(dipcal_device.logappend), and a filesystem the code cannot write (CircuitPython's
default): ``out='auto'|'both'`` then streams, ``'file'`` gets ERROR and OSError.
Imported by dipcal_device.logio only while a session starts.

Example::

    from dipcal_device import logopen
    logopen.open_log(sess)        # sess: a dipcal_device.logger.Session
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
    for key in s.user_meta:
        m[key] = s.user_meta[key]
    return m


def prepare(s):
    """The log's header text, and the row formats of the log and raw log in the session
    (``s._row_fmt % tuple(values)`` is ``logfile.format_row(values)``, made once here:
    the session's heap keeps no format module)."""
    k = s.k
    s._row_fmt = logfile.format_row(["%d", "%d", "%s", "%d"] + ["%.6g"] * (2 * k))
    s._raw_fmt = logfile.format_row(["%d", "%d"] + ["%.6g"] * k)
    if s.raw:
        m = header_meta(s)
        m["kind"] = "raw samples of the pose windows"
        s._raw_head = logfile.header_text(m, ["t_ms", "pose"] + s.columns[4:4 + k])
    return logfile.header_text(header_meta(s), s.columns)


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
    names = ("dipcal_device.logappend",)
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
