#!/usr/bin/env python3
"""Benchmark of the host's log reading and of the whole ``dipcal fit`` command (a script, not a test).

For each size N (default 10^5 and 10^6 raw rows of random orientations, ``dipcal simulate
--n N``: a 72 MB log at 10^6) it runs, each in a fresh process so the peak memory is that
process's own (``os.wait4`` rusage, ru_maxrss):

* ``load``: ``dipcal.poses.load`` of the log alone (numpy reading, sources as arrays);
* ``fit``: the whole command ``dipcal fit LOG -o CAL --dip D`` (start-up, reading, solver,
  writing), wall time and peak memory, and the size of the calibration it wrote (``cal kB``:
  it must not grow with N -- no per-row arrays in the file);

then the growth of each from the smallest to the largest N (linear scale: close to the
ratio of the sizes).  Targets (issue 8 §7): fit of 10^6 rows <= 10 s and <= 600 MB.

Usage:  .venv/bin/python tools/bench_io.py [--sizes 100000,1000000] [--keep DIR]
"""

import argparse
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.dirname(sys.executable)
DIPCAL = os.path.join(BIN, "dipcal")

LOAD_CODE = "import sys\nfrom dipcal import poses\nP = poses.load([sys.argv[1]])\nprint(len(P))\n"


def machine():
    model = ""
    try:
        for line in subprocess.run(["lscpu"], capture_output=True, text=True).stdout.splitlines():
            if line.startswith("Model name"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return "%s, %d cores, %s, Python %s; load average %.2f %.2f %.2f" % (
        model or platform.processor(), os.cpu_count(), platform.machine(), platform.python_version(), *load)


def timed(cmd):
    """(wall s, peak MB, exit code, stdout) of one child process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    out = p.stdout.read()
    _, status, ru = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    return wall, ru.ru_maxrss / 1024.0, p.returncode, out.decode("utf-8", "replace")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000")
    ap.add_argument("--keep", default=None, help="folder for the logs (default: a temporary one, removed)")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",")]
    work = args.keep or tempfile.mkdtemp(prefix="dipcal-bench-io-")
    os.makedirs(work, exist_ok=True)
    print("machine: " + machine())
    print("%10s %8s | %8s %9s | %8s %9s %7s  %s" % ("rows", "log MB", "load s", "load MB", "fit s", "fit MB",
                                                     "cal kB", "fit result"))
    rows = []
    try:
        for n in sizes:
            log = os.path.join(work, "raw_%d.csv" % n)
            if not os.path.exists(log):
                r = subprocess.run([DIPCAL, "simulate", "-o", log, "--truth", log + ".truth.json", "--n", str(n),
                                    "--seed", "1"], capture_output=True, text=True)
                if r.returncode:
                    sys.exit("simulate failed: " + r.stderr)
            mb = os.path.getsize(log) / 1e6
            lw, lm, lrc, lout = timed([sys.executable, "-c", LOAD_CODE, log])
            cal = os.path.join(work, "cal_%d.json" % n)
            fw, fm, frc, fout = timed([DIPCAL, "fit", log, "-o", cal, "--dip", "54.9", "--force"])
            verdict = [ln.strip() for ln in fout.splitlines() if "verdict" in ln or "error" in ln][-1:]
            kb = os.path.getsize(cal) / 1e3 if os.path.exists(cal) else float("nan")
            print("%10d %8.1f | %8.2f %9.0f | %8.2f %9.0f %7.1f  %s" % (n, mb, lw, lm, fw, fm, kb,
                                                                     (verdict[0] if verdict else "exit %d" % frc)[:60]))
            rows.append((n, lw, lm, fw, fm))
        if len(rows) >= 2:
            (n0, l0, _, f0, _), (n1, l1, _, f1, _) = rows[0], rows[-1]
            print("growth %d -> %d rows (x%.0f): load x%.1f, fit x%.1f" % (n0, n1, n1 / n0, l1 / l0, f1 / f0))
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
