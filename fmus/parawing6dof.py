"""Parawing6DOF: the NASA study's parawing-payload plant as an FMI 2.0 co-simulation slave.

A thin adapter over `models.parawing_component.ParawingComponent`, which declares the
interface (parameters x0_n, y0_e, h0, psi0, start_trimmed, V0, n_substeps, vehicle_file,
configuration; inputs delta_a, delta_s, wind_n, wind_e, wind_d, rho, delta_l; outputs the
parafoil's 18 state names for the one rigid body, the derived alpha_p, beta_p, V_a, gamma,
ground_speed, turn_rate and the reels' positions delta_a_actual, delta_l_actual) and does
everything the FMU does: the trimmed (or untrimmed) start, the input checks, the reels, the
RK4 step. The master's direct backend steps the same component. What is here is FMI-only
metadata:

* every output is computed in doStep (and at initialization) from the state and the inputs
  held over the step, so none depends directly on an input (no direct feedthrough);
* an empty ``vehicle_file`` means the parawing built into the FMU (resources/parawing.json).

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
models = _common.import_package(_BUILD["package"], ("components", "parawing_component", "parawing", "rigid6dof",
                                                    "actuators", "atmosphere", "integrators", "numerics",
                                                    "vehicle", "files"), __file__)
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

_Plant = models["parawing_component"].ParawingComponent


class Parawing6DOF(_common.ComponentAdapter):
    """Parawing-payload plant (one rigid body, six degrees of freedom), RK4 with inputs held."""

    COMPONENT = _Plant
    FMI = {}
    RESOURCE_DEFAULTS = {"vehicle_file": "parawing.json"}
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 1
    description = ("Rigid six-degree-of-freedom all-flexible parawing and payload of the NASA parawing "
                   "study (appendix B over the study's Earth, the appendix C transfer of the aerodynamic "
                   "derivatives to the centre of gravity), constant-rate wing-tip-line and trim reels; "
                   "RK4 with the inputs held over each communication step, sub-stepped within RK4's "
                   "stability limit")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=100.0, step_size=0.01)
