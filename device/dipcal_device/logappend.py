"""Continuing an existing log (``Session(..., append=True)``): read it with
dipcal_model.logfile, the host's reader, check that it was made with the same sensor
settings and columns, take over its poses and targets, and close off a line cut by a
power cut.  Imported by dipcal_device.logopen only while a session opens; it imports
nothing of the logger.

Example::

    from dipcal_device import logappend
    last, log_meta = logappend.load_existing("dipcal_log.csv", columns, meta, sess.poses)
"""

from dipcal_model import logfile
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


def load_existing(path, columns, meta, poses):
    """Take over the log at ``path`` to continue it: it must have this session's
    ``columns`` and agree with its header ``meta`` on MATCH_KEYS.  Its poses go into the
    pose table ``poses`` (targets taken marked done) and a line cut by a power cut is
    closed off.  Returns the log's last pose number and its header metadata (dict: its
    ``moves`` and ``session`` pair it with its moves file); ValueError saying why it cannot be
    continued (the log and ``poses`` are then untouched)."""
    try:
        with open(path) as fh:
            log = logfile.parse(fh, path)
    except ValueError as e:  # no usable pose, a foreign file, a newer version
        raise ValueError("cannot continue %s (%s)" % (path, e))
    if log.columns != columns:
        raise ValueError("%s has other columns (%s)" % (path, ",".join(log.columns)))
    for key in MATCH_KEYS:
        a = log.meta.get(key)
        b = meta.get(key)
        if (a is not None or b is not None) and str(a) != str(b):
            raise ValueError("%s was made with %s=%s, now %s" % (path, key, a, b))
    ia = log.index("ax")
    ix = log.index("mx")
    ip = log.index("pose")
    it = log.index("target")
    done = poses.done  # empty in a free session: no row marks a target
    pose_id = 0
    for r in log.rows:
        poses.remember((r[ia], r[ia + 1], r[ia + 2]), (r[ix], r[ix + 1], r[ix + 2]))
        if r[ip] > pose_id:
            pose_id = int(r[ip])
        t = r[it]
        if t.isdigit() and 0 < int(t) <= len(done):
            done[int(t) - 1] = 1
    cut = not _ends_with_newline(path)
    with open(path, "a") as fh:
        if cut:
            # close off a line cut by a power cut so it can never parse as a pose
            fh.write(",#cut\n")
        fh.write("# appended session, %d poses before\n" % poses.n)
    return pose_id, log.meta
