"""Vehicle description: loading, validation and the derived quantities the dynamics use.

A vehicle file (TOML) gives every number as ``{ value = ..., unit = "...", source = "..." }``.
Loading checks the unit of every field against what the field is (angles may be
"deg" or "rad", per-angle derivatives "1/rad" or "1/deg"), that each value is finite
and physically plausible, and that the aerodynamic tables are well formed. Errors
name the field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from .apparent_mass import ApparentMass, lissaman_brown_per_rho
from .errors import VehicleFileError
from .files import MIB, package_file, read_small_text
from .numerics import eigvalsh


DATA_DIR = Path(__file__).parent / "data"
DEFAULT_VEHICLE_FILE = DATA_DIR / "toglia135.toml"
# a vehicle file is a few kB: a file a thousand times larger is not one
MAX_VEHICLE_FILE_BYTES = 1 * MIB

_DEG = math.pi / 180.0

# field -> (kind, plausible range in SI, shape); kind decides the accepted units.
# The ranges are wide (they admit a 1 kg drone parafoil and a 10 t cargo system)
# but catch unit mistakes: a chord in mm, an angle in rad given as deg, ...
_SCALAR, _VEC3, _MAT3 = "scalar", "vec3", "mat3"
_UNITS = {
    "mass": {"kg": 1.0},
    "inertia": {"kg m^2": 1.0},
    "length": {"m": 1.0},
    "area": {"m^2": 1.0},
    "volume": {"m^3": 1.0},
    "angle": {"rad": 1.0, "deg": _DEG},
    "nondim": {"1": 1.0},
    "per_angle": {"1/rad": 1.0, "1/deg": 1.0 / _DEG},
    "stiffness": {"N m/rad": 1.0},
    "damping": {"N m s/rad": 1.0},
}
_FIELDS: dict[str, tuple[str, tuple[float, float], str]] = {
    "payload.mass": ("mass", (0.1, 2e4), _SCALAR),
    "payload.inertia": ("inertia", (1e-6, 1e6), _MAT3),
    "payload.r_cb": ("length", (-20.0, 20.0), _VEC3),
    "payload.S_b": ("area", (0.0, 100.0), _SCALAR),
    "payload.CD_b": ("nondim", (0.0, 3.0), _SCALAR),
    "canopy.mass": ("mass", (0.01, 2e3), _SCALAR),
    "canopy.inertia": ("inertia", (1e-6, 1e7), _MAT3),
    "canopy.span": ("length", (0.3, 100.0), _SCALAR),
    "canopy.chord": ("length", (0.1, 50.0), _SCALAR),
    "canopy.thickness": ("length", (0.005, 10.0), _SCALAR),
    "canopy.arc_height": ("length", (0.0, 50.0), _SCALAR),
    "canopy.area": ("area", (0.05, 5000.0), _SCALAR),
    "canopy.R_p": ("length", (0.1, 200.0), _SCALAR),
    "canopy.r_pa": ("length", (-50.0, 50.0), _VEC3),
    "canopy.enclosed_volume": ("volume", (0.0, 5e4), _SCALAR),
    "canopy.rigging_angle": ("angle", (-0.5, 0.5), _SCALAR),
    "joint.yaw_stiffness": ("stiffness", (0.0, 1e6), _SCALAR),
    "joint.yaw_damping": ("damping", (0.0, 1e6), _SCALAR),
    "aero.CL_da": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.CD_da": ("nondim", (0.0, 5.0), _SCALAR),
    "aero.Cm_da": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.CY_beta": ("per_angle", (-5.0, 5.0), _SCALAR),
    "aero.CY_r": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.CY_da": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.Cl_beta": ("per_angle", (-5.0, 5.0), _SCALAR),
    "aero.Cl_p": ("nondim", (-10.0, 0.0), _SCALAR),
    "aero.Cl_r": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.Cl_da": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.Cm_q": ("nondim", (-50.0, 0.0), _SCALAR),
    "aero.Cn_beta": ("per_angle", (-5.0, 5.0), _SCALAR),
    "aero.Cn_p": ("nondim", (-5.0, 5.0), _SCALAR),
    "aero.Cn_r": ("nondim", (-10.0, 0.0), _SCALAR),
    "aero.Cn_da": ("nondim", (-5.0, 5.0), _SCALAR),
}
_TABLE_NAMES = ("CL", "CD", "Cm")
_TABLE_LEVELS = ("zero", "half", "full")


@dataclass(frozen=True)
class AeroTables:
    """CL, CD, Cm_c/4 on a strictly increasing alpha grid [rad] at brake levels delta_s."""

    alpha: tuple[float, ...]
    delta_s: tuple[float, ...]
    CL: tuple[tuple[float, ...], ...]
    CD: tuple[tuple[float, ...], ...]
    Cm: tuple[tuple[float, ...], ...]


@dataclass(frozen=True)
class Vehicle:
    """A parafoil-payload vehicle in SI units (angles in rad).

    Frames: NED inertial; payload and canopy body axes x forward, y right, z down.
    ``r_cb``: joint C -> payload CG, payload axes. ``R_p``: distance joint C ->
    canopy CG; with the rigging angle mu (positive nose down) the canopy CG sits
    at r_cp = (-R_p sin mu, 0, -R_p cos mu) in canopy axes. ``r_pa``: canopy CG ->
    aerodynamic centre, canopy axes.
    """

    name: str
    m_b: float
    I_b: tuple[tuple[float, ...], ...]
    r_cb: tuple[float, float, float]
    S_b: float
    CD_b: float
    m_s: float                      # canopy structural mass (fabric, lines)
    I_s: tuple[tuple[float, ...], ...]
    b: float
    c: float
    t: float
    arc_height: float
    S_p: float
    R_p: float
    r_pa: tuple[float, float, float]
    V_air: float                    # enclosed air volume
    mu: float
    K_yaw: float
    C_yaw: float
    CL_da: float
    CD_da: float
    Cm_da: float
    CY_beta: float
    CY_r: float
    CY_da: float
    Cl_beta: float
    Cl_p: float
    Cl_r: float
    Cl_da: float
    Cm_q: float
    Cn_beta: float
    Cn_p: float
    Cn_r: float
    Cn_da: float
    tables: AeroTables
    # whether the canopy moment includes the Munk moment of the apparent mass, -v x (M_F v);
    # off when the static Cm table is taken to contain it already
    munk_moment: bool = False
    sources: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    # ----- derived -----------------------------------------------------------------
    @property
    def r_cp(self) -> tuple[float, float, float]:
        """Joint C -> canopy CG in canopy axes [m], from R_p and the rigging angle."""
        return (-self.R_p * math.sin(self.mu), 0.0, -self.R_p * math.cos(self.mu))

    @property
    def apparent_mass_per_rho(self) -> ApparentMass:
        return lissaman_brown_per_rho(self.b, self.c, self.t, self.arc_height)

    def with_rigging(self, mu: float) -> "Vehicle":
        """The same vehicle rigged at angle mu [rad] (positive nose down)."""
        if not (math.isfinite(mu) and -0.5 <= mu <= 0.5):
            raise VehicleFileError(f"rigging angle mu = {mu!r} rad is outside [-0.5, 0.5] rad "
                                   f"(about -28.6..28.6 deg)")
        return replace(self, mu=float(mu))

    def scaled(self, **factors: float) -> "Vehicle":
        """A copy with named scalar fields multiplied by factors (model mismatch studies)."""
        changes = {}
        for name, f in factors.items():
            v = getattr(self, name, None)
            if not isinstance(v, float):
                raise VehicleFileError(f"cannot scale vehicle field {name!r}: not a scalar parameter")
            changes[name] = v * float(f)
        return replace(self, **changes)

    @property
    def weight(self) -> float:
        """Weight of the structure carried by the air [N] (the enclosed air is buoyant)."""
        return (self.m_b + self.m_s) * 9.80665


# ----- loading ---------------------------------------------------------------------------

def get_field(doc: Mapping[str, Any], dotted: str, what: str = "vehicle file"):
    """The node at a dotted path of a vehicle document; VehicleFileError naming it if missing
    (`what` names the kind of file in the message)."""
    node: Any = doc
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise VehicleFileError(f"{what}: missing field '{dotted}'")
        node = node[part]
    return node


def finite_number(dotted, v, what: str = "vehicle file") -> float:
    """v as a float, or VehicleFileError naming the field when it is not a finite number."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise VehicleFileError(f"{what}: field '{dotted}' has value {v!r}; expected a finite number")
    return float(v)


def unit_entry(doc: Mapping[str, Any], dotted: str, accepted: Mapping[str, float],
               what: str = "vehicle file") -> tuple[Any, float, str, str]:
    """(raw value, SI scale, unit, source) of a field written { value, unit, source }, with its
    unit one of `accepted` (unit -> factor to SI); VehicleFileError naming the field otherwise."""
    entry = get_field(doc, dotted, what)
    if not isinstance(entry, Mapping) or "value" not in entry or "unit" not in entry:
        raise VehicleFileError(f"{what}: field '{dotted}' must be a table "
                               f"{{ value = ..., unit = \"...\", source = \"...\" }}")
    if not str(entry.get("source", "")).strip():
        raise VehicleFileError(f"{what}: field '{dotted}' has no source")
    unit = str(entry["unit"]).strip()
    if unit not in accepted:
        raise VehicleFileError(f"{what}: field '{dotted}' has unit {unit!r}; "
                               f"expected one of {sorted(accepted)}")
    return entry["value"], accepted[unit], unit, str(entry["source"])


def _field(doc, dotted):
    kind, (lo, hi), shape = _FIELDS[dotted]
    raw, scale, unit, _source = unit_entry(doc, dotted, _UNITS[kind])
    if shape == _SCALAR:
        v = finite_number(dotted, raw) * scale
        if not (lo <= v <= hi):
            raise VehicleFileError(f"vehicle file: field '{dotted}' = {raw} {unit} is outside the "
                                   f"plausible range [{lo}, {hi}] (SI); check the value and unit")
        return v
    if shape == _VEC3:
        if not isinstance(raw, list) or len(raw) != 3:
            raise VehicleFileError(f"vehicle file: field '{dotted}' must be a list of 3 numbers, got {raw!r}")
        vec = tuple(finite_number(dotted, x) * scale for x in raw)
        if any(not (lo <= x <= hi) for x in vec):
            raise VehicleFileError(f"vehicle file: field '{dotted}' = {raw} {unit} is outside the "
                                   f"plausible range [{lo}, {hi}] (SI)")
        return vec
    # 3x3 inertia: symmetric positive definite, triangle inequality
    if (not isinstance(raw, list) or len(raw) != 3
            or any(not isinstance(r, list) or len(r) != 3 for r in raw)):
        raise VehicleFileError(f"vehicle file: field '{dotted}' must be a 3x3 list of lists, got {raw!r}")
    mat = [[finite_number(dotted, x) * scale for x in row] for row in raw]
    # symmetric to rtol 1e-9, atol 1e-12 (numpy.allclose(mat, mat.T, 1e-9, 1e-12))
    if any(abs(mat[i][j] - mat[j][i]) > 1e-12 + 1e-9 * abs(mat[j][i]) for i in range(3) for j in range(3)):
        raise VehicleFileError(f"vehicle file: field '{dotted}' is not symmetric: {raw}")
    eig = eigvalsh(mat)              # the principal moments, ascending
    if eig[0] <= 0 or not (lo <= eig[-1] <= hi):
        raise VehicleFileError(f"vehicle file: field '{dotted}' has principal moments {eig}; "
                               f"expected positive values within [{lo}, {hi}] kg m^2")
    d = [mat[i][i] for i in range(3)]
    if d[0] > d[1] + d[2] + 1e-9 or d[1] > d[0] + d[2] + 1e-9 or d[2] > d[0] + d[1] + 1e-9:
        raise VehicleFileError(f"vehicle file: field '{dotted}' violates the triangle inequality of "
                               f"moments of inertia ({d}): no rigid body has these")
    return tuple(tuple(float(x) for x in row) for row in mat)


def _tables(doc) -> AeroTables:
    t = get_field(doc, "aero.tables")
    if not str(t.get("source", "")).strip():
        raise VehicleFileError("vehicle file: 'aero.tables' has no source")
    alpha_deg = get_field(doc, "aero.tables.alpha_deg")
    if not isinstance(alpha_deg, list) or len(alpha_deg) < 2:
        raise VehicleFileError("vehicle file: 'aero.tables.alpha_deg' must be a list of at least 2 angles")
    alpha = [finite_number("aero.tables.alpha_deg", a) for a in alpha_deg]
    for i in range(1, len(alpha)):
        if not alpha[i] > alpha[i - 1]:
            raise VehicleFileError(f"vehicle file: 'aero.tables.alpha_deg' is not strictly increasing at "
                                   f"index {i} ({alpha[i - 1]} then {alpha[i]} deg)")
    if alpha[0] > -20.0 or alpha[-1] < 80.0:
        raise VehicleFileError(f"vehicle file: 'aero.tables.alpha_deg' spans {alpha[0]}..{alpha[-1]} deg; "
                               f"it must cover at least -20..80 deg (through stall)")
    ds = get_field(doc, "aero.tables.delta_s")
    if ds != [0.0, 0.5, 1.0]:
        raise VehicleFileError(f"vehicle file: 'aero.tables.delta_s' = {ds!r}; expected [0.0, 0.5, 1.0] "
                               f"(zero, half and full brake)")
    out = {}
    for name in _TABLE_NAMES:
        rows = []
        for level in _TABLE_LEVELS:
            key = f"aero.tables.{name}_{level}"
            row = get_field(doc, key)
            if not isinstance(row, list) or len(row) != len(alpha):
                raise VehicleFileError(f"vehicle file: '{key}' must have {len(alpha)} values (one per "
                                       f"alpha), got {len(row) if isinstance(row, list) else row!r}")
            rows.append(tuple(finite_number(key, v) for v in row))
        out[name] = tuple(rows)
    for level, row in zip(_TABLE_LEVELS, out["CD"]):
        if min(row) <= 0.0:
            raise VehicleFileError(f"vehicle file: 'aero.tables.CD_{level}' has a non-positive drag "
                                   f"coefficient {min(row)}")
    return AeroTables(alpha=tuple(a * _DEG for a in alpha), delta_s=(0.0, 0.5, 1.0), **out)


def _munk(doc) -> bool:
    """The optional 'apparent_mass.munk_moment' switch (default: off)."""
    am = doc.get("apparent_mass", {})
    if not isinstance(am, Mapping) or "munk_moment" not in am:
        return False
    entry = am["munk_moment"]
    if not isinstance(entry, Mapping) or not isinstance(entry.get("value"), bool):
        raise VehicleFileError(f"vehicle file: field 'apparent_mass.munk_moment' = {entry!r}; expected "
                               f"{{ value = true or false, source = \"...\" }}")
    if not str(entry.get("source", "")).strip():
        raise VehicleFileError("vehicle file: field 'apparent_mass.munk_moment' has no source")
    return entry["value"]


def vehicle_from_dict(doc: Mapping[str, Any]) -> Vehicle:
    """Build and validate a Vehicle from the parsed TOML document."""
    v = {k: _field(doc, k) for k in _FIELDS}
    sources = {k: str(get_field(doc, k).get("source", "")) for k in _FIELDS}
    tables = _tables(doc)
    name = str(doc.get("vehicle", {}).get("name", "unnamed"))
    if v["canopy.thickness"] >= v["canopy.chord"]:
        raise VehicleFileError(f"vehicle file: canopy.thickness = {v['canopy.thickness']} m is not smaller "
                               f"than canopy.chord = {v['canopy.chord']} m")
    if abs(v["canopy.area"] - v["canopy.span"] * v["canopy.chord"]) > 0.5 * v["canopy.area"]:
        raise VehicleFileError(f"vehicle file: canopy.area = {v['canopy.area']} m^2 is inconsistent with "
                               f"span x chord = {v['canopy.span'] * v['canopy.chord']} m^2")
    return Vehicle(
        name=name, m_b=v["payload.mass"], I_b=v["payload.inertia"], r_cb=v["payload.r_cb"],
        S_b=v["payload.S_b"], CD_b=v["payload.CD_b"], m_s=v["canopy.mass"], I_s=v["canopy.inertia"],
        b=v["canopy.span"], c=v["canopy.chord"], t=v["canopy.thickness"],
        arc_height=v["canopy.arc_height"], S_p=v["canopy.area"], R_p=v["canopy.R_p"],
        r_pa=v["canopy.r_pa"], V_air=v["canopy.enclosed_volume"], mu=v["canopy.rigging_angle"],
        K_yaw=v["joint.yaw_stiffness"], C_yaw=v["joint.yaw_damping"],
        **{k.split(".")[1]: v[k] for k in _FIELDS if k.startswith("aero.")},
        tables=tables, munk_moment=_munk(doc), sources=sources)


def read_vehicle_document(path: str | Path) -> dict:
    """The parsed vehicle file: TOML (.toml) or the same structure as JSON (.json).

    Only a regular file of at most `MAX_VEHICLE_FILE_BYTES` is read (`files.read_small_file`).
    """
    p = Path(path)
    return _parse_vehicle_text(p, _read_vehicle_text(p))


def _read_vehicle_text(p: Path) -> str:
    """A vehicle file's text: a regular file of at most `MAX_VEHICLE_FILE_BYTES`."""
    return read_small_text(p, "vehicle file", MAX_VEHICLE_FILE_BYTES, VehicleFileError)


def _parse_vehicle_text(p: Path, text: str) -> dict:
    """The document of a vehicle file's text (`read_vehicle_document`)."""
    if p.suffix.lower() == ".json":
        import json
        try:
            doc = json.loads(text)
        except ValueError as exc:
            raise VehicleFileError(f"vehicle file {str(p)!r} is not valid JSON: {exc}") from None
        if not isinstance(doc, dict):
            raise VehicleFileError(f"vehicle file {str(p)!r}: expected a JSON object at the top")
        return doc
    try:  # Python >= 3.11; on 3.10 the tomli package (a dependency there)
        import tomllib as toml
    except ImportError:  # pragma: no cover
        import tomli as toml
    try:
        return toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise VehicleFileError(f"vehicle file {str(p)!r} is not valid TOML: {exc}") from None


# (path, the file's text) -> the Vehicle validated from it: a campaign worker's every run (the
# plant and the onboard model) reads the same file, parsed and validated once
_LOADED: dict[tuple, Vehicle] = {}
_LOADED_MAX = 32


def load_vehicle(path: str | Path | None = None) -> Vehicle:
    """Load and validate a vehicle file (TOML or JSON; the default vehicle when path is None).
    A file read again with the same text gives the Vehicle (immutable) validated the first time."""
    # the shipped file from whichever copy of the package still holds it (files.package_file)
    p = Path(path) if path is not None else package_file(__package__, "data", DEFAULT_VEHICLE_FILE.name)
    text = _read_vehicle_text(p)
    key = (str(p), text)            # the path gives the format too (its suffix)
    vehicle = _LOADED.get(key)
    if vehicle is None:
        try:
            vehicle = vehicle_from_dict(_parse_vehicle_text(p, text))
        except VehicleFileError as exc:
            raise VehicleFileError(f"{p}: {exc}") from None
        if len(_LOADED) >= _LOADED_MAX:
            del _LOADED[next(iter(_LOADED))]
        _LOADED[key] = vehicle
    return vehicle


def default_vehicle() -> Vehicle:
    return load_vehicle(None)
