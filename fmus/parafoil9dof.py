"""Parafoil9DOF: the 9-DOF parafoil-payload model as an FMI 2.0 co-simulation slave.

No physics here: the state equations, the RK4 step, the trim and the vehicle are the
model package's (`dynamics`, `integrators`, `trim`, `vehicle`). This adapter declares
the interface (generated from the model's STATE_NAMES / STATE_UNITS /
STATE_DESCRIPTIONS and INPUT_NAMES / INPUT_UNITS tables), holds the 18-state vector
and advances it by `integrate_step` with the inputs held over the step.

Inputs (SI): delta_a, delta_s, wind_n, wind_e, wind_d, rho. Outputs: the 18 states and
alpha_p, beta_p, V_a, gamma, ground_speed, F_c_n, F_c_e, F_c_d (computed from the
current state and inputs only when read). Parameters: mu, x0_n, y0_e, h0, psi0,
start_trimmed, n_substeps, vehicle_file.

Initial state (exitInitializationMode, or the first read in Initialization Mode):
* start_trimmed = true: the steady glide (or turn) of `models.trim.trim` at the start
  values of delta_a, delta_s and rho, placed at (x0_n, y0_e, h0) with heading psi0;
  it is a trim relative to the air, so the start value of the wind is added to the
  velocity of C (a steady glide in a steady wind).
* start_trimmed = false: wings level, both bodies at zero roll and pitch, heading psi0,
  no rotation, C moving horizontally along the heading at SIMPLE_START_AIRSPEED
  relative to the air (plus the start wind).

The build (fmus/build.py) copies this file into the FMU under a unique module name and
rewrites the `_BUILD` line so that the model package, bundled under a name unique to
the FMU and build, is imported instead of the installed `parafoil_cosim`.
"""

from __future__ import annotations

import importlib
import json
import math
import os
import urllib.parse

_BUILD = {"package": "parafoil_cosim.models", "common": "parafoil_cosim.fmus.common", "tag": "source"}

_common = importlib.import_module(_BUILD["common"])
dynamics = importlib.import_module(_BUILD["package"] + ".dynamics")
integrators = importlib.import_module(_BUILD["package"] + ".integrators")
trim_mod = importlib.import_module(_BUILD["package"] + ".trim")
vehicle_mod = importlib.import_module(_BUILD["package"] + ".vehicle")
errors = importlib.import_module(_BUILD["package"] + ".errors")

AdapterBase = _common.AdapterBase
Var = _common.Var
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

VEHICLE_RESOURCE = "vehicle.json"      # the built-in vehicle, written by the build
SIMPLE_START_AIRSPEED = 12.0           # m/s, horizontal, for start_trimmed = false
MU_DEFAULT = math.radians(9.0)
N_SUBSTEPS_MAX = 1000

DA_MAX = dynamics.DELTA_A_MAX
RHO_MIN, RHO_MAX = dynamics.RHO_RANGE
WIND = ("wind_n", "wind_e", "wind_d")

# description, start, min, max of each model input (order and units from dynamics)
_INPUT_INFO = {
    "delta_a": ("asymmetric brake deflection d/c, positive = right brake pulled more", 0.0, -DA_MAX, DA_MAX),
    "delta_s": ("symmetric brake deflection, 0 = none, 1 = full", 0.0, 0.0, 1.0),
    "wind_n": ("wind velocity at the vehicle, north component", 0.0, None, None),
    "wind_e": ("wind velocity at the vehicle, east component", 0.0, None, None),
    "wind_d": ("wind velocity at the vehicle, down component (positive = downdraft)", 0.0, None, None),
    "rho": ("air density at the vehicle", 1.225, RHO_MIN, RHO_MAX),
}
if tuple(_INPUT_INFO) != tuple(dynamics.INPUT_NAMES):
    raise ImportError(f"Parafoil9DOF: model inputs {dynamics.INPUT_NAMES} differ from the adapter's "
                      f"{tuple(_INPUT_INFO)}")

_TRIM_KNOWNS = ("delta_a", "delta_s", "rho", "mu", "start_trimmed", "vehicle_file")


def _display(unit):
    return {"rad": "deg", "rad/s": "deg/s"}.get(unit)


def _state_init_deps(name):
    """Knowns each state depends on at initialization (see the module docstring)."""
    own = {"x_n": ("x0_n",), "y_e": ("y0_e",), "h": ("h0",), "psi_p": ("psi0",)}
    if name in own:
        return own[name]
    extra = {"psi_b": ("psi0",), "u_c": ("psi0", "wind_n"), "v_c": ("psi0", "wind_e"),
             "w_c": ("wind_d",)}.get(name, ())
    return _TRIM_KNOWNS + extra


_STATE_VARS = tuple(
    Var(name, "Real", "output", "continuous", desc, unit=unit, display_unit=_display(unit),
        depends_on=(), init_depends_on=_state_init_deps(name))
    for name, unit, desc in zip(dynamics.STATE_NAMES, dynamics.STATE_UNITS, dynamics.STATE_DESCRIPTIONS))

# the derived signals depend on attitude, rates and velocity, not on the position
_MOTION_KNOWNS = tuple(sorted({d for v in _STATE_VARS[3:] for d in v.init_depends_on}))


def _derived(name, unit, desc, depends_on, lo=None):
    init = tuple(sorted(set(_MOTION_KNOWNS) | set(depends_on)))
    return Var(name, "Real", "output", "continuous", desc, unit=unit, display_unit=_display(unit),
               min=lo, depends_on=depends_on, init_depends_on=init, lazy=True)


_ALL_INPUTS = tuple(dynamics.INPUT_NAMES)
_DERIVED_VARS = (
    _derived("alpha_p", "rad", "canopy angle of attack at the aerodynamic centre (air-relative)", WIND),
    _derived("beta_p", "rad", "canopy sideslip angle at the aerodynamic centre (air-relative)", WIND),
    _derived("V_a", "m/s", "canopy airspeed at the aerodynamic centre", WIND, lo=0.0),
    _derived("gamma", "rad", "glide angle, positive descending: atan2(w_c, ground_speed)", ()),
    _derived("ground_speed", "m/s", "horizontal speed of the joint C over the ground, "
                                    "sqrt(u_c^2 + v_c^2)", (), lo=0.0),
    _derived("F_c_n", "N", "joint force (force of the payload on the canopy through the links), north",
             _ALL_INPUTS),
    _derived("F_c_e", "N", "joint force (force of the payload on the canopy through the links), east",
             _ALL_INPUTS),
    _derived("F_c_d", "N", "joint force (force of the payload on the canopy through the links), down",
             _ALL_INPUTS),
)

_INPUT_VARS = tuple(
    Var(name, "Real", "input", "continuous", _INPUT_INFO[name][0], start=_INPUT_INFO[name][1],
        unit=unit, min=_INPUT_INFO[name][2], max=_INPUT_INFO[name][3])
    for name, unit in zip(dynamics.INPUT_NAMES, dynamics.INPUT_UNITS))

_PARAMETER_VARS = (
    Var("mu", "Real", "parameter", "fixed", "rigging angle of the canopy, positive nose down",
        start=MU_DEFAULT, unit="rad", display_unit="deg", min=-0.5, max=0.5),
    Var("x0_n", "Real", "parameter", "fixed", "initial position of the joint C, north", start=0.0, unit="m"),
    Var("y0_e", "Real", "parameter", "fixed", "initial position of the joint C, east", start=0.0, unit="m"),
    Var("h0", "Real", "parameter", "fixed", "initial height of the joint C above the ground",
        start=1000.0, unit="m", min=0.0),
    Var("psi0", "Real", "parameter", "fixed", "initial heading of canopy and payload",
        start=0.0, unit="rad", display_unit="deg"),
    Var("start_trimmed", "Boolean", "parameter", "fixed",
        "true: start in the trimmed glide at the start values of delta_a, delta_s, rho (relative to "
        "the start wind); false: wings level, zero pitch, no rotation, 12 m/s horizontal airspeed "
        "along psi0", start=True),
    Var("n_substeps", "Integer", "parameter", "tunable",
        "RK4 sub-steps per communication step", start=1, min=1, max=N_SUBSTEPS_MAX),
    Var("vehicle_file", "String", "parameter", "fixed",
        "vehicle description file (TOML, or JSON of the same document; absolute or relative to "
        "the host's working directory); empty = the built-in 135 kg vehicle", start=""),
)

VARIABLES = _INPUT_VARS + _STATE_VARS + _DERIVED_VARS + _PARAMETER_VARS
_VR = {v.name: i for i, v in enumerate(VARIABLES)}
U0, U1 = _VR[dynamics.INPUT_NAMES[0]], _VR[dynamics.INPUT_NAMES[-1]] + 1
S0, S1 = _VR[dynamics.STATE_NAMES[0]], _VR[dynamics.STATE_NAMES[-1]] + 1
D0, D1 = _VR[_DERIVED_VARS[0].name], _VR[_DERIVED_VARS[-1].name] + 1
assert (U0, U1 - U0, S1 - S0, D1 - D0) == (0, 6, dynamics.N_STATES, len(_DERIVED_VARS))
VR_MU, VR_X0, VR_Y0, VR_H0, VR_PSI0 = (_VR[n] for n in ("mu", "x0_n", "y0_e", "h0", "psi0"))
VR_TRIMMED, VR_NSUB, VR_VEHICLE = _VR["start_trimmed"], _VR["n_substeps"], _VR["vehicle_file"]

# Caches shared by the instances of this build (all values immutable): vehicles by file
# identity, model parameters by (vehicle, mu), trims by (vehicle, mu, delta_a, delta_s, rho).
_VEHICLES: dict = {}
_PARAMS: dict = {}
_TRIMS: dict = {}
_CACHE_MAX = 64


def _bounded_put(cache: dict, key, value):
    if len(cache) >= _CACHE_MAX:
        cache.pop(next(iter(cache)))
    cache[key] = value
    return value


def _load_vehicle(path: str):
    """(key, Vehicle) of a vehicle file; JSON holds the same document as the TOML."""
    try:
        st = os.stat(path)
    except OSError:
        raise errors.VehicleFileError(f"vehicle file {path!r} does not exist or cannot be read") from None
    key = (os.path.abspath(path), st.st_mtime_ns, st.st_size)
    if key not in _VEHICLES:
        if path.lower().endswith(".json"):
            with open(path, encoding="utf-8") as fh:
                doc = json.load(fh)
            try:
                v = vehicle_mod.vehicle_from_dict(doc)
            except errors.VehicleFileError as exc:
                raise errors.VehicleFileError(f"{path}: {exc}") from None
        else:
            v = vehicle_mod.load_vehicle(path)
        _bounded_put(_VEHICLES, key, v)
    return key, _VEHICLES[key]


class Parafoil9DOF(AdapterBase):
    """9-DOF parafoil-payload plant (canopy + payload joined at C), RK4 with inputs held."""

    VARIABLES = VARIABLES
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 1
    description = ("9-DOF parafoil-payload model (Prakash & Ananthkrishnan): canopy and payload "
                   "rotating freely about the joint C, apparent mass, table aerodynamics; "
                   "RK4 with the inputs held over each communication step")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=150.0, step_size=0.01)

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.x = None           # list of 18 floats once initialised
        self.params = None      # dynamics.ModelParams of the current vehicle and mu

    # ---- initialisation -----------------------------------------------------------
    def _vehicle_path(self, vehicle_file: str) -> str:
        if vehicle_file:
            return vehicle_file
        res = self.resources or ""
        if not os.path.isdir(res) and "%" in res:
            res = urllib.parse.unquote(res)
        path = os.path.join(res, VEHICLE_RESOURCE)
        if not os.path.isfile(path):
            raise errors.VehicleFileError(f"the built-in vehicle {path!r} is missing from the FMU resources")
        return path

    def _ensure_params(self, mu: float, vehicle_file: str):
        vkey, vehicle = _load_vehicle(self._vehicle_path(vehicle_file))
        key = (vkey, mu)
        if key not in _PARAMS:
            rigged = vehicle.with_rigging(mu)
            _bounded_put(_PARAMS, key, (rigged, dynamics.model_params(rigged)))
        self.params = _PARAMS[key][1]
        return key, _PARAMS[key][0]

    def initialize(self):
        v = self._values
        mu, vehicle_file = v[VR_MU], v[VR_VEHICLE]
        key, vehicle = self._ensure_params(mu, vehicle_file)
        u = dynamics.check_inputs(v[U0:U1], "start values of the inputs")
        da, ds, wn, we, wd, rho = u
        x0, y0, h0, psi0 = v[VR_X0], v[VR_Y0], v[VR_H0], v[VR_PSI0]
        if v[VR_TRIMMED]:
            tkey = (key, da, ds, rho)
            tr = _TRIMS.get(tkey)
            if tr is None:
                tr = _bounded_put(_TRIMS, tkey, trim_mod.trim(da, ds, vehicle=vehicle, rho=rho))
            x = [float(a) for a in tr.state(x0, y0, h0, psi0)]
        else:
            c, s = math.cos(psi0), math.sin(psi0)
            V = SIMPLE_START_AIRSPEED
            x = [x0, y0, h0, 0.0, 0.0, psi0, 0.0, 0.0, psi0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, V * c, V * s, 0.0]
        x[15] += wn
        x[16] += we
        x[17] += wd
        dynamics.check_state(x, "initial state")
        self.x = x
        v[S0:S1] = x

    # ---- stepping -----------------------------------------------------------------
    def step(self, t, h):
        v = self._values
        u = v[U0:U1]
        da, ds, wn, we, wd, rho = u
        if not (abs(da) <= DA_MAX + 1e-12 and 0.0 <= ds <= 1.0 and RHO_MIN <= rho <= RHO_MAX
                and math.isfinite(wn + we + wd)):
            dynamics.check_inputs(u, "inputs")     # raises, naming the input and its value
        if not (0.0 < h < math.inf):
            raise _common.StepRejected(f"communication step size h = {h!r} s; expected 0 < h < inf")
        x = integrators.integrate_step(self.x, u, self.params, t, h, v[VR_NSUB])
        self.x = x
        v[S0:S1] = x

    def update_lazy(self):
        v = self._values
        x = self.x
        if x is None or self.params is None:
            v[D0:D1] = [math.nan] * (D1 - D0)
            return
        sol = dynamics.solve_system(x, v[U0:U1], self.params)
        gs = math.hypot(x[15], x[16])
        fc = sol.F_c
        v[D0:D1] = [float(sol.alpha_p), float(sol.beta_p), float(sol.V_a), math.atan2(x[17], gs), gs,
                    float(fc[0]), float(fc[1]), float(fc[2])]

    # ---- FMU state ----------------------------------------------------------------
    def internal_state(self):
        return {"x": None if self.x is None else list(self.x)}

    def restore_internal(self, internal):
        x = internal["x"]
        self.x = None if x is None else list(x)
        if self.x is not None:
            self._ensure_params(self._values[VR_MU], self._values[VR_VEHICLE])

    @classmethod
    def validate_internal(cls, internal):
        if not isinstance(internal, dict) or set(internal) != {"x"}:
            raise ValueError("internal state must be {'x': ...}")
        x = internal["x"]
        if x is None:
            return {"x": None}
        if not isinstance(x, list) or len(x) != dynamics.N_STATES:
            raise ValueError(f"x must be a list of {dynamics.N_STATES} numbers")
        out = []
        for name, a in zip(dynamics.STATE_NAMES, x):
            if isinstance(a, bool) or not isinstance(a, (int, float)) or not math.isfinite(a):
                raise ValueError(f"state {name} = {a!r} is not a finite number")
            out.append(float(a))
        return {"x": out}
