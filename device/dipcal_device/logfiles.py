"""Log rotation and free space on the board's flash: a new session never overwrites a log
with poses (it becomes dipcal_log.old.csv, .old2.csv ... up to MAX_OLD_LOGS), and the
logger refuses to start on a flash without room for the session.

Example::

    from dipcal_device import logfiles
    kept = logfiles.keep_previous("dipcal_log.csv")   # 'dipcal_log.old.csv' or None
    logfiles.free_bytes("dipcal_log.csv")             # None when the port cannot tell
"""

try:
    import os
except ImportError:  # pragma: no cover
    import uos as os

from dipcal_device.fs import exists as _exists


MAX_OLD_LOGS = 9


def old_name(path, k=1):
    """dipcal_log.old.csv, dipcal_log.old2.csv, ... (k = 1, 2, ...)."""
    tag = ".old" if k == 1 else ".old%d" % k
    if path.endswith(".csv"):
        return path[:-4] + tag + ".csv"
    return path + tag


def _has_rows(path):
    """True if the log has a data line after its header (an aborted session's has none)."""
    seen = 0
    try:
        with open(path) as fh:
            for line in fh:
                s = line.strip()
                if s and not s.startswith("#"):
                    seen += 1
                    if seen >= 2:
                        return True
    except OSError:
        return False
    return False


def keep_previous(path):
    """Make room for a new log at ``path`` without losing the old one: a log with poses is
    renamed to the first free dipcal_log.oldN.csv; one without (an aborted session) is
    replaced.  Returns the name it was kept as (or None); OSError when all names are taken."""
    if not _exists(path):
        return None
    if not _has_rows(path):
        os.remove(path)
        return None
    for k in range(1, MAX_OLD_LOGS + 1):
        old = old_name(path, k)
        if not _exists(old):
            os.rename(path, old)
            return old
    raise OSError("%d old logs on flash (%s ... %s): pull them (dipcal pull --remote NAME) and delete "
                  "them before a new session" % (MAX_OLD_LOGS, old_name(path), old_name(path, MAX_OLD_LOGS)))


def dir_of(path):
    i = path.rfind("/")
    if i < 0:
        return "."
    if i == 0:
        return "/"
    return path[:i]


def free_bytes(path, statvfs=None):
    """Free bytes on the filesystem holding ``path`` (None if unknown)."""
    fn = statvfs or getattr(os, "statvfs", None)
    if fn is None:
        return None
    try:
        st = fn(dir_of(path))
    except OSError:
        return None
    bsize = st[1] or st[0]
    return st[4] * bsize
