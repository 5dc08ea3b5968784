"""Guidance: heading commands psi_cmd for the NDI heading loop (mode 3 of ``controller``).

Two guidance laws, each a small class whose whole state is explicit (``get_state`` /
``set_state``, JSON-serialisable). ``update(x, wind_ned, dt)`` takes the 18-state vector
(``dynamics.STATE_NAMES``), the wind estimate (north, east, down: the velocity of the air,
m/s) and the time since the previous call (used only by a measurement filter) and returns
a GuidanceOutput.

* `WaypointGuidance`: homing to a list of points: psi_cmd = the bearing to the active
  point or, with wind correction, the heading whose GROUND TRACK points at it (wind
  triangle with the measured horizontal airspeed).
* `LandingGuidance`: the landing task of the NASA parawing study (seed 001): start up to
  609.6 m, upwind of the target; land at the centre heading into the wind; the run ends at
  the touchdown height 9.1 m. The study's pilot went to a point downwind of the target,
  turned into the wind to land and flew S-turns to lose height when he would overshoot;
  in low wind he stayed outside, then ran straight at the target. The pattern does that:

    HOMING      fly (wind-corrected) to the pattern entry point E, abeam the target at
                the lateral offset `pattern_offset` on the pattern side of the final line;
    ENERGY      if higher at E than the shortest pattern needs plus one orbit: orbit a
                circle of radius `loiter_radius` tangent at E to the downwind leg (turning
                the pattern's way), leaving it at E as soon as one more lap would bring the
                vehicle below what the shortest pattern needs (or anywhere, should even
                reaching E again be too low). The height lost per lap is measured on each
                lap; before that it is estimated as lap_loss_factor 2 pi R w_s / V_a (a
                sustained turn is post-stall for the default vehicle, sink about 7 m/s at
                about 8 m/s instead of 4.4 at 11.8: factor 2). An orbit costs hundreds of
                metres, so it is the coarse tool; the length of the downwind leg is the fine
                one;
    DOWNWIND    follow the downwind leg (through E, along the wind) until the turn onto
                the final started now reaches the final line on the glide cone:
                    excess = h - k dh_u - (h_td + margin + w_s d_after / V_final) <= 0,
                where k = (heading change)/pi scales the U-turn's figures (height loss dh_u,
                overshoot s_u along the initial course in the air, duration t_u),
                d_after = d + k (s_u + W t_u) is the distance downwind of the target after
                the turn (W t_u: the wind drift while turning) and V_final = V_a - W the
                ground speed into the wind. So the final entry point lies
                D = (h - h_td - margin) (V_a - W) / w_s downwind of the target (the glide
                cone of the brief). The same test is made in HOMING, so a vehicle already
                low (or already downwind) turns final from wherever it is;
    TURN_FINAL  the turn onto the final heading, the shorter way up to 160 deg, beyond that
                (a U-turn from the downwind leg) toward the final line: psi_cmd leads the
                heading by up to 90 deg in the turn direction (`uturn_heading_command`), so
                that the heading loop cannot pick the other way, until within
                `final_capture_angle`;
    FINAL       follow the final line (into the wind, through the target). If high by more
                than `s_turn_start_excess` (above the straight glide to the target), S-turns
                until the excess is down to `s_turn_end_excess`: a heading offset sigma
                either side of the final course, flipping when the cross-track error
                reaches `s_turn_band`, with sigma such that the along-track ground speed
                V_a cos(sigma) - W brings the vehicle to the target at the touchdown height;
                no S-turns below `s_turn_stop_height` above touchdown (a straight run into
                the wind at the end; an S-turn reversal saturates the brake and the canopy
                needs seconds to recover from the stall);
    DIRECT      fallback when too low for the pattern (h <= the height the straight,
                wind-corrected glide to the target needs): home straight at the target;
    LANDED      h <= touchdown height: hold the final course.

Glide performance. The legs are planned with the straight-glide horizontal airspeed V_a and
sink rate w_s of `LandingConfig` (``LandingConfig.calibrated`` takes them from the onboard
vehicle's trim). With airspeed/sink_rate None they are measured instead, |V_c,h - W_h| and
w_c - W_d, low-pass filtered with `performance_filter_time` (for a plant whose glide is
not the trimmed one; with the default vehicle the measurement misleads: in and shortly
after every saturated turn the canopy flies slower and sinks faster than in the glide, and
recovers a few seconds later). The filter always runs, so its state is always defined.
Floors: V_a >= 0.5 m/s, w_s >= 0.1 m/s, planned ground speeds >= 0.3 m/s (a wind stronger
than the airspeed makes upwind legs impossible; the plan then asks for huge heights and
the guidance turns toward the target at once).

The U-turn figures (t_u, s_u, dh_u and the diameter, which sets `pattern_offset`) are
those of the vehicle under its heading controller: `calibrate_uturn` measures them by
flying the ONBOARD model (trimmed glide, still air, the TURN_FINAL law, then a settling
time, charging the stall recovery to the turn). The defaults are that measurement for
the default vehicle with the seed's gains.

Wind and landing direction. psi_land is into the wind (toward where the wind comes from);
below `calm_wind` it is `calm_final_heading` or, if that is None, the bearing from the first
position seen to the target. psi_land follows the wind estimate in HOMING and ENERGY and
is frozen from DOWNWIND on.

Geometry: positions are those of the joint C (x_n, y_e, h); f = (cos psi_land, sin psi_land)
is the final direction, n = (-sin psi_land, cos psi_land) its right-hand normal; a = (P - T).f
(negative before the target, d = -a) and e = (P - T).n. The pattern side s (+1: pattern to
the right of the final direction, right-hand turns; -1: left) is `pattern_side`, or when 0
the side the vehicle starts on.

Line and orbit following are the vector-field laws of Nelson, Barber, McLain & Beard
(IEEE T. Robotics 2007): course = line course - chi_inf (2/pi) atan(k_path e), and
course = lambda + s (pi/2 + atan(k_orbit (rho - R)/R)); a desired ground course chi
becomes a heading by the wind triangle, psi = chi - asin(W_perp / V_a).

Landing site (optional, `LandingGuidance(config, site=LandingSite(...))`; None: none of this,
the law above unchanged). The study's acceptable landing area is grass (the primary triangle
and three alternate plots) between runways, which are obstacles (`landing_site`). With a site,
the phases that end the flight (FINAL and DIRECT) check on every update where the straight
glide along the commanded ground course chi_ref (FINAL: the final line's vector-field course;
DIRECT: the bearing to the target) would touch down: from the height above touchdown hh, the
planned sink rate w_s and the wind-corrected ground speed V_g(chi) along it (the known
terminal wind), the reach is s(chi) = hh V_g(chi) / w_s. If that point lies on grass at least
`site_margin` / 2 inside its edge, nothing changes (the law above aims at the target; a
straight glide keeps the predicted point where it is). Otherwise the aim point is shifted to
the nearest acceptable ground the glide still reaches: the straight-glide touchdown points of
the courses chi_ref + i 2 deg within `site_search_angle` are rated, and the course flown is
  - the primary site if any of those points lies on it, else an alternate plot (an "emergency
    landing in an alternate site"), else (last resort) ground that is not a runway;
  - within that class, a point `site_margin` inside its area (else the deepest one), in FINAL
    the one with the smallest course change (the final stays as close to into the wind as
    it can), in DIRECT the one nearest the target.
A runway point is never chosen; only if every course searched ends on a runway does the law
above keep its course. The shift is recomputed from the current state on every update (no
state of its own): once the straight glide's touchdown is on grass with the half margin, the
law above flies on. The aim is shifted by choosing the glide's course, not by losing height:
near the ground a turn reversal stalls the canopy and costs far more height than planned, so
S-turns are not used to shorten the glide.

`planned_touchdown` ((n, e)) and `planned_area` (the site's class of it) say what the last
update planned: the target in the other phases, the predicted or shifted touchdown point in
FINAL and DIRECT. They are diagnostics, recomputed on every update (not part of the state).

Known limitation: the pattern assumes a vehicle that turns tightly compared with the
pattern (the seed's gains saturate the brake in every large turn).
With a slow-turning configuration (e.g. the controller's r_cmd_max = 5 deg/s, which keeps
the canopy pre-stall and makes the U-turn several times wider) the upwind cases still
land close, but starts that need large heading changes near the target circle around and
miss.
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass
from enum import IntEnum
from typing import Mapping, NamedTuple, Optional, Sequence

from .controller import wrap_angle
from .errors import ModelInputError, require_finite, require_range
from .landing_site import ALTERNATE, GRASS, OUTSIDE, PRIMARY, RUNWAY, LandingSite

try:
    import cython
except ImportError:          # Cython absent at run time (e.g. inside an FMU): plain Python
    from . import _cython_shim as cython

# the pure geometry below is typed for the compiler (C doubles, libm: the functions Python's
# math calls, so the values are the same); uncompiled, the annotations are inert
if cython.compiled:
    from cython.cimports.libc.math import asin, atan, atan2, cos, log, sin, sqrt
else:
    from math import asin, atan, atan2, cos, log, sin, sqrt

TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi
V_MIN = 0.5          # m/s, floor of the measured horizontal airspeed
SINK_MIN = 0.1       # m/s, floor of the measured sink rate
DT_MAX = 1e3         # s, the longest interval an update accepts
GS_MIN = 0.3         # m/s, floor of a planned ground speed
UTURN_SHORT_WAY = math.radians(160.0)   # heading changes up to this turn the shorter way
MIL_TERMINAL_Z0 = 0.15 * 0.3048         # m, roughness length of the MIL-F-8785C terminal-phase shear

_IN, _IE, _IH = 0, 1, 2
_IU, _IV, _IW = 15, 16, 17


# ----- pure geometry -------------------------------------------------------------------

@cython.ccall
@cython.returns(cython.double)
@cython.locals(n0=cython.double, e0=cython.double, n1=cython.double, e1=cython.double)
def bearing(n0: float, e0: float, n1: float, e1: float) -> float:
    """Course from (n0, e0) to (n1, e1) [rad], clockwise from north."""
    return atan2(e1 - e0, n1 - n0)


@cython.ccall
@cython.returns(cython.double)
@cython.locals(course=cython.double, airspeed=cython.double, wind_n=cython.double, wind_e=cython.double, w_perp=cython.double, s=cython.double)
def wind_corrected_heading(course: float, airspeed: float, wind_n: float, wind_e: float) -> float:
    """Heading that makes the ground track follow `course` (wind triangle).

    The wind component across the course, W_perp, must be cancelled by V_a sin(psi - chi);
    if |W_perp| >= V_a the heading points straight across the wind (best effort).
    """
    w_perp = -wind_n * sin(course) + wind_e * cos(course)
    s = w_perp / max(airspeed, V_MIN)
    s = 1.0 if s > 1.0 else (-1.0 if s < -1.0 else s)
    return wrap_angle(course - asin(s))


@cython.ccall
@cython.returns(cython.double)
@cython.locals(course=cython.double, airspeed=cython.double, wind_n=cython.double, wind_e=cython.double, c=cython.double, s=cython.double, w_par=cython.double, w_perp=cython.double, v2=cython.double, gs=cython.double)
def ground_speed_along(course: float, airspeed: float, wind_n: float, wind_e: float) -> float:
    """Ground speed achieved along `course` when the heading is wind-corrected [m/s] (floored)."""
    c, s = cos(course), sin(course)
    w_par = wind_n * c + wind_e * s
    w_perp = -wind_n * s + wind_e * c
    v2 = airspeed * airspeed - w_perp * w_perp
    gs = w_par + sqrt(v2) if v2 > 0.0 else w_par
    return gs if gs > GS_MIN else GS_MIN


def homing_heading(n: float, e: float, target_n: float, target_e: float, airspeed: float = 0.0,
                   wind_n: float = 0.0, wind_e: float = 0.0, wind_correction: bool = True) -> float:
    """psi_cmd toward a target: the bearing, or with wind correction the heading whose
    ground track points at the target."""
    chi = bearing(n, e, target_n, target_e)
    if not wind_correction:
        return chi
    return wind_corrected_heading(chi, airspeed, wind_n, wind_e)


@cython.ccall
@cython.locals(n=cython.double, e=cython.double, point_n=cython.double, point_e=cython.double, course=cython.double, k_path=cython.double, chi_inf=cython.double, c=cython.double, s=cython.double, dn=cython.double, de=cython.double, along=cython.double, cross=cython.double)
def line_following_course(n: float, e: float, point_n: float, point_e: float, course: float,
                          k_path: float, chi_inf: float) -> tuple[float, float, float]:
    """Vector-field course toward a straight line through `point` with direction `course`.

    Returns (desired course, cross-track error e (positive right of the line), along-track
    position a (positive ahead of the point)).
    """
    c, s = cos(course), sin(course)
    dn, de = n - point_n, e - point_e
    along = dn * c + de * s
    cross = -dn * s + de * c
    return course - chi_inf * (2.0 / math.pi) * atan(k_path * cross), cross, along


def orbit_course(n: float, e: float, center_n: float, center_e: float, radius: float,
                 direction: int, k_orbit: float) -> tuple[float, float]:
    """Vector-field course onto a circle; direction +1 clockwise seen from above (right
    turns), -1 counter-clockwise. Returns (desired course, radial error rho - R)."""
    dn, de = n - center_n, e - center_e
    rho = math.hypot(dn, de)
    lam = math.atan2(de, dn)
    err = rho - radius
    return lam + direction * (HALF_PI + math.atan(k_orbit * err / radius)), err


def air_data(x, wind_n: float, wind_e: float, wind_d: float) -> tuple[float, float]:
    """(horizontal air-relative speed, sink rate) of the joint C, floored (module docstring)."""
    va = math.hypot(x[_IU] - wind_n, x[_IV] - wind_e)
    ws = x[_IW] - wind_d
    return (va if va > V_MIN else V_MIN), (ws if ws > SINK_MIN else SINK_MIN)


# ----- outputs, phases -----------------------------------------------------------------

class Phase(IntEnum):
    HOMING = 0
    ENERGY = 1
    DOWNWIND = 2
    TURN_FINAL = 3
    FINAL = 4
    DIRECT = 5
    LANDED = 6


# the phases as module constants for the per-step code: on Python 3.11 every attribute of an Enum
# class goes through EnumType's __getattr__ hook, several times the cost of a global's lookup
_HOMING, _ENERGY, _DOWNWIND, _TURN_FINAL = Phase.HOMING, Phase.ENERGY, Phase.DOWNWIND, Phase.TURN_FINAL
_FINAL, _DIRECT, _LANDED = Phase.FINAL, Phase.DIRECT, Phase.LANDED


class GuidanceOutput(NamedTuple):
    psi_cmd: float               # heading command [rad]
    phase: int                   # Phase (WaypointGuidance: index of the active waypoint)
    course_cmd: float            # desired ground course [rad]
    distance_to_target: float    # horizontal [m]
    height_excess: float         # height above what the plan needs now [m] (0 if not planned)
    psi_land: float              # landing heading (into the wind) [rad]


# GuidanceOutput from the tuple of all its fields, in order, by tuple.__new__ itself: the
# per-step path without the NamedTuple's __new__, a Python function
_new_output = functools.partial(tuple.__new__, GuidanceOutput)

_USED = ((_IN, "x_n"), (_IE, "y_e"), (_IH, "h"), (5, "psi_p"), (_IU, "u_c"), (_IV, "v_c"), (_IW, "w_c"))


def _xy(x):
    """(x_n, y_e, h) of the state; the states the guidance uses must be finite."""
    try:
        if len(x) != 18:
            raise IndexError
        vals = [float(x[i]) for i, _ in _USED]
    except (TypeError, ValueError, IndexError):
        raise ModelInputError("guidance: the state must be the 18-vector of dynamics.STATE_NAMES") from None
    for (_i, name), v in zip(_USED, vals):
        if not math.isfinite(v):
            raise ModelInputError(f"guidance: state {name} = {v} is not finite")
    return vals[0], vals[1], vals[2]


def _wind(wind_ned):
    if len(wind_ned) != 3:
        raise ModelInputError(f"guidance: wind_ned = {wind_ned!r}; expected (north, east, down) in m/s")
    return (require_finite("guidance wind_n", wind_ned[0]), require_finite("guidance wind_e", wind_ned[1]),
            require_finite("guidance wind_d", wind_ned[2]))


def _positive(name, v, unit):
    v = require_finite(name, v)
    if v <= 0.0:
        raise ModelInputError(f"{name} = {v} {unit}; expected a finite value > 0")
    return v


# ----- waypoint homing -----------------------------------------------------------------

class WaypointGuidance:
    """Homing to waypoints in order; the last one is kept as the target.

    A waypoint counts as reached within `acceptance_radius` [m]. With `wind_correction`
    the ground track (not the heading) is aimed at the waypoint, using the measured
    horizontal airspeed (module docstring). State: the active waypoint index.
    """

    SCHEMA = "waypoint_guidance/1"

    def __init__(self, waypoints: Sequence[Sequence[float]], acceptance_radius: float = 50.0,
                 wind_correction: bool = True):
        pts = []
        for i, p in enumerate(waypoints):
            if len(p) != 2:
                raise ModelInputError(f"waypoint {i} = {p!r}; expected (north, east) in m")
            pts.append((require_finite(f"waypoint {i} north", p[0]), require_finite(f"waypoint {i} east", p[1])))
        if not pts:
            raise ModelInputError("waypoints: expected at least one (north, east) point")
        self.waypoints = tuple(pts)
        self.acceptance_radius = _positive("acceptance_radius", acceptance_radius, "m")
        self.wind_correction = bool(wind_correction)
        self.index = 0

    def update(self, x, wind_ned=(0.0, 0.0, 0.0), dt: float = 0.0) -> GuidanceOutput:
        """psi_cmd toward the active waypoint (dt is not used: no filter here)."""
        n, e, _h = _xy(x)
        wn, we, wd = _wind(wind_ned)
        return self._update(x, n, e, wn, we, wd)

    def update_checked(self, x: list, wn: float, we: float, wd: float, dt: float) -> GuidanceOutput:
        """`update` on arguments already checked (`LandingGuidance.update_checked`)."""
        return self._update(x, x[_IN], x[_IE], wn, we, wd)

    def _update(self, x, n, e, wn, we, wd):
        while self.index < len(self.waypoints) - 1:
            tn, te = self.waypoints[self.index]
            if math.hypot(tn - n, te - e) > self.acceptance_radius:
                break
            self.index += 1
        tn, te = self.waypoints[self.index]
        chi = bearing(n, e, tn, te)
        va, _ws = air_data(x, wn, we, wd)
        psi = wind_corrected_heading(chi, va, wn, we) if self.wind_correction else chi
        return _new_output((psi, self.index, chi, math.hypot(tn - n, te - e), 0.0, chi))

    def get_state(self) -> dict:
        return {"schema": self.SCHEMA, "index": int(self.index)}

    def set_state(self, state: Mapping) -> None:
        if not isinstance(state, Mapping) or state.get("schema") != self.SCHEMA:
            raise ModelInputError(f"waypoint guidance state: expected a mapping with schema {self.SCHEMA!r}")
        i = state.get("index")
        if isinstance(i, bool) or not isinstance(i, int) or not (0 <= i < len(self.waypoints)):
            raise ModelInputError(f"waypoint guidance state: index = {i!r}; expected an int in "
                                  f"[0, {len(self.waypoints) - 1}]")
        self.index = i


# ----- landing pattern -----------------------------------------------------------------

class UTurn(NamedTuple):
    """A 180 deg turn of the vehicle under its heading controller (air-relative figures)."""

    time: float           # from the turn command until within the capture angle of the new course [s]
    overshoot: float      # displacement along the initial course during the turn [m]
    diameter: float       # displacement across it [m]
    height_loss: float    # [m]


def uturn_heading_command(psi_p: float, psi_final: float, turn_dir: int,
                          capture_angle: float) -> tuple[float, bool]:
    """The TURN_FINAL law: (psi_cmd, done). psi_cmd leads the heading by up to 90 deg in
    the turn direction (+1 right, -1 left) so that the heading loop turns that way; done
    once within capture_angle of psi_final (then psi_cmd = psi_final)."""
    rem = (turn_dir * (psi_final - psi_p)) % TWO_PI
    if rem > 1.5 * math.pi:            # just past the final heading
        rem -= TWO_PI
    if abs(rem) <= capture_angle:
        return wrap_angle(psi_final), True
    return wrap_angle(psi_p + turn_dir * min(rem, HALF_PI)), False


@cython.ccall
@cython.returns(cython.double)
@cython.locals(h_from=cython.double, h_to=cython.double, z0=cython.double, top=cython.double, bot=cython.double, ln_top=cython.double, mean=cython.double)
def log_shear_mean_factor(h_from: float, h_to: float, z0: float) -> float:
    """Height-mean of a logarithmic wind profile u(z) = u(h_from) ln(z/z0) / ln(h_from/z0)
    over the heights [h_to, h_from] still to be descended, as a fraction of u(h_from)
    (a glide at a constant sink rate spends equal times in equal height bands, so this is
    also its time-mean wind). 1 when z0 <= 0 (a wind uniform with height) or when there is
    nothing left to descend; heights below z0 count as z0 (no reversed wind)."""
    if z0 <= 0.0:
        return 1.0
    top = max(h_from, z0)
    bot = min(max(h_to, z0), top)
    ln_top = log(top / z0)
    if top - bot <= 1e-9 or ln_top <= 0.0:
        return 1.0
    # integral of ln(z/z0) dz = z ln(z/z0) - z
    mean = ((top * ln_top - top) - (bot * log(bot / z0) - bot)) / (top - bot)
    return max(0.0, min(1.0, mean / ln_top))


def heading_settle_time(omega_r: float, omega_psi: float, fraction: float = 0.02) -> float:
    """Time [s] after which the ideal heading cascade omega_r omega_psi / (s^2 + omega_r s +
    omega_r omega_psi) stays within `fraction` of a step: where the envelope of its step
    error, A exp(-sigma t) with sigma its slowest pole's decay rate, falls to `fraction`
    (A = 1 / sqrt(1 - zeta^2) underdamped, p_fast / (p_fast - p_slow) overdamped; critically
    damped the error is (1 + sigma t) exp(-sigma t))."""
    w_r = require_finite("omega_r", omega_r)
    w_p = require_finite("omega_psi", omega_psi)
    if not (w_r > 0.0 and w_p > 0.0):
        raise ModelInputError(f"omega_r = {w_r}, omega_psi = {w_p} rad/s: expected positive bandwidths")
    disc = w_r * w_r - 4.0 * w_r * w_p
    if abs(disc) <= 1e-9 * w_r * w_r:                 # critically damped
        sigma = 0.5 * w_r
        t = math.log(1.0 / fraction) / sigma
        for _ in range(50):
            t = (math.log(1.0 / fraction) + math.log(1.0 + sigma * t)) / sigma
        return t
    if disc < 0.0:
        sigma = 0.5 * w_r
        zeta = 0.5 * w_r / math.sqrt(w_r * w_p)
        amplitude = 1.0 / math.sqrt(1.0 - zeta * zeta)
    else:
        sigma, fast = 0.5 * (w_r - math.sqrt(disc)), 0.5 * (w_r + math.sqrt(disc))
        amplitude = fast / (fast - sigma)
    return math.log(amplitude / fraction) / sigma


class _GlidePlant(NamedTuple):
    """A vehicle started in its trimmed straight glide in still air, heading north: the
    18-name measurement x0, its horizontal airspeed and sink rate, and step(x, delta_a, t, h)."""

    x0: list
    ground_speed: float
    descent_rate: float
    step: object


def _glide_plant(vehicle, delta_s: float, rho: float, h0: float = 1000.0) -> _GlidePlant:
    """The plant a calibration flies: a parafoil `Vehicle` through the 9-DOF model's RK4, a
    parawing through its plant component (reels, rigid body); both as the co-simulation runs
    them."""
    from .parawing import ParawingVehicle
    if isinstance(vehicle, ParawingVehicle):
        from .dynamics import STATE_NAMES
        from .parawing_component import ParawingComponent
        plant = ParawingComponent(vehicle=vehicle)
        plant.set("h0", h0)
        plant.set("rho", rho)
        plant.initialize(0.0)

        def step(x, delta_a, t, h):
            plant.set("delta_a", delta_a)
            plant.do_step(t, h)
            return [plant.get(n) for n in STATE_NAMES]

        x0 = [plant.get(n) for n in STATE_NAMES]
        return _GlidePlant(x0, plant.get("ground_speed"), plant.get("w_c"), step)
    from .dynamics import model_params
    from .integrators import integrate_step
    from .trim import trim
    params = model_params(vehicle)
    tr = trim(0.0, delta_s, vehicle=vehicle, rho=rho)

    def step(x, delta_a, t, h):
        return integrate_step(x, (delta_a, delta_s, 0.0, 0.0, 0.0, rho), params, t, h, 1)

    return _GlidePlant(tr.state_list(0.0, 0.0, h0, 0.0), float(tr.ground_speed), float(tr.descent_rate), step)


def calibrate_uturn(vehicle=None, ndi_config=None, rho: float = 1.225, delta_s: float = 0.0,
                    capture_angle: float = math.radians(20.0), settle_time: float = 15.0,
                    h: float = 0.01, t_max: float = 200.0) -> UTurn:
    """Fly a right U-turn of the (onboard) vehicle under the NDI heading loop and measure it.

    From the trimmed straight glide (horizontal airspeed V, sink w) in still air heading
    north, the TURN_FINAL law (`uturn_heading_command`) toward south until within
    capture_angle (time t_u), then settle_time more on the new heading so that the canopy
    has recovered from the turn (it goes post-stall in a saturated turn). The figures are
    those of an equivalent point turn: at the start, lasting t_u, then the straight glide;
    so overshoot = x_n(T) + V (T - t_u) and height_loss = h(0) - h(T) - w (T - t_u) at the
    end T, which charges the recovery to the turn. The vehicle is a parafoil `Vehicle` or a
    `parawing.ParawingVehicle` (flown through its reels); ndi_config None: its design.
    """
    from .controller import NDIController, onboard_model
    from .vehicle import default_vehicle
    v = vehicle if vehicle is not None else default_vehicle()
    onboard = onboard_model(v)
    ctl = NDIController(ndi_config if ndi_config is not None else onboard.design_config(), onboard)
    plant = _glide_plant(v, delta_s, rho)
    x0 = plant.x0
    x = x0
    wind = (0.0, 0.0, 0.0)
    k_done = None
    n_max = int(math.ceil(t_max / h))
    for k in range(n_max):
        if k_done is None:
            psi_cmd, done = uturn_heading_command(x[5], math.pi, 1, capture_angle)
            if done:
                k_done = k
        else:
            psi_cmd = math.pi
            if (k - k_done) * h >= settle_time:
                t_u, t_end = k_done * h, k * h
                return UTurn(t_u, x[_IN] - x0[_IN] + plant.ground_speed * (t_end - t_u),
                             abs(x[_IE] - x0[_IE]), x0[_IH] - x[_IH] - plant.descent_rate * (t_end - t_u))
        out = ctl.command(x, delta_s, wind, rho, mode=2, psi_cmd=psi_cmd, dt=h)
        x = plant.step(x, out.delta_a, k * h, h)
    raise ModelInputError(f"calibrate_uturn: the vehicle did not complete a U-turn within {t_max} s")


@dataclass(frozen=True)
class LandingConfig:
    """Parameters of the landing pattern (module docstring). SI units, angles in rad.

    target_n, target_e: landing point [m]. touchdown_height: end of the run [m], 9.1 m in
    the NASA study (its simulator's 30 ft stop).
    airspeed, sink_rate: straight-glide horizontal airspeed and sink rate the legs are
    planned with [m/s] (defaults: the default vehicle's trimmed glide at sea level;
    `calibrated` takes them from the onboard vehicle's trim); None: measured from
    the state and the wind estimate, filtered (module docstring).
    uturn_time [s], uturn_overshoot [m], uturn_height_loss [m]: the vehicle's U-turn
    (`calibrate_uturn`; defaults: that measurement for the default vehicle under the seed's
    gains, held to it by a test). pattern_offset: lateral offset of the downwind leg
    from the final line [m], about the U-turn diameter.
    pattern_side: +1 right-hand, -1 left-hand, 0 the side the vehicle starts on.
    loiter_radius: ENERGY orbit radius [m] (the ground circle at the downwind side needs a
    turn rate (V_a + W)/R the vehicle can fly). lap_loss_factor: first-lap estimate factor
    (module docstring). final_leg_min: shortest downwind run past the target the ENERGY
    exit plans for [m]; final_leg_max: longest downwind run before the U-turn regardless of
    height [m]. height_margin: height planned above the glide cone [m] (default 0: the
    U-turn figures already charge the turn and its stall recovery; a positive margin lands
    long unless it exceeds s_turn_start_excess). calm_wind: wind speed below which the landing direction is not set by the wind
    [m/s]; calm_final_heading: landing heading then (None: bearing from the first position
    to the target). k_path [1/m], chi_inf [rad]: line following; k_orbit: orbit following.
    capture_radius: distance from E at which HOMING hands over to the pattern [m].
    final_capture_angle: heading error at which TURN_FINAL hands over to
    FINAL [rad]. s_turn_max, s_turn_min: largest heading offset of an S-turn, smallest one
    worth flying [rad]; s_turn_band: cross-track half-width of the S-turns [m];
    s_turn_stop_height: height above touchdown below which the final is flown straight [m]
    (an S-turn reversal saturates the brake and the canopy needs a few seconds to recover
    from the stall). s_turn_start_excess, s_turn_end_excess: the S-turns start when the
    height above the straight glide to the target exceeds the first and stop below the
    second [m] (hysteresis; one reversal costs a few tens of metres of height).
    gate_angle: half width, seen from the orbit centre, of the ENERGY exit
    gate at E [rad]. performance_filter_time: time constant of the V_a, w_s filter [s].
    course_settle_time: how long the heading loop takes to settle on a new course [s] (0: not
    known). `calibrated` sets it from the controller's cascade (`heading_settle_time`), makes
    final_leg_min at least the distance flown in that time and s_turn_stop_height at least
    the height lost in two.
    wind_correction: aim ground tracks (True) or headings (False).
    wind_shear_z0: roughness length [m] of the logarithmic wind profile assumed below the
    vehicle for the glides that end on the ground (the final, the direct glide and the
    site's touchdown prediction): their ground speed is planned with the height-mean wind
    between the current height and touchdown (`log_shear_mean_factor`) instead of the wind
    measured at the current height; 0 (default): the wind is taken as uniform with height.
    side_from_first_turn: with pattern_side 0 and the vehicle headed more than 90 deg away
    from the target, the pattern side is where its first turn puts it (`_initialize`), not
    the side it starts on; `calibrated` sets it: for a wide-turning vehicle that turn
    displaces it by about the U-turn diameter (= pattern_offset) across its heading, so a
    pattern on the other side would cost a second large turn and the height of the pattern.
    `calibrated` sets wind_shear_z0 to the terminal-phase roughness of the MIL-F-8785C shear model (0.15 ft):
    into the wind the ground speed is the difference V_a - W, so for a vehicle whose
    airspeed is not much above the wind a wind that weakens toward the ground lengthens
    the final glide several times more than the wind's own change.
    """

    target_n: float = 0.0
    target_e: float = 0.0
    touchdown_height: float = 9.1
    airspeed: Optional[float] = 10.87
    sink_rate: Optional[float] = 3.44
    uturn_time: float = 10.9
    uturn_overshoot: float = 34.0
    uturn_height_loss: float = 55.0
    pattern_offset: float = 60.0
    pattern_side: int = 0
    capture_radius: float = 30.0
    loiter_radius: float = 60.0
    lap_loss_factor: float = 2.0
    final_leg_min: float = 60.0
    final_leg_max: float = 1500.0
    height_margin: float = 0.0
    calm_wind: float = 0.5
    calm_final_heading: Optional[float] = None
    k_path: float = 1.0 / 40.0
    chi_inf: float = math.radians(60.0)
    k_orbit: float = 2.0
    final_capture_angle: float = math.radians(20.0)
    s_turn_max: float = math.radians(50.0)
    s_turn_min: float = math.radians(10.0)
    s_turn_band: float = 20.0
    s_turn_stop_height: float = 80.0
    s_turn_start_excess: float = 25.0
    s_turn_end_excess: float = 5.0
    gate_angle: float = math.radians(25.0)
    performance_filter_time: float = 3.0
    wind_correction: bool = True
    course_settle_time: float = 0.0
    wind_shear_z0: float = 0.0
    side_from_first_turn: bool = False

    def __post_init__(self):
        for name in ("target_n", "target_e"):
            require_finite(name, getattr(self, name))
        require_range("touchdown_height", self.touchdown_height, 0.0, 1e4, "m")
        for name in ("airspeed", "sink_rate"):
            if getattr(self, name) is not None:
                _positive(name, getattr(self, name), "m/s")
        for name, unit in (("uturn_time", "s"), ("pattern_offset", "m"), ("capture_radius", "m"), ("loiter_radius", "m"),
                           ("lap_loss_factor", "1"), ("final_leg_min", "m"), ("final_leg_max", "m"),
                           ("calm_wind", "m/s"), ("k_path", "1/m"), ("k_orbit", "1"), ("s_turn_band", "m"),
                           ("performance_filter_time", "s")):
            _positive(name, getattr(self, name), unit)
        for name in ("height_margin", "s_turn_stop_height", "uturn_height_loss", "s_turn_end_excess"):
            require_range(name, getattr(self, name), 0.0, 1e4, "m")
        require_range("course_settle_time", self.course_settle_time, 0.0, 1e4, "s")
        require_range("wind_shear_z0", self.wind_shear_z0, 0.0, 10.0, "m")
        require_range("s_turn_start_excess", self.s_turn_start_excess, self.s_turn_end_excess, 1e4, "m")
        require_range("uturn_overshoot", self.uturn_overshoot, -1e4, 1e4, "m")
        require_range("chi_inf", self.chi_inf, 1e-3, HALF_PI, "rad")
        require_range("final_capture_angle", self.final_capture_angle, 1e-3, HALF_PI, "rad")
        require_range("s_turn_max", self.s_turn_max, 0.0, HALF_PI, "rad")
        require_range("s_turn_min", self.s_turn_min, 0.0, self.s_turn_max, "rad")
        require_range("gate_angle", self.gate_angle, 1e-3, HALF_PI, "rad")
        if self.final_leg_max < self.final_leg_min:
            raise ModelInputError(f"final_leg_max = {self.final_leg_max} m is below final_leg_min = "
                                  f"{self.final_leg_min} m")
        if isinstance(self.pattern_side, bool) or self.pattern_side not in (-1, 0, 1):
            raise ModelInputError(f"pattern_side = {self.pattern_side!r}; expected -1 (left), 0 (auto) "
                                  f"or +1 (right)")
        if self.calm_final_heading is not None:
            require_finite("calm_final_heading", self.calm_final_heading)

    @classmethod
    def calibrated(cls, vehicle=None, ndi_config=None, rho: float = 1.225, delta_s: float = 0.0,
                   max_wind: float = 8.0, **overrides) -> "LandingConfig":
        """A config fitted to the onboard vehicle and the controller's gains.

        Glide figures from the vehicle's trimmed straight glide; U-turn figures from
        `calibrate_uturn`; pattern_offset = the U-turn diameter 2 r, capture_radius =
        max(30 m, r); loiter_radius =
        1.3 r (V_a + max_wind) / V_a, so that the orbit's ground circle needs at most 1/1.3
        of the turn rate the U-turn showed (max_wind 8 m/s: the NASA study's winds reach
        7.9 m/s). Keyword overrides win.
        """
        from .vehicle import default_vehicle
        w = require_range("max_wind", max_wind, 0.0, 100.0, "m/s")
        from .controller import onboard_model
        v = vehicle if vehicle is not None else default_vehicle()
        glide = _glide_plant(v, delta_s, rho)
        ut = calibrate_uturn(v, ndi_config, rho=rho, delta_s=delta_s)
        va = float(glide.ground_speed)
        cfg = ndi_config if ndi_config is not None else onboard_model(v).design_config()
        settle = heading_settle_time(cfg.omega_r, cfg.omega_psi)
        sink = float(glide.descent_rate)
        # an S-turn's reversal and recovery take about two settling times: none that late
        kw = dict(course_settle_time=settle, wind_shear_z0=MIL_TERMINAL_Z0, side_from_first_turn=True, final_leg_min=max(cls.final_leg_min, va * settle),
                  s_turn_stop_height=max(cls.s_turn_stop_height, 2.0 * sink * settle),
                  airspeed=va, sink_rate=float(glide.descent_rate), uturn_time=float(ut.time),
                  uturn_overshoot=float(ut.overshoot), uturn_height_loss=float(ut.height_loss),
                  pattern_offset=float(ut.diameter), capture_radius=max(30.0, 0.5 * float(ut.diameter)),
                  loiter_radius=1.3 * 0.5 * float(ut.diameter) * (va + w) / va)
        kw.update(overrides)
        return cls(**kw)

    def as_dict(self) -> dict:
        return asdict(self)


class LandingGuidance:
    """The landing pattern of the module docstring; `update(x, wind_ned, dt)` -> GuidanceOutput.

    State (``get_state``): phase (name), initialized, psi_land, side, turn_dir (of the
    U-turn), s_sign (current S-turn side), in_gate, h_gate (height at the last ENERGY gate
    entry, or None), dh_lap (height lost on the last full orbit, or None), va_filt, ws_filt
    (filtered airspeed and sink rate, None before the first update).
    """

    SCHEMA = "landing_guidance/1"

    def __init__(self, config: LandingConfig | None = None, site: LandingSite | None = None,
                 site_margin: float = 15.0, site_search_angle: float = math.radians(60.0)):
        """site: the landing area whose runways the landing avoids (None: no site logic);
        site_margin: how far inside the grass a shifted touchdown is planned [m];
        site_search_angle: half width of the DIRECT course search [rad] (module docstring)."""
        self.config = config if config is not None else LandingConfig()
        if not isinstance(self.config, LandingConfig):
            raise ModelInputError(f"config = {config!r}; expected a LandingConfig")
        if site is not None and not isinstance(site, LandingSite):
            raise ModelInputError(f"site = {site!r}; expected a LandingSite or None")
        self.site = site
        self.site_margin = require_range("site_margin", site_margin, 0.0, 500.0, "m")
        self.site_search_angle = require_range("site_search_angle", site_search_angle, 0.0, math.pi, "rad")
        self.planned_touchdown: tuple[float, float] = (self.config.target_n, self.config.target_e)
        self.planned_area: Optional[str] = None
        # the site's class of the target, which every update plans first (neither moves)
        self._target_area = None if site is None else site.classify(self.config.target_n, self.config.target_e)
        self.reset()

    def reset(self) -> None:
        self.phase = _HOMING
        self.initialized = False
        self.psi_land = 0.0
        self.side = 1
        self.turn_dir = 1
        self.s_sign = 1
        self.s_active = False
        self.in_gate = False
        self.h_gate: Optional[float] = None
        self.dh_lap: Optional[float] = None
        self.va_filt: Optional[float] = None
        self.ws_filt: Optional[float] = None

    @property
    def landed(self) -> bool:
        return self.phase is _LANDED

    # ---- the law ----------------------------------------------------------------------
    def update(self, x, wind_ned=(0.0, 0.0, 0.0), dt: float = 0.0) -> GuidanceOutput:
        """One guidance evaluation; dt [s] advances the performance filter (0: hold)."""
        n, e, h = _xy(x)
        wn, we, wd = _wind(wind_ned)
        return self._update(x, n, e, h, wn, we, wd, require_range("guidance dt", dt, 0.0, DT_MAX, "s"))

    def update_checked(self, x: list, wn: float, we: float, wd: float, dt: float) -> GuidanceOutput:
        """`update` with the state and the wind already checked, positionally: x a list of 18
        finite floats, the wind's components finite floats (the controller's checked entry
        point has checked both); dt is checked here."""
        if not 0.0 <= dt <= DT_MAX:
            require_range("guidance dt", dt, 0.0, DT_MAX, "s")
        return self._update(x, x[_IN], x[_IE], x[_IH], wn, we, wd, dt)

    def _update(self, x, n, e, h, wn, we, wd, dt):
        cfg = self.config
        va, ws = self._performance(x, wn, we, wd, dt)
        tn, te = cfg.target_n, cfg.target_e
        w = math.hypot(wn, we)
        dist = math.hypot(tn - n, te - e)
        if not self.initialized:
            self._initialize(n, e, w, wn, we, x[5])
        self._plan(tn, te)
        if self.phase in (_HOMING, _ENERGY) and w >= cfg.calm_wind:
            self.psi_land = math.atan2(-we, -wn)
        psi_land = self.psi_land
        fc, fs = math.cos(psi_land), math.sin(psi_land)
        a = (n - tn) * fc + (e - te) * fs          # along the final direction (negative before T)
        lat = -(n - tn) * fs + (e - te) * fc       # right of the final line
        gk = log_shear_mean_factor(h, cfg.touchdown_height, cfg.wind_shear_z0)
        gwn, gwe = gk * wn, gk * we                 # the mean wind of a glide to the ground
        gs_final = ground_speed_along(psi_land, va, gwn, gwe)
        gs_down = ground_speed_along(psi_land + math.pi, va, wn, we)
        chi_to_target = bearing(n, e, tn, te)
        h_direct = cfg.touchdown_height + ws * dist / ground_speed_along(chi_to_target, va, gwn, gwe)
        en = tn - self.side * cfg.pattern_offset * fs   # entry point E, abeam the target
        ee = te + self.side * cfg.pattern_offset * fc
        w_f = wn * fc + we * fs                        # wind along the final direction
        psi_final = wind_corrected_heading(psi_land, va, wn, we) if cfg.wind_correction else psi_land
        turn_dir, frac = self._turn_to_final(x[5], psi_final, lat)
        a_after = a + frac * (w_f * cfg.uturn_time - cfg.uturn_overshoot)
        turn_excess = (h - frac * cfg.uturn_height_loss - cfg.touchdown_height - cfg.height_margin
                       - ws * max(-a_after, 0.0) / gs_final)
        turn_now = a_after < 0.0 and turn_excess <= 0.0

        ph = self.phase
        if h <= cfg.touchdown_height:
            ph = _LANDED
        elif ph is _HOMING:
            if turn_now:
                ph, self.turn_dir = _TURN_FINAL, turn_dir
            elif h <= h_direct:
                ph = _DIRECT
            elif math.hypot(en - n, ee - e) <= cfg.capture_radius:
                need = self._h_needed_at_entry(ws, gs_down, gs_final, w_f)
                if h > need + self._lap_loss(va, ws):
                    ph = _ENERGY
                else:
                    ph = _DOWNWIND
                self.in_gate, self.h_gate = False, None
        elif ph is _ENERGY:
            if h <= h_direct:
                ph = _DIRECT
        elif ph is _DOWNWIND:
            if h <= h_direct:
                ph = _DIRECT
            elif turn_now or -a >= cfg.final_leg_max:
                ph, self.turn_dir = _TURN_FINAL, turn_dir
        self.phase = ph

        excess = 0.0
        if ph is _HOMING:
            chi = bearing(n, e, en, ee)
            excess = h - h_direct
        elif ph is _ENERGY:
            chi, excess = self._energy(n, e, h, en, ee, fc, fs, va, ws, gs_down, gs_final, w_f)
        elif ph is _DOWNWIND:
            chi, _x, _a = line_following_course(n, e, en, ee, psi_land + math.pi, cfg.k_path, cfg.chi_inf)
            excess = turn_excess
        elif ph is _TURN_FINAL:
            psi, done = uturn_heading_command(x[5], psi_final, self.turn_dir, cfg.final_capture_angle)
            if not done:
                return _new_output((psi, int(ph), wrap_angle(psi_land), dist, turn_excess, psi_land))
            self.phase = self._start_final(lat)
            return self._final(n, e, h, a, lat, va, ws, gs_final, wn, we, dist, (gwn, gwe))
        elif ph is _FINAL:
            return self._final(n, e, h, a, lat, va, ws, gs_final, wn, we, dist, (gwn, gwe))
        elif ph is _DIRECT:
            chi = chi_to_target
            excess = h - h_direct
            if self.site is not None:
                chi_site = self._site_course(n, e, h, chi, va, ws, gwn, gwe, nearest_target=True)
                chi = chi if chi_site is None else chi_site
        else:   # LANDED
            chi = psi_land
        psi = wind_corrected_heading(chi, va, wn, we) if cfg.wind_correction else wrap_angle(chi)
        return _new_output((psi, int(self.phase), wrap_angle(chi), dist, excess, psi_land))

    def _performance(self, x, wn, we, wd, dt):
        """(V_a, w_s) for the plan: the configured figures, or the filtered measurement
        (the filter runs in both cases, so its state is always meaningful)."""
        cfg = self.config
        va, ws = air_data(x, wn, we, wd)
        if self.va_filt is None or self.ws_filt is None:
            self.va_filt, self.ws_filt = va, ws
        elif dt > 0.0:
            k = dt / (cfg.performance_filter_time + dt)
            self.va_filt += k * (va - self.va_filt)
            self.ws_filt += k * (ws - self.ws_filt)
        return (cfg.airspeed if cfg.airspeed is not None else self.va_filt,
                cfg.sink_rate if cfg.sink_rate is not None else self.ws_filt)

    def _initialize(self, n, e, w, wn, we, psi_p=None):
        cfg = self.config
        if w >= cfg.calm_wind:
            self.psi_land = math.atan2(-we, -wn)
        elif cfg.calm_final_heading is not None:
            self.psi_land = wrap_angle(cfg.calm_final_heading)
        else:
            self.psi_land = bearing(n, e, cfg.target_n, cfg.target_e)
        if cfg.pattern_side != 0:
            self.side = cfg.pattern_side
        else:
            lat = -(n - cfg.target_n) * math.sin(self.psi_land) + (e - cfg.target_e) * math.cos(self.psi_land)
            if cfg.side_from_first_turn and psi_p is not None:
                # headed away from the target: the first turn (the shorter way round to the
                # bearing) displaces the vehicle by about a U-turn diameter across its heading,
                # whose component across the final line adds to the lateral offset
                d = wrap_angle(bearing(n, e, cfg.target_n, cfg.target_e) - psi_p)
                if abs(d) > HALF_PI:
                    k = 1 if d >= 0.0 else -1
                    lat += k * cfg.pattern_offset * math.cos(psi_p - self.psi_land)
            self.side = -1 if lat < -1.0 else 1
        self.initialized = True

    def _turn_to_final(self, psi_p, psi_final, lat) -> tuple[int, float]:
        """(direction, heading change / pi) of the turn onto the final heading: the shorter
        way up to 160 deg; beyond that (a U-turn from the downwind leg) toward the final line,
        the pattern's way when on it."""
        d = wrap_angle(psi_final - psi_p)
        if abs(d) <= UTURN_SHORT_WAY:
            return (1 if d >= 0.0 else -1), abs(d) / math.pi
        if abs(lat) < 1.0:
            k = self.side
        else:
            k = 1 if lat > 0.0 else -1
        return k, ((k * d) % TWO_PI) / math.pi

    def _start_final(self, lat) -> Phase:
        self.s_sign = 1 if lat < 0.0 else -1     # a first S-turn toward the line
        self.s_active = False
        return _FINAL

    def _h_needed_at_entry(self, ws, gs_down, gs_final, w_f) -> float:
        """Height needed at E for the shortest planned pattern: final_leg_min downwind, the
        U-turn, the final back to the target."""
        cfg = self.config
        d = cfg.final_leg_min
        d_after = d + cfg.uturn_overshoot - w_f * cfg.uturn_time
        return (cfg.touchdown_height + cfg.height_margin + ws * d / gs_down + cfg.uturn_height_loss
                + ws * max(d_after, 0.0) / gs_final)

    def _lap_loss(self, va, ws) -> float:
        """Height lost on one orbit: measured on the last lap, else the estimate."""
        if self.dh_lap is not None:
            return self.dh_lap
        return self.config.lap_loss_factor * TWO_PI * self.config.loiter_radius / va * ws

    def _energy(self, n, e, h, en, ee, fc, fs, va, ws, gs_down, gs_final, w_f):
        cfg = self.config
        side = self.side
        # orbit centre: from E toward the final line, so that the orbit turns the pattern's way
        cn = en + side * cfg.loiter_radius * fs
        ce = ee - side * cfg.loiter_radius * fc
        chi, _err = orbit_course(n, e, cn, ce, cfg.loiter_radius, side, cfg.k_orbit)
        rel = wrap_angle(math.atan2(ee - ce, en - cn) - math.atan2(e - ce, n - cn))
        inside = abs(rel) <= cfg.gate_angle
        if inside and not self.in_gate:
            if self.h_gate is not None:
                self.dh_lap = self.h_gate - h
            self.h_gate = h
        self.in_gate = inside
        need = self._h_needed_at_entry(ws, gs_down, gs_final, w_f)
        lap = self._lap_loss(va, ws)
        to_gate = ((side * rel) % TWO_PI) / TWO_PI * lap      # height lost flying on to E
        if (inside and h - lap < need) or (not inside and h - to_gate < need):
            self.phase = _DOWNWIND
            chi, _x, _a = line_following_course(n, e, en, ee, self.psi_land + math.pi, cfg.k_path,
                                                cfg.chi_inf)
        return chi, h - need

    # ---- landing site ---------------------------------------------------------------------
    def _plan(self, n, e) -> None:
        self.planned_touchdown = (n, e)
        if self.site is None:
            self.planned_area = None
        elif n == self.config.target_n and e == self.config.target_e:
            self.planned_area = self._target_area
        else:
            self.planned_area = self.site.classify(n, e)

    def _site_course(self, n, e, h, chi_ref, va, ws, wn, we, nearest_target: bool) -> Optional[float]:
        """The ground course to fly instead of chi_ref so that the straight glide touches down
        on grass (module docstring), or None if chi_ref's touchdown is acceptable already (or
        every course searched ends on a runway)."""
        site, cfg = self.site, self.config
        hh = max(h - cfg.touchdown_height, 0.0)

        def touchdown(chi):
            s = hh * ground_speed_along(chi, va, wn, we) / ws
            return n + s * math.cos(chi), e + s * math.sin(chi)

        p = touchdown(chi_ref)
        half = 0.5 * self.site_margin
        if site.grass_depth(p[0], p[1], True) >= half:
            # that deep in the triangle, the point is primary and its grass depth no less: the
            # test below in one polygon query
            self.planned_touchdown, self.planned_area = p, PRIMARY
            return None
        self._plan(*p)
        if self.planned_area in GRASS and site.grass_depth(*p) >= half:
            return None
        tn, te = cfg.target_n, cfg.target_e
        step = math.radians(2.0)
        nstep = int(self.site_search_angle / step)
        rated = []
        # the courses nearest chi_ref first (0, -1, 1, -2, ...): when the rank is the course
        # offset, the first primary point deep enough is the choice below, the search can stop
        for k in range(2 * nstep + 1):
            i = (k + 1) // 2 if k % 2 == 0 else -((k + 1) // 2)
            q = touchdown(chi_ref + i * step)
            c = site.classify(*q)
            if c != RUNWAY:
                dep = site.grass_depth(*q) if c in GRASS else 0.0
                if not nearest_target and c == PRIMARY and dep >= self.site_margin:
                    self._plan(*q)
                    return wrap_angle(chi_ref + i * step)
                rank = math.hypot(q[0] - tn, q[1] - te) if nearest_target else abs(i)
                rated.append((c, dep, rank, i, q))
        rated.sort(key=lambda r: r[3])      # course order: the ties below fall as they did
        for cls in (PRIMARY, ALTERNATE, OUTSIDE):
            pts = [r for r in rated if r[0] == cls]
            if not pts:
                continue
            deep = [r for r in pts if r[1] >= self.site_margin or cls == OUTSIDE]
            best = min(deep, key=lambda r: r[2]) if deep else max(pts, key=lambda r: r[1])
            self._plan(*best[4])
            return wrap_angle(chi_ref + best[3] * step)
        return None

    def _final(self, n, e, h, a, lat, va, ws, gs_final, wn, we, dist, glide_wind) -> GuidanceOutput:
        cfg = self.config
        psi_land = self.psi_land
        hh = h - cfg.touchdown_height
        d = -a
        if self.site is not None:
            chi_line, _x, _a = line_following_course(n, e, cfg.target_n, cfg.target_e, psi_land, cfg.k_path,
                                                     cfg.chi_inf)
            chi_site = self._site_course(n, e, h, chi_line, va, ws, *glide_wind, nearest_target=False)
            if chi_site is not None:
                psi = wind_corrected_heading(chi_site, va, wn, we) if cfg.wind_correction else chi_site
                return _new_output((psi, int(_FINAL), chi_site, dist, 0.0, psi_land))
            if d > 0.0 and hh > cfg.s_turn_stop_height and d * ws / gs_final <= hh:
                self._plan(cfg.target_n, cfg.target_e)      # the S-turns below can still reach the target
        excess = hh - ws * max(d, 0.0) / gs_final      # above the straight glide to the target
        sigma = 0.0
        if d > 0.0 and hh > cfg.s_turn_stop_height:
            if excess >= cfg.s_turn_start_excess:
                self.s_active = True
            elif excess <= cfg.s_turn_end_excess:
                self.s_active = False
            if self.s_active:
                # straight run below s_turn_stop_height; the S-turns above it use up the rest
                d_rest = d - cfg.s_turn_stop_height * gs_final / ws
                need_gs = d_rest / (hh - cfg.s_turn_stop_height) * ws
                w_par = glide_wind[0] * math.cos(psi_land) + glide_wind[1] * math.sin(psi_land)
                c = (need_gs - w_par) / va
                if c < 1.0:
                    sigma = math.acos(max(c, math.cos(cfg.s_turn_max)))
        else:
            self.s_active = False
        if sigma >= cfg.s_turn_min:
            if self.s_sign * lat >= cfg.s_turn_band:
                self.s_sign = -self.s_sign
            psi_line = wind_corrected_heading(psi_land, va, wn, we) if cfg.wind_correction else psi_land
            psi = wrap_angle(psi_line + self.s_sign * sigma)
            chi = psi_land + self.s_sign * sigma
        else:
            chi, _x, _a = line_following_course(n, e, cfg.target_n, cfg.target_e, psi_land, cfg.k_path,
                                                cfg.chi_inf)
            psi = wind_corrected_heading(chi, va, wn, we) if cfg.wind_correction else wrap_angle(chi)
        return _new_output((psi, int(_FINAL), wrap_angle(chi), dist, excess, psi_land))

    # ---- state ------------------------------------------------------------------------
    _KEYS = ("phase", "initialized", "psi_land", "side", "turn_dir", "s_sign", "s_active", "in_gate", "h_gate",
             "dh_lap", "va_filt", "ws_filt")

    def get_state(self) -> dict:
        def opt(v):
            return None if v is None else float(v)
        return {"schema": self.SCHEMA, "phase": self.phase.name, "initialized": bool(self.initialized),
                "psi_land": float(self.psi_land), "side": int(self.side), "turn_dir": int(self.turn_dir),
                "s_sign": int(self.s_sign), "s_active": bool(self.s_active), "in_gate": bool(self.in_gate),
                "h_gate": opt(self.h_gate),
                "dh_lap": opt(self.dh_lap), "va_filt": opt(self.va_filt), "ws_filt": opt(self.ws_filt)}

    def set_state(self, state: Mapping) -> None:
        """Restore a state from `get_state`; raises ModelInputError (changing nothing) if invalid."""
        if not isinstance(state, Mapping) or state.get("schema") != self.SCHEMA:
            raise ModelInputError(f"landing guidance state: expected a mapping with schema {self.SCHEMA!r}")
        for k in self._KEYS:
            if k not in state:
                raise ModelInputError(f"landing guidance state: missing key {k!r}")
        name = state["phase"]
        if not isinstance(name, str) or name not in Phase.__members__:
            raise ModelInputError(f"landing guidance state: phase = {name!r}; expected one of "
                                  f"{list(Phase.__members__)}")
        for k in ("initialized", "in_gate", "s_active"):
            if not isinstance(state[k], bool):
                raise ModelInputError(f"landing guidance state: {k} = {state[k]!r}; expected true or false")
        for k in ("side", "turn_dir", "s_sign"):
            v = state[k]
            if isinstance(v, bool) or v not in (-1, 1):
                raise ModelInputError(f"landing guidance state: {k} = {v!r}; expected -1 or +1")
        psi = require_range("landing guidance state psi_land", state["psi_land"], -math.pi, math.pi, "rad")
        opt = {}
        for k in ("h_gate", "dh_lap", "va_filt", "ws_filt"):
            v = state[k]
            opt[k] = None if v is None else require_finite(f"landing guidance state {k}", v)
        for k in ("va_filt", "ws_filt"):
            if opt[k] is not None and opt[k] <= 0.0:
                raise ModelInputError(f"landing guidance state: {k} = {opt[k]}; expected > 0")
        self.phase = Phase[name]
        self.initialized = state["initialized"]
        self.psi_land = psi
        self.side = int(state["side"])
        self.turn_dir = int(state["turn_dir"])
        self.s_sign = int(state["s_sign"])
        self.s_active = state["s_active"]
        self.in_gate = state["in_gate"]
        for k, v in opt.items():
            setattr(self, k, v)
