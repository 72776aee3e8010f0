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


def _cols(X):
    """The three columns of an N x 3 array (a 3 x N view)."""
    return np.asarray(X, float).T
