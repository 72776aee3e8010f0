"""The solver's own error: data that cannot be calibrated.

``FitError`` is a ``dipcal.errors.DipcalError`` (so the CLI turns it into one line and exit
code 1, and callers that catch ``DipcalError`` keep working); its message is one line about
the data, without the log's name, which the caller prefixes::

    try:
        res = solver.fit(Ya, Ym, units=("g", "gauss"))
    except solver.FitError as e:
        raise DipcalError("%s: %s" % (path, e))
"""

from dipcal.errors import DipcalError


class FitError(DipcalError):
    """A refusal of the solver: ``str(e)`` says what the data lack and what to record."""
