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
