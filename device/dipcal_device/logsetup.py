"""Setting up a logger Session (dipcal_device.logger): options checked against their
defaults, buffers allocated (the still detector's ring first: it is the largest block),
the plan, the pose table and the log's writer (dipcal_device.logio) made.  Imported by Session.__init__ for that call only.

Example::

    from dipcal_device import logsetup
    sorted(logsetup.OPTIONS)      # every Session keyword beyond sensor, plan, out, path
"""

from dipcal_model.buf import zeros
from dipcal_device import logio, plans, poses, shims, still

# Session options beyond sensor, plan, out, path, with their defaults (see Session).
OPTIONS = {
    "still_ms": 1000, "sample_ms": 20, "min_angle_deg": 20.0, "min_heading_deg": 45.0,
    "field_h_gauss": 0.2, "match_deg": 30.0, "tolerance": None, "use_mag": True,
    "extras": False, "raw": False, "raw_path": None, "max_poses": None, "max_bytes": 65536,
    "reserve_bytes": 8192, "append": False, "led": None, "console": None, "clock": None,
    "printer": None, "statvfs": None, "meta": None, "remind_ms": 20000,
    "until_complete": True, "min_poses": 12, "heap_probe": False, "moves": None,
    "moves_max_bytes": 32768,
}


def setup(s, sensor, plan, out, path, options):
    """Fill in the new Session ``s``; ValueError for an unknown option or a bad value."""
    for k in options:
        if k not in OPTIONS:
            raise ValueError("unknown logger option %r; known: %s" % (k, ", ".join(sorted(OPTIONS))))
    for k in OPTIONS:
        setattr(s, k, options.get(k, OPTIONS[k]))
    if "still_ms" not in options:   # a sensor may ask for a longer window (bosch: the BMM150)
        s.still_ms = max(s.still_ms, getattr(sensor, "still_ms", 0))
    if out not in ("file", "serial", "both", "auto"):
        raise ValueError("out must be 'file', 'serial', 'both' or 'auto', got %r" % (out,))
    sample_ms = s.sample_ms
    if sample_ms < 1:
        raise ValueError("sample_ms must be >= 1, got %r" % (sample_ms,))
    if s.still_ms < 3 * sample_ms:
        raise ValueError("still_ms (%d) must cover at least 3 samples of %d ms" % (s.still_ms, sample_ms))
    s.sensor = sensor
    s.has_gyro = bool(getattr(sensor, "has_gyro", False))
    # the gyro moves between poses (NAME_moves.csv): on by default with a gyro
    if s.moves is None:
        s.moves = s.has_gyro
    if s.moves not in (True, False):
        raise ValueError("moves must be True or False, got %r" % (s.moves,))
    if s.moves and not s.has_gyro:
        raise ValueError("moves=True needs a sensor with a gyro (this one has none); leave moves out")
    if not isinstance(s.moves_max_bytes, int) or s.moves_max_bytes < 4096:
        raise ValueError("moves_max_bytes must be a whole number of bytes >= 4096, got %r"
                         % (s.moves_max_bytes,))
    s.gyro_fifo = s.moves and hasattr(sensor, "gyro_n")   # every sample the chip made
    s.k = 9 if s.has_gyro else 6
    s.window_n = int(s.still_ms // sample_ms)
    # Long-lived buffers first (the ring is the largest block), then everything else.
    if s.tolerance is None:
        s.tolerance = 3.0 if str(plan) == "free" else 1.0
    s._sample = zeros(9)
    s.det = still.StillDetector(s.window_n, sensor.noise, s.has_gyro, s.tolerance,
                                   s.use_mag)
    s._mean = zeros(s.k)
    s._sd = zeros(s.k)
    s.plan = plans.get(plan)
    s.guided = len(s.plan.targets) > 0
    if s.max_poses is None:
        s.max_poses = 2 * len(s.plan.targets) if s.guided else 48
    if s.max_poses < 1:
        raise ValueError("max_poses must be >= 1")
    s.poses = poses.Poses(s.plan, s.max_poses, sensor.meta.get("sensor", "IDENTITY"),
                             s.field_h_gauss * getattr(sensor, "mag_per_gauss", 1.0),
                             s.min_heading_deg)
    s.path = path
    if not s.raw_path:  # dipcal_log.csv -> dipcal_log_raw.csv
        s.raw_path = path[:-4] + "_raw.csv" if path.endswith(".csv") else path + "_raw"
    if s.led is not None and not hasattr(s.led, "set"):
        from dipcal_device.led import Led
        s.led = Led(s.led)
    s.clock = s.clock or shims.Clock()
    s.printer = s.printer or print
    s.meta = s.meta or {}  # extra header keys of the log
    s.writer = logio.LogWriter(out, path, s.raw_path if s.raw else None, columns(s.has_gyro),
                               s.k, s.max_bytes, s.printer)
    s._plan_cover = None
    s._bias_relearned = 0
    s.n_new = 0        # poses taken in this session
    s.current = 0      # index of the prompted target
    s.reason = None
    s._stop = False
    s._repeat = False
    s._armed = True
    s._t0 = 0
    s._last_event = 0
    s._mag_warned = False
    s._blink_until = None
    # loop statistics
    s.loops = 0
    s.work_us_sum = 0
    s.work_us_max = 0
    s.late = 0
    s.heap_free_min = None


def columns(has_gyro):
    """The log's columns: time, pose, target, count, means, sds.  Its own copy of
    dipcal_model.logfile.columns (tests/mp/test_logfile holds them equal): importing
    logfile here would raise the session's peak heap (tools/bench_board_mem.py: the
    12-pose session no longer ran in a 96K heap)."""
    c = ["t_ms", "pose", "target", "n", "ax", "ay", "az", "mx", "my", "mz"]
    if has_gyro:
        c += ["gx", "gy", "gz"]
    c += ["ax_sd", "ay_sd", "az_sd", "mx_sd", "my_sd", "mz_sd"]
    if has_gyro:
        c += ["gx_sd", "gy_sd", "gz_sd"]
    return c
