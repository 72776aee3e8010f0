"""``--to mag_cal``: the dict circuitpython-mag-cal's ``Calibration.from_dict`` loads.

mag_cal's sensor model is ``apply(y) = (P y - centre) @ transform`` (row vectors, ``P`` the
signed axis permutation of its ``axes`` string), so a full linear model fits.  For
``b = B (y_m - h_m)`` (B = R T_m^-1, the alignment folded into the magnetometer) the export
takes the signed permutation ``P`` closest to ``B`` (a die mounted upside down gets e.g.
``"+X-Y-Z"``), ``centre = P h_m`` and ``transform = (B P^T)^T``: the same map, with a positive
diagonal, because mag_cal turns a calibrated vector back into a field strength by dividing by
the mean of that diagonal (``field_avg`` then is the fitted field, ``field_std`` its spread).
mag_cal's gravity vector points down where dipcal's f points up: the accelerometer is done
the same way with ``-A`` (normally ``axes = "-X-Y-Z"``).
mag_cal reads azimuth of the device's +Y axis (dipcal: heading of +x, or any axis given).
mag_cal has no gyroscope model: a calibration's ``gyro`` entry is dropped, and the drops
line says so (use the C or MicroPython export for it).
"""

from dipcal.export import Export, dropped

_KEPT = ["accel T and h, mag T and h, R (alignment folded into the magnetometer transform)",
         "fitted dip (dip_avg)", "field spread (field_avg, field_std from the fit's residual RMS)"]


_PERMS = ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0))


def signed_permutation(M):
    """(idx, sign) of the signed permutation P closest to M: P[i][idx[i]] = sign[i], chosen to
    maximise trace(M P^T) = sum_i sign[i] M[i][idx[i]] (then every term of it is >= 0)."""
    idx = max(_PERMS, key=lambda p: sum(abs(M[i][p[i]]) for i in range(3)))
    return idx, [1.0 if M[i][idx[i]] >= 0 else -1.0 for i in range(3)]


def axes_string(idx, sign):
    """mag_cal's axes text: for each device axis, the sensor axis it reads ("+X-Y-Z")."""
    return "".join(("+" if s > 0 else "-") + "XYZ"[k] for k, s in zip(idx, sign))


def _sensor(M, h, rms_pct):
    """mag_cal sensor dict for the map v = M (y - h)."""
    idx, sign = signed_permutation(M)
    # M P^T: column i of it is sign[i] * column idx[i] of M; mag_cal wants its transpose
    MPt = [[M[r][idx[i]] * sign[i] for i in range(3)] for r in range(3)]
    transform = [[float(MPt[j][i]) for j in range(3)] for i in range(3)]
    centre = [float(sign[i] * h[idx[i]]) for i in range(3)]            # P h
    diag = (transform[0][0] + transform[1][1] + transform[2][2]) / 3.0
    avg = 1.0 / diag  # mag_cal's field strength of a unit calibrated vector: |v| / mean(diag)
    return {"axes": axes_string(idx, sign), "transform": transform, "centre": centre, "rbfs": [],
            "field_avg": avg, "field_std": abs(avg) * (rms_pct or 0.0) / 100.0}


def as_dict(form, cal):
    q = cal.get("quality") or {}
    minus_A = [[-x for x in row] for row in form.A]      # mag_cal's gravity points down
    return {"mag": _sensor(form.B, form.h_m, q.get("mag_norm_rms_pct")),
            "grav": _sensor(minus_A, form.h_a, q.get("accel_norm_rms_pct")),
            "dip_avg": form.inclination_deg}


def render(form, cal):
    import json
    d = as_dict(form, cal)
    # gravity and field go in as field_avg (mag_cal's own strength convention, see above)
    out = ["units (%s, %s) and sensor settings: mag_cal files do not record them"
           % (form.units["accel"], form.units["mag"]),
           "format name and version: mag_cal files have none"]
    if form.disturbance:
        out.append("disturbance thresholds (mag_cal's check_field_strengths takes its own strictness)")
    if "gyro" in cal:
        out.append("gyro calibration (T, h, units.gyro): mag_cal has no gyroscope; use --to c or "
                   "--to micropython for it")
    out += dropped(cal, ("format", "version", "units", "sensor", "disturbance", "gravity", "field", "gyro"))
    out = [x + "; only its residual RMS goes into field_std" if x.startswith("quality record") else x for x in out]
    return Export("mag_cal", json.dumps(d, indent=1) + "\n", _KEPT, out)
