"""Host-side reading of the shared formats, with errors as DipcalError one-liners.

Example::

    from dipcal import files
    cal = files.read_calibration("calibration.json")
    files.write_calibration("calibration.json", cal, inputs=["poses.csv"])
"""

import os

from dipcal_model import calcheck, calfile
from dipcal.errors import DipcalError


def read_calibration(path):
    try:
        with open(path, encoding="utf-8-sig") as fh:
            text = fh.read()
    except OSError as e:
        raise DipcalError("%s: cannot read (%s)" % (path, e.strerror or e))
    except UnicodeDecodeError as e:
        erased = e.start == 0 and e.object[:1] == b"\xff"
        raise DipcalError("%s: not UTF-8 text (byte 0x%02x at %d%s); a calibration is JSON written by "
                          "`dipcal fit`: fit again, or copy the calibration again"
                          % (path, e.object[e.start], e.start, ": erased flash?" if erased else ""))
    try:
        return calfile.loads(text, path)
    except ValueError as e:
        raise DipcalError(str(e))
    except OverflowError:       # a safety net: the shared reader should say ValueError itself
        raise DipcalError("%s: holds a number too large for a float; this is not a calibration "
                          "`dipcal fit` wrote: fit again" % path)
    except RecursionError:
        raise DipcalError("%s: nested too deep to be a calibration; fit again" % path)


def within_size(cal, dumps):
    """``dumps(cal)``, its solver records trimmed (listed outliers, then notes, then the
    convergence curve, each halved in turn) until the text is under the readers' limit
    ``calcheck.MAX_FILE_BYTES``; what was left out is counted in ``solver.trimmed``."""
    text = dumps(cal)
    solver = cal.get("solver") if isinstance(cal.get("solver"), dict) else None
    while len(text.encode("utf-8")) > calcheck.MAX_FILE_BYTES and solver is not None:
        for key in ("outliers", "notes", "cost_history"):
            v = solver.get(key)
            if isinstance(v, list) and len(v) > 1:
                trimmed = solver.setdefault("trimmed", {})
                trimmed[key] = trimmed.get(key, 0) + len(v) - len(v) // 2
                solver[key] = v[:len(v) // 2]
                break
        else:
            break                     # nothing left to trim: the readers say why
        text = dumps(cal)
    return text


def write_calibration(path, cal, inputs=()):
    """Validate, then write through ``write_output``: the old file survives any failure.
    The file stays under the readers' size limit (``within_size``)."""
    try:
        checked = calfile.validate(cal, path)
        text = within_size(checked, calfile.dumps)
    except ValueError as e:
        raise DipcalError(str(e))

    def reread(tmp):
        with open(tmp, encoding="utf-8") as fh:
            try:
                calfile.loads(fh.read(), path)
            except ValueError as e:
                raise DipcalError("%s: the written calibration does not read back (%s); the old file is "
                                  "untouched" % (path, e))
    write_output(path, text.encode("utf-8"), inputs=inputs, check=reread)
    return checked


def same_file(a, b):
    """True when paths ``a`` and ``b`` name one file (links, ``./a.csv``, hard links)."""
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.realpath(a) == os.path.realpath(b)


def check_output(path, inputs=(), force=False, what="output"):
    """The one rule for every host output file, part 1: before anything is read or computed,
    refuse an output that is a folder, lies in a missing folder, is one of the ``inputs``
    (or resolves to one), or exists unless ``force`` (a caller that decides on replacing an
    existing file itself passes force=True)."""
    if not path or not str(path).strip():
        raise DipcalError("empty %s file name; give a file name" % what)
    path = str(path)
    if os.path.isdir(path):
        raise DipcalError("%s is a folder; give a file name for the %s" % (path, what))
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise DipcalError("no folder %s for %s; create it or give another file name" % (folder, path))
    for src in inputs:
        if src is not None and same_file(path, str(src)):
            raise DipcalError("%s is also an input (%s): writing it would destroy that file; give "
                              "another output name" % (path, src))
    if os.path.exists(path) and not force:
        raise DipcalError("%s exists; give another name or --force to replace it" % path)


def write_output(path, data, inputs=(), check=None, durable=False, hint=""):
    """The one rule, part 2: ``check_output``, then ``write_atomic``: the file at ``path`` is
    replaced only by a complete file that ``check(tmp_path)`` (if given) accepted."""
    check_output(path, inputs, force=True)     # whether to replace: the caller decided before
    write_atomic(path, data, durable=durable, hint=hint, check=check)


def _tmp_name(path):
    folder, name = os.path.split(os.path.abspath(path))
    for k in range(1000):
        tmp = os.path.join(folder, "%s.tmp" % name if k == 0 else "%s.%d.tmp" % (name, k))
        if not os.path.lexists(tmp):
            return tmp
    raise DipcalError("%s: cannot find a free temporary name next to it" % path)


def write_atomic(path, data, durable=False, hint="", check=None):
    """Write bytes to ``path`` through a temporary file and a rename: a failure (full disk,
    no permission, Ctrl-C, ``check`` refusing the written file) leaves whatever was at
    ``path`` as it was.  A link at ``path`` is followed (its target is replaced).

    ``durable``: also fsync and read the temporary file back before the rename (for a
    board's drive, which may be pulled out right after).  ``hint`` ends the error message."""
    path = str(path)
    target = os.path.realpath(path) if os.path.islink(path) else path
    tmp = _tmp_name(target)
    done = False
    try:
        with open(tmp, "xb") as fh:
            fh.write(data)
            if durable:
                fh.flush()
                os.fsync(fh.fileno())
        if durable:
            with open(tmp, "rb") as fh:
                same = fh.read() == data
            if not same:
                raise DipcalError("read-back of %s differs (drive full or failing?); %s is untouched"
                                  % (tmp, path))
        if check is not None:
            check(tmp)
        try:
            os.chmod(tmp, os.stat(target).st_mode & 0o7777)
        except OSError:
            pass
        os.replace(tmp, target)
        done = True
    except OSError as e:
        raise DipcalError("%s: cannot write (%s)%s" % (path, e.strerror or e, hint))
    finally:
        if not done:
            try:
                os.remove(tmp)
            except OSError:
                pass


def looks_like_json(path):
    try:
        with open(path, "rb") as fh:
            head = fh.read(64).lstrip()
    except OSError as e:
        raise DipcalError("%s: cannot read (%s)" % (path, e.strerror or e))
    if head.startswith(b"\xef\xbb\xbf"):
        head = head[3:].lstrip()
    return head.startswith(b"{") or head.startswith(b"[")


__all__ = ["read_calibration", "write_calibration", "write_atomic", "write_output",
           "check_output", "same_file", "looks_like_json"]
