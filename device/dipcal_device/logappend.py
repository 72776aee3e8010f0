"""Continuing an existing log (``Session(..., append=True)``): read it with
dipcal_model.logfile, the host's reader, check that it was made with the same sensor
settings and columns, take over its poses and targets, and close off a line cut by a
power cut.  Imported by dipcal_device.logopen only while a session opens.

Example::

    from dipcal_device import logappend
    appended = logappend.load_existing(sess)   # False: a new log was started instead
"""

from dipcal_model import logfile
from dipcal_device import logopen
from dipcal_device.fs import size as _size

# Header keys that must agree to append to an existing log.
MATCH_KEYS = ("sensor", "accel_unit", "mag_unit", "gyro_unit", "accel_range_g", "mag_range_gauss",
              "gyro_range_dps", "accel_odr_hz", "mag_odr_hz")


def _ends_with_newline(path):
    n = _size(path)
    if n == 0:
        return True
    with open(path, "rb") as fh:
        fh.seek(n - 1)
        return fh.read(1) == b"\n"


def load_existing(s):
    """Read an existing log (dipcal_model.logfile) to continue it; True if appending."""
    try:
        with open(s.path) as fh:
            log = logfile.parse(fh, s.path)
    except ValueError as e:  # no usable pose, a foreign file, a newer version
        s.say("WARN", "cannot continue %s (%s); starting a new log" % (s.path, e))
        return logopen.start_new(s)
    if log.columns != s.columns:
        s.say("WARN", "%s has other columns (%s); starting a new log" % (s.path, ",".join(log.columns)))
        return logopen.start_new(s)
    mine = logopen.header_meta(s)
    for key in MATCH_KEYS:
        a = log.meta.get(key)
        b = mine.get(key)
        if (a is not None or b is not None) and str(a) != str(b):
            s.say("WARN", "%s was made with %s=%s, now %s; starting a new log" % (s.path, key, a, b))
            return logopen.start_new(s)
    ia = log.index("ax")
    ix = log.index("mx")
    ip = log.index("pose")
    it = log.index("target")
    for r in log.rows:
        s.poses.remember((r[ia], r[ia + 1], r[ia + 2]), (r[ix], r[ix + 1], r[ix + 2]))
        if r[ip] > s.pose_id:
            s.pose_id = int(r[ip])
        t = r[it]
        if s.guided and t.isdigit() and 0 < int(t) <= len(s.poses.done):
            s.poses.done[int(t) - 1] = 1
    cut = not _ends_with_newline(s.path)
    with open(s.path, "a") as fh:
        if cut:
            # close off a line cut by a power cut so it can never parse as a pose
            fh.write(",#cut\n")
        fh.write("# appended session, %d poses before\n" % s.poses.n)
    s.say("INFO", "continuing %s: %d poses already" % (s.path, s.poses.n))
    return True
