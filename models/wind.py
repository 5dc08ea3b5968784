"""Wind: mean profiles, a user wind table, the 1-cosine discrete gust, and `WindField`,
the generator that adds Dryden turbulence (`turbulence.py`) to them.

Conventions (the whole package):

* Wind vectors are the velocity of the air mass in the NED frame,
  (wind_n, wind_e, wind_d) in m/s. Mean profiles are horizontal: wind_d = 0.
* `wind_from` is the meteorological direction the wind blows FROM, in radians,
  clockwise from north. A wind from the north (wind_from = 0) blows toward the south,
  wind_n = -speed; from the east (pi/2) gives wind_e = -speed:
  wind_n = -speed cos(wind_from), wind_e = -speed sin(wind_from).
  The user table gives the same direction in degrees (`from_deg`).
* `h` is the height above ground level in m (>= 0); geometric altitude above sea level
  is field_elevation + h. The field is horizontally homogeneous: the position
  (x_n, y_e) is checked but does not change the wind.

Mean profiles (`WindConfig.profile`):

* 'calm': zero wind.
* 'constant': `wind_speed` at all heights, from `wind_from`.
* 'log': MIL-F-8785C (3.7, wind shear) boundary-layer shear
  u(h) = W20 ln(h/z0) / ln(20 ft/z0), with W20 = `wind_speed` the speed at 20 ft (6.096 m)
  and z0 (m) = 0.15 ft (0.0457 m) for terminal flight phases by default (2.0 ft for
  others). The MIL form is stated for 3 ft < h < 1000 ft; below 3 ft we go linearly to
  zero at the ground, u(h) = u(3 ft) h/3 ft (continuous, no log of h <= z0); above
  1000 ft the log law is continued (profile A below relies on this up to 2000 ft).
* 'A', 'B', 'C', 'D': the four profiles of the NASA parawing study (seed 001, Fig. 8),
  reconstructed as tables in `data/wind_profiles_nasa.csv` (the file's header says how:
  A is the log shear through 7.9 m/s at 609.6 m, W20 = 4.07 m/s; B = 0.75 A; C = 0.5 A;
  D = 0.25 A tapered linearly to zero below 152.4 m). Linear interpolation in h, the
  top value held above 609.6 m, direction `wind_from` at all heights.
* 'table': a user CSV file `table_file` with a header naming the columns height_m,
  speed_m_s, from_deg (any order; '#' lines are comments), at least two rows, heights
  strictly increasing from >= 0, finite values, speeds >= 0. Speed is interpolated
  linearly, direction along the shortest arc (a difference of exactly 180 deg turns
  through decreasing from_deg); below the first and above the last row the end row is
  held.

Discrete gust (MIL-F-8785C 3.7, discrete model): v = (V_m/2)(1 - cos(pi x/d_m)) for 0 <= x <= 2 d_m,
zero otherwise, with x = V (t - t_start) the distance flown through the (frozen) gust
since it started, V the nominal airspeed `WindConfig.airspeed`. Written in time, the
gust peaks at t_start + d_m/V and is over at t_start + 2 d_m/V. V_m is a vector
(north, east, down), so any direction, including vertical, is possible.

Turbulence: Dryden (see `turbulence.py`) with W20 = 15/30/45 kt for 'light',
'moderate', 'severe', or a given `turbulence_w20`. Its u axis is along the local mean
wind (downwind, i.e. toward wind_from + pi, the profile's direction even where its
speed is zero), v to the right of it looking downwind, w down; for the 'calm' profile u
is along north (v east). The filters see the airspeed
V (the vehicle's nominal airspeed, `WindConfig.airspeed`, or the `airspeed` argument of
`WindField.step`).
"""

import csv
import math
from bisect import bisect_right
from dataclasses import dataclass, fields
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

from .atmosphere import Z_MAX, air_at_height, standard_air
from .errors import ModelInputError, require_finite
from .files import MIB, package_file, read_small_text
from .turbulence import FT, SEVERITY_W20, DrydenTurbulence, validate_seed

Z0_TERMINAL = 0.15 * FT  # m, MIL-F-8785C surface roughness for terminal flight phases
Z0_OTHER = 2.0 * FT  # m, MIL-F-8785C surface roughness for other phases
H_W20 = 20.0 * FT  # m, reference height of W20
H_LOG_MIN = 3.0 * FT  # m, lower end of the MIL-F-8785C log form

PROFILE_NAMES = ("calm", "constant", "log", "A", "B", "C", "D", "table")
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe")
NASA_PROFILE_FILE = Path(__file__).parent / "data" / "wind_profiles_nasa.csv"
# a wind table has a row per height: a sounding at every metre to 30 km is under 1 MiB
MAX_TABLE_FILE_BYTES = 4 * MIB
TABLE_COLUMNS = ("height_m", "speed_m_s", "from_deg")

WIND_SPEED_MAX = 100.0  # m/s, sanity limit on configured speeds
AIRSPEED_MAX = 200.0  # m/s
STATE_MODEL = "WindField"
STATE_VERSION = 1


# --------------------------------------------------------------------------- helpers
def wind_vector(speed, wind_from):
    """NED velocity of the air mass for a horizontal wind of `speed` (m/s) blowing from
    `wind_from` (rad, clockwise from north): (-speed cos, -speed sin, 0)."""
    return -speed * math.cos(wind_from), -speed * math.sin(wind_from), 0.0


def _check_height(h):
    h = require_finite("height above ground h", h)
    if h < 0.0:
        raise ModelInputError(f"height above ground h = {h} m is negative; expected h >= 0 m")
    return h


def _check_nonnegative(name, value, hi, unit):
    v = require_finite(name, value)
    if not (0.0 <= v <= hi):
        raise ModelInputError(f"{name} = {v} {unit} is outside the allowed range [0, {hi}] {unit}")
    return v


def _check_airspeed(value):
    v = require_finite("airspeed", value)
    if not (0.0 < v <= AIRSPEED_MAX):
        raise ModelInputError(f"airspeed = {v} m/s is outside the allowed range (0, {AIRSPEED_MAX}] m/s")
    return v


def _check_z0(z0):
    z0 = require_finite("z0", z0)
    if not (0.0 < z0 < H_LOG_MIN):
        raise ModelInputError(
            f"surface roughness z0 = {z0} m is outside (0, {H_LOG_MIN}) m: the log profile needs "
            f"0 < z0 < 3 ft (MIL-F-8785C uses 0.15 ft = {Z0_TERMINAL:.4f} m or 2 ft = {Z0_OTHER:.4f} m)"
        )
    return z0


def log_wind_speed(h, w20, z0=Z0_TERMINAL):
    """MIL-F-8785C log shear: speed (m/s) at height h (m) for W20 (m/s) at 20 ft and
    roughness z0 (m). Below 3 ft the speed goes linearly to zero at h = 0."""
    h = _check_height(h)
    z0 = _check_z0(z0)
    w20 = require_finite("W20", w20)
    return _log_speed(h, w20, z0)


def _log_speed(h, w20, z0):
    if h < H_LOG_MIN:
        return w20 * math.log(H_LOG_MIN / z0) / math.log(H_W20 / z0) * (h / H_LOG_MIN)
    return w20 * math.log(h / z0) / math.log(H_W20 / z0)


def _interp(h, xs, ys):
    """Linear interpolation in a strictly increasing table, end values held."""
    if h <= xs[0]:
        return 0, 0.0
    if h >= xs[-1]:
        return len(xs) - 2, 1.0
    i = bisect_right(xs, h) - 1
    return i, (h - xs[i]) / (xs[i + 1] - xs[i])


def shortest_arc_deg(a, b, f):
    """Direction (deg, in [0, 360)) a fraction f of the way from a to b along the
    shorter arc; at exactly 180 deg apart it turns through decreasing angles."""
    d = (b - a + 180.0) % 360.0 - 180.0
    return (a + f * d) % 360.0


# --------------------------------------------------------------------------- tables
def _read_csv_table(path, columns, what):
    """Read a numeric CSV with a header naming exactly `columns` (any order); '#' lines
    and blank lines are skipped. Returns [(line number, {column: float})]."""
    path = Path(path)
    text = read_small_text(path, what, MAX_TABLE_FILE_BYTES, encoding="utf-8-sig")
    header = None
    rows = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [c.strip() for c in next(csv.reader([stripped]))]
        if header is None:
            missing = [c for c in columns if c not in cells]
            unknown = [c for c in cells if c not in columns]
            if missing or unknown or len(set(cells)) != len(cells):
                raise ModelInputError(
                    f"{what} '{path}', line {lineno}: header {cells} must name the columns "
                    f"{list(columns)} exactly once each"
                    + (f"; missing {missing}" if missing else "")
                    + (f"; unknown {unknown}" if unknown else "")
                )
            header = cells
            continue
        if len(cells) != len(header):
            raise ModelInputError(
                f"{what} '{path}', line {lineno}: {len(cells)} values {cells}, expected "
                f"{len(header)} ({', '.join(header)})"
            )
        values = {}
        for name, raw in zip(header, cells):
            try:
                v = float(raw)
            except ValueError:
                raise ModelInputError(
                    f"{what} '{path}', line {lineno}, column {name}: {raw!r} is not a number"
                ) from None
            if not math.isfinite(v):
                raise ModelInputError(
                    f"{what} '{path}', line {lineno}, column {name}: {raw!r} is not finite"
                )
            values[name] = v
        rows.append((lineno, values))
    if header is None:
        raise ModelInputError(f"{what} '{path}' has no header line naming the columns {list(columns)}")
    if len(rows) < 2:
        raise ModelInputError(f"{what} '{path}' has {len(rows)} data row(s); at least 2 are needed")
    prev = None
    for lineno, values in rows:
        hgt = values["height_m"]
        if hgt < 0.0:
            raise ModelInputError(f"{what} '{path}', line {lineno}: height_m = {hgt} is negative")
        if prev is not None and hgt <= prev:
            raise ModelInputError(
                f"{what} '{path}', line {lineno}: height_m = {hgt} does not increase "
                f"(previous row {prev}); heights must be strictly increasing"
            )
        prev = hgt
        for name in columns:
            if name.endswith("_m_s") and values[name] < 0.0:
                raise ModelInputError(
                    f"{what} '{path}', line {lineno}: {name} = {values[name]} is negative; "
                    f"speeds must be >= 0"
                )
    return rows


class WindTable(NamedTuple):
    """A user wind table: heights (m AGL), speeds (m/s), from-directions (deg)."""

    heights: tuple
    speeds: tuple
    from_deg: tuple
    source: str


def load_wind_table(path):
    """Load and validate a user wind table CSV (columns height_m, speed_m_s, from_deg)."""
    rows = _read_csv_table(path, TABLE_COLUMNS, "wind table")
    return WindTable(
        tuple(v["height_m"] for _, v in rows),
        tuple(v["speed_m_s"] for _, v in rows),
        tuple(v["from_deg"] % 360.0 for _, v in rows),
        str(path),
    )


@lru_cache(maxsize=None)
def nasa_profile(name):
    """(heights m, speeds m/s) of the reconstructed NASA study profile 'A'..'D'."""
    if name not in ("A", "B", "C", "D"):
        raise ModelInputError(f"NASA wind profile {name!r} does not exist; expected 'A', 'B', 'C' or 'D'")
    rows = _read_csv_table(package_file(__package__, "data", NASA_PROFILE_FILE.name),
                           ("height_m", "A_m_s", "B_m_s", "C_m_s", "D_m_s"), "NASA wind profile file")
    return tuple(v["height_m"] for _, v in rows), tuple(v[f"{name}_m_s"] for _, v in rows)


# --------------------------------------------------------------------------- profiles
class _Calm:
    fixed_axis = (1.0, 0.0)  # turbulence u axis along north

    def speed_from(self, h):
        return 0.0, 0.0


class _Constant:
    def __init__(self, speed, wind_from):
        self.speed, self.wind_from = speed, wind_from
        self.fixed_axis = (-math.cos(wind_from), -math.sin(wind_from))

    def speed_from(self, h):
        return self.speed, self.wind_from


class _Log(_Constant):
    def __init__(self, w20, z0, wind_from):
        super().__init__(w20, wind_from)
        self.z0 = z0

    def speed_from(self, h):
        return _log_speed(h, self.speed, self.z0), self.wind_from


class _Tabulated(_Constant):
    def __init__(self, heights, speeds, wind_from):
        super().__init__(0.0, wind_from)
        self.heights, self.speeds = heights, speeds

    def speed_from(self, h):
        i, f = _interp(h, self.heights, self.speeds)
        s = self.speeds
        return s[i] + f * (s[i + 1] - s[i]), self.wind_from


class _Table:
    fixed_axis = None  # direction varies with height

    def __init__(self, table):
        self.table = table

    def speed_from(self, h):
        t = self.table
        i, f = _interp(h, t.heights, t.speeds)
        s = t.speeds
        deg = shortest_arc_deg(t.from_deg[i], t.from_deg[i + 1], f)
        return s[i] + f * (s[i + 1] - s[i]), math.radians(deg)


# --------------------------------------------------------------------------- gust
def one_minus_cosine(x, d_m):
    """MIL-F-8785C 1-cosine shape: 0.5 (1 - cos(pi x/d_m)) on 0 <= x <= 2 d_m, else 0."""
    if x < 0.0 or x > 2.0 * d_m:
        return 0.0
    return 0.5 * (1.0 - math.cos(math.pi * x / d_m))


@dataclass(frozen=True)
class DiscreteGust:
    """A 1-cosine gust: amplitude V_m (north, east, down) m/s, gust length d_m (m, the
    distance to the peak) and start time t_start (s). See the module docstring."""

    amplitude_ned: tuple
    length_m: float
    t_start: float = 0.0

    def __post_init__(self):
        amp = self.amplitude_ned
        if not isinstance(amp, (list, tuple)) or len(amp) != 3:
            raise ModelInputError(f"gust amplitude_ned = {amp!r}; expected three numbers (north, east, down) m/s")
        amp = tuple(require_finite(f"gust amplitude_ned[{i}]", a) for i, a in enumerate(amp))
        if math.sqrt(sum(a * a for a in amp)) > WIND_SPEED_MAX:
            raise ModelInputError(f"gust amplitude_ned = {amp} m/s exceeds {WIND_SPEED_MAX} m/s")
        length = require_finite("gust length_m", self.length_m)
        if length <= 0.0:
            raise ModelInputError(f"gust length_m = {length} m must be > 0")
        object.__setattr__(self, "amplitude_ned", amp)
        object.__setattr__(self, "length_m", length)
        object.__setattr__(self, "t_start", require_finite("gust t_start", self.t_start))

    @classmethod
    def from_speed_direction(cls, speed, wind_from, length_m, t_start=0.0, vertical=0.0):
        """Gust of horizontal magnitude `speed` blowing from `wind_from` (rad, clockwise
        from north) plus a `vertical` component (m/s, positive down)."""
        speed = _check_nonnegative("gust speed", speed, WIND_SPEED_MAX, "m/s")
        wind_from = require_finite("gust wind_from", wind_from)
        n, e, _ = wind_vector(speed, wind_from)
        return cls((n, e, require_finite("gust vertical", vertical)), length_m, t_start)

    @classmethod
    def from_mapping(cls, m):
        """From a dict: {'amplitude_ned': [n, e, d]} or {'speed', 'wind_from'[, 'vertical']},
        plus 'length_m' and optionally 't_start'."""
        if not isinstance(m, dict):
            raise ModelInputError(f"gust settings must be a table/dict, got {m!r}")
        allowed = {"amplitude_ned", "speed", "wind_from", "vertical", "length_m", "t_start"}
        unknown = sorted(set(m) - allowed)
        if unknown:
            raise ModelInputError(f"unknown gust setting(s) {unknown}; allowed: {sorted(allowed)}")
        if "length_m" not in m:
            raise ModelInputError("gust settings need 'length_m' (the gust length d_m in m)")
        t_start = m.get("t_start", 0.0)
        if "amplitude_ned" in m:
            if {"speed", "wind_from", "vertical"} & set(m):
                raise ModelInputError("give the gust either as 'amplitude_ned' or as 'speed'/'wind_from', not both")
            return cls(m["amplitude_ned"], m["length_m"], t_start)
        if "speed" not in m:
            raise ModelInputError("gust settings need 'amplitude_ned' or 'speed' (with 'wind_from')")
        return cls.from_speed_direction(m["speed"], m.get("wind_from", 0.0), m["length_m"],
                                        t_start, m.get("vertical", 0.0))

    def velocity(self, t, airspeed):
        """Gust velocity (north, east, down) m/s at time t for airspeed V (m/s)."""
        k = one_minus_cosine(airspeed * (t - self.t_start), self.length_m)
        a = self.amplitude_ned
        return k * a[0], k * a[1], k * a[2]


# --------------------------------------------------------------------------- config
@dataclass(frozen=True)
class WindConfig:
    """Settings of a `WindField`, validated (and normalised) on construction.

    profile          one of PROFILE_NAMES ('A'-'D' also accepted in lower case)
    wind_speed       m/s: the speed of 'constant', W20 (speed at 20 ft) of 'log';
                     must be None (unused) for the other profiles
    wind_from        rad, clockwise from north, where the wind blows from; default 0;
                     must be None for 'calm' and 'table' (the table has from_deg)
    z0               m, roughness of 'log' (default 0.15 ft = 0.0457 m); None otherwise
    table_file       CSV path for 'table' (relative paths resolve against the working
                     directory); None otherwise
    field_elevation  m above sea level of the ground, >= 0
    dT               K, temperature offset of the day (atmosphere.py)
    turbulence       'none', 'light', 'moderate' or 'severe'
    turbulence_w20   m/s, explicit W20 for turbulence instead of a level (then sigma is
                     held at its 1000 ft value above 1000 ft); needs turbulence='none'
    seed             int >= 0, seed of the PCG64 generator
    airspeed         m/s, nominal airspeed of the vehicle, seen by the turbulence
                     filters and the gust (default 13 m/s)
    gust             DiscreteGust or None
    """

    profile: str = "calm"
    wind_speed: float | None = None
    wind_from: float | None = None
    z0: float | None = None
    table_file: str | Path | None = None
    field_elevation: float = 0.0
    dT: float = 0.0
    turbulence: str = "none"
    turbulence_w20: float | None = None
    seed: int = 0
    airspeed: float = 13.0
    gust: DiscreteGust | None = None

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        canon = {n.lower(): n for n in PROFILE_NAMES}
        name = canon.get(self.profile.lower()) if isinstance(self.profile, str) else None
        if name is None:
            raise ModelInputError(
                f"wind profile = {self.profile!r} is unknown; allowed names: {', '.join(PROFILE_NAMES)}"
            )
        set_("profile", name)

        if name in ("constant", "log"):
            if self.wind_speed is None:
                raise ModelInputError(f"wind profile {name!r} needs wind_speed (m/s)")
            set_("wind_speed", _check_nonnegative("wind_speed", self.wind_speed, WIND_SPEED_MAX, "m/s"))
        elif self.wind_speed is not None:
            raise ModelInputError(
                f"wind_speed = {self.wind_speed!r} is not used by wind profile {name!r}; leave it unset"
            )
        if name in ("calm", "table"):
            if self.wind_from is not None:
                raise ModelInputError(
                    f"wind_from = {self.wind_from!r} is not used by wind profile {name!r}; leave it unset"
                )
        else:
            set_("wind_from", require_finite("wind_from", 0.0 if self.wind_from is None else self.wind_from))
        if name == "log":
            set_("z0", _check_z0(Z0_TERMINAL if self.z0 is None else self.z0))
        elif self.z0 is not None:
            raise ModelInputError(f"z0 = {self.z0!r} is only used by the 'log' profile, not {name!r}")
        if name == "table":
            if self.table_file is None:
                raise ModelInputError("wind profile 'table' needs table_file (a CSV path)")
            if not isinstance(self.table_file, (str, Path)):
                raise ModelInputError(f"table_file = {self.table_file!r} is not a path")
        elif self.table_file is not None:
            raise ModelInputError(f"table_file = {self.table_file!r} is only used by the 'table' profile")

        air_at_height(0.0, self.field_elevation, self.dT)  # validates both, with clear errors
        set_("field_elevation", float(self.field_elevation))
        set_("dT", float(self.dT))

        if self.turbulence not in TURBULENCE_LEVELS:
            raise ModelInputError(
                f"turbulence = {self.turbulence!r} is unknown; allowed: {', '.join(TURBULENCE_LEVELS)}"
            )
        if self.turbulence_w20 is not None:
            if self.turbulence != "none":
                raise ModelInputError(
                    f"give either turbulence = {self.turbulence!r} or turbulence_w20 = "
                    f"{self.turbulence_w20!r}, not both"
                )
            set_("turbulence_w20", _check_nonnegative("turbulence_w20", self.turbulence_w20,
                                                      WIND_SPEED_MAX, "m/s"))
        validate_seed(self.seed)
        set_("airspeed", _check_airspeed(self.airspeed))
        if self.gust is not None and not isinstance(self.gust, DiscreteGust):
            raise ModelInputError(f"gust = {self.gust!r}; expected a DiscreteGust or None")

    @property
    def turbulence_parameters(self):
        """(W20 m/s, severity or None) for `DrydenTurbulence`."""
        if self.turbulence_w20 is not None:
            return self.turbulence_w20, None
        if self.turbulence == "none":
            return 0.0, None
        return SEVERITY_W20[self.turbulence], self.turbulence

    @classmethod
    def from_mapping(cls, m):
        """From a plain dict (e.g. a TOML table); unknown keys are an error, 'gust' may be
        a dict for `DiscreteGust.from_mapping`."""
        if not isinstance(m, dict):
            raise ModelInputError(f"wind settings must be a table/dict, got {m!r}")
        names = [f.name for f in fields(cls)]
        unknown = sorted(set(m) - set(names))
        if unknown:
            raise ModelInputError(f"unknown wind setting(s) {unknown}; allowed: {names}")
        kw = dict(m)
        if isinstance(kw.get("gust"), dict):
            kw["gust"] = DiscreteGust.from_mapping(kw["gust"])
        return cls(**kw)


def make_profile(config):
    """The mean-wind profile object of a WindConfig (reads the table file if any)."""
    p = config.profile
    if p == "calm":
        return _Calm()
    if p == "constant":
        return _Constant(config.wind_speed, config.wind_from)
    if p == "log":
        return _Log(config.wind_speed, config.z0, config.wind_from)
    if p == "table":
        return _Table(load_wind_table(config.table_file))
    heights, speeds = nasa_profile(p)
    return _Tabulated(heights, speeds, config.wind_from)


# --------------------------------------------------------------------------- generator
class WindField:
    """Mean wind + discrete gust + Dryden turbulence at the vehicle.

    Pure queries: `mean_wind(h)`, `gust(t)`, `sample(t, h)` (mean + gust),
    `turbulence_parameters(h)`, `air_data(h)`. Stateful: `step` advances the turbulence
    filters by dt; `current_wind` reads the output without advancing. The state (time,
    five filter states, PCG64 state) is explicit: `get_state()` / `set_state()`.
    """

    def __init__(self, config):
        if not isinstance(config, WindConfig):
            raise ModelInputError(f"WindField needs a WindConfig, got {type(config).__name__}")
        self.config = config
        self._profile = make_profile(config)
        w20, severity = config.turbulence_parameters
        self._turbulence = DrydenTurbulence(w20, severity, config.seed)
        self._time = 0.0

    # ---- pure queries
    def mean_wind(self, h):
        """Mean wind (north, east, down) m/s at height h (m AGL); steady in time."""
        speed, wind_from = self._profile.speed_from(_check_height(h))
        return wind_vector(speed, wind_from)

    def gust(self, t):
        """Discrete gust velocity (north, east, down) m/s at time t (zero if none)."""
        t = require_finite("time t", t)
        g = self.config.gust
        return (0.0, 0.0, 0.0) if g is None else g.velocity(t, self.config.airspeed)

    def sample(self, t, h):
        """Deterministic wind: mean profile + gust at time t, height h; no turbulence."""
        n, e, d = self.mean_wind(h)
        gn, ge, gd = self.gust(t)
        return n + gn, e + ge, d + gd

    def turbulence_parameters(self, h):
        """DrydenParameters at height h, or None when turbulence is off."""
        h = _check_height(h)
        return self._turbulence.parameters(h) if self._turbulence.active else None

    def air_data(self, h):
        """AirState(T, p, rho, a) at height h over the field (field_elevation, dT)."""
        return air_at_height(h, self.config.field_elevation, self.config.dT)

    def air_data_checked(self, h):
        """`air_data` at a height h (a float) already checked to keep field_elevation + h within
        the atmosphere model (the wind component's input range; the configuration's own values
        are checked when it is made)."""
        z = self.config.field_elevation + h
        if not z <= Z_MAX:
            return self.air_data(h)             # which says what is out of range
        return standard_air(z, self.config.dT)

    # ---- state
    @property
    def time(self):
        """Time (s) the generator's state refers to."""
        return self._time

    def reset(self, seed=None, t0=0.0):
        """Restart at time t0 from `seed` (default: the configured seed)."""
        self._turbulence.reset(self.config.seed if seed is None else seed)
        self._time = require_finite("t0", t0)

    def step(self, t, dt, x_n, y_e, h, airspeed=None):
        """Advance from time t (must equal `time`) by dt > 0 with the vehicle at
        (x_n, y_e, h) (m north, m east, m above ground; in co-simulation, its position at
        the start of the step) and return the wind (north, east, down) m/s at t + dt.
        `airspeed` (m/s) overrides the configured nominal airspeed for the turbulence
        filters of this step."""
        t = require_finite("time t", t)
        dt = require_finite("step dt", dt)
        if dt <= 0.0:
            raise ModelInputError(f"step dt = {dt} s must be > 0")
        if abs(t - self._time) > 1e-9 * max(1.0, abs(self._time)):
            raise ModelInputError(
                f"step starts at t = {t} s but the wind field is at t = {self._time} s; "
                f"steps must be consecutive (use reset or set_state to move in time)"
            )
        require_finite("position x_n", x_n)
        require_finite("position y_e", y_e)
        h = _check_height(h)
        V = self.config.airspeed if airspeed is None else _check_airspeed(airspeed)
        u, v, w = self._turbulence.advance(dt, h, V)
        self._time = t + dt
        return self._compose(self._time, h, u, v, w)

    def current_wind(self, x_n, y_e, h):
        """Wind (north, east, down) m/s at the current time and state, at (x_n, y_e, h),
        without advancing the turbulence."""
        require_finite("position x_n", x_n)
        require_finite("position y_e", y_e)
        h = _check_height(h)
        tu = self._turbulence
        u, v, w = tu.output(tu.parameters(h)) if tu.active else (0.0, 0.0, 0.0)
        return self._compose(self._time, h, u, v, w)

    def _compose(self, t, h, u, v, w):
        speed, wind_from = self._profile.speed_from(h)
        n = -speed * math.cos(wind_from)
        e = -speed * math.sin(wind_from)
        d = 0.0
        g = self.config.gust
        if g is not None:
            gn, ge, gd = g.velocity(t, self.config.airspeed)
            n, e, d = n + gn, e + ge, d + gd
        if self._turbulence.active:
            axis = self._profile.fixed_axis
            cn, ce = axis if axis is not None else (-math.cos(wind_from), -math.sin(wind_from))
            # u downwind (cn, ce); v to its right (-ce, cn); w down
            n += cn * u - ce * v
            e += ce * u + cn * v
            d += w
        return n, e, d

    def get_state(self):
        """The whole mutable state as plain JSON-serialisable values."""
        return {"model": STATE_MODEL, "version": STATE_VERSION, "time": self._time,
                "turbulence": self._turbulence.get_state()}

    def set_state(self, state):
        """Restore a state from `get_state` (possibly from untrusted bytes: every field
        is checked and nothing is changed unless all of it is valid)."""
        if not isinstance(state, dict):
            raise ModelInputError(f"wind field state must be a dict, got {type(state).__name__}")
        expected = {"model", "version", "time", "turbulence"}
        if set(state) != expected:
            raise ModelInputError(f"wind field state has keys {sorted(state)}; expected {sorted(expected)}")
        if state["model"] != STATE_MODEL or state["version"] != STATE_VERSION:
            raise ModelInputError(
                f"wind field state is for model {state['model']!r} version {state['version']!r}; "
                f"expected {STATE_MODEL!r} version {STATE_VERSION}"
            )
        t = state["time"]
        if isinstance(t, bool) or not isinstance(t, (int, float)):
            raise ModelInputError(f"wind field state time = {t!r} is not a number")
        t = require_finite("wind field state time", t)
        self._turbulence.set_state(state["turbulence"])  # validates fully before changing
        self._time = t
