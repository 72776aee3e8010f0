"""Heap of the board package: what its entry points retain on a 32-bit MicroPython, and
whether a whole logging session runs in a small heap.

    python3 tools/bench_board_mem.py                  # all figures
    python3 tools/bench_board_mem.py --form mpy       # only the mpy-cross form
    python3 tools/bench_board_mem.py --heap 64K --no-wasm

1. On the WebAssembly MicroPython in tools/node (micropython.wasm, a 32-bit build, no
   ulab): ``gc.mem_alloc()`` after minus before ``import dipcal_device.apply``,
   ``import dipcal_device.main_log`` and ``import dipcal_device.selfcheck`` (the
   post-push check), each after gc.collect() and in a fresh interpreter, from .py
   sources and from mpy-cross bytecode; and the heap one ``apply()`` call allocates, and
   one ``rate()`` call with a gyro calibration.
   Apply after ``Calibrator.load`` is measured on the unix port (see below).
2. On the MicroPython unix port (.venv/bin/micropython, 64-bit: about twice a 32-bit
   board's heap per object) with ``-X heapsize``: ``main_log.run`` logs a guided
   12-pose session (still detection, log written to a file) from .mpy, fed by a small
   synthetic sensor and a fake clock, and whether it completes.  (Not on the wasm
   build: its conservative collector keeps what the C stack once pointed to, so a
   live-heap figure after work there is no measurement.)

3. With ``--rev2-drivers DIR`` (a folder holding micropython-lib's ``bmi270.py`` and
   ``bmm150.py``, or their ``bmi270/`` and ``bmm150/`` folders): the Nano 33 BLE Sense Rev2.
   The drivers are compiled to .mpy, standing in for the frozen modules of the board's
   firmware.  On the wasm build, the heap retained by ``import bmi270``, ``import bmm150``
   and dipcal's adapter ``import dipcal_device.bosch``; on the unix port, a 12-pose
   session through ``main_log.run`` on the simulated Rev2 (sim_bmi270 + sim_bmm150, fake
   clock), the heap counted above the interpreter with the simulator already built.
   (An imported .mpy keeps its bytecode and the BMI270's 8 KB blob in RAM, which a frozen
   module keeps in flash: the driver figures are what a board without them frozen pays.)

Needs: python3 tools/dev.py setup (the venv's micropython and mpy-cross, tools/node).
"""

import argparse
import os
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VBIN = os.path.join(ROOT, ".venv", "bin")

_PROBE_IMPORT = """
import gc
gc.collect(); a = gc.mem_alloc()
import {mod}
gc.collect(); b = gc.mem_alloc()
print("RESULT", b - a)
"""

_PROBE_APPLY = """
import gc, json
cal = {cal}
with open("calibration.json", "w") as fh:
    fh.write(json.dumps(cal))
del cal
gc.collect(); a = gc.mem_alloc()
from dipcal_device.apply import Calibrator
gc.collect(); b = gc.mem_alloc()
c = Calibrator.load("calibration.json")
gc.collect(); d = gc.mem_alloc()
ya = (0.02, -0.01, 1.0)
ym = (0.2, -0.1, -0.4)
c.apply(ya, ym)
gc.collect()
gc.disable()
e = gc.mem_alloc()
c.apply(ya, ym)
f = gc.mem_alloc()
gc.enable()
print("RESULT", b - a, d - a, f - e)
"""

_PROBE_RATE = """
import gc
from dipcal_device.apply import Calibrator
c = Calibrator({cal})
yg = (1.5, -2.0, 30.0)
c.rate(yg)
gc.collect()
gc.disable()
a = gc.mem_alloc()
c.rate(yg)
b = gc.mem_alloc()
gc.enable()
print("RESULT", b - a)
"""

# the session scripts' heap peak, sampled at each STATS and PROMPT line
_PEAK = """peak = [0]


def printer(line):
    if line.startswith("STATS") or line.startswith("PROMPT"):
        gc.collect()
        a = gc.mem_alloc() - base
        if a > peak[0]:
            peak[0] = a


"""

_SESSION = """
import sys
sys.path.insert(0, {mpy!r})
import gc
gc.collect()
base = gc.mem_alloc()
from dipcal_device import main_log
gc.collect()
imported = gc.mem_alloc() - base


class Clock:  # fake time: sleeping advances it, nothing waits
    t = 0

    def ticks_ms(self):
        return self.t

    def ticks_diff(self, a, b):
        return a - b

    def ticks_add(self, a, d):
        return a + d

    def sleep_ms(self, ms):
        self.t += ms


clock = Clock()
UPS = ((0, 0, 1), (0, -1, 0), (0, 0, -1), (0, 1, 0), (-1, 0, 0), (1, 0, 0), (0.7071, 0.7071, 0),
       (-0.7071, -0.7071, 0), (0.7071, 0, 0.7071), (-0.7071, 0, -0.7071), (0, 0.7071, 0.7071),
       (0, -0.7071, -0.7071))
seed = [12345]


def noise(a):
    seed[0] = (seed[0] * 1103515245 + 12345) & 0x3FFFFFFF
    return a * (seed[0] / 536870912.0 - 1.0)


def board():
    # The plan's 12 orientations in order: 1.5 s turning toward each, 2.5 s resting.
    i = clock.t // 4000
    if i >= len(UPS):
        i = len(UPS) - 1
    u = UPS[i]
    w = 0.3 if clock.t % 4000 < 1500 else 0.0
    a = (u[0] + noise(w) + noise(0.002), u[1] + noise(w) + noise(0.002), u[2] + noise(w) + noise(0.002))
    m = (0.2 * u[2] + noise(w) + noise(0.002), 0.1 + noise(w) + noise(0.002), -0.4 * u[0] + noise(0.002))
    return a, m


""" + _PEAK + """from dipcal_device.sensors import FunctionSensor
fs = FunctionSensor(board)
r = main_log.run(plan="12", sensor=fs, console=False, max_ms=60000, path={path!r}, clock=clock,
                 printer=printer, heap_probe=True)
gc.collect()
total = gc.mem_free() + gc.mem_alloc()
print("RESULT", r["reason"], r["poses"], imported, total - r["heap_free_min"] - base, peak[0])
"""


_SESSION_REV2 = """
import sys
sys.path.insert(0, {mpy!r})
import gc
import sim_motion as sim
import sim_bmi270
from dipcal_device import plans
motion = sim.guided_motion(plans.get("12").targets, hold_ms=2500, move_ms=1500)
clock, chips, bus = sim_bmi270.make_board(motion)
gc.collect()
base = gc.mem_alloc()
from dipcal_device import main_log
gc.collect()
imported = gc.mem_alloc() - base
""" + _PEAK + """r = main_log.run(plan="12", i2c=bus, console=False, max_ms=60000, path={path!r}, clock=clock,
                 printer=printer, heap_probe=True)
gc.collect()
total = gc.mem_free() + gc.mem_alloc()
opened = sys.modules.get("dipcal_device.bosch") is not None and "bmi270" in sys.modules
print("RESULT", r["reason"], r["poses"], imported, total - r["heap_free_min"] - base, peak[0], opened)
"""


def _rev2_drivers(folder, dest):
    """bmi270.py and bmm150.py of ``folder`` compiled into ``dest`` (.mpy, as frozen)."""
    sys.path[0:0] = [os.path.join(ROOT, "host"), os.path.join(ROOT, "shared_model")]
    from dipcal.errors import DipcalError
    from dipcal.simboard import boards
    try:
        found = boards.find_drivers(folder)
    except DipcalError as e:
        raise SystemExit("bench_board_mem: %s" % e)
    exe = os.path.join(VBIN, "mpy-cross")
    for name, path in found.items():
        subprocess.run([exe if os.path.exists(exe) else "mpy-cross", "-o",
                        os.path.join(dest, name[:-3] + ".mpy"), path], check=True)


def _example_cal(gyro=False):
    sys.path.insert(0, os.path.join(ROOT, "tests", "mp"))
    sys.path.insert(0, os.path.join(ROOT, "shared_model"))
    from _calfixtures import example_cal, gyro_cal
    from dipcal_model import calfile
    return calfile.board_copy(calfile.validate(gyro_cal() if gyro else example_cal()))


def _has_rate(root):
    with open(os.path.join(root, "shared_model", "dipcal_model", "model.py")) as fh:
        return "def rate(" in fh.read()


def _compile(dest, root):
    exe = os.path.join(VBIN, "mpy-cross")
    if not os.path.exists(exe):
        exe = shutil.which("mpy-cross")
    if exe is None:
        raise SystemExit("bench_board_mem: mpy-cross not found (python3 tools/dev.py setup)")
    for top, pkg in (("shared_model", "dipcal_model"), ("device", "dipcal_device"),
                     ("host/dipcal/simboard", "sensor")):
        out = os.path.join(dest, pkg) if pkg != "sensor" else dest
        if not os.path.isdir(out):
            os.makedirs(out)
        if not os.path.isdir(os.path.join(root, top, pkg)):
            continue
        for name in sorted(os.listdir(os.path.join(root, top, pkg))):
            if name.endswith(".py"):
                subprocess.run([exe, "-O3", "-s", pkg + "/" + name, "-o", os.path.join(out, name[:-3] + ".mpy"),
                                os.path.join(root, top, pkg, name)], check=True)


def _wasm(code, mpy_dir, tmp, root):
    node = shutil.which("node")
    if node is None:
        raise SystemExit("bench_board_mem: node not found")
    script = os.path.join(tmp, "probe.py")
    with open(script, "w") as fh:
        fh.write(code)
    cmd = [node, os.path.join(ROOT, "tools", "ulab_runner.mjs"), "--root", root, "--plain",
           "--exec", script]
    if mpy_dir:
        cmd[2:2] = ["--mpy", mpy_dir]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    for line in r.stdout.splitlines():
        if line.startswith("RESULT "):
            return line.split()[1:]
    raise SystemExit("bench_board_mem: the wasm probe failed:\n%s%s" % (r.stdout, r.stderr))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--form", choices=("py", "mpy", "both"), default="both",
                   help="source form for the wasm figures (default both)")
    p.add_argument("--heap", default="64K", help="unix-port heap for the session (default 64K)")
    p.add_argument("--micropython", default=os.path.join(VBIN, "micropython"), metavar="EXE",
                   help="unix-port executable for the session (default: the venv's, 64-bit; a unix port "
                   "you built with MICROPY_FORCE_32BIT=1 gives a 32-bit board's figure)")
    p.add_argument("--no-wasm", action="store_true", help="skip the 32-bit import figures")
    p.add_argument("--no-session", action="store_true", help="skip the unix-port session")
    p.add_argument("--rev2-drivers", metavar="DIR", help="also the Nano 33 BLE Sense Rev2: DIR holds "
                   "micropython-lib's bmi270.py and bmm150.py (compiled to .mpy, as frozen)")
    p.add_argument("--rev2-heap", default="512K", help="unix-port heap for the Rev2 session, which also holds "
                   "the simulator (default 512K)")
    p.add_argument("--root", default=ROOT, help="the tree whose shared_model/ and device/ are "
                   "measured, e.g. an older commit's `git archive` (default: this one)")
    args = p.parse_args(argv)
    tmp = tempfile.mkdtemp(prefix="dipcal-mem-")
    try:
        mpy = os.path.join(tmp, "mpy")
        root = os.path.abspath(args.root)
        _compile(mpy, root)
        if args.rev2_drivers:
            _rev2_drivers(args.rev2_drivers, mpy)
        print("sources: %s" % root)
        if not args.no_wasm:
            print("32-bit MicroPython (micropython.wasm, no ulab), gc.mem_alloc() retained:")
            forms = ("py", "mpy") if args.form == "both" else (args.form,)
            cal = repr(_example_cal())
            for form in forms:
                d = mpy if form == "mpy" else None
                for mod in ("dipcal_device.apply", "dipcal_device.main_log", "dipcal_device.selfcheck"):
                    n = int(_wasm(_PROBE_IMPORT.format(mod=mod), d, tmp, root)[0])
                    print("  %-4s import %-24s %7d bytes (%.1f KB)" % (form, mod, n, n / 1024.0))
                imp, loaded, per = [int(x) for x in _wasm(_PROBE_APPLY.format(cal=cal), d, tmp, root)]
                print("  %-4s one apply() call allocates %d bytes (its float results and "
                      "intermediates, no other object)" % (form, per))
                if _has_rate(root):  # an older tree (--root) may predate the gyro
                    n = int(_wasm(_PROBE_RATE.format(cal=repr(_example_cal(gyro=True))), d, tmp, root)[0])
                    print("  %-4s one rate() call allocates %d bytes (a gyro calibration: its float "
                          "results)" % (form, n))
            if args.rev2_drivers:
                print("Rev2 (drivers as .mpy, standing in for frozen), 32-bit wasm, retained:")
                for mod in ("bmi270", "bmm150", "dipcal_device.bosch"):
                    # the adapter after dipcal_device.sensors, which main_log has imported already
                    code = ("import dipcal_device.sensors\n" if mod == "dipcal_device.bosch" else "") + \
                        _PROBE_IMPORT.format(mod=mod)
                    n = int(_wasm(code, mpy, tmp, root)[0])
                    print("  mpy  import %-24s %7d bytes (%.1f KB)%s" % (
                        mod, n, n / 1024.0, " (beyond main_log's imports)" if mod.startswith("dipcal") else ""))
            # After a load, on the unix port: the wasm build's conservative collector keeps
            # what the C stack once pointed to, so a live figure after work there is no measure.
            mp = os.path.join(VBIN, "micropython")
            code = "import sys\nsys.path.insert(0, %r)\n" % mpy + _PROBE_APPLY.format(cal=cal)
            r = subprocess.run([mp, "-X", "heapsize=256K", "-c", code], capture_output=True, text=True,
                               timeout=300, cwd=tmp)
            res = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
            if res:
                imp, loaded, per = [int(x) for x in res[0].split()[1:]]
                print("64-bit unix port, .mpy: import dipcal_device.apply %d bytes, after "
                      "Calibrator.load %d bytes retained (the loaded calibration included)" % (imp, loaded))
        if not args.no_session:
            mp = args.micropython
            if not os.path.exists(mp):
                print("bench_board_mem: --micropython %s does not exist" % mp)
                return 2
            bits = subprocess.run([mp, "-c", "import sys; print(64 if sys.maxsize > 2**32 else 32)"],
                                  capture_output=True, text=True, timeout=60).stdout.strip() or "?"
            r = subprocess.run([mp, "-X", "heapsize=" + args.heap, "-c",
                                _SESSION.format(mpy=mpy, path="log12.csv")],
                               capture_output=True, text=True, timeout=600, cwd=tmp)
            res = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
            print("main_log.run: a guided 12-pose session (synthetic still poses, fake clock, log "
                  "to a file), .mpy, %s-bit unix port (%s), -X heapsize=%s:" % (bits, mp, args.heap))
            if res:
                print("  %s, %s poses; heap above the bare interpreter: %s bytes after import, peak live "
                      "%s (every 50 samples), %s (at prompts)" % tuple(res[0].split()[1:]))
            else:
                err = (r.stderr.strip().splitlines() or r.stdout.strip().splitlines() or ["?"])[-1]
                print("  did not run to the end: %s" % err)
            if args.rev2_drivers:
                r = subprocess.run([mp, "-X", "heapsize=" + args.rev2_heap, "-c",
                                    _SESSION_REV2.format(mpy=mpy, path="log12r2.csv")],
                                   capture_output=True, text=True, timeout=900, cwd=tmp)
                res = [ln for ln in r.stdout.splitlines() if ln.startswith("RESULT ")]
                print("Rev2: main_log.run, a guided 12-pose session on the simulated BMI270 + BMM150 (fake "
                      "clock, drivers as .mpy), %s-bit unix port, -X heapsize=%s:" % (bits, args.rev2_heap))
                if res:
                    f = res[0].split()[1:]
                    print("  %s, %s poses, read through bmi270 + bmm150: %s; heap above the interpreter and "
                          "the simulator: %s bytes after import, peak live %s (every 50 samples), %s (at "
                          "prompts)" % (f[0], f[1], f[5], f[2], f[3], f[4]))
                else:
                    err = (r.stderr.strip().splitlines() or r.stdout.strip().splitlines() or ["?"])[-1]
                    print("  did not run to the end: %s" % err)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
