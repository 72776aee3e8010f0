"""Log file format ``dipcal-log 1``: CSV of still poses (or raw samples).

::

    # dipcal-log 1
    # accel_unit: g
    # mag_unit: gauss
    # sensor: LSM9DS1
    t_ms,pose,n,ax,ay,az,mx,my,mz
    1200,1,119,0.0123,-0.0031,1.0012,0.2210,-0.0412,-0.4310

Lines starting with ``#`` are comments; ``# key: value`` comments are metadata.  The
first other line is the header; ``ax,ay,az,mx,my,mz`` are required.  A headerless file
of 6 numeric columns (ax, ay, az, mx, my, mz) also loads, with units unknown.  Every
line that cannot be used is reported with its number and the reason; a file with no
usable sample is an error.

Example::

    from dipcal_model import logfile
    log = logfile.parse(open("poses.csv"), "poses.csv")
    log.column("ax"), log.problems
"""

import math

MARKER = "dipcal-log"
VERSION = 1
REQUIRED = ("ax", "ay", "az", "mx", "my", "mz")
GYRO = ("gx", "gy", "gz")
SD = ("ax_sd", "ay_sd", "az_sd", "mx_sd", "my_sd", "mz_sd")  # a pose's per-axis sds
GYRO_SD = ("gx_sd", "gy_sd", "gz_sd")
# Known optional numeric columns; anything else is carried along as text.
NUMERIC = REQUIRED + ("t_ms", "pose", "n") + GYRO + SD + GYRO_SD
ACCEL_UNITS = ("g", "m/s2", "counts")
MAG_UNITS = ("gauss", "uT", "counts")
GYRO_UNITS = ("dps", "rad/s", "counts")
_UNIT_KEYS = {"accel_unit": ACCEL_UNITS, "mag_unit": MAG_UNITS, "gyro_unit": GYRO_UNITS}
# Metadata that must be a positive decimal number when present (``typed_meta``).
NUMBER_META = ("accel_range_g", "mag_range_gauss", "gyro_range_dps", "accel_odr_hz", "mag_odr_hz",
               "gyro_odr_hz")
# a typical value of each (the LSM9DS1's), for the example in an error message
_META_EXAMPLE = {"accel_range_g": "16", "mag_range_gauss": "4", "gyro_range_dps": "245", "accel_odr_hz": "119",
                 "mag_odr_hz": "80", "gyro_odr_hz": "119"}
_DECIMAL = "0123456789.eE+-"


class Log:
    """A parsed log: ``meta`` (dict of str), ``columns`` (names), ``rows`` (lists of values,
    floats for known numeric columns, str for others), ``lines`` (source line of each row),
    ``problems`` (list of (line, reason)) and ``source``."""

    def __init__(self, source):
        self.source = source
        self.meta = {}
        self.columns = []
        self.rows = []
        self.lines = []
        self.problems = []
        self.headerless = False
        self.meta_lines = {}

    def index(self, name):
        for i in range(len(self.columns)):
            if self.columns[i] == name:
                return i
        return -1

    def has(self, name):
        return self.index(name) >= 0

    def column(self, name):
        i = self.index(name)
        if i < 0:
            raise ValueError("%s: no column %r (columns: %s)" % (self.source, name, ",".join(self.columns)))
        return [r[i] for r in self.rows]

    def unit(self, sensor):
        """'accel' or 'mag' unit from the metadata, or None when the file does not say."""
        return self.meta.get(sensor + "_unit")

    def warnings(self):
        """One line per problem, 'source:line: reason'."""
        return ["%s:%d: %s" % (self.source, ln, why) for (ln, why) in self.problems]


def split_fields(line):
    if "," in line:
        return [p.strip() for p in line.split(",")]
    if ";" in line:
        return [p.strip() for p in line.split(";")]
    return line.split()


def to_float(s):
    """float(s) or None; rejects nan/inf (a logger writes those only when a read failed)."""
    try:
        x = float(s)
    except ValueError:
        return None
    if math.isnan(x) or math.isinf(x):
        return None
    return x


def all_numeric(fields):
    for f in fields:
        if to_float(f) is None:
            return False
    return True


def meta_line(log, text, lineno):
    body = text[1:].strip()
    if body.startswith(MARKER) and (len(body) == len(MARKER) or body[len(MARKER)] in " :"):
        rest = body[len(MARKER):].strip()
        if rest.startswith(":"):
            rest = rest[1:].strip()
        try:
            ver = int(rest)
        except ValueError:
            raise ValueError("%s:%d: cannot read the format version in %r" % (log.source, lineno, text.strip()))
        if ver < 1:
            raise ValueError("%s:%d: log format version %d does not exist (versions start at 1); "
                             "fix the first line to '# %s %d'" % (log.source, lineno, ver, MARKER, VERSION))
        if ver > VERSION:
            raise ValueError("%s:%d: log format version %d is newer than this dipcal reads (%d); "
                             "upgrade dipcal" % (log.source, lineno, ver, VERSION))
        log.meta["format"] = MARKER
        log.meta["version"] = str(ver)
        return
    c = body.find(":")
    if c <= 0:
        return  # a plain comment
    key = body[:c].strip()
    if " " in key:
        return  # prose like "# note: ..." with spaces in the key is not metadata
    value = body[c + 1:].strip()
    if key in _UNIT_KEYS and value not in _UNIT_KEYS[key]:
        raise ValueError("%s:%d: %s %r is not one of %s; fix the line or remove it"
                         % (log.source, lineno, key, value, ", ".join(_UNIT_KEYS[key])))
    log.meta[key] = value
    log.meta_lines[key] = lineno


def meta_number(value):
    """A metadata value as a positive finite number (int when integral), or None.

    One rule for every reader: plain decimal notation only (``16``, ``0.5``, ``2e3``);
    ``abc``, an empty value, ``0x10``, ``2 g``, ``1_6``, ``nan``, ``inf``, 0 and negatives
    are not numbers here."""
    text = str(value).strip()
    if text == "":
        return None
    for ch in text:
        if ch not in _DECIMAL:
            return None
    try:
        x = float(text)
    except ValueError:
        return None
    if math.isnan(x) or math.isinf(x) or x <= 0:
        return None
    if x == int(x) and "." not in text and "e" not in text and "E" not in text:
        return int(x)
    return x


def typed_meta(log):
    """The log's metadata with NUMBER_META keys as numbers; ValueError naming the line for a
    value that is not a positive number (``meta_number``)."""
    out = {}
    for key in log.meta:
        value = log.meta[key]
        if key in NUMBER_META:
            x = meta_number(value)
            if x is None:
                raise ValueError("%s:%d: %s is %r, not a positive number; write it in plain decimal "
                                 "(e.g. '# %s') or remove the line"
                                 % (log.source, log.meta_lines.get(key, 0), key, value,
                                    key + ": " + _META_EXAMPLE.get(key, "16")))
            value = x
        out[key] = value
    return out


def _set_header(log, fields, lineno):
    names = [f.strip().lower() for f in fields]
    seen = {}
    for n in names:
        if n == "":
            raise ValueError("%s:%d: empty column name in the header" % (log.source, lineno))
        if n in seen:
            raise ValueError("%s:%d: column %r appears twice in the header" % (log.source, lineno, n))
        seen[n] = 1
    missing = [r for r in REQUIRED if r not in seen]
    if missing:
        raise ValueError("%s:%d: header lacks column(s) %s; the header must name ax,ay,az,mx,my,mz "
                         "(got %s)" % (log.source, lineno, ",".join(missing), ",".join(names)))
    log.columns = names


def head_line(log, text, lineno):
    """One line of a log before its first sample, the rule of ``parse`` and of the host's
    loader: the header (sets ``log.columns``) -> "header"; a data line of a headerless log
    (columns become REQUIRED) -> "data"; a blank or '#' metadata line -> "meta".
    ValueError for a line that can be neither."""
    s = text.strip()
    if s == "":
        return "meta"
    if s.startswith("#"):
        meta_line(log, s, lineno)
        return "meta"
    fields = split_fields(text)
    if all_numeric(fields):
        if len(fields) != 6:
            raise ValueError("%s:%d: %d numeric columns and no header; a file without a header must have "
                             "6 columns ax,ay,az,mx,my,mz (the host also reads 9, with --format plain), "
                             "otherwise add a header line naming them" % (log.source, lineno, len(fields)))
        log.columns = list(REQUIRED)
        log.headerless = True
        return "data"
    if len(fields) == 6 and sum([to_float(f) is not None for f in fields]) >= 4:
        raise ValueError("%s:%d: looks like a data line with a value that is not a finite number (%s); fix it, "
                         "or add a header line ax,ay,az,mx,my,mz" % (log.source, lineno, s))
    _set_header(log, fields, lineno)
    return "header"


def parse(lines, source="log"):
    """Parse an iterable of text lines (a file object works) into a Log.

    Raises ValueError for a file that cannot be read at all (bad header, unknown unit,
    no usable sample); bad individual lines are collected in ``log.problems``.
    """
    log = Log(source)
    numeric = None
    lineno = 0
    pending = None  # last data line, checked for truncation at the end
    for raw in lines:
        lineno += 1
        text = raw.rstrip("\r\n")
        if lineno == 1 and text.startswith("\ufeff"):
            text = text[1:]
        if text.strip() == "":
            continue
        if text.lstrip().startswith("#"):
            meta_line(log, text.lstrip(), lineno)
            continue
        if not log.columns:
            if head_line(log, text, lineno) != "data":
                continue
            numeric = [c in NUMERIC for c in log.columns]
        if numeric is None:
            numeric = [c in NUMERIC for c in log.columns]
        fields = split_fields(text)
        ncol = len(log.columns)
        if len(fields) != ncol:
            log.problems.append((lineno, "expected %d fields, got %d; line skipped" % (ncol, len(fields))))
            continue
        row = []
        bad = None
        for i in range(ncol):
            if numeric[i]:
                x = to_float(fields[i])
                if x is None:
                    bad = "%s is %r, not a finite number; line skipped" % (log.columns[i], fields[i])
                    break
                row.append(x)
            else:
                row.append(fields[i])
        if bad is not None:
            log.problems.append((lineno, bad))
            continue
        log.rows.append(row)
        log.lines.append(lineno)
        pending = raw
    # A power cut while writing leaves the last line without its newline (and usually
    # short).  A short one was already reported above; a full-width one without a newline
    # may have lost digits of its last field, so it is dropped and reported too.
    if pending is not None and not (pending.endswith("\n") or pending.endswith("\r")) \
            and log.lines and log.lines[-1] == lineno \
            and log.meta.get("format") == MARKER:
        log.rows.pop()
        ln = log.lines.pop()
        log.problems.append((ln, "last line has no end of line (power cut while logging?); line skipped"))
    if not log.columns:
        raise ValueError("%s: empty log: no header and no samples; record one with the dipcal logger" % source)
    if not log.rows:
        first = ""
        if log.problems:
            first = " (first problem, line %d: %s)" % log.problems[0]
        raise ValueError("%s: no usable sample in %d lines%s" % (source, lineno, first))
    return log


def parse_meta(lines, source="log"):
    """Only the metadata of a log: reads comment lines up to the header (cheap on a board)."""
    log = Log(source)
    lineno = 0
    for raw in lines:
        lineno += 1
        text = raw.strip()
        if text == "":
            continue
        if not text.startswith("#"):
            break
        meta_line(log, text, lineno)
    return log.meta


# The gyro moves of a pose session (``NAME_moves.csv`` beside the log, ``MOVE`` lines on
# serial; docs/formats.md): every raw gyro sample read between a pose row and the next one.
MOVES_MARKER = "dipcal-moves"
MOVES_VERSION = 1
MOVES_COLUMNS = ("t_ms", "move", "gx", "gy", "gz")
GYRO_SOURCES = ("fifo", "poll")   # every sample the chip made | one per logger step


def moves_path(path):
    """The moves file of the log at ``path``: dipcal_log.csv -> dipcal_log_moves.csv."""
    return path[:-4] + "_moves.csv" if path.endswith(".csv") else path + "_moves"


def columns(gyro=False, target=True, sd=True):
    """The column layout of a pose log, in order: t_ms, pose, [target], n, the means
    (ax..mz, [gx..gz]), [their sds in the same order].  The board's logger writes all of
    them (gyro when its sensor has one); ``dipcal simulate`` leaves out target."""
    c = ["t_ms", "pose"] + (["target"] if target else []) + ["n"] + list(REQUIRED)
    if gyro:
        c += GYRO
    if sd:
        c += SD
        if gyro:
            c += GYRO_SD
    return c


def header_text(meta, columns, marker=MARKER, version=VERSION):
    """The comment block and header line a logger writes at the top of a new log (or, with
    ``MOVES_MARKER, MOVES_VERSION``, of its moves file)."""
    out = ["# %s %d\n" % (marker, version)]
    for key in sorted(meta.keys()):
        value = str(meta[key])
        if "\n" in value or ":" in key:
            raise ValueError("metadata %r cannot be written on one line" % key)
        out.append("# %s: %s\n" % (key, value))
    out.append(",".join(columns) + "\n")
    return "".join(out)


def format_row(values, digits=6):
    """One CSV data line; floats with ``digits`` significant digits, ints as ints."""
    parts = []
    fmt = "%." + str(digits) + "g"
    for v in values:
        if isinstance(v, float):
            parts.append(fmt % v)
        else:
            parts.append(str(v))
    return ",".join(parts) + "\n"
