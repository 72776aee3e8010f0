"""The board's console line protocol: what the logger and the self-check print, what
``dipcal record`` and ``dipcal push`` read.  One line per event, the tag, a space, the text::

    LOG <text>       a line of the dipcal-log file (only when streaming: out='serial'|'both')
    RAW <text>       a line of the raw-sample log (streaming with raw=True)
    PROMPT <text>    what to do now: 'pose 5/12: stand the board on its left edge, ..., hold still'
    POSE k=5 target=3 n=50 t_ms=12040 up=0.001,-0.999,0.012   a pose was logged (k: pose number;
                     ' repeat=1' when it repeats an orientation on request)
    PROGRESS done=5 total=12 taken=1,2,4,5,6 remaining=3,7,8,9,10,11,12
    COVERAGE covered=20 total=26 plan_max=26 gap_deg=52.1 missing=+X+Y+Z,-X-Y-Z
    INFO <text>      feedback (still/moving, too close to pose 3, magnetic disturbance ...)
    WARN <text>      something to fix but the session goes on
    ERROR <text>     the session cannot start or continue
    STATS loops=... loop_us_mean=... loop_us_max=... late=... heap_free_min=...
    DONE reason=complete|stopped|timeout|max_poses|log_full|error poses=12 new=12 path=dipcal_log.csv
    DIPCAL-CHECK {json}   the self-check's record (dipcal_device.selfcheck)
    LIVE t_ms=... heading_deg=... ...    one update of ``dipcal live`` (dipcal_device.live):
                     written by ``live_line``, read back by ``live_values``

Example::

    from dipcal_model import console
    tag, text, fields = console.split("DONE reason=complete poses=12 new=12 path=-")
    fields["reason"] in console.REASONS
    line = console.live_line(1234, 359.996, 1.0, -0.5, 54.6, 1.0, 1.0, 0, f, b, ya, ym)
    console.live_values(console.split(line)[2])["heading_deg"] == 0.0
"""

import math

TAGS = ("LOG", "RAW", "PROMPT", "POSE", "PROGRESS", "COVERAGE", "INFO", "WARN", "ERROR", "STATS", "DONE")
REASONS = ("complete", "stopped", "timeout", "max_poses", "log_full", "error")
CHECK_PREFIX = "DIPCAL-CHECK "

POSE = "k=%d target=%s n=%d t_ms=%d up=%.3f,%.3f,%.3f%s"
PROGRESS = "done=%d total=%d taken=%s remaining=%s"
PROGRESS_FREE = "done=%d total=%d"
COVERAGE = "covered=%d total=%d%s gap_deg=%.1f missing=%s"
STATS = "loops=%d loop_us_mean=%d loop_us_max=%d late=%d heap_free_min=%s"
DONE = "reason=%s poses=%d new=%d path=%s"
LIVE = ("t_ms=%d heading_deg=%s pitch_deg=%.2f roll_deg=%.2f dip_deg=%.2f fn=%.4f bn=%.4f "
        "flags=%d f=%s b=%s ya=%s ym=%s%s")
VEC = "%.4f,%.4f,%.4f"
# the LIVE line's 3-vectors: raw (ya, ym, yg) and calibrated (f, b, w); yg and w optional
LIVE_VECTORS = ("f", "b", "ya", "ym", "yg", "w")


def split(line):
    """(tag, text, fields): the first word, the rest, and its key=value words as a dict."""
    i = line.find(" ")
    if i < 0:
        return line, "", {}
    text = line[i + 1:]
    fields = {}
    for w in text.split():
        j = w.find("=")
        if j > 0:
            fields[w[:j]] = w[j + 1:]
    return line[:i], text, fields


def heading_round(h_deg, digits):
    """A heading shown with ``digits`` decimals: rounded first (halves up, as the live
    page's JavaScript ``Math.round`` does), then wrapped into [0, 360), so 359.996 shows
    0.00 (2 digits) and 359.96 shows 0.0 (1 digit), never 360."""
    s = 10.0 ** digits
    return (math.floor(h_deg * s + 0.5) / s) % 360.0


def vec_text(x):
    """A 3-vector as the LIVE line writes it: ``0.0215,-0.0079,0.9998``."""
    return VEC % (x[0], x[1], x[2])


def live_line(t_ms, heading_deg, pitch_deg, roll_deg, dip_deg, fn, bn, flags, f, b, ya, ym,
              yg=None, w=None):
    """One LIVE line (tag included); ``heading_deg`` None prints ``-`` (heading undefined),
    ``yg``/``w`` None leave those words out."""
    h = "-" if heading_deg is None else "%.2f" % heading_round(heading_deg, 2)
    g = ""
    if yg is not None:
        g = " yg=" + vec_text(yg)
    if w is not None:
        g += " w=" + vec_text(w)
    return "LIVE " + LIVE % (t_ms, h, pitch_deg, roll_deg, dip_deg, fn, bn, flags, vec_text(f), vec_text(b),
                             vec_text(ya), vec_text(ym), g)


def live_values(fields):
    """The numbers of a LIVE line from its ``split`` fields: t_ms and flags int, the
    angles and norms float (``heading_deg`` None for ``-``), the LIVE_VECTORS lists of
    floats (None when absent: yg, w).  KeyError or ValueError on a malformed line."""
    h = fields["heading_deg"]
    out = {"t_ms": int(fields["t_ms"]), "flags": int(fields["flags"]),
           "heading_deg": None if h == "-" else float(h)}
    for k in ("pitch_deg", "roll_deg", "dip_deg", "fn", "bn"):
        out[k] = float(fields[k])
    for k in LIVE_VECTORS:
        t = fields.get(k)
        if t is None and k in ("f", "b", "ya", "ym"):
            raise KeyError(k)
        out[k] = None if t is None else [float(x) for x in t.split(",")]
    return out
