"""Trim (steady glides and steady turns) and local stability of the 9-DOF model.

A steady glide or turn is an equilibrium of the dynamics reduced by their symmetries:
the position of C and the common heading do not enter the right-hand side in still
air, so the 14 reduced states are

    phi_p, theta_p, phi_b, theta_b, dpsi = psi_b - psi_p,
    p_p, q_p, r_p, p_b, q_b, r_b, and V_c in the heading frame (rotated by psi_p),

whose rates vanish in a steady turn (the heading then grows at the turn rate
psi_p_dot; a straight glide is the turn with zero rate). Trim solves g(z) = 0 by
Levenberg-Marquardt with the exact (complex-step) Jacobian; stability comes from
the eigenvalues of dg/dz. Eigenvalues that vanish to machine precision are the
structurally neutral modes (the payload's free spin about its link when the joint
has no yaw stiffness) and are reported apart, not counted for the verdict.

The plant and controller FMUs trim at initialization, so this module runs on the
standard library alone: the solver (MINPACK's Levenberg-Marquardt algorithm, the one
scipy's ``least_squares(method="lm")`` runs) and the eigenvalues come from `numerics`.
Only the helpers that return numpy arrays for the analyses (`reduced_rhs`,
`reduced_jacobian`, `reduced_state`, and `TrimResult`'s array properties) import numpy,
when called.
"""

from __future__ import annotations

import bisect
import copy
import functools
import math
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from .dynamics import (G0, IDX, ModelParams, _rhs_complex, _rhs_real, check_inputs,
                       model_params, solve_system_tuple, table_splines)
from .errors import ModelInputError
from .numerics import eigvals, least_squares_lm
from .vehicle import Vehicle

if TYPE_CHECKING:
    import numpy as np

REDUCED_NAMES = ("phi_p", "theta_p", "phi_b", "theta_b", "dpsi", "p_p", "q_p", "r_p",
                 "p_b", "q_b", "r_b", "u_h", "v_h", "w_h")
NEUTRAL_TOL = 1e-7   # |lambda| [1/s] below which a mode is structurally neutral
_FREE = tuple(i for i in range(14) if i != 4)   # every reduced state but dpsi
_LM_OPTIONS = dict(ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=400)


def full_state(z, x_n=0.0, y_e=0.0, h=1000.0, psi_p=0.0):
    """The 18-state vector of reduced state z placed at a position and heading."""
    z = list(z)
    c, s = math.cos(psi_p), math.sin(psi_p)
    uh, vh, wh = z[11], z[12], z[13]
    return [x_n, y_e, h, z[0], z[1], psi_p, z[2], z[3], psi_p + z[4],
            z[5], z[6], z[7], z[8], z[9], z[10], c * uh - s * vh, s * uh + c * vh, wh]


def reduced_state(x) -> "np.ndarray":
    """The reduced state of an 18-state vector (inverse of `full_state`), a numpy array."""
    x = list(x)
    psi = x[IDX["psi_p"]]
    c, s = math.cos(psi), math.sin(psi)
    un, ve = x[15], x[16]
    dpsi = x[8] - psi
    dpsi = dpsi - 2 * math.pi * round(dpsi / (2 * math.pi))
    import numpy as np
    return np.array([x[3], x[4], x[6], x[7], dpsi, x[9], x[10], x[11], x[12], x[13], x[14],
                     c * un + s * ve, -s * un + c * ve, x[17]])


def _reduced_rhs(z, u, params, f):
    # heading 0 without loss of generality: the heading frame is then NED
    uh, vh, wh = z[11], z[12], z[13]
    x = [0.0, 0.0, 1000.0, z[0], z[1], 0.0 * z[0], z[2], z[3], z[4],
         z[5], z[6], z[7], z[8], z[9], z[10], uh, vh, wh]
    d = f(0.0, x, u, params)
    psi_dot = d[5]
    return [d[3], d[4], d[6], d[7], d[8] - d[5], d[9], d[10], d[11], d[12], d[13], d[14],
            d[15] + psi_dot * vh, d[16] - psi_dot * uh, d[17]]


def reduced_rhs(z, u, params: ModelParams) -> "np.ndarray":
    """g(z, u): rates of the 14 reduced states (zero at a trim), a numpy array."""
    import numpy as np
    return np.array(_reduced_rhs(list(map(float, z)), list(u), params, _rhs_real))


def _jacobian_columns(z, u, params: ModelParams, columns=range(14), h: float = 1e-30) -> list:
    """The columns dg/dz_j, j in `columns`, exact by complex step (lists of 14 floats)."""
    uc = [complex(v) for v in u]
    out = []
    for j in columns:
        zc = [complex(v) for v in z]
        zc[j] += 1j * h
        out.append([v.imag / h for v in _reduced_rhs(zc, uc, params, _rhs_complex)])
    return out


def reduced_jacobian(z, u, params: ModelParams, h: float = 1e-30) -> "np.ndarray":
    """Exact dg/dz (14x14) by complex step, a numpy array."""
    import numpy as np
    return np.array(_jacobian_columns([float(v) for v in z], u, params, h=h)).T


@dataclass
class TrimResult:
    """A steady glide or turn and its stability.

    The vectors are kept as tuples of floats (``z_tuple``, ``joint_force_tuple``) and of
    complex numbers (``eigenvalues_tuple``, ``neutral_eigenvalues_tuple``); the properties
    ``z``, ``joint_force``, ``eigenvalues``, ``neutral_eigenvalues`` and `state` give them as
    numpy arrays for the analyses (importing numpy), `state_list` the 18 states as floats.
    """

    delta_a: float
    delta_s: float
    mu: float
    rho: float
    z_tuple: tuple                # reduced state (REDUCED_NAMES)
    alpha_p: float                # [rad]
    beta_p: float                 # [rad]
    airspeed: float               # canopy airspeed [m/s]
    gamma: float                  # glide angle, positive descending [rad]
    turn_rate: float              # psi_p_dot [rad/s]
    r_p: float                    # canopy body yaw rate [rad/s] (the NDI's controlled variable)
    phi_p: float                  # canopy bank [rad]
    phi_b: float                  # payload bank [rad]
    theta_p: float
    theta_b: float
    descent_rate: float           # [m/s]
    ground_speed: float           # [m/s] (still air)
    joint_force_tuple: tuple      # F_c, NED [N]
    eigenvalues_tuple: tuple      # non-neutral eigenvalues of dg/dz, sorted (real, then imaginary part)
    neutral_eigenvalues_tuple: tuple
    residual: float
    stable: bool = field(init=False)

    def __post_init__(self):
        self.stable = all(e.real < 0.0 for e in self.eigenvalues_tuple)

    @property
    def z(self) -> "np.ndarray":
        """The reduced state, a numpy array."""
        import numpy as np
        return np.array(self.z_tuple, dtype=float)

    @property
    def joint_force(self) -> "np.ndarray":
        """F_c, NED [N], a numpy array."""
        import numpy as np
        return np.array(self.joint_force_tuple, dtype=float)

    @property
    def eigenvalues(self) -> "np.ndarray":
        """The non-neutral eigenvalues of dg/dz, a complex numpy array."""
        import numpy as np
        return np.array(self.eigenvalues_tuple, dtype=complex)

    @property
    def neutral_eigenvalues(self) -> "np.ndarray":
        import numpy as np
        return np.array(self.neutral_eigenvalues_tuple, dtype=complex)

    @property
    def post_stall(self) -> bool:
        """True above the zero-brake stall angle (the lift curve's break, `stall_angle`)."""
        return self._post_stall

    def state_list(self, x_n=0.0, y_e=0.0, h=1000.0, psi_p=0.0) -> list:
        """The 18 states of this trim at a position and heading, as a list of floats."""
        return full_state(self.z_tuple, x_n, y_e, h, psi_p)

    def state(self, x_n=0.0, y_e=0.0, h=1000.0, psi_p=0.0) -> "np.ndarray":
        """`state_list` as a numpy array."""
        import numpy as np
        return np.array(self.state_list(x_n, y_e, h, psi_p))

    def as_dict(self) -> dict:
        return {
            "delta_a": self.delta_a, "delta_s": self.delta_s, "mu_deg": math.degrees(self.mu),
            "rho": self.rho,
            "alpha_p_deg": math.degrees(self.alpha_p), "beta_p_deg": math.degrees(self.beta_p),
            "airspeed": self.airspeed, "gamma_deg": math.degrees(self.gamma),
            "turn_rate_deg_s": math.degrees(self.turn_rate),
            "r_p_deg_s": math.degrees(self.r_p),
            "phi_p_deg": math.degrees(self.phi_p), "phi_b_deg": math.degrees(self.phi_b),
            "theta_p_deg": math.degrees(self.theta_p), "theta_b_deg": math.degrees(self.theta_b),
            "descent_rate": self.descent_rate, "ground_speed": self.ground_speed,
            "turn_radius": (self.ground_speed / abs(self.turn_rate)
                            if abs(self.turn_rate) > 1e-9 else None),
            "joint_force_N": [float(f) for f in self.joint_force_tuple],
            "stable": self.stable,
            "eigenvalues": [[float(e.real), float(e.imag)] for e in self.eigenvalues_tuple],
            "neutral_eigenvalues": [[float(e.real), float(e.imag)] for e in self.neutral_eigenvalues_tuple],
            "residual": self.residual,
        }


def initial_guess(alpha: float, gamma: float, V: float, mu: float, turn_rate: float = 0.0) -> list:
    """A rough reduced state (a list) for a glide at (alpha, gamma, V), canopy hanging at -mu."""
    theta_p = alpha - gamma
    phi = math.atan2(V * turn_rate, G0)
    ct, st = math.cos(theta_p), math.sin(theta_p)
    p = -st * turn_rate
    q = math.sin(phi) * ct * turn_rate
    r = math.cos(phi) * ct * turn_rate
    return [phi, theta_p, phi, 0.0, 0.0, p, q, r, 0.0, q, r,
            V * math.cos(gamma), 0.0, V * math.sin(gamma)]


def _analyse(z, u, params: ModelParams, residual: float) -> TrimResult:
    z = [float(v) for v in z]
    x = full_state(z)
    sol = solve_system_tuple(x, u, params)
    d = _rhs_real(0.0, x, list(u), params)
    lam = eigvals([list(row) for row in zip(*_jacobian_columns(z, u, params))])
    neutral = [e for e in lam if abs(e) < NEUTRAL_TOL]
    modes = sorted((e for e in lam if not abs(e) < NEUTRAL_TOL), key=lambda e: (e.real, e.imag))
    un, ve, wd = x[15], x[16], x[17]
    vh = math.hypot(un, ve)
    res = TrimResult(
        delta_a=u[0], delta_s=u[1], mu=params.vehicle.mu, rho=u[5], z_tuple=tuple(z),
        alpha_p=sol.alpha_p, beta_p=sol.beta_p, airspeed=sol.V_a,
        gamma=math.atan2(wd, vh), turn_rate=d[5], r_p=x[11], phi_p=x[3], phi_b=x[6], theta_p=x[4],
        theta_b=x[7], descent_rate=wd, ground_speed=vh, joint_force_tuple=tuple(sol.F_c),
        eigenvalues_tuple=tuple(modes), neutral_eigenvalues_tuple=tuple(neutral),
        residual=residual)
    a_stall = _stall_angle(params)
    res._post_stall = sol.alpha_p > a_stall
    return res


def _stall_angle(params: ModelParams) -> float:
    """Angle of attack of the zero-brake stall [rad] (see `stall_angle`)."""
    return stall_angle(params.vehicle)


def stall_angle(vehicle: Vehicle) -> float:
    """The zero-brake stall angle of a vehicle [rad]: where the lift curve breaks, i.e. the
    first angle above the steepest point of the attached-flow lift curve (searched from 0 to
    30 deg) at which the slope dCL/dalpha has fallen to half its steepest value. On a lift
    curve that falls past its maximum this lies a little before the CL maximum; on the soft
    stall of a low-aspect-ratio canopy, whose lift keeps rising slowly once the flow has
    separated, it is where the separation takes the lift off its attached-flow line. Read
    on the spline the model flies, every 0.01 deg."""
    return _stall_angle_of(vehicle.tables)


@functools.lru_cache(maxsize=32)
def _stall_angle_of(t) -> float:
    """`stall_angle` of a table set (it depends on nothing else: cached across rigging angles)."""
    coef = table_splines(t)[0][0]
    n = len(t.alpha)

    def slope(a):
        i = min(max(bisect.bisect_right(t.alpha, a) - 1, 0), n - 2)
        x = a - t.alpha[i]
        return coef[4 * i + 1] + 2.0 * coef[4 * i + 2] * x + 3.0 * coef[4 * i + 3] * x * x

    step = math.radians(0.01)
    grid = [k * step for k in range(int(math.radians(30.0) / step) + 1)]
    slopes = [slope(a) for a in grid]
    k_max = max(range(len(grid)), key=slopes.__getitem__)
    for k in range(k_max, len(grid)):
        if slopes[k] <= 0.5 * slopes[k_max]:
            return grid[k]
    return t.alpha[-1]


def solve_trim(delta_a: float, delta_s: float, params: ModelParams, rho: float = 1.225,
               guess=None, tol: float = 1e-10) -> TrimResult:
    """Steady glide/turn reached from `guess` (a reduced state); raises if none is found."""
    u = check_inputs((delta_a, delta_s, 0.0, 0.0, 0.0, rho), "trim")
    z, r = _solve(u, params, guess, tol)
    return _analyse(z, u, params, r)


def _max_abs(v) -> float:
    """max |v_i|; inf if any is not finite."""
    m = 0.0
    for a in v:
        a = abs(a)
        if not a <= 1e308:
            return math.inf
        if a > m:
            m = a
    return m


def _solve(u: tuple, params: ModelParams, guess, tol: float = 1e-10) -> tuple[list, float]:
    """(z, residual) of the trim at checked inputs u reached from `guess` (see `solve_trim`)."""
    z0 = [float(v) for v in (guess if guess is not None else
                             initial_guess(0.15, 0.35, 12.0, params.vehicle.mu))]
    if len(z0) != 14:
        raise ModelInputError(f"trim: the guess has {len(z0)} values; expected the 14 reduced states "
                              f"{REDUCED_NAMES}")

    def place(zf):
        z = z0[:]
        for i, v in zip(_FREE, zf):
            z[i] = v
        return z

    def g(z):
        return _reduced_rhs(z, u, params, _rhs_real)

    # The relative payload yaw dpsi is a neutral direction when nothing resists the payload's
    # spin about its link (no joint yaw stiffness): first solve with dpsi held at its guess,
    # which keeps a symmetric glide symmetric; solve for all 14 only if that leaves a residual.
    try:
        sol = least_squares_lm(lambda zf: g(place(zf)),
                               lambda zf: _jacobian_columns(place(zf), u, params, _FREE),
                               [z0[i] for i in _FREE], **_LM_OPTIONS)
        z, f = place(sol.x), sol.fun
        if _max_abs(f) > 1e-9:
            sol = least_squares_lm(g, lambda zz: _jacobian_columns(zz, u, params), z, **_LM_OPTIONS)
            z, f = sol.x, sol.fun
    except (ValueError, ArithmeticError) as exc:     # residuals not finite at the guess, ...
        if isinstance(exc, ModelInputError):
            raise
        z, f = z0, [math.inf]
    r = _max_abs(f)
    if not all(math.isfinite(v) for v in z) or r > tol * max(1.0, _max_abs(z)) * 1e3:
        raise ModelInputError(f"no trim found from this guess for delta_a = {u[0]}, delta_s = {u[1]}, "
                              f"mu = {math.degrees(params.vehicle.mu):.3f} deg (residual {r:.3g})")
    if abs(z[1]) > 1.5 or abs(z[3]) > 1.5:
        raise ModelInputError("trim search ended at a pitch angle beyond 86 deg: not a glide")
    return z, r


def find_trims(delta_a: float, delta_s: float, params: ModelParams, rho: float = 1.225,
               alphas_deg=(4.0, 8.0, 12.0, 16.0, 22.0, 30.0, 40.0, 50.0, 60.0, 70.0)) -> list[TrimResult]:
    """All distinct trims found from guesses spread over the angle-of-attack range."""
    mu = params.vehicle.mu
    found: list[TrimResult] = []
    try:
        u = check_inputs((delta_a, delta_s, 0.0, 0.0, 0.0, rho), "trim")
    except ModelInputError:
        return found                # controls outside the model's ranges: no trim
    for a_deg in alphas_deg:
        a = math.radians(a_deg)
        gamma = a + mu
        V = 12.0 / max(0.4, math.sqrt(max(math.cos(a), 0.2)))
        rate = 0.25 * delta_a / 0.24 * math.copysign(1.0, delta_a) if delta_a else 0.0
        try:
            z, r = _solve(u, params, initial_guess(a, gamma, V, mu, rate))
        except ModelInputError:
            continue
        x = full_state(z)
        alpha, turn_rate = solve_system_tuple(x, u, params).alpha_p, _rhs_real(0.0, x, list(u), params)[5]
        if all(abs(alpha - o.alpha_p) > 1e-5 or abs(turn_rate - o.turn_rate) > 1e-6 for o in found):
            found.append(_analyse(z, u, params, r))     # the eigenvalues only of a new trim
    found.sort(key=lambda t: t.alpha_p)
    return found


def continue_in_delta_a(delta_a: float, delta_s: float, params: ModelParams, start: TrimResult,
                        rho: float = 1.225, step: float = 0.01) -> TrimResult:
    """Follow the trim branch through `start` in delta_a up to `delta_a` (quasi-static
    application of the asymmetric brake); raises ModelInputError where the branch ends."""
    n = max(1, int(math.ceil(abs(delta_a - start.delta_a) / step)))
    z = list(start.z_tuple)
    prev = None
    for k in range(1, n + 1):
        da = delta_a if k == n else start.delta_a + (delta_a - start.delta_a) * k / n   # lands on it
        u = check_inputs((da, delta_s, 0.0, 0.0, 0.0, rho), "trim")
        guess = z if prev is None else [2 * a - b for a, b in zip(z, prev)]   # secant predictor
        z_new, r = _solve(u, params, guess)
        if prev is not None and abs(solve_system_tuple(full_state(z_new), u, params).alpha_p
                                    - _alpha_of(z, params, da, delta_s, rho)) > 0.1:
            raise ModelInputError(f"the trim branch jumps at delta_a = {da:.3f} (a fold)")
        prev, z = z, z_new
    return _analyse(z, u, params, r)       # the eigenvalues only at the end of the path


def _alpha_of(z, params, da, ds, rho):
    return solve_system_tuple(full_state(z), (da, ds, 0.0, 0.0, 0.0, rho), params).alpha_p


def trim(delta_a: float = 0.0, delta_s: float = 0.0, mu: float | None = None,
         vehicle: Vehicle | None = None, rho: float = 1.225) -> TrimResult:
    """The trim the vehicle settles in at these controls (see `_trim`).

    Trims are memoised per (vehicle, controls, density): a campaign's runs and every FMU
    instance start from the same few trims. Each call returns its own copy.

    A straight glide (delta_a = 0) is memoised for the vehicle with its delta_a derivatives
    taken as their signs (`_zero_command_twin`): the equations use each of them only
    multiplied by delta_a or |delta_a|, exact zeros here, so that a derivative decides no more
    than the sign of a zero. Vehicles that differ only in those derivatives (a controller's
    onboard model with a mismatch in them, as a campaign draws it run by run) thus share one
    glide: the very numbers each would give on its own.
    """
    from .vehicle import default_vehicle
    v = vehicle if vehicle is not None else default_vehicle()
    if mu is not None:
        v = v.with_rigging(mu)
    check_inputs((delta_a, delta_s, 0.0, 0.0, 0.0, rho), "trim")
    key = _zero_command_twin(v) if delta_a == 0.0 else v
    return copy.deepcopy(_trim_cached(key, float(delta_a), float(delta_s), float(rho)))


# the vehicle's parameters that multiply delta_a (or |delta_a|) in the equations (models/eq4.py)
DELTA_A_DERIVATIVES = ("CL_da", "CD_da", "Cm_da", "CY_da", "Cl_da", "Cn_da")


def _zero_command_twin(vehicle: Vehicle) -> Vehicle:
    """The vehicle with each delta_a derivative replaced by +-1.0 of its sign (-0.0 -> -1.0):
    at delta_a = 0 its products are the vehicle's own signed zeros (`trim`)."""
    return replace(vehicle, **{name: math.copysign(1.0, getattr(vehicle, name))
                               for name in DELTA_A_DERIVATIVES})


@functools.lru_cache(maxsize=256)
def _trim_cached(vehicle: Vehicle, delta_a: float, delta_s: float, rho: float) -> TrimResult:
    return _trim(delta_a, delta_s, None, vehicle, rho)


# the density at which the straight glides are searched (`_glides`): ISA sea level
RHO_REFERENCE = 1.225
_SIMILARITY_TOL = 1e-9     # [rad], [-]: how closely a mapped glide keeps its angles and scaled velocity


@functools.lru_cache(maxsize=64)
def _reference_glides(vehicle: Vehicle, delta_s: float) -> tuple:
    """`find_trims`' straight glides of the vehicle at RHO_REFERENCE (a tuple: shared, not to
    be changed)."""
    return tuple(find_trims(0.0, delta_s, model_params(vehicle), RHO_REFERENCE))


def _glides(vehicle: Vehicle, params: ModelParams, delta_s: float, rho: float) -> list[TrimResult]:
    """The straight glides at density rho, from those at RHO_REFERENCE by similarity.

    In a straight steady glide in still air every rate is zero, so the apparent-mass and
    inertia terms drop out: what is left balances the weight against forces and moments that
    are all 0.5 rho V^2 times a function of the angles (the canopy's and the payload's
    aerodynamics; the enclosed air's weight is carried by its buoyancy). A glide at rho is
    therefore the glide at rho_0 with the same angles and every speed (and rate) scaled by
    sqrt(rho_0 / rho). Each mapped glide is solved again at rho from its scaled state and
    must keep its angles and its scaled velocity within _SIMILARITY_TOL, and its stability
    is analysed at rho (the apparent masses make the eigenvalues depend on the density);
    where a glide does not map so, the search runs at rho itself (`find_trims`).
    """
    if rho == RHO_REFERENCE:
        return [copy.copy(g) for g in _reference_glides(vehicle, delta_s)]    # the cached ones stay as they are
    reference = _reference_glides(vehicle, delta_s)
    if not reference:
        return find_trims(0.0, delta_s, params, rho)
    u = check_inputs((0.0, delta_s, 0.0, 0.0, 0.0, rho), "trim")
    scale = math.sqrt(RHO_REFERENCE / rho)
    out = []
    for g in reference:
        z0 = g.z_tuple
        guess = list(z0[:5]) + [scale * v for v in z0[5:]]      # the rates and the velocities
        try:
            z, r = _solve(u, params, guess)
        except ModelInputError:
            return find_trims(0.0, delta_s, params, rho)
        speed = scale * math.hypot(z0[11], z0[12], z0[13])
        if (any(abs(a - b) > _SIMILARITY_TOL for a, b in zip(z[:5], z0[:5]))
                or any(abs(a - scale * b) > _SIMILARITY_TOL * speed for a, b in zip(z[11:], z0[11:]))):
            return find_trims(0.0, delta_s, params, rho)
        out.append(_analyse(z, u, params, r))
    out.sort(key=lambda t: t.alpha_p)
    return out


def _trim(delta_a: float = 0.0, delta_s: float = 0.0, mu: float | None = None,
          vehicle: Vehicle | None = None, rho: float = 1.225, step: float = 0.01) -> TrimResult:
    """The trim the vehicle settles in at these controls.

    The straight glide is the stable trim of lowest angle of attack found at delta_s
    (or the lowest-alpha one if none is stable); a turn follows that glide's branch in
    delta_a, as a slowly applied asymmetric brake does (in steps of `step`). Where the branch
    folds before delta_a is reached, the stable trim found at delta_a (lowest alpha) is returned.
    """
    from .vehicle import default_vehicle
    v = vehicle if vehicle is not None else default_vehicle()
    if mu is not None:
        v = v.with_rigging(mu)
    params = model_params(v)
    check_inputs((delta_a, delta_s, 0.0, 0.0, 0.0, rho), "trim")
    glides = _glides(v, params, delta_s, rho)
    if not glides:
        raise ModelInputError(f"no straight glide found for delta_s = {delta_s}, "
                              f"mu = {math.degrees(v.mu):.3f} deg")
    glide = ([g for g in glides if g.stable] or glides)[0]
    if delta_a == 0.0:
        return glide
    try:
        return continue_in_delta_a(delta_a, delta_s, params, glide, rho, step=step)
    except ModelInputError:
        trims = find_trims(delta_a, delta_s, params, rho)
        if not trims:
            raise ModelInputError(f"no trim found for delta_a = {delta_a}, delta_s = {delta_s}, "
                                  f"mu = {math.degrees(v.mu):.3f} deg") from None
        return ([t for t in trims if t.stable] or trims)[0]
