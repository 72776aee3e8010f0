"""``--to mag_cal``: the dict circuitpython-mag-cal's ``Calibration.from_dict`` loads.

mag_cal's sensor model is ``apply(y) = (axes(y) - centre) @ transform`` (row vectors), so a
full linear model fits: ``transform = A^T`` and ``B^T`` (B = R T_m^-1, the alignment is
folded into the magnetometer), ``centre = h``.  mag_cal's gravity vector points down where
dipcal's f points up: the accelerometer gets ``axes = "-X-Y-Z"`` and ``centre = -h_a``.
mag_cal reads azimuth of the device's +Y axis (dipcal: heading of +x, or any axis given).
"""

from dipcal.export import Export, dropped_records

_KEPT = ["accel T and h, mag T and h, R (alignment folded into the magnetometer transform)",
         "fitted dip (dip_avg)", "field spread (field_avg, field_std from the fit's residual RMS)"]


def _t(M):
    return [[float(M[j][i]) for j in range(3)] for i in range(3)]


def _sensor(axes, transform, centre, rms_pct):
    diag = (transform[0][0] + transform[1][1] + transform[2][2]) / 3.0
    avg = 1.0 / diag  # mag_cal's field strength of a unit calibrated vector: |v| / mean(diag)
    return {"axes": axes, "transform": transform, "centre": [float(x) for x in centre], "rbfs": [],
            "field_avg": avg, "field_std": abs(avg) * (rms_pct or 0.0) / 100.0}


def as_dict(form, cal):
    q = cal.get("quality") or {}
    return {"mag": _sensor("+X+Y+Z", _t(form.B), form.h_m, q.get("mag_norm_rms_pct")),
            "grav": _sensor("-X-Y-Z", _t(form.A), [-x for x in form.h_a], q.get("accel_norm_rms_pct")),
            "dip_avg": form.inclination_deg}


def render(form, cal):
    import json
    d = as_dict(form, cal)
    dropped = ["units (%s, %s) and sensor settings: mag_cal files do not record them"
               % (form.units["accel"], form.units["mag"]),
               "format name and version: mag_cal files have none"]
    if form.disturbance:
        dropped.append("disturbance thresholds (mag_cal's check_field_strengths takes its own strictness)")
    dropped += dropped_records(cal)
    return Export("mag_cal", json.dumps(d, indent=1) + "\n", _KEPT, dropped)
