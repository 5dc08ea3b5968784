"""Fixed-step integration of the 9-DOF model.

Classic 4th-order Runge-Kutta with the inputs held constant over a step (zero-order
hold, as a co-simulation slave sees them). `integrate_step` advances one communication
step of size h with n_sub RK4 sub-steps. The state is carried as a list of floats: on
an 18-vector, list arithmetic is cheaper than numpy's per-call overhead, and the FMUs need
no numpy (only `simulate`, which returns arrays for the analyses, imports it).

Stability. RK4 applied to x' = lambda x multiplies x by the stability polynomial
R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 per step, z = lambda dt; it is stable where
|R(z)| <= 1. On the negative real axis R(z) = 1 again (z != 0) where
z^3 + 4 z^2 + 12 z + 24 = 0, at z = -2.7853 (`RK4_REAL_AXIS_LIMIT`; R stays positive on
the negative axis, so -1 is never reached); on the imaginary axis |R(iy)|^2 =
1 - y^6/72 + y^8/576, stable up to |y| = 2 sqrt(2). Along any ray from 0 into the left
half-plane the region ends once, between |z| = 2.5 and 3 (`rk4_stability_radius`). A
sub-step dt is stable for the linearised plant when every eigenvalue lambda of its
Jacobian has |lambda dt| within the region along lambda's direction (`rk4_step_limit`,
`plant_step_limit`); `SubstepGuard` turns that into the number of sub-steps a
communication step takes.
"""

from __future__ import annotations

import math
from typing import Callable, Sequence

from .dynamics import ModelParams, _rhs_real, _rk4_staged, check_inputs, check_state, jacobian_columns
from .errors import ModelInputError
from .input_ranges import finite
from .numerics import LinAlgError, eigvals


def rk4_step(x: list, u: Sequence[float], params: ModelParams, t: float, dt: float,
             f: Callable = _rhs_real) -> list:
    """One RK4 step of size dt from state x (list of floats) with inputs u held."""
    return rk4_step_staged(x, u, u, u, params, t, dt, f)


def rk4_step_staged(x: list, u0: Sequence[float], um: Sequence[float], u1: Sequence[float],
                    params: ModelParams, t: float, dt: float, f: Callable = _rhs_real) -> list:
    """One RK4 step of size dt from the real state x with inputs known as a function of time:
    u0 at t, um at t + dt/2 (the second and third stages), u1 at t + dt (`rk4_step` holds one
    u). The arithmetic is `eq4.rk4_staged`, compiled with the model core when it is."""
    return _rk4_staged(f, t, x, u0, um, u1, params, dt)


def integrate_step(x, u, params: ModelParams, t: float, h: float, n_sub: int = 1) -> list:
    """Advance the state over one communication step h with n_sub RK4 sub-steps.

    Raises ModelInputError if the state stops being finite (the caller keeps what it had).
    """
    xs = x if type(x) is list else list(map(float, x))
    dt = h / n_sub
    for k in range(n_sub):
        xs = _rk4_staged(_rhs_real, t + k * dt, xs, u, u, u, params, dt)      # `rk4_step`
    if not finite(xs):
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


# ----- stability of RK4 ------------------------------------------------------------------------

def rk4_amplification(z: complex) -> complex:
    """R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24: what one RK4 step of x' = lambda x, z = lambda dt,
    multiplies x by."""
    return 1.0 + z * (1.0 + z / 2.0 * (1.0 + z / 3.0 * (1.0 + z / 4.0)))


def _real_axis_limit() -> float:
    """The real root of z^3 + 4 z^2 + 12 z + 24 (R(z) = 1 with z != 0), by bisection."""
    lo, hi = -3.0, -2.5          # p(-3) = -3 < 0 < p(-2.5) = 2.375; p' > 0 everywhere
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if mid in (lo, hi):
            break
        if ((mid + 4.0) * mid + 12.0) * mid + 24.0 < 0.0:
            lo = mid
        else:
            hi = mid
    return -0.5 * (lo + hi)


RK4_REAL_AXIS_LIMIT = _real_axis_limit()          # 2.78529356...
_RADIUS_BRACKET = (2.5, 3.0)   # where every ray into the left half-plane leaves the region
NEUTRAL_RATE = 1e-9            # |lambda| [1/s] below which a mode sets no limit


def rk4_stability_radius(lam: complex) -> float:
    """How far (|z|) RK4's stability region reaches from 0 in the direction of `lam`.

    A direction in the right half-plane (a growing mode, which RK4 cannot damp and should
    not) is judged by its mirror image -conj(lam): the same angle to the imaginary axis.
    """
    m = abs(lam)
    if m == 0.0:
        return math.inf
    d = complex(-abs(lam.real), lam.imag) / m
    lo, hi = _RADIUS_BRACKET
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if abs(rk4_amplification(mid * d)) <= 1.0:
            lo = mid
        else:
            hi = mid
    return lo


def rk4_step_limit(eigenvalues) -> tuple[float, complex]:
    """(dt_max, lambda): the largest RK4 step for which every eigenvalue lambda dt lies in the
    stability region, and the eigenvalue that sets it (inf, 0 when every mode is neutral)."""
    modes = [complex(e) for e in eigenvalues if abs(e) >= NEUTRAL_RATE]
    if not modes:
        return math.inf, 0j
    fastest = max(abs(e) for e in modes)
    # a mode slower than this cannot bind: the radius varies within the bracket
    floor = fastest * _RADIUS_BRACKET[0] / _RADIUS_BRACKET[1]
    return min(((rk4_stability_radius(e) / abs(e), e) for e in modes if abs(e) >= floor),
               key=lambda pair: pair[0])


def plant_step_limit(x, u, params: ModelParams) -> tuple[float, complex]:
    """`rk4_step_limit` of the plant linearised at state x with inputs u held.

    The right-hand side does not depend on the position of C (x_n, y_e, h: the wind and the
    density are inputs), so the Jacobian is block triangular: its eigenvalues are three
    zeros and those of the block of the other 15 states, which is all that is computed
    (complex-step columns, `numerics.eigvals`; no numpy).
    """
    cols = jacobian_columns(0.0, x, u, params, "x", range(3, 18))
    block = [[col[i] for col in cols] for i in range(3, 18)]
    try:
        lam = eigvals(block)
    except (LinAlgError, ValueError) as exc:
        raise ModelInputError(f"the plant's step-size limit cannot be computed at this state: {exc}") from None
    return rk4_step_limit(lam)


class SubstepGuard:
    """How many RK4 sub-steps a communication step h needs to stay stable.

    The sub-step is dt = min(h / n_substeps, safe step): `n_substeps` (the plant's parameter)
    is a minimum count for accuracy, and more sub-steps are taken when h / n_substeps would
    exceed the safe step, ``MARGIN`` times the RK4 stability limit of the linearised plant
    (`plant_step_limit`). A step that would need more than ``MAX_SUBSTEPS`` sub-steps is
    refused, naming the limit and the largest step accepted.

    The limit costs a Jacobian and its eigenvalues, so it is estimated at the start and
    kept. The fastest modes are mostly aerodynamic damping, whose rates grow with
    rho |V_air|, so between estimates the limit is taken as the estimate times
    min(1, (rho V)_estimate / (rho V)_now). While the sub-step is more than a factor
    ``RECHECK`` below that, the estimate is not refreshed; closer, it is refreshed when rho
    or |V_air| moved by more than ``MOVED`` (relative) or after ``REFRESH_SUBSTEPS``
    sub-steps, so refreshing costs a few per cent of the integration at most. What the
    scaling does not follow (brakes, attitude, the pendulum modes of the two bodies) moves
    the limit by less than these factors leave room for, across trims and releases of the
    declared ranges (tests/test_rk4_stability.py holds the margins to that envelope).
    """

    MARGIN = 0.5
    RECHECK = 4.0
    MOVED = 0.2
    REFRESH_SUBSTEPS = 2000
    MAX_SUBSTEPS = 1000
    SCHEMA = "rk4_substeps/1"

    __slots__ = ("limit", "mode", "rho", "speed", "count")

    def __init__(self):
        self.limit = None     # RK4 stability limit [s] at the last estimate
        self.mode = 0j        # the eigenvalue that set it [1/s]
        self.rho = 0.0        # the density there [kg/m3]
        self.speed = 0.0      # |V_air| of C there [m/s]
        self.count = 0        # sub-steps taken near the limit since

    @staticmethod
    def _speed(x, u) -> float:
        return math.sqrt((x[15] - u[2]) ** 2 + (x[16] - u[3]) ** 2 + (x[17] - u[4]) ** 2)

    def estimate(self, x, u, params: ModelParams) -> None:
        """Estimate the limit at state x with inputs u."""
        self.limit, self.mode = plant_step_limit(x, u, params)
        self.rho, self.speed = u[5], self._speed(x, u)
        self.count = 0

    def substeps(self, x, u, params: ModelParams, h: float, n_min: int) -> int:
        """The number of RK4 sub-steps for the step h from state x (at least n_min)."""
        dt = h / n_min
        rho, speed = u[5], self._speed(x, u)
        limit = self.limit
        if limit is None:
            self.estimate(x, u, params)
            limit = self.limit
        elif rho * speed > self.rho * self.speed:
            limit *= self.rho * self.speed / (rho * speed)
        if dt * self.RECHECK <= limit:
            return n_min
        if (abs(rho - self.rho) > self.MOVED * self.rho or abs(speed - self.speed) > self.MOVED * self.speed
                or self.count >= self.REFRESH_SUBSTEPS):
            self.estimate(x, u, params)
            limit = self.limit
        safe = self.MARGIN * limit
        n = n_min if dt <= safe else math.ceil(h / safe)
        if n > self.MAX_SUBSTEPS:
            raise ModelInputError(
                f"step h = {h:.6g} s needs {n} RK4 sub-steps of at most {safe:.4g} s: the fastest mode "
                f"here, lambda = {self.mode.real:.4g}{self.mode.imag:+.4g}i 1/s, keeps RK4 stable only "
                f"for steps up to {limit:.4g} s (|lambda dt| within its stability region, "
                f"{RK4_REAL_AXIS_LIMIT:.4f} on the real axis), taken with the margin {self.MARGIN}; at most "
                f"{self.MAX_SUBSTEPS} sub-steps are taken, so the largest step accepted here is "
                f"{self.MAX_SUBSTEPS * safe:.4g} s")
        self.count += n
        return n

    def get_state(self):
        if self.limit is None:
            return None
        return [self.SCHEMA, self.limit, self.mode.real, self.mode.imag, self.rho, self.speed, self.count]

    def set_state(self, state) -> None:
        """Restore `get_state()` (checked first; raises ModelInputError, changing nothing)."""
        if state is None:
            self.limit = None
            return
        number = (lambda v: isinstance(v, (int, float)) and not isinstance(v, bool))
        ok = (isinstance(state, list) and len(state) == 7 and state[0] == self.SCHEMA
              and all(number(v) for v in state[1:6]) and all(math.isfinite(v) for v in state[2:6])
              and state[1] > 0.0 and state[4] >= 0.0 and state[5] >= 0.0
              and isinstance(state[6], int) and not isinstance(state[6], bool) and state[6] >= 0)
        if not ok:
            raise ModelInputError(f"the sub-step state {state!r} is not [{self.SCHEMA!r}, limit > 0, "
                                  f"lambda re, lambda im, rho >= 0, |V_air| >= 0, count >= 0]")
        self.limit, self.mode = float(state[1]), complex(state[2], state[3])
        self.rho, self.speed, self.count = float(state[4]), float(state[5]), state[6]
