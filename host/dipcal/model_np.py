"""numpy wrapper of the shared model (dipcal_model.model) for whole logs at once.

Gives the same numbers as the per-sample pure-Python model (tested).

Example::

    from dipcal import model_np
    F, B = model_np.apply(cal, Ya, Ym)         # N x 3 each
    model_np.dip_deg(F, B), model_np.heading_deg(F, B)
"""

import numpy as np

from dipcal_model import model


def apply(cal, Ya, Ym):
    Ta = np.asarray(cal["accel"]["T"], float)
    Tm = np.asarray(cal["mag"]["T"], float)
    R = np.asarray(cal["R"], float)
    F = np.linalg.solve(Ta, (np.asarray(Ya, float) - np.asarray(cal["accel"]["h"], float)).T).T
    M = np.linalg.solve(Tm, (np.asarray(Ym, float) - np.asarray(cal["mag"]["h"], float)).T).T
    return F, M @ R.T


# Heading, dip, pitch and roll are dipcal_model.model's own functions, run on the columns
# (F.T[0] is every row's x) with numpy's sqrt and arctan2: one definition of the formulas.

def dip_deg(F, B):
    return model.dip_deg(_cols(F), _cols(B), np.sqrt, np.arctan2)


def heading_deg(F, B, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
    """Headings in [0, 360) (0 where undefined: the model's per-sample ValueError)."""
    east, north = model.east_north(_cols(F), _cols(B), tuple(float(a) for a in axis), np.sqrt)
    return np.mod(np.degrees(np.arctan2(east, north)) + declination_deg, 360.0)


def pitch_roll_deg(F):
    return model.pitch_roll_deg(_cols(F), np.sqrt, np.arctan2)


def dip_deg_of_d(d):
    """The dip (deg, WMM sign) of a field whose direction makes the cosine ``d`` with the
    upward f: the solver's parameter d = f.b / |f||b| = -sin(dip).  The model's dip_deg of
    such a pair (d clipped to [-1, 1]); d a number or an array."""
    d = np.clip(d, -1.0, 1.0)
    return model.dip_deg((0.0, 0.0, 1.0), (np.sqrt(1.0 - d * d), 0.0, d), np.sqrt, np.arctan2)


def d_of_dip_deg(dip_deg):
    """The inverse of dip_deg_of_d: -sin(dip)."""
    return -np.sin(np.radians(dip_deg))


def _cols(X):
    """The three columns of an N x 3 array (a 3 x N view)."""
    return np.asarray(X, float).T
