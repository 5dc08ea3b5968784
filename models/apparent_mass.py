"""Apparent mass and inertia of a ram-air canopy (Lissaman & Brown, AIAA 93-1236).

The six diagonal terms are proportional to the air density, so they are
computed once per unit density (`lissaman_brown_per_rho`) and scaled by the
density the vehicle flies in.
"""

import math
from typing import NamedTuple


class ApparentMass(NamedTuple):
    """Diagonal apparent mass [kg] and apparent inertia [kg m^2] in canopy axes."""

    A: float   # along x (chordwise)
    B: float   # along y (spanwise)
    C: float   # along z (normal to the canopy)
    IA: float  # about x (roll)
    IB: float  # about y (pitch)
    IC: float  # about z (yaw)

    def scaled(self, factor: float) -> "ApparentMass":
        return ApparentMass(*(factor * v for v in self))


def lissaman_brown(rho: float, span: float, chord: float, thickness: float,
                   arc_height: float = 0.0) -> ApparentMass:
    """Lissaman & Brown apparent mass terms of a canopy of the given geometry.

    AR = b/c, a* = arc height / b, t* = t/c (AIAA 93-1236, eq. for an arched
    wing; a flat wing has arc_height = 0). All lengths in metres, rho in kg/m^3.
    """
    b, c, t = span, chord, thickness
    AR = b / c
    a_star = arc_height / b
    t_star = t / c
    A = 0.666 * rho * (1.0 + 8.0 / 3.0 * a_star ** 2) * t ** 2 * b
    B = 0.267 * rho * (1.0 + 2.0 * a_star ** 2 / t_star ** 2 * AR ** 2 * (1.0 - t_star ** 2)) * t ** 2 * c
    C = 0.785 * rho * math.sqrt(1.0 + 2.0 * a_star ** 2 * (1.0 - t_star ** 2)) * AR / (1.0 + AR) * c ** 2 * b
    IA = 0.055 * rho * AR / (1.0 + AR) * c ** 2 * b ** 3
    IB = 0.0308 * rho * AR / (1.0 + AR) * (1.0 + math.pi / 6.0 * (1.0 + AR) * AR * a_star ** 2 * t_star ** 2) * c ** 4 * b
    IC = 0.0555 * rho * (1.0 + 8.0 * a_star ** 2) * t ** 2 * b ** 3
    return ApparentMass(A, B, C, IA, IB, IC)


def lissaman_brown_per_rho(span, chord, thickness, arc_height=0.0) -> ApparentMass:
    """The same terms for unit density: multiply by rho [kg/m^3] to use."""
    return lissaman_brown(1.0, span, chord, thickness, arc_height)
