"""The ``dipcal`` command: a table of sub-commands in the style of mpremote.

Each entry names a module under ``dipcal.commands`` with ``add_arguments(parser)`` and
``run(args)``; modules are imported only when their command runs, so ``dipcal --help``
stays fast.  Errors are turned into a message and an exit code here and nowhere else.

Example::

    $ dipcal --version
    $ dipcal check-file calibration.json
"""

import argparse
import importlib
import sys

from dipcal import __version__
from dipcal.errors import DipcalError

# name -> (module, one-line help).  Order is the order shown in --help.
COMMANDS = {
    "check-file": ("dipcal.commands.check_file", "validate a calibration (.json) or log (.csv) file"),
    "simulate": ("dipcal.commands.simulate", "write a simulated LSM9DS1 log and its true calibration"),
    "fit": ("dipcal.commands.fit", "fit a calibration to one or more logs"),
    "install": ("dipcal.commands.install", "put the device package on a board (or CIRCUITPY drive)"),
    "record": ("dipcal.commands.record", "log still poses on the board, guided, streamed to a file"),
    "pull": ("dipcal.commands.pull", "copy the log from the board"),
    "push": ("dipcal.commands.push", "put a calibration on the board, atomically, and check it there"),
    "report": ("dipcal.commands.report", "plots and an index.html of a calibration and its log"),
    "demo": ("dipcal.commands.demo", "the whole job on a simulated board (no hardware)"),
    "live": ("dipcal.commands.live", "heading, tilt, dip and disturbance live: terminal, JSON or a web page"),
    "export": ("dipcal.commands.export", "the calibration for other firmware: C header, MicroPython module, mag_cal"),
}

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


def build_parser(names=None):
    parser = argparse.ArgumentParser(
        prog="dipcal",
        description="Joint accelerometer + magnetometer calibration and axes alignment.")
    parser.add_argument("--version", action="version", version="dipcal %s" % __version__)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module, help_text = COMMANDS[name]
        p = sub.add_parser(name, help=help_text, description=help_text)
        if names is None or name in names:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    # Import only the module of the command being run (help lists all names).
    wanted = [a for a in argv if a in COMMANDS][:1]
    parser = build_parser(wanted if wanted else ())
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_USAGE
    try:
        result = args._run(args)
    except DipcalError as e:
        print("dipcal %s: error: %s" % (args.command, e), file=sys.stderr)
        return e.code
    except KeyboardInterrupt:
        print("dipcal %s: interrupted" % args.command, file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0 if result is None else int(result)


if __name__ == "__main__":
    sys.exit(main())
