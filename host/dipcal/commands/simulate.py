"""``dipcal simulate -o LOG.csv --truth TRUTH.json``: a simulated LSM9DS1 log and its truth.

One row per still pose: the mean of ``--per-pose`` samples with ``n`` and per-axis sd
columns (``--raw`` writes every sample instead, n = 1).  ``--n TOTAL`` makes TOTAL rows of
random orientations (benchmark sizes; one sample per row unless --per-pose is given).
The truth is a calibration file (v1) of the true parameters in the log's units.

Both files follow the one output rule (``dipcal.files.write_output``): neither may be the
other, and each is replaced only by a complete file that reads back.

Example::

    $ dipcal simulate -o poses.csv --truth truth.json --poses 12 --raw --per-pose 60
"""

import argparse
import os

import numpy as np

from dipcal import files, poses, simulate
from dipcal.cli import EXIT_USAGE, number
from dipcal.errors import DipcalError

MAX_ROWS = 5 * 10 ** 6      # larger logs are refused (poses.MAX_LOG_BYTES)

UNITS = {"g,gauss": ("g", "gauss"), "g,uT": ("g", "uT"), "m/s2,uT": ("m/s2", "uT"),
         "counts": ("counts", "counts")}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("-o", "--output", required=True, metavar="LOG.csv", help="log file to write")
    p.add_argument("--truth", required=True, metavar="TRUTH.json", help="true calibration to write")
    p.add_argument("--seed", type=number("--seed", 0, 2 ** 63 - 1, integer=True), default=1,
                   help="random seed (default 1)")
    p.add_argument("--poses", default=None, metavar="PLAN",
                   help="12 or 24 (the plans, default 24), random (24 random; with --n: TOTAL random), "
                        "random:K or K (K random poses)")
    p.add_argument("--per-pose", type=number("--per-pose", 1, 10 ** 6, integer=True), default=None,
                   help="samples averaged per pose (default 100)")
    p.add_argument("--raw", action="store_true", help="write every sample, not the pose means")
    p.add_argument("--n", type=number("--n", 1, MAX_ROWS, integer=True), default=None, metavar="TOTAL",
                   help="TOTAL rows of random orientations")
    p.add_argument("--units", default="g,gauss", choices=sorted(UNITS), metavar="A,M",
                   help="units of the log: %s (default g,gauss)" % ", ".join(sorted(UNITS)))
    p.add_argument("--disturbed", type=number("--disturbed", 0, 10 ** 6, integer=True), default=0, metavar="K",
                   help="poses near a magnet or steel")
    p.add_argument("--moving", type=number("--moving (a fraction)", 0, 1), default=0.0, metavar="FRAC",
                   help="fraction of hand-held poses, 0 to 1")
    p.add_argument("--dip", type=number("--dip", -90, 90), default=simulate.DEFAULT_DIP,
                   help="true dip, deg (WMM sign)")
    p.add_argument("--field", type=number("--field (gauss)", 0.05, 2.0), default=simulate.DEFAULT_FIELD,
                   help="field strength, gauss (0.05 to 2; the earth's is 0.25-0.65)")
    p.add_argument("--accel-range", type=int, default=16, choices=sorted(simulate.LSB_G), help="g")
    p.add_argument("--mag-range", type=int, default=16, choices=sorted(simulate.LSB_GAUSS), help="gauss")
    p.add_argument("--hand-error", type=number("--hand-error", 0, 90), default=20.0, metavar="DEG",
                   help="placement error of planned poses, 0 to 90 deg")
    p.add_argument("--force", action="store_true",
                   help="replace -o / --truth even when they are not files dipcal simulate wrote")
    p.add_argument("--mount", choices=("normal", "flipped"), default="normal",
                   help="flipped: magnetometer die turned 180 deg about x relative to the accelerometer")


def _plan(args):
    """Orientations and samples per pose; DipcalError for arguments that do not go together."""
    if args.n is not None:
        if args.poses not in (None, "random"):
            raise DipcalError("give --n TOTAL or --poses, not both (--poses random --n TOTAL is TOTAL "
                              "random rows)", EXIT_USAGE)
        return None, args.per_pose or 1
    text = "24" if args.poses is None else str(args.poses)
    if text not in ("12", "24", "random"):
        try:
            k = int(text[len("random:"):] if text.startswith("random:") else text)
        except ValueError:
            raise DipcalError("--poses must be 12, 24, random, random:K or a number of poses K, not %r" % text,
                              EXIT_USAGE)
        if not 1 <= k <= MAX_ROWS:
            raise DipcalError("--poses %s: give 1 to %d poses" % (text, MAX_ROWS), EXIT_USAGE)
        text = "random:%d" % k           # (not "12": that is the 12-pose plan)
    return text, args.per_pose or 100


def _replaceable(path, what):
    """An existing -o that is a simulated log (a '# simulated:' line in its head) or an
    existing --truth that is a truth file (solver method "truth") may be replaced; anything
    else (a real log, a calibration, a note), through a link too, only with --force."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    if what == "log":
        return any(ln.strip().startswith(b"# simulated:") for ln in head.splitlines())
    try:
        cal = files.read_calibration(path)
    except DipcalError:
        return False
    return (cal.get("solver") or {}).get("method") == "truth"


def run(args: argparse.Namespace) -> None:
    for path, what in ((args.output, "log"), (args.truth, "truth")):
        files.check_output(path, force=True, what=what)
        if os.path.exists(path) and not args.force and not _replaceable(path, what):
            raise DipcalError("%s exists and is not a %s written by dipcal simulate; give another name, or "
                              "--force to replace it" % (path, "simulated log" if what == "log" else "truth file"))
    if files.same_file(args.output, args.truth):
        raise DipcalError("-o and --truth are both %s; give two file names" % args.output)
    plan, per_pose = _plan(args)
    npose = args.n if plan is None else {"12": 12, "24": 24, "random": 24}.get(plan) or int(plan.split(":")[1])
    rows = npose * (per_pose if args.raw else 1)
    if rows > MAX_ROWS:
        raise DipcalError("that makes %d rows; at most %d (lower --n, --poses or --per-pose)" % (rows, MAX_ROWS),
                          EXIT_USAGE)
    if args.disturbed > npose:
        raise DipcalError("--disturbed %d is more than the %d poses" % (args.disturbed, npose), EXIT_USAGE)
    rng = np.random.default_rng(args.seed)
    mount = np.diag([1.0, -1.0, -1.0]) if args.mount == "flipped" else None
    truth = simulate.make_truth(rng, accel_range_g=args.accel_range, mag_range_gauss=args.mag_range,
                                dip_deg=args.dip, field_gauss=args.field, mount=mount)
    if plan is None:
        C = simulate.random_rotations(rng, args.n)
    else:
        C = simulate.plan_orientations(plan, rng, args.hand_error)
    sim = simulate.simulate(truth, C, rng, per_pose=per_pose, disturbed=args.disturbed, moving=args.moving,
                            raw=args.raw)
    ua, um = UNITS[args.units]
    sim, sa, sm = simulate.convert_units(sim, ua, um, args.accel_range, args.mag_range)
    truth_u = simulate.scale_truth(truth, sa, sm, ua, um)
    truth_u["sensor"] = dict(truth["sensor"], accel_odr_hz=238, mag_odr_hz=80)
    truth_u["solver"] = {"method": "truth", "message": "dipcal simulate --seed %d" % args.seed,
                         "disturbed_poses": [int(i) for i in np.nonzero(sim["disturbed"])[0] + 1],
                         "moving_poses": [int(i) for i in np.nonzero(sim["moving"])[0] + 1]}
    meta = {"accel_unit": ua, "mag_unit": um, "sensor": "LSM9DS1", "accel_range_g": args.accel_range,
            "mag_range_gauss": args.mag_range, "accel_odr_hz": 238, "mag_odr_hz": 80,
            "simulated": "dipcal-simulate-seed-%d" % args.seed}
    text = simulate.log_text(sim, meta).encode("utf-8")

    def readable(tmp):
        poses.load([tmp])          # the written log reads back with the loader of fit
    files.write_output(args.output, text, check=readable)
    files.write_calibration(args.truth, truth_u)
    n_dist = int(np.sum(sim["disturbed"])) // (1 if not args.raw else per_pose)
    n_mov = int(np.sum(sim["moving"])) // (1 if not args.raw else per_pose)
    print("%s: %d rows (%s poses, %d samples each), units %s, %s; %d disturbed, %d moving poses"
          % (args.output, len(sim["Ya"]), plan if plan in ("12", "24") else "%d random" % npose, per_pose,
             ua, um, n_dist, n_mov))
    print("%s: true calibration (dip %.2f deg, misalignment %.2f deg)"
          % (args.truth, truth["inclination_deg"], simulate.gauge.angle_deg(np.asarray(truth["R"]))))
