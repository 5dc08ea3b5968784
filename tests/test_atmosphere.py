"""US Standard Atmosphere 1962/1976 (models/atmosphere.py).

References: U.S. Standard Atmosphere 1976 (identical to 1962 below 51 km), the table in
shared/notes/reference-data.md, and the independent `ambiance` package (ICAO 1993 standard
atmosphere, equal to the US standard below 32 km).
"""

import math
from pathlib import Path

import numpy as np
import pytest

from parafoil_cosim.models.atmosphere import (
    R_AIR,
    Z_MAX,
    AirState,
    air_at_height,
    atmosphere,
    geopotential_altitude,
)
from parafoil_cosim.models.errors import ModelInputError

import ambiance  # noqa: E402  (test dependency: the independent oracle; never skipped)

# reference-data.md, "US Standard Atmosphere": geometric altitude, T K, p Pa, rho kg/m^3, a m/s
NOTES_TABLE = [
    (0.0, 288.150, 101325.0, 1.22500, 340.294),
    (609.6, 284.188, 94213.6, 1.15490, 337.947),
    (1000.0, 281.651, 89876.3, 1.11166, 336.435),
    (2000.0, 275.154, 79501.4, 1.00655, 332.532),
    (11000.0, 216.774, 22700.0, 0.36480, 295.154),
]


@pytest.mark.parametrize("z, T, p, rho, a", NOTES_TABLE)
def test_matches_us_standard_atmosphere_table_of_the_notes_to_1e_4(z, T, p, rho, a):
    s = atmosphere(z)
    assert s.T == pytest.approx(T, rel=1e-4)
    assert s.p == pytest.approx(p, rel=1e-4)
    assert s.rho == pytest.approx(rho, rel=1e-4)
    assert s.a == pytest.approx(a, rel=1e-4)


def test_matches_independent_ambiance_implementation_from_0_to_20_km_and_beyond():
    zs = np.linspace(0.0, 32000.0, 321)  # every 100 m, all three layers
    ref = ambiance.Atmosphere(zs)
    ours = np.array([atmosphere(float(z)) for z in zs])
    # ambiance types in rounded layer-base pressures (22632.0 Pa, 5474.87 Pa): 2e-6 relative
    np.testing.assert_allclose(ours[:, 0], ref.temperature, rtol=1e-9)
    np.testing.assert_allclose(ours[:, 1], ref.pressure, rtol=1e-5)
    np.testing.assert_allclose(ours[:, 2], ref.density, rtol=1e-5)
    np.testing.assert_allclose(ours[:, 3], ref.speed_of_sound, rtol=1e-9)


def test_layer_structure_of_the_1976_standard_in_geopotential_altitude():
    """-6.5 K/km to 11 km, isothermal 216.65 K to 20 km, +1 K/km to 32 km (geopotential)."""

    def z_of_H(H):  # inverse of H = r0 z / (r0 + z)
        return 6356766.0 * H / (6356766.0 - H)

    assert atmosphere(z_of_H(5000.0)).T == pytest.approx(288.15 - 6.5 * 5.0, abs=1e-9)
    for H in (11000.0, 15000.0, 20000.0):
        assert atmosphere(z_of_H(H)).T == pytest.approx(216.65, abs=1e-9)
    assert atmosphere(z_of_H(30000.0)).T == pytest.approx(216.65 + 10.0, abs=1e-9)
    assert geopotential_altitude(11000.0) == pytest.approx(10980.99, abs=0.01)


@pytest.mark.parametrize("H_boundary", [11000.0, 20000.0])
def test_pressure_is_continuous_across_layer_boundaries(H_boundary):
    z = 6356766.0 * H_boundary / (6356766.0 - H_boundary)
    below, above = atmosphere(z - 1e-6), atmosphere(z + 1e-6)
    assert above.p == pytest.approx(below.p, rel=1e-9)


def test_density_and_speed_of_sound_follow_the_gas_law():
    for z in (0.0, 3000.0, 15000.0, 25000.0):
        s = atmosphere(z)
        assert s.rho == pytest.approx(s.p / (287.05287 * s.T), rel=1e-12)
        assert s.a == pytest.approx(math.sqrt(1.4 * 287.05287 * s.T), rel=1e-12)


def test_returns_plain_floats_in_a_named_tuple():
    s = atmosphere(1234.5)
    assert isinstance(s, AirState)
    assert all(type(v) is float for v in s)
    assert s == (s.T, s.p, s.rho, s.a)


def test_field_elevation_shifts_the_altitude_by_the_ground_height():
    """Geometric altitude = field_elevation + h (the package convention)."""
    assert air_at_height(609.6, field_elevation=1500.0) == atmosphere(2109.6)
    assert air_at_height(0.0, field_elevation=0.0) == atmosphere(0.0)
    hot = air_at_height(100.0, field_elevation=400.0, dT=15.0)
    assert hot == atmosphere(500.0, dT=15.0)


def test_temperature_offset_keeps_pressure_and_changes_density_by_the_gas_law():
    """Documented ISA + dT convention: T = T_std + dT, p = p_std, rho = p/(R T)."""
    std, hot, cold = atmosphere(1000.0), atmosphere(1000.0, dT=20.0), atmosphere(1000.0, dT=-10.0)
    assert hot.T == pytest.approx(std.T + 20.0, abs=1e-12)
    assert cold.T == pytest.approx(std.T - 10.0, abs=1e-12)
    assert hot.p == std.p and cold.p == std.p
    assert hot.rho == pytest.approx(std.rho * std.T / (std.T + 20.0), rel=1e-12)
    assert hot.rho == pytest.approx(hot.p / (R_AIR * hot.T), rel=1e-12)
    assert hot.a == pytest.approx(math.sqrt(1.4 * R_AIR * hot.T), rel=1e-12)


@pytest.mark.parametrize("z", [-0.001, -430.0, Z_MAX + 1.0, 50000.0])
def test_altitude_outside_the_model_is_an_error_naming_value_and_range(z):
    with pytest.raises(ModelInputError) as err:
        atmosphere(z)
    msg = str(err.value)
    assert str(z) in msg and "[0.0, 32000.0]" in msg


def test_model_top_and_sea_level_are_inside_the_valid_range():
    assert atmosphere(0.0).T == 288.15
    assert atmosphere(Z_MAX).T > 216.65


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), "high", None])
def test_non_numeric_altitude_is_an_error(bad):
    with pytest.raises(ModelInputError, match="altitude z_msl"):
        atmosphere(bad)


@pytest.mark.parametrize("dT", [float("nan"), 150.0, -120.0])
def test_bad_temperature_offset_is_an_error(dT):
    with pytest.raises(ModelInputError, match="dT"):
        atmosphere(0.0, dT=dT)


def test_negative_height_above_ground_is_an_error():
    with pytest.raises(ModelInputError, match=r"h = -0\.5 m is negative"):
        air_at_height(-0.5, field_elevation=100.0)


def test_field_below_sea_level_is_an_error_as_the_issue_asks():
    """Dead Sea shore, -430 m: below sea level is outside the model."""
    with pytest.raises(ModelInputError, match="field_elevation = -430.0"):
        air_at_height(10.0, field_elevation=-430.0)


def test_field_plus_height_above_the_top_is_an_error_naming_both():
    with pytest.raises(ModelInputError, match=r"30000.0 \+ 5000.0"):
        air_at_height(5000.0, field_elevation=30000.0)


# ----- NESC check cases (NASA/TM-2015-218675): the 1976 atmosphere along 30 000 -> 15 600 ft ---

NESC_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "nesc"
_NESC_COLUMNS = {  # NESC column -> (conversion to SI, AirState field)
    "airDensity_slug_ft3": (515.378818, "rho"),
    "ambientPressure_lbf_ft2": (47.880259, "p"),
    "ambientTemperature_dgR": (5.0 / 9.0, "T"),
    "speedOfSound_ft_s": (0.3048, "a"),
}


def _nesc_errors(path):
    import csv
    worst = dict.fromkeys(_NESC_COLUMNS, 0.0)
    with open(path, newline="") as fh:
        for row in csv.DictReader(fh):
            air = atmosphere(float(row["altitudeMsl_ft"]) * 0.3048)
            for col, (k, field) in _NESC_COLUMNS.items():
                ref = float(row[col]) * k
                worst[col] = max(worst[col], abs(getattr(air, field) - ref) / ref)
    return worst


@pytest.mark.skipif(not NESC_DIR.is_dir(), reason="NESC check-case data not beside the project")
def test_atmosphere_agrees_with_the_nesc_check_case_tools():
    """Each NESC file is one simulation tool's answer; the spread between tools is the
    tolerance. Ours lies within that spread for every tool (the worst tool, sim_01, differs
    from the others by ~2e-3 in pressure) and agrees with the closest tool (sim_04) to 1e-5."""
    files = sorted(NESC_DIR.glob("Atmos_0[234]_sim_0*.csv"))
    assert len(files) >= 6
    errors = {f.name: _nesc_errors(f) for f in files}
    for name, worst in errors.items():
        assert max(worst.values()) < 2.5e-3, (name, worst)
    best = min(errors.values(), key=lambda w: max(w.values()))
    assert max(best.values()) < 2e-5
