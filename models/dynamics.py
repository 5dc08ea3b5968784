"""9-DOF parafoil-payload dynamics (seed: Prakash & Ananthkrishnan, section II, eq. 1-20).

Two rigid bodies, the canopy (with its enclosed air) and the payload, joined at the
confluence point C by massless rigid links; both rotate freely about C. The 18 states
are the position of C, both bodies' Euler angles and body rates and the inertial
velocity of C (``STATE_NAMES``). Each evaluation assembles the coupled 12x12 linear
system of eq. 4,

    A(x, rho) [omega_b_dot, omega_p_dot, V_c_dot, F_c] = B(x, u),

and solves it for both angular accelerations, C's acceleration and the joint force
F_c (the force the payload exerts on the canopy through the links, NED axes).

Rows of eq. 4 as derived here (payload axes for rows 0-2 and 6-8, canopy axes for
rows 3-5 and 9-11; S(r) is the cross-product matrix, Tb/Tp the NED->body DCMs):

    -m_b S(r_cb) w_b' + m_b Tb V_c' + Tb F_c = F_b^A + m_b g Tb e3 - m_b w_b x (w_b x r_cb)
    -M' S(r_cp) w_p' + M' Tp V_c' - Tp F_c  = F_p^A + m_s g Tp e3 - M' w_p x (w_p x r_cp)
                                              + M_F (w_p x v_rel) - w_p x (M_F v_rel)
     I_b w_b' - S(r_cb) Tb F_c             = M_b^A - w_b x I_b w_b + M_j,b
     I' w_p' + S(r_cp) Tp F_c              = M_p^A + r_pa x F_p^A - w_p x I' w_p + M_j,p

with M' = (m_s + m_air) 1 + M_F and I' = I_s + I_air + I_F (Lissaman-Brown apparent
mass M_F, apparent inertia I_F, both in canopy axes, acting with the air-relative
velocity v_rel of the canopy CG; the Munk moment v_rel x M_F v_rel is left out because
static aerodynamic data already contain that steady potential-flow moment). The
enclosed air adds inertia but no weight (it is buoyant); the wind is taken as uniform
and steady over one evaluation, so its acceleration does not enter the apparent-mass
force. The optional joint yaw spring/damper (Slegers & Costello 2003) acts about the
vertical through C: M_j = tau Tb e3 on the payload and -tau Tp e3 on the canopy, with
tau = -K (psi_b - psi_p) - C (psi_b_dot - psi_p_dot).

Aerodynamics per eq. 17 at the canopy aerodynamic centre, with the longitudinal brake
terms taken on |delta_a| (a left and a right brake of equal pull give equal drag, so
+delta_a and -delta_a mirror each other) and the lateral ones on delta_a.

The equations are written once, in scalar Python, in `eq4` (this module is their public
interface). That source is compiled by Cython at install time for speed (``COMPILED``; a binary
older than its source is never used, see `compiled`), runs as plain Python with ``math``
where no compiler was available, and is loaded a
second time with ``cmath`` for complex-step derivatives (exact Jacobians for trim,
linearisation and the NDI).

Nothing here needs numpy at import or on the FMUs' path (`rhs_tuple`, `solve_system_tuple`,
`yaw_acceleration_affine`, `jacobian_columns`, `check_inputs`, `check_state`, `model_params`);
the helpers that return arrays for the analyses (`rhs`, `solve_system`, `system_matrices`,
`rhs_jacobian`) import it when called.
"""

from __future__ import annotations

import functools
import importlib.util
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

from . import eq4 as _eq4
from .errors import ModelInputError
from .files import package_file
from .numerics import inv, matmul, natural_cubic_spline
from .vehicle import Vehicle

if TYPE_CHECKING:                   # numpy only for the array-returning analysis helpers
    import numpy as np

STATE_NAMES = (
    "x_n", "y_e", "h",
    "phi_p", "theta_p", "psi_p",
    "phi_b", "theta_b", "psi_b",
    "p_p", "q_p", "r_p",
    "p_b", "q_b", "r_b",
    "u_c", "v_c", "w_c",
)
STATE_UNITS = ("m",) * 3 + ("rad",) * 6 + ("rad/s",) * 6 + ("m/s",) * 3
STATE_DESCRIPTIONS = (
    "position of the joint C, north", "position of the joint C, east",
    "height of the joint C above the ground",
    "canopy roll angle", "canopy pitch angle", "canopy yaw angle (heading)",
    "payload roll angle", "payload pitch angle", "payload yaw angle",
    "canopy roll rate", "canopy pitch rate", "canopy yaw rate",
    "payload roll rate", "payload pitch rate", "payload yaw rate",
    "velocity of C, north", "velocity of C, east", "velocity of C, down",
)
INPUT_NAMES = ("delta_a", "delta_s", "wind_n", "wind_e", "wind_d", "rho")
INPUT_UNITS = ("1", "1", "m/s", "m/s", "m/s", "kg/m3")
IDX = {name: i for i, name in enumerate(STATE_NAMES)}
N_STATES = len(STATE_NAMES)

DELTA_A_MAX = 0.24      # seed: delta_a = d/c in [-0.24, 0.24]
# kg/m3. Above: the densest air of the atmosphere model (sea level on a day 100 K below
# standard, 1.88 kg/m3). Below: where the incompressible aerodynamics end; at 0.05 kg/m3 the
# vehicle glides at five times its sea-level airspeed, near Mach 0.2.
RHO_RANGE = (0.05, 2.0)
WIND_MAX = 100.0        # m/s, each wind component: beyond any wind a parafoil flies in
# the range of each input (both ends allowed): the one rule `check_inputs` and the plant's
# declared FMU ranges (models.components) apply
INPUT_RANGES = {"delta_a": (-DELTA_A_MAX, DELTA_A_MAX), "delta_s": (0.0, 1.0),
                "wind_n": (-WIND_MAX, WIND_MAX), "wind_e": (-WIND_MAX, WIND_MAX),
                "wind_d": (-WIND_MAX, WIND_MAX), "rho": RHO_RANGE}
_INPUT_MEANING = {"delta_a": "asymmetric brake d/c", "delta_s": "symmetric brake, 1 = full",
                  "rho": "air density"}

# Order of the unknowns of eq. 4.
Z_OMEGA_B = slice(0, 3)
Z_OMEGA_P = slice(3, 6)
Z_VC = slice(6, 9)
Z_FC = slice(9, 12)
Z_R_P_DOT = 5


@dataclass(frozen=True)
class ModelParams:
    """A vehicle prepared for fast evaluation (built once by `model_params`)."""

    vehicle: Vehicle
    packed: tuple                 # one flat tuple of scalars and tables, in eq4's order


@functools.lru_cache(maxsize=32)
def table_splines(tables) -> tuple:
    """(CL, CD, Cm): per brake level, the flat natural-cubic-spline coefficients in alpha of
    each table. Cached per table set: a vehicle re-rigged (continuation in mu, trims at
    other rigging angles) keeps its tables and reuses them."""
    return tuple(tuple(tuple(natural_cubic_spline(tables.alpha, row)) for row in levels)
                 for levels in (tables.CL, tables.CD, tables.Cm))


def model_params(vehicle: Vehicle) -> ModelParams:
    """Precompute everything about a vehicle that does not change during a flight."""
    v = vehicle
    am = v.apparent_mass_per_rho
    r_cp = v.r_cp
    r_ca = tuple(r_cp[i] + v.r_pa[i] for i in range(3))
    # enclosed air treated as a uniform box of the canopy's dimensions, per unit density
    j_air = (v.V_air / 12.0 * (v.b ** 2 + v.t ** 2), v.V_air / 12.0 * (v.c ** 2 + v.t ** 2),
             v.V_air / 12.0 * (v.b ** 2 + v.c ** 2))
    Ibi = inv(v.I_b)
    rb = v.r_cb
    S_cb = ((0.0, -rb[2], rb[1]), (rb[2], 0.0, -rb[0]), (-rb[1], rb[0], 0.0))
    # K_b = 1 - m_b S(r_cb) I_b^-1 S(r_cb): symmetric (S antisymmetric, I_b symmetric)
    SIS = matmul(matmul(S_cb, Ibi), S_cb)
    Kb = [[(1.0 if i == j else 0.0) - v.m_b * SIS[i][j] for j in range(3)] for i in range(3)]
    Kb = [[0.5 * (Kb[i][j] + Kb[j][i]) for j in range(3)] for i in range(3)]
    tb = v.tables
    # one flat tuple of scalars: a single unpack gives the hot path all its locals
    packed = (
        v.m_b, v.m_s, v.V_air, *v.r_cb, *r_cp, *r_ca, *v.r_pa,
        am.A, am.B, am.C, am.IA + j_air[0], am.IB + j_air[1], am.IC + j_air[2],
        *(float(e) for row in v.I_b for e in row), *(float(e) for row in v.I_s for e in row),
        v.S_b * v.CD_b, v.S_p, v.b, v.c, v.K_yaw, v.C_yaw,
        v.CL_da, v.CD_da, v.Cm_da, v.CY_beta, v.CY_r, v.CY_da,
        v.Cl_beta, v.Cl_p, v.Cl_r, v.Cl_da, v.Cm_q, v.Cn_beta, v.Cn_p, v.Cn_r, v.Cn_da,
        *(float(e) for row in Ibi for e in row),
        float(Kb[0][0]), float(Kb[0][1]), float(Kb[0][2]), float(Kb[1][1]), float(Kb[1][2]),
        float(Kb[2][2]), 1.0 if v.munk_moment else 0.0,
        tuple(map(float, tb.alpha)), *table_splines(tb),
    )
    return ModelParams(vehicle=v, packed=packed)


def _load_core(number_type: str):
    """A fresh plain-Python module object of `eq4` for one number type."""
    path = package_file(__package__, "eq4.py")    # the source, also beside a compiled module
    spec = importlib.util.spec_from_file_location(f"{__package__}._eq4_{number_type}", path)
    mod = importlib.util.module_from_spec(spec)
    mod.NUMBER_TYPE = number_type
    spec.loader.exec_module(mod)
    return mod


_eq4_complex = _load_core("complex")
COMPILED = _eq4.COMPILED            # true when the Cython-compiled core is in use
G0 = _eq4.G0

_rhs_real = _eq4.rhs
_rk4_staged = _eq4.rk4_staged        # the RK4 step's arithmetic, compiled with the core
_rhs_complex = _eq4_complex.rhs
_evaluate = _eq4.evaluate


def rhs(t: float, x, u, params: ModelParams) -> "np.ndarray":
    """x_dot = f(t, x, u, params) for the 18 states; u = (delta_a, delta_s, wind_n, wind_e, wind_d, rho).

    A numpy array (for the analyses; imports numpy). No input checking here (it is the hot
    path): use `check_inputs` at the boundaries.
    """
    import numpy as np
    return np.array(_rhs_real(t, x, u, params))


def rhs_tuple(t, x, u, params: ModelParams) -> tuple:
    """Like `rhs` but returns a sequence of floats (for integrators working on lists; no numpy)."""
    return _rhs_real(t, x, u, params)


class SystemSolution(NamedTuple):
    """Everything eq. 4 gives at one state: accelerations, joint force and air data.

    The 3-vectors are numpy arrays from `solve_system`, tuples of floats from
    `solve_system_tuple` (the FMUs' path, without numpy).
    """

    omega_b_dot: "np.ndarray"   # payload angular acceleration, payload axes [rad/s^2]
    omega_p_dot: "np.ndarray"   # canopy angular acceleration, canopy axes [rad/s^2]
    V_c_dot: "np.ndarray"       # acceleration of C, NED [m/s^2]
    F_c: "np.ndarray"           # force of the payload on the canopy through the links, NED [N]
    alpha_p: float              # canopy angle of attack [rad]
    beta_p: float               # canopy sideslip [rad]
    V_a: float                  # canopy airspeed at the aerodynamic centre [m/s]
    F_canopy_aero: "np.ndarray"   # canopy aerodynamic force, canopy axes [N]
    F_payload_aero: "np.ndarray"  # payload drag, payload axes [N]


def solve_system_tuple(x, u, params: ModelParams) -> SystemSolution:
    """Assemble and solve eq. 4; the accelerations, the joint force and air data, its vectors
    as tuples of floats."""
    z, aux = _evaluate(x, u, params.packed, _eq4.SOLUTION)
    z = tuple(z)
    alpha, beta, V, fa, fb = aux
    return SystemSolution(z[Z_OMEGA_B], z[Z_OMEGA_P], z[Z_VC], z[Z_FC], alpha, beta, V,
                          tuple(fa), tuple(fb))


def joint_outputs(x, u, params: ModelParams) -> tuple:
    """(alpha_p, beta_p, V_a, F_c north, east, down) of `solve_system_tuple`, as one flat tuple
    (the plant's derived outputs, every step)."""
    return _evaluate(x, u, params.packed, _eq4.JOINT)


def solve_system(x, u, params: ModelParams) -> SystemSolution:
    """`solve_system_tuple` with the vectors as numpy arrays (for the analyses; imports numpy)."""
    import numpy as np
    s = solve_system_tuple(x, u, params)
    return s._replace(omega_b_dot=np.array(s.omega_b_dot), omega_p_dot=np.array(s.omega_p_dot),
                      V_c_dot=np.array(s.V_c_dot), F_c=np.array(s.F_c),
                      F_canopy_aero=np.array(s.F_canopy_aero), F_payload_aero=np.array(s.F_payload_aero))


def system_matrices(x, u, params: ModelParams):
    """(A, B) of eq. 4 as numpy arrays at state x and input u (for analyses and tests)."""
    import numpy as np
    A, B, _kin, _aux = _evaluate(x, u, params.packed, _eq4.MATRICES)
    return np.array(A).reshape(12, 12), np.array(B)


class YawAffine(NamedTuple):
    """r_p_dot = r0 + r_odd * delta_a + r_even * |delta_a| at a state (seed eq. 22).

    r0 = a12 B0, r_odd = a12 B_delta_a (lateral terms), r_even = a12 B_|delta_a|
    (longitudinal brake terms), a12 the row of A^-1 that gives r_p_dot.
    """

    r0: float
    r_odd: float
    r_even: float

    def at(self, delta_a: float) -> float:
        """r_p_dot at this state with the brake delta_a [rad/s^2]."""
        return self.r0 + self.r_odd * delta_a + self.r_even * abs(delta_a)


# YawAffine from the tuple of all its fields, in order, by tuple.__new__ itself: the
# per-step path without the NamedTuple's __new__, a Python function
_new_yaw_affine = functools.partial(tuple.__new__, YawAffine)


def yaw_acceleration_affine(x, u, params: ModelParams) -> YawAffine:
    """The canopy yaw acceleration as an affine function of delta_a (u[0] is ignored).

    B is exactly affine in delta_a for either sign of delta_a (eq. 17 is linear in
    delta_a and |delta_a|, and the force/moment map `eq4.canopy_aero` is linear in the
    coefficients) and A does not depend on delta_a: one assembly, and eq. 4 solved for
    three right-hand sides (B at delta_a = 0 and the two partials), with no second copy
    of any equation.
    """
    u = list(u)
    u[0] = 0.0
    return _new_yaw_affine(_evaluate(x, u, params.packed, _eq4.YAW_AFFINE))


def jacobian_columns(t, x, u, params: ModelParams, wrt: str = "x", columns=None, h: float = 1e-30) -> list:
    """The columns j in `columns` (default: all) of d f / d x (wrt="x") or d f / d u (wrt="u"),
    exact by complex step, as lists of 18 floats (no numpy: the plant FMU's step-size limit
    uses it)."""
    if wrt not in ("x", "u"):
        raise ModelInputError(f"wrt = {wrt!r}; expected 'x' or 'u'")
    xc0 = [complex(v) for v in x]
    uc0 = [complex(v) for v in u]
    base = xc0 if wrt == "x" else uc0
    out = []
    for j in (range(len(base)) if columns is None else columns):
        xc, uc = (list(xc0), uc0) if wrt == "x" else (xc0, list(uc0))
        (xc if wrt == "x" else uc)[j] += 1j * h
        out.append([v.imag / h for v in _rhs_complex(t, xc, uc, params)])
    return out


def rhs_jacobian(t, x, u, params: ModelParams, wrt: str = "x", h: float = 1e-30) -> "np.ndarray":
    """Exact Jacobian d f / d x (18x18) or d f / d u (18x6) by complex step (a numpy array)."""
    import numpy as np
    return np.array(jacobian_columns(t, [float(v) for v in x], [float(v) for v in u], params,
                                     wrt, h=h)).T


def check_inputs(u, where: str = "input") -> tuple:
    """Validate u = (delta_a, delta_s, wind_n, wind_e, wind_d, rho): finite and within
    `INPUT_RANGES`; returns floats or raises ModelInputError naming the input."""
    if len(u) != len(INPUT_NAMES):
        raise ModelInputError(f"{where}: expected {len(INPUT_NAMES)} inputs {INPUT_NAMES}, got {len(u)}")
    out = []
    for name, unit, value in zip(INPUT_NAMES, INPUT_UNITS, u):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ModelInputError(f"{where}: {name} = {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ModelInputError(f"{where}: {name} = {v} is not finite")
        lo, hi = INPUT_RANGES[name]
        if not lo <= v <= hi:
            u_ = "" if unit == "1" else f" {unit}"
            meaning = f" ({_INPUT_MEANING[name]})" if name in _INPUT_MEANING else ""
            raise ModelInputError(f"{where}: {name} = {v}{u_} is outside [{lo}, {hi}]{u_}{meaning}")
        out.append(v)
    return tuple(out)


def _shape(x) -> tuple:
    """The shape of a (nested) sequence as numpy would report it (for error messages)."""
    shape = []
    while not isinstance(x, (str, bytes)):
        try:
            n = len(x)
        except TypeError:
            break
        shape.append(n)
        if not n:
            break
        x = x[0]
    return tuple(shape)


def check_state(x, where: str = "state") -> list:
    """Validate an 18-state vector: finite, pitch angles away from +-90 deg; a list of floats."""
    if _shape(x) != (N_STATES,):
        raise ModelInputError(f"{where}: expected {N_STATES} states {STATE_NAMES}, got shape {_shape(x)}")
    arr = []
    for name, v in zip(STATE_NAMES, x):
        try:
            arr.append(float(v))
        except (TypeError, ValueError):
            raise ModelInputError(f"{where}: {name} = {v!r} is not a number") from None
    for i, v in enumerate(arr):
        if not math.isfinite(v):
            raise ModelInputError(f"{where}: {STATE_NAMES[i]} = {v} is not finite")
    for name in ("theta_p", "theta_b"):
        th = arr[IDX[name]]
        if abs(math.cos(th)) < 1e-6:
            raise ModelInputError(f"{where}: {name} = {math.degrees(th):.3f} deg: Euler angles are "
                                  f"singular at +-90 deg pitch")
    return arr
