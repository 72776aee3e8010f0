"""Loop time and heap of the pose logger (run under the MicroPython unix port, or CPython).

    micropython -X heapsize=512K tools/bench_logger.py     # from the repo root (.py sources)
    micropython -X heapsize=128K tools/bench_logger.py --path=DIR   # DIR: mpy-cross'd modules
    python tools/bench_logger.py [--root=DIR] [--path=DIR] [--windows=500,1000,2000] [--help]

Options (MicroPython has no argparse: --name=value only):
  --root=DIR      the repository (default .)
  --path=DIR      a folder searched first (e.g. mpy-cross compiled modules)
  --windows=LIST  still windows in ms for the per-step figure (default 500,1000,2000):
                  the step must cost the same at every window length
  --help          this text

The session runs on the simulated LSM9DS1 (host/dipcal/simboard/sensor/sim_lsm9ds1.py) with a fake clock, so
only the logger's own processing time is measured (with time.ticks_us), never sleeps.
Three numbers separate the logger from the simulator:
  logger step, trivial sensor: read of a cached sample + still detector + bookkeeping (the
                               median step, robust to other jobs; mean and max too), with
                               the gyro moves off, polled (one row a step to NAME_moves.csv)
                               and from a FIFO (2-3 rows a step: 119 Hz at 20 ms a step)
  sim read:                    the simulator answering 3 register reads (not on a board)
  full step, simulated chip:   the micropython-lib adapter on the simulated bus
"""

import sys
import time

USAGE = """usage: bench_logger.py [--root=DIR] [--path=DIR] [--windows=500,1000,2000] [--repeat=3] [--help]

Loop time and heap of the pose logger on the simulated LSM9DS1 (fake clock).
  --root=DIR      the repository (default .)
  --path=DIR      a folder searched first (e.g. mpy-cross compiled modules)
  --windows=LIST  still windows in ms for the per-step figure (default 500,1000,2000):
                  the step must cost the same at every window length
  --repeat=N      sessions per window; the best mean is printed (other jobs on the
                  machine only ever add time)"""

ROOT = "."
WINDOWS = (500, 1000, 2000)
STEPS = 3000   # logger steps per session of the per-step figure (60 s at 20 ms)
REPEAT = 3
for a in sys.argv[1:]:
    if a in ("-h", "--help"):
        print(USAGE)
        sys.exit(0)
    if a.startswith("--root="):
        ROOT = a[7:]
    elif a.startswith("--windows="):
        WINDOWS = tuple([int(x) for x in a[10:].split(",")])
    elif a.startswith("--repeat="):
        REPEAT = int(a[9:])
    elif not a.startswith("--path="):
        print("bench_logger: unknown option %s (see --help)" % a)
        sys.exit(2)
for p in ("shared_model", "device", "host/dipcal/simboard/sensor", "tests/mp"):
    sys.path.insert(0, ROOT + "/" + p)
for a in sys.argv[1:]:
    if a.startswith("--path="):  # e.g. a folder of mpy-cross compiled modules, searched first
        sys.path.insert(0, a[7:])

try:
    import gc
except ImportError:
    gc = None

MP = sys.implementation.name != "cpython"


def _alloc():
    if gc is None or not hasattr(gc, "mem_alloc"):
        return None
    gc.collect()
    return gc.mem_alloc()


def _us():
    if hasattr(time, "ticks_us"):
        return time.ticks_us()
    return int(time.perf_counter() * 1e6)


def _dus(a, b):
    if hasattr(time, "ticks_diff"):
        return time.ticks_diff(a, b)
    return a - b


def _fresh_dir():
    """A new folder for this run's logs (the logger keeps old logs, so never reuse one)."""
    if not MP:
        import _simkit
        return _simkit.tmp_dir("bench")
    import os
    base = "/tmp/dipcal-bench-%d" % (time.ticks_us() & 0x3FFFFFFF)
    os.mkdir(base)
    return base


def _cleanup(d):
    import os
    for name in os.listdir(d):
        os.remove(d + "/" + name)
    os.rmdir(d)


class FifoSensor:
    """A sensor with the FIFO reader's interface (gyro_buf, gyro_n, gyro_fifo_hz): 2, 2, 3,
    ... drained gyro samples a step (119 Hz at 20 ms a step), the newest also in out."""

    def __init__(self, s):
        from dipcal_model.buf import zeros
        self.s = s
        self.has_gyro = True
        self.meta = dict(s.meta)
        self.meta["gyro_source"] = "fifo"
        self.noise = s.noise
        self.mag_per_gauss = s.mag_per_gauss
        self.gyro_buf = zeros(96)
        self.gyro_n = 0
        self.gyro_overruns = 0
        self.gyro_fifo_hz = 119.0
        self._k = 0

    def read(self, out):
        s = self.s
        self._k += 1
        n = 3 if self._k % 3 == 0 else 2
        b = self.gyro_buf
        for j in range(n):
            s.read(out)
            b[3 * j] = out[6]
            b[3 * j + 1] = out[7]
            b[3 * j + 2] = out[8]
        self.gyro_n = n


def _median(hist, n):
    seen = 0
    for i in range(len(hist)):
        seen += hist[i]
        if 2 * seen >= n:
            return i
    return len(hist) - 1


def _size(path):
    import os
    return os.stat(path)[6]


def _rows(path):
    n = 0
    with open(path) as fh:
        for line in fh:
            if line[:1].isdigit():
                n += 1
    return n


def main():
    a0 = _alloc()
    from dipcal_device import logger, sensors, still, plans  # noqa: F401
    from dipcal_model import logfile  # noqa: F401
    a1 = _alloc()
    import _simkit as sim
    a2 = _alloc()
    print("platform: %s %s" % (sys.implementation.name, ".".join([str(x) for x in sys.implementation.version[:3]])))
    if a0 is not None:
        print("heap after import of dipcal_device.logger/sensors/still/plans + logfile: %d bytes" % (a1 - a0))
        print("simulator module (tests only): %d bytes" % (a2 - a1))

    # --- 1. logger step with a trivial sensor (cycling 64 cached noisy samples)
    rng = sim.Rng(9)
    cache = []
    for i in range(64):
        cache.append(((0.02 + 0.002 * rng.gauss(), -0.01 + 0.002 * rng.gauss(), 1.0 + 0.002 * rng.gauss()),
                      (0.21 + 0.0025 * rng.gauss(), -0.05 + 0.0025 * rng.gauss(), -0.43 + 0.0025 * rng.gauss()),
                      (1.2 + 0.08 * rng.gauss(), -2.3 + 0.08 * rng.gauss(), 0.7 + 0.08 * rng.gauss())))
    k = [0]

    def fn():
        k[0] = (k[0] + 1) & 63
        return cache[k[0]]

    fs = sensors.FunctionSensor(fn)
    fifo = FifoSensor(fs)
    d = _fresh_dir()
    from array import array
    hist = array("i", [0] * 4096)   # steps per microsecond (the last bin: 4095 us and more)
    for still_ms in WINDOWS:
        for mode in ("off", "poll", "fifo"):
            best = None
            for rep in range(REPEAT):
                clock = sim.SimClock()
                path = d + "/bench_log%d_%s_%d.csv" % (still_ms, mode, rep)
                # a budget no session here reaches: every step after the pose writes its rows
                sess = logger.Session(fifo if mode == "fifo" else fs, plan="free", out="file",
                                      path=path, clock=clock, printer=lambda s: None,
                                      until_complete=False, still_ms=still_ms, moves=mode != "off",
                                      moves_max_bytes=1 << 24)
                # the body of run(): one pose (the board never moves), then its moves
                sess.start()
                for i in range(len(hist)):
                    hist[i] = 0
                total = 0
                most = 0
                for i in range(STEPS):
                    clock.sleep_ms(sess.sample_ms)
                    now = clock.ticks_ms()
                    t0 = _us()
                    sess.step(now)
                    dt = _dus(_us(), t0)
                    hist[dt if dt < 4095 else 4095] += 1
                    total += dt
                    if dt > most:
                        most = dt
                sess.writer.close()
                r = (_median(hist, STEPS), total // STEPS, most, sess.n_poses,
                     _rows(path[:-4] + "_moves.csv") if mode != "off" else 0)
                if best is None or r[0] < best[0]:
                    best = r
            print("logger step, trivial sensor, window %.1f s (%d samples), moves %s: median %d us, "
                  "mean %d us, max %d us over %d steps, best median of %d (the mean and max include "
                  "the pose and the flushes); %d pose, %d moves rows"
                  % (still_ms / 1000.0, sess.window_n, mode, best[0], best[1], best[2], STEPS, REPEAT,
                     best[3], best[4]))

    # --- 2. simulated chip alone
    targets = plans.get("12").targets
    motion = sim.guided_motion(targets)
    clock, chip, bus = sim.make_board(motion)
    from dipcal_device.lsm9ds1reg import LSM9DS1
    hw = LSM9DS1(bus)
    out = [0.0] * 9
    n = 500
    t0 = _us()
    for i in range(n):
        clock.sleep_ms(20)
        hw.read(out)
    sim_us = _dus(_us(), t0) // n
    print("sim read (3 register reads answered by the simulator, not on a board): %d us" % sim_us)

    # --- 3. full guided 12-pose session on the simulated chip, heap probed at every 50th loop:
    # moves polled (the reader without FIFO), then drained from the chip's FIFO at 119 Hz
    sess = s = hw = None   # the sessions above: not counted in the heap figures below
    for fifo in (False, True):
        sess = s = hw = None
        clock, chip, bus = sim.make_board(motion)
        hw = LSM9DS1(bus, fifo=fifo)
        b0 = _alloc()
        path = d + "/bench_log12%s.csv" % ("_fifo" if fifo else "")
        sess = logger.Session(hw, plan="12", out="file", path=path, clock=clock,
                              printer=lambda s: None, heap_probe=True, moves_max_bytes=1 << 24)
        b1 = _alloc()
        s = sess.run(max_ms=motion.duration_ms + 3000)
        b2 = _alloc()
        mp = path[:-4] + "_moves.csv"
        print("guided 12-pose session (%s reader%s, moves %s): %s, %d poses, %d loops at %d ms/sample, "
              "late %d; moves file %d rows, %d bytes (log %d bytes)"
              % (hw.meta["driver"], ", FIFO at %g Hz" % hw.gyro_fifo_hz if fifo else "",
                 "fifo" if fifo else "poll", s["reason"], s["poses"], s["loops"], sess.sample_ms,
                 s["late"], _rows(mp), _size(mp), _size(path)))
        print("full step, simulated chip: mean %d us, max %d us (max: a pose, or a gc pause)"
              % (s["loop_us_mean"], s["loop_us_max"]))
        print("sampling budget at %d ms/sample: %d us; mean full step uses %.1f %% of it"
              % (sess.sample_ms, sess.sample_ms * 1000, 100.0 * s["loop_us_mean"] / (sess.sample_ms * 1000)))
        if b0 is not None:
            print("heap: Session object (ring buffer %d samples x %d floats, pose tables) %d bytes"
                  % (sess.window_n, sess.k, b1 - b0))
            if s["heap_free_min"] is not None:
                total = gc.mem_free() + gc.mem_alloc()
                print("heap: peak live during the session (gc.collect every 50 samples) %d bytes above "
                      "the level before the Session was made" % (total - s["heap_free_min"] - b0))
            print("heap: live after the session %d bytes" % (b2 - b0))
    _cleanup(d)


main()
