"""US Standard Atmosphere 1962/1976, sea level to 32 km geometric altitude.

Source: U.S. Standard Atmosphere 1976 (NOAA-S/T 76-1562), section 1.2 and
table 4 (defining layers of the molecular-scale temperature). Below 51 km the
1962 and 1976 standards are identical (and equal the ICAO standard below 32 km),
so this is also the "1962 U.S. Standard Atmosphere" of the NASA parawing study.

Layers, in geopotential altitude H:

====================  ============  =============
H range               base T (K)    lapse (K/m)
====================  ============  =============
0 - 11 000 m          288.15        -0.0065
11 000 - 20 000 m     216.65        0 (isothermal)
20 000 - 32 000 m     216.65        +0.001
====================  ============  =============

Geometric altitude z (above mean sea level) is converted to geopotential
altitude with H = r0 z / (r0 + z), r0 = 6 356 766 m (1976 standard, section 1.2).

Valid range: 0 <= z <= 32 000 m geometric. Below sea level is rejected (the
issue asks for an error, not an extrapolation, so a Dead Sea field elevation
is *not* accepted); above 32 km (where the next layer would start) likewise.

Non-standard day: a temperature offset dT (K) is applied as
T = T_std(z) + dT while the pressure keeps its standard profile p_std(z); the
density then follows from the gas law rho = p / (R T), and the speed of sound
a = sqrt(gamma R T) from the offset temperature. This is the usual "ISA + dT"
convention of performance engineering; it is exact at the field (pressure
altitude = geometric altitude) and an approximation aloft, because a warmer
column would really have its pressure decay more slowly.

Everything is plain `math` on Python floats: `atmosphere` is called every
integration step, and numpy scalars would make it several times slower.
"""

import functools
import math
from typing import NamedTuple

from .errors import ModelInputError, require_finite

# --- constants of the 1976 standard (table 2 / section 1.2) -----------------
R_AIR = 287.05287  # J/(kg K), specific gas constant of dry air, R*/M0
G0 = 9.80665  # m/s^2, standard gravity (defines the geopotential metre)
GAMMA = 1.4  # ratio of specific heats of air
R0_EARTH = 6356766.0  # m, effective Earth radius for the geopotential conversion
T_SL = 288.15  # K, sea-level temperature
P_SL = 101325.0  # Pa, sea-level pressure
RHO_SL = P_SL / (R_AIR * T_SL)  # 1.225 kg/m^3

Z_MIN = 0.0  # m, geometric: sea level
Z_MAX = 32000.0  # m, geometric: top of this implementation
DT_MIN = -100.0  # K: limits on the temperature offset; beyond them the
DT_MAX = 100.0  # "ISA + dT" day is no longer a meaningful atmosphere

# Layer bases (geopotential m, K, K/m). The base pressures are derived from the
# hydrostatic equation at import instead of typed in, so that p is continuous
# across the layer boundaries to machine precision (the 1976 table's rounded
# 22632.06 Pa and 5474.889 Pa agree to about 2e-6 relative).
_H1, _L0 = 11000.0, -0.0065
_H2 = 20000.0
_L2 = 0.001
_T1 = T_SL + _L0 * _H1  # 216.65 K
_EXP0 = -G0 / (R_AIR * _L0)  # 5.25588, exponent of the troposphere's power law
_EXP2 = -G0 / (R_AIR * _L2)
_P1 = P_SL * (_T1 / T_SL) ** _EXP0  # pressure at 11 km geopotential
_P2 = _P1 * math.exp(-G0 * (_H2 - _H1) / (R_AIR * _T1))  # at 20 km geopotential


class AirState(NamedTuple):
    """Air data at one point: temperature T (K), static pressure p (Pa),
    density rho (kg/m^3) and speed of sound a (m/s)."""

    T: float
    p: float
    rho: float
    a: float


# AirState from the tuple of all its fields, in order, by tuple.__new__ itself: the
# per-step path without the NamedTuple's __new__, a Python function
_new_air_state = functools.partial(tuple.__new__, AirState)


def geopotential_altitude(z):
    """Geopotential altitude H (m') of geometric altitude z (m): H = r0 z / (r0 + z)."""
    return R0_EARTH * z / (R0_EARTH + z)


def _check_altitude(name, z):
    z = require_finite(name, z)
    if not (Z_MIN <= z <= Z_MAX):
        raise ModelInputError(
            f"{name} = {z} m is outside the US Standard Atmosphere range of this model, "
            f"[{Z_MIN}, {Z_MAX}] m geometric altitude above sea level "
            f"(below sea level and above 32 km are not modelled)"
        )
    return z


def _check_dT(dT):
    dT = require_finite("dT", dT)
    if not (DT_MIN <= dT <= DT_MAX):
        raise ModelInputError(
            f"temperature offset dT = {dT} K is outside the allowed range [{DT_MIN}, {DT_MAX}] K"
        )
    return dT


def atmosphere(z_msl, dT=0.0):
    """Standard atmosphere at geometric altitude `z_msl` (m above mean sea level).

    `dT` (K) shifts the temperature for a non-standard day, T = T_std + dT, with
    the standard pressure profile kept and rho = p / (R T) (see module docstring).
    Returns an `AirState(T, p, rho, a)`. Raises ModelInputError if z_msl is not in
    [0, 32000] m or dT is not in [-100, 100] K.
    """
    return standard_air(_check_altitude("altitude z_msl", z_msl), _check_dT(dT))


def standard_air(z, dT):
    """`atmosphere` of values already checked: z a float in [Z_MIN, Z_MAX] m, dT a float in
    [DT_MIN, DT_MAX] K (the wind component's declared ranges keep its air there)."""
    H = R0_EARTH * z / (R0_EARTH + z)
    if H <= _H1:  # troposphere, 1976 eq. 33a (lapse rate non-zero)
        T_std = T_SL + _L0 * H
        p = P_SL * (T_std / T_SL) ** _EXP0
    elif H <= _H2:  # isothermal tropopause, 1976 eq. 33b
        T_std = _T1
        p = _P1 * math.exp(-G0 * (H - _H1) / (R_AIR * _T1))
    else:  # lower stratosphere, +1 K/km
        T_std = _T1 + _L2 * (H - _H2)
        p = _P2 * (T_std / _T1) ** _EXP2
    T = T_std + dT
    return _new_air_state((T, p, p / (R_AIR * T), math.sqrt(GAMMA * R_AIR * T)))


def air_at_height(h, field_elevation=0.0, dT=0.0):
    """Air data at height `h` (m above ground level) over a field whose ground is
    `field_elevation` m above mean sea level: atmosphere(field_elevation + h, dT).

    h must be >= 0 (the vehicle is never below the ground) and the field must be
    at or above sea level; errors name the offending value.
    """
    h = require_finite("height above ground h", h)
    if h < 0.0:
        raise ModelInputError(f"height above ground h = {h} m is negative; expected h >= 0 m")
    field_elevation = _check_altitude("field_elevation", field_elevation)
    z = field_elevation + h
    if z > Z_MAX:
        raise ModelInputError(
            f"field_elevation + h = {field_elevation} + {h} = {z} m is above the top of the "
            f"atmosphere model, {Z_MAX} m above sea level"
        )
    return atmosphere(z, dT)
