"""``dipcal demo``: the whole job on a simulated board, no hardware.

A simulated LSM9DS1 board (the real device code in the MicroPython unix port, behind a
pty, reading a register-level sensor with known calibration errors that a scripted hand
turns through the 12 poses) is driven exactly as a real one: install, record, fit,
report, push, on-board check.  The summary compares the fit with the truth, prints the
heading error the Cramer-Rao bound expects from the sensor's declared noise, and ends with
``heading error after calibration: X.XX deg RMS``.  ``--board nano33-rev2``: the Nano 33
BLE Sense Rev2 instead (BMI270 + BMM150 through micropython-lib's drivers, from
``--drivers DIR`` or ``mpremote mip``; dipcal.simboard.boards).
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
    p.add_argument("--board", default="nano33", choices=("nano33", "nano33-rev2"),
                   help="the simulated board: nano33 (LSM9DS1, the default) or nano33-rev2 (BMI270 + BMM150)")
    p.add_argument("--drivers", metavar="DIR", help="nano33-rev2: folder with micropython-lib's bmi270.py "
                   "and bmm150.py, built into the simulated firmware (default: mpremote mip install)")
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
    from dipcal.simboard import SimBoard, boards, steps

    t_start = time.monotonic()
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    folder = os.path.abspath(args.dir or "dipcal-demo-%s" % stamp)
    if os.path.exists(folder) and os.listdir(folder):
        raise DipcalError("%s exists and is not empty; give another --dir" % folder)
    os.makedirs(folder, exist_ok=True)
    today = datetime.date.today()
    board_name = getattr(args, "board", "nano33")
    drivers = getattr(args, "drivers", None)
    if drivers:
        boards.find_drivers(drivers)       # a wrong folder fails before anything starts
    truth, exp = steps.make_truth(folder, args.seed, today, board_name)
    truth_path = os.path.join(folder, "truth.json")
    print("dipcal demo: every file goes to %s" % folder)
    print("simulated %s at %.2f N %.2f E (WMM2025 dip %.2f deg, %.3f gauss), true errors in %s"
          % (boards.describe(board_name), LAT, LON, exp.dip_deg, exp.field_gauss, truth_path))

    log = os.path.join(folder, "poses.csv")
    cal = os.path.join(folder, "calibration.json")
    report = os.path.join(folder, "report")
    board = SimBoard(folder, truth, plan=args.plan, seed=args.seed, move_ms=400,
                     **boards.scenario(board_name, hold_ms=1500))
    note = boards.add_drivers(board, board_name, drivers)
    with board:
        print("board: MicroPython unix port on %s (flash in %s)" % (board.port, board.flash))
        note = boards.mip_install(board.port, board_name, drivers) or note
        if note:
            print(note)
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
    gyro = gyro_summary(fitted, truth)
    if gyro is not None:
        print("  " + gyro[0])
    print("  files: %s" % ", ".join(sorted(os.listdir(folder))))
    print("  demo took %.0f s" % (time.monotonic() - t_start))
    summary = {"heading_rms_before_deg": before["heading_rms_deg"], "heading_rms_after_deg": after["heading_rms_deg"],
               "dip_error_deg": after["dip_error_deg"], "folder": folder}
    if gyro is not None and gyro[1] is not None:
        summary["gyro"] = gyro[1]
    crb = crb_heading(log, truth)
    summary["heading_crb_deg"] = crb["heading_deg"]
    with open(os.path.join(folder, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    print("heading error before calibration: %.2f deg RMS" % before["heading_rms_deg"])
    print("heading error expected from %s's noise (Cramer-Rao, %.1f mgauss, %.1f mg per sample): %.2f deg RMS"
          % (crb["mag_chip"], 1000 * crb["sd_m"], 1000 * crb["sd_a"], crb["heading_deg"]))
    print("heading error after calibration: %.2f deg RMS" % after["heading_rms_deg"])
    if getattr(args, "live", False):
        return demo_live(folder, truth, args.seed, board=board_name)
    return 0


def gyro_summary(fitted, truth):
    """(line, errors) of the fitted gyro against the truth's, gauge-free
    (``solver.gyro_poses.errors_against_truth``); (line saying why, None) when the truth has a
    gyro and the fit has none; None when the truth has no gyro."""
    if not truth.get("gyro"):
        return None
    if not fitted.get("gyro"):
        why = ((fitted.get("quality") or {}).get("gyro") or {}).get("reason") or "no gyro entry"
        return "gyro   not calibrated: %s" % why, None
    from dipcal.solver import gyro_poses
    err = gyro_poses.errors_against_truth(fitted, truth)
    return gyro_poses.errors_text(err), err


def crb_heading(log_path, truth):
    """The Cramer-Rao expectation of the heading error (simulate.heading_crb_deg) for the
    recorded poses, with the noise the sensor declares in the log header (noise_accel,
    noise_mag) and each pose's samples: ``n``, fewer for the magnetometer when its data
    rate is below the logger's sample rate (a held value is no new sample)."""
    from dipcal import poses, simulate
    from dipcal_model import logfile
    with open(log_path, encoding="utf-8") as fh:
        log = logfile.parse(fh, log_path)
    meta = log.meta
    Ya = np.array([log.column(c) for c in ("ax", "ay", "az")], float).T
    Ym = np.array([log.column(c) for c in ("mx", "my", "mz")], float).T
    n = np.array(log.column("n"), float)
    sd_a = float(meta["noise_accel"])
    sd_m = float(meta["noise_mag"])
    # held values are no new samples: the noise of a pose mean, as the fit takes it
    h = simulate.heading_crb_deg(truth, Ya, Ym, n, sd_a * poses.held_factor(meta, "accel_odr_hz"),
                                 sd_m * poses.held_factor(meta, "mag_odr_hz"))
    name = str(meta.get("sensor", "sensor"))
    chip = "the BMM150" if name.upper() == "NANO33-REV2" else "the " + name
    return {"heading_deg": h, "sd_a": sd_a, "sd_m": sd_m, "mag_chip": chip}


def demo_live(folder, truth, seed=2026, seconds=None, board="nano33"):
    """The end of ``dipcal demo --live``: the live view (terminal and page) on the demo's board."""
    import argparse
    from dipcal.commands import live
    args = argparse.Namespace(port=None, sim=True, web=True, json=False, seconds=seconds, hz=15, http_port=0,
                              bind="127.0.0.1", bind_any=False, dir=None, seed=seed, board=board, drivers=None,
                              wait_page=False)
    print("\n== Live view: the scripted hand keeps turning the board (Ctrl-C ends it)", flush=True)
    return live.run(args, folder=folder, truth=truth)
