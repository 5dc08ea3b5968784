"""Co-simulation components: each model behind a named-variable interface.

A component declares its variables once (`VARIABLES`: name, causality, type, unit,
range, start, description). The FMU adapters in `fmus/` register exactly these and
delegate every call here; the master's direct backend steps the same objects without
FMI. So the FMU interface, the result columns and the direct reference run cannot
drift apart, and no model logic lives in an adapter.

Life cycle (as an FMI slave): construct -> set parameters/start values ->
`initialize(t0)` -> repeat { set inputs -> `do_step(t, h)` -> get outputs } .
`do_step` raises ModelInputError (naming the variable, value and time) on bad input
or a failed step and leaves the component's state as it was before the step.
`get_state()`/`set_state()` capture everything as JSON-serialisable plain values.

The values live in one dict by name (`values`), which a component may be given at
construction and keeps for its life (`set_state` restores into it): an FMU adapter hands
its own store over, so the FMU's variables and the component's values are one object.

Inputs are checked once per step, and at initialization, against their declarations
(`check_inputs`: finite, within min/max): the declared ranges are the rule.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from .errors import ModelInputError
from .input_ranges import finite, within

DEG = math.pi / 180.0


@dataclass(frozen=True)
class Var:
    """One variable of a component's interface (SI units)."""

    name: str
    causality: str                 # "parameter" | "input" | "output"
    type: str = "Real"             # "Real" | "Integer" | "Boolean" | "String"
    start: Any = 0.0
    unit: str = ""                 # SI unit symbol ("1" for dimensionless)
    description: str = ""
    min: float | None = None
    max: float | None = None
    variability: str | None = None  # default: fixed for parameters, continuous/discrete otherwise
    display_unit: str | None = None  # e.g. "deg" for angles
    choices: tuple[str, ...] | None = None  # allowed values of a String (case-insensitive)

    @property
    def effective_variability(self) -> str:
        if self.variability:
            return self.variability
        if self.causality == "parameter":
            return "fixed"
        return "continuous" if self.type == "Real" else "discrete"


def _vehicle(path: str, mu: float):
    """The vehicle of a file (empty: the built-in one), rigged at mu."""
    from .vehicle import default_vehicle, load_vehicle
    return (load_vehicle(path) if path else default_vehicle()).with_rigging(mu)


def _angle(unit):
    return "deg" if unit == "rad" else ("deg/s" if unit == "rad/s" else None)


class _DeclaredOnFirstUse:
    """A class attribute built on first access: the wind's declarations need `models.wind`,
    which needs numpy (its turbulence generator), and importing this module must not, so that
    the plant and controller run on the standard library alone."""

    def __init__(self, build):
        self._build = build
        self._value = None

    def __get__(self, obj, owner=None):
        if self._value is None:
            self._value = self._build()
        return self._value


_FLOAT_MAX = sys.float_info.max


def tuple_getter(keys):
    """A function container -> tuple of its items at `keys` (a dict's names, a list's indices):
    operator.itemgetter, always a tuple."""
    if len(keys) == 1:
        key = keys[0]
        return lambda d: (d[key],)
    return itemgetter(*keys)


def _input_check(cls):
    """The check of every numeric input of `cls` against its declaration, built once per class:
    a function (values, t) -> the values of the inputs that have a declared range, in
    declaration order, that raises ModelInputError naming the first input that is not finite
    or outside its [min, max].

    One itemgetter and one sweep (`input_ranges.within`) for the inputs with a range (a
    missing end is the largest finite double, so NaN and inf fail), one itemgetter and
    `input_ranges.finite` for those without; only when one fails, the slow path below, which
    names the offending input.
    """
    inputs = tuple(v for v in cls.VARIABLES if v.causality == "input" and v.type in ("Real", "Integer"))
    bounded = tuple(v for v in inputs if v.min is not None or v.max is not None)
    free = tuple(v for v in inputs if v.min is None and v.max is None)
    lo = tuple(-_FLOAT_MAX if v.min is None else v.min for v in bounded)
    hi = tuple(_FLOAT_MAX if v.max is None else v.max for v in bounded)
    get_bounded = tuple_getter([v.name for v in bounded]) if bounded else (lambda d: ())
    get_free = tuple_getter([v.name for v in free]) if free else None
    model = cls.MODEL_NAME

    def explain(values, t):
        for v in inputs:
            x = values[v.name]
            if x != x or x in (math.inf, -math.inf):
                raise ModelInputError(f"{model}: input {v.name} = {x} at t = {t:.6g} s is not finite")
            if (v.min is not None and x < v.min) or (v.max is not None and x > v.max):
                unit = "" if v.unit in ("", "1") else f" {v.unit}"
                lo_, hi_ = ("-inf" if v.min is None else v.min), ("inf" if v.max is None else v.max)
                raise ModelInputError(f"{model}: input {v.name} = {x}{unit} at t = {t:.6g} s is outside "
                                      f"[{lo_}, {hi_}]{unit} ({v.description})")

    def check(values, t):
        b = get_bounded(values)
        if not (within(b, lo, hi) and (get_free is None or finite(get_free(values)))):
            explain(values, t)
        return b

    return check


class Component:
    """Base class: holds the variable values by name and checks what is set."""

    MODEL_NAME = "Component"
    VARIABLES: tuple[Var, ...] = ()

    def __init__(self, values: dict | None = None):
        cls = type(self)
        if "_check_inputs" not in cls.__dict__:
            cls._check_inputs = staticmethod(_input_check(cls))
        self._vars = {v.name: v for v in self.VARIABLES}
        if values is None:
            values = {v.name: v.start for v in self.VARIABLES}
        elif set(values) != set(self._vars):
            raise ModelInputError(f"{self.MODEL_NAME}: the value store holds {sorted(values)}, "
                                  f"not this component's variables")
        self.values: dict[str, Any] = values
        self.time = 0.0
        self.initialized = False
        # String parameter -> file used when it is empty (an FMU's resources)
        self.default_files: dict[str, str] = {}

    # ----- variable access -----
    def set(self, name: str, value):
        var = self._vars.get(name)
        if var is None:
            raise ModelInputError(f"{self.MODEL_NAME}: no variable named {name!r}")
        if var.causality == "output":
            raise ModelInputError(f"{self.MODEL_NAME}: {name} is an output and cannot be set")
        if self.initialized and var.causality == "parameter" and var.effective_variability == "fixed":
            raise ModelInputError(f"{self.MODEL_NAME}: parameter {name} is fixed after initialization")
        self.values[name] = _coerce(self.MODEL_NAME, var, value)

    def get(self, name: str):
        return self.values[name]

    def output_reader(self, names):
        """A function () -> the values of `names` now, what `get` returns for each, as a tuple
        in one call (the direct backend's batched get)."""
        getter = tuple_getter(tuple(names)) if names else (lambda d: ())
        return lambda: getter(self.values)

    def names(self, causality: str) -> list[str]:
        return [v.name for v in self.VARIABLES if v.causality == causality]

    def check_inputs(self, t: float) -> tuple:
        """Raise ModelInputError if an input is not finite or outside its declared range (the
        message names it, its value, the time and the range); returns the values of the
        inputs with a declared range, in declaration order."""
        return self._check_inputs(self.values, t)

    def use_store(self, store: dict) -> None:
        """Keep the values in `store` from now on (it takes the current ones)."""
        store.update(self.values)
        self.values = store

    def file_parameter(self, name: str) -> str:
        """The file a String parameter names, or the default file for it when it is empty."""
        path = self.values[name].strip()
        return path or self.default_files.get(name, "")

    # ----- life cycle (overridden) -----
    def initialize(self, t0: float = 0.0):
        self.time = float(t0)
        self.initialized = True

    def do_step(self, t: float, h: float):
        raise NotImplementedError

    def get_state(self) -> dict:
        return {"model": self.MODEL_NAME, "time": self.time, "initialized": self.initialized,
                "values": dict(self.values)}

    def set_state(self, state: dict):
        """Restore `get_state()`: everything is checked before anything changes (subclasses
        check their own part first, then call `_commit`)."""
        self._commit(self._parse_state(state))

    def _parse_state(self, state) -> tuple[dict, float, bool]:
        """(values, time, initialized) of a state dict, validated; changes nothing."""
        if not isinstance(state, dict) or state.get("model") != self.MODEL_NAME:
            raise ModelInputError(f"{self.MODEL_NAME}: the state is not a {self.MODEL_NAME} state")
        values = state.get("values")
        if not isinstance(values, dict) or set(values) != set(self.values):
            raise ModelInputError(f"{self.MODEL_NAME}: the state's variable set does not match")
        t = state.get("time")
        if not isinstance(t, (int, float)) or not math.isfinite(t):
            raise ModelInputError(f"{self.MODEL_NAME}: the state's time {t!r} is not a finite number")
        new = {name: _coerce(self.MODEL_NAME, self._vars[name], v) for name, v in values.items()}
        return new, float(t), bool(state.get("initialized", True))

    def _commit(self, parsed):
        values, self.time, self.initialized = parsed
        self.values.update(values)          # into the same store


def _coerce(model, var: Var, value):
    try:
        if var.type == "Real":
            if isinstance(value, bool):
                raise TypeError
            return float(value)
        if var.type == "Integer":
            if isinstance(value, bool) or (isinstance(value, float) and not value.is_integer()):
                raise TypeError
            return int(value)
        if var.type == "Boolean":
            if not isinstance(value, (bool, int)) or value not in (0, 1, True, False):
                raise TypeError
            return bool(value)
        text = str(value)
        if var.choices is not None and text.strip().lower() not in {c.lower() for c in var.choices}:
            raise ModelInputError(f"{model}: {var.name} = {value!r} is not one of {', '.join(var.choices)}")
        return text
    except (TypeError, ValueError):
        raise ModelInputError(f"{model}: {var.name} = {value!r} is not a valid {var.type}") from None


# ==========================================================================================
# Parafoil9DOF
# ==========================================================================================

# Heights. Below the plant's density floor (dynamics.RHO_RANGE) its aerodynamics do not hold;
# the atmosphere reaches that floor near 21 km above sea level on the hottest day it takes
# (atmosphere.DT_MAX), so the start height above the ground and the field elevation are
# bounded to keep their sum at 20 km. The wind's own height input reaches the top of its
# atmosphere from the highest field.
FIELD_ELEVATION_MAX = 5000.0    # m above sea level: above the highest airfields
H0_MAX = 15000.0                # m above the ground


def _plant_variables():
    from .dynamics import DELTA_A_MAX, INPUT_NAMES, INPUT_RANGES, INPUT_UNITS, STATE_DESCRIPTIONS, STATE_NAMES, STATE_UNITS
    v = [
        Var("mu", "parameter", start=9.0 * DEG, unit="rad", display_unit="deg",
            min=-0.5, max=0.5, description="rigging angle (positive nose down)"),
        Var("x0_n", "parameter", start=0.0, unit="m", description="initial position of the joint C, north"),
        Var("y0_e", "parameter", start=0.0, unit="m", description="initial position of the joint C, east"),
        Var("h0", "parameter", start=1000.0, unit="m", min=0.0, max=H0_MAX,
            description="initial height of the joint C above the ground"),
        Var("psi0", "parameter", start=0.0, unit="rad", display_unit="deg", min=-2 * math.pi,
            max=2 * math.pi, description="initial heading of canopy and payload"),
        Var("start_trimmed", "parameter", type="Boolean", start=True,
            description="start in the trimmed glide or turn for the start values of delta_a, delta_s "
                        "and rho (else: level attitude at the start velocity, a release)"),
        Var("V0", "parameter", start=12.0, unit="m/s", min=0.0, max=100.0,
            description="initial airspeed along the heading when start_trimmed is false"),
        Var("n_substeps", "parameter", type="Integer", start=1, min=1, max=1000,
            description="RK4 sub-steps per communication step, at least (more where the step "
                        "exceeds half the plant's RK4 stability limit)"),
        Var("vehicle_file", "parameter", type="String", start="",
            description="vehicle file (TOML); empty: the built-in 135 kg vehicle"),
    ]
    # the inputs in the model's order, each with its range (the plant's u)
    starts = {"rho": 1.225}
    meaning = {"delta_a": "asymmetric brake command d/c, positive = right brake (the brake "
                          "actuator drives delta_a_actual to it)",
               "delta_s": "symmetric brake, 0 none .. 1 full",
               "wind_n": "wind (velocity of the air mass) at the vehicle, north",
               "wind_e": "wind at the vehicle, east", "wind_d": "wind at the vehicle, down",
               "rho": "air density at the vehicle"}
    for name, unit in zip(INPUT_NAMES, INPUT_UNITS):
        lo, hi = INPUT_RANGES[name]
        v.append(Var(name, "input", start=starts.get(name, 0.0), unit=unit, min=lo, max=hi,
                     description=meaning[name]))
    for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS):
        v.append(Var(name, "output", start=0.0, unit=unit, display_unit=_angle(unit), description=desc))
    v += [
        Var("alpha_p", "output", unit="rad", display_unit="deg", description="canopy angle of attack"),
        Var("beta_p", "output", unit="rad", display_unit="deg", description="canopy sideslip angle"),
        Var("V_a", "output", unit="m/s", description="canopy airspeed"),
        Var("gamma", "output", unit="rad", display_unit="deg",
            description="glide angle of the joint C, positive descending"),
        Var("ground_speed", "output", unit="m/s", description="horizontal speed of the joint C over ground"),
        Var("F_c_n", "output", unit="N", description="joint force of the payload on the canopy, north"),
        Var("F_c_e", "output", unit="N", description="joint force of the payload on the canopy, east"),
        Var("F_c_d", "output", unit="N", description="joint force of the payload on the canopy, down"),
        # the brake actuator, declared last so that the other variables keep their value references
        Var("brake_time_constant", "parameter", start=0.0, unit="s", min=0.0, max=BRAKE_TIME_CONSTANT_MAX,
            description="first-order lag of the brake actuator between the command delta_a and "
                        "delta_a_actual; 0: no lag"),
        Var("brake_rate_max", "parameter", start=0.0, unit="1/s", min=0.0, max=BRAKE_RATE_MAX_MAX,
            description="rate limit of the brake actuator on delta_a_actual; 0: no limit"),
        Var("brake_dead_band", "parameter", start=0.0, unit="1", min=0.0, max=DELTA_A_MAX,
            description="dead band of the brake actuator: a command within it of delta_a_actual does "
                        "not move the brake; 0: none"),
        Var("delta_a_actual", "output", unit="1", min=-DELTA_A_MAX, max=DELTA_A_MAX,
            description="asymmetric brake the canopy flies with, the brake actuator's position (the "
                        "command delta_a without a lag, rate limit or dead band)"),
    ]
    return tuple(v)


# Brake actuator parameter bounds (generous: a lag of minutes or a rate of 1000 per second is
# no actuator and a pass-through respectively).
BRAKE_TIME_CONSTANT_MAX = 100.0     # s
BRAKE_RATE_MAX_MAX = 1000.0         # 1/s
_BRAKE_PARAMETERS = (("brake_time_constant", " s", "0: no lag"),
                     ("brake_rate_max", " 1/s", "0: no limit"),
                     ("brake_dead_band", "", "0: none"))


class ParafoilComponent(Component):
    """The 9-DOF parafoil-payload plant (models.dynamics) integrated by RK4.

    Each step takes at least ``n_substeps`` RK4 sub-steps, more where a sub-step would leave
    RK4's stability region at the plant's fastest mode (`integrators.SubstepGuard`); a step
    needing more than its cap is refused naming the largest step accepted.

    Brake actuator (`actuators.BrakeActuator`: travel +-0.24, dead band, first-order lag, rate
    limit). The input delta_a is the command, held over the communication step; the
    actuator's position delta_a_actual is what the aerodynamics get. Parameters
    brake_time_constant [s], brake_rate_max [1/s], brake_dead_band; 0 is "none" for each
    (FMI Reals hold no infinity, so a rate limit of 0 encodes "no limit"). Within a step the
    position is the actuator's exact response to the held command from its position at the
    start of the step, evaluated at each RK4 stage's time (the start, middle and end of each
    sub-step), so it changes within the step and the end of the step lands where one
    `BrakeActuator.step` over the whole step lands, whatever the number of sub-steps. With
    all three parameters 0 the actuator is a pass-through (delta_a_actual = delta_a) and the
    step is the plain RK4 step with the inputs held, as without an actuator. The trimmed (or
    untrimmed) start puts the actuator on the commanded position. Its position is part of
    `get_state()`.
    """

    MODEL_NAME = "Parafoil9DOF"
    VARIABLES = _plant_variables()
    INPUTS = tuple(v.name for v in VARIABLES if v.causality == "input")     # dynamics.INPUT_NAMES
    DERIVED = ("alpha_p", "beta_p", "V_a", "gamma", "ground_speed", "F_c_n", "F_c_e", "F_c_d")

    def __init__(self, values: dict | None = None):
        super().__init__(values)
        from .dynamics import STATE_NAMES, joint_outputs
        from .integrators import SubstepGuard, integrate_step, rk4_step_staged
        self.state_names = STATE_NAMES
        self.x: list[float] = [0.0] * len(STATE_NAMES)
        self.params = None
        self.substep_guard = SubstepGuard()
        # bound once: an import inside the per-step methods costs a lookup every call
        self._integrate, self._rk4_staged, self._joint_outputs = integrate_step, rk4_step_staged, joint_outputs
        self._derived_valid = False
        self.brake = None           # actuators.BrakeActuator, from initialize

    def brake_config(self, values: dict | None = None):
        """The brake actuator's `actuators.BrakeActuatorConfig` of the parameters (0: none);
        raises ModelInputError naming a parameter that is not a number in its declared range."""
        from .actuators import BrakeActuatorConfig
        val = self.values if values is None else values
        got = {}
        for name, unit, none in _BRAKE_PARAMETERS:
            v, var = val[name], self._vars[name]
            if not (isinstance(v, (int, float)) and var.min <= v <= var.max):
                raise ModelInputError(f"{self.MODEL_NAME}: parameter {name} = {v!r}{unit}; expected a "
                                      f"number in [{var.min:g}, {var.max:g}]{unit} ({none})")
            got[name] = float(v)
        rate = got["brake_rate_max"]
        return BrakeActuatorConfig(time_constant=got["brake_time_constant"],
                                   rate_max=math.inf if rate == 0.0 else rate,
                                   dead_band=got["brake_dead_band"])

    def initialize(self, t0: float = 0.0):
        from .actuators import BrakeActuator
        from .dynamics import check_state, model_params
        from .trim import trim
        val = self.values
        brake_config = self.brake_config()
        vehicle = _vehicle(self.file_parameter("vehicle_file"), val["mu"])
        self.params = model_params(vehicle)
        u = self.check_inputs(t0)
        da, ds, wn, we, wd, rho = u
        self.brake = BrakeActuator(brake_config, da)        # on the commanded position
        if val["start_trimmed"]:
            tr = trim(da, ds, vehicle=vehicle, rho=rho)
            x = tr.state_list(val["x0_n"], val["y0_e"], val["h0"], val["psi0"])
        else:
            psi = val["psi0"]
            x = [val["x0_n"], val["y0_e"], val["h0"], 0.0, 0.0, psi, 0.0, 0.0, psi,
                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, val["V0"] * math.cos(psi), val["V0"] * math.sin(psi), 0.0]
        # the trim is air-relative: in a wind the joint moves with the air mass as well
        x[15] += wn
        x[16] += we
        x[17] += wd
        self.x = check_state(x, f"{self.MODEL_NAME} initial state")
        self.substep_guard.estimate(self.x, u, self.params)
        self._publish()
        super().initialize(t0)

    def _publish(self):
        val, x, names = self.values, self.x, self.state_names
        for i in range(len(names)):         # compiled: cheaper than an update from zip
            val[names[i]] = x[i]
        val["delta_a_actual"] = self.brake.delta_a
        self._derived_valid = False

    def derived(self) -> dict:
        """alpha_p, beta_p, V_a, gamma, ground speed and joint force at the current state (with
        the brake actuator's position; a pass-through's is the command)."""
        val = self.values
        u = [val[n] for n in self.INPUTS]
        if not self.brake.passthrough:
            u[0] = self.brake.delta_a
        alpha, beta, V, fn, fe, fd = self._joint_outputs(self.x, u, self.params)
        un, ve, wd = self.x[15], self.x[16], self.x[17]
        gs = math.hypot(un, ve)
        return {"alpha_p": alpha, "beta_p": beta, "V_a": V, "gamma": math.atan2(wd, gs), "ground_speed": gs,
                "F_c_n": fn, "F_c_e": fe, "F_c_d": fd}

    def set(self, name: str, value):
        super().set(name, value)
        self._derived_valid = False     # the derived outputs depend on the inputs

    def output_reader(self, names):
        read = super().output_reader(names)
        if not set(names) & set(self.DERIVED):
            return read

        def read_derived():
            if self.initialized and not self._derived_valid:
                self.values.update(self.derived())
                self._derived_valid = True
            return read()
        return read_derived

    def get(self, name: str):
        if name in self.DERIVED and not self._derived_valid:
            if not self.initialized:
                return self.values[name]
            self.values.update(self.derived())
            self._derived_valid = True
        return self.values[name]

    def do_step(self, t: float, h: float):
        u = self._check_inputs(self.values, t)      # every input has a range: u, in INPUTS order
        x, params, brake = self.x, self.params, self.brake
        if brake.passthrough:
            n = self.substep_guard.substeps(x, u, params, h, self.values["n_substeps"])
            self.x = self._integrate(x, u, params, t, h, n)
            brake.follow(u[0])                      # the command, within the travel already
        else:
            self.x = self._integrate_with_brake(x, u, t, h)
            brake.step(u[0], h)
        self.time = t + h
        self._publish()

    def _integrate_with_brake(self, x, u, t: float, h: float) -> list:
        """The RK4 sub-steps of a step with the brake actuator's position at each stage's time
        (class docstring); the actuator itself is not moved."""
        rk4_step_staged = self._rk4_staged
        params, brake, cmd = self.params, self.brake, u[0]
        rest = list(u[1:])
        u_start = [brake.delta_a] + rest
        n = self.substep_guard.substeps(x, u_start, params, h, self.values["n_substeps"])
        dt = h / n
        xs = x if type(x) is list else list(map(float, x))
        u0 = u_start
        for k in range(n):
            um = [brake.position_after(cmd, (k + 0.5) * dt)] + rest
            u1 = [brake.position_after(cmd, h if k == n - 1 else (k + 1) * dt)] + rest
            xs = rk4_step_staged(xs, u0, um, u1, params, t + k * dt, dt)
            u0 = u1
        if not finite(xs):
            raise ModelInputError(f"the state became non-finite during the step at t = {t:.6g} s "
                                  f"(h = {h} s, {n} sub-steps): the flight left the model's domain")
        return xs

    def get_state(self) -> dict:
        s = super().get_state()
        s["x"] = list(self.x)
        s["substep_guard"] = self.substep_guard.get_state()
        s["brake"] = self.brake.get_state() if self.brake is not None else None
        return s

    def set_state(self, state: dict):
        from .integrators import SubstepGuard
        x = state.get("x") if isinstance(state, dict) else None
        if (not isinstance(x, list) or len(x) != len(self.state_names)
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in x)):
            raise ModelInputError(f"{self.MODEL_NAME}: the state's x is not a list of "
                                  f"{len(self.state_names)} finite numbers")
        from .actuators import BrakeActuator
        guard = SubstepGuard()
        guard.set_state(state.get("substep_guard"))
        parsed = self._parse_state(state)
        if parsed[2] and self.params is None:
            raise ModelInputError(f"{self.MODEL_NAME}: cannot restore an initialized state into an "
                                  f"instance that was never initialized")
        b = state.get("brake")
        if b is None:
            if parsed[2]:
                raise ModelInputError(f"{self.MODEL_NAME}: the state has no brake actuator state")
            brake = None
        else:
            brake = BrakeActuator(self.brake_config(parsed[0]))
            brake.set_state(b)          # checks before it changes anything
        self._commit(parsed)
        self.x = [float(v) for v in x]
        self.substep_guard = guard
        self.brake = brake
        if brake is not None:
            self._publish()
        else:
            for name, value in zip(self.state_names, self.x):
                self.values[name] = value
            self._derived_valid = False


# ==========================================================================================
# WindAtmosphere
# ==========================================================================================

def _wind_variables():
    from .atmosphere import Z_MAX
    from .wind import PROFILE_NAMES, TURBULENCE_LEVELS
    return (
        Var("profile", "parameter", type="String", start="calm", choices=PROFILE_NAMES,
            description="mean wind profile: " + ", ".join(PROFILE_NAMES)),
        Var("wind_speed", "parameter", start=0.0, unit="m/s", min=0.0, max=100.0,
            description="reference speed: the speed of 'constant', W20 (speed at 6.096 m) of 'log'"),
        Var("wind_from", "parameter", start=0.0, unit="rad", display_unit="deg", min=-2 * math.pi,
            max=2 * math.pi, description="direction the wind blows from, clockwise from north"),
        Var("z0", "parameter", start=0.0457, unit="m", min=1e-4, max=10.0,
            description="surface roughness length of the 'log' profile (0.15 ft terminal phases)"),
        Var("table_file", "parameter", type="String", start="",
            description="CSV wind table (height_m, speed_m_s, from_deg) for profile 'table'"),
        Var("field_elevation", "parameter", start=0.0, unit="m", min=0.0, max=FIELD_ELEVATION_MAX,
            description="height of the ground above sea level"),
        Var("dT", "parameter", start=0.0, unit="K", min=-100.0, max=100.0,
            description="temperature offset of a non-standard day"),
        Var("turbulence", "parameter", type="String", start="none", choices=TURBULENCE_LEVELS,
            description="Dryden turbulence level: " + ", ".join(TURBULENCE_LEVELS)),
        Var("seed", "parameter", type="Integer", start=0, min=0, max=2 ** 31 - 1,
            description="seed of the turbulence random generator"),
        Var("airspeed", "parameter", start=13.0, unit="m/s", min=0.1, max=200.0,
            description="nominal airspeed seen by the turbulence filters"),
        Var("x_n", "input", start=0.0, unit="m", description="position of the vehicle, north"),
        Var("y_e", "input", start=0.0, unit="m", description="position of the vehicle, east"),
        Var("h", "input", start=1000.0, unit="m", min=0.0, max=Z_MAX - FIELD_ELEVATION_MAX,
            description="height of the vehicle above the ground"),
        Var("wind_n", "output", unit="m/s", description="velocity of the air mass, north"),
        Var("wind_e", "output", unit="m/s", description="velocity of the air mass, east"),
        Var("wind_d", "output", unit="m/s", description="velocity of the air mass, down"),
        Var("rho", "output", start=1.225, unit="kg/m3", description="air density"),
        Var("T", "output", start=288.15, unit="K", description="air temperature"),
        Var("p", "output", start=101325.0, unit="Pa", description="air pressure"),
    )


class WindComponent(Component):
    """Wind and atmosphere at the vehicle (models.wind, models.atmosphere)."""

    MODEL_NAME = "WindAtmosphere"
    VARIABLES = _DeclaredOnFirstUse(_wind_variables)   # a tuple of Var, like the others'

    def __init__(self, values: dict | None = None):
        super().__init__(values)
        self.field = None

    def config(self, values: dict | None = None):
        from .wind import WindConfig
        val = self.values if values is None else values
        profile = val["profile"].strip()
        p = profile.lower()
        kw = dict(profile=profile, field_elevation=val["field_elevation"], dT=val["dT"],
                  turbulence=val["turbulence"].strip() or "none", seed=val["seed"],
                  airspeed=val["airspeed"])
        if p in ("constant", "log"):
            kw["wind_speed"] = val["wind_speed"]
        if p not in ("calm", "table"):
            kw["wind_from"] = val["wind_from"]
        if p == "log":
            kw["z0"] = val["z0"]
        if p == "table":
            kw["table_file"] = val["table_file"]
        return WindConfig(**kw)

    def initialize(self, t0: float = 0.0):
        from .wind import WindField
        self.check_inputs(t0)
        self.field = WindField(self.config())
        self.field.reset(t0=t0)
        self._publish(*self.field.current_wind(self.values["x_n"], self.values["y_e"], self.values["h"]))
        super().initialize(t0)

    def _publish(self, wn, we, wd):
        val = self.values
        air = self.field.air_data_checked(val["h"])      # h within its declared range
        val["wind_n"], val["wind_e"], val["wind_d"] = wn, we, wd
        val["rho"], val["T"], val["p"] = air.rho, air.T, air.p

    def do_step(self, t: float, h: float):
        val = self.values
        self._check_inputs(val, t)
        w = self.field.step(t, h, val["x_n"], val["y_e"], val["h"])
        self.time = t + h
        self._publish(*w)

    def get_state(self) -> dict:
        s = super().get_state()
        s["field"] = self.field.get_state() if self.field is not None else None
        return s

    def set_state(self, state: dict):
        parsed = self._parse_state(state)
        f = state.get("field")
        if f is not None:
            field = self.field
            if field is None:
                from .wind import WindField
                field = WindField(self.config(parsed[0]))
            field.set_state(f)          # checks everything before it changes anything
            self.field = field
        self._commit(parsed)


# ==========================================================================================
# NDIController
# ==========================================================================================

def _controller_variables():
    from .dynamics import DELTA_A_MAX, INPUT_RANGES, STATE_DESCRIPTIONS, STATE_NAMES, STATE_UNITS
    from .landing_site import PLOT_DEPTH, RUNWAY_WIDTH
    v = [
        # omega_psi < omega_r (models.controller.NDIConfig): each end of either range has
        # values of the other that fit it; 0 = the onboard vehicle's design value
        Var("omega_r", "parameter", start=0.0, unit="rad/s", min=0.0, max=1e3,
            description="inner (yaw-rate) loop bandwidth, above omega_psi; 0: the onboard vehicle's "
                        "design (a parafoil: the seed's 5 rad/s; a parawing: its reel rate over its travel)"),
        Var("omega_psi", "parameter", start=0.0, unit="rad/s", min=0.0, max=500.0,
            description="outer (heading) loop bandwidth, below omega_r; 0: the onboard vehicle's design "
                        "(a parafoil: the seed's 2 rad/s; a parawing: 0.4 times its design omega_r)"),
        Var("omega_d", "parameter", start=40.0, unit="rad/s", min=0.0, max=1e3,
            description="bandwidth of the yaw-acceleration disturbance observer that makes the inner "
                        "loop robust to onboard-model errors; 0: the seed's law exactly"),
        Var("delta_a_max", "parameter", start=DELTA_A_MAX, unit="1", min=1e-3, max=DELTA_A_MAX,
            description="brake saturation |delta_a| <= delta_a_max"),
        Var("singular_threshold", "parameter", start=0.01, unit="1", min=1e-6, max=0.999,
            description="fraction of the nominal control effectiveness below which the inversion "
                        "is declared singular (proportional fallback)"),
        Var("onboard_vehicle_file", "parameter", type="String", start="",
            description="the controller's onboard vehicle file (TOML); empty: the built-in vehicle"),
        Var("onboard_mu", "parameter", start=9.0 * DEG, unit="rad", display_unit="deg", min=-0.5,
            max=0.5, description="rigging angle of the onboard model"),
        Var("onboard_Cn_da_scale", "parameter", start=1.0, unit="1", min=0.01, max=100.0,
            description="factor on the onboard model's Cn_da (model mismatch studies)"),
        Var("onboard_Cl_da_scale", "parameter", start=1.0, unit="1", min=0.01, max=100.0,
            description="factor on the onboard model's Cl_da (model mismatch studies)"),
        Var("target_n", "parameter", start=0.0, unit="m", description="landing target, north"),
        Var("target_e", "parameter", start=0.0, unit="m", description="landing target, east"),
        Var("touchdown_height", "parameter", start=9.1, unit="m", min=0.0, max=1e4,
            description="height at which the landing ends (9.1 m in the NASA study)"),
        Var("loiter_radius", "parameter", start=60.0, unit="m", min=1.0, max=1e4,
            description="radius of the orbit that loses excess height near the target"),
        Var("height_margin", "parameter", start=0.0, unit="m", min=0.0, max=1e4,
            description="height planned above the final glide cone, absorbed by S-turns"),
        Var("landing_site", "parameter", type="String", start="none", choices=("none", "study"),
            description="the landing area whose obstacles the guidance avoids: none, or study (the NASA "
                        "study's grassy triangle between three runways with its three alternate plots, "
                        "its incentre on the target; models.landing_site)"),
        Var("site_orientation", "parameter", start=0.0, unit="rad", display_unit="deg", min=-2 * math.pi,
            max=2 * math.pi, description="azimuth of the landing site's 750 ft side, clockwise from north"),
        Var("site_runway_width", "parameter", start=RUNWAY_WIDTH, unit="m", min=1.0, max=500.0,
            description="width of the site's runways (the obstacles)"),
        Var("site_plot_depth", "parameter", start=PLOT_DEPTH, unit="m", min=1.0, max=5000.0,
            description="depth of the site's alternate plots across the runways"),
        Var("calibrate_guidance", "parameter", type="Boolean", start=False,
            description="fit the landing pattern's glide and U-turn figures to the onboard model at "
                        "initialization (about 0.7 s); false: the documented defaults, measured on "
                        "the built-in vehicle"),
        Var("mode", "input", type="Integer", start=2, min=0, max=3,
            description="0 open loop (delta_a_open), 1 yaw-rate command, 2 heading command, 3 guidance"),
        Var("delta_a_open", "input", start=0.0, unit="1", min=-DELTA_A_MAX, max=DELTA_A_MAX,
            description="asymmetric brake passed through in open-loop mode 0"),
        Var("r_cmd", "input", start=0.0, unit="rad/s", display_unit="deg/s", min=-10.0, max=10.0,
            description="canopy yaw-rate command (mode 1)"),
        Var("psi_cmd", "input", start=0.0, unit="rad", display_unit="deg", min=-100.0, max=100.0,
            description="canopy heading command (mode 2)"),
        Var("delta_s", "input", start=0.0, unit="1", min=INPUT_RANGES["delta_s"][0],
            max=INPUT_RANGES["delta_s"][1], description="symmetric brake the plant flies with"),
    ]
    for name, unit, desc in zip(STATE_NAMES, STATE_UNITS, STATE_DESCRIPTIONS):
        v.append(Var(name, "input", start=1000.0 if name == "h" else 0.0, unit=unit,
                     display_unit=_angle(unit), description="measured " + desc))
    v += [
        Var("wind_n", "input", start=0.0, unit="m/s", min=INPUT_RANGES["wind_n"][0],
            max=INPUT_RANGES["wind_n"][1], description="wind estimate, north"),
        Var("wind_e", "input", start=0.0, unit="m/s", min=INPUT_RANGES["wind_e"][0],
            max=INPUT_RANGES["wind_e"][1], description="wind estimate, east"),
        Var("wind_d", "input", start=0.0, unit="m/s", min=INPUT_RANGES["wind_d"][0],
            max=INPUT_RANGES["wind_d"][1], description="wind estimate, down"),
        Var("rho", "input", start=1.225, unit="kg/m3", min=INPUT_RANGES["rho"][0],
            max=INPUT_RANGES["rho"][1], description="air density estimate"),
        Var("delta_a", "output", unit="1", min=-DELTA_A_MAX, max=DELTA_A_MAX,
            description="asymmetric brake command, positive = right brake"),
        Var("r_cmd_used", "output", unit="rad/s", display_unit="deg/s",
            description="yaw-rate command of the inner loop"),
        Var("psi_cmd_used", "output", unit="rad", display_unit="deg",
            description="heading command of the outer loop (from psi_cmd or the guidance)"),
        Var("r_p_dot_desired", "output", unit="rad/s2", description="desired canopy yaw acceleration"),
        Var("d_hat", "output", unit="rad/s2",
            description="disturbance observer's estimate of the yaw acceleration the onboard model "
                        "misses (plant minus model); 0 with omega_d = 0"),
        Var("saturated", "output", unit="1", description="1 when the brake command is clipped, else 0"),
        Var("singular", "output", unit="1",
            description="1 when the inversion is near-singular and the proportional fallback acts, else 0"),
        Var("guidance_phase", "output", start=-1.0, unit="1",
            description="landing guidance phase number (models.guidance.Phase: 0 homing, ...), "
                        "-1 outside mode 3"),
        Var("distance_to_target", "output", unit="m", description="horizontal distance to the target"),
    ]
    return tuple(v)


def load_onboard_vehicle(path: str, mu: float, cn_scale: float, cl_scale: float):
    """The controller's onboard vehicle of a file, told apart by its content: a parafoil file
    (tables ``canopy`` and ``joint``: rigged at mu, Cn_da and Cl_da scaled) or a parawing file
    (tables ``wing`` and ``controls``: Cn_dL and Cl_dL scaled; the rigging angle does not apply).
    Empty: the built-in parafoil."""
    from .errors import VehicleFileError
    from .vehicle import default_vehicle, read_vehicle_document, vehicle_from_dict
    if not path:
        return default_vehicle().with_rigging(mu).scaled(Cn_da=cn_scale, Cl_da=cl_scale)
    doc = read_vehicle_document(path)
    if "wing" in doc and "controls" in doc:
        from .parawing import parawing_from_dict
        from .parawing_control import scaled
        try:
            v = parawing_from_dict(doc)
        except VehicleFileError as exc:
            raise VehicleFileError(f"{path}: {exc}") from None
        return scaled(v, Cn_dL=cn_scale, Cl_dL=cl_scale)
    if "canopy" in doc and "joint" in doc:
        try:
            v = vehicle_from_dict(doc)
        except VehicleFileError as exc:
            raise VehicleFileError(f"{path}: {exc}") from None
        return v.with_rigging(mu).scaled(Cn_da=cn_scale, Cl_da=cl_scale)
    raise VehicleFileError(f"onboard_vehicle_file = {path!r} is neither a parafoil vehicle file (tables "
                           f"[canopy] and [joint]) nor a parawing vehicle file (tables [wing] and [controls]); "
                           f"its top-level tables are {sorted(doc)}")


class ControllerComponent(Component):
    """The NDI controller (models.controller) with the landing guidance (models.guidance).

    The command is computed in `do_step(t, h)` from the inputs at t and held over the
    step (zero-order hold), as a sampled controller does.

    The onboard vehicle file is a parafoil's or a parawing's (`load_onboard_vehicle`). With a
    parawing, delta_a is Delta_L/l_k clipped to the vehicle's travel delta_L_max (within
    delta_a_max), and the controller limits it to the rate of the vehicle's tip-line reels.
    omega_r or omega_psi = 0 (their start values) takes that loop's bandwidth from the onboard
    vehicle's design (`design_config` of its onboard model: the seed's 5 and 2 rad/s for a
    parafoil, the reel-limited design of `parawing_control.ParawingOnboard` for a parawing);
    any other value is used as given. onboard_Cn_da_scale and onboard_Cl_da_scale scale the
    parawing's Cn_dL and Cl_dL; onboard_mu does not apply to it.
    """

    MODEL_NAME = "NDIController"
    VARIABLES = _controller_variables()

    def __init__(self, values: dict | None = None):
        super().__init__(values)
        from .dynamics import STATE_NAMES
        self.state_names = STATE_NAMES
        self._state_getter = itemgetter(*STATE_NAMES)
        self._i_theta = STATE_NAMES.index("theta_p")
        from .controller import check_pitch, parse_mode
        self._check_pitch, self._parse_mode = check_pitch, parse_mode
        self.ctrl = None

    def initialize(self, t0: float = 0.0):
        from .controller import NDIController
        from .guidance import LandingConfig, LandingGuidance
        val = self.values
        self.check_inputs(t0)
        from .controller import onboard_model
        vehicle = load_onboard_vehicle(self.file_parameter("onboard_vehicle_file"), val["onboard_mu"],
                                   val["onboard_Cn_da_scale"], val["onboard_Cl_da_scale"])
        onboard = onboard_model(vehicle)
        # 0: that loop's bandwidth from the onboard vehicle's own design
        gains = {k: val[k] for k in ("omega_r", "omega_psi") if val[k] != 0.0}
        config = onboard.design_config(delta_a_max=min(val["delta_a_max"], onboard.delta_max),
                                       singular_threshold=val["singular_threshold"], omega_d=val["omega_d"],
                                       **gains)
        settings = dict(target_n=val["target_n"], target_e=val["target_e"],
                        touchdown_height=val["touchdown_height"], loiter_radius=val["loiter_radius"],
                        height_margin=val["height_margin"])
        if val["calibrate_guidance"]:
            settings.pop("loiter_radius")
            landing = LandingConfig.calibrated(vehicle, config, **settings)
        else:
            landing = LandingConfig(**settings)
        site = None
        if val["landing_site"].strip().lower() == "study":
            from .landing_site import LandingSite
            site = LandingSite(val["target_n"], val["target_e"], orientation=val["site_orientation"],
                               runway_width=val["site_runway_width"], plot_depth=val["site_plot_depth"])
        self.ctrl = NDIController(config, onboard, guidance=LandingGuidance(landing, site=site))
        # before the first step only the open-loop command is known
        da = val["delta_a_open"] if val["mode"] == 0 else 0.0
        val["delta_a"] = max(-self.ctrl.delta_max, min(self.ctrl.delta_max, da))
        val["distance_to_target"] = math.hypot(val["x_n"] - val["target_n"], val["y_e"] - val["target_e"])
        super().initialize(t0)

    def do_step(self, t: float, h: float):
        val = self.values
        self._check_inputs(val, t)
        x = list(self._state_getter(val))
        # the input check covers what `command` checks but the pitch: the checked entry point
        self._check_pitch(x[self._i_theta])
        u = [0.0, val["delta_s"], val["wind_n"], val["wind_e"], val["wind_d"], val["rho"]]
        if not 0.0 <= h < math.inf:
            raise ModelInputError(f"{self.MODEL_NAME}: step h = {h!r} s; expected a finite time >= 0")
        out = self.ctrl.command_checked(x, u, self._parse_mode(val["mode"]), val["delta_a_open"], val["r_cmd"],
                                        val["psi_cmd"], 0.0, h)
        val["delta_a"] = out.delta_a
        val["r_cmd_used"] = out.r_cmd
        val["psi_cmd_used"] = out.psi_cmd
        val["r_p_dot_desired"] = out.r_p_dot_desired
        val["d_hat"] = out.d_hat
        val["saturated"] = 1.0 if out.saturated else 0.0
        val["singular"] = 1.0 if out.singular else 0.0
        g = out.guidance
        val["guidance_phase"] = float(g.phase) if g is not None else -1.0
        val["distance_to_target"] = (g.distance_to_target if g is not None else
                                     math.hypot(x[0] - val["target_n"], x[1] - val["target_e"]))
        self.time = t + h

    def get_state(self) -> dict:
        s = super().get_state()
        s["controller"] = self.ctrl.get_state() if self.ctrl is not None else None
        return s

    def set_state(self, state: dict):
        c = state.get("controller") if isinstance(state, dict) else None
        if c is not None and self.ctrl is None:
            raise ModelInputError(f"{self.MODEL_NAME}: cannot restore an initialized state into an "
                                  f"instance that was never initialized")
        parsed = self._parse_state(state)
        if c is not None:
            self.ctrl.set_state(c)      # checks everything before it changes anything
        self._commit(parsed)
