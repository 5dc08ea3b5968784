"""The all-flexible parawing and payload of the NASA study as a rigid six-degree-of-freedom plant.

The vehicle is the study's single-keel 45 deg all-flexible parawing with an advanced Apollo
spacecraft suspended below the confluence of its suspension lines, flown as one rigid body by
`rigid6dof` (appendix B). This module supplies what `rigid6dof.rhs` takes from the vehicle:

* the vehicle file (TOML, every number with a unit and a source) and its validation:
  `load_parawing`, `parawing_from_dict`, `ParawingVehicle`;
* appendix C: the combination of the masses and inertias of wing (with its apparent mass)
  and payload about the combined centre of gravity, (C28)-(C32) (`combine_mass_properties`),
  and the transfer of the aerodynamic derivatives from the confluence of the lines to that
  centre of gravity, (C1)-(C27) (`transfer_lateral`, `transfer_longitudinal`);
* the aerodynamic force and moment at the centre of gravity in body axes, (B5)-(B7) and
  (B28)-(B30): `aero_coefficients` and the `make_loads` factory whose result is a
  ``loads(t, x, params) -> (F_B, M_B)`` callable for `rigid6dof.rhs`/`simulate`;
* steady flight: `trim_glide` and `trim_turn` find the fixed point of the air-relative
  body-axis velocity, the body rates and the bank and pitch attitude of `rigid6dof.rhs`
  itself, and give its eigenvalues (`Trim`).

Axes and symbols (appendix A)
-----------------------------
X_R, Y_R, Z_R are the reference axes at the theoretical confluence of the suspension lines,
Z_R along the theoretical 60-percent keel line; the body axes X_B, Y_B, Z_B at the centre of
gravity are parallel to them (alpha is measured from X_B, and (B6), (B7) give F_YB, F_ZB from
the coefficients along Y_R, Z_R without a rotation). All coefficients are based on the flat
span b and area S; C_l, C_m and C_n are all moments divided by Q S b (C_m too uses the span);
the rates are made dimensionless with b / (2 V_R), q included; derivatives are per radian;
control inputs are line-length changes divided by the flat keel length l_k:

* Delta_L / l_k: the sum of the lateral control and trim inputs, the differential deflection
  of the right and left wing-tip lines, positive for right roll (right tip line shortened,
  left lengthened);
* Delta_l / l_k: the longitudinal trim input, the change in rear-keel-line length from that
  required for trim at alpha = 30 deg.

The longitudinal coefficients C_X, C_Z, C_m are straight-line segments in alpha, as the study
programmed them: on each segment C = C_0 + C_alpha alpha, and C_0, C_alpha are that segment's
intercept and slope. The other derivatives are constants of the vehicle file.

What is derived rather than read
--------------------------------
* The sense of xi and eta. Appendix A calls xi and eta the displacements of a centre of
  gravity along X_R and Z_R; the figure that shows them (fig. 1) is lost. Every transfer
  equation (C1)-(C27) is the transfer from the confluence to the centre of gravity for a
  confluence at (xi_B, 0, eta_B) from the centre of gravity in body axes: the moment of the
  confluence's force, M' = M + (xi_B, 0, eta_B) x F, and the velocity the body rates give the
  confluence, w x (xi_B, 0, eta_B). Both were checked term by term (e.g. (C4)
  Cl_beta' = Cl_beta - CY_beta eta_B/b, (C7) Cn_beta' = Cn_beta + CY_beta xi_B/b, (C14) the
  + C_X eta_B/b - C_Z xi_B/b, (C2) CY_p' = CY_p - 2 CY_beta eta_B/b). So this module reads
  xi and eta as measured from each centre of gravity to the confluence: xi positive when the
  centre of gravity is aft of the confluence, eta positive when it is above it (towards the
  wing). The payload, below the confluence, has eta_P < 0; the wing has eta_W > 0. The
  position of a centre of gravity from the confluence in body axes (x forward, z down) is
  (-xi, 0, -eta) (`ParawingVehicle.position_from_confluence`).
* (C14) is printed "... - (C_Z,0 + C_Z,alpha alpha) - xi_B/b": the second minus is a stray
  sign; the term is -(C_Z,0 + C_Z,alpha alpha) xi_B/b (the moment of F_Z about the centre of
  gravity, as in (C18) and (C21)).
* (C24) is printed with a broken denominator, "dC_Y/d(Delta_L) eta_B/l"; read as
  dCl'/d(Delta_L/l_k) = dCl/d(Delta_L/l_k) - dCY/d(Delta_L/l_k) eta_B/b, the moment of the
  control side force, like (C4).
* (C25)-(C27) are printed with the same left-hand side "dC_beta'/d|Delta_L/l_k|"; from their
  right-hand sides they are the primed dCY_beta, dCn_beta and dCl_beta per |Delta_L/l_k|.
* (C32) is printed with (m_a + m_P) where (C30) and (C31) have (m_W + m_a); the
  parallel-axis term of the wing is (m_W + m_a)(xi_B - xi_W)^2, as in (C30), (C31).
* (B30): the last term is printed without the factor beta; it is taken as
  dCn_beta'/d|Delta_L/l_k| beta |Delta_L/l_k|, as in (B6) and (B28) (it is a change of the
  sideslip derivative).
* (B5), F_XB, is missing from the text; it is taken as (B7) in C_X:
  F_XB = Q S (C_X,0' + C_X,alpha' alpha + C_X,q' q b/2V_R + dC_X'/d(Delta_l/l_k) Delta_l/l_k
  + dC_X'/d|Delta_L/l_k| |Delta_L/l_k|), the terms (C10), (C11), (C16), (C19) transfer.
* (C11), (C13), (C15) are what the study programmed: they take the change of angle of attack
  at the confluence due to q as -q xi_B / V_R, the first-order change at alpha = 0. At
  alpha != 0 the confluence's velocity change (q eta_B, 0, -q xi_B) also turns the relative
  wind by -q eta_B sin(alpha) / V_R and changes the dynamic pressure; the study's transfer
  leaves both out, and so does this module. (C2)-(C9), the rate terms of sideslip, are exact
  to first order at any alpha (the confluence's side velocity is r xi_B - p eta_B).
* Apparent mass: (B1)-(B3) divide the force by m_B, the mass without the apparent mass; the
  apparent mass m_a enters only the parallel-axis terms of (C30)-(C32). `rigid_body_params`
  does the same: mass m_B, inertia I_XB, I_YB, I_ZB (products of inertia omitted, as the
  study omits them).

Configurations
--------------
A vehicle file names its configurations (``[configurations.<name>]``): the apparent mass
m_a, factors on the wing's moments of inertia I_XW, I_YW, I_ZW, and whether the wing's mass
counts in the mass properties (C28)-(C32). `ParawingVehicle.with_configuration` selects one;
the file's ``vehicle.configuration`` is the default.
"""

from __future__ import annotations

import functools
import math
from bisect import bisect_right
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Callable, Mapping

from . import rigid6dof as r6
from .atmosphere import atmosphere
from .errors import ModelInputError, VehicleFileError, require_finite
from .files import package_file
from .numerics import LinAlgError, least_squares_lm
from .vehicle import finite_number, get_field, read_vehicle_document, unit_entry

DATA_DIR = Path(__file__).parent / "data"
PARAWING40_FILE = DATA_DIR / "parawing40.toml"
PARAWING7_FILE = DATA_DIR / "parawing7.toml"
VEHICLE_FILES = {"parawing40": PARAWING40_FILE, "parawing7": PARAWING7_FILE}

G_E = r6.G_E_STUDY          # m/s^2, the study's g_e (appendix A)
ALPHA_TRIM_NOMINAL = math.radians(30.0)   # the rear-keel-line datum: trim at alpha = 30 deg
_DEG = math.pi / 180.0

# ----- the vehicle file's fields -----------------------------------------------------------------

_UNITS = {
    "mass": {"kg": 1.0},
    "inertia": {"kg m^2": 1.0},
    "length": {"m": 1.0},
    "area": {"m^2": 1.0},
    "areal_density": {"kg/m^2": 1.0},
    "pressure": {"N/m^2": 1.0, "Pa": 1.0},
    "nondim": {"1": 1.0},
    "per_angle": {"1/rad": 1.0, "1/deg": 1.0 / _DEG},
    "per_second": {"1/s": 1.0},
}

# field -> (kind, (lo, hi) in SI, shape, reason of the range). The ranges admit any parawing
# from a model to a spacecraft recovery wing and catch unit slips and sign errors of the
# derivatives whose sign is physics (damping, a side force that opposes sideslip).
_S, _V3 = "scalar", "vec3"
_WHAT = "parawing file"
_FIELDS: dict[str, tuple[str, tuple[float, float], str, str]] = {
    "wing.keel_length": ("length", (0.3, 300.0), _S, "a parawing keel"),
    "wing.span": ("length", (0.3, 500.0), _S, "a parawing span"),
    "wing.area": ("area", (0.05, 1e5), _S, "a parawing area"),
    "wing.fabric_areal_density": ("areal_density", (0.005, 2.0), _S, "a canopy fabric"),
    "wing.line_mass": ("mass", (0.0, 1e4), _S, "suspension lines"),
    "wing.inertia": ("inertia", (0.0, 1e10), _V3, "moments of inertia are not negative"),
    "wing.xi_W": ("length", (-500.0, 500.0), _S, "within a few keel lengths"),
    "wing.eta_W": ("length", (0.0, 500.0), _S, "the wing is above the confluence (eta_W >= 0)"),
    "payload.mass": ("mass", (0.01, 1e5), _S, "a payload"),
    "payload.inertia": ("inertia", (1e-8, 1e9), _V3, "moments of inertia are positive"),
    "payload.xi_P": ("length", (-500.0, 500.0), _S, "within a few keel lengths"),
    "payload.eta_P": ("length", (-500.0, 0.0), _S, "the payload hangs below the confluence (eta_P <= 0)"),
    "loading.wing_loading": ("pressure", (1.0, 2000.0), _S, "a gliding parachute"),
    "loading.tolerance": ("pressure", (0.0, 100.0), _S, "the precision of the stated wing loading"),
    "controls.delta_L_max": ("nondim", (0.0, 0.5), _S, "a fraction of the keel length"),
    "controls.lateral_reel_rate": ("per_second", (0.0, 1.0), _S, "keel lengths per second"),
    "controls.trim_reel_rate": ("per_second", (0.0, 1.0), _S, "keel lengths per second"),
    "aero.CX_q": ("per_angle", (-20.0, 20.0), _S, "a rate derivative"),
    "aero.CZ_q": ("per_angle", (-20.0, 20.0), _S, "a rate derivative"),
    "aero.Cm_q": ("per_angle", (-20.0, 0.0), _S, "pitch damping is not negative damping (Cm_q <= 0)"),
    "aero.CY_beta": ("per_angle", (-5.0, 0.0), _S, "side force opposes sideslip (CY_beta <= 0)"),
    "aero.Cl_beta": ("per_angle", (-5.0, 5.0), _S, "a sideslip derivative"),
    "aero.Cn_beta": ("per_angle", (-5.0, 5.0), _S, "a sideslip derivative"),
    "aero.CY_p": ("per_angle", (-10.0, 10.0), _S, "a rate derivative"),
    "aero.Cl_p": ("per_angle", (-10.0, 0.0), _S, "roll damping is not negative damping (Cl_p <= 0)"),
    "aero.Cn_p": ("per_angle", (-10.0, 10.0), _S, "a rate derivative"),
    "aero.CY_r": ("per_angle", (-10.0, 10.0), _S, "a rate derivative"),
    "aero.Cl_r": ("per_angle", (-10.0, 10.0), _S, "a rate derivative"),
    "aero.Cn_r": ("per_angle", (-10.0, 0.0), _S, "yaw damping is not negative damping (Cn_r <= 0)"),
    "aero.CY_dL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cl_dL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cn_dL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.CX_absdL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.CZ_absdL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cm_absdL": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.CY_beta_absdL": ("per_angle", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cl_beta_absdL": ("per_angle", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cn_beta_absdL": ("per_angle", (-50.0, 50.0), _S, "a control derivative"),
    "aero.CX_dl": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.CZ_dl": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
    "aero.Cm_dl": ("nondim", (-50.0, 50.0), _S, "a control derivative"),
}
DERIVATIVE_NAMES = tuple(k.split(".", 1)[1] for k in _FIELDS if k.startswith("aero."))
_TABLE_KEYS = ("CX", "CZ", "Cm")


# ----- data classes --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Configuration:
    """One of the study's mass configurations.

    apparent_mass: m_a (kg), in the parallel-axis terms of (C30)-(C32) only;
    wing_inertia_factors: factors on I_XW, I_YW, I_ZW; wing_mass: whether the wing's mass m_W
    counts in (C28)-(C32) (False: the wing is massless, m_B = m_P).
    """

    name: str
    description: str
    apparent_mass: float = 0.0
    wing_inertia_factors: tuple[float, float, float] = (1.0, 1.0, 1.0)
    wing_mass: bool = True


@dataclass(frozen=True)
class LongitudinalTable:
    """C_X, C_Z, C_m at the confluence (C_m per Q S b) on straight-line segments in alpha (rad)."""

    alpha: tuple[float, ...]
    CX: tuple[float, ...]
    CZ: tuple[float, ...]
    Cm: tuple[float, ...]

    def segment(self, alpha: float) -> tuple[float, float, float, float, float, float]:
        """(C_X0, C_Xalpha, C_Z0, C_Zalpha, C_m0, C_malpha) of the segment holding alpha (rad).

        Raises ModelInputError for an alpha outside the table: the data end there.
        """
        a = self.alpha
        if not (a[0] <= alpha <= a[-1]):
            raise ModelInputError(f"angle of attack alpha = {math.degrees(alpha):.6g} deg is outside the "
                                  f"aerodynamic table [{math.degrees(a[0]):.6g}, {math.degrees(a[-1]):.6g}] deg")
        lo, hi = 0, len(a) - 1
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if a[mid] <= alpha:
                lo = mid
            else:
                hi = mid
        out = []
        for c in (self.CX, self.CZ, self.Cm):
            slope = (c[hi] - c[lo]) / (a[hi] - a[lo])
            out += [c[lo] - slope * a[lo], slope]
        return tuple(out)

    def values(self, alpha: float) -> tuple[float, float, float]:
        """(C_X, C_Z, C_m) at alpha (rad)."""
        x0, xa, z0, za, m0, ma = self.segment(alpha)
        return x0 + xa * alpha, z0 + za * alpha, m0 + ma * alpha


@dataclass(frozen=True)
class MassProperties:
    """The combination's mass m_B (kg, without apparent mass), the confluence from its centre
    of gravity (xi_B, eta_B) (m, (C28), (C29)) and its moments of inertia I_XB, I_YB, I_ZB
    (kg m^2, (C30)-(C32))."""

    m_B: float
    xi_B: float
    eta_B: float
    I_XB: float
    I_YB: float
    I_ZB: float


@dataclass(frozen=True)
class ParawingVehicle:
    """A parawing-payload vehicle in SI units (angles in rad); see the module docstring.

    xi, eta: as the transfer equations use them (from the centre of gravity to the confluence,
    xi positive aft, eta positive up). I_W: the wing's principal moments about its own centre
    of gravity, including its apparent inertia (kg m^2). I_P: the payload's.
    """

    name: str
    l_k: float
    b: float
    S: float
    fabric_areal_density: float
    line_mass: float
    I_W: tuple[float, float, float]
    xi_W: float
    eta_W: float
    m_P: float
    I_P: tuple[float, float, float]
    xi_P: float
    eta_P: float
    wing_loading_stated: float
    wing_loading_tolerance: float
    delta_L_max: float
    lateral_reel_rate: float
    trim_reel_rate: float
    table: LongitudinalTable
    derivatives: Mapping[str, float]
    configurations: Mapping[str, Configuration]
    configuration: str
    sources: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    # ----- derived -------------------------------------------------------------------------------
    @property
    def m_W(self) -> float:
        """Mass of the parawing and its suspension lines (kg): fabric density x S + line mass."""
        return self.fabric_areal_density * self.S + self.line_mass

    @property
    def config(self) -> Configuration:
        return self.configurations[self.configuration]

    @property
    def aspect_ratio(self) -> float:
        return self.b * self.b / self.S

    @property
    def wing_loading(self) -> float:
        """m_B g_e / S (N/m^2) of the full vehicle (wing and payload)."""
        return (self.m_W + self.m_P) * G_E / self.S

    def with_configuration(self, name: str) -> "ParawingVehicle":
        """The same vehicle in the configuration `name` (one of `configurations`)."""
        if name not in self.configurations:
            raise ModelInputError(f"configuration = {name!r}: expected one of "
                                  f"{', '.join(sorted(self.configurations))}")
        return replace(self, configuration=name)

    def position_from_confluence(self, body: str) -> tuple[float, float, float]:
        """Body-axis position (x forward, z down; m) of the centre of gravity of "wing",
        "payload" or "combination" from the confluence: (-xi, 0, -eta)."""
        if body == "wing":
            return (-self.xi_W, 0.0, -self.eta_W)
        if body == "payload":
            return (-self.xi_P, 0.0, -self.eta_P)
        if body == "combination":
            mp = self.mass_properties
            return (-mp.xi_B, 0.0, -mp.eta_B)
        raise ModelInputError(f"body = {body!r}: expected 'wing', 'payload' or 'combination'")

    @functools.cached_property
    def mass_properties(self) -> MassProperties:
        """(C28)-(C32) in the selected configuration (computed once per vehicle: the vehicle
        is immutable, and `with_configuration` makes a new one)."""
        c = self.config
        m_w = self.m_W if c.wing_mass else 0.0
        i_w = tuple(f * i for f, i in zip(c.wing_inertia_factors, self.I_W))
        return combine_mass_properties(m_w, self.xi_W, self.eta_W, i_w, self.m_P, self.xi_P, self.eta_P,
                                       self.I_P, c.apparent_mass)

    def rigid_body_params(self, **kwargs) -> r6.RigidBodyParams:
        """`rigid6dof.RigidBodyParams` of the combination: m_B and (I_XB, I_YB, I_ZB); keyword
        arguments (gm, earth_radius, k_quaternion, gravity) are passed on."""
        mp = self.mass_properties
        return r6.RigidBodyParams(mass=mp.m_B, inertia=(mp.I_XB, mp.I_YB, mp.I_ZB), **kwargs)

    @functools.cached_property
    def primed_lateral(self) -> dict:
        """(C1)-(C9) and (C22)-(C27) at the configuration's centre of gravity (computed once;
        read it, do not change it)."""
        mp = self.mass_properties
        return transfer_lateral(self.derivatives, mp.xi_B / self.b, mp.eta_B / self.b)

    def primed_longitudinal(self, alpha: float) -> dict:
        """(C10)-(C21) on the table segment holding alpha (rad); each segment's transfer is
        computed once (read the result, do not change it)."""
        segment = self.table.segment(alpha)
        cache = self.__dict__.setdefault("_primed_longitudinal", {})
        out = cache.get(segment)
        if out is None:
            mp = self.mass_properties
            out = cache[segment] = transfer_longitudinal(segment, self.derivatives, mp.xi_B / self.b,
                                                         mp.eta_B / self.b)
        return out

    @functools.cached_property
    def _primed_tuples(self) -> tuple:
        """(alpha breakpoints, per segment the primed longitudinal coefficients in `_LON_KEYS`
        order, the primed lateral derivatives in `_LAT_KEYS` order): `primed_longitudinal` and
        `primed_lateral` as tuples, for the loads' step path (computed once per vehicle)."""
        a = self.table.alpha
        lon = tuple(tuple(self.primed_longitudinal(0.5 * (a[i] + a[i + 1]))[k] for k in _LON_KEYS)
                    for i in range(len(a) - 1))
        return a, lon, _lateral_tuple(self.primed_lateral)

    def _primed_segment(self, alpha: float) -> tuple:
        """The primed longitudinal coefficients (`_LON_KEYS` order) of the table segment holding
        alpha (rad), the segment `LongitudinalTable.segment` selects; its error outside the table."""
        a, lon, _ = self._primed_tuples
        if not (a[0] <= alpha <= a[-1]):
            self.table.segment(alpha)        # raises, naming alpha and the table's range
        return lon[min(bisect_right(a, alpha) - 1, len(lon) - 1)]


# ----- appendix C ----------------------------------------------------------------------------------

def combine_mass_properties(m_W, xi_W, eta_W, I_W, m_P, xi_P, eta_P, I_P, m_a=0.0) -> MassProperties:
    """(C28)-(C32): the combination of wing (mass m_W, apparent mass m_a, principal moments I_W
    about its centre of gravity) and payload (m_P, I_P) about the combined centre of gravity.

    xi_B, eta_B are the mass-weighted means of the wing's and the payload's (C28, C29; m_a does
    not move the centre of gravity); the moments are the own moments plus the parallel-axis
    terms, the wing's with m_W + m_a (C30-C32; see the module docstring on (C32)).
    """
    for name, v in (("m_W", m_W), ("m_P", m_P), ("m_a", m_a)):
        if require_finite(name, v) < 0:
            raise ModelInputError(f"{name} = {v} kg: expected a mass >= 0")
    if not m_P > 0:
        raise ModelInputError(f"m_P = {m_P} kg: expected a positive payload mass")
    m_B = m_W + m_P
    xi_B = (m_W * xi_W + m_P * xi_P) / m_B                                  # (C28)
    eta_B = (m_W * eta_W + m_P * eta_P) / m_B                               # (C29)
    mw = m_W + m_a
    I_XB = I_P[0] + m_P * (eta_B - eta_P) ** 2 + I_W[0] + mw * (eta_W - eta_B) ** 2          # (C30)
    I_YB = (I_P[1] + m_P * ((eta_B - eta_P) ** 2 + (xi_B - xi_P) ** 2)
            + I_W[1] + mw * ((eta_W - eta_B) ** 2 + (xi_B - xi_W) ** 2))                       # (C31)
    I_ZB = I_P[2] + m_P * (xi_B - xi_P) ** 2 + I_W[2] + mw * (xi_B - xi_W) ** 2              # (C32)
    return MassProperties(m_B, xi_B, eta_B, I_XB, I_YB, I_ZB)


def transfer_lateral(d: Mapping[str, float], xb: float, eb: float) -> dict:
    """(C1)-(C9), (C22)-(C27): the lateral derivatives at the centre of gravity.

    `d` holds the confluence derivatives by the vehicle file's names; xb = xi_B/b, eb = eta_B/b.
    Returns the primed values under the same names.
    """
    Yb, Yp, Yr = d["CY_beta"], d["CY_p"], d["CY_r"]
    lb, lp, lr = d["Cl_beta"], d["Cl_p"], d["Cl_r"]
    nb, np_, nr = d["Cn_beta"], d["Cn_p"], d["Cn_r"]
    return {
        "CY_beta": Yb,                                                      # (C1)
        "CY_p": Yp - 2.0 * Yb * eb,                                         # (C2)
        "CY_r": Yr + 2.0 * Yb * xb,                                         # (C3)
        "Cl_beta": lb - Yb * eb,                                            # (C4)
        "Cl_p": lp - 2.0 * lb * eb - Yp * eb + 2.0 * Yb * eb * eb,          # (C5)
        "Cl_r": lr + 2.0 * lb * xb - Yr * eb - 2.0 * Yb * xb * eb,          # (C6)
        "Cn_beta": nb + Yb * xb,                                            # (C7)
        "Cn_p": np_ - 2.0 * nb * eb + Yp * xb - 2.0 * Yb * xb * eb,         # (C8)
        "Cn_r": nr + 2.0 * nb * xb + Yr * xb + 2.0 * Yb * xb * xb,          # (C9)
        "CY_dL": d["CY_dL"],                                                # (C22)
        "Cn_dL": d["Cn_dL"] + d["CY_dL"] * xb,                              # (C23)
        "Cl_dL": d["Cl_dL"] - d["CY_dL"] * eb,                              # (C24)
        "CY_beta_absdL": d["CY_beta_absdL"],                                # (C25)
        "Cn_beta_absdL": d["Cn_beta_absdL"] + d["CY_beta_absdL"] * xb,      # (C26)
        "Cl_beta_absdL": d["Cl_beta_absdL"] - d["CY_beta_absdL"] * eb,      # (C27)
    }


def transfer_longitudinal(segment, d: Mapping[str, float], xb: float, eb: float) -> dict:
    """(C10)-(C21): the longitudinal coefficients of one straight-line segment at the centre
    of gravity. `segment` = (C_X0, C_Xalpha, C_Z0, C_Zalpha, C_m0, C_malpha) at the confluence."""
    X0, Xa, Z0, Za, m0, ma = segment
    Xq, Zq, mq = d["CX_q"], d["CZ_q"], d["Cm_q"]
    return {
        "CX_0": X0, "CX_alpha": Xa,                                         # (C10)
        "CX_q": Xq - 2.0 * Xa * xb,                                         # (C11)
        "CZ_0": Z0, "CZ_alpha": Za,                                         # (C12)
        "CZ_q": Zq - 2.0 * Za * xb,                                         # (C13)
        "Cm_0": m0 + X0 * eb - Z0 * xb, "Cm_alpha": ma + Xa * eb - Za * xb,  # (C14)
        "Cm_q": mq - 2.0 * ma * xb + Xq * eb - 2.0 * Xa * xb * eb - Zq * xb + 2.0 * Za * xb * xb,  # (C15)
        "CX_absdL": d["CX_absdL"],                                          # (C16)
        "CZ_absdL": d["CZ_absdL"],                                          # (C17)
        "Cm_absdL": d["Cm_absdL"] + d["CX_absdL"] * eb - d["CZ_absdL"] * xb,  # (C18)
        "CX_dl": d["CX_dl"],                                                # (C19)
        "CZ_dl": d["CZ_dl"],                                                # (C20)
        "Cm_dl": d["Cm_dl"] + d["CX_dl"] * eb - d["CZ_dl"] * xb,            # (C21)
    }


# ----- appendix B: the aerodynamic loads -----------------------------------------------------------

_LON_KEYS = ("CX_0", "CX_alpha", "CX_q", "CX_dl", "CX_absdL", "CZ_0", "CZ_alpha", "CZ_q", "CZ_dl", "CZ_absdL",
             "Cm_0", "Cm_alpha", "Cm_q", "Cm_dl", "Cm_absdL")
_LAT_KEYS = ("CY_beta", "CY_p", "CY_r", "CY_dL", "CY_beta_absdL", "Cl_beta", "Cl_p", "Cl_r", "Cl_dL",
             "Cl_beta_absdL", "Cn_beta", "Cn_p", "Cn_r", "Cn_dL", "Cn_beta_absdL")


def _lateral_tuple(lat: Mapping[str, float]) -> tuple:
    return tuple(lat[k] for k in _LAT_KEYS)


def coefficient_parts(lon: tuple, lat: tuple, alpha: float, beta: float, p_hat: float, q_hat: float,
                      r_hat: float, delta_l: float) -> tuple:
    """The brackets of (B5)-(B7) and (B28)-(B30) split by their lateral input: (base, odd, even),
    each (C_X', C_Y', C_Z', C_l', C_m', C_n'), with C = base + odd Delta_L/l_k + even |Delta_L/l_k|
    (`combine_coefficients`). lon: the primed longitudinal coefficients of alpha's segment in
    `_LON_KEYS` order, lat: the primed lateral derivatives in `_LAT_KEYS` order."""
    X0, Xa, Xq, Xdl, XaL, Z0, Za, Zq, Zdl, ZaL, m0, ma, mq, mdl, maL = lon
    Yb, Yp, Yr, YdL, YbaL, lb, lp, lr, ldL, lbaL, nb, np_, nr, ndL, nbaL = lat
    base = (X0 + Xa * alpha + Xq * q_hat + Xdl * delta_l,                       # (B5)
            Yb * beta + Yp * p_hat + Yr * r_hat,                                # (B6)
            Z0 + Za * alpha + Zq * q_hat + Zdl * delta_l,                       # (B7)
            lb * beta + lp * p_hat + lr * r_hat,                                # (B28)
            m0 + ma * alpha + mq * q_hat + mdl * delta_l,                       # (B29)
            nb * beta + np_ * p_hat + nr * r_hat)                               # (B30)
    odd = (0.0, YdL, 0.0, ldL, 0.0, ndL)
    even = (XaL, YbaL * beta, ZaL, lbaL * beta, maL, nbaL * beta)
    return base, odd, even


def combine_coefficients(parts: tuple, delta_L: float) -> tuple:
    """(C_X', C_Y', C_Z', C_l', C_m', C_n') of `coefficient_parts` at Delta_L/l_k = delta_L."""
    (bX, bY, bZ, bl, bm, bn), (_, oY, _, ol, _, on), (eX, eY, eZ, el, em, en) = parts
    aL = abs(delta_L)
    return (bX + eX * aL, bY + oY * delta_L + eY * aL, bZ + eZ * aL,
            bl + ol * delta_L + el * aL, bm + em * aL, bn + on * delta_L + en * aL)


def aero_coefficients(vehicle: ParawingVehicle, alpha: float, beta: float, p_hat: float, q_hat: float,
                      r_hat: float, delta_L: float, delta_l: float, _lat: dict | None = None) -> tuple:
    """(C_X', C_Y', C_Z', C_l', C_m', C_n') at the centre of gravity, the brackets of (B5)-(B7)
    and (B28)-(B30). Rates are p b/2V_R etc.; delta_L = Delta_L/l_k, delta_l = Delta_l/l_k."""
    lat = _lateral_tuple(_lat) if _lat is not None else vehicle._primed_tuples[2]
    lon = vehicle.primed_longitudinal(alpha)
    parts = coefficient_parts(tuple(lon[k] for k in _LON_KEYS), lat, alpha, beta, p_hat, q_hat, r_hat, delta_l)
    return combine_coefficients(parts, delta_L)


def _control(name: str, value) -> Callable[[float], float]:
    if callable(value):
        def at(t, _f=value):
            v = _f(t)
            if type(v) is float and v - v == 0.0:      # a finite float (x - x is 0 only then)
                return v
            return require_finite(f"{name}(t = {t})", v)
        return at
    v = require_finite(name, value)
    return lambda t: v


def check_air(wind_ned, rho) -> tuple:
    """(wind, rho) validated: the wind the air's velocity over the ground in local NED axes, three
    finite numbers (m/s); rho a positive finite density (kg/m^3) or None. Raises ModelInputError
    naming the value."""
    if type(wind_ned) in (tuple, list) and len(wind_ned) == 3:
        wn, we, wd = wind_ned
        # finite floats pass as they are (x - x is 0 only for a finite x)
        if (type(wn) is float and type(we) is float and type(wd) is float
                and wn - wn == 0.0 and we - we == 0.0 and wd - wd == 0.0
                and (rho is None or (type(rho) is float and rho - rho == 0.0 and rho > 0.0))):
            return (wn, we, wd), rho
    wind = tuple(require_finite(f"wind_ned[{i}]", w) for i, w in enumerate(wind_ned))
    if len(wind) != 3:
        raise ModelInputError(f"wind_ned = {wind_ned!r}: expected 3 components (north, east, down) in m/s")
    if rho is not None:
        rho = require_finite("rho", rho)
        if not rho > 0:
            raise ModelInputError(f"rho = {rho} kg/m^3: expected a positive air density")
    return wind, rho


def load_parts(vehicle: ParawingVehicle, t: float, x, params, wind: tuple, rho: float | None,
               delta_l: float) -> tuple:
    """(Q S, Q S b, `coefficient_parts`) at the `rigid6dof` state x: the aerodynamic loads are
    F_B = Q S (C_X', C_Y', C_Z') and M_B = Q S b (C_l', C_m', C_n') with the coefficients of
    `combine_coefficients`. wind and rho as `check_air` returns them (not checked here); t names
    the time in the error for no airspeed."""
    V, alpha, beta, _ = r6.air_data_unchecked(x, params, wind)
    if not V > 0:
        raise ModelInputError(f"airspeed V_R = {V} m/s at t = {t}: the aerodynamic model needs V_R > 0")
    if rho is None:
        rho = atmosphere(r6.altitude(x, params)).rho
    k = vehicle.b / (2.0 * V)
    parts = coefficient_parts(vehicle._primed_segment(alpha), vehicle._primed_tuples[2], alpha, beta,
                              x[10] * k, x[11] * k, x[12] * k, delta_l)
    qs = 0.5 * rho * V * V * vehicle.S
    return qs, qs * vehicle.b, parts


def make_loads(vehicle: ParawingVehicle, delta_L=0.0, delta_l=0.0, wind_ned=(0.0, 0.0, 0.0),
               rho: float | None = None) -> Callable:
    """A ``loads(t, x, params) -> (F_B, M_B)`` for `rigid6dof.rhs`: the aerodynamic force (N) and
    moment (N m) about the centre of gravity in body axes, (B5)-(B7), (B28)-(B30), with
    Q = rho V_R^2 / 2 (B36) and V_R, alpha, beta from `rigid6dof.air_data` (B37)-(B42).

    delta_L: Delta_L/l_k, lateral (tip lines; positive = right roll by shortening the right
    tip line), and delta_l: Delta_l/l_k, longitudinal trim (rear keel line): numbers or
    functions of t. wind_ned: the air's velocity over the ground in local NED axes (m/s).
    rho: air density (kg/m^3), or None for the 1962 U.S. Standard Atmosphere at the state's
    altitude. The transferred lateral derivatives are computed once (they are constants of
    the configuration); the longitudinal ones per segment.
    """
    dL_of_t, dl_of_t = _control("delta_L", delta_L), _control("delta_l", delta_l)
    wind, rho = check_air(wind_ned, rho)
    vehicle._primed_tuples          # the transferred derivatives, computed once per vehicle

    def loads(t, x, params):
        qs, qsb, parts = load_parts(vehicle, t, x, params, wind, rho, dl_of_t(t))
        C = combine_coefficients(parts, dL_of_t(t))
        return (qs * C[0], qs * C[1], qs * C[2]), (qsb * C[3], qsb * C[4], qsb * C[5])

    return loads


# ----- steady flight -------------------------------------------------------------------------------

Z_NAMES = ("u", "v", "w", "p", "q", "r", "phi", "theta")


def _local_ned(x, params):
    lat = math.atan2(x[2], x[0]) if params.gravity == "spherical" else 0.0
    return r6.ned_from_fixed(x[1], lat)


def body_coordinates(x, params, wind_ned=(0.0, 0.0, 0.0)) -> list:
    """z = (u, v, w, p, q, r, phi, theta) of a `rigid6dof` state: the air-relative body-axis
    velocity (m/s), the body rates (rad/s) and the bank and pitch Euler angles relative to the
    local NED axes (rad)."""
    _, _, _, uvw = r6.air_data(x, params, wind_ned)
    a = r6.direction_cosines(*x[6:10])
    ned = _local_ned(x, params)
    # [Gamma_NED-B] = [Gamma_I-B][Gamma_I-NED]^T
    m = tuple(tuple(sum(a[i][k] * ned[j][k] for k in range(3)) for j in range(3)) for i in range(3))
    phi, theta, _ = r6.euler_angles(m)
    return [*uvw, x[10], x[11], x[12], phi, theta]


def state_from_body(z, params, altitude: float, wind_ned=(0.0, 0.0, 0.0), psi: float = 0.0) -> list:
    """The `rigid6dof` state at `altitude` (m) with z = (u, v, w, p, q, r, phi, theta) (see
    `body_coordinates`) and heading psi (rad)."""
    u, v, w, p, q, r, phi, theta = (float(a) for a in z)
    c = r6.euler_dcm(phi, theta, psi)           # NED -> body
    v_air = [c[0][i] * u + c[1][i] * v + c[2][i] * w for i in range(3)]
    v_ned = [v_air[i] + wind_ned[i] for i in range(3)]
    return r6.initial_state(params, altitude, velocity_ned=v_ned, euler_ned=(phi, theta, psi),
                            body_rates=(p, q, r))


def body_rates_of_change(z, loads, params, altitude: float, wind_ned=(0.0, 0.0, 0.0),
                         eps: float = 1e-2) -> list:
    """dz/dt of `rigid6dof.rhs` at z: the state's derivative mapped to the body coordinates by a
    central difference along the flow, (z(x + eps x') - z(x - eps x')) / (2 eps)."""
    x = state_from_body(z, params, altitude, wind_ned)
    xd = r6.rhs(0.0, x, loads, params)
    zp = body_coordinates([a + eps * b for a, b in zip(x, xd)], params, wind_ned)
    zm = body_coordinates([a - eps * b for a, b in zip(x, xd)], params, wind_ned)
    out = [(a - b) / (2.0 * eps) for a, b in zip(zp, zm)]
    for i in (6,):   # bank angle: unwrap across +-pi
        d = zp[i] - zm[i]
        if abs(d) > math.pi:
            out[i] = (d - math.copysign(2.0 * math.pi, d)) / (2.0 * eps)
    return out


@dataclass(frozen=True)
class Trim:
    """A steady flight of the vehicle: the fixed point z of `body_rates_of_change`.

    Angles in rad, rates in rad/s, speeds in m/s. glide_speed: horizontal speed over the ground
    (still air: through the air); sink_rate: positive down; glide_angle: atan(sink/glide_speed);
    turn_rate: psi' (positive right); turn_radius: glide_speed / |turn_rate| (inf when straight).
    eigenvalues: of the Jacobian of dz/dt (z = u, v, w, p, q, r, phi, theta; heading and
    position are ignorable and left out), `jacobian` that matrix, `x` the rigid6dof state.
    """

    delta_L: float
    delta_l: float
    V_R: float
    alpha: float
    beta: float
    phi: float
    theta: float
    p: float
    q: float
    r: float
    glide_speed: float
    sink_rate: float
    glide_angle: float
    turn_rate: float
    turn_radius: float
    residual: float
    z: tuple
    x: tuple
    jacobian: tuple
    eigenvalues: tuple

    @property
    def stable(self) -> bool:
        return all(ev.real < 0 for ev in self.eigenvalues)


def _z_of(y):
    V, alpha, beta, p, q, r, phi, theta = y
    return [V * math.cos(alpha) * math.cos(beta), V * math.sin(beta), V * math.sin(alpha) * math.cos(beta),
            p, q, r, phi, theta]


def _residual_scale(V, b):
    # accelerations in g, angular accelerations and attitude rates in units of V/b
    w = V / b
    return [1.0 / G_E] * 3 + [1.0 / (w * w)] * 3 + [1.0 / w] * 2


def jacobian(z, loads, params, altitude, wind_ned=(0.0, 0.0, 0.0)) -> list:
    """d(dz/dt)/dz by central differences (rows: dz/dt components; columns: z components)."""
    V = math.sqrt(z[0] ** 2 + z[1] ** 2 + z[2] ** 2)
    steps = [1e-4 * V] * 3 + [1e-5] * 3 + [1e-5] * 2
    cols = []
    for j, h in enumerate(steps):
        zp, zm = list(z), list(z)
        zp[j] += h
        zm[j] -= h
        fp = body_rates_of_change(zp, loads, params, altitude, wind_ned)
        fm = body_rates_of_change(zm, loads, params, altitude, wind_ned)
        cols.append([(a - b) / (2.0 * h) for a, b in zip(fp, fm)])
    return [[cols[j][i] for j in range(8)] for i in range(8)]


TRIM_TOLERANCE = 1e-7        # largest scaled residual of an accepted `steady_flight`
_TRIM_STEP = 0.01            # its continuation step in Delta_L/l_k from the glide to a turn


def glide_guess(vehicle: ParawingVehicle, params: r6.RigidBodyParams, rho: float) -> tuple:
    """A start for the steady-flight solvers, (V_R, alpha, beta, p, q, r, phi, theta): the glide
    at the alpha = 30 deg datum, its airspeed where the resultant force carries the weight and
    its pitch alpha minus the glide angle atan(C_D / C_L)."""
    a = ALPHA_TRIM_NOMINAL
    CX, CZ, _ = vehicle.table.values(a)
    CL, CD = -CZ * math.cos(a) + CX * math.sin(a), -CX * math.cos(a) - CZ * math.sin(a)
    V0 = math.sqrt(2.0 * params.mass * G_E / (rho * vehicle.S * math.hypot(CL, CD)))
    return (V0, a, 0.0, 0.0, 0.0, 0.0, 0.0, a - math.atan2(CD, CL))


def steady_flight(vehicle: ParawingVehicle, params: r6.RigidBodyParams, delta_L: float, delta_l: float,
                rho: float, altitude: float):
    """(z, residual) of the steady flight at Delta_L/l_k = delta_L, Delta_l/l_k = delta_l in still
    air at density rho (kg/m3) and `altitude` (m): the fixed point of `parawing.body_rates_of_change`
    in (V_R, alpha, beta, p, q, r, phi, theta), by Levenberg-Marquardt without numpy, continued from
    the glide in steps of 0.01 in delta_L. Raises ModelInputError naming the flight when none is found."""
    y = list(glide_guess(vehicle, params, rho))
    n = max(1, int(math.ceil(abs(delta_L) / _TRIM_STEP - 1e-9)))
    res = math.inf
    for k in range(1, n + 1):
        dL = delta_L * k / n
        loads = make_loads(vehicle, dL, delta_l, rho=rho)

        def fun(yy, loads=loads):
            try:
                f = body_rates_of_change(_z_of(yy), loads, params, altitude)
            except ModelInputError:
                return [1e3] * 8
            return [a * s for a, s in zip(f, _residual_scale(yy[0], vehicle.b))]

        scale = [max(abs(y[0]), 1.0), 0.1, 0.1, 0.05, 0.05, 0.05, 0.1, 0.1]

        def jac(yy, fun=fun, scale=scale):
            cols = []
            for j in range(8):
                step = 1e-6 * scale[j]
                yp, ym = list(yy), list(yy)
                yp[j] += step
                ym[j] -= step
                cols.append([(p - m) / (2.0 * step) for p, m in zip(fun(yp), fun(ym))])
            return cols

        try:
            sol = least_squares_lm(fun, jac, y, ftol=1e-15, xtol=1e-15, gtol=1e-15, max_nfev=400)
        except (ValueError, LinAlgError) as exc:
            raise ModelInputError(f"parawing {vehicle.name!r}: no steady flight found at Delta_L/l_k = "
                                  f"{delta_L}, Delta_l/l_k = {delta_l}, rho = {rho} kg/m3: {exc}") from None
        y = sol.x
        res = max(abs(v) for v in sol.fun)
        if not res < TRIM_TOLERANCE:
            raise ModelInputError(f"parawing {vehicle.name!r}: no steady flight found at Delta_L/l_k = "
                                  f"{dL:.6g}, Delta_l/l_k = {delta_l}, rho = {rho} kg/m3 (residual {res:.3g})")
    return _z_of(y), res


def trim(vehicle: ParawingVehicle, delta_L: float = 0.0, delta_l: float = 0.0, altitude: float = 0.0,
         rho: float | None = None, guess=None, params: r6.RigidBodyParams | None = None,
         tol: float = 1e-10) -> Trim:
    """The steady flight at constant Delta_L/l_k and Delta_l/l_k: dz/dt = 0 of `rigid6dof.rhs`
    with the vehicle's `make_loads` (still air), solved for (V_R, alpha, beta, p, q, r, phi,
    theta). `guess` is such an 8-tuple (default: a glide at alpha = 30 deg). Raises
    ModelInputError when no steady flight is found from the guess."""
    import numpy as np
    from scipy.optimize import least_squares

    dL, dl = require_finite("delta_L", delta_L), require_finite("delta_l", delta_l)
    params = params if params is not None else vehicle.rigid_body_params()
    h = require_finite("altitude", altitude)
    dens = rho if rho is not None else None
    loads = make_loads(vehicle, dL, dl, rho=dens)
    if guess is None:
        guess = glide_guess(vehicle, params, dens if dens is not None else 1.225)
    y0 = np.array([float(g) for g in guess])
    b = vehicle.b

    def fun(y):
        try:
            f = body_rates_of_change(_z_of(y), loads, params, h)
        except ModelInputError:
            return np.full(8, 1e3)
        return np.array(f) * np.array(_residual_scale(y[0], b))

    sol = least_squares(fun, y0, x_scale=[y0[0], 0.1, 0.1, 0.05, 0.05, 0.05, 0.1, 0.1], xtol=1e-14,
                        ftol=1e-15, gtol=1e-15, max_nfev=400)
    res = float(np.max(np.abs(sol.fun)))
    if not res < max(tol, 1e-7):
        raise ModelInputError(f"no steady flight found at delta_L = {dL}, delta_l = {dl} from the guess "
                              f"{tuple(round(float(g), 6) for g in guess)}: residual {res:.3g}")
    y = sol.x
    z = _z_of(y)
    x = state_from_body(z, params, h)
    out = r6.outputs(0.0, x, params)
    vn = out["v_ned"][0]
    vh = math.hypot(vn[0], vn[1])
    phi, theta = z[6], z[7]
    psid = (z[4] * math.sin(phi) + z[5] * math.cos(phi)) / math.cos(theta)
    J = jacobian(z, loads, params, h)
    ev = tuple(complex(e) for e in sorted(np.linalg.eigvals(np.array(J)), key=lambda e: (e.real, e.imag)))
    return Trim(delta_L=dL, delta_l=dl, V_R=float(y[0]), alpha=float(y[1]), beta=float(y[2]), phi=phi,
                theta=theta, p=z[3], q=z[4], r=z[5], glide_speed=vh, sink_rate=float(vn[2]),
                glide_angle=math.atan2(float(vn[2]), vh), turn_rate=psid,
                turn_radius=(vh / abs(psid)) if abs(psid) > 1e-12 else math.inf, residual=res,
                z=tuple(z), x=tuple(x), jacobian=tuple(tuple(r) for r in J), eigenvalues=ev)


def trim_glide(vehicle: ParawingVehicle, delta_l: float = 0.0, **kwargs) -> Trim:
    """The steady straight glide (Delta_L = 0)."""
    return trim(vehicle, 0.0, delta_l, **kwargs)


def trim_turn(vehicle: ParawingVehicle, delta_L: float, delta_l: float = 0.0, steps: int | None = None,
              **kwargs) -> Trim:
    """The steady turn at Delta_L/l_k = delta_L, followed from the glide by continuation in
    Delta_L (`steps` intermediate trims, default one per 0.01)."""
    dL = require_finite("delta_L", delta_L)
    n = steps if steps is not None else max(1, int(math.ceil(abs(dL) / 0.01)))
    guess = kwargs.pop("guess", None)
    t = None
    for k in range(1, n + 1):
        t = trim(vehicle, dL * k / n, delta_l, guess=guess, **kwargs)
        guess = (t.V_R, t.alpha, t.beta, t.p, t.q, t.r, t.phi, t.theta)
    return t


# ----- the vehicle file ----------------------------------------------------------------------------

def _get(doc: Mapping[str, Any], dotted: str):
    return get_field(doc, dotted, _WHAT)


def _number(dotted, v):
    return finite_number(dotted, v, _WHAT)


def _entry(doc, dotted, kind, shape, lo=-math.inf, hi=math.inf, why=""):
    raw, scale, unit, source = unit_entry(doc, dotted, _UNITS[kind], _WHAT)
    if shape == _S:
        vals = [_number(dotted, raw) * scale]
    else:
        if not isinstance(raw, list) or len(raw) != 3:
            raise VehicleFileError(f"{_WHAT}: field '{dotted}' must be a list of 3 numbers, got {raw!r}")
        vals = [_number(dotted, a) * scale for a in raw]
    for v in vals:
        if not (lo <= v <= hi):
            raise VehicleFileError(f"{_WHAT}: field '{dotted}' = {raw} {unit} is outside the plausible "
                                   f"range [{lo}, {hi}] (SI){': ' + why if why else ''}")
    return (vals[0] if shape == _S else tuple(vals)), source


def _table(doc) -> LongitudinalTable:
    t = _get(doc, "aero.longitudinal")
    if not str(t.get("source", "")).strip():
        raise VehicleFileError("parawing file: 'aero.longitudinal' has no source")
    alpha_deg = _get(doc, "aero.longitudinal.alpha_deg")
    if not isinstance(alpha_deg, list) or len(alpha_deg) < 2:
        raise VehicleFileError("parawing file: 'aero.longitudinal.alpha_deg' must be a list of at least 2 angles")
    a = [_number("aero.longitudinal.alpha_deg", v) for v in alpha_deg]
    for i in range(1, len(a)):
        if not a[i] > a[i - 1]:
            raise VehicleFileError(f"parawing file: 'aero.longitudinal.alpha_deg' is not strictly increasing "
                                   f"at index {i} ({a[i - 1]} then {a[i]} deg)")
    if a[0] > 0.0 or a[-1] < 60.0:
        raise VehicleFileError(f"parawing file: 'aero.longitudinal.alpha_deg' spans {a[0]}..{a[-1]} deg; "
                               f"expected at least 0..60 deg (around the 30 deg trim)")
    cols = {}
    for key in _TABLE_KEYS:
        row = _get(doc, f"aero.longitudinal.{key}")
        if not isinstance(row, list) or len(row) != len(a):
            raise VehicleFileError(f"parawing file: 'aero.longitudinal.{key}' must have {len(a)} values (one "
                                   f"per alpha), got {len(row) if isinstance(row, list) else row!r}")
        cols[key] = tuple(_number(f"aero.longitudinal.{key}", v) for v in row)
        if any(abs(v) > 10.0 for v in cols[key]):
            raise VehicleFileError(f"parawing file: 'aero.longitudinal.{key}' has a value beyond +-10: "
                                   f"{max(cols[key], key=abs)}; expected coefficients of order 1")
    return LongitudinalTable(alpha=tuple(v * _DEG for v in a), **cols)


def _configurations(doc) -> dict:
    confs = _get(doc, "configurations")
    if not isinstance(confs, Mapping) or not confs:
        raise VehicleFileError("parawing file: 'configurations' must hold at least one configuration")
    out = {}
    for name, c in confs.items():
        base = f"configurations.{name}"
        if not isinstance(c, Mapping):
            raise VehicleFileError(f"parawing file: '{base}' must be a table")
        m_a, _ = _entry(doc, f"{base}.apparent_mass", "mass", _S, 0.0, 1e6, "a mass is not negative")
        f, _ = _entry(doc, f"{base}.wing_inertia_factors", "nondim", _V3, 0.0, 10.0,
                      "factors on moments of inertia are not negative")
        wm = _get(doc, f"{base}.wing_mass")
        if not isinstance(wm, Mapping) or not isinstance(wm.get("value"), bool) or not str(wm.get("source", "")).strip():
            raise VehicleFileError(f"parawing file: field '{base}.wing_mass' = {wm!r}; expected "
                                   f"{{ value = true or false, source = \"...\" }}")
        out[name] = Configuration(name=name, description=str(c.get("description", "")), apparent_mass=m_a,
                                  wing_inertia_factors=f, wing_mass=wm["value"])
    return out


def parawing_from_dict(doc: Mapping[str, Any], configuration: str | None = None) -> ParawingVehicle:
    """Build and validate a ParawingVehicle from a parsed vehicle file (see `load_parawing`)."""
    v, src = {}, {}
    for key, (kind, (lo, hi), shape, why) in _FIELDS.items():
        v[key], src[key] = _entry(doc, key, kind, shape, lo, hi, why)
    table = _table(doc)
    confs = _configurations(doc)
    head = doc.get("vehicle", {})
    name = str(head.get("name", "unnamed"))
    conf = configuration if configuration is not None else str(head.get("configuration", ""))
    if conf not in confs:
        raise VehicleFileError(f"parawing file: configuration {conf!r} is not one of the file's "
                               f"configurations ({', '.join(sorted(confs))})")
    ar = v["wing.span"] ** 2 / v["wing.area"]
    if not 1.0 <= ar <= 10.0:
        raise VehicleFileError(f"parawing file: wing.span = {v['wing.span']} m and wing.area = {v['wing.area']} m^2 "
                               f"give a flat aspect ratio b^2/S = {ar:.4g}; expected 1..10 (a parawing)")
    veh = ParawingVehicle(
        name=name, l_k=v["wing.keel_length"], b=v["wing.span"], S=v["wing.area"],
        fabric_areal_density=v["wing.fabric_areal_density"], line_mass=v["wing.line_mass"],
        I_W=v["wing.inertia"], xi_W=v["wing.xi_W"], eta_W=v["wing.eta_W"], m_P=v["payload.mass"],
        I_P=v["payload.inertia"], xi_P=v["payload.xi_P"], eta_P=v["payload.eta_P"],
        wing_loading_stated=v["loading.wing_loading"], wing_loading_tolerance=v["loading.tolerance"],
        delta_L_max=v["controls.delta_L_max"], lateral_reel_rate=v["controls.lateral_reel_rate"],
        trim_reel_rate=v["controls.trim_reel_rate"], table=table,
        derivatives={k.split(".", 1)[1]: v[k] for k in _FIELDS if k.startswith("aero.")},
        configurations=confs, configuration=conf, sources=src)
    wl = veh.wing_loading
    if abs(wl - veh.wing_loading_stated) > veh.wing_loading_tolerance:
        raise VehicleFileError(
            f"parawing file: the masses give a wing loading m_B g_e / S = {wl:.4f} N/m^2 (m_W = {veh.m_W:.4g} kg, "
            f"payload.mass = {veh.m_P:.6g} kg, wing.area = {veh.S:.6g} m^2), which differs from "
            f"loading.wing_loading = {veh.wing_loading_stated} N/m^2 by more than loading.tolerance = "
            f"{veh.wing_loading_tolerance} N/m^2")
    try:
        for c in confs:
            veh.with_configuration(c).rigid_body_params()
    except ModelInputError as exc:
        raise VehicleFileError(f"parawing file: configuration {c!r}: {exc}") from None
    return veh


def load_parawing(path: str | Path | None = None, configuration: str | None = None) -> ParawingVehicle:
    """Load and validate a parawing vehicle file: a path, or "parawing40" / "parawing7" (the
    shipped files; None is "parawing40"). `configuration` overrides the file's default."""
    if path is None:
        path = PARAWING40_FILE
    elif str(path) in VEHICLE_FILES:
        path = VEHICLE_FILES[str(path)]
    if Path(path) in VEHICLE_FILES.values():
        # a shipped file, from whichever copy of the package still holds it (files.package_file)
        path = package_file(__package__, "data", Path(path).name)
    p = Path(path)
    doc = read_vehicle_document(p)
    try:
        return parawing_from_dict(doc, configuration)
    except VehicleFileError as exc:
        raise VehicleFileError(f"{p}: {exc}") from None


__all__ = ["ParawingVehicle", "Configuration", "LongitudinalTable", "MassProperties", "Trim",
           "combine_mass_properties", "transfer_lateral", "transfer_longitudinal", "aero_coefficients",
           "coefficient_parts", "combine_coefficients", "load_parts", "check_air",
           "make_loads", "trim", "trim_glide", "trim_turn", "body_coordinates", "state_from_body",
           "body_rates_of_change", "jacobian", "load_parawing", "parawing_from_dict", "PARAWING40_FILE",
           "PARAWING7_FILE", "DERIVATIVE_NAMES", "ALPHA_TRIM_NOMINAL", "Z_NAMES"]
