"""One Levenberg-Marquardt driver for the fast and the reference path of ``exact``.

The driver knows nothing of the problem; a *model* object supplies it (see
``exact.FastModel`` and ``exact.ReferenceModel``)::

    c, r = model.evaluate(x)            # cost at x, and whatever linearize needs
    sysd = model.linearize(x, r)        # everything of a step that does not depend on mu
    g = model.gradient_norm(sysd)       # max |gradient|
    step, pred = model.step(sysd, mu)   # damped Gauss-Newton step, decrease it predicts
    x2 = model.apply(x, step)
    s = model.step_norm(step)           # largest global change / local angle

Damping mu is adapted by the gain ratio rho = actual / predicted decrease (Nielsen's rule:
mu *= max(1/3, 1 - (2 rho - 1)^3) after an accepted step, mu *= nu, nu *= 2 after a
rejected one).  Stopping reasons, each with its own status (after scipy's
``least_squares``, ``_lsq/common.py``)::

    >>> TERMINATION_MESSAGES[2]
    'the relative decrease of the cost is below ftol and the step is small'

Status > 0: converged; 0: iteration limit; < 0: stopped before converging.  The paper's
gradient descent reports from the same table (1, 5, 6 and 0, -2).
"""

import time

TERMINATION_MESSAGES = {
    -2: "time limit reached before convergence",
    -1: "stopped by the caller",
    0: "maximum number of iterations reached",
    1: "gradient below gtol",
    2: "the relative decrease of the cost is below ftol and the step is small",
    3: "step below xtol",
    4: "no further decrease possible (converged to machine precision)",
    # the paper's gradient descent (``paper.gradient_descent``), same table
    5: "relative decrease over the window below ftol",
    6: "line search failed (no decrease along -grad: converged to machine precision)",
}

MAX_TRIALS = 30          # rejected trial steps per iteration before giving up


def levenberg_marquardt(model, x, max_iter=100, ftol=1e-12, xtol=1e-10, gtol=1e-14, mu0=1e-4,
                        callback=None, max_time_s=None):
    """Minimise model's cost from x.  Returns (x, info) with info keys status, message,
    nit, nfev, cost, history (cost after each iteration, history[0] at the start).
    ``callback(iteration, cost)`` is called after every accepted step; if it returns True
    the driver stops (status -1)."""
    t0 = time.perf_counter()
    c, r = model.evaluate(x)
    history = [c]
    mu, nu = mu0, 2.0
    status = 0
    nit, nfev = 0, 1
    for it in range(max_iter):
        nit = it + 1
        sysd = model.linearize(x, r)
        if model.gradient_norm(sysd) <= gtol * max(1.0, c):
            status, nit = 1, it
            break
        accepted = False
        for _ in range(MAX_TRIALS):
            step, pred = model.step(sysd, mu)
            xn = model.apply(x, step)
            cn, rn = model.evaluate(xn)
            nfev += 1
            if cn < c:
                accepted = True
                break
            if pred <= 1e-14 * c:
                break                  # the model predicts less than rounding: converged
            mu *= nu
            nu *= 2.0
        if not accepted:
            status, nit = 4, it
            break
        rho = (c - cn) / max(pred, 1e-300)
        mu *= max(1.0 / 3.0, 1.0 - (2.0 * min(max(rho, 0.0), 1.0) - 1.0) ** 3)
        nu = 2.0
        size = model.step_norm(step)
        rel = (c - cn) / max(c, 1e-300)
        x, r, c = xn, rn, cn
        history.append(c)
        if callback is not None and callback(nit, c):
            status = -1
            break
        if rel < ftol and size < xtol ** 0.5:
            status = 2
            break
        if size < xtol:
            status = 3
            break
        if max_time_s is not None and time.perf_counter() - t0 > max_time_s:
            status = -2
            break
    return x, {"status": status, "message": TERMINATION_MESSAGES[status], "nit": nit, "nfev": nfev,
               "cost": c, "history": history, "time_s": time.perf_counter() - t0}
