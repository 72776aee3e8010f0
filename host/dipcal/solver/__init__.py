"""dipcal solvers: joint accelerometer + magnetometer calibration and axes alignment.

Public API::

    from dipcal import solver
    res = solver.fit(Ya, Ym, method="exact", dip_deg=54.9, sensor="LSM9DS1",
                     units=("g", "gauss"), sd_a=sd_a, sd_m=sd_m, n=n)
    res.calibration      # format v1 dict (canonical gauge, see solver.gauge)
    res.quality, res.outliers, res.notes, res.cost_history, res.nit, res.time_s

Modules: ``core`` (the pipeline, in named stages), ``exact`` (Eq. 13, LM + Schur
complement), ``lm`` (the Levenberg-Marquardt driver and its termination messages),
``paper`` (Eq. 14, gradient descent), ``init`` (ellipsoid fits on pose means, axis
detection), ``segments`` (still segments of raw streams, pose groups, noise), ``gauge``
(rotations, gauge convention), ``quality`` (standard errors, verdict), ``result``,
``errors`` (``FitError``, a ``DipcalError``).
"""

from dipcal.solver.core import fit, decide_sign
from dipcal.solver.errors import FitError
from dipcal.solver.gauge import canonicalize
from dipcal.solver.result import FitResult

__all__ = ["fit", "decide_sign", "canonicalize", "FitResult", "FitError"]
