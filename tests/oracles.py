"""Independent reference formulas for the tests, written apart from the model's own code."""

from __future__ import annotations

import math

import numpy as np


def dcm(phi, theta, psi):
    """NED -> body direction cosines, 3-2-1 Euler angles (written independently of the
    model's scalar code)."""
    cf, sf, ct, st, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                              math.cos(psi), math.sin(psi))
    Rx = np.array([[1, 0, 0], [0, cf, sf], [0, -sf, cf]])
    Ry = np.array([[ct, 0, -st], [0, 1, 0], [st, 0, ct]])
    Rz = np.array([[cp, sp, 0], [-sp, cp, 0], [0, 0, 1]])
    return Rx @ Ry @ Rz
