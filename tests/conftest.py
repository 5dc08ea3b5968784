"""Shared fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory) -> dict:
    """All FMUs of fmus.build, built once per test session: {model identifier: Path of the .fmu}."""
    from parafoil_cosim.fmus.build import build_fmus

    out = tmp_path_factory.mktemp("fmus")
    return {path.stem: path for path in build_fmus(out)}
