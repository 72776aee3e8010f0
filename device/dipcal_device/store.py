"""Calibration storage on the board's flash: atomic save, validated load.

``save`` writes ``NAME.tmp``, reads it back, checks it, and only then renames it over
``NAME``: a power cut at any point leaves either the old file or the new one, never a
half-written calibration.  (Renaming over an existing file is atomic on littlefs and
FAT as used by MicroPython and CircuitPython; where rename refuses to replace, the old
file is moved to ``NAME.bak`` first and restored on failure.)

Example::

    from dipcal_device import store
    store.save("calibration.json", cal)     # cal: a dict, validated; its board copy is written
    cal = store.load("calibration.json")
"""

import json

try:
    import os
except ImportError:  # pragma: no cover - every MicroPython port has os (or uos)
    import uos as os

from dipcal_model import calcheck
from dipcal_device.fs import exists as _exists, remove as _remove, size as _size

DEFAULT_PATH = "calibration.json"
_PUSH = "push a calibration with `dipcal push`"


def _read(path):
    """The file's bytes, refused before reading when larger than a board copy can be."""
    n = _size(path)
    if n > calcheck.BOARD_MAX_BYTES:
        raise ValueError("%s: %d bytes, more than a board calibration has (%d); %s"
                         % (path, n, calcheck.BOARD_MAX_BYTES, _PUSH))
    with open(path, "rb") as fh:
        return fh.read()


def _check(path):
    """Read and validate ``path``; every failure is the documented ValueError."""
    try:
        return calcheck.board_copy(calcheck.loads(_read(path), path))
    except OSError as e:
        raise ValueError("%s: cannot read calibration (%s); %s" % (path, e, _PUSH))
    except MemoryError:
        raise ValueError("%s: not enough free memory to read it; load the calibration before the "
                         "rest of the program, or %s" % (path, _PUSH))
    except RuntimeError:  # recursion: nesting no calibration has
        raise ValueError("%s: nested too deeply to be a calibration; %s" % (path, _PUSH))


def load(path=DEFAULT_PATH):
    """Read and validate a calibration file; ValueError names the file and the problem.

    Returns its board copy (``calcheck.board_copy``).  When ``path`` is missing but a
    complete ``.tmp`` or ``.bak`` of it validates (a power cut in the middle of ``commit``
    on a filesystem whose rename cannot replace), that one is put back and loaded.
    """
    if not _exists(path):
        for spare in (path + ".tmp", path + ".bak"):
            if _exists(spare):
                try:
                    _check(spare)
                except ValueError:
                    continue
                os.rename(spare, path)
                break
    if not _exists(path):
        raise ValueError("%s: no calibration on this board; %s" % (path, _PUSH))
    return _check(path)


def _is_dir(path):
    try:
        return (os.stat(path)[0] & 0x4000) != 0
    except OSError:
        return False


def save(path, cal):
    """Validate ``cal`` (dict or JSON text), write its board copy atomically, return it.

    The board copy (``calcheck.board_copy``: no solver records) is written with the
    firmware's ``json.dumps``: the host's pretty writer (``calfile.dumps``) is not
    needed to read it back, and a 64 KB heap has no room for it.
    """
    try:
        if isinstance(cal, str):
            checked = calcheck.loads(cal, path)
        else:
            checked = calcheck.validate(cal, path)
        text = json.dumps(calcheck.board_copy(checked))
        checked = None
    except MemoryError:
        raise ValueError("%s: this calibration does not fit in the board's free memory; "
                         "push its board copy with `dipcal push`" % path)
    tmp = path + ".tmp"
    with open(tmp, "w") as fh:
        fh.write(text)
    # Read back before replacing anything: a full flash or a bad write stops here.
    with open(tmp) as fh:
        back = fh.read()
    if back != text:
        _remove(tmp)
        raise OSError("%s: read-back differs from what was written (flash full?); "
                      "the previous calibration is untouched" % tmp)
    return commit(tmp, path)


def commit(tmp, path=DEFAULT_PATH):
    """Validate the already written ``tmp`` and rename it over ``path``; return the dict.

    Used by ``save`` and by ``dipcal push`` (which writes and reads back ``tmp`` itself).
    A ``tmp`` that does not validate is removed and ``path`` stays as it was.
    """
    if not path.endswith(".json") or _is_dir(path):
        _remove(tmp)
        raise ValueError("%s: a calibration goes into a .json file, not a folder or %r" % (tmp, path))
    try:
        checked = _check(tmp)
    except Exception:
        _remove(tmp)  # never leave a bad or half-read file behind
        raise
    try:
        os.rename(tmp, path)
    except OSError:
        # Some filesystems (FAT) refuse to rename over an existing file.
        bak = path + ".bak"
        if not _exists(path) or _is_dir(path):
            _remove(tmp)
            raise
        _remove(bak)
        os.rename(path, bak)
        try:
            os.rename(tmp, path)
        except OSError:
            os.rename(bak, path)
            raise
        _remove(bak)
    return checked
