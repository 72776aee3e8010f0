#!/usr/bin/env python3
"""Benchmark of the dipcal solvers (a script, not a test).

1. Speed: the ``exact`` LM solve (Eq. 13) for N = 100 .. 100,000 rows of random
   orientations (one sample per row, LSM9DS1 noise at +-16 g / +-16 gauss), and the
   ``paper`` gradient descent (Eq. 14) on the smaller sizes, same data, each from its own
   initialisation (``paper``: the paper's H_a = I, v_a = 0, R = I, d from the expected dip,
   magnetometer from the ellipsoid fit; ``exact``: the pipeline's ellipsoid fits and detected
   axes) to its own stopping rule, with the same (paper's) weights; ratio paper/exact.
   "solve" is the optimisation only (as in ``solver.time_s``); "fit" is the whole pipeline
   (checks, ellipsoid fits, axis detection, weights, outlier check, quality).
2. Accuracy vs the Cramer-Rao bound: Monte Carlo over noise (fixed 24-pose design, 100
   samples per pose, no quantisation), errors of the 22 identifiable parameters (symmetric
   H_a, v_a, symmetric G, v_m, rotation of R, d) against the CRB of the ML model (true
   dip constant, 3 orientation unknowns per pose, Gaussian noise of the pose means).

Usage:  PYTHONPATH=host:shared_model python tools/bench_solver.py [--runs 100] [--quick]
"""

import argparse
import math
import os
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "host"), os.path.join(HERE, "..", "shared_model")]

from dipcal import simulate as S          # noqa: E402
from dipcal import solver                 # noqa: E402
from dipcal.solver import core, exact, gauge, init, paper  # noqa: E402


def machine():
    model = ""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        for line in out.splitlines():
            if line.startswith("Model name"):
                model = line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "%s, %d cores (os.cpu_count), %s, Python %s, numpy %s" % (
        model or platform.processor(), os.cpu_count(), platform.machine(), platform.python_version(),
        np.__version__)


def problem(N, seed):
    rng = np.random.default_rng(seed)
    truth = S.make_truth(rng)
    C = S.random_rotations(rng, N)
    sim = S.simulate(truth, C, rng, per_pose=1)
    return truth, sim


def start_state(sim, noise):
    """The pipeline's start (ellipsoid fits, axis map) and its ML weights."""
    Ya, Ym = sim["Ya"], sim["Ym"]
    sa = float(np.median(np.linalg.norm(Ya, axis=1)))
    sm = float(np.sqrt(np.mean(np.sum((Ym - Ym.mean(0)) ** 2, 1))))
    ya, ym = Ya / sa, Ym / sm
    Ha, ha, va, _ = init.ellipsoid_fit(ya)
    Hm, hm, vm, _ = init.ellipsoid_fit(ym)
    U = init.unit_rows(ya @ Ha.T - va)
    W = init.unit_rows(ym @ Hm.T - vm)
    cand, _ = core.decide_sign(init.detect_axes(U, W)["candidates"], S.DEFAULT_DIP, "--dip", "LSM9DS1")
    P = cand["P"]
    st = exact.State(Ha, va, Hm, P, P @ vm, cand["R0"], cand["d"], U, init.unit_rows(ym @ (P @ Hm).T - P @ vm))
    N = len(Ya)
    sa_, sm_ = noise[0] / sa, noise[1] / sm
    lam_a, lam_m = 1.0 / sa_ ** 2, 1.0 / sm_ ** 2
    lam_al = 100.0 / ((1 - cand["d"] ** 2) * (sa_ ** 2 + sm_ ** 2))
    w = (np.full(N, math.sqrt(lam_a)), np.full(N, math.sqrt(lam_m)), np.full(N, math.sqrt(lam_al)))
    return st, ya, ym, w


def bench_speed(sizes, paper_sizes, reps, paper_max_iter):
    rows = []
    for N in sizes:
        truth, sim = problem(N, 100 + N)
        st, ya, ym, w = start_state(sim, sim["noise"])
        ts = []
        for _ in range(reps if N <= 10000 else 3):
            t0 = time.perf_counter()
            st_e, r = exact.solve(st, ya, ym, *w)
            ts.append(time.perf_counter() - t0)
        t_exact = min(ts)
        t0 = time.perf_counter()
        full = solver.fit(sim["Ya"], sim["Ym"], dip_deg=S.DEFAULT_DIP, sensor="LSM9DS1", units=("g", "gauss"),
                          noise=sim["noise"])
        t_fit = time.perf_counter() - t0
        ev = S.evaluate(full.calibration, truth)
        row = {"N": N, "exact_s": t_exact, "exact_nit": r.nit, "fit_s": t_fit,
               "heading_rms": ev["heading_rms_deg"], "dip_err": ev["dip_error_deg"]}
        if N in paper_sizes:
            # GD on the same weights as the paper method uses (its constants), and exact on
            # those same weights for the like-for-like ratio
            pw = dict(paper.DEFAULT_WEIGHTS)
            x0 = st.copy()
            x0.Ha, x0.va, x0.R, x0.d = np.eye(3), np.zeros(3), np.eye(3), -math.sin(math.radians(S.DEFAULT_DIP))
            x0.F = init.unit_rows(ya)
            t0 = time.perf_counter()
            _, rp = paper.solve(x0, ya, ym, pw, max_iter=paper_max_iter)
            t_paper = time.perf_counter() - t0
            one = np.ones(N)
            ts = []
            for _ in range(reps):
                t0 = time.perf_counter()
                _, re_ = exact.solve(st, ya, ym, one, one, one)
                ts.append(time.perf_counter() - t0)
            t_ex_pw = min(ts)
            row.update({"paper_s": t_paper, "paper_nit": rp.nit, "paper_status": rp.message,
                        "exact_pw_s": t_ex_pw, "ratio": t_paper / t_ex_pw,
                        "cost_gap": (rp.constrained_cost - re_.cost) / re_.cost})
        rows.append(row)
        print("  N=%d done" % N, file=sys.stderr)
    return rows


# ---------------------------------------------------------------- Cramer-Rao bound
def chart_from_cal(cal, P, R_ref):
    Ha = np.linalg.inv(np.asarray(cal["accel"]["T"]))
    Hm = np.linalg.inv(np.asarray(cal["mag"]["T"]))
    G = P.T @ Hm
    va = Ha @ np.asarray(cal["accel"]["h"])
    vm = Hm @ np.asarray(cal["mag"]["h"])
    w = gauge.logm_so3(np.asarray(cal["R"]) @ R_ref.T)
    d = -math.sin(math.radians(cal["inclination_deg"]))
    return np.concatenate([exact.sym_to(Ha), va, exact.sym_to(G), vm, w, [d]])


def model_readings(theta, P, R_ref, C):
    Ha = exact.sym_from(theta[0:6])
    va = theta[6:9]
    Hm = P @ exact.sym_from(theta[9:15])
    vm = theta[15:18]
    R = gauge.expm_so3(theta[18:21]) @ R_ref
    d = theta[21]
    F = np.einsum("kji,j->ki", C, [0.0, 0.0, 1.0])
    B = np.einsum("kji,j->ki", C, [0.0, math.sqrt(1 - d * d), d])
    M = B @ R
    return (F + va) @ np.linalg.inv(Ha).T, (M + vm) @ np.linalg.inv(Hm).T


def crb(theta, P, R_ref, C, sig_a, sig_m):
    K = len(C)
    h = 1e-7
    Jt = np.zeros((K, 6, 22))
    for j in range(22):
        e = np.zeros(22)
        e[j] = h
        a1, m1 = model_readings(theta + e, P, R_ref, C)
        a2, m2 = model_readings(theta - e, P, R_ref, C)
        Jt[:, :, j] = np.concatenate([a1 - a2, m1 - m2], 1) / (2 * h)
    Jp = np.zeros((K, 6, 3))
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-7
        Cp = C @ gauge.expm_so3(e)
        Cm = C @ gauge.expm_so3(-e)
        a1, m1 = model_readings(theta, P, R_ref, Cp)
        a2, m2 = model_readings(theta, P, R_ref, Cm)
        Jp[:, :, j] = np.concatenate([a1 - a2, m1 - m2], 1) / 2e-7
    Wd = np.array([1 / sig_a ** 2] * 3 + [1 / sig_m ** 2] * 3)
    info = np.zeros((22, 22))
    for k in range(K):
        A = Jt[k] * Wd[:, None]
        Itt = Jt[k].T @ A
        Itp = A.T @ Jp[k]
        Ipp = Jp[k].T @ (Jp[k] * Wd[:, None])
        info += Itt - Itp @ np.linalg.solve(Ipp, Itp.T)
    return np.linalg.inv(info)


def bench_crb(runs, per_pose=100):
    rng = np.random.default_rng(2024)
    truth = S.make_truth(rng)
    C = S.plan_orientations("24", rng)
    P = np.diag([-1.0, 1.0, 1.0])
    R_ref = np.asarray(truth["R"])
    th0 = chart_from_cal(truth, P, R_ref)
    sig_a, sig_m = S.NOISE_G[16] / math.sqrt(per_pose), S.NOISE_GAUSS[16] / math.sqrt(per_pose)
    bound = crb(th0, P, R_ref, C, sig_a, sig_m)
    errs = []
    heads = []
    times = []
    for r in range(runs):
        sim = S.simulate(truth, C, np.random.default_rng(10000 + r), per_pose=per_pose, quantize=False)
        t0 = time.perf_counter()
        res = solver.fit(sim["Ya"], sim["Ym"], dip_deg=S.DEFAULT_DIP, sensor="LSM9DS1", units=("g", "gauss"),
                         sd_a=sim["sd_a"], sd_m=sim["sd_m"], n=sim["n"])
        times.append(time.perf_counter() - t0)
        errs.append(chart_from_cal(res.calibration, P, R_ref) - th0)
        heads.append(S.evaluate(res.calibration, truth)["heading_rms_deg"])
    E = np.array(errs)
    rmse = np.sqrt(np.mean(E ** 2, 0))
    sd_b = np.sqrt(np.diag(bound))
    ratio = rmse / sd_b
    names = ["Ha%d%d" % ij for ij in exact._SYM] + ["va_x", "va_y", "va_z"] + \
            ["G%d%d" % ij for ij in exact._SYM] + ["vm_x", "vm_y", "vm_z", "R_x", "R_y", "R_z", "d"]
    # overall efficiency: E[e^T CRB^-1 e] / 22 (1 for an efficient estimator)
    Bi = np.linalg.inv(bound)
    eff = float(np.mean(np.einsum("ri,ij,rj->r", E, Bi, E)) / 22)
    dip_cos = math.cos(math.radians(S.DEFAULT_DIP))
    return {"runs": runs, "names": names, "ratio": ratio, "rmse": rmse, "bound": sd_b, "eff": eff,
            "dip_rmse_deg": float(np.degrees(rmse[21] / dip_cos)), "dip_crb_deg": float(np.degrees(sd_b[21] / dip_cos)),
            "heading_rms_mean": float(np.mean(heads)), "fit_time_median": float(np.median(times))}


_MILLION = r"""
import resource, sys, time
import numpy as np
from dipcal import simulate as S, solver
N, per = int(sys.argv[1]), int(sys.argv[2])
rng = np.random.default_rng(1)
truth = S.make_truth(rng)
sim = S.simulate(truth, S.random_rotations(rng, N // per), rng, per_pose=per, raw=True)
m0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
t0 = time.perf_counter()
res = solver.fit(sim["Ya"], sim["Ym"], dip_deg=S.DEFAULT_DIP, sensor="LSM9DS1", units=("g", "gauss"))
t = time.perf_counter() - t0
m1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
ev = S.evaluate(res.calibration, truth)
print("%d %.2f %.0f %.0f %d %d %.4f" % (N, t, m0 / 1024, m1 / 1024, res.robust["passes"], res.nit,
                                        ev["heading_rms_deg"]))
"""


def bench_large(sizes, per_pose=500):
    """``solver.fit`` alone on raw streams (no pose column: still segments found) of
    ``per_pose`` samples per random pose, each size in a fresh process for its peak memory."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([os.path.join(HERE, "..", "host"),
                                                       os.path.join(HERE, "..", "shared_model")]))
    out = []
    for N in sizes:
        r = subprocess.run([sys.executable, "-c", _MILLION, str(N), str(per_pose)], capture_output=True, text=True,
                           env=env)
        if r.returncode:
            raise SystemExit(r.stderr)
        out.append(r.stdout.split())
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=100, help="Monte Carlo runs (>= 50)")
    ap.add_argument("--quick", action="store_true", help="small sizes only")
    ap.add_argument("--paper-max-iter", type=int, default=300000)
    args = ap.parse_args()
    sizes = [100, 1000] if args.quick else [100, 1000, 10000, 100000]
    paper_sizes = [100] if args.quick else [100, 1000]
    print("machine: %s" % machine())
    print("uname -m: %s; load average at start %.2f %.2f %.2f" % ((platform.machine(),) + os.getloadavg()))
    print()
    print("## Speed (random orientations, 1 sample per row, LSM9DS1 noise, +-16 g / +-16 gauss)")
    print()
    print("| N | exact solve [ms] | LM iterations | whole fit [ms] | heading RMS err [deg] | dip err [deg] |")
    print("|---:|---:|---:|---:|---:|---:|")
    rows = bench_speed(sizes, paper_sizes, reps=5, paper_max_iter=args.paper_max_iter)
    for r in rows:
        print("| %d | %.1f | %d | %.0f | %.3f | %+.4f |" % (r["N"], 1e3 * r["exact_s"], r["exact_nit"],
                                                           1e3 * r["fit_s"], r["heading_rms"], r["dip_err"]))
    print()
    print("| N | paper GD [s] | GD iterations | GD stop | exact, same weights [ms] | ratio paper/exact | constrained cost: paper above exact |")
    print("|---:|---:|---:|---|---:|---:|---:|")
    for r in rows:
        if "paper_s" in r:
            print("| %d | %.2f | %d | %s | %.1f | %.0fx | %.2e |" % (r["N"], r["paper_s"], r["paper_nit"],
                                                                  r["paper_status"], 1e3 * r["exact_pw_s"],
                                                                  r["ratio"], r["cost_gap"]))
    print()
    if not args.quick:
        print("## solver.fit on raw streams (500 samples per random pose, no pose column), one process per size")
        print()
        print("| rows | solver.fit [s] | peak RSS before fit [MB] | peak RSS after [MB] | IRLS passes | LM iterations "
              "(last pass) | heading RMS err [deg] |")
        print("|---:|---:|---:|---:|---:|---:|---:|")
        for row in bench_large([100000, 1000000]):
            print("| %s | %s | %s | %s | %s | %s | %s |" % tuple(row))
        print()
    c = bench_crb(max(50, args.runs))
    print("## Accuracy vs Cramer-Rao bound (%d Monte Carlo runs, the board's 24-pose plan with +-20 deg hand error, "
          "100 samples per pose)" % c["runs"])
    print()
    print("RMS error / CRB standard deviation per parameter (1.0 = efficient):")
    print()
    print("| " + " | ".join(c["names"]) + " |")
    print("|" + "---:|" * len(c["names"]))
    print("| " + " | ".join("%.2f" % x for x in c["ratio"]) + " |")
    print()
    print("median ratio %.2f, max ratio %.2f; overall efficiency E[e' CRB^-1 e]/22 = %.2f"
          % (np.median(c["ratio"]), np.max(c["ratio"]), c["eff"]))
    print("dip: RMS error %.4f deg, CRB %.4f deg; mean heading RMS error %.3f deg; median fit time %.0f ms"
          % (c["dip_rmse_deg"], c["dip_crb_deg"], c["heading_rms_mean"], 1e3 * c["fit_time_median"]))
    print()
    print("load average at end %.2f %.2f %.2f" % os.getloadavg())


if __name__ == "__main__":
    main()
