"""Fixed-step integration of the 9-DOF model.

Classic 4th-order Runge-Kutta with the inputs held constant over a step (zero-order
hold, as a co-simulation slave sees them). `integrate_step` advances one communication
step of size h with n_sub RK4 sub-steps. The state is carried as a list of floats: on
an 18-vector, list arithmetic is cheaper than numpy's per-call overhead, and the FMUs need
no numpy (only `simulate`, which returns arrays for the analyses, imports it).
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from .dynamics import ModelParams, _rhs_real, check_inputs, check_state
from .errors import ModelInputError


def rk4_step(x: list, u: Sequence[float], params: ModelParams, t: float, dt: float,
             f: Callable = _rhs_real) -> list:
    """One RK4 step of size dt from state x (list of floats) with inputs u held."""
    k1 = f(t, x, u, params)
    hdt = 0.5 * dt
    x2 = [a + hdt * b for a, b in zip(x, k1)]
    k2 = f(t + hdt, x2, u, params)
    x3 = [a + hdt * b for a, b in zip(x, k2)]
    k3 = f(t + hdt, x3, u, params)
    x4 = [a + dt * b for a, b in zip(x, k3)]
    k4 = f(t + dt, x4, u, params)
    s = dt / 6.0
    return [a + s * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]


def integrate_step(x, u, params: ModelParams, t: float, h: float, n_sub: int = 1) -> list:
    """Advance the state over one communication step h with n_sub RK4 sub-steps.

    Raises ModelInputError if the state stops being finite (the caller keeps what it had).
    """
    xs = x if type(x) is list else list(map(float, x))
    dt = h / n_sub
    for k in range(n_sub):
        xs = rk4_step(xs, u, params, t + k * dt, dt)
    for v in xs:
        if not math.isfinite(v):
            raise ModelInputError(f"the state became non-finite during the step at t = {t:.6g} s "
                                  f"(h = {h} s, {n_sub} sub-steps): the flight left the model's domain")
    return xs


def simulate(x0, params: ModelParams, t_end: float, h: float, inputs, n_sub: int = 1,
             t0: float = 0.0, stop: Callable | None = None):
    """Simulate from x0 with RK4 at communication step h (inputs may be a tuple or u(t, x)).

    Returns (t, X), numpy arrays, X of shape (n+1, 18). `stop(t, x)` ends the run early when true.
    """
    import numpy as np
    x = check_state(x0, "initial state")
    n = int(round((t_end - t0) / h))
    if n < 1 or not math.isfinite(h) or h <= 0:
        raise ModelInputError(f"h = {h} s and t_end = {t_end} s give no step; expected 0 < h <= t_end - t0")
    constant_u = not callable(inputs)
    u = check_inputs(inputs, "inputs") if constant_u else None
    times = [t0]
    rows = [x]
    for k in range(n):
        t = t0 + k * h
        if not constant_u:
            u = check_inputs(inputs(t, x), f"inputs at t = {t:.6g} s")
        x = integrate_step(x, u, params, t, h, n_sub)
        times.append(t0 + (k + 1) * h)
        rows.append(x)
        if stop is not None and stop(times[-1], x):
            break
    return np.array(times), np.array(rows)
