"""Real-time apply of a dipcal calibration on the board.

Pure Python per sample (``apply``), no heap objects beyond float intermediates, or a
batch of samples with ``ulab.numpy`` when the firmware has it (``apply_batch``).

Example::

    from dipcal_device.apply import Calibrator
    cal = Calibrator.load("calibration.json")
    f, b = cal.apply(imu.accel(), imu.magnet())      # calibrated, accel axes
    cal.heading_deg(), cal.pitch_roll_deg(), cal.dip_deg(), cal.magnitudes()
    F, B = cal.apply_batch(accel_rows, mag_rows)      # N x 3 each (ulab only)
"""

try:
    from ulab import numpy as np
except ImportError:
    np = None

from dipcal_model import model

DEFAULT_PATH = "calibration.json"  # store.DEFAULT_PATH


def _load(path):
    """store.load, with the reader imported only for the load (a small heap keeps none of it)."""
    import dipcal_device
    mods = ("dipcal_device.store", "dipcal_model.calcheck", "dipcal_device.fs")
    had = dipcal_device.loaded(mods)
    from dipcal_device import store
    try:
        return store.load(path)
    finally:
        dipcal_device.unload(mods, had)


class Calibrator(model.Model):
    """A calibration loaded once, applied per sample (pure Python) or per batch (ulab)."""

    def __init__(self, cal, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
        model.Model.__init__(self, cal, axis, declination_deg)
        self._np = None
        if np is not None:
            c = self.c
            A = np.array([[c[0], c[1], c[2]], [c[4], c[5], c[6]], [c[8], c[9], c[10]]])
            B = np.array([[c[12], c[13], c[14]], [c[16], c[17], c[18]], [c[20], c[21], c[22]]])
            a0 = np.array([c[3], c[7], c[11]])
            b0 = np.array([c[15], c[19], c[23]])
            # Rows are samples: F = Y A^T - a0 (ulab broadcasts the 1-D offset over rows).
            self._np = (A.transpose(), a0, B.transpose(), b0)

    @classmethod
    def load(cls, path=DEFAULT_PATH, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
        """Read, check and apply ``path``; ValueError (naming the file and the fix) otherwise."""
        try:
            return cls(_load(path), axis, declination_deg)
        except MemoryError:
            raise ValueError("%s: not enough free memory to load it; load the calibration "
                             "before the rest of the program" % path)

    def has_ulab(self):
        return self._np is not None

    if np is None:
        def apply_batch(self, accel_rows, mag_rows):
            raise ValueError("apply_batch needs ulab; this firmware has none: call apply() per sample")

    else:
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
