"""Real-time apply of a dipcal calibration on the board.

Pure Python per sample (``apply``), no heap objects beyond float intermediates, or a
batch of samples with ``ulab.numpy`` when the firmware has it (``apply_batch``).

Example::

    from dipcal_device.apply import Calibrator
    cal = Calibrator.load("calibration.json")
    f, b = cal.apply(imu.accel(), imu.magnet())      # calibrated, accel axes
    cal.heading_deg(), cal.pitch_roll_deg(), cal.dip_deg(), cal.magnitudes()
    F, B = cal.apply_batch(accel_rows, mag_rows)      # N x 3 each (ulab only)
    w = cal.rate(imu_gyro)        # calibrated angular rate, accel axes, cal.gyro_unit
    W = cal.rate_batch(gyro_rows)                     # N x 3 (ulab only)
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


if np is not None:
    from dipcal_device.batch import Batch as _Batch
else:
    class _Batch:
        """No ulab on this firmware: per-sample apply() only."""
        _np = None

        def _setup(self):
            pass

        def apply_batch(self, accel_rows, mag_rows):
            raise ValueError("apply_batch needs ulab; this firmware has none: call apply() per sample")

        def rate_batch(self, gyro_rows):
            raise ValueError("rate_batch needs ulab; this firmware has none: call rate() per sample")


class Calibrator(_Batch, model.Model):
    """A calibration loaded once, applied per sample (pure Python: ``apply``, and ``rate``
    with a gyro entry) or per batch (ulab: ``apply_batch``, ``rate_batch``, ``dips_deg``,
    see dipcal_device.batch)."""

    def __init__(self, cal, axis=(1.0, 0.0, 0.0), declination_deg=0.0):
        model.Model.__init__(self, cal, axis, declination_deg)
        self._setup()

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

    def disturbance(self):
        """State of the last apply(): ``.flags`` and the numbers (see dipcal_device.disturb)."""
        s = getattr(self, "_ds", None)
        if s is None:
            from dipcal_device import disturb
            s = self._ds = disturb.State(self.cal, self.inclination_deg)
        return s.check(self.f, self.b)

    def disturbed(self):
        """0 if the last sample looks clean, else disturb.MOTION | disturb.MAGNETIC bits."""
        return self.disturbance().flags

    def disturbed_batch(self, F, B):
        """Per-row flags (0..3) of apply_batch results, with ulab."""
        from dipcal_device import disturb
        return disturb.flags_batch(F, B, self.cal, self.inclination_deg)
