"""Heap retained by importing each module of the sensor path, on MicroPython.

Usage: python3 tools/bench_sensor.py [-h] [--no-wasm] [--root REPO] [--module M --path DIR]

``--module lsm9ds1 --path DIR`` measures another module the same way, e.g. micropython-lib's
driver (which the default path no longer needs) from the folder DIR that holds it.

Each import runs in a fresh interpreter: ``gc.mem_alloc()`` after minus before, each after
``gc.collect()``, from ``.py`` source (compiled on import, as ``dipcal install`` without
``--mpy`` leaves it).  Two builds:

* unix: the 64-bit MicroPython unix port (``micropython`` next to this Python);
* wasm: the 32-bit WebAssembly build in tools/node, run by tools/ulab_runner.mjs (needs
  Node and ``npm ci`` in tools/node).  That build keeps docstrings and does not reclaim
  garbage made inside a call, so its figures are an upper bound.

Also the construction of dipcal's own reader on the simulated bus (unix only).
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MODULES = ("dipcal_device.lsm9ds1reg", "dipcal_device.sensors", "dipcal_device.drivers",
           "dipcal_device.cpbus", "dipcal_device.main_log")
_PROBE = ("import gc\n"
          "def test_probe():\n"
          "    gc.collect()\n"
          "    a0 = gc.mem_alloc()\n"
          "    import {mod}\n"
          "    gc.collect()\n"
          "    print('RETAINED %d' % (gc.mem_alloc() - a0))\n")


def _micropython():
    exe = shutil.which("micropython", path=os.path.dirname(sys.executable) + os.pathsep
                       + os.environ.get("PATH", ""))
    if exe is None:
        sys.exit("bench_sensor: no `micropython` command; run `python3 tools/dev.py setup` first")
    return exe


def unix_import(exe, root, mod, extra=()):
    code = ("import sys, gc\nsys.path[:0] = %r\ngc.collect()\na = gc.mem_alloc()\n"
            "import %s\ngc.collect()\nprint(gc.mem_alloc() - a)\n"
            % ([root + "/device", root + "/shared_model"] + list(extra), mod))
    r = subprocess.run([exe, "-X", "heapsize=1M", "-c", code], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        return "error: " + (r.stderr.strip().splitlines() or ["?"])[-1]
    return int(r.stdout.strip())


def unix_reader_object(exe, root):
    code = ("import sys, gc\nsys.path[:0] = [%r, %r, %r, %r]\n"
            "import _simkit as sim\nfrom dipcal_device.lsm9ds1reg import LSM9DS1\n"
            "clock, chip, bus = sim.make_board(sim.Motion(sim.orientation((0, 0, 1))).still(500))\n"
            "bus.readfrom_mem(0x6B, 0x0F, 1)\ngc.collect()\na = gc.mem_alloc()\ns = LSM9DS1(bus)\n"
            "gc.collect()\nprint(gc.mem_alloc() - a, len(bus.writes))\n"
            % (root + "/device", root + "/shared_model", root + "/host/dipcal/simboard/sensor", root + "/tests/mp"))
    r = subprocess.run([exe, "-X", "heapsize=1M", "-c", code], capture_output=True, text=True, timeout=120)
    if r.returncode != 0:
        return None
    b, n = r.stdout.split()
    return int(b), int(n)


def wasm_import(node, root, mod, tmp):
    test = os.path.join(tmp, "test_probe_%s.py" % mod.replace(".", "_"))
    with open(test, "w") as fh:
        fh.write(_PROBE.format(mod=mod))
    r = subprocess.run([node, os.path.join(ROOT, "tools", "ulab_runner.mjs"), "--root", root, test],
                       capture_output=True, text=True, timeout=300)
    m = re.search(r"RETAINED (\d+)", r.stdout)
    if not m:
        return "error: " + (r.stdout + r.stderr).strip()[-200:]
    return int(m.group(1))


def main(argv=None):
    p = argparse.ArgumentParser(prog="bench_sensor.py", description=__doc__.split("\n\n")[0])
    p.add_argument("--no-wasm", action="store_true", help="only the unix port")
    p.add_argument("--root", default=ROOT, help="the repository to measure (default: this one)")
    p.add_argument("--module", action="append", default=[], metavar="M",
                   help="also measure module M (unix only), found in --path")
    p.add_argument("--path", action="append", default=[], metavar="DIR",
                   help="a folder added to sys.path for --module")
    args = p.parse_args(argv)
    for d in args.path:
        if not os.path.isdir(d):
            p.error("--path %s: no such folder" % d)
    root = os.path.abspath(args.root)
    exe = _micropython()
    node = None if args.no_wasm else shutil.which("node")
    wasm_ok = node is not None and os.path.isdir(os.path.join(ROOT, "tools", "node", "node_modules"))
    print("sensor-path import heap (bytes retained; .py source; fresh interpreter each), %s" % root)
    print("%-28s %14s %14s" % ("import", "unix 64-bit", "wasm 32-bit" if wasm_ok else "(no wasm)"))
    with tempfile.TemporaryDirectory() as tmp:
        for mod in MODULES:
            if not os.path.exists(os.path.join(root, "device", *mod.split("."))) and \
                    not os.path.exists(os.path.join(root, "device", *mod.split(".")) + ".py"):
                print("%-28s %14s" % (mod, "(absent)"))
                continue
            u = unix_import(exe, root, mod)
            w = wasm_import(node, root, mod, tmp) if wasm_ok else ""
            print("%-28s %14s %14s" % (mod, u, w))
    for mod in args.module:
        print("%-28s %14s %14s" % (mod, unix_import(exe, root, mod, [os.path.abspath(d) for d in args.path]), ""))
    obj = unix_reader_object(exe, root)
    if obj:
        print("LSM9DS1(bus) on the simulated bus, unix: %d bytes (with the simulator's log of %d "
              "register writes)" % obj)
    return 0


if __name__ == "__main__":
    sys.exit(main())
