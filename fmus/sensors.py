"""Sensors: GNSS, barometer, canopy and payload AHRS, wind and density estimation as an FMI 2.0
co-simulation slave.

A thin adapter over `models.sensors_component.SensorsComponent`, which declares the interface
(parameters suite, sources, seed, every error figure with -1 meaning the suite's, the in-flight
wind estimator's airspeed model airspeed_h, the forecast terminal wind, field_elevation;
inputs the 18 true plant states under the plant's names, the true wind_n/e/d and rho; outputs
the measured states under the state names with ``_meas`` appended and wind_n_est, wind_e_est,
wind_d_est, rho_est) and computes everything (`models.sensors`). Its FMU state holds the
sensors' random streams (PCG64), the drawn biases, the held and pending GNSS fixes and the
wind filter, so a restored FMU measures the same values bit for bit.

FMI-only metadata here: the outputs are computed in doStep (no direct feedthrough); at
initialization each measured state is its input, the estimates the true wind and density or,
with the forecast or in-flight estimator, the forecast (which depends on the parameters).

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
models = _common.import_package(_BUILD["package"], ("components", "sensors", "sensors_component", "dynamics",
                                                    "atmosphere", "turbulence", "wind", "files"), __file__)
_component = models["sensors_component"]
_dynamics = models["dynamics"]
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

FMI = {name + _component.MEAS_SUFFIX: {"init_depends_on": (name,)} for name in _dynamics.STATE_NAMES}
FMI["rho_est"] = {"init_depends_on": ("rho",)}


class Sensors(_common.ComponentAdapter):
    """The navigation sensors and the wind estimator between plant and controller."""

    COMPONENT = _component.SensorsComponent
    FMI = FMI
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 1
    description = ("Navigation sensors of a guided airdrop system between the plant and the controller: "
                   "GNSS position and velocity (rate, hold, latency, noise, bias), barometric height, an "
                   "AHRS on the canopy and one on the payload (noise, bias, gyro bias drift), in-flight "
                   "wind estimation (a Kalman filter on GNSS ground velocity and canopy heading) or the "
                   "forecast terminal wind, density from the barometric height; suites ideal, typical, "
                   "degraded; seeded PCG64 streams, one per error source")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=150.0, step_size=0.01)
