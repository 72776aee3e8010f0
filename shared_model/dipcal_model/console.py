"""The board's console line protocol: what the logger and the self-check print, what
``dipcal record`` and ``dipcal push`` read.  One line per event, the tag, a space, the text::

    LOG <text>       a line of the dipcal-log file (only when streaming: out='serial'|'both')
    RAW <text>       a line of the raw-sample log (streaming with raw=True)
    MOVE <text>      a line of the moves file (the gyro samples between poses; moves=True)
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
                     written by ``liveline.live_line``, read back by ``liveline.live_values``
                     (dipcal_model.liveline: the LIVE line's code, apart so the logger's heap
                     does not carry it)

Example::

    from dipcal_model import console
    tag, text, fields = console.split("DONE reason=complete poses=12 new=12 path=-")
    fields["reason"] in console.REASONS
"""

TAGS = ("LOG", "RAW", "MOVE", "PROMPT", "POSE", "PROGRESS", "COVERAGE", "INFO", "WARN", "ERROR", "STATS", "DONE")
REASONS = ("complete", "stopped", "timeout", "max_poses", "log_full", "error")
CHECK_PREFIX = "DIPCAL-CHECK "

POSE = "k=%d target=%s n=%d t_ms=%d up=%.3f,%.3f,%.3f%s"
PROGRESS = "done=%d total=%d taken=%s remaining=%s"
PROGRESS_FREE = "done=%d total=%d"
COVERAGE = "covered=%d total=%d%s gap_deg=%.1f missing=%s"
STATS = "loops=%d loop_us_mean=%d loop_us_max=%d late=%d heap_free_min=%s"
DONE = "reason=%s poses=%d new=%d path=%s"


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
