"""``dipcal demo``: the whole job on a simulated board, no hardware.

A simulated LSM9DS1 board (the real device code in the MicroPython unix port, behind a
pty, reading a register-level sensor with known calibration errors that a scripted hand
turns through the 12 poses) is driven exactly as a real one: install, record, fit,
report, push, on-board check.  The summary compares the fit with the truth and ends
with ``heading error after calibration: X.XX deg RMS``.
"""

import argparse
import datetime
import json
import os
import time

import numpy as np

from dipcal.errors import DipcalError
from dipcal.simboard.steps import LAT, LON, run_cli as _cli


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--dir", help="folder for the demo's files (default: ./dipcal-demo-DATE-TIME)")
    p.add_argument("--seed", type=int, default=2026, help="seed of the simulated sensor's errors")
    p.add_argument("--plan", default="12", choices=("12", "24"), help="pose plan (default 12)")
    p.add_argument("--live", action="store_true", help="end in the live view (terminal and web page) "
                   "while the scripted hand keeps turning the board; Ctrl-C ends it")


def _step(n, text):
    print("\n== %d. %s" % (n, text), flush=True)


def naive_calibration(truth):
    """What raw readings give with no calibration: only the datasheet axis map applied."""
    from dipcal_model.axes import axis_map
    P = np.array(axis_map(truth["sensor"]["name"]), float)
    eye = np.eye(3).tolist()
    return {"format": "dipcal-calibration", "version": 1, "units": dict(truth["units"]),
            "accel": {"T": eye, "h": [0.0, 0.0, 0.0]},
            "mag": {"T": P.T.tolist(), "h": [0.0, 0.0, 0.0]},
            "R": eye, "inclination_deg": truth["inclination_deg"]}


def parameter_table(fitted, truth):
    """Side-by-side numbers a reader can compare entry by entry."""
    from dipcal_model.linalg3 import rotation_angle_deg
    rows = []
    for key, unit in (("accel", "g"), ("mag", "gauss")):
        for r in range(3):
            rows.append("  %-5s T[%d]  fit %s   true %s" % (
                key, r, " ".join("%+.4f" % v for v in fitted[key]["T"][r]),
                " ".join("%+.4f" % v for v in truth[key]["T"][r])))
        rows.append("  %-5s h (%s)  fit %s   true %s" % (
            key, unit, " ".join("%+.4f" % v for v in fitted[key]["h"]),
            " ".join("%+.4f" % v for v in truth[key]["h"])))
    rows.append("  misalignment R  fit %.3f deg   true %.3f deg" % (
        rotation_angle_deg(fitted["R"]), rotation_angle_deg(truth["R"])))
    rows.append("  dip             fit %.3f deg   true %.3f deg" % (fitted["inclination_deg"],
                                                                  truth["inclination_deg"]))
    return "\n".join(rows)


def run(args: argparse.Namespace) -> None:
    from dipcal import files, simulate
    from dipcal.simboard import SimBoard, steps

    t_start = time.monotonic()
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    folder = os.path.abspath(args.dir or "dipcal-demo-%s" % stamp)
    if os.path.exists(folder) and os.listdir(folder):
        raise DipcalError("%s exists and is not empty; give another --dir" % folder)
    os.makedirs(folder, exist_ok=True)
    today = datetime.date.today()
    truth, exp = steps.make_truth(folder, args.seed, today)
    truth_path = os.path.join(folder, "truth.json")
    print("dipcal demo: every file goes to %s" % folder)
    print("simulated LSM9DS1 at %.2f N %.2f E (WMM2025 dip %.2f deg, %.3f gauss), true errors in %s"
          % (LAT, LON, exp.dip_deg, exp.field_gauss, truth_path))

    log = os.path.join(folder, "poses.csv")
    cal = os.path.join(folder, "calibration.json")
    report = os.path.join(folder, "report")
    with SimBoard(folder, truth, plan=args.plan, seed=args.seed, hold_ms=1500, move_ms=400,
                  first_hold_ms=2000) as board:
        print("board: MicroPython unix port on %s (flash in %s)" % (board.port, board.flash))
        _step(1, "dipcal install: the device package onto the board")
        _cli("install", "--port", board.port)
        _step(2, "dipcal record: the guided session (a scripted hand turns the board)")
        _cli("record", "--port", board.port, "--plan", args.plan, "-o", log)
        _step(3, "dipcal fit")
        steps.fit(log, cal, today)
        _step(4, "dipcal report")
        _cli("report", cal, log, "-o", report)
        _step(5, "dipcal push: the calibration onto the board, checked there")
        _cli("push", cal, "--port", board.port)

    fitted = files.read_calibration(cal)
    after = simulate.evaluate(fitted, truth)
    before = simulate.evaluate(naive_calibration(truth), truth)
    print("\n== Recovered vs true (both in the same gauge: accel.T and mag.T P symmetric)")
    print(parameter_table(fitted, truth))
    print("\n== Summary (fit against the simulated truth, gauge-free)")
    print("  accel  |T T^T - true| %.3f %%, |h - true| %.2f mg"
          % (100 * after["accel_TTt_rel"], 1000 * after["accel_h_err"]))
    print("  mag    |T T^T - true| %.3f %%, |h - true| %.2f mgauss"
          % (100 * after["mag_TTt_rel"], 1000 * after["mag_h_err"]))
    print("  alignment K = T_a R T_m^-1 within %.3f %%; dip %.3f deg (true %.3f)"
          % (100 * after["K_rel"], fitted["inclination_deg"], truth["inclination_deg"]))
    print("  files: %s" % ", ".join(sorted(os.listdir(folder))))
    print("  demo took %.0f s" % (time.monotonic() - t_start))
    summary = {"heading_rms_before_deg": before["heading_rms_deg"], "heading_rms_after_deg": after["heading_rms_deg"],
               "dip_error_deg": after["dip_error_deg"], "folder": folder}
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    print("heading error before calibration: %.2f deg RMS" % before["heading_rms_deg"])
    print("heading error after calibration: %.2f deg RMS" % after["heading_rms_deg"])
    if getattr(args, "live", False):
        return demo_live(folder, truth, args.seed)
    return 0


def demo_live(folder, truth, seed=2026, seconds=None):
    """The end of ``dipcal demo --live``: the live view (terminal and page) on the demo's board."""
    import argparse
    from dipcal.commands import live
    args = argparse.Namespace(port=None, sim=True, web=True, json=False, seconds=seconds, hz=15, http_port=0,
                              bind="127.0.0.1", bind_any=False, dir=None, seed=seed)
    print("\n== Live view: the scripted hand keeps turning the board (Ctrl-C ends it)", flush=True)
    return live.run(args, folder=folder, truth=truth)
