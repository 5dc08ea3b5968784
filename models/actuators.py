"""Actuators between a command and a control line: a general model, the constant-rate reel,
the hand controller that drives the reels, and the asymmetric-brake winch.

`Actuator` is the one implementation of the arithmetic; the other classes are built on it.

General actuator (`Actuator`, `ActuatorConfig`). A position x (in the unit of the driven
quantity: metres of line, or a dimensionless brake deflection) follows a command u through

    c  = clip(u, lower, upper)                            travel limits
    x* = clip(x, c - dead_band, c + dead_band)            dead band on the position error
    x' = clip((x* - x) / tau, -rate_max, rate_max)        first-order lag, then the rate limit
    x' = rate_max * sign(x* - x) until x = x*             tau = 0: constant-rate drive
    x  = x*                                               tau = 0 and no rate limit: pass-through

Dead band: a command within dead_band of the current position (|c - x| <= dead_band) does
not move the actuator; a command further away moves it until the command is dead_band away,
i.e. to the nearer edge of the band [c - dead_band, c + dead_band] (a servo that is not
driven while its error is inside the band). The position never crosses that edge, so with
the command held x* is constant over a step.

Order of the lag and the rate limit: the lag gives the demanded rate (x* - x)/tau, the rate
limit bounds it. With x* held the solution is closed-form: a ramp at rate_max while
|x* - x| > rate_max * tau, then the lag's exponential x* - (x* - x1) exp(-(t - t1)/tau).
`Actuator.step(cmd, h)` evaluates it, so a step is exact for any h whenever the command is
held over the step (zero-order hold): one step of 2 h lands where two steps of h land, up
to rounding. It differs from the scheme "lag's exponential over h, then the change clipped
to rate_max * h" only in the step in which the ramp ends (the scheme is then step-size
dependent); for the lag alone or the rate limit alone the two are the same arithmetic.
A command that varies within a step is seen as its sampled value only; that is where the
model stops being exact. A constant-rate drive (tau = 0) reaching its target within a step
lands on it: a remaining distance up to rate_max * h * (1 + ARRIVAL_ROUNDING) counts as
reached, which absorbs the rounding accumulated by summing ramp steps and never moves the
position by more than that allowance beyond rate_max * h.

Constant-rate reel (`ConstantRateReel`). A winch that reels a line in or out at a constant
rate, given as a fraction of a reference length per second (the study's keel length l_k:
reels at 0.02 l_k per second for lateral control, 0.01 l_k per second for trim), towards
the commanded line position, and stops on it. Positions are changes in line length [m].

Hand controller (`HandController`). The study's pilot input device: "a single-axis hand
controller with a dead band that was 25 percent of maximum deflection in roll".
"Depressing the trigger and deflecting the control stick activated constant-rate reels to
drive the right and left wing-tip lines differentially. When the controller was returned
to the neutral position with the trigger depressed, the control lines remained at their
given position. The control lines could be returned to the trim position by releasing the
trigger with the control stick in any position." A four-position thumb switch commands
the lateral trim (wing-tip-line reels) and the longitudinal trim (rear-keel-line reel),
"at 0.01 l_k sec^-1". The outputs use the study's symbols: delta_L_C lateral control input,
delta_L_T lateral trim input, delta_L = delta_L_C + delta_L_T (differential deflection of
the right and left wing-tip lines, positive for right roll: right tip line shortened, left
lengthened), delta_l longitudinal trim input (change in rear-keel-line length), all in
metres. Choices where the study is silent are listed in the class docstring.

Brake winch (`BrakeActuator`, `BrakeActuatorConfig`). The plant-side asymmetric-brake
actuator between the NDI controller's command delta_a and the canopy: travel limit
+-delta_a_max, dead band, first-order lag, rate limit; an `Actuator` with the brake's names.
The Parafoil9DOF plant (`components.ParafoilComponent`) flies with it.

Every input is checked: NaN, infinities where a finite value is needed, negative rates or
time constants, inverted travel limits and out-of-range restored states raise
ModelInputError naming the quantity, its value and what was expected. Standard library only
(the FMUs bundle this package).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import Mapping, NamedTuple

from .dynamics import DELTA_A_MAX
from .errors import ModelInputError, require_finite, require_range

ARRIVAL_ROUNDING = 1e-9     # relative allowance on rate_max * h for landing on a target (module docstring)

_INF = math.inf


def _advance(x: float, target: float, h: float, tau: float, rate: float) -> float:
    """Position after h [s] from x with the target held, for x' = clip((target - x)/tau, +-rate)
    (tau > 0) or the constant-rate drive (tau = 0); the module docstring's closed form.
    Arguments are validated by the caller; target may be +-inf for a drive that just runs."""
    if tau == 0.0 and rate == _INF:
        return target                                    # pass-through
    e = target - x
    if h == 0.0 or e == 0.0:
        return x
    a = abs(e)
    s = 1.0 if e > 0.0 else -1.0
    if tau == 0.0:
        d = rate * h
        return target if a <= d * (1.0 + ARRIVAL_ROUNDING) else x + s * d
    if rate == _INF or a <= rate * tau:
        return target + (x - target) * math.exp(-h / tau)   # the lag alone
    t_ramp = (a - rate * tau) / rate                     # time until |error| = rate * tau
    if h <= t_ramp:
        return x + s * rate * h
    return target - s * rate * tau * math.exp(-(h - t_ramp) / tau)


def _check_h(name: str, h) -> float:
    h = require_finite(f"{name} step h", h)
    if h < 0.0:
        raise ModelInputError(f"{name} step h = {h} s; expected a step >= 0")
    return h


def _check_number(name: str, value) -> float:
    """float(value) for a restored state entry; JSON true/false is refused."""
    if isinstance(value, bool):
        raise ModelInputError(f"{name} = {value!r}; expected a number")
    return require_finite(name, value)


def _number(name: str, value, what: str) -> float:
    """float(value), infinities allowed; raises ModelInputError for NaN, a bool or a non-number."""
    try:
        if isinstance(value, bool):
            raise TypeError
        v = float(value)
    except (TypeError, ValueError):
        raise ModelInputError(f"{name} = {value!r}; expected {what}") from None
    if v != v:
        raise ModelInputError(f"{name} = {v}; expected {what}")
    return v


def _check_state_keys(what: str, state, schema: str, keys: tuple) -> None:
    if not isinstance(state, Mapping):
        raise ModelInputError(f"{what} state = {state!r}; expected a mapping with schema {schema!r}")
    if state.get("schema") != schema:
        raise ModelInputError(f"{what} state: schema = {state.get('schema')!r}; expected {schema!r}")
    missing = [k for k in keys if k not in state]
    if missing:
        raise ModelInputError(f"{what} state: missing key(s) {', '.join(map(repr, missing))}; expected "
                              f"{', '.join(map(repr, ('schema',) + keys))}")
    extra = sorted(map(str, set(state) - set(keys) - {"schema"}))
    if extra:
        raise ModelInputError(f"{what} state: unknown key(s) {', '.join(map(repr, extra))}; expected "
                              f"{', '.join(map(repr, ('schema',) + keys))}")


# ----- general actuator ----------------------------------------------------------------

@dataclass(frozen=True)
class ActuatorConfig:
    """Parameters of an `Actuator` (module docstring for the model).

    lower, upper: travel limits, lower < upper, in the position's unit; -inf / inf for none.
    rate_max: rate limit > 0 [unit/s]; inf for none.
    time_constant: first-order lag tau >= 0 [s]; 0 for none.
    dead_band: half-width >= 0 of the dead band on the position error [unit]: a command
        within dead_band of the current position does not move it; 0 for none.
    """

    lower: float = -_INF
    upper: float = _INF
    rate_max: float = _INF
    time_constant: float = 0.0
    dead_band: float = 0.0

    def __post_init__(self):
        lo = _number("actuator lower", self.lower, "a travel limit (a number, -inf for none)")
        hi = _number("actuator upper", self.upper, "a travel limit (a number, inf for none)")
        if lo == _INF:
            raise ModelInputError(f"actuator lower = {lo}; expected a finite travel limit or -inf")
        if hi == -_INF:
            raise ModelInputError(f"actuator upper = {hi}; expected a finite travel limit or inf")
        if not lo < hi:
            raise ModelInputError(f"actuator travel limits lower = {lo}, upper = {hi}; expected lower < upper")
        r = _number("actuator rate_max", self.rate_max, "a rate > 0 per s (inf for no limit)")
        if r <= 0.0:
            raise ModelInputError(f"actuator rate_max = {r} per s; expected a rate > 0 (inf for no limit)")
        tau = require_finite("actuator time_constant", self.time_constant)
        if tau < 0.0:
            raise ModelInputError(f"actuator time_constant = {tau} s; expected >= 0 (0 for no lag)")
        db = require_finite("actuator dead_band", self.dead_band)
        if db < 0.0:
            raise ModelInputError(f"actuator dead_band = {db}; expected a half-width >= 0 (0 for none)")
        for name, v in (("lower", lo), ("upper", hi), ("rate_max", r), ("time_constant", tau),
                        ("dead_band", db)):
            object.__setattr__(self, name, v)

    def as_dict(self) -> dict:
        return asdict(self)


class Actuator:
    """Travel limits, dead band, first-order lag and rate limit on one position (module
    docstring); `step` is exact over a step with the command held.

    name, quantity: how error messages call the actuator and its position (e.g. "actuator",
    "delta_a" give "actuator delta_a_cmd = nan ..."). The whole state is the position.
    """

    SCHEMA = "actuator/1"

    def __init__(self, config: ActuatorConfig | None = None, position: float = 0.0, *,
                 name: str = "actuator", quantity: str = "position"):
        self.config = config if config is not None else ActuatorConfig()
        self.name = str(name)
        self.quantity = str(quantity)
        self._position = self._check_position(f"{self.name} {self.quantity}0", position)

    @property
    def position(self) -> float:
        return self._position

    def _check_position(self, label: str, value) -> float:
        c = self.config
        return require_range(label, _check_number(label, value), c.lower, c.upper)

    def target(self, cmd: float) -> float:
        """Where the command, held, takes the actuator from its present position: the command
        clipped to the travel, then the nearer edge of the dead band around it (or the present
        position when it is inside the band)."""
        c = self.config
        u = require_finite(f"{self.name} {self.quantity}_cmd", cmd)
        u = min(max(u, c.lower), c.upper)
        return min(max(self._position, u - c.dead_band), u + c.dead_band)

    def position_after(self, cmd: float, h: float) -> float:
        """The position h [s] from now with the command held (the closed form `step` uses);
        changes nothing."""
        h = _check_h(self.name, h)
        t = self.target(cmd)
        c = self.config
        return _advance(self._position, t, h, c.time_constant, c.rate_max)

    def step(self, cmd: float, h: float) -> float:
        """Advance by h [s] with the command held; returns the new position."""
        self._position = self.position_after(cmd, h)
        return self._position

    def get_state(self) -> dict:
        """JSON-serialisable state: {"schema", "position"}."""
        return {"schema": self.SCHEMA, "position": float(self._position)}

    def set_state(self, state: Mapping) -> None:
        """Restore a state from `get_state` (validated; raises ModelInputError, changing nothing)."""
        _check_state_keys(self.name, state, self.SCHEMA, ("position",))
        self._position = self._check_position(f"{self.name} state position", state["position"])


# ----- constant-rate reel --------------------------------------------------------------

class ConstantRateReel(Actuator):
    """A reel that moves its line at a constant rate towards the commanded position and stops
    on it (it lands on the target within the step that reaches it; no hunting around it).

    keel_length: reference length l_k [m] (the parawing's keel length when flat).
    rate: reel rate in reference lengths per second [1/s] (the study: 0.02 for the lateral
        control reels, 0.01 for the trim reels); the line speed is rate * keel_length [m/s].
    lower, upper: travel of the line-length change [m]; -inf / inf for none.
    position: initial line-length change [m].

    `step(cmd, h)` drives to the commanded position; `run(direction, h)` runs the reel in a
    direction (+1, -1, or 0 stopped) for h, stopping at a travel limit.
    """

    SCHEMA = "constant_rate_reel/1"

    def __init__(self, keel_length: float, rate: float = 0.02, *, lower: float = -_INF,
                 upper: float = _INF, position: float = 0.0, name: str = "reel",
                 quantity: str = "position"):
        lk = require_finite(f"{name} keel_length", keel_length)
        if lk <= 0.0:
            raise ModelInputError(f"{name} keel_length = {lk} m; expected a length > 0")
        r = require_finite(f"{name} rate", rate)
        if r <= 0.0:
            raise ModelInputError(f"{name} rate = {r} keel lengths per s; expected a rate > 0")
        super().__init__(ActuatorConfig(lower=lower, upper=upper, rate_max=r * lk), position,
                         name=name, quantity=quantity)
        self.keel_length = lk
        self.rate = r

    @property
    def speed(self) -> float:
        """Line speed while the reel runs [m/s]."""
        return self.config.rate_max

    def arrival_time(self, cmd: float) -> float:
        """Time [s] the reel takes from its present position to the commanded one (clipped to
        the travel): distance / speed."""
        return abs(self.target(cmd) - self._position) / self.speed

    def run(self, direction: int, h: float) -> float:
        """Run for h [s] in a direction (+1 lengthens the line-length change, -1 shortens it,
        0 stopped), stopping at a travel limit; returns the new position."""
        if isinstance(direction, bool) or direction not in (-1, 0, 1):
            raise ModelInputError(f"{self.name} run direction = {direction!r}; expected -1, 0 or +1")
        h = _check_h(self.name, h)
        if direction:
            end = self.config.upper if direction > 0 else self.config.lower
            self._position = _advance(self._position, end, h, 0.0, self.speed)
        return self._position


# ----- hand controller -----------------------------------------------------------------

class TrimSwitch(IntEnum):
    """Positions of the hand controller's four-position thumb switch (NEUTRAL: released)."""

    NEUTRAL = 0
    RIGHT = 1               # lateral trim delta_L_T increases (right roll)
    LEFT = 2                # lateral trim delta_L_T decreases
    KEEL_LINE_LONGER = 3    # longitudinal trim delta_l increases (rear keel line lengthened)
    KEEL_LINE_SHORTER = 4   # longitudinal trim delta_l decreases


def parse_trim_switch(position) -> TrimSwitch:
    """A TrimSwitch from itself, None (neutral), an int 0-4 or a name ('right', 'keel_line_longer')."""
    if position is None:
        return TrimSwitch.NEUTRAL
    if isinstance(position, TrimSwitch):
        return position
    if isinstance(position, str):
        key = position.strip().upper().replace("-", "_").replace(" ", "_")
        if key in TrimSwitch.__members__:
            return TrimSwitch[key]
    elif isinstance(position, int) and not isinstance(position, bool):
        try:
            return TrimSwitch(position)
        except ValueError:
            pass
    raise ModelInputError(f"trim switch = {position!r}; expected None or one of "
                          + ", ".join(f"{m.value} ({m.name.lower()})" for m in TrimSwitch))


class LineInputs(NamedTuple):
    """Line-length changes commanded through the hand controller [m] (the study's symbols)."""

    delta_L_C: float     # lateral control input
    delta_L_T: float     # lateral trim input
    delta_L: float       # delta_L_C + delta_L_T, positive for right roll
    delta_l: float       # longitudinal trim input (rear keel line)


class HandController:
    """The study's single-axis hand controller and the constant-rate reels it drives.

    keel_length: l_k [m]. control_rate: lateral control reels [l_k/s] (0.02). trim_rate: trim
    reels, lateral and longitudinal [l_k/s] (0.01). dead_band: stick dead band as a fraction
    of maximum deflection (0.25). control_limit: travel |delta_L_C| <= control_limit [m];
    lateral_trim_limit: |delta_L_T| <= lateral_trim_limit [m]; longitudinal_trim_limits:
    (lower, upper) of delta_l [m]; all unlimited by default (the study gives no travel).

    Per step, with the inputs held over h:
    - trigger depressed, stick outside the dead band: the control reels run at control_rate,
      delta_L_C increasing for a positive (right) deflection, decreasing for a negative one;
    - trigger depressed, stick inside the dead band: delta_L_C holds its position;
    - trigger released, stick in any position: delta_L_C returns to 0 (the lines back to
      the trim position delta_L = delta_L_T) and stops there;
    - thumb switch: the lateral trim reels (right/left) or the rear-keel-line reel (longer/
      shorter) run at trim_rate while the switch is held, and stop when it is released.

    Choices where the study is silent:
    - dead band: |stick| <= dead_band is inside, i.e. 25 % of maximum deflection on each
      side of neutral; outside it the reels run at their one constant rate whatever the
      deflection (the reels are constant-rate: the stick sets only the direction);
    - the stick without the trigger does nothing (the study activates the reels by
      "depressing the trigger and deflecting the control stick");
    - the return to trim runs the same control reels at control_rate (not a jump);
      depressing the trigger again during the return holds the lines where they are;
    - control and trim are separate inputs on separate travels and add up, delta_L =
      delta_L_C + delta_L_T; the thumb switch works with or without the trigger and a
      trigger release does not touch the trim inputs;
    - NEUTRAL is the switch released; its four positions are right, left, rear keel line
      longer, rear keel line shorter.
    """

    SCHEMA = "hand_controller/1"
    _KEYS = ("delta_L_C", "delta_L_T", "delta_l")

    def __init__(self, keel_length: float, *, control_rate: float = 0.02, trim_rate: float = 0.01,
                 dead_band: float = 0.25, control_limit: float = _INF, lateral_trim_limit: float = _INF,
                 longitudinal_trim_limits: tuple[float, float] = (-_INF, _INF)):
        db = require_finite("hand controller dead_band", dead_band)
        if not 0.0 <= db < 1.0:
            raise ModelInputError(f"hand controller dead_band = {db}; expected a fraction of maximum "
                                  f"deflection in [0, 1)")
        for name, lim in (("control_limit", control_limit), ("lateral_trim_limit", lateral_trim_limit)):
            v = _number(f"hand controller {name}", lim, "a travel > 0 in m (inf for none)")
            if not v > 0.0:
                raise ModelInputError(f"hand controller {name} = {v} m; expected a travel > 0 (inf for none)")
        try:
            lo, hi = longitudinal_trim_limits
        except (TypeError, ValueError):
            raise ModelInputError(f"hand controller longitudinal_trim_limits = {longitudinal_trim_limits!r}; "
                                  f"expected (lower, upper) in m") from None
        lo = _number("hand controller longitudinal_trim_limits lower", lo, "a number in m (-inf for none)")
        hi = _number("hand controller longitudinal_trim_limits upper", hi, "a number in m (inf for none)")
        if not (lo <= 0.0 <= hi and lo < hi):
            raise ModelInputError(f"hand controller longitudinal_trim_limits = ({lo}, {hi}) m; expected "
                                  f"lower <= 0 <= upper, lower < upper (0 is the trimmed rear keel line)")
        self.dead_band = db
        self.control_reel = ConstantRateReel(keel_length, control_rate, lower=-control_limit,
                                             upper=control_limit, name="lateral control reel",
                                             quantity="delta_L_C")
        self.lateral_trim_reel = ConstantRateReel(keel_length, trim_rate, lower=-lateral_trim_limit,
                                                  upper=lateral_trim_limit, name="lateral trim reel",
                                                  quantity="delta_L_T")
        self.longitudinal_trim_reel = ConstantRateReel(keel_length, trim_rate, lower=lo, upper=hi,
                                                       name="rear keel line reel", quantity="delta_l")

    @property
    def keel_length(self) -> float:
        return self.control_reel.keel_length

    def stick_direction(self, stick: float) -> int:
        """-1, 0 or +1: the stick's side, 0 inside the dead band (|stick| <= dead_band).
        Raises ModelInputError for a deflection outside [-1, 1] or not finite."""
        s = require_range("hand controller stick", stick, -1.0, 1.0)
        if abs(s) <= self.dead_band:
            return 0
        return 1 if s > 0.0 else -1

    @property
    def lines(self) -> LineInputs:
        """The present line inputs [m]."""
        c = self.control_reel.position
        t = self.lateral_trim_reel.position
        return LineInputs(c, t, c + t, self.longitudinal_trim_reel.position)

    def step(self, stick: float, trigger: bool, h: float, trim=TrimSwitch.NEUTRAL) -> LineInputs:
        """Advance by h [s] with the stick deflection (in [-1, 1], positive right), the trigger
        (True depressed) and the thumb switch (`TrimSwitch`, a name, or None) held; returns
        the line inputs at the end of the step. Checks every input before moving anything."""
        direction = self.stick_direction(stick)
        if isinstance(trigger, bool) or (isinstance(trigger, int) and trigger in (0, 1)):
            pressed = bool(trigger)
        else:
            raise ModelInputError(f"hand controller trigger = {trigger!r}; expected True (depressed) "
                                  f"or False (released)")
        sw = parse_trim_switch(trim)
        h = _check_h("hand controller", h)
        if not pressed:
            self.control_reel.step(0.0, h)           # back to the trim position
        elif direction:
            self.control_reel.run(direction, h)
        if sw is TrimSwitch.RIGHT:
            self.lateral_trim_reel.run(1, h)
        elif sw is TrimSwitch.LEFT:
            self.lateral_trim_reel.run(-1, h)
        elif sw is TrimSwitch.KEEL_LINE_LONGER:
            self.longitudinal_trim_reel.run(1, h)
        elif sw is TrimSwitch.KEEL_LINE_SHORTER:
            self.longitudinal_trim_reel.run(-1, h)
        return self.lines

    def get_state(self) -> dict:
        """JSON-serialisable state: {"schema", "delta_L_C", "delta_L_T", "delta_l"} [m]."""
        c, t, _, l_ = self.lines
        return {"schema": self.SCHEMA, "delta_L_C": float(c), "delta_L_T": float(t), "delta_l": float(l_)}

    def set_state(self, state: Mapping) -> None:
        """Restore a state from `get_state` (validated; raises ModelInputError, changing nothing)."""
        _check_state_keys("hand controller", state, self.SCHEMA, self._KEYS)
        reels = (self.control_reel, self.lateral_trim_reel, self.longitudinal_trim_reel)
        values = [r._check_position(f"hand controller state {k}", state[k]) for r, k in zip(reels, self._KEYS)]
        for r, v in zip(reels, values):
            r._position = v


# ----- plant-side brake actuator -------------------------------------------------------

@dataclass(frozen=True)
class BrakeActuatorConfig:
    """Brake winch model (plant side).

    time_constant: first-order lag [s]; 0 = none.
    rate_max: rate limit [1/s] on delta_a; inf = none (a winch run at a constant rate is
        this with time_constant 0; its value for this vehicle is a parameter).
    delta_a_max: travel limit, in (0, 0.24].
    dead_band: half-width >= 0 of the dead band on the position error (`Actuator`); 0 = none.
    """

    time_constant: float = 0.0
    rate_max: float = _INF
    delta_a_max: float = DELTA_A_MAX
    dead_band: float = 0.0

    def __post_init__(self):
        tau = require_finite("actuator time_constant", self.time_constant)
        if tau < 0.0:
            raise ModelInputError(f"actuator time_constant = {tau} s; expected >= 0 (0 = no lag)")
        r = float(self.rate_max)
        if r != r or r <= 0.0:
            raise ModelInputError(f"actuator rate_max = {self.rate_max!r} 1/s; expected > 0 (inf = no limit)")
        d = require_finite("actuator delta_a_max", self.delta_a_max)
        if not (0.0 < d <= DELTA_A_MAX):
            raise ModelInputError(f"actuator delta_a_max = {d} is outside (0, {DELTA_A_MAX}]")
        db = require_finite("actuator dead_band", self.dead_band)
        if db < 0.0:
            raise ModelInputError(f"actuator dead_band = {db}; expected a half-width >= 0 (0 = none)")

    @property
    def passthrough(self) -> bool:
        """True when the position is the command clipped to the travel (no lag, no rate limit,
        no dead band)."""
        return self.time_constant == 0.0 and self.rate_max == _INF and self.dead_band == 0.0

    def actuator_config(self) -> ActuatorConfig:
        """The general actuator's parameters: travel +-delta_a_max, the dead band."""
        return ActuatorConfig(lower=-float(self.delta_a_max), upper=float(self.delta_a_max),
                              rate_max=float(self.rate_max), time_constant=float(self.time_constant),
                              dead_band=float(self.dead_band))


class BrakeActuator:
    """Plant-side asymmetric-brake actuator: travel limit, dead band, first-order lag, rate limit.

    An `Actuator` (module docstring) on delta_a: over a step h with the command held, the
    command clipped to +-delta_a_max, then the rate-limited lag's exact response (the lag
    target + (pos - target) exp(-h/tau) while its rate is within rate_max, a ramp at
    rate_max before). The whole state is the position delta_a.
    """

    SCHEMA = "brake_actuator/1"

    def __init__(self, config: BrakeActuatorConfig | None = None, delta_a0: float = 0.0):
        self.config = config if config is not None else BrakeActuatorConfig()
        # the (frozen) configuration's, kept for the plant's per-step code
        self.passthrough = self.config.passthrough
        self._actuator = Actuator(self.config.actuator_config(), delta_a0, name="actuator", quantity="delta_a")

    @property
    def delta_a(self) -> float:
        return self._actuator.position

    @delta_a.setter
    def delta_a(self, value: float) -> None:
        self._actuator._position = self._actuator._check_position("actuator delta_a", value)

    def position_after(self, delta_a_cmd: float, h: float) -> float:
        """The position h [s] from now with the command held; changes nothing."""
        return self._actuator.position_after(delta_a_cmd, h)

    def follow(self, delta_a_cmd: float) -> None:
        """A pass-through's step: the position becomes the command, which the caller has
        already checked to lie within the travel (no arithmetic, no checks: the hot path of a
        plant without an actuator)."""
        self._actuator._position = delta_a_cmd

    def step(self, delta_a_cmd: float, h: float) -> float:
        """Advance by h [s] with the command held; returns the new position."""
        return self._actuator.step(delta_a_cmd, h)

    def get_state(self) -> dict:
        return {"schema": self.SCHEMA, "delta_a": float(self.delta_a)}

    def set_state(self, state: Mapping) -> None:
        if not isinstance(state, Mapping) or state.get("schema") != self.SCHEMA or "delta_a" not in state:
            raise ModelInputError(f"actuator state: expected a mapping with schema {self.SCHEMA!r} and "
                                  f"key 'delta_a'")
        self.delta_a = self._actuator._check_position("actuator state delta_a", state["delta_a"])
