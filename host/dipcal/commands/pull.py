"""``dipcal pull``: copy the on-board log to the host, checked by the log reader.

The board's bytes are checked with the loader of ``fit`` before anything is written.  A
usable log is written under a temporary name and renamed; an existing file is never
replaced unless ``--force`` is given, and never by a log that is not usable: those bytes
go to a side file (``NAME.board-unusable``, numbered when taken) whose name is printed.
A log whose header names a moves file (``# moves:``, the gyro moves between its poses)
brings that file along, from beside the log on the board (``logfile.moves_path``: it
travels with its log when the board keeps an old one) to beside the local log, after
checking that it is a ``dipcal-moves`` file of the same session (``# session:``).

Example::

    $ dipcal pull -o session1.csv
"""

import argparse
import os

from dipcal import files, poses
from dipcal.errors import DipcalError
from dipcal_model import logfile

DEFAULT_REMOTE = "dipcal_log.csv"


def add_arguments(p: argparse.ArgumentParser) -> None:
    where = p.add_mutually_exclusive_group()
    where.add_argument("--port", default="auto", help="serial port of the board (default: auto)")
    where.add_argument("--circuitpy", metavar="PATH", help="a CIRCUITPY drive to read from")
    p.add_argument("--remote", default=DEFAULT_REMOTE, help="log file on the board (default %(default)s)")
    p.add_argument("-o", "--output", help="local file (default: the board's file name)")
    p.add_argument("--force", action="store_true", help="replace an existing local file")


def check_output(path, force):
    """Refuse, before anything is read from the board, an output we may not or cannot write."""
    files.check_output(path, force=force, what="log")


def side_name(path):
    """A free file name next to ``path`` for bytes that must not replace it."""
    base = path + ".board-unusable"
    if not os.path.lexists(base):
        return base
    k = 2
    while os.path.lexists("%s-%d" % (base, k)):
        k += 1
    return "%s-%d" % (base, k)


def save_log(data, path, source, say=print):
    """Check the board's bytes as a log, then write them to ``path`` atomically.

    Bytes the loader refuses never replace ``path``: they are kept under ``side_name(path)``
    (the user's data, whatever it is) and the error names both files."""
    try:
        P = poses.load_bytes(data, source)
    except DipcalError as e:
        side = side_name(path)
        files.write_atomic(side, data)
        kept = ("%s is unchanged" % path) if os.path.exists(path) else ("nothing written to %s" % path)
        raise DipcalError("%s is not a usable log (%s); %s, the board's bytes are saved in %s"
                          % (source, e, kept, side))
    files.write_atomic(path, data)
    say("pulled %s -> %s: %d samples, accel %s, mag %s" % (source, path, len(P), P.units[0], P.units[1]))
    for w in P.warnings():
        say("warning: " + w)
    for n in P.notes:                     # units inferred from the readings, as fit reads them
        say("note: " + n)
    return P


def log_moves(data):
    """The log's ``moves`` and ``session`` header values (None when it names no moves file)."""
    try:
        meta = logfile.parse_meta(data.decode("utf-8", "replace").splitlines(), "log")
    except ValueError:
        return None, None
    return meta.get("moves"), meta.get("session")


def check_moves(data, session, source):
    """Why the bytes at ``source`` are not the moves file of the log of ``session``, or None."""
    lines = data.decode("utf-8", "replace").splitlines()
    want = "# %s %d" % (logfile.MOVES_MARKER, logfile.MOVES_VERSION)
    if not lines or lines[0].strip() != want:
        return "%s does not start with '%s'" % (source, want)
    got = logfile.parse_meta(lines, source).get("session")
    if got != session:
        return "%s is session %s's, the log is session %s's" % (source, got, session)
    return None


def save_moves(data, path, session, source, say=print):
    """The moves bytes to ``path`` (atomically) when they pair with the log; else say why
    and write nothing (the log is pulled anyway)."""
    why = check_moves(data, session, source)
    if why:
        say("warning: %s: moves not pulled (the poses are)" % why)
        return False
    files.write_atomic(path, data)
    n = sum(1 for ln in data.decode("utf-8", "replace").splitlines() if ln[:1].isdigit())
    say("pulled %s -> %s: %d gyro samples of the moves between poses" % (source, path, n))
    return True


def _missing(name, source, say):
    say("warning: the log names moves file %s but %s is not there: only the poses are pulled"
        % (name, source))


def run(args: argparse.Namespace) -> None:
    out = args.output or os.path.basename(args.remote)
    check_output(out, args.force)
    if args.circuitpy:
        src = os.path.join(args.circuitpy, args.remote)
        files.check_output(out, inputs=[src], force=args.force, what="log")
        try:
            with open(src, "rb") as fh:
                data = fh.read()
        except OSError as e:
            raise DipcalError("%s: cannot read (%s)" % (src, e.strerror or e))
        name, session = log_moves(data)
        msrc = logfile.moves_path(src)
        if name:
            files.check_output(logfile.moves_path(out), inputs=[msrc], force=args.force, what="moves")
        save_log(data, out, src)
        if name and os.path.exists(msrc):
            with open(msrc, "rb") as fh:
                save_moves(fh.read(), logfile.moves_path(out), session, msrc)
        elif name:
            _missing(name, msrc, print)
        _stale(name, out)
        return 0
    from dipcal.board import Board
    with Board(args.port) as b:
        if not b.exists(args.remote):
            raise DipcalError("no %s on the board at %s; record one with `dipcal record`"
                              % (args.remote, b.port))
        data = b.read_file(args.remote)
        name, session = log_moves(data)
        remote_moves = logfile.moves_path(args.remote)
        mdata = None
        if name:
            files.check_output(logfile.moves_path(out), force=args.force, what="moves")
            if b.exists(remote_moves):
                mdata = b.read_file(remote_moves)
    save_log(data, out, "%s:%s" % (b.port, args.remote))
    if mdata is not None:
        save_moves(mdata, logfile.moves_path(out), session, "%s:%s" % (b.port, remote_moves))
    elif name:
        _missing(name, "%s:%s" % (b.port, remote_moves), print)
    _stale(name, out)
    return 0


def _stale(name, out):
    """A moves file left beside a log pulled (with --force) that has none is another log's."""
    mp = logfile.moves_path(out)
    if not name and os.path.exists(mp):
        print("warning: %s is beside %s but the log names no moves file: it belongs to another "
              "log (delete it or move it with its log)" % (mp, out))
