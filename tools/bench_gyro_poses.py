#!/usr/bin/env python3
"""Benchmark of the gyroscope fit from pose sessions (issue 15; a script, not a test).

Simulated 12- and 24-pose sessions with moves (``gyro_poses.simulate_session``): hand moves
up to 200 dps with a 7-15 deg wobble, the gyro sampled at 119 Hz (its true ODR 0.3 % off the
stated one) with 0.08 dps noise per sample (the simulator's LSM9DS1), FIFO drains every
20 ms +-30 %; gyro errors like the simulator's: scale +-3 %, cross-axis terms ~1 deg
(N(0, 0.0175)), bias 1-2 dps per axis.  Two inputs for the (f, b) of the poses:

* ``truth``: the true directions with 1e-3 rad of noise: the gyro estimator alone, beside
  its Cramer-Rao bound (``fit_gyro_poses``' crb_T, crb_h at the estimate);
* ``truth, poll``: the same with a driver that has no FIFO access: one sample per logger
  step (20 ms +-30 %), the chip's newest, at the step's whole-ms time;
* ``dipcal``: the whole pipeline: a log and its moves file written (``session_texts``:
  accel/mag means of ``simulate.simulate`` with ``simulate.make_truth`` errors) and
  ``dipcal fit`` run on them; the gyro compared with the truth gauge-free
  (``errors_against_truth``); the bound there is the gyro's own (the accel/mag calibration's
  errors are not in it).

Per plan and input: the RMS over seeds and axes of the bias error (dps), of the scale error
(%, diag of T_true^-1 T - I), of the alignment (deg, its rotation part) with the RMS of the
bound beside each, the worst seed, and the targets (bias <= 0.02 dps, scale <= 0.2 %,
alignment <= 0.1 deg, or within 1.5x the bound).

Usage:  .venv/bin/python tools/bench_gyro_poses.py [--seeds 8] [--plans 12,24]
"""

import argparse
import contextlib
import io
import json
import math
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(ROOT, "host"))
from bench_io import machine            # noqa: E402
from dipcal import cli, moves, simulate  # noqa: E402
from dipcal.solver import gyro_poses as gp  # noqa: E402

TARGET_BIAS_DPS, TARGET_SCALE_PCT, TARGET_ALIGN_DEG, TARGET_CRB = 0.02, 0.2, 0.1, 1.5


def gyro_truth(rng):
    T = np.diag(1.0 + rng.uniform(-0.03, 0.03, 3)) @ (np.eye(3) + (1 - np.eye(3)) * rng.normal(0, 0.0175, (3, 3)))
    h = rng.uniform(1.0, 2.0, 3) * rng.choice([-1.0, 1.0], 3)
    return T, h


def derived(Tt, Tfit, cov_T):
    """Scale (3, %), alignment vector (3, deg) of E = Tt^-1 Tfit - I, and their bound's sd."""
    E = np.linalg.solve(Tt, Tfit) - np.eye(3)
    scale = 100 * np.diag(E)
    align = np.degrees([(E[2, 1] - E[1, 2]) / 2, (E[0, 2] - E[2, 0]) / 2, (E[1, 0] - E[0, 1]) / 2])
    # the same linear maps of vec T (dE = Tt^-1 dT) applied to the bound's covariance
    Ti = np.linalg.inv(Tt)
    M = np.kron(Ti, np.eye(3))                 # vec(Ti dT) for row-major vec
    cE = M @ cov_T @ M.T
    idx = lambda i, j: 3 * i + j               # noqa: E731
    sd_scale = 100 * np.sqrt([cE[idx(k, k), idx(k, k)] for k in range(3)])
    pairs = (((2, 1), (1, 2)), ((0, 2), (2, 0)), ((1, 0), (0, 1)))
    sd_align = []
    for (a, b), (c, d) in pairs:
        v = np.zeros(9)
        v[idx(a, b)], v[idx(c, d)] = 0.5, -0.5
        sd_align.append(math.degrees(math.sqrt(v @ cE @ v)))
    return scale, align, sd_scale, np.array(sd_align)


def run_truth(seed, plan, poll=False):
    rng = np.random.default_rng(seed)
    T, h = gyro_truth(rng)
    S = gp.simulate_session(rng, T, h, plan=plan, odr_error=0.003, poll=poll)
    if poll:
        t = S["moves_t_ms"] * 1e-3
    else:
        t, _, _ = moves.fifo_times(S["moves_t_ms"], S["moves_k"], S["odr_hz"])
    t0 = time.perf_counter()
    r = gp.fit_gyro_poses(S["f"], S["b"], S["pose"], S["g_mean"], S["g_sd"], S["n"], t, S["moves_k"],
                          S["moves_y"], sd_f=1e-3, sd_b=1e-3)
    dt = time.perf_counter() - t0
    if not r.success:
        return None, r.reason
    scale, align, sd_s, sd_a = derived(T, r.T, r.crb_cov_T_h[:9, :9])
    return dict(bias=r.h - h, bias_crb=r.crb_h, scale=scale, scale_crb=sd_s, align=align, align_crb=sd_a,
                time_s=dt, moves=r.n_moves, verdict=r.verdict), None


def run_dipcal(seed, plan, folder):
    rng = np.random.default_rng(seed)
    T, h = gyro_truth(rng)
    truth = simulate.make_truth(rng)
    truth["gyro"] = {"T": T.tolist(), "h": h.tolist()}
    truth["units"] = dict(truth["units"], gyro="dps")
    S = gp.simulate_session(rng, T, h, plan=plan, odr_error=0.003)
    log_text, moves_text = gp.session_texts(truth, S, rng, log_name="poses.csv")
    log = os.path.join(folder, "poses.csv")
    with open(log, "w") as fh:
        fh.write(log_text)
    with open(os.path.join(folder, "poses_moves.csv"), "w") as fh:
        fh.write(moves_text)
    out = os.path.join(folder, "cal.json")
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(io.StringIO()) as said:
        code = cli.main(["fit", log, "-o", out, "--dip", str(simulate.DEFAULT_DIP), "--force"])
    dt = time.perf_counter() - t0
    cal = json.load(open(out)) if os.path.exists(out) else {}
    if code != 0 or "gyro" not in cal:
        return None, (cal.get("quality", {}).get("gyro", {}).get("reason") or said.getvalue()[-300:])
    from dipcal import poses
    from dipcal.commands import fit
    from dipcal.solver import gauge
    Q = gauge.gauge_rotation(cal, truth)
    # the bound of this session: the fit again on the calibration's (f, b), for its covariance
    inputs, _ = fit.pose_gyro_inputs(cal, poses.load([log]), cal["solver"].get("outliers") or ())
    r = gp.fit_gyro_poses(**inputs)
    q = cal["quality"]["gyro"]
    # T Q maps the fit into the truth's accelerometer frame (the bound's covariance with it)
    K = np.kron(np.eye(3), Q.T)                  # vec(T Q) = (I kron Q^T) vec(T), row-major
    scale, align, sd_s, sd_a = derived(T, np.asarray(cal["gyro"]["T"]) @ Q, K @ r.crb_cov_T_h[:9, :9] @ K.T)
    return dict(bias=np.asarray(cal["gyro"]["h"]) - h, bias_crb=r.crb_h, scale=scale, scale_crb=sd_s,
                align=align, align_crb=sd_a, time_s=dt, moves=q["moves"], verdict=q["verdict"]), None


def rms(x):
    return float(np.sqrt(np.mean(np.square(x))))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=8, help="sessions per plan and input (default 8)")
    ap.add_argument("--plans", default="12,24", help="pose plans (default 12,24)")
    a = ap.parse_args(argv)
    plans = a.plans.split(",")
    if a.seeds < 2 or any(p not in ("12", "24") for p in plans):
        ap.error("--seeds must be 2 or more and --plans a list of 12 and 24")
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True).stdout.strip()
    except OSError:
        head = "?"
    print("machine: %s; commit %s" % (machine(), head))
    print("gyro errors: scale +-3 %%, cross-axis N(0, 1 deg), bias 1-2 dps; noise 0.08 dps/sample at 119 Hz "
          "(ODR +0.3 %%), moves up to 200 dps; %d seeds" % a.seeds)
    for plan in plans:
        turn, frac, th = gp.plan_turning(plan)
        print("plan %s: %d moves turn %s deg about the accelerometer's x/y/z (principal spread %s): %s"
              % (plan, len(th), "/".join("%.0f" % v for v in turn), "/".join("%.2f" % v for v in frac),
                 "every column of T_g is turned about" if turn.min() > 45 else "a column is barely turned about"))
    print("| plan | f, b | fitted | moves | bias err dps RMS (max) | bound | scale err % RMS (max) | bound | "
          "alignment deg RMS (max) | bound | fit s | targets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    met = True
    with tempfile.TemporaryDirectory() as folder:
        for plan in plans:
            for kind in ("truth", "truth, poll", "dipcal"):
                got, fails = [], []
                for seed in range(1, a.seeds + 1):
                    r, why = (run_dipcal(seed, plan, folder) if kind == "dipcal"
                              else run_truth(seed, plan, poll=kind != "truth"))
                    (got.append(r) if r is not None else fails.append("seed %d: %s" % (seed, why)))
                if not got:
                    print("| %s | %s | 0/%d | | %s |" % (plan, kind, a.seeds, "; ".join(fails)))
                    met = False
                    continue
                b = np.array([g["bias"] for g in got])
                bc = np.array([g["bias_crb"] for g in got])
                s = np.array([g["scale"] for g in got])
                sc = np.array([g["scale_crb"] for g in got])
                al = np.array([np.linalg.norm(g["align"]) for g in got])
                ac = [np.linalg.norm(g["align_crb"]) for g in got if g["align_crb"] is not None]
                ok_b = rms(b) <= TARGET_BIAS_DPS or rms(b) <= TARGET_CRB * rms(bc)
                ok_s = rms(s) <= TARGET_SCALE_PCT or rms(s) <= TARGET_CRB * rms(sc)
                ok_a = rms(al) <= TARGET_ALIGN_DEG or (ac and rms(al) <= TARGET_CRB * rms(ac))
                met = met and ok_b and ok_s and ok_a and not fails
                print("| %s | %s | %d/%d | %d | %.4f (%.4f) | %.4f | %.3f (%.3f) | %.3f | %.3f (%.3f) | %s | %.2f | %s |"
                      % (plan, kind, len(got), a.seeds, got[0]["moves"], rms(b), np.abs(b).max(), rms(bc), rms(s),
                         np.abs(s).max(), rms(sc), rms(al), al.max(), "%.3f" % rms(ac) if ac else "-",
                         np.mean([g["time_s"] for g in got]),
                         "met" if ok_b and ok_s and ok_a and not fails else "NOT met"))
                for f in fails:
                    print("  failed: " + f)
    print("targets (bias <= %g dps, scale <= %g %%, alignment <= %g deg, or within %gx the bound): %s"
          % (TARGET_BIAS_DPS, TARGET_SCALE_PCT, TARGET_ALIGN_DEG, TARGET_CRB, "met" if met else "NOT met"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
