"""Tests of the guidance (models/guidance.py): waypoint homing and the landing pattern.

The landing task is the NASA parawing study's (seed 001): start up to 609.6 m upwind of
the target, land at the centre heading into the wind, the run ends at 9.1 m. The study's
pilot missed by 70.1 m on average (s.d. 55.5 m; 50.9 m with the high-turn-rate vehicle)
and had 59 % of his runs within 10 deg of the into-wind heading. The thresholds here
(miss < 30 m, heading and track error < 10 deg) are the pilot's heading criterion and
well under his mean miss; the actual figures are printed (pytest -s). Closed loops: the
plant at h = 0.01 s with a zero-order hold (tests/closed_loop.py), constant wind, the
controller with the seed's gains and the plant's own vehicle as its onboard model.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from parafoil_cosim.models.controller import NDIConfig, NDIController
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.guidance import (
    LandingConfig, LandingGuidance, Phase, WaypointGuidance, bearing, calibrate_uturn,
    ground_speed_along, line_following_course, orbit_course, uturn_heading_command,
    wind_corrected_heading)

from closed_loop import fly

DEG = math.pi / 180.0
TOUCHDOWN = 9.1               # m, NASA study: the run ends at 30 ft


@pytest.fixture(scope="module")
def landing_config(vehicle):
    """The pattern fitted to the onboard vehicle (= the plant's here) and the seed's gains; the
    closed loops here fly a wind constant with height, so no shear is assumed below."""
    return LandingConfig.calibrated(vehicle, NDIConfig(), wind_shear_z0=0.0)


def start_state(glide, n, e, h, psi, wind):
    """Trimmed glide at (n, e, h) heading psi, moving with the (constant) air mass."""
    x = glide.state(n, e, h, psi)
    x[15] += wind[0]
    x[16] += wind[1]
    x[17] += wind[2]
    return x


def land(vehicle, glide, config, n, e, h, psi, wind):
    g = LandingGuidance(config)
    c = NDIController(NDIConfig(), vehicle, guidance=g)
    f = fly(vehicle, c, start_state(glide, n, e, h, psi, wind), 600.0, wind=wind,
            commands=dict(mode=3), stop=lambda t, x: x[2] <= TOUCHDOWN)
    xe = f.x[-1]
    miss = math.hypot(xe[0] - config.target_n, xe[1] - config.target_e)
    herr = math.degrees(abs(math.remainder(xe[5] - g.psi_land, 2 * math.pi)))
    track = math.atan2(xe[16], xe[15])            # flight-path direction (the study's lambda)
    terr = math.degrees(abs(math.remainder(track - g.psi_land, 2 * math.pi)))
    phases = [Phase(p).name for i, p in enumerate(f.phase) if i == 0 or p != f.phase[i - 1]]
    return f, g, miss, herr, terr, phases


def report(name, f, miss, herr, terr, phases):
    xe = f.x[-1]
    print(f"\n{name}: landed after {f.t[-1]:.1f} s at ({xe[0]:.1f}, {xe[1]:.1f}) m: miss {miss:.1f} m, "
          f"heading error {herr:.1f} deg, track error {terr:.1f} deg; phases {' > '.join(phases)}")


# ----- geometry ----------------------------------------------------------------------------

def test_bearing_is_clockwise_from_north():
    assert bearing(0, 0, 1, 0) == pytest.approx(0.0)
    assert bearing(0, 0, 0, 1) == pytest.approx(math.pi / 2)
    assert bearing(0, 0, -1, -1e-12) == pytest.approx(-math.pi, abs=1e-9)


@pytest.mark.parametrize("course_deg, wind", [(0, (0, 4)), (90, (-3, 2)), (-135, (5, 5)), (30, (0, 0))])
def test_wind_corrected_heading_puts_the_ground_track_on_the_course(course_deg, wind):
    """Wind triangle: air velocity V_a (cos psi, sin psi) plus the wind lies along the course."""
    va, chi = 10.74, course_deg * DEG
    psi = wind_corrected_heading(chi, va, *wind)
    gn, ge = va * math.cos(psi) + wind[0], va * math.sin(psi) + wind[1]
    assert abs(math.remainder(math.atan2(ge, gn) - chi, 2 * math.pi)) < 1e-12
    assert ground_speed_along(chi, va, *wind) == pytest.approx(math.hypot(gn, ge))


def test_wind_stronger_than_the_airspeed_gives_a_bounded_best_effort():
    psi = wind_corrected_heading(0.0, 5.0, 0.0, -9.0)       # 9 m/s crosswind, 5 m/s airspeed
    assert psi == pytest.approx(math.pi / 2)               # straight into the crosswind
    assert ground_speed_along(0.0, 5.0, -9.0, 0.0) == pytest.approx(0.3)   # floored


def test_line_and_orbit_following_point_the_right_way():
    chi, cross, along = line_following_course(10.0, 50.0, 0.0, 0.0, 0.0, 1 / 40, 60 * DEG)
    assert cross == pytest.approx(50.0) and along == pytest.approx(10.0)
    assert -60 * DEG < chi < 0.0                              # right of a northbound line: turn left
    chi, err = orbit_course(0.0, 1000.0, 0.0, 0.0, 50.0, 1, 2.0)
    assert err == pytest.approx(950.0)
    assert abs(math.remainder(chi - (-math.pi / 2), 2 * math.pi)) < 0.05   # far outside: at the centre
    chi, err = orbit_course(0.0, 50.0, 0.0, 0.0, 50.0, 1, 2.0)            # on the circle, clockwise
    assert err == pytest.approx(0.0) and chi == pytest.approx(math.pi)     # east point: heading south


def test_uturn_command_leads_in_the_turn_direction_and_captures():
    psi, done = uturn_heading_command(math.pi, 0.0, 1, 20 * DEG)
    assert not done and psi == pytest.approx(-math.pi / 2)    # right turn from south: lead west
    psi, done = uturn_heading_command(math.pi, 0.0, -1, 20 * DEG)
    assert not done and psi == pytest.approx(math.pi / 2)
    psi, done = uturn_heading_command(-10 * DEG, 0.0, 1, 20 * DEG)
    assert done and psi == 0.0


def test_default_uturn_figures_match_the_default_vehicle(vehicle):
    """LandingConfig's defaults are documented as calibrate_uturn of the default vehicle with
    the seed's gains: flag them when the model moves away (20 %)."""
    u = calibrate_uturn(vehicle, NDIConfig())
    d = LandingConfig()
    print(f"\nU-turn of the default vehicle under the seed's gains: {u.time:.2f} s, overshoot "
          f"{u.overshoot:.1f} m, diameter {u.diameter:.1f} m, height loss {u.height_loss:.1f} m")
    assert u.time == pytest.approx(d.uturn_time, rel=0.2)
    assert u.overshoot == pytest.approx(d.uturn_overshoot, rel=0.2)
    assert u.diameter == pytest.approx(d.pattern_offset, rel=0.2)
    assert u.height_loss == pytest.approx(d.uturn_height_loss, rel=0.2)


# ----- waypoint homing ----------------------------------------------------------------------

def test_waypoint_homing_aims_the_ground_track_in_a_crosswind(vehicle, glide):
    """Target 600 m north, 4 m/s wind toward the east. With the wind correction the GROUND
    TRACK points at the target (off by less than a third of the uncorrected error after the
    initial 10 s turn-in); homing on the bearing alone points the heading there and the track is off by
    about the drift angle atan(4 / V_a), V_a the straight glide's horizontal airspeed."""
    wind = (0.0, 4.0, 0.0)
    off = {}
    for corr in (True, False):
        g = WaypointGuidance([(600.0, 0.0)], acceptance_radius=30.0, wind_correction=corr)
        c = NDIController(NDIConfig(), vehicle, guidance=g)
        f = fly(vehicle, c, start_state(glide, 0, 0, 1000, 0, wind), 60.0, wind=wind,
                commands=dict(mode=3), stop=lambda t, x: math.hypot(600.0 - x[0], x[1]) < 60.0)
        k = f.t >= 10.0
        track = np.arctan2(f.col("v_c")[k], f.col("u_c")[k])
        to_target = np.arctan2(-f.col("y_e")[k], 600.0 - f.col("x_n")[k])
        off[corr] = float(np.degrees(np.max(np.abs(np.remainder(track - to_target + np.pi, 2 * np.pi) - np.pi))))
    print(f"\nhoming in a 4 m/s crosswind: largest angle between ground track and bearing to the target "
          f"{off[True]:.2f} deg with wind correction, {off[False]:.2f} deg without")
    drift = math.degrees(math.atan2(4.0, glide.ground_speed))
    assert off[True] < off[False] / 3.0
    assert off[False] > 0.5 * drift


def test_waypoints_are_taken_in_order_and_the_state_round_trips(glide):
    g = WaypointGuidance([(100.0, 0.0), (100.0, 100.0)], acceptance_radius=20.0)
    x = glide.state(90.0, 0.0, 500.0, 0.0)
    out = g.update(x)
    assert out.phase == 1 and out.course_cmd == pytest.approx(math.atan2(100.0, 10.0))
    s = json.loads(json.dumps(g.get_state()))
    g2 = WaypointGuidance([(100.0, 0.0), (100.0, 100.0)], acceptance_radius=20.0)
    g2.set_state(s)
    assert g2.update(x) == g.update(x)
    for bad in ({"schema": "waypoint_guidance/1", "index": 2}, {"schema": "waypoint_guidance/1", "index": True}, {}):
        with pytest.raises(ModelInputError):
            g2.set_state(bad)
    with pytest.raises(ModelInputError, match="waypoint"):
        WaypointGuidance([])


# ----- the landing task ---------------------------------------------------------------------

def test_landing_upwind_start_in_a_5_m_s_wind(vehicle, glide, landing_config):
    """The brief's case: 600 m high, 500 m upwind of the target (wind from the north, 5 m/s),
    heading into the wind as the study's flights began."""
    f, g, miss, herr, terr, phases = land(vehicle, glide, landing_config, 500.0, 0.0, 600.0, 0.0, (-5.0, 0.0, 0.0))
    report("upwind start, 5 m/s from the north", f, miss, herr, terr, phases)
    assert g.psi_land == pytest.approx(0.0)                 # into the wind: north
    assert phases[-1] == "FINAL"
    assert g.update(f.x[-1], (-5.0, 0.0, 0.0), 0.01).phase == Phase.LANDED
    assert miss < 30.0 and herr < 10.0 and terr < 10.0


def test_landing_in_calm_air(vehicle, glide, landing_config):
    """Wind D of the study is nearly calm: the final heading is then free (here the bearing
    from the start to the target); same start, heading away from the target. With no wind to
    bleed energy the default lands long, within half the pilot's mean miss of wind D (103 m)."""
    f, g, miss, herr, terr, phases = land(vehicle, glide, landing_config, 500.0, 0.0, 600.0, 0.0, (0.0, 0.0, 0.0))
    report("calm, start 500 m north heading north", f, miss, herr, terr, phases)
    assert g.psi_land == pytest.approx(math.pi)             # bearing start -> target
    assert miss < 0.5 * 103.1 and herr < 15.0 and terr < 15.0


def test_landing_from_a_crosswind_start(vehicle, glide, landing_config):
    """500 m east of the target (abeam, across a 5 m/s wind from the north), heading north."""
    f, g, miss, herr, terr, phases = land(vehicle, glide, landing_config, 0.0, 500.0, 600.0, 0.0, (-5.0, 0.0, 0.0))
    report("crosswind start 500 m east, 5 m/s from the north", f, miss, herr, terr, phases)
    assert miss < 30.0 and herr < 10.0 and terr < 10.0


@pytest.mark.slow
def test_landing_in_the_study_strongest_wind(vehicle, glide, landing_config):
    """Wind A of the study: 7.9 m/s at the start altitude 609.6 m (here constant), from the
    south-west, start 500 m upwind."""
    w = 7.9
    wind = (w * math.cos(45 * DEG), w * math.sin(45 * DEG), 0.0)   # blowing toward the north-east
    n0, e0 = -500.0 * math.cos(45 * DEG), -500.0 * math.sin(45 * DEG)
    f, g, miss, herr, terr, phases = land(vehicle, glide, landing_config, n0, e0, 609.6, -135 * DEG, wind)
    report("wind A 7.9 m/s from the south-west, 609.6 m", f, miss, herr, terr, phases)
    assert g.psi_land == pytest.approx(-135 * DEG)
    assert miss < 30.0 and herr < 10.0 and terr < 10.0


@pytest.mark.slow
def test_landing_with_height_to_lose_in_orbits(vehicle, glide, landing_config):
    """1000 m above the target itself in a 5 m/s wind: most of the height goes in ENERGY
    orbits (the lap loss is measured), the rest in the downwind leg."""
    f, g, miss, herr, terr, phases = land(vehicle, glide, landing_config, 0.0, 0.0, 1000.0, 0.0, (-5.0, 0.0, 0.0))
    report("1000 m over the target, 5 m/s", f, miss, herr, terr, phases)
    assert "ENERGY" in phases and g.dh_lap is not None and g.dh_lap > 100.0
    assert miss < 50.0 and herr < 10.0 and terr < 10.0


def test_guidance_state_restores_bit_for_bit(vehicle, glide, landing_config):
    """Snapshot controller + guidance mid-flight (as JSON), restore into fresh objects: the
    continued commands are identical."""
    wind = (-5.0, 0.0, 0.0)
    g = LandingGuidance(landing_config)
    c = NDIController(NDIConfig(), vehicle, guidance=g)
    f = fly(vehicle, c, start_state(glide, 500.0, 0.0, 600.0, 0.0, wind), 50.0, wind=wind, commands=dict(mode=3))
    x = f.x[-1].tolist()
    snap = json.dumps(c.get_state())
    g2 = LandingGuidance(landing_config)
    c2 = NDIController(NDIConfig(), vehicle, guidance=g2, b_nominal=c.b_nominal)
    c2.set_state(json.loads(snap))
    a = fly(vehicle, c, x, 20.0, wind=wind, commands=dict(mode=3))
    b = fly(vehicle, c2, x, 20.0, wind=wind, commands=dict(mode=3))
    assert np.array_equal(a.delta_a, b.delta_a) and np.array_equal(a.x, b.x)
    assert c.get_state() == c2.get_state()
    assert set(json.loads(snap)["guidance"]) == {
        "schema", "phase", "initialized", "psi_land", "side", "turn_dir", "s_sign", "s_active", "in_gate",
        "h_gate", "dh_lap", "va_filt", "ws_filt"}



def test_the_controllers_checked_call_of_the_guidance_flies_as_its_checked_update(vehicle, glide, landing_config):
    """The controller calls the built-in guidance's `update_checked` (its inputs already
    checked) and any other guidance object's `update`: a guidance that offers only `update`
    (a wrapper of a LandingGuidance) flies the same landing, command for command, as the
    LandingGuidance called directly; update_checked still refuses a bad dt by name."""

    class OnlyUpdate:
        def __init__(self, inner):
            self.inner = inner

        def update(self, x, wind_ned=(0.0, 0.0, 0.0), dt=0.0):
            return self.inner.update(x, wind_ned, dt)

    wind = (-5.0, 1.0, 0.0)
    x0 = start_state(glide, 500.0, 40.0, 300.0, 0.0, wind)
    direct = NDIController(NDIConfig(), vehicle, guidance=LandingGuidance(landing_config))
    wrapped = NDIController(NDIConfig(), vehicle, guidance=OnlyUpdate(LandingGuidance(landing_config)),
                            b_nominal=direct.b_nominal)
    a = fly(vehicle, direct, x0, 60.0, wind=wind, commands=dict(mode=3))
    b = fly(vehicle, wrapped, x0, 60.0, wind=wind, commands=dict(mode=3))
    assert np.array_equal(a.delta_a, b.delta_a) and np.array_equal(a.x, b.x)
    assert len(set(a.phase)) >= 2                          # the flight went through the pattern
    g = LandingGuidance(landing_config)
    with pytest.raises(ModelInputError, match="guidance dt = -0.01"):
        g.update_checked(list(map(float, x0)), -5.0, 1.0, 0.0, -0.01)

def test_measured_glide_performance_is_a_first_order_filter(glide):
    """airspeed/sink_rate None: the plan uses |V_c,h - W_h| and w_c - W_d low-passed with
    performance_filter_time (exact discrete form k = dt / (tau + dt) per call)."""
    g = LandingGuidance(LandingConfig(airspeed=None, sink_rate=None, performance_filter_time=2.0))
    x = glide.state(500.0, 0.0, 600.0, 0.0)
    g.update(x, (0.0, 0.0, 0.0), 0.01)
    assert g.va_filt == pytest.approx(glide.ground_speed) and g.ws_filt == pytest.approx(glide.descent_rate)
    x2 = x.copy()
    x2[15] -= 3.0                                          # 3 m/s slower through the air
    for _ in range(200):                                   # 2 s = one time constant
        g.update(x2, (0.0, 0.0, 0.0), 0.01)
    k = 0.01 / 2.01
    expected = glide.ground_speed - 3.0 * (1.0 - (1.0 - k) ** 200)
    assert g.va_filt == pytest.approx(expected, rel=1e-12)
    assert g.va_filt == pytest.approx(glide.ground_speed - 3.0 * (1 - math.exp(-1.0)), abs=0.01)


# ----- bad input -----------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [
    dict(touchdown_height=-1.0), dict(target_n=float("nan")), dict(loiter_radius=0.0),
    dict(pattern_side=2), dict(pattern_side=True), dict(final_leg_max=10.0), dict(s_turn_max=2.0),
    dict(s_turn_min=1.0), dict(airspeed=0.0), dict(sink_rate=float("inf")), dict(uturn_time=0.0),
    dict(s_turn_start_excess=1.0), dict(calm_final_heading=float("nan")), dict(performance_filter_time=0.0),
])
def test_bad_landing_parameters_are_rejected(kwargs):
    with pytest.raises(ModelInputError):
        LandingConfig(**kwargs)


def test_bad_guidance_inputs_and_states_are_rejected(glide):
    g = LandingGuidance()
    x = glide.state(500.0, 0.0, 600.0, 0.0)
    x_bad = x.copy()
    x_bad[2] = float("nan")
    with pytest.raises(ModelInputError, match="h"):
        g.update(x_bad)
    with pytest.raises(ModelInputError, match="wind"):
        g.update(x, (0.0, float("nan"), 0.0))
    with pytest.raises(ModelInputError, match="dt"):
        g.update(x, (0.0, 0.0, 0.0), dt=-0.01)
    g.update(x, (-5.0, 0.0, 0.0), 0.01)
    good = g.get_state()
    for change in ({"phase": "CRUISE"}, {"side": 0}, {"s_sign": True}, {"psi_land": 7.0},
                   {"dh_lap": float("nan")}, {"va_filt": -1.0}, {"in_gate": "no"}, {"schema": "x"}):
        with pytest.raises(ModelInputError):
            g.set_state({**good, **change})
    with pytest.raises(ModelInputError, match="missing"):
        g.set_state({k: v for k, v in good.items() if k != "turn_dir"})
    assert g.get_state() == good                              # a rejected state changes nothing


@pytest.mark.parametrize("omega_r, omega_psi", [(5.0, 2.0), (0.298, 0.119), (1.0, 0.1), (4.0, 1.0)])
def test_heading_settle_time_bounds_the_ideal_cascades_step(omega_r, omega_psi):
    """After heading_settle_time the ideal cascade's step response (python-control, an
    independent computation) stays within 2 % of the step, and it has not settled long before."""
    import control
    import numpy as np
    from parafoil_cosim.models.guidance import heading_settle_time
    ts = heading_settle_time(omega_r, omega_psi)
    sys_ = control.tf([omega_r * omega_psi], [1.0, omega_r, omega_r * omega_psi])
    t = np.linspace(0.0, 3.0 * ts, 6001)
    y = control.step_response(sys_, t).outputs
    assert np.all(np.abs(y[t >= ts] - 1.0) <= 0.02 + 1e-9)
    late = np.nonzero(np.abs(y - 1.0) > 0.02)[0][-1]
    assert t[late] > 0.3 * ts


def test_calibrated_guidance_waits_for_the_heading_loop():
    """calibrated() carries the controller's settling time and plans a final leg at least as
    long as the glide covers in it."""
    from parafoil_cosim.models.guidance import heading_settle_time
    from parafoil_cosim.models.parawing import load_parawing
    from parafoil_cosim.models.parawing_control import ParawingOnboard
    v = load_parawing()
    c = LandingConfig.calibrated(v)
    w_r, w_psi = ParawingOnboard(v).design_bandwidths()
    assert c.course_settle_time == pytest.approx(heading_settle_time(w_r, w_psi))
    assert c.final_leg_min >= c.airspeed * c.course_settle_time - 1e-9
    assert c.s_turn_stop_height >= 2.0 * c.sink_rate * c.course_settle_time - 1e-9


def test_log_shear_mean_factor_is_the_profiles_height_mean():
    """The glide's mean-wind factor equals the height-mean of ln(z/z0)/ln(h/z0) computed by
    numerical quadrature (an independent evaluation), and is 1 without shear."""
    from parafoil_cosim.models.guidance import MIL_TERMINAL_Z0, log_shear_mean_factor
    z0 = MIL_TERMINAL_Z0
    for h_from, h_to in ((160.0, 9.1), (600.0, 9.1), (30.0, 20.0)):
        z = np.linspace(h_to, h_from, 200001)
        expected = np.trapezoid(np.log(z / z0), z) / (h_from - h_to) / math.log(h_from / z0)
        assert log_shear_mean_factor(h_from, h_to, z0) == pytest.approx(expected, rel=1e-6)
        assert 0.0 < log_shear_mean_factor(h_from, h_to, z0) < 1.0
    assert log_shear_mean_factor(160.0, 9.1, 0.0) == 1.0          # uniform wind: unchanged
    assert log_shear_mean_factor(9.1, 9.1, z0) == 1.0             # nothing left to descend


def test_sheared_final_is_planned_with_the_weaker_wind_below(glide):
    """With wind_shear_z0 the FINAL's excess over the straight glide to the target is that of
    the height-mean wind between here and touchdown (V_g = V_a - k W), not of the wind here."""
    from parafoil_cosim.models.guidance import log_shear_mean_factor
    z0 = 0.05
    cfg = LandingConfig(wind_shear_z0=z0)
    wind = (-6.0, 0.0, 0.0)                     # from the north: the final heads north
    h = 150.0
    x = start_state(glide, -100.0, 0.0, h, 0.0, wind)   # 100 m before the target
    g = LandingGuidance(cfg)
    g.update(x, wind)
    g.phase = Phase.FINAL
    out = g.update(x, wind)
    k = log_shear_mean_factor(h, TOUCHDOWN, z0)
    gs = cfg.airspeed - k * 6.0
    assert out.height_excess == pytest.approx((h - TOUCHDOWN) - cfg.sink_rate * 100.0 / gs, abs=1e-6)
    g0 = LandingGuidance(LandingConfig())
    g0.update(x, wind)
    g0.phase = Phase.FINAL
    out0 = g0.update(x, wind)
    assert out0.height_excess == pytest.approx((h - TOUCHDOWN) - 3.44 * 100.0 / (10.87 - 6.0), abs=1e-6)


@pytest.mark.parametrize("psi0_deg, side", [(200.0, 1), (160.0, -1)])
def test_pattern_side_follows_the_first_turn_of_a_vehicle_headed_away(glide, psi0_deg, side):
    """A vehicle upwind of the target, nearly on the final line and headed into the wind
    (away from the target), gets its pattern on the side its first turn goes. The target is
    due north, behind it: from heading 200 deg the shorter turn to it is a right turn through
    west, which ends the turn west of the line (right of the southward final); from 160 deg a
    left turn through east (left). Without the rule the side is the one it starts on (5 m
    right of the final line: right)."""
    wind = (5.0, 0.0, 0.0)                       # from the south: final heading south (180 deg)
    x = start_state(glide, -600.0, -5.0, 500.0, math.radians(psi0_deg), wind)
    g = LandingGuidance(LandingConfig(side_from_first_turn=True))
    g.update(x, wind)
    assert g.side == side
    g0 = LandingGuidance(LandingConfig())
    g0.update(x, wind)
    assert g0.side == 1
