"""Log rotation and free space on the board's flash: a new session never overwrites a log
with poses (it becomes dipcal_log.old.csv, .old2.csv ... up to MAX_OLD_LOGS, its moves file
dipcal_log_moves.csv going with it to dipcal_log.old_moves.csv ...), and the logger refuses
to start on a flash without room for the session.  A moves file whose log is gone (an
orphan) is kept as dipcal_log_moves.old.csv ...: a name no log pairs with.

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
from dipcal_model.logfile import moves_path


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


def _free_k(names):
    """The first k (1..MAX_OLD_LOGS) for which no name ``names(k)`` exists, else 0."""
    for k in range(1, MAX_OLD_LOGS + 1):
        free = True
        for n in names(k):
            if _exists(n):
                free = False
        if free:
            return k
    return 0


def _full(path, first, last):
    return OSError("%d old logs on flash (%s ... %s): pull them (dipcal pull --remote NAME) and delete "
                   "them before a new session" % (MAX_OLD_LOGS, first, last))


def keep_orphan(mp):
    """Keep the moves file ``mp`` that no log pairs with (its log is gone, or the log
    continued is another session's) as dipcal_log_moves.oldN.csv, a name no log pairs
    with; returns that name."""
    k = _free_k(lambda k: (old_name(mp, k),))
    if not k:
        raise _full(mp, old_name(mp), old_name(mp, MAX_OLD_LOGS))
    os.rename(mp, old_name(mp, k))
    return old_name(mp, k)


def keep_previous(path):
    """Make room for a new log at ``path`` without losing the old one: a log with poses is
    renamed to the first free dipcal_log.oldN.csv, its moves file (logfile.moves_path) to
    that name's moves file; one without poses (an aborted session) is replaced.  A moves
    file with rows but no log beside it is kept as dipcal_log_moves.oldN.csv.  Returns the
    name the log was kept as (or None); OSError when all names are taken."""
    mp = moves_path(path)
    has_log = _exists(path) and _has_rows(path)
    has_moves = _exists(mp) and _has_rows(mp)
    kept = None
    if has_log:
        k = _free_k(lambda k: (old_name(path, k), moves_path(old_name(path, k))))
        if not k:
            raise _full(path, old_name(path), old_name(path, MAX_OLD_LOGS))
        kept = old_name(path, k)
        if has_moves:
            os.rename(mp, moves_path(kept))
        os.rename(path, kept)
    elif has_moves:   # a moves file whose log is gone
        keep_orphan(mp)
    for p in (path, mp):
        if _exists(p):
            os.remove(p)
    return kept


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
