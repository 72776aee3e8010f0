#!/usr/bin/env python3
"""Run the suite's fuzz properties (tests/host/test_fuzz*.py) longer, and say what they found.

The suite runs each property with a fixed number of examples and a fixed seed; this runs
the same properties with ``--examples`` per property and a new seed (printed, so a finding
can be replayed with ``--seed``).  For each property that fails it prints the failing
input hypothesis shrank it to, and the assertion.

Usage:  .venv/bin/python tools/fuzz.py [--examples 20000] [--seed S] [-k SUBSTR]
"""

import argparse
import os
import random
import re
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=20000, help="examples per property (default 20000)")
    ap.add_argument("--seed", type=int, default=None, help="seed (default: a new one, printed)")
    ap.add_argument("-k", default=None, help="only properties whose name contains this")
    args = ap.parse_args(argv)
    seed = args.seed if args.seed is not None else random.randrange(2 ** 31)
    env = dict(os.environ, DIPCAL_FUZZ_EXAMPLES=str(args.examples), DIPCAL_FUZZ_SEED=str(seed))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--hypothesis-show-statistics",
           "-o", "addopts=", os.path.join("tests", "host", "test_fuzz.py")]
    if args.k:
        cmd += ["-k", args.k]
    print("fuzz: %d examples per property, seed %d" % (args.examples, seed))
    t0 = time.monotonic()
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True)
    out = r.stdout + r.stderr
    # pytest prints one block per failing test: its name, the shrunk input, the assertion
    parts = re.split(r"\n_{3,} (test_\w+) _{3,}\n", out)
    for name, block in zip(parts[1::2], parts[2::2]):
        case = re.findall(r"Failing test case: (.*?)(?:\n\s*\n|Explanation|You can reproduce)", block, re.S)
        err = [ln.strip() for ln in block.splitlines() if ln.startswith("E  ")][:6]
        print("\nFOUND in %s:" % name)
        for c in case[:1]:
            print("  input: " + " ".join(ln.strip().lstrip("E").strip() for ln in c.splitlines()).strip())
        for ln in err:
            print("  " + ln)
    print("\nproperties (examples run; exit codes seen):")
    for name, body in re.findall(r"tests/host/test_fuzz\.py::(\w+):\n(.*?)(?=\ntests/host/|\Z)", out, re.S):
        counts = re.findall(r"- (\d+) passing, (\d+) failing", body)
        ok = sum(int(a) for a, _ in counts)
        bad = sum(int(b) for _, b in counts)
        events = ", ".join("%s %s" % (e.strip(), p) for p, e in re.findall(r"\* ([\d.]+%), (exit \S+)", body))
        print("  %-48s %7d passing %4d failing  %s" % (name, ok, bad, events))
    summary = [ln for ln in out.splitlines() if re.search(r"\d+ (passed|failed)", ln)]
    print("\n%s in %.0f s (seed %d); %s" % (summary[-1].strip("= ") if summary else "no summary",
                                          time.monotonic() - t0, seed,
                                          "nothing found" if r.returncode == 0 else "replay: --seed %d" % seed))
    return r.returncode


if __name__ == "__main__":
    sys.exit(main())
