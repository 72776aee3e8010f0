"""The solvers' result object, in the style of ``scipy.optimize.OptimizeResult``."""


class FitResult(dict):
    """Result of a dipcal fit: a dict with attribute access.

    Common keys: ``method``, ``success``, ``status`` (>0 converged, 0 iteration limit,
    <0 stopped before converging: -1 by the caller, -2 time limit; the values and messages
    are ``lm.TERMINATION_MESSAGES`` / ``paper.TERMINATION_MESSAGES``), ``message``, ``nit``,
    ``nfev``, ``cost`` (final value of the solver's own
    cost), ``cost_history`` (one value per iteration, for the convergence plot),
    ``time_s`` (optimisation only), ``state`` (the normalised-problem parameters).  The
    top-level ``dipcal.solver.fit`` adds ``calibration`` (the v1 dict), ``quality``,
    ``outliers`` (records ``{file, line, pose, reason, row, where}``), ``notes`` (one-line
    decisions and warnings, e.g. who decided the field's sign), ``weights`` (the ML lambdas),
    ``weights_irls`` (per-row robust weight, 0 = rejected), ``robust`` (IRLS summary, also in
    ``calibration["solver"]["robust"]``), ``groups`` (pose group of each row, given or
    found), ``axis_map``, ``std_errors``, ``time_s``, ``wall_s`` (the whole fit).
    """

    def __getattr__(self, name):
        try:
            return self[name]
        except KeyError:
            raise AttributeError(name)

    def __setattr__(self, name, value):
        self[name] = value

    def __repr__(self):
        keys = [k for k in ("method", "success", "status", "message", "nit", "cost", "time_s") if k in self]
        return "FitResult(%s)" % ", ".join("%s=%r" % (k, self[k]) for k in keys)
