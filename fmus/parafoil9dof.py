"""Parafoil9DOF: the 9-DOF parafoil-payload plant as an FMI 2.0 co-simulation slave.

A thin adapter over `models.components.ParafoilComponent`, which declares the interface
(parameters mu, x0_n, y0_e, h0, psi0, start_trimmed, V0, n_substeps, vehicle_file and the
brake actuator's brake_time_constant, brake_rate_max, brake_dead_band; inputs delta_a (the
brake command), delta_s, wind_n, wind_e, wind_d, rho; outputs the 18 states, the derived
alpha_p, beta_p, V_a, gamma, ground_speed, F_c_n/e/d and the brake actuator's position
delta_a_actual) and does everything the FMU does: the trimmed (or untrimmed) start, the
input checks, the brake actuator, the RK4 step, the derived outputs. The master's direct backend steps the same component, so both backends run
one code. What is here is FMI-only metadata (`common.component_variables`):

* the states and delta_a_actual have no direct feedthrough (computed in doStep; the
  actuator starts on the commanded delta_a); the derived outputs are
  lazy (`ParafoilComponent.derived()`, only when read) and depend directly on the
  inputs listed below;
* InitialUnknowns: which knowns each output depends on at initialization (the trim
  knowns for the attitude and velocities, the start position for the position);
* an empty ``vehicle_file`` means the vehicle built into the FMU (resources/vehicle.json).

The build (fmus/build.py) copies this file into the FMU under a unique module name and
rewrites the `_BUILD` line so that the model package, bundled under a name of its own (a digest
of its code, shared by the FMUs of a build), is imported instead of the installed
`parafoil_cosim`.
"""

from __future__ import annotations

import importlib

_BUILD = {"package": "parafoil_cosim.models", "common": "parafoil_cosim.fmus.common", "tag": "source"}

_common = importlib.import_module(_BUILD["common"])
# every module the FMU uses, now (see import_package): what the host needs follows from these
models = _common.import_package(_BUILD["package"], ("components", "dynamics", "vehicle", "files", "integrators", "trim"),
                                 __file__)
components = models["components"]
dynamics = models["dynamics"]
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

_Plant = components.ParafoilComponent
WIND = ("wind_n", "wind_e", "wind_d")
# knowns the trimmed start depends on (the untrimmed one: psi0 and V0)
_TRIM_KNOWNS = ("delta_a", "delta_s", "rho", "mu", "start_trimmed", "vehicle_file")


def _state_init_deps(name):
    own = {"x_n": ("x0_n",), "y_e": ("y0_e",), "h": ("h0",), "psi_p": ("psi0",)}
    if name in own:
        return own[name]
    extra = {"psi_b": ("psi0",), "u_c": ("psi0", "V0", "wind_n"), "v_c": ("psi0", "V0", "wind_e"),
             "w_c": ("wind_d",)}.get(name, ())
    return _TRIM_KNOWNS + extra


# the derived signals depend on attitude, rates and velocity (not on the position), and directly on:
_DERIVED_DEPS = {"alpha_p": WIND, "beta_p": WIND, "V_a": WIND, "gamma": (), "ground_speed": (),
                 "F_c_n": _Plant.INPUTS, "F_c_e": _Plant.INPUTS, "F_c_d": _Plant.INPUTS}
if set(_DERIVED_DEPS) != set(_Plant.DERIVED):
    raise ImportError(f"Parafoil9DOF: derived outputs {_Plant.DERIVED} differ from the adapter's "
                      f"{tuple(_DERIVED_DEPS)}")
_MOTION_KNOWNS = tuple(sorted({d for n in dynamics.STATE_NAMES[3:] for d in _state_init_deps(n)}))

FMI = {name: {"init_depends_on": _state_init_deps(name)} for name in dynamics.STATE_NAMES}
FMI.update({name: {"lazy": True, "depends_on": deps,
                   "init_depends_on": tuple(sorted(set(_MOTION_KNOWNS) | set(deps)))}
            for name, deps in _DERIVED_DEPS.items()})
FMI["delta_a_actual"] = {"init_depends_on": ("delta_a",)}


class Parafoil9DOF(_common.ComponentAdapter):
    """9-DOF parafoil-payload plant (canopy + payload joined at C), RK4 with inputs held."""

    COMPONENT = _Plant
    FMI = FMI
    RESOURCE_DEFAULTS = {"vehicle_file": "vehicle.json"}
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 4
    description = ("9-DOF parafoil-payload model (Prakash & Ananthkrishnan): canopy and payload "
                   "rotating freely about the joint C, apparent mass, table aerodynamics; "
                   "RK4 with the inputs held over each communication step, sub-stepped within "
                   "RK4's stability limit")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=150.0, step_size=0.01)
