"""The calibration as a typed object on the host (after imucal's ``CalibrationInfo``).

The file is the ``dipcal-calibration`` v1 JSON that ``dipcal_model.calfile`` validates on
host and board; this object is that file's content with its parts named and typed, for
host code and for users' scripts::

    from dipcal.calibration import Calibration
    cal = Calibration.read("calibration.json")        # validated; DipcalError says what is wrong
    F, B = cal.apply(Ya, Ym)                          # calibrated gravity and field (N, 3)
    cal.accel_T, cal.mag_h, cal.R, cal.inclination_deg, cal.gyro_T
    text = cal.to_json()                              # the file's text (calfile.dumps)
    Calibration.from_json(text) == cal                # round trip

Whatever the file holds beyond the model (``quality``, ``solver``, ``disturbance``,
``created``...) is kept in ``extra`` and written back unchanged.
"""

import dataclasses
import json
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np

from dipcal import files, model_np
from dipcal.errors import DipcalError
from dipcal_model import calfile

_MODEL_KEYS = ("format", "version", "units", "sensor", "accel", "mag", "R", "inclination_deg", "gravity",
               "field", "gyro")


def _matrix(x, shape):
    a = np.array(x, float)
    a.setflags(write=False)
    if a.shape != shape:
        raise ValueError("expected shape %s, got %s" % (shape, a.shape))
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Calibration:
    """A validated calibration: y_a = T_a f + h_a, y_m = T_m R^T b + h_m (f, b in the
    accelerometer's axes), optionally y_g = T_g w + h_g; ``units`` as the file names them."""

    units: Dict[str, str]
    accel_T: np.ndarray
    accel_h: np.ndarray
    mag_T: np.ndarray
    mag_h: np.ndarray
    R: np.ndarray
    inclination_deg: float
    gravity: float
    field: float
    sensor: Dict[str, Any] = dataclasses.field(default_factory=dict)
    gyro_T: Optional[np.ndarray] = None
    gyro_h: Optional[np.ndarray] = None
    gyro_extra: Dict[str, Any] = dataclasses.field(default_factory=dict)
    extra: Dict[str, Any] = dataclasses.field(default_factory=dict)

    # ------------------------------------------------------------------ file form
    @classmethod
    def from_dict(cls, cal: Dict[str, Any], source: str = "calibration") -> "Calibration":
        """From the file's dict; validated by ``calfile.validate`` (ValueError naming what is wrong)."""
        c = calfile.validate(cal, source)
        g = c.get("gyro")
        return cls(units=dict(c["units"]), accel_T=_matrix(c["accel"]["T"], (3, 3)),
                   accel_h=_matrix(c["accel"]["h"], (3,)), mag_T=_matrix(c["mag"]["T"], (3, 3)),
                   mag_h=_matrix(c["mag"]["h"], (3,)), R=_matrix(c["R"], (3, 3)),
                   inclination_deg=float(c["inclination_deg"]), gravity=float(c["gravity"]),
                   field=float(c["field"]), sensor=dict(c.get("sensor") or {}),
                   gyro_T=None if g is None else _matrix(g["T"], (3, 3)),
                   gyro_h=None if g is None else _matrix(g["h"], (3,)),
                   gyro_extra={} if g is None else {k: v for k, v in g.items() if k not in ("T", "h")},
                   extra={k: v for k, v in c.items() if k not in _MODEL_KEYS})

    @classmethod
    def from_json(cls, data: Union[str, bytes, Dict[str, Any]], source: str = "calibration") -> "Calibration":
        """From the file's text (or bytes, or its dict), under the readers' one rule (``calfile.loads``)."""
        if isinstance(data, dict):
            return cls.from_dict(data, source)
        return cls.from_dict(calfile.loads(data, source), source)

    @classmethod
    def read(cls, path: str) -> "Calibration":
        """From a file; DipcalError with the file's name and the fix when it is not a calibration."""
        cal = files.read_calibration(path)
        try:
            return cls.from_dict(cal, path)
        except ValueError as e:
            raise DipcalError(str(e))

    def to_dict(self) -> Dict[str, Any]:
        """The file's dict (plain lists and floats)."""
        out = dict(self.extra)
        out.update({"format": calfile.FORMAT, "version": calfile.VERSION, "units": dict(self.units),
                    "sensor": dict(self.sensor),
                    "accel": {"T": self.accel_T.tolist(), "h": self.accel_h.tolist()},
                    "mag": {"T": self.mag_T.tolist(), "h": self.mag_h.tolist()},
                    "R": self.R.tolist(), "inclination_deg": self.inclination_deg,
                    "gravity": self.gravity, "field": self.field})
        if self.gyro_T is not None:
            out["gyro"] = dict(self.gyro_extra, T=self.gyro_T.tolist(), h=self.gyro_h.tolist())
        return out

    def to_json(self) -> str:
        """The file's text, as ``dipcal fit`` writes it (``calfile.dumps``: validated)."""
        return calfile.dumps(self.to_dict())

    def write(self, path: str, inputs: Tuple[str, ...] = ()) -> None:
        """Write the file under the host's output rule (``files.write_calibration``)."""
        files.write_calibration(path, self.to_dict(), inputs=inputs)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Calibration):
            return NotImplemented
        return json.loads(self.to_json()) == json.loads(other.to_json())

    # ------------------------------------------------------------------ the model
    @property
    def has_gyro(self) -> bool:
        return self.gyro_T is not None

    def apply(self, Ya: Any, Ym: Any) -> Tuple[np.ndarray, np.ndarray]:
        """Calibrated gravity f and field b (N, 3) in the accelerometer's axes (``model_np``)."""
        return model_np.apply(self.to_dict(), Ya, Ym)

    def rate(self, Yg: Any) -> np.ndarray:
        """Calibrated angular rate (N, 3), w = T_g^-1 (y_g - h_g), in ``units['gyro']``."""
        if self.gyro_T is None:
            raise ValueError("this calibration has no gyro entry: fit one with the gyroscope's columns")
        return np.linalg.solve(self.gyro_T, (np.atleast_2d(np.asarray(Yg, float)) - self.gyro_h).T).T
