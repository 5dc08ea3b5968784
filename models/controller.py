"""NDI flight controller of the parafoil-payload system (seed: Prakash & Ananthkrishnan, section VI).

Two loops, both nonlinear dynamic inversion (NDI):

Inner loop, canopy yaw rate (eq. 21-26). The yaw acceleration is affine in the
asymmetric brake (``dynamics.yaw_acceleration_affine``, the one source of truth for the
model's equations; it is evaluated on the controller's own onboard model):

    r_p_dot = r0 + r_odd * delta_a + r_even * |delta_a|          (eq. 22, a12 B0 = r0, a12 B_da = r_odd)

A desired yaw acceleration

    r_p_dot_desired = r_cmd_dot + omega_r * (r_cmd - r_p)          (eq. 23)

is inverted for delta_a_cmd (eq. 24). With an exact inversion the yaw rate follows
r_cmd as a first-order system of time constant 1/omega_r (eq. 25-26).

Outer loop, canopy heading (eq. 27-31). The desired heading rate

    psi_p_dot_desired = omega_psi * wrap(psi_cmd - psi_p)          (eq. 28, wrap to [-pi, pi))

is inverted through the Euler kinematics psi_p_dot = (q_p sin phi_p + r_p cos phi_p)/cos theta_p
(eq. 27) into the yaw-rate command of the inner loop

    r_cmd = (psi_p_dot_desired - q_p sin phi_p / cos theta_p) * cos theta_p / cos phi_p   (eq. 29).

r_cmd_dot fed to the inner loop in heading mode is 0, as in the seed's cascade (the seed
treats r_cmd as piecewise constant, eq. 26 and 30-31). The ideal cascade is then
psi/psi_cmd = omega_r omega_psi / (s^2 + omega_r s + omega_r omega_psi) = 10/(s^2+5s+10).

Inversion of the |delta_a| term. Try the delta_a >= 0 branch, d = (rd - r0)/(r_odd + r_even),
valid if d >= 0; else the delta_a < 0 branch, d = (rd - r0)/(r_odd - r_even), valid if
d < 0. While |r_even| < |r_odd| the map delta_a -> r_p_dot is strictly monotone and exactly
one branch is consistent. Neither (or both) can only be consistent when |r_even| >= |r_odd|:
the brake then changes the yaw acceleration by the same sign whichever side is pulled,
i.e. lateral control is lost. That case is part of the singularity test below and is
handled as singular; should a branch still be inconsistent (never, by construction)
the law returns delta_a = 0, the command that gives the achievable yaw acceleration
closest to a demand beyond the V-shaped map's extremum.

Near-singular inversion. The control effectiveness used is e = |r_odd| - |r_even| (the
smaller slope of the two branches, negative when the map is not monotone). It is
compared with the nominal effectiveness b_nominal = r_odd of the onboard model in its
trimmed straight glide at sea level (computed once when the controller is built, about
20 rad/s^2 per unit delta_a for the default vehicle, or given). If e < singular_threshold * |b_nominal|
(default 1 %; effectiveness scales with dynamic pressure, so 1 % is an airspeed near a
tenth of trim, far outside flight) the inversion is not used: the output falls back to
the proportional law delta_a = (r_cmd_dot + omega_r (r_cmd - r_p)) / b_nominal (the same
loop without the model's r0 cancellation), clipped, and the `singular` flag is set. No
division by a small number ever happens.

Saturation. delta_a is clipped to [-delta_a_max, delta_a_max] (delta_a_max in (0, 0.24],
the seed's brake range). `saturated` is set whenever the clip acted. Neither loop has an
integrator on its error (the observer compares the model with the clipped command), so
there is no windup: while saturated the command simply stays at the limit
and the loops resume the linear response as soon as the demand comes back inside it.
An optional limit r_cmd_max on the heading loop's yaw-rate command (default none, as in
the seed) keeps turns gentle, e.g. pre-stall.

Model mismatch and the disturbance observer. The seed's law cancels r0 (the yaw
acceleration at delta_a = 0, the model's natural yaw dynamics) with the onboard model's
value and scales the correction by b_true/b_onboard. With the effectiveness
underestimated (onboard Cn_da, Cl_da x 0.8) the plant gets b_true/b_onboard = 1.25 times
the correction, i.e. a quarter of its own yaw dynamics turned around: the lateral mode
near 0.62 rad/s goes unstable and the glide falls into a limit cycle (delta_a +-0.14); x
1.2 leaves a steady yaw-rate error (65 % of the command). The controller therefore
estimates what its model misses, per unit of yaw acceleration, with a first-order
disturbance observer (omega_d, default 40 rad/s = 8 omega_r; 0 = the seed's law exactly):

    z' = r_p_dot_model(x, delta_a) + d_hat,   d_hat = omega_d (r_p - z),

so that d_hat follows d = r_p_dot_true - r_p_dot_model through omega_d / (s + omega_d),
and the inversion targets r_p_dot_desired - d_hat. With an exact onboard model d = 0 and
d_hat stays 0: the loop is the seed's, exactly first order at omega_r. With a mismatch
the observer integrates it away (DC gain 1) and the loop stays stable. Sampled at the
controller's step dt (the time since the previous call) with delta_a held: z advances by
the trapezoid of the model's yaw acceleration along the path (at the previous and the
present state, with the previous command), the gain is (1 - exp(-omega_d dt)) / dt so
the estimate's error decays as in continuous time at any step. The observer uses the
clipped command, so saturation causes no windup; it restarts (z = r_p, d_hat = 0) after
open-loop mode and after a singular inversion. tests/test_controller.py and the linear
analysis measure it for Cn_da, Cl_da scaled by 0.8 and 1.2.

Modes: 0 open loop (delta_a passed through, clipped), 1 yaw-rate command (r_cmd, optional
r_cmd_dot), 2 heading command (psi_cmd), 3 guidance: psi_cmd from the guidance object the
controller was built with (``guidance.py``; any object with ``update(x, wind_ned, dt)``
returning something with a ``psi_cmd``, and ``get_state``/``set_state``). Modes are ints
(0-3) or names ('open_loop', 'yaw_rate', 'heading', 'guidance'); anything else raises.

Inputs: the plant state (18, ``dynamics.STATE_NAMES``; on a real vehicle the navigation
estimate), delta_s, the estimated wind (north, east, down) [m/s] and density [kg/m3]. The
controller's vehicle is its own onboard copy; model mismatch is a different `Vehicle`
(e.g. ``vehicle.scaled(Cn_da=0.8, Cl_da=0.8)``), not a code change.

Onboard models. The law reaches its vehicle through one object (`onboard_model`): its
``yaw_affine(x, delta_s, wind_ned, rho)`` (the affine yaw acceleration at the measured state),
``nominal_effectiveness``, the travel ``delta_max`` and ``reel_rate``. A parafoil `Vehicle` gives
`ParafoilOnboard` (``dynamics.yaw_acceleration_affine``, no reel); a `parawing.ParawingVehicle`
gives `parawing_control.ParawingOnboard` (``rigid6dof.rhs`` with ``parawing.make_loads``; the
command delta_a is then Delta_L/l_k, the tip-line input). The NDI law, the observer and the
guidance are the same code for both. Without a config the controller takes the onboard
model's design (`NDIConfig` defaults for the parafoil, the reel-limited design for the
parawing); the travel is min(delta_a_max, the vehicle's delta_max).

Reels in the loop. When the onboard model has a reel (constant rate `reel_rate`, per unit
of the command per second: the parawing's tip-line reels, `actuators.ConstantRateReel`), the
controller predicts where the reel is: from its position at the previous call towards the
command issued then, over dt, with the same reel model. The command is the inverted value,
clipped to the travel, then limited to what the reel covers from that predicted position
within the step (``rate_limited`` in the output), so the command never asks the line for
more than the reel's rate. The observer integrates the model's yaw acceleration along the
reel's predicted travel (the trapezoid between its positions at the two calls, corrected for
the reel standing once it has arrived), not along the raw command, so the reel's lag is not
taken for a model error. A step with dt = 0 is not rate-limited (an isolated evaluation).
The continuous-time counterpart (`evaluate_continuous`) is the loop in the reel's linear
range, where the reel follows the command.

`BrakeActuator` (rate limit, first-order lag) is a PLANT-SIDE element: the physical
brake winches between the controller's command and the canopy. It lives in
``actuators.py`` (built on the general `Actuator` there) and is re-exported here; the
controller never uses it.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import Any, Mapping, NamedTuple

from .actuators import BrakeActuator, BrakeActuatorConfig  # noqa: F401  (re-exported)
from .dynamics import DELTA_A_MAX, IDX, N_STATES, RHO_RANGE, STATE_NAMES, YawAffine, model_params, \
    yaw_acceleration_affine
from .errors import ModelInputError, require_finite, require_range
from .vehicle import Vehicle

try:
    import cython
except ImportError:          # Cython absent at run time (e.g. inside an FMU): plain Python
    from . import _cython_shim as cython

# the laws' arithmetic below is typed for the compiler (C doubles, libm: the functions Python's
# math calls, and Python's float modulo and zero-division checks, so the values are the same);
# uncompiled, the annotations are inert
if cython.compiled:
    from cython.cimports.libc.math import cos, expm1, sin
else:
    from math import cos, expm1, sin

TWO_PI = 2.0 * math.pi
COS_PHI_MIN = 1e-3        # |cos phi_p| floor in eq. 29 (canopy banked within 0.06 deg of 90 deg)

_I_PHI, _I_THETA, _I_PSI = IDX["phi_p"], IDX["theta_p"], IDX["psi_p"]
_I_Q, _I_R = IDX["q_p"], IDX["r_p"]


class ControlMode(IntEnum):
    OPEN_LOOP = 0
    YAW_RATE = 1
    HEADING = 2
    GUIDANCE = 3


# the modes as module constants for the per-step code (an Enum class's attributes are slow on
# Python 3.11: models/guidance.py)
_OPEN_LOOP, _YAW_RATE, _GUIDANCE = ControlMode.OPEN_LOOP, ControlMode.YAW_RATE, ControlMode.GUIDANCE

_MODE_NAMES = {m.name.lower(): m for m in ControlMode}
_MODE_NAMES.update({"open": ControlMode.OPEN_LOOP, "openloop": ControlMode.OPEN_LOOP,
                    "yawrate": ControlMode.YAW_RATE, "r_cmd": ControlMode.YAW_RATE,
                    "psi_cmd": ControlMode.HEADING})


_MODE_OF_VALUE = {m.value: m for m in ControlMode}


def parse_mode(mode) -> ControlMode:
    """A ControlMode from an int (0-3) or a name ('open_loop', 'yaw_rate', 'heading', 'guidance')."""
    if type(mode) is int or type(mode) is float:     # the per-step case, without the enum's call
        m = _MODE_OF_VALUE.get(mode)
        if m is not None:
            return m
    if isinstance(mode, ControlMode):
        return mode
    if isinstance(mode, str):
        key = mode.strip().lower().replace("-", "_").replace(" ", "_")
        if key in _MODE_NAMES:
            return _MODE_NAMES[key]
        if key.isdigit():
            return parse_mode(int(key))
    elif isinstance(mode, int) and not isinstance(mode, bool):
        try:
            return ControlMode(mode)
        except ValueError:
            pass
    elif isinstance(mode, float) and mode.is_integer():
        return parse_mode(int(mode))
    raise ModelInputError(f"control mode = {mode!r} is unknown; expected one of "
                          + ", ".join(f"{m.value} ({m.name.lower()})" for m in ControlMode))


@cython.ccall                   # a C call from the laws below, a Python function to others
@cython.locals(a=cython.double)
@cython.returns(cython.double)
def wrap_angle(a: float) -> float:
    """a wrapped to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


# ----- configuration -------------------------------------------------------------------

@dataclass(frozen=True)
class NDIConfig:
    """Gains and limits of the NDI controller (seed section VI values by default).

    omega_r: inner (yaw-rate) loop bandwidth [rad/s], seed 5.
    omega_psi: outer (heading) loop bandwidth [rad/s], seed 2; must be below omega_r
        (the cascade needs the inner loop faster than the outer).
    delta_a_max: brake saturation, in (0, 0.24] (the seed's range of d/c).
    singular_threshold: fraction of the nominal control effectiveness below which the
        inversion is declared singular (module docstring), in (0, 1).
    r_cmd_max: optional limit on the heading loop's yaw-rate command [rad/s] (the seed has
        none: inf). The inner-loop input r_cmd in mode 1 is not limited.
    omega_d: bandwidth of the yaw-acceleration disturbance observer [rad/s] (module
        docstring); 0 switches it off, leaving the seed's law exactly.
    """

    omega_r: float = 5.0
    omega_psi: float = 2.0
    delta_a_max: float = DELTA_A_MAX
    singular_threshold: float = 0.01
    r_cmd_max: float = math.inf
    omega_d: float = 40.0

    def __post_init__(self):
        w_r = require_finite("omega_r", self.omega_r)
        w_p = require_finite("omega_psi", self.omega_psi)
        if w_r <= 0.0:
            raise ModelInputError(f"omega_r = {w_r} rad/s; expected a finite value > 0")
        if w_p <= 0.0:
            raise ModelInputError(f"omega_psi = {w_p} rad/s; expected a finite value > 0")
        if not w_p < w_r:
            raise ModelInputError(f"omega_psi = {w_p} rad/s is not below omega_r = {w_r} rad/s; the heading "
                                  f"loop must be slower than the yaw-rate loop")
        d = require_finite("delta_a_max", self.delta_a_max)
        if not (0.0 < d <= DELTA_A_MAX):
            raise ModelInputError(f"delta_a_max = {d} is outside (0, {DELTA_A_MAX}] (asymmetric brake d/c)")
        s = require_finite("singular_threshold", self.singular_threshold)
        if not (0.0 < s < 1.0):
            raise ModelInputError(f"singular_threshold = {s} is outside (0, 1) (fraction of the nominal "
                                  f"control effectiveness)")
        r = float(self.r_cmd_max)
        if r != r or r <= 0.0:
            raise ModelInputError(f"r_cmd_max = {self.r_cmd_max!r} rad/s; expected a value > 0 (inf for none)")
        w_d = require_finite("omega_d", self.omega_d)
        if not (0.0 <= w_d <= 1e3):
            raise ModelInputError(f"omega_d = {w_d} rad/s; expected a value in [0, 1000] (0 = no "
                                  f"disturbance observer)")
        for name in ("omega_r", "omega_psi", "delta_a_max", "singular_threshold", "r_cmd_max", "omega_d"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def as_dict(self) -> dict:
        return asdict(self)


# ----- the laws as pure functions ------------------------------------------------------

@cython.ccall
@cython.locals(r_cmd=cython.double, r_p=cython.double, omega_r=cython.double, r_cmd_dot=cython.double)
@cython.returns(cython.double)
def yaw_rate_law(r_cmd: float, r_p: float, omega_r: float, r_cmd_dot: float = 0.0) -> float:
    """Desired yaw acceleration of the inner loop (eq. 23) [rad/s^2]."""
    return r_cmd_dot + omega_r * (r_cmd - r_p)


@cython.ccall
@cython.locals(psi_cmd=cython.double, psi_p=cython.double, phi_p=cython.double, theta_p=cython.double,
               q_p=cython.double, omega_psi=cython.double, r_cmd_max=cython.double, psi_dot_d=cython.double,
               ct=cython.double, cf=cython.double, r_cmd=cython.double)
def heading_law(psi_cmd: float, psi_p: float, phi_p: float, theta_p: float, q_p: float,
                omega_psi: float, r_cmd_max: float = math.inf) -> tuple[float, float]:
    """Outer loop: (r_cmd, psi_p_dot_desired) from eq. 28 and the kinematic inversion eq. 29.

    |cos phi_p| is floored at COS_PHI_MIN (keeping its sign) so the inversion never divides
    by zero; r_cmd is limited to +-r_cmd_max.
    """
    psi_dot_d = omega_psi * wrap_angle(psi_cmd - psi_p)
    ct = cos(theta_p)
    cf = cos(phi_p)
    if abs(cf) < COS_PHI_MIN:
        cf = COS_PHI_MIN if cf >= 0.0 else -COS_PHI_MIN
    r_cmd = (psi_dot_d - q_p * sin(phi_p) / ct) * ct / cf
    if r_cmd > r_cmd_max:
        r_cmd = r_cmd_max
    elif r_cmd < -r_cmd_max:
        r_cmd = -r_cmd_max
    return r_cmd, psi_dot_d


class Inversion(NamedTuple):
    """Result of inverting r_p_dot = r0 + r_odd d + r_even |d| for d (before clipping)."""

    delta_a: float
    singular: bool
    effectiveness: float      # |r_odd| - |r_even| [rad/s^2]


# Inversion from the tuple of all its fields, in order, by tuple.__new__ itself: the
# per-step path without the NamedTuple's __new__, a Python function
_new_inversion = functools.partial(tuple.__new__, Inversion)


def invert_yaw_affine(r_p_dot_desired: float, r0: float, r_odd: float, r_even: float,
                      b_nominal: float, singular_threshold: float) -> Inversion:
    """delta_a giving r_p_dot_desired (eq. 24 with the |delta_a| branches; module docstring).

    When singular (effectiveness |r_odd| - |r_even| below singular_threshold * |b_nominal|,
    or not a number) the result is the proportional fallback r_p_dot_desired / b_nominal.
    """
    return _new_inversion(_inversion(r_p_dot_desired, r0, r_odd, r_even, b_nominal, singular_threshold))


@cython.ccall
@cython.locals(r_p_dot_desired=cython.double, r0=cython.double, r_odd=cython.double, r_even=cython.double,
               b_nominal=cython.double, singular_threshold=cython.double, eff=cython.double,
               need=cython.double, d=cython.double)
def _inversion(r_p_dot_desired, r0, r_odd, r_even, b_nominal, singular_threshold) -> tuple:
    """`invert_yaw_affine`'s fields as a plain tuple (the controller's own step)."""
    eff = abs(r_odd) - abs(r_even)
    if not (eff >= singular_threshold * abs(b_nominal)):   # also catches NaN
        return (r_p_dot_desired / b_nominal, True, eff)
    need = r_p_dot_desired - r0
    d = need / (r_odd + r_even)
    if d >= 0.0:
        return (d, False, eff)
    d = need / (r_odd - r_even)
    if d < 0.0:
        return (d, False, eff)
    return (0.0, True, eff)   # unreachable while eff > 0 (monotone map)


@cython.ccall
@cython.locals(delta_a=cython.double, delta_a_max=cython.double)
def clip_brake(delta_a: float, delta_a_max: float) -> tuple[float, bool]:
    """(clipped delta_a, saturated flag)."""
    if delta_a > delta_a_max:
        return delta_a_max, True
    if delta_a < -delta_a_max:
        return -delta_a_max, True
    return delta_a, False


def nominal_effectiveness(vehicle: Vehicle, rho: float = 1.225) -> float:
    """r_odd = a12 B_delta_a [rad/s^2 per unit delta_a] in the vehicle's trimmed straight glide."""
    from .trim import trim
    tr = trim(0.0, 0.0, vehicle=vehicle, rho=rho)
    ya = yaw_acceleration_affine(tr.state_list(0.0, 0.0, 1000.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, rho),
                                 model_params(vehicle))
    return ya.r_odd


# ----- onboard models ------------------------------------------------------------------

class ParafoilOnboard:
    """The parafoil `Vehicle` as the controller's onboard model: `yaw_affine` is
    ``dynamics.yaw_acceleration_affine`` on the vehicle's parameters; no reel (the command is
    held over the step, the plant's brake actuator is not modelled)."""

    kind = "parafoil"
    control_name = "delta_a"
    reel_rate = None
    keel_length = None

    def __init__(self, vehicle: Vehicle):
        self.vehicle = vehicle
        self.params = model_params(vehicle)
        self.delta_max = DELTA_A_MAX
        self._nominal = None

    def yaw_affine(self, x, delta_s: float, wind_ned, rho: float) -> YawAffine:
        return yaw_acceleration_affine(x, (0.0, delta_s, wind_ned[0], wind_ned[1], wind_ned[2], rho), self.params)

    @property
    def nominal_effectiveness(self) -> float:
        if self._nominal is None:
            self._nominal = nominal_effectiveness(self.vehicle)
        return self._nominal

    def design_config(self, **overrides) -> NDIConfig:
        """The seed's design (`NDIConfig` defaults); keyword arguments override any field."""
        return NDIConfig(**overrides)


def onboard_model(vehicle):
    """The onboard model of a vehicle: a parafoil `Vehicle` (`ParafoilOnboard`), a
    `parawing.ParawingVehicle` (`parawing_control.ParawingOnboard`), an onboard model itself
    (returned as it is) or None (the built-in parafoil)."""
    if vehicle is None:
        from .vehicle import default_vehicle
        return ParafoilOnboard(default_vehicle())
    if isinstance(vehicle, Vehicle):
        return ParafoilOnboard(vehicle)
    if hasattr(vehicle, "yaw_affine") and hasattr(vehicle, "nominal_effectiveness"):
        return vehicle
    from .parawing import ParawingVehicle
    if isinstance(vehicle, ParawingVehicle):
        from .parawing_control import ParawingOnboard
        return ParawingOnboard(vehicle)
    raise ModelInputError(f"onboard vehicle = {vehicle!r}; expected a parafoil Vehicle, a ParawingVehicle "
                          f"or an onboard model")


# ----- the controller ------------------------------------------------------------------

class ControlOutput(NamedTuple):
    """One control evaluation. Quantities a mode does not compute are reported as 0.0
    (r_p_dot_desired, psi_p_dot_desired, effectiveness) or as given (r_cmd, psi_cmd)."""

    delta_a: float               # command sent to the brakes, clipped [1]
    delta_a_unclipped: float     # the law's value before the clip [1]
    r_cmd: float                 # yaw-rate command of the inner loop [rad/s]
    psi_cmd: float               # heading command [rad]
    r_p_dot_desired: float       # [rad/s^2]
    psi_p_dot_desired: float     # [rad/s]
    saturated: bool
    singular: bool
    effectiveness: float         # |r_odd| - |r_even| at this state [rad/s^2]
    mode: ControlMode
    guidance: Any = None         # GuidanceOutput in mode 3
    d_hat: float = 0.0           # disturbance observer's yaw-acceleration estimate [rad/s^2]
    rate_limited: bool = False   # the command was limited to what the reel covers in the step
    reel_position: float = math.nan  # predicted reel position at this call [1] (reel controllers)


# ControlOutput from the tuple of all its fields, in order, by tuple.__new__ itself: the
# per-step path without the NamedTuple's __new__, a Python function
_new_output = functools.partial(tuple.__new__, ControlOutput)


STATE_SCHEMA = "ndi_controller/2"
_OBSERVER_KEYS = ("z", "a", "d_hat", "delta_a")     # the observer's memory after a call


@cython.ccall
@cython.locals(omega_d=cython.double, dt=cython.double, x=cython.double)
@cython.returns(cython.double)
def observer_gain(omega_d: float, dt: float) -> float:
    """Discrete observer gain L with 1 - L dt = exp(-omega_d dt): the estimate's error decays
    as in continuous time at any step (omega_d for dt -> 0)."""
    if dt <= 0.0:
        return omega_d
    x = omega_d * dt
    return -expm1(-x) / dt


class NDIController:
    """The two-loop NDI controller with its own onboard model.

    ``command(x, delta_s, wind_ned, rho, mode=..., ...)`` evaluates the law. The state kept
    between calls: the disturbance observer's, the last output (for reporting) and the
    guidance's; all captured by ``get_state``/``set_state``.
    """

    def __init__(self, config: NDIConfig | None = None, vehicle=None,
                 guidance=None, b_nominal: float | None = None, reel_position: float = 0.0):
        self.onboard = onboard_model(vehicle)
        self.vehicle = self.onboard.vehicle
        self.params = getattr(self.onboard, "params", None)
        self.config = config if config is not None else self.onboard.design_config()
        if not isinstance(self.config, NDIConfig):
            raise ModelInputError(f"config = {config!r}; expected an NDIConfig")
        # the command's travel: the configured limit within the onboard vehicle's own
        self.delta_max = min(self.config.delta_a_max, self.onboard.delta_max)
        if b_nominal is None:
            b_nominal = self.onboard.nominal_effectiveness
        b = require_finite("b_nominal", b_nominal)
        if b == 0.0:
            raise ModelInputError("b_nominal = 0: the nominal control effectiveness must be non-zero")
        self.b_nominal = b
        self.guidance = guidance
        # x and the plant's inputs reach the guidance checked: its checked entry point where it
        # has one (the built-in guidances), else its `update`
        checked = getattr(guidance, "update_checked", None)
        self._guidance_update = checked if checked is not None else (
            lambda x, wn, we, wd, dt: guidance.update(x, (wn, we, wd), dt))
        self._last = (0.0, False, False)
        # disturbance observer: (z, a, d_hat, delta_a) after the last call, or None (restart)
        self._obs: tuple | None = None
        # the reel (module docstring): rate [1/s], the model it predicts with, and its memory
        # (position at the last call, command issued then)
        self.reel_rate = self.onboard.reel_rate
        if self.reel_rate is not None:
            p0 = require_range("reel_position", reel_position, -self.delta_max, self.delta_max)
            self._reel_model = self.onboard.reel(p0)
            self._reel: tuple | None = (p0, p0)
        else:
            self._reel_model = None
            self._reel = None

    def predict_reel(self, position: float, command: float, dt: float) -> float:
        """Where the reel model takes the line from `position` towards `command` in dt [s]
        (units of the command; `actuators.ConstantRateReel`)."""
        m = self._reel_model
        lk = m.keel_length
        m.set_state({"schema": m.SCHEMA, "position": position * lk})
        return m.step(command * lk, dt) / lk

    def reset_observer(self) -> None:
        """Forget the observer's history: the next call starts it at z = r_p, d_hat = 0."""
        self._obs = None

    # ---- evaluation -------------------------------------------------------------------
    def command(self, x, delta_s: float, wind_ned, rho: float, *, mode=ControlMode.HEADING,
                delta_a: float = 0.0, r_cmd: float = 0.0, psi_cmd: float = 0.0,
                r_cmd_dot: float = 0.0, dt: float = 0.0) -> ControlOutput:
        """Brake command at plant state x (18) with delta_s, wind estimate (n, e, d), density rho.

        dt [s] is the time since the previous call: the disturbance observer integrates over
        it, and the guidance (mode 3) uses it in its performance filter. A fixed-step master
        passes its communication step h. dt = 0 (the default) is an isolated evaluation: the
        law without the observer's estimate (d_hat = 0), the observer's state untouched.

        Raises ModelInputError for a non-finite or mis-sized state, a non-finite command,
        an unknown mode, a negative dt, or delta_s/rho out of range.
        """
        m = parse_mode(mode)
        x = check_state(x)
        u = _plant_inputs(delta_s, wind_ned, rho)
        return self.command_checked(x, u, m, delta_a, r_cmd, psi_cmd, r_cmd_dot, _check_dt(dt))

    def command_checked(self, x: list, u: list, m: ControlMode, delta_a: float, r_cmd: float,
                        psi_cmd: float, r_cmd_dot: float, dt: float) -> ControlOutput:
        """`command` with its arguments already checked, positionally: x a list of 18 finite
        floats with a pitch that passes `check_pitch` (`check_state`), u the plant's inputs
        [0, delta_s, wind n, e, d, rho] within `dynamics.INPUT_RANGES`, m a ControlMode, dt a
        finite time >= 0 (the commands are checked here, where the mode uses them). The
        controller component's input check covers all of this once per step."""
        sampled = dt != 0.0
        out, obs = self._evaluate(x, u, m, delta_a, r_cmd, psi_cmd, r_cmd_dot, dt,
                                  self._obs if sampled else None, self._reel if sampled else None)
        if sampled:
            self._obs = obs
            if self._reel is not None:
                self._reel = (out.reel_position, out.delta_a)
        self._last = (out.delta_a, out.saturated, out.singular)
        return out

    def evaluate(self, x, delta_s: float, wind_ned, rho: float, observer, *, mode=ControlMode.HEADING,
                 delta_a: float = 0.0, r_cmd: float = 0.0, psi_cmd: float = 0.0,
                 r_cmd_dot: float = 0.0, dt: float = 0.0, reel=None):
        """`command` with the observer state passed in and returned, (output, observer):
        the discrete controller as a function (the sampled-data analysis linearises it).
        The guidance, in mode 3, still advances its own state.

        reel: for a controller with a reel, (position, command) at the previous call; the
        output's `reel_position` and `delta_a` are the next call's. None (or dt = 0): the
        command is not rate-limited and the observer, if given, takes the command as the
        line's position."""
        m = parse_mode(mode)
        x = check_state(x)
        u = _plant_inputs(delta_s, wind_ned, rho)
        return self._evaluate(x, u, m, delta_a, r_cmd, psi_cmd, r_cmd_dot, _check_dt(dt), observer, reel)

    @cython.locals(dt=cython.double, r_p=cython.double, d_hat=cython.double, z=cython.double,
                   z0=cython.double, a0=cython.double, d0=cython.double, p0=cython.double,
                   t_run=cython.double, slope=cython.double)
    def _evaluate(self, x, u, m, delta_a, r_cmd, psi_cmd, r_cmd_dot, dt, observer, reel):
        """`evaluate` on checked arguments (`command_checked`)."""
        cfg = self.config
        # the reel's predicted position now (reel controllers, sampled)
        p = None
        if self.reel_rate is not None and reel is not None and dt > 0.0:
            p = self.predict_reel(reel[0], reel[1], dt)
        if m is _OPEN_LOOP:
            da = require_finite("delta_a", delta_a)
            out_da, sat = clip_brake(da, self.delta_max)
            return _new_output((out_da, da, float(r_cmd), float(psi_cmd), 0.0, 0.0, sat, False, 0.0, m, None,
                                0.0, False, out_da if p is None else p)), None
        rd, r_cmd, psi_cmd, psi_dot_d, g_out, ya = self._law(x, u, m, r_cmd, psi_cmd, r_cmd_dot, dt)
        r_p = x[_I_R]
        d_hat = 0.0
        z = r_p
        if cfg.omega_d > 0.0 and observer is not None:
            # advance the observer over the last interval (trapezoidal in the model's yaw
            # acceleration along the path, with the line where it was: the previous command
            # held, or the reel's predicted travel), then the estimate at this state
            z0, a0, d0, da0 = observer
            z = z0 + dt * (0.5 * (a0 + ya.at(da0 if p is None else p)) + d0)
            if p is not None and p != reel[0]:
                # the reel ran at its rate and then stood: its mean position over the interval
                # exceeds the trapezoid's midpoint by (p - p0)(1 - t_run/dt)/2
                p0 = reel[0]
                t_run = min(dt, abs(p - p0) / self.reel_rate)
                slope = ya.r_odd + (ya.r_even if p + p0 >= 0.0 else -ya.r_even)
                z += dt * slope * 0.5 * (p - p0) * (1.0 - t_run / dt)
            d_hat = observer_gain(cfg.omega_d, dt) * (r_p - z)
        out = self._inverted(rd - d_hat, ya, r_cmd, psi_cmd, psi_dot_d, m, g_out, d_hat, p, dt)
        if cfg.omega_d > 0.0 and not out.singular:
            # the line at the start of the next interval: the command (held) or the reel's position
            return out, (z, ya.at(out.delta_a if p is None else p), d_hat, out.delta_a)
        return out, None     # no model to compare with: the observer restarts when it is back

    def evaluate_continuous(self, x, delta_s: float, wind_ned, rho: float, z: float, *,
                            mode=ControlMode.HEADING, r_cmd: float = 0.0, psi_cmd: float = 0.0,
                            r_cmd_dot: float = 0.0):
        """The continuous-time counterpart (for the linear analysis), (output, z_dot):
        d_hat = omega_d (r_p - z), z_dot = r_p_dot_model(x, delta_a) + d_hat."""
        m = parse_mode(mode)
        if m not in (ControlMode.YAW_RATE, ControlMode.HEADING):
            raise ModelInputError(f"evaluate_continuous: mode {m.name.lower()}; expected yaw_rate or heading")
        x = check_state(x)
        u = _plant_inputs(delta_s, wind_ned, rho)
        rd, r_cmd, psi_cmd, psi_dot_d, g_out, ya = self._law(x, u, m, r_cmd, psi_cmd, r_cmd_dot, 0.0)
        d_hat = self.config.omega_d * (x[_I_R] - float(z))
        out = self._inverted(rd - d_hat, ya, r_cmd, psi_cmd, psi_dot_d, m, g_out, d_hat)
        return out, ya.at(out.delta_a) + d_hat

    def observer_at_rest(self, x, delta_s: float, wind_ned, rho: float, delta_a: float,
                         dt: float = 0.0) -> tuple[float, float]:
        """(z, a) of the observer at rest at an equilibrium of the loop flown with delta_a:
        z_dot = 0 needs d_hat = -a, a = r_p_dot_model(x, delta_a), so z = r_p + a / L with
        L = `observer_gain`(omega_d, dt) (dt = 0: the continuous observer)."""
        x = check_state(x)
        u = _plant_inputs(delta_s, wind_ned, rho)
        ya = self.onboard.yaw_affine(x, u[1], u[2:5], u[5])
        a = ya.at(delta_a)
        return x[_I_R] + a / observer_gain(self.config.omega_d, dt), a

    def _law(self, x, u, m, r_cmd, psi_cmd, r_cmd_dot, dt):
        """Desired yaw acceleration (eq. 23, with eq. 28-29 in modes 2-3) and the affine terms
        (x and the plant's inputs u checked)."""
        cfg = self.config
        g_out = None
        psi_dot_d = 0.0
        if m is _YAW_RATE:
            r_cmd = require_finite("r_cmd", r_cmd)
            r_cmd_dot = require_finite("r_cmd_dot", r_cmd_dot)
        else:
            if m is _GUIDANCE:
                if self.guidance is None:
                    raise ModelInputError("control mode 3 (guidance) needs a guidance object; this "
                                          "controller was built without one")
                g_out = self._guidance_update(x, u[2], u[3], u[4], dt)
                psi_cmd = g_out.psi_cmd
            psi_cmd = require_finite("psi_cmd", psi_cmd)
            r_cmd, psi_dot_d = heading_law(psi_cmd, x[_I_PSI], x[_I_PHI], x[_I_THETA], x[_I_Q],
                                           cfg.omega_psi, cfg.r_cmd_max)
            r_cmd_dot = 0.0   # the seed's cascade: r_cmd treated as piecewise constant
        rd = yaw_rate_law(r_cmd, x[_I_R], cfg.omega_r, r_cmd_dot)
        ya: YawAffine = self.onboard.yaw_affine(x, u[1], u[2:5], u[5])
        return rd, r_cmd, psi_cmd, psi_dot_d, g_out, ya

    def _inverted(self, r_dot_target, ya, r_cmd, psi_cmd, psi_dot_d, m, g_out, d_hat, p=None,
                  dt=0.0) -> ControlOutput:
        cfg = self.config
        da, singular, eff = _inversion(r_dot_target, ya.r0, ya.r_odd, ya.r_even, self.b_nominal,
                                       cfg.singular_threshold)
        out_da, sat = clip_brake(da, self.delta_max)
        limited = False
        if p is not None:
            # what the reel covers from its predicted position within the step
            step = self.reel_rate * dt
            if out_da > p + step:
                out_da, limited = p + step, True
            elif out_da < p - step:
                out_da, limited = p - step, True
        return _new_output((out_da, da, r_cmd, float(psi_cmd), r_dot_target + d_hat, psi_dot_d,
                            sat, singular, eff, m, g_out, d_hat, limited,
                            out_da if p is None else p))

    # ---- state ------------------------------------------------------------------------
    def get_state(self) -> dict:
        """JSON-serialisable state: observer, last output and the guidance's state (None without one)."""
        da, sat, sing = self._last
        obs = None if self._obs is None else dict(zip(_OBSERVER_KEYS, map(float, self._obs)))
        s = {"schema": STATE_SCHEMA, "last_delta_a": float(da), "last_saturated": bool(sat),
             "last_singular": bool(sing), "observer": obs,
             "guidance": self.guidance.get_state() if self.guidance is not None else None}
        if self._reel is not None:
            s["reel"] = {"position": float(self._reel[0]), "command": float(self._reel[1])}
        return s

    def set_state(self, state: Mapping) -> None:
        """Restore a state from `get_state` (validated; raises ModelInputError, changing nothing)."""
        if not isinstance(state, Mapping) or state.get("schema") != STATE_SCHEMA:
            raise ModelInputError(f"controller state: expected a mapping with schema {STATE_SCHEMA!r}")
        keys = ("last_delta_a", "last_saturated", "last_singular", "observer", "guidance")
        for key in keys + (("reel",) if self._reel is not None else ()):
            if key not in state:
                raise ModelInputError(f"controller state: missing key {key!r}")
        da = require_range("controller state last_delta_a", state["last_delta_a"],
                           -self.delta_max, self.delta_max)
        flags = []
        for key in ("last_saturated", "last_singular"):
            v = state[key]
            if not isinstance(v, bool):
                raise ModelInputError(f"controller state: {key} = {v!r}; expected true or false")
            flags.append(v)
        o = state["observer"]
        obs = None
        if o is not None:
            if not isinstance(o, Mapping) or set(o) != set(_OBSERVER_KEYS):
                raise ModelInputError("controller state: observer must be null or a mapping with keys "
                                      + ", ".join(_OBSERVER_KEYS))
            obs = tuple(require_finite(f"controller state observer {k}", o[k]) for k in _OBSERVER_KEYS[:3])
            obs += (require_range("controller state observer delta_a", o["delta_a"],
                                  -self.delta_max, self.delta_max),)
        reel = None
        if self._reel is not None:
            rs = state["reel"]
            if not isinstance(rs, Mapping) or set(rs) != {"position", "command"}:
                raise ModelInputError("controller state: reel must be a mapping with keys position, command")
            reel = tuple(require_range(f"controller state reel {k}", rs[k], -self.delta_max, self.delta_max)
                         for k in ("position", "command"))
        g = state["guidance"]
        if (g is None) != (self.guidance is None):
            raise ModelInputError("controller state: guidance state present/absent does not match this "
                                  "controller (built with" + ("out" if self.guidance is None else "")
                                  + " guidance)")
        if g is not None:
            self.guidance.set_state(g)
        self._last = (da, flags[0], flags[1])
        self._obs = obs
        if reel is not None:
            self._reel = reel


def check_state(x) -> list:
    """The 18 states as a list of floats; raises ModelInputError naming a non-finite one."""
    try:
        x = list(map(float, x))
    except (TypeError, ValueError):
        raise ModelInputError(f"controller: state {x!r} is not a sequence of {N_STATES} numbers") from None
    if len(x) != N_STATES:
        raise ModelInputError(f"controller: expected {N_STATES} states {STATE_NAMES}, got {len(x)}")
    # a sum of finite floats is finite unless it overflows: then the loop finds none and passes
    if not math.isfinite(sum(x)):
        for i, v in enumerate(x):
            if not math.isfinite(v):
                raise ModelInputError(f"controller: state {STATE_NAMES[i]} = {v} is not finite")
    check_pitch(x[_I_THETA])
    return x


def check_pitch(theta_p: float) -> None:
    """Raise ModelInputError where the Euler angles are singular (theta_p at +-90 deg)."""
    if abs(math.cos(theta_p)) < 1e-6:
        raise ModelInputError(f"controller: theta_p = {math.degrees(theta_p):.3f} deg; Euler angles "
                              f"are singular at +-90 deg pitch")


def _check_dt(dt) -> float:
    dt = require_finite("dt", dt)
    if dt < 0.0:
        raise ModelInputError(f"dt = {dt} s; expected the time since the previous call, >= 0")
    return dt


def _plant_inputs(delta_s, wind_ned, rho) -> list:
    ds = require_range("delta_s", delta_s, 0.0, 1.0)
    if len(wind_ned) != 3:
        raise ModelInputError(f"wind_ned = {wind_ned!r}; expected 3 components (north, east, down) in m/s")
    wn = require_finite("wind_n", wind_ned[0])
    we = require_finite("wind_e", wind_ned[1])
    wd = require_finite("wind_d", wind_ned[2])
    r = require_range("rho", rho, RHO_RANGE[0], RHO_RANGE[1], "kg/m3")
    return [0.0, ds, wn, we, wd, r]
