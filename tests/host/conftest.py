"""Fixtures for host tests that need a board: the MicroPython unix port behind a pty.

Simulated boards (``dipcal.simboard``: the demo's, ``live --sim``'s and the tests' own) run
on simulated time here, as fast as the board computes: ``DIPCAL_SIM_SPEED=max`` unless the
environment says otherwise (``DIPCAL_SIM_SPEED=1`` runs the same tests in real time).
"""

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, os.path.join(ROOT, "tools"))

from board_pty import BoardPty  # noqa: E402

DIPCAL = os.path.join(os.path.dirname(sys.executable), "dipcal")
MPREMOTE = os.path.join(os.path.dirname(sys.executable), "mpremote")

os.environ.setdefault("DIPCAL_SIM_SPEED", "max")   # dipcal.simboard.SPEED_ENV, for every subprocess too


@pytest.fixture
def board(tmp_path):
    """A fresh simulated board; ``board.port`` for mpremote/dipcal, ``board.flash`` its files."""
    b = BoardPty(str(tmp_path / "flash"))
    b.start()
    yield b
    b.stop()


def run_dipcal(*args, timeout=120, cwd=None):
    """The installed `dipcal` command in a subprocess, always under a timeout."""
    return subprocess.run([DIPCAL, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, cwd=cwd)
