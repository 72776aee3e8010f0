"""Batch apply with ``ulab.numpy`` (imported by dipcal_device.apply only when the
firmware has ulab): N samples calibrated with two matrix products.

Example::

    from dipcal_device.apply import Calibrator
    cal = Calibrator.load("calibration.json")
    F, B = cal.apply_batch(accel_rows, mag_rows)   # N x 3 each
    cal.dips_deg(F, B)
"""

from ulab import numpy as np


class Batch:
    """The ulab half of apply.Calibrator (a mixin over model.Model's coefficients ``c``)."""

    def _setup(self):
        c = self.c
        A = np.array([[c[0], c[1], c[2]], [c[4], c[5], c[6]], [c[8], c[9], c[10]]])
        B = np.array([[c[12], c[13], c[14]], [c[16], c[17], c[18]], [c[20], c[21], c[22]]])
        a0 = np.array([c[3], c[7], c[11]])
        b0 = np.array([c[15], c[19], c[23]])
        # Rows are samples: F = Y A^T - a0 (ulab broadcasts the 1-D offset over rows).
        self._np = (A.transpose(), a0, B.transpose(), b0)

    def apply_batch(self, accel_rows, mag_rows):
        """Calibrate N samples at once with ulab: returns (F, B), N x 3 ndarrays."""
        At, a0, Bt, b0 = self._np
        Ya = accel_rows if isinstance(accel_rows, np.ndarray) else np.array(accel_rows)
        Ym = mag_rows if isinstance(mag_rows, np.ndarray) else np.array(mag_rows)
        if Ya.shape != Ym.shape or len(Ya.shape) != 2 or Ya.shape[1] != 3:
            raise ValueError("apply_batch wants two N x 3 arrays of the same N, got %s and %s"
                             % (Ya.shape, Ym.shape))
        return np.dot(Ya, At) - a0, np.dot(Ym, Bt) - b0

    def dips_deg(self, F, B):
        """Per-row dip (degrees, WMM sign) of batch results, with ulab."""
        d = np.sum(F * B, axis=1)
        c0 = F[:, 1] * B[:, 2] - F[:, 2] * B[:, 1]
        c1 = F[:, 2] * B[:, 0] - F[:, 0] * B[:, 2]
        c2 = F[:, 0] * B[:, 1] - F[:, 1] * B[:, 0]
        return np.degrees(np.arctan2(-d, np.sqrt(c0 * c0 + c1 * c1 + c2 * c2)))
