"""``dipcal fit LOG.csv [more logs] -o CALIB.json``: fit a joint calibration.

Reads dipcal logs or plain 6-column CSV (ax,ay,az,mx,my,mz), fits with the ``exact``
method (default) or the paper's gradient descent, writes the calibration (format v1)
and prints a short summary.  An existing calibration is never replaced by a fit that
failed or whose verdict is ``poor`` (unless --force).
"""

import math
import os

import numpy as np

from dipcal import files, wmm
from dipcal.errors import DipcalError
from dipcal.solver import core, gauge

SD_COLS = ("ax_sd", "ay_sd", "az_sd", "mx_sd", "my_sd", "mz_sd")
_META_NUM = ("accel_range_g", "mag_range_gauss", "accel_odr_hz", "mag_odr_hz")


def add_arguments(p):
    p.add_argument("logs", nargs="+", metavar="LOG.csv", help="log(s) of still poses")
    p.add_argument("-o", "--output", required=True, metavar="CALIB.json", help="calibration to write")
    p.add_argument("--method", choices=("exact", "paper"), default="exact",
                   help="exact: Eq. 13 by Levenberg-Marquardt (default); paper: Eq. 14 gradient descent")
    p.add_argument("--lat", type=float, help="latitude, deg (north +), for the WMM dip")
    p.add_argument("--lon", type=float, help="longitude, deg (east +)")
    p.add_argument("--alt", type=float, default=0.0, help="altitude, km (default 0)")
    p.add_argument("--date", help="date YYYY-MM-DD for the WMM (default today)")
    p.add_argument("--dip", type=float, help="expected dip, deg (WMM sign: + when the field points down)")
    p.add_argument("--sensor", help="sensor name for its known axis map (e.g. lsm9ds1); default: the log's")
    p.add_argument("--no-robust", action="store_true", help="keep every row (no outlier rejection)")
    p.add_argument("--force", action="store_true", help="overwrite CALIB.json even with a poor fit")


def _num(v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        return v
    return int(x) if x == int(x) else x


def _load(paths):
    Ya, Ym, sda, sdm, nn, labels = [], [], [], [], [], []
    units = None
    meta = {}
    have_sd = True
    for path in paths:
        log = files.read_log(path)
        u = (log.unit("accel") or "counts", log.unit("mag") or "counts")
        if units is not None and u != units:
            raise DipcalError("%s has units accel %s, mag %s but %s has %s, %s: fit logs of one unit together"
                              % (path, u[0], u[1], paths[0], units[0], units[1]))
        units = u
        for k, v in log.meta.items():
            meta.setdefault(k, v)
        cols = [log.column(c) for c in ("ax", "ay", "az", "mx", "my", "mz")]
        A = np.column_stack(cols)
        Ya.append(A[:, :3])
        Ym.append(A[:, 3:])
        if all(log.has(c) for c in SD_COLS) and log.has("n"):
            sda.append(np.column_stack([log.column(c) for c in SD_COLS[:3]]))
            sdm.append(np.column_stack([log.column(c) for c in SD_COLS[3:]]))
            nn.append(np.asarray(log.column("n"), float))
        else:
            have_sd = False
        pose = log.column("pose") if log.has("pose") else None
        for i, ln in enumerate(log.lines):
            lab = "%s:%d" % (os.path.basename(path), ln)
            if pose is not None:
                lab += " (pose %s)" % _num(pose[i])
            labels.append(lab)
        for w in log.warnings():
            print("warning: " + w)
    out = {"Ya": np.vstack(Ya), "Ym": np.vstack(Ym), "units": units, "meta": meta, "labels": labels}
    if have_sd:
        out["sd_a"], out["sd_m"], out["n"] = np.vstack(sda), np.vstack(sdm), np.concatenate(nn)
    return out


def _ranges(meta, units):
    ra = rm = None
    if "accel_range_g" in meta:
        r = float(meta["accel_range_g"])
        ra = {"g": r, "m/s2": r * 9.80665, "counts": 32767.0}[units[0]]
    elif units[0] == "counts":
        ra = 32767.0
    if "mag_range_gauss" in meta:
        r = float(meta["mag_range_gauss"])
        rm = {"gauss": r, "uT": r * 100.0, "counts": 32767.0}[units[1]]
    elif units[1] == "counts":
        rm = 32767.0
    return ra, rm


def _fmt_mat(M):
    return "[" + "; ".join(" ".join("%9.5f" % x for x in row) for row in M) + "]"


def run(args):
    data = _load(args.logs)
    units = data["units"]
    meta = data["meta"]
    sensor = args.sensor or meta.get("sensor")
    if sensor:
        try:
            from dipcal_model import axes
            axes.axis_map(sensor)
        except ValueError as e:
            if args.sensor:
                raise DipcalError(str(e))
            print("note: log sensor %r has no known axis map; the sign needs --dip or --lat/--lon" % sensor)
            sensor = None
    dip = args.dip
    dip_source = "--dip" if dip is not None else None
    exp_field = None
    exp = None
    if (args.lat is None) != (args.lon is None):
        raise DipcalError("give both --lat and --lon (or --dip DEG)")
    if args.lat is not None:
        if args.dip is not None:
            raise DipcalError("give either --lat/--lon or --dip, not both")
        exp = wmm.expected(args.lat, args.lon, args.alt, args.date)
        dip = exp.dip_deg
        dip_source = "WMM2025 at %.4f, %.4f" % (args.lat, args.lon)
        exp_field = exp.field_in(units[1])
    sensor_meta = {}
    if sensor:
        sensor_meta["name"] = str(sensor).upper()
    for k in _META_NUM:
        if k in meta:
            sensor_meta[k] = _num(meta[k])
    try:
        res = core.fit(data["Ya"], data["Ym"], method=args.method, dip_deg=dip, dip_source=dip_source,
                       sensor=sensor, units=units, sd_a=data.get("sd_a"), sd_m=data.get("sd_m"), n=data.get("n"),
                       robust=not args.no_robust, ranges=_ranges(meta, units), expected_field=exp_field,
                       labels=data["labels"], sensor_meta=sensor_meta)
    except DipcalError as e:
        # name the log(s): the solver's messages are about the data, not the command line
        raise DipcalError("%s: %s" % (", ".join(os.path.basename(p) for p in args.logs), e), e.code)
    cal = res.calibration
    q = res.quality
    from dipcal.export.disturbance import thresholds; cal["disturbance"] = thresholds(q)  # noqa: E702 board flags (issue 11)
    if exp is not None:
        cal["quality"]["wmm"] = exp.as_dict()
    if q["verdict"] == "poor" and os.path.exists(args.output) and not args.force:
        raise DipcalError("the fit is poor (%s); %s exists and was kept (use --force to replace it)"
                          % (q["reason"], args.output))
    files.write_calibration(args.output, cal)
    _summary(args, res, dip, dip_source)


def _summary(args, res, dip, dip_source):
    cal = res.calibration
    q = res.quality
    u = cal["units"]
    print("%s: %s fit of %d rows (%d used) in %d iterations, %.3f s"
          % (args.output, res.method, cal["solver"]["rows"], q["rows_used"], res.nit, res.time_s))
    for line in res.notes:
        print("  " + line)
    print("  accel T (%s) %s  h %s" % (u["accel"], _fmt_mat(cal["accel"]["T"]),
                                       " ".join("%.5f" % x for x in cal["accel"]["h"])))
    print("  mag   T (%s) %s  h %s" % (u["mag"], _fmt_mat(cal["mag"]["T"]),
                                       " ".join("%.5f" % x for x in cal["mag"]["h"])))
    print("  misalignment R: %.2f deg (+- %.2f)" % (q["misalignment_deg"], q.get("misalignment_se_deg", float("nan"))))
    line = "  dip %.3f deg (+- %.3f)" % (cal["inclination_deg"], q["dip_se_deg"])
    if dip is not None:
        line += ", expected %.3f (%s): difference %+.3f" % (dip, dip_source, cal["inclination_deg"] - dip)
    print(line)
    fl = "  gravity %.5g %s, field %.5g %s" % (cal["gravity"], u["accel"], cal["field"], u["mag"])
    if "field_expected" in q:
        fl += " (WMM %.5g)" % q["field_expected"]
    print(fl)
    print("  residual RMS: gravity %.3f %%, field %.3f %%, dip %.3f deg; predicted heading error %.2f deg"
          % (q["accel_norm_rms_pct"], q["mag_norm_rms_pct"], q["dip_rms_deg"], q["heading_error_deg"]))
    if res.outliers:
        print("  %d rows rejected:" % len(res.outliers))
        for o in res.outliers[:20]:
            print("    %s: %s" % (o["where"], o["reason"]))
        if len(res.outliers) > 20:
            print("    ... %d more (see solver.outliers in the file)" % (len(res.outliers) - 20))
    print("  verdict: %s (%s)" % (q["verdict"], q["reason"]))
