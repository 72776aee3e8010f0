"""``dipcal live --sim`` and ``dipcal demo --live``: the live view on the simulated board.

``calibrate`` does what the demo does (install, record the 12 poses the scripted hand
turns through, fit, push); ``LiveBoard`` then boots the same board again with the hand of
``simhand`` turning it slowly through known poses (``simhand.schedule()``).

Example::

    truth, cal = calibrate(folder, seed=2026)
    with LiveBoard(folder, truth) as board:
        stream(board.port, [TerminalView()], seconds=30)
"""

import datetime
import json
import os
import shutil

from dipcal.live import simhand

HERE = os.path.dirname(os.path.abspath(__file__))


def calibrate(folder, seed=2026, say=print, board="nano33", drivers=None):
    """The demo's steps on a fresh simulated board in ``folder``; returns (truth, calibration path).
    ``board`` / ``drivers``: dipcal.simboard.boards."""
    from dipcal.simboard import SimBoard, boards, steps
    _cli = steps.run_cli
    today = datetime.date.today()
    truth, _ = steps.make_truth(folder, seed, today, board)
    log = os.path.join(folder, "poses.csv")
    cal = os.path.join(folder, "calibration.json")
    sb = SimBoard(folder, truth, plan="12", seed=seed, move_ms=400, **boards.scenario(board, hold_ms=1500))
    boards.add_drivers(sb, board, drivers)
    with sb as board_obj:
        boards.mip_install(board_obj.port, board, drivers)
        board = board_obj
        say("calibrating the simulated board first (install, record 12 poses, fit, push: about a minute)")
        _cli("install", "--port", board.port)
        _cli("record", "--port", board.port, "--plan", "12", "-o", log)
        steps.fit(log, cal, today)
        _cli("push", cal, "--port", board.port)
    return truth, cal


class LiveBoard:
    """The simulated board of ``folder`` (its flash kept: the package and the pushed
    calibration), booted with the slow-turning hand."""

    def __init__(self, folder, truth, seed=2026, board="nano33", **live):
        from dipcal.simboard import SimBoard, boards
        # the flash (and a Rev2's drivers in its lib/ or the firmware folder) stays as calibrated
        self.board = SimBoard(folder, truth, seed=seed, **boards.scenario(board))
        shutil.copyfile(os.path.join(HERE, "simhand.py"), os.path.join(self.board.firmware, "simhand.py"))
        path = os.path.join(self.board.firmware, "scenario.json")
        with open(path) as fh:
            sc = json.load(fh)
        sc["live"] = live
        with open(path, "w") as fh:
            json.dump(sc, fh)
        self.live = live
        self.schedule = simhand.schedule(**live)
        self.port = None

    def __enter__(self):
        self.port = self.board.start()
        return self

    def __exit__(self, *exc):
        self.board.stop()
        return False

