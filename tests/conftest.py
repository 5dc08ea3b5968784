"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict:
    """All FMUs of fmus.build (Parafoil9DOF, WindAtmosphere, NDIController), built once per test
    session into one folder: {model identifier: Path of the .fmu}."""
    from parafoil_cosim.fmus.build import FMU_SPECS, build_fmus

    out = tmp_path_factory.mktemp("fmus")
    fmus = {path.stem: path for path in build_fmus(out)}
    assert set(fmus) == set(FMU_SPECS) >= {"Parafoil9DOF", "WindAtmosphere", "NDIController"}
    return fmus


@pytest.fixture(scope="session")
def vehicle():
    """The default vehicle (models/data/toglia135.toml)."""
    from parafoil_cosim.models.vehicle import default_vehicle
    return default_vehicle()


@pytest.fixture(scope="session")
def glide(vehicle):
    """Its trimmed straight glide at mu = 9 deg, sea level."""
    from parafoil_cosim.models.trim import trim
    return trim(0.0, 0.0, vehicle=vehicle)


@pytest.fixture(scope="session")
def built_fmus3(tmp_path_factory) -> dict:
    """All FMUs built as FMI 3.0 co-simulation FMUs (build --fmi-version 3), once per session:
    {model identifier: Path of the .fmu}."""
    from parafoil_cosim.fmus.build import FMU_SPECS, build_fmus

    out = tmp_path_factory.mktemp("fmus3")
    fmus = {path.stem: path for path in build_fmus(out, fmi_version=3)}
    assert set(fmus) == set(FMU_SPECS)
    return fmus
