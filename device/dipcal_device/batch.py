"""Batch apply with ``ulab.numpy`` (imported by dipcal_device.apply only when the
firmware has ulab): N samples calibrated with two matrix products.

Example::

    from dipcal_device.apply import Calibrator
    cal = Calibrator.load("calibration.json")
    F, B = cal.apply_batch(accel_rows, mag_rows)   # N x 3 each
    cal.dips_deg(F, B)
    W = cal.rate_batch(gyro_rows)                  # N x 3 angular rates (gyro entry only)
"""

from ulab import numpy as np

from dipcal_model.model import dip_deg


def _affine(c, k):
    """(M^T, o) of the 12 coefficients at c[k:] (rows of M|o): rows are samples, so
    Y M^T - o calibrates them all (ulab broadcasts the 1-D offset over rows)."""
    M = np.array([[c[k], c[k + 1], c[k + 2]], [c[k + 4], c[k + 5], c[k + 6]],
                  [c[k + 8], c[k + 9], c[k + 10]]])
    return M.transpose(), np.array([c[k + 3], c[k + 7], c[k + 11]])


def _rows(x):
    return x if isinstance(x, np.ndarray) else np.array(x)


class Batch:
    """The ulab half of apply.Calibrator (a mixin over model.Model's coefficients ``c``
    and ``cg``)."""

    def _setup(self):
        self._np = _affine(self.c, 0) + _affine(self.c, 12)
        self._npg = None if self.cg is None else _affine(self.cg, 0)

    def apply_batch(self, accel_rows, mag_rows):
        """Calibrate N samples at once with ulab: returns (F, B), N x 3 ndarrays."""
        At, a0, Bt, b0 = self._np
        Ya = _rows(accel_rows)
        Ym = _rows(mag_rows)
        if Ya.shape != Ym.shape or len(Ya.shape) != 2 or Ya.shape[1] != 3:
            raise ValueError("apply_batch wants two N x 3 arrays of the same N, got %s and %s"
                             % (Ya.shape, Ym.shape))
        return np.dot(Ya, At) - a0, np.dot(Ym, Bt) - b0

    def rate_batch(self, gyro_rows):
        """Calibrated angular rates of N raw gyro samples (N x 3 ndarray, units.gyro)."""
        if self._npg is None:
            self.rate(gyro_rows)  # raises: the calibration has no gyro entry
        Gt, g0 = self._npg
        Y = _rows(gyro_rows)
        if len(Y.shape) != 2 or Y.shape[1] != 3:
            raise ValueError("rate_batch wants an N x 3 array, got %s" % (Y.shape,))
        return np.dot(Y, Gt) - g0

    def dips_deg(self, F, B):
        """Per-row dip (degrees, WMM sign) of batch results: the model's dip_deg on the
        columns, with ulab's sqrt and arctan2."""
        return dip_deg(F.transpose(), B.transpose(), np.sqrt, np.arctan2)
