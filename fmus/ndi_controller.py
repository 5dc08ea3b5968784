"""NDIController: the NDI heading/yaw-rate controller with landing guidance as an FMI 2.0
co-simulation slave.

A thin adapter over `models.components.ControllerComponent`, which declares the
interface (parameters omega_r, omega_psi, omega_d, delta_a_max, singular_threshold, the onboard
model onboard_vehicle_file, onboard_mu, onboard_Cn_da_scale, onboard_Cl_da_scale, the
landing target and guidance settings; inputs mode, delta_a_open, r_cmd, psi_cmd,
delta_s, the 18 plant states named as the plant's outputs, wind_n/e/d, rho; outputs
delta_a and the diagnostics r_cmd_used, psi_cmd_used, r_p_dot_desired, d_hat, saturated,
singular, guidance_phase, distance_to_target) and computes the command (zero-order
hold: computed in doStep from the inputs at t, held over the step). Its FMU state holds
the controller (disturbance observer included) and the guidance state
(`NDIController.get_state()`).

FMI-only metadata here: no direct feedthrough (the command is computed in doStep); at
initialization delta_a is the open-loop command (mode, delta_a_open, delta_a_max) and
distance_to_target the distance of the start position; the other diagnostics start at
exactly their start values. An empty ``onboard_vehicle_file`` means the vehicle built
into the FMU (resources/vehicle.json).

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
models = _common.import_package(_BUILD["package"], ("components", "dynamics", "vehicle", "files", "integrators", "trim", "controller", "guidance",
                                                       "parawing", "parawing_control", "rigid6dof", "actuators",
                                                       "atmosphere", "landing_site"), __file__)
components = models["components"]
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

FMI = {
    "delta_a": {"init_depends_on": ("mode", "delta_a_open", "delta_a_max")},
    "distance_to_target": {"init_depends_on": ("x_n", "y_e", "target_n", "target_e")},
}
for _name in ("r_cmd_used", "psi_cmd_used", "r_p_dot_desired", "d_hat", "saturated", "singular",
              "guidance_phase"):
    FMI[_name] = {"exact": True}
# what FMI 3.0 can say of them: the two flags are Booleans, the phase number an Int32
FMI["saturated"]["fmi3_type"] = FMI["singular"]["fmi3_type"] = "Boolean"
FMI["guidance_phase"]["fmi3_type"] = "Integer"


class NDIController(_common.ComponentAdapter):
    """Two-loop NDI controller (yaw rate omega_r, heading omega_psi) with landing guidance."""

    COMPONENT = components.ControllerComponent
    FMI = FMI
    RESOURCE_DEFAULTS = {"onboard_vehicle_file": "vehicle.json"}
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 1
    description = ("Nonlinear dynamic inversion controller of the canopy yaw rate and heading "
                   "(inner loop omega_r, outer loop omega_psi) with its own onboard 9-DOF model, "
                   "brake saturation, a singularity fallback and landing guidance (mode 3)")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=150.0, step_size=0.01)
