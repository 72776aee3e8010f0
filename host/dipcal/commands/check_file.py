"""``dipcal check-file FILE...``: validate calibrations and logs, print a summary of each.

A log is read by the loader of ``dipcal fit`` (``dipcal.poses``), so both give the same
verdict on the same file.

Example::

    $ dipcal check-file calibration.json poses.csv
"""

import argparse
import math

from dipcal import files, poses
from dipcal.errors import DipcalError
from dipcal_model.linalg3 import det3, rotation_angle_deg


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("files", nargs="+", metavar="FILE", help="calibration .json or log .csv")
    p.add_argument("--format", choices=poses.FORMATS, default=None,
                   help="force the log format (default: detected)")


def _summary_calibration(path, cal):
    lines = ["%s: dipcal-calibration v%d, units accel %s, mag %s"
             % (path, cal["version"], cal["units"]["accel"], cal["units"]["mag"])]
    da = det3(cal["accel"]["T"])
    dm = det3(cal["mag"]["T"])
    lines.append("  accel: det T %.4g, |h| %.4g" % (da, math.sqrt(sum(x * x for x in cal["accel"]["h"]))))
    lines.append("  mag:   det T %.4g%s, |h| %.4g" % (dm, " (reflected axes)" if dm < 0 else "",
                                                     math.sqrt(sum(x * x for x in cal["mag"]["h"]))))
    lines.append("  R: %.2f deg from identity; inclination %.3f deg"
                 % (rotation_angle_deg(cal["R"]), cal["inclination_deg"]))
    g = cal.get("gyro")
    if g:
        dg = det3(g["T"])
        lines.append("  gyro:  det T %.4g%s, bias |h| %.4g %s" % (dg, " (reflected axes)" if dg < 0 else "",
                                                                math.sqrt(sum(x * x for x in g["h"])),
                                                                cal["units"]["gyro"]))
    sensor = cal.get("sensor")
    if sensor:
        lines.append("  sensor: " + ", ".join("%s=%s" % (k, sensor[k]) for k in sorted(sensor)))
    return lines


_KIND = {"dipcal": "dipcal-log", "motioncal": "MotionCal Raw: stream", "plain": "plain CSV"}


def _summary_log(path, P):
    # the units fit would use: stated, or inferred from the readings' size (poses.load)
    how = {"stated": "", "inferred": " (inferred)", "--units": " (--units)"}
    units = "accel %s%s, mag %s%s" % (P.units[0], how[P.unit_source[0][0]], P.units[1], how[P.unit_source[0][1]])
    kind = _KIND[P.formats[0]]
    if P.formats[0] == "plain" and "format" not in P.metas[0]:
        kind = "headerless %d-column CSV" % (9 if "gx" in P.columns[0] else 6)
    npose = len(set(P.groups.tolist())) if P.has_poses else 0
    lines = ["%s: %s, %d samples, %s%s" % (path, kind, len(P), units,
                                           ", %d poses" % npose if npose else ", no pose column")]
    for w in P.warnings():
        lines.append("  warning: " + w)
    for n in P.notes:
        lines.append("  note: " + n)
    return lines


def run(args: argparse.Namespace) -> None:
    bad = 0
    for path in args.files:
        try:
            if files.looks_like_json(path) or path.lower().endswith(".json"):
                out = _summary_calibration(path, files.read_calibration(path))
            else:
                out = _summary_log(path, poses.load([path], args.format))
        except DipcalError as e:
            if len(args.files) == 1:
                raise
            print("error: %s" % e)
            bad += 1
            continue
        print("\n".join(out))
    if bad:
        raise DipcalError("%d of %d files are not valid" % (bad, len(args.files)))
