"""WindAtmosphere: wind and atmosphere at the vehicle as an FMI 2.0 co-simulation slave.

A thin adapter over `models.components.WindComponent`, which declares the interface
(parameters profile, wind_speed, wind_from, z0, table_file, field_elevation, dT,
turbulence, seed, airspeed; inputs x_n, y_e, h; outputs wind_n, wind_e, wind_d, rho,
T, p) and computes everything (mean profile, Dryden turbulence, US Standard
Atmosphere). Its FMU state holds the whole wind field, the turbulence generator with
its PCG64 random state included (`WindField.get_state()`), so a restored FMU draws the
same turbulence bit for bit.

FMI-only metadata here: the outputs are computed in doStep (no direct feedthrough);
at initialization the air data depend on h, field_elevation and dT, the wind on every
parameter and the position.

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
models = _common.import_package(_BUILD["package"], ("components", "wind", "atmosphere", "turbulence", "files"),
                                 __file__)
components = models["components"]
DefaultExperiment = importlib.import_module("pythonfmu.default_experiment").DefaultExperiment

# the NASA profile tables are package data read on first use: read them while the files exist
for _name in ("A", "B", "C", "D"):
    models["wind"].nasa_profile(_name)

_AIR_KNOWNS = ("h", "field_elevation", "dT")
FMI = {name: {"init_depends_on": _AIR_KNOWNS} for name in ("rho", "T", "p")}


class WindAtmosphere(_common.ComponentAdapter):
    """Wind (mean profile + Dryden turbulence) and air data at the vehicle's position."""

    COMPONENT = components.WindComponent
    FMI = FMI
    BUNDLE = _BUILD["package"]
    INTERNAL_VERSION = 1
    description = ("Wind and atmosphere at the vehicle: calm, constant, logarithmic shear, NASA "
                   "study profiles A-D or a wind table, Dryden turbulence (exact discrete "
                   "filters, seeded PCG64), US Standard Atmosphere 1976 with a temperature offset")
    author = "parafoil-cosim"
    version = _BUILD.get("version", "source")
    license = "MIT"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=150.0, step_size=0.01)
