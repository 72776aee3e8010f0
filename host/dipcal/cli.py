"""The ``dipcal`` command: a table of sub-commands in the style of mpremote.

Each entry names a module under ``dipcal.commands`` with ``add_arguments(parser)`` and
``run(args)``; modules are imported only when their command runs, so ``dipcal --help``
stays fast.  Errors are turned into a message and an exit code here and nowhere else.

Whatever happens, a failed command prints exactly one line on stderr: argument errors
(exit 2), DipcalError (its code), Ctrl-C (130); numpy's RuntimeWarnings are held back
on failure, and any other exception is reported as one "internal error" line
(``DIPCAL_DEBUG=1`` shows the traceback).

Example::

    $ dipcal --version
    $ dipcal check-file calibration.json
"""

import argparse
import importlib
import math
import os
import sys
import warnings

# numpy's BLAS on one thread (before numpy is imported; the user's setting wins): the fits multiply
# tall, narrow matrices (24 columns), which threads do not speed up, and on a machine shared with
# other jobs the waiting threads made the joint gyro fit 4x slower (docs/gyro.md, "Time")
for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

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


class Parser(argparse.ArgumentParser):
    """argparse with a one-line usage error (exit 2)."""

    def error(self, message):
        self.exit(EXIT_USAGE, "%s: error: %s (see %s --help)\n" % (self.prog, _printable(message), self.prog))


def number(what, lo=None, hi=None, integer=False):
    """An argparse type: a finite number (int if ``integer``) in [lo, hi], else a usage error
    that names the option's meaning and range."""
    def parse(text):
        try:
            x = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError("%r is not %s" % (text, "a whole number" if integer else "a number"))
        if not math.isfinite(x):
            raise argparse.ArgumentTypeError("%s must be a finite number, not %r" % (what, text))
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            rng = ("%g to %g" % (lo, hi) if lo is not None and hi is not None
                   else ("at least %g" % lo if lo is not None else "at most %g" % hi))
            raise argparse.ArgumentTypeError("%s %s is outside %s" % (what, text, rng))
        return x
    parse.__name__ = what
    return parse


def build_parser(names=None):
    parser = Parser(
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
    for a in argv:
        if "\x00" in a:   # no file name or number holds one; open() would raise ValueError
            print("dipcal: error: argument %s holds a NUL byte (see dipcal --help)" % _printable(a)[:80],
                  file=sys.stderr)
            return EXIT_USAGE
    # Import only the module of the command being run (help lists all names).
    wanted = [a for a in argv if a in COMMANDS][:1]
    parser = build_parser(wanted if wanted else ())
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:       # --help, --version, usage errors: argparse has printed them
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USAGE)
    if not getattr(args, "_run", None):
        parser.print_help()
        return EXIT_USAGE
    debug = bool(os.environ.get("DIPCAL_DEBUG"))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            result = args._run(args)
        except DipcalError as e:
            return _fail(args.command, "error: %s" % _one_line(e), e.code)
        except KeyboardInterrupt:
            return _fail(args.command, "interrupted", EXIT_INTERRUPTED)
        except MemoryError:
            return _fail(args.command, "error: out of memory; give a smaller log", 1)
        except BrokenPipeError:
            return 1
        except Exception as e:   # a bug: still one line (the traceback with DIPCAL_DEBUG=1)
            if debug:
                raise
            return _fail(args.command, "internal error (a bug in dipcal; please report it with the "
                                       "command line): %s: %s" % (type(e).__name__, _one_line(e)), 1)
    # on success, say what numpy warned about (once each); on failure the error says it all
    seen = set()
    for w in caught:
        text = "%s: %s" % (w.category.__name__, w.message)
        if text not in seen:
            seen.add(text)
            if debug or not issubclass(w.category, RuntimeWarning):
                print("dipcal %s: warning: %s" % (args.command, text), file=sys.stderr)
    return 0 if result is None else int(result)


def _printable(text):
    """Control and line-breaking characters (a stray \\r in an argument) shown escaped."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _one_line(e):
    return _printable(" ".join(str(e).split())) or type(e).__name__


def _fail(command, text, code):
    try:
        sys.stdout.flush()
    except (OSError, ValueError):
        pass
    print("dipcal %s: %s" % (command, text), file=sys.stderr)
    return code


if __name__ == "__main__":
    sys.exit(main())
