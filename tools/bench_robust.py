#!/usr/bin/env python3
"""Benchmark of the robust pipeline (a script, not a test): issue 8's table.

1. Clean sessions: plans 12, 24 and 12 random orientations x pose means, raw rows with a
   pose column, raw stream without one x units g/gauss, m/s2/uT, g/uT; +-20 deg hand
   error, 100 samples per pose mean, 60 per pose raw.  Prints the refusal rate (must be 0)
   and the distribution of the heading error against the truth (``simulate.evaluate``).
2. Disturbed sessions (``--disturbed 3``, 24 plan): precision and recall of the rejected
   poses (a raw row counts for its pose), heading error with and without the robust steps.
2b. Raw sessions with hand-held poses (24 plan, ``--moving 0.15 --disturbed 1``, 60 samples per
   pose), with and without the pose column: precision and recall of the rejected rows.
3. Hand-held streams (``--poses random --n 300 --moving 0.3``): fit on every other row;
   precision and recall of the rejected rows against the moving ones, and the spread of
   the per-sample dip on the rows not used (robust sd = 1.4826 MAD over all held-out rows;
   sd over the held-out still rows) against the ``--no-robust`` fit's.

Usage:  PYTHONPATH=host:shared_model python tools/bench_robust.py [--seeds 8] [--hand-seeds 10] [--quick]
"""

import argparse
import itertools
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path[:0] = [os.path.join(HERE, "..", "host"), os.path.join(HERE, "..", "shared_model")]

from dipcal import simulate as S          # noqa: E402
from dipcal import solver                 # noqa: E402
from dipcal.errors import DipcalError     # noqa: E402

UNITS = (("g", "gauss"), ("m/s2", "uT"), ("g", "uT"))
PLANS = ("12", "24", "random:12")
FORMS = ("means", "raw+pose", "raw stream")


def fit(sim, units, form, robust=True, rows=None):
    rows = np.arange(len(sim["Ya"])) if rows is None else rows
    sd_a = None if sim["sd_a"] is None else sim["sd_a"][rows]
    sd_m = None if sim["sd_m"] is None else sim["sd_m"][rows]
    return solver.fit(sim["Ya"][rows], sim["Ym"][rows], units=units, dip_deg=S.DEFAULT_DIP, sensor="LSM9DS1",
                      sd_a=sd_a, sd_m=sd_m, n=sim["n"][rows], robust=robust,
                      groups=sim["groups"][rows] if form != "raw stream" else None)


def pct(x, q):
    return float(np.percentile(x, q)) if len(x) else float("nan")


def clean(seeds):
    print("## 1. clean sessions (%d seeds per cell, %d cells)" % (seeds, len(PLANS) * len(FORMS) * len(UNITS)))
    print()
    print("| plan | form | sessions | refused | heading median | 90 % | max | dip |max| | rows rejected |")
    print("|---|---|---|---|---|---|---|---|---|")
    allh, refused, total = [], 0, 0
    t0 = time.perf_counter()
    for plan, form in itertools.product(PLANS, FORMS):
        hs, ds, rej, nref, n = [], [], [], 0, 0
        for units, seed in itertools.product(UNITS, range(seeds)):
            truth, sim = S.session(5000 + seed, plan, raw=form != "means", units=units,
                                   per_pose=60 if form != "means" else 100)
            n += 1
            try:
                res = fit(sim, units, form)
            except DipcalError as e:
                nref += 1
                print("REFUSED %s %s %s seed %d: %s" % (plan, form, units, seed, e), file=sys.stderr)
                continue
            ev = S.evaluate(res.calibration, truth)
            hs.append(ev["heading_rms_deg"])
            ds.append(abs(ev["dip_error_deg"]))
            rej.append(len(res.outliers) / len(sim["Ya"]))
        allh += hs
        refused += nref
        total += n
        print("| %s | %s | %d | %d | %.3f | %.3f | %.3f | %.3f | %.2f %% max |"
              % (plan, form, n, nref, pct(hs, 50), pct(hs, 90), max(hs), max(ds), 100 * max(rej)))
    print()
    print("clean sessions: %d, refused %d (refusal rate %.1f %%); heading error median %.3f, 90 %% %.3f, "
          "99 %% %.3f, max %.3f deg; %.1f s" % (total, refused, 100.0 * refused / total, pct(allh, 50),
                                               pct(allh, 90), pct(allh, 99), max(allh), time.perf_counter() - t0))
    print()


def prf(found, bad):
    tp = len(found & bad)
    prec = tp / len(found) if found else 1.0
    rec = tp / len(bad) if bad else 1.0
    return prec, rec


def disturbed(seeds):
    print("## 2. disturbed sessions (24 plan, --disturbed 3, %d seeds per form)" % seeds)
    print()
    print("| form | precision (poses) | recall (poses) | heading median robust | no-robust |")
    print("|---|---|---|---|---|")
    for form in FORMS:
        P, R, h, h0 = [], [], [], []
        for seed in range(seeds):
            truth, sim = S.session(6000 + seed, "24", raw=form != "means", disturbed=3,
                                   per_pose=60 if form != "means" else 100)
            res = fit(sim, ("g", "gauss"), form)
            res0 = fit(sim, ("g", "gauss"), form, robust=False)
            bad = set(np.unique(sim["pose"][sim["disturbed"]]).tolist())
            rows = [o["row"] for o in res.outliers]
            found = set(np.unique(sim["pose"][rows]).tolist()) if rows else set()
            p, r = prf(found, bad)
            P.append(p)
            R.append(r)
            h.append(S.evaluate(res.calibration, truth)["heading_rms_deg"])
            h0.append(S.evaluate(res0.calibration, truth)["heading_rms_deg"])
        print("| %s | %.3f | %.3f | %.3f | %.3f |" % (form, np.mean(P), np.mean(R), np.median(h), np.median(h0)))
    print()


def raw_moving(seeds):
    print("## 2b. raw sessions with hand-held poses (24 plan, 60 samples per pose, --moving 0.15 "
          "--disturbed 1, %d seeds per form)" % seeds)
    print()
    print("| form | precision (rows) | recall (rows) | heading median robust | max | no-robust median |")
    print("|---|---|---|---|---|---|")
    for form in ("raw+pose", "raw stream"):
        P, R, h, h0 = [], [], [], []
        for seed in range(seeds):
            truth, sim = S.session(6500 + seed, "24", raw=True, per_pose=60, moving=0.15, disturbed=1)
            res = fit(sim, ("g", "gauss"), form)
            res0 = fit(sim, ("g", "gauss"), form, robust=False)
            bad = set(np.nonzero(sim["moving"] | sim["disturbed"])[0].tolist())
            p, r = prf({o["row"] for o in res.outliers}, bad)
            P.append(p)
            R.append(r)
            h.append(S.evaluate(res.calibration, truth)["heading_rms_deg"])
            h0.append(S.evaluate(res0.calibration, truth)["heading_rms_deg"])
        print("| %s | %.3f | %.3f | %.3f | %.3f | %.3f |" % (form, np.mean(P), np.mean(R), np.median(h), max(h),
                                                         np.median(h0)))
    print()


def hand_held(seeds, n=300, moving=0.3):
    print("## 3. hand-held streams (--poses random --n %d --moving %g, fit on even rows, %d seeds)"
          % (n, moving, seeds))
    print()
    print("| seed | precision (rows) | recall (rows) | held-out dip robust sd: robust / no-robust | still-row sd: "
          "robust / no-robust | heading: robust / no-robust |")
    print("|---|---|---|---|---|---|")
    ratios, ratios_still, P, R = [], [], [], []
    for seed in range(seeds):
        truth, sim = S.session(7000 + seed, n_random=n, moving=moving)
        tr, te = np.arange(0, n, 2), np.arange(1, n, 2)
        still = te[~sim["moving"][te]]
        out = []
        for robust in (True, False):
            res = fit(sim, ("g", "gauss"), "raw+pose", robust=robust, rows=tr)
            rsd = S.dip_spread(res.calibration, sim["Ya"][te], sim["Ym"][te])[1]
            ssd = S.dip_spread(res.calibration, sim["Ya"][still], sim["Ym"][still])[0]
            out.append((res, rsd, ssd, S.evaluate(res.calibration, truth)["heading_rms_deg"]))
        res = out[0][0]
        found = {int(tr[o["row"]]) for o in res.outliers}
        bad = set(tr[sim["moving"][tr]].tolist())
        p, r = prf(found, bad)
        P.append(p)
        R.append(r)
        ratios.append(out[0][1] / out[1][1])
        ratios_still.append(out[0][2] / out[1][2])
        print("| %d | %.3f | %.3f | %.3f / %.3f deg (%.2f) | %.3f / %.3f deg (%.2f) | %.3f / %.3f deg |"
              % (seed, p, r, out[0][1], out[1][1], ratios[-1], out[0][2], out[1][2], ratios_still[-1],
                 out[0][3], out[1][3]))
    print()
    print("hand-held: precision %.3f, recall %.3f; held-out robust dip spread robust / no-robust: median %.2f, "
          "worst %.2f; still rows: median %.2f, worst %.2f (target <= 0.90)"
          % (np.mean(P), np.mean(R), np.median(ratios), max(ratios), np.median(ratios_still), max(ratios_still)))
    print()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter,
                                epilog="Prints markdown tables (docs/robust.md quotes a run).")
    p.add_argument("--seeds", type=int, default=8, help="seeds per clean cell (27 cells; default 8: 216 sessions)")
    p.add_argument("--disturbed-seeds", type=int, default=10, help="seeds per form of the disturbed case")
    p.add_argument("--hand-seeds", type=int, default=10, help="hand-held streams")
    p.add_argument("--quick", action="store_true", help="1 seed per cell, 2 disturbed, 2 hand-held (a smoke run)")
    a = p.parse_args(argv)
    if a.quick:
        a.seeds, a.disturbed_seeds, a.hand_seeds = 1, 2, 2
    if min(a.seeds, a.disturbed_seeds, a.hand_seeds) < 1:
        p.error("seed counts must be positive")
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    print("# bench_robust: %s, load average %.2f %.2f %.2f" % (time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                                                             *load))
    print()
    clean(a.seeds)
    disturbed(a.disturbed_seeds)
    raw_moving(a.disturbed_seeds)
    hand_held(a.hand_seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
