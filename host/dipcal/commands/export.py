"""``dipcal export CALIB.json --to TARGET -o FILE``: the calibration for other firmware.

Targets (all from one internal form, ``f = A (y_a - h_a)``, ``b = B (y_m - h_m)``):
``c`` (one C99 header), ``micropython`` (one .py module), ``mag_cal`` (JSON for
circuitpython-mag-cal).  Prints what the file holds and exactly what it drops.

Example::

    $ dipcal export calibration.json --to c -o dipcal_calibration.h
"""

import argparse
import os

from dipcal import export, files
from dipcal.errors import DipcalError


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("calibration", metavar="CALIB.json", help="calibration written by `dipcal fit`")
    p.add_argument("--to", required=True, choices=tuple(export.TARGETS), metavar="TARGET",
                   help="; ".join("%s: %s" % (k, v[2]) for k, v in export.TARGETS.items()))
    p.add_argument("-o", "--output", metavar="FILE",
                   help="file to write (default: the target's usual name, e.g. dipcal_calibration.h)")
    p.add_argument("--force", action="store_true", help="replace an existing FILE")


def run(args: argparse.Namespace) -> None:
    out = args.output or export.TARGETS[args.to][1]
    # the project's one output rule (a folder, a missing folder, the input itself even through
    # a link, an existing file without --force), before anything is read
    files.check_output(out, inputs=(args.calibration,), force=args.force, what="%s export" % args.to)
    cal = files.read_calibration(args.calibration)
    options = {}
    if args.to == "micropython":
        name = os.path.splitext(os.path.basename(out))[0]
        if not name.isidentifier() or not out.endswith(".py"):
            raise DipcalError("%s: a MicroPython module is NAME.py with NAME an identifier (letters, digits, _), "
                              "e.g. -o dipcal_cal.py" % out)
        options["module"] = name
    e = export.render(cal, args.to, source=os.path.basename(args.calibration), **options)
    files.write_output(out, e.text.encode("utf-8"), inputs=(args.calibration,))
    print("%s: %s export of %s" % (out, args.to, args.calibration))
    print("  holds: " + "; ".join(e.kept))
    if e.dropped:
        print("  drops: " + "; ".join(e.dropped))
    else:
        print("  drops: nothing")
    return 0
