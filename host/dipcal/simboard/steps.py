"""The demo's place and steps on the simulated board, shared by ``dipcal demo`` and
``dipcal live --sim`` (one definition of where the board is and how it is calibrated).

Example::

    from dipcal.simboard import steps
    truth, exp = steps.make_truth(folder, seed=2026)
    steps.run_cli("install", "--port", board.port)
"""

import datetime
import os

from dipcal.errors import DipcalError

# Athens, where the paper's data were taken.
LAT, LON, ALT_KM = 37.98, 23.73, 0.1


def run_cli(*argv):
    """One `dipcal` command in this process; a failure is a DipcalError naming the step."""
    from dipcal import cli
    code = cli.main([str(a) for a in argv])
    if code == cli.EXIT_INTERRUPTED:
        raise KeyboardInterrupt
    if code != 0:
        raise DipcalError("demo step `dipcal %s` failed (exit %d)" % (" ".join(map(str, argv)), code))


def make_truth(folder, seed, today=None, board="nano33"):
    """The simulated sensor's true errors at the demo's place, written to FOLDER/truth.json;
    returns (truth, WMM expectation).  ``board``: dipcal.simboard.boards.BOARDS."""
    from dipcal import files, simulate, wmm
    from dipcal.simboard import boards
    exp = wmm.expected(LAT, LON, ALT_KM, today or datetime.date.today())
    kw = dict({"accel_range_g": 4, "mag_range_gauss": 4}, **boards.truth_kwargs(board))
    truth = simulate.make_truth(seed, dip_deg=exp.dip_deg, field_gauss=exp.field_gauss, **kw)
    files.write_calibration(os.path.join(folder, "truth.json"), truth)
    return truth, exp


def fit(log, cal, today=None):
    """`dipcal fit` of the demo's log at the demo's place."""
    run_cli("fit", log, "-o", cal, "--lat", LAT, "--lon", LON, "--alt", ALT_KM,
            "--date", (today or datetime.date.today()).isoformat())
