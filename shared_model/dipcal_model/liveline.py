"""The LIVE line of the console protocol (dipcal_model.console): ``dipcal_device.live``
writes it with ``live_line``, ``dipcal live`` reads it with ``live_values``; and the one
rule for showing a heading, ``heading_round``.  Apart from console so that the logger,
which imports console, does not carry this code in its heap.

Example::

    from dipcal_model import console, liveline
    line = liveline.live_line(1234, 359.996, 1.0, -0.5, 54.6, 1.0, 1.0, 0, f, b, ya, ym)
    liveline.live_values(console.split(line)[2])["heading_deg"] == 0.0
"""

import math

LIVE = ("t_ms=%d heading_deg=%s pitch_deg=%.2f roll_deg=%.2f dip_deg=%.2f fn=%.4f bn=%.4f "
        "flags=%d f=%s b=%s ya=%s ym=%s%s")
VEC = "%.4f,%.4f,%.4f"
# the LIVE line's 3-vectors: raw (ya, ym, yg) and calibrated (f, b, w); yg and w optional
LIVE_VECTORS = ("f", "b", "ya", "ym", "yg", "w")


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
