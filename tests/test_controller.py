"""Tests of the NDI controller (models/controller.py; seed 000 section VI, eq. 21-31).

Expected values come from the seed (omega_r = 5, omega_psi = 2, the first-order inner loop
of eq. 25-26, the Fig. 13 full-brake command 15.66 deg/s), from the reference notes (ideal
cascade psi/psi_cmd = 10/(s^2 + 5 s + 10)), or from the plant model itself (its trim), never
from the controller's own output. Closed loops run the plant at h = 0.01 s with a
zero-order hold (tests/closed_loop.py); measured figures are printed (pytest -s).
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from parafoil_cosim.models.controller import (
    BrakeActuator, BrakeActuatorConfig, ControlMode, NDIConfig, NDIController, clip_brake,
    heading_law, invert_yaw_affine, parse_mode, wrap_angle, yaw_rate_law)
from parafoil_cosim.models.dynamics import IDX, model_params, rhs
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.trim import trim

from closed_loop import fly

DEG = math.pi / 180.0
OMEGA_R, OMEGA_PSI = 5.0, 2.0          # seed section VI


@pytest.fixture(scope="module")
def x0(glide):
    return glide.state(0.0, 0.0, 1000.0, 0.0)


@pytest.fixture(scope="module")
def ndi(vehicle):
    return NDIController(NDIConfig(), vehicle)


def t_cross(t, y, level):
    """First time y crosses `level` upward, linearly interpolated."""
    i = int(np.argmax(y >= level))
    assert i > 0 and y[i] >= level, "level never reached"
    return t[i - 1] + (level - y[i - 1]) / (y[i] - y[i - 1]) * (t[i] - t[i - 1])


def ideal_cascade_step(t):
    """Unit step response of 10/(s^2 + 5 s + 10) (reference-data.md, control checks)."""
    import control
    _, y = control.step_response(control.tf([OMEGA_R * OMEGA_PSI], [1.0, OMEGA_R, OMEGA_R * OMEGA_PSI]), t)
    return np.asarray(y)


# ----- the pure laws -------------------------------------------------------------------

def test_wrap_angle_range_is_minus_pi_to_pi():
    assert wrap_angle(math.pi) == -math.pi
    assert wrap_angle(-math.pi) == -math.pi
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle(math.radians(350) - math.radians(10)) == pytest.approx(math.radians(-20))


def test_yaw_rate_law_is_eq_23():
    assert yaw_rate_law(0.1, 0.04, 5.0, 0.02) == pytest.approx(0.02 + 5.0 * 0.06)


def test_heading_law_inverts_the_euler_kinematics_eq_27():
    """The r_cmd of eq. 29 makes eq. 27 give exactly the desired heading rate."""
    phi, theta, q = 0.3, -0.2, 0.05
    r_cmd, psi_dot_d = heading_law(0.5, 0.1, phi, theta, q, OMEGA_PSI)
    assert psi_dot_d == pytest.approx(OMEGA_PSI * 0.4)
    psi_dot = (q * math.sin(phi) + r_cmd * math.cos(phi)) / math.cos(theta)
    assert psi_dot == pytest.approx(psi_dot_d, rel=1e-12)


def test_heading_law_takes_the_short_way_round():
    """psi_cmd 350 deg from psi 10 deg is a 20 deg LEFT turn (wrap to [-pi, pi))."""
    r_cmd, psi_dot_d = heading_law(math.radians(350), math.radians(10), 0.0, 0.0, 0.0, OMEGA_PSI)
    assert psi_dot_d == pytest.approx(OMEGA_PSI * math.radians(-20))
    assert r_cmd < 0.0


def test_heading_law_never_divides_by_a_zero_cos_phi():
    r_cmd, _ = heading_law(1.0, 0.0, math.pi / 2, 0.0, 0.0, OMEGA_PSI)
    assert math.isfinite(r_cmd)
    r_lim, _ = heading_law(1.0, 0.0, 0.0, 0.0, 0.0, OMEGA_PSI, r_cmd_max=0.1)
    assert r_lim == 0.1


def test_inversion_branches_of_the_abs_delta_a_term():
    """r0 + r_odd d + r_even |d| = rd is solved on the consistent branch, both signs."""
    r0, r_odd, r_even, b = 0.1, 20.0, -2.0, 20.0
    for rd in (3.0, -3.0, 0.1):
        inv = invert_yaw_affine(rd, r0, r_odd, r_even, b, 0.01)
        assert not inv.singular
        assert r0 + r_odd * inv.delta_a + r_even * abs(inv.delta_a) == pytest.approx(rd, abs=1e-12)
    assert invert_yaw_affine(3.0, r0, r_odd, r_even, b, 0.01).delta_a > 0
    assert invert_yaw_affine(-3.0, r0, r_odd, r_even, b, 0.01).delta_a < 0


def test_near_singular_inversion_falls_back_to_the_proportional_law():
    """Effectiveness |r_odd| - |r_even| below 1 % of nominal: no division, flag set."""
    b = 19.0
    for r_odd, r_even in ((0.0, 0.0), (1e-9, 0.0), (0.1, 0.0), (5.0, 5.0), (2.0, 4.0), (float("nan"), 0.0)):
        inv = invert_yaw_affine(0.5, 0.2, r_odd, r_even, b, 0.01)
        assert inv.singular
        assert inv.delta_a == pytest.approx(0.5 / b)
    assert not invert_yaw_affine(0.5, 0.2, 0.2, 0.0, b, 0.01).singular   # 1.05 % of nominal


def test_clip_brake_reports_saturation():
    assert clip_brake(0.3, 0.24) == (0.24, True)
    assert clip_brake(-0.3, 0.24) == (-0.24, True)
    assert clip_brake(0.1, 0.24) == (0.1, False)


# ----- the controller at one state -------------------------------------------------------

def test_ndi_command_produces_the_desired_yaw_acceleration_in_the_plant(ndi, x0, vehicle):
    """One source of truth: the plant's own rhs with the commanded delta_a gives r_p_dot_desired."""
    x = x0.copy()
    x[IDX["r_p"]] = 0.02
    params = model_params(vehicle)
    for r_cmd in (0.05, -0.05, 0.2):
        out = ndi.command(x, 0.0, (1.0, -2.0, 0.3), 1.1, mode="yaw_rate", r_cmd=r_cmd, r_cmd_dot=0.01)
        assert not out.saturated and not out.singular
        assert out.r_p_dot_desired == pytest.approx(0.01 + OMEGA_R * (r_cmd - 0.02))
        r_dot = rhs(0.0, x, (out.delta_a, 0.0, 1.0, -2.0, 0.3, 1.1), params)[IDX["r_p"]]
        assert r_dot == pytest.approx(out.r_p_dot_desired, rel=1e-9, abs=1e-12)


def test_open_loop_mode_passes_delta_a_through_clipped(ndi, x0):
    out = ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=0, delta_a=0.1)
    assert out.delta_a == 0.1 and not out.saturated and out.mode is ControlMode.OPEN_LOOP
    out = ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode="open_loop", delta_a=-0.5)
    assert out.delta_a == -0.24 and out.saturated and out.delta_a_unclipped == -0.5


def test_configurable_brake_limit_clips_and_flags(vehicle, x0, ndi):
    c = NDIController(NDIConfig(delta_a_max=0.1), vehicle, b_nominal=ndi.b_nominal)
    out = c.command(x0, 0.0, (0, 0, 0), 1.225, mode=2, psi_cmd=math.radians(90))
    assert out.delta_a == 0.1 and out.saturated and out.delta_a_unclipped > 0.1


def test_zero_control_effectiveness_is_flagged_singular_with_a_finite_command(vehicle, x0, ndi):
    """An onboard model with no lateral brake effect (Cn_da = Cl_da = CY_da = 0): r_odd = 0."""
    dead = vehicle.scaled(Cn_da=0.0, Cl_da=0.0, CY_da=0.0)
    c = NDIController(NDIConfig(), dead, b_nominal=ndi.b_nominal)
    out = c.command(x0, 0.0, (0, 0, 0), 1.225, mode=1, r_cmd=0.05)
    assert out.singular and math.isfinite(out.delta_a)
    assert out.delta_a == pytest.approx(OMEGA_R * 0.05 / ndi.b_nominal)


def test_no_airspeed_is_flagged_singular(ndi, x0):
    """The joint moving with the air: no dynamic pressure, no control power."""
    x = x0.copy()
    x[IDX["u_c"]:IDX["w_c"] + 1] = (3.0, -1.0, 2.0)
    x[IDX["p_p"]:IDX["r_b"] + 1] = 0.0
    out = ndi.command(x, 0.0, (3.0, -1.0, 2.0), 1.225, mode=2, psi_cmd=1.0)
    assert out.singular and math.isfinite(out.delta_a) and abs(out.delta_a) <= 0.24


def test_mode_names_and_numbers():
    assert parse_mode(0) is ControlMode.OPEN_LOOP
    assert parse_mode("Yaw-Rate") is ControlMode.YAW_RATE
    assert parse_mode("2") is ControlMode.HEADING
    assert parse_mode(3.0) is ControlMode.GUIDANCE
    for bad in (4, -1, "banana", True, None, 1.5):
        with pytest.raises(ModelInputError, match="mode"):
            parse_mode(bad)


@pytest.mark.parametrize("kwargs, match", [
    (dict(omega_r=0.0), "omega_r"), (dict(omega_r=-5.0), "omega_r"), (dict(omega_r=float("nan")), "omega_r"),
    (dict(omega_psi=0.0), "omega_psi"), (dict(omega_psi=float("inf")), "omega_psi"),
    (dict(omega_psi=5.0), "below omega_r"), (dict(omega_r=2.0, omega_psi=3.0), "below omega_r"),
    (dict(delta_a_max=0.0), "delta_a_max"), (dict(delta_a_max=0.3), "delta_a_max"),
    (dict(singular_threshold=0.0), "singular_threshold"), (dict(singular_threshold=1.0), "singular_threshold"),
    (dict(r_cmd_max=0.0), "r_cmd_max"),
    (dict(omega_d=-1.0), "omega_d"), (dict(omega_d=float("nan")), "omega_d"), (dict(omega_d=1e4), "omega_d"),
])
def test_out_of_range_gains_are_rejected(kwargs, match):
    with pytest.raises(ModelInputError, match=match):
        NDIConfig(**kwargs)


def test_bad_inputs_give_clear_errors(ndi, x0):
    x = x0.copy()
    x[IDX["q_p"]] = float("nan")
    with pytest.raises(ModelInputError, match="q_p"):
        ndi.command(x, 0.0, (0, 0, 0), 1.225, mode=2)
    with pytest.raises(ModelInputError, match="18 states"):
        ndi.command(x0[:17], 0.0, (0, 0, 0), 1.225, mode=2)
    with pytest.raises(ModelInputError, match="mode"):
        ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=9)
    with pytest.raises(ModelInputError, match="psi_cmd"):
        ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=2, psi_cmd=float("nan"))
    with pytest.raises(ModelInputError, match="r_cmd"):
        ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=1, r_cmd=float("inf"))
    with pytest.raises(ModelInputError, match="wind_e"):
        ndi.command(x0, 0.0, (0, float("nan"), 0), 1.225, mode=2)
    with pytest.raises(ModelInputError, match="rho"):
        ndi.command(x0, 0.0, (0, 0, 0), 12.25, mode=2)
    with pytest.raises(ModelInputError, match="delta_s"):
        ndi.command(x0, 1.5, (0, 0, 0), 1.225, mode=2)
    with pytest.raises(ModelInputError, match="guidance"):
        ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=3)
    with pytest.raises(ModelInputError, match="dt"):
        ndi.command(x0, 0.0, (0, 0, 0), 1.225, mode=2, dt=-0.01)


def test_controller_state_round_trips_through_json(vehicle, x0, ndi):
    """The observer's memory is part of the state: a restored controller continues bit for bit."""
    c = NDIController(NDIConfig(), vehicle, b_nominal=ndi.b_nominal)
    x = x0.copy()
    x[IDX["r_p"]] = 0.05
    for _ in range(3):
        c.command(x, 0.0, (0, 0, 0), 1.225, mode=2, psi_cmd=2.0, dt=0.01)
    s = json.loads(json.dumps(c.get_state()))
    c2 = NDIController(NDIConfig(), vehicle, b_nominal=ndi.b_nominal)
    c2.set_state(s)
    assert c2.get_state() == c.get_state()
    assert s["last_saturated"] is True and s["last_delta_a"] == 0.24
    assert set(s["observer"]) == {"z", "a", "d_hat", "delta_a"}
    x[IDX["r_p"]] = 0.06
    a = c.command(x, 0.0, (0, 0, 0), 1.225, mode=1, r_cmd=0.01, dt=0.01)
    b = c2.command(x, 0.0, (0, 0, 0), 1.225, mode=1, r_cmd=0.01, dt=0.01)
    assert a == b and a.d_hat != 0.0
    for bad in ({}, {**s, "schema": "x"}, {**s, "last_delta_a": 0.5}, {**s, "last_singular": 1},
                {k: v for k, v in s.items() if k != "guidance"}, {**s, "guidance": {"schema": "x"}},
                {k: v for k, v in s.items() if k != "observer"}, {**s, "observer": {"z": 0.0}},
                {**s, "observer": {**s["observer"], "d_hat": float("nan")}},
                {**s, "observer": {**s["observer"], "delta_a": 0.3}}):
        before = c2.get_state()
        with pytest.raises(ModelInputError):
            c2.set_state(bad)
        assert c2.get_state() == before            # nothing changed


def test_one_control_evaluation_costs_tens_of_microseconds(ndi, x0):
    x = x0.tolist()
    n = 500
    t0 = time.perf_counter()
    for _ in range(n):
        ndi.command(x, 0.0, (-5.0, 0.0, 0.0), 1.225, mode=2, psi_cmd=0.3)
    us = (time.perf_counter() - t0) / n * 1e6
    print(f"\nNDI heading-mode evaluation: {us:.1f} us")
    assert us < 500.0      # generous bound on a noisy shared machine (typical 40-60 us)


# ----- closed loop, identical plant and onboard models ------------------------------------

def test_yaw_rate_step_is_first_order_with_time_constant_one_over_omega_r(vehicle, ndi, x0):
    """Seed eq. 25-26: r_p/r_cmd = omega_r/(s + omega_r); 63 % at 1/omega_r = 0.2 s (within 5 %)."""
    r_cmd = 2.0 * DEG
    f = fly(vehicle, ndi, x0, 3.0, commands=dict(mode=1, r_cmd=r_cmd))
    y = f.col("r_p") / r_cmd
    t63 = t_cross(f.t, y, 1.0 - math.exp(-1.0))
    ideal = 1.0 - np.exp(-OMEGA_R * f.t)
    dev = float(np.max(np.abs(y - ideal)))
    print(f"\nyaw-rate step 2 deg/s: 63 % time {t63:.4f} s (1/omega_r = 0.2 s), max deviation from "
          f"1 - exp(-5t): {dev:.3f} of the step, r_p(3 s) = {y[-1]:.4f} r_cmd")
    assert t63 == pytest.approx(1.0 / OMEGA_R, rel=0.05)
    assert dev < 0.03
    assert y[-1] == pytest.approx(1.0, abs=0.01)
    assert not f.saturated.any() and not f.singular.any()


def test_heading_step_follows_the_ideal_cascade(vehicle, ndi, x0):
    """5 deg heading step vs 10/(s^2 + 5 s + 10) (reference-data.md): whole response within
    2 % of the step, time to 50 % within 5 %."""
    psi_cmd = 5.0 * DEG
    f = fly(vehicle, ndi, x0, 6.0, commands=dict(mode=2, psi_cmd=psi_cmd))
    y = f.col("psi_p") / psi_cmd
    yi = ideal_cascade_step(f.t)
    dev = float(np.max(np.abs(y - yi)))
    t50, t50i = t_cross(f.t, y, 0.5), t_cross(f.t, yi, 0.5)
    print(f"\nheading step 5 deg: t50 {t50:.3f} s (ideal {t50i:.3f} s), peak {y.max():.4f} "
          f"(ideal {yi.max():.4f}), max deviation {dev:.4f} of the step")
    assert dev < 0.02
    assert t50 == pytest.approx(t50i, rel=0.05)


def test_fig13_full_brake_yaw_rate_command_settles_at_the_full_brake_turn(vehicle, ndi, x0):
    """Seed Fig. 13: r_cmd = 15.66 deg/s from the trimmed glide, the yaw rate of the seed's
    open-loop full-brake (delta_a = 0.24) turn. The NDI settles on the command if the plant's
    own full-brake trim reaches it, else saturates at delta_a = 0.24 in that trim: the settled
    r_p is min(15.66 deg/s, r_p of the plant's delta_a = 0.24 trim), at delta_a near 0.24."""
    full = trim(0.24, 0.0, vehicle=vehicle)
    r_full = float(full.z[7])                # canopy body yaw rate r_p in that trim
    r_cmd = 15.66 * DEG
    f = fly(vehicle, ndi, x0, 40.0, commands=dict(mode=1, r_cmd=r_cmd))
    k = slice(-500, None)                    # last 5 s
    r_set = float(np.mean(f.col("r_p")[k]))
    psi = np.unwrap(f.col("psi_p"))
    psi_dot = (psi[-1] - psi[-501]) / 5.0
    print(f"\nFig. 13 case: commanded r_p 15.66 deg/s; settled r_p {math.degrees(r_set):.3f} deg/s, "
          f"heading rate {math.degrees(psi_dot):.3f} deg/s, delta_a {f.delta_a[-1]:.4f} (saturated "
          f"{bool(f.saturated[-1])}, {f.saturated.mean() * 100:.0f} % of the run); plant's open-loop "
          f"delta_a = 0.24 trim: r_p {math.degrees(r_full):.3f}, psi_dot {math.degrees(full.turn_rate):.3f} deg/s")
    assert r_set == pytest.approx(min(r_cmd, r_full), rel=0.005)
    assert 0.235 <= f.delta_a[-1] <= 0.24
    if r_full < r_cmd * 0.995:
        assert f.saturated[-1] and psi_dot == pytest.approx(full.turn_rate, rel=0.01)


def test_a_reachable_post_stall_yaw_rate_is_tracked_exactly(vehicle, ndi, x0):
    """A command below the full-brake r_p (12 deg/s, post-stall) settles on it, unsaturated."""
    f = fly(vehicle, ndi, x0, 30.0, commands=dict(mode=1, r_cmd=12.0 * DEG))
    err = math.degrees(float(np.max(np.abs(f.col("r_p")[-500:] - 12.0 * DEG))))
    print(f"\nr_cmd 12 deg/s: settled error {err:.4f} deg/s at delta_a {f.delta_a[-1]:.3f}")
    assert err < 0.05 and not f.saturated[-500:].any()


def test_fig14_heading_sequence_0_90_0_is_tracked(vehicle, ndi, x0):
    """Seed Fig. 14: heading commands 0 -> 90 deg (t = 50 s) -> 0 (t = 100 s) over 150 s."""
    def cmd(t, x):
        return dict(mode=2, psi_cmd=(90.0 * DEG if 50.0 <= t < 100.0 else 0.0))
    f = fly(vehicle, ndi, x0, 150.0, commands=cmd)
    psi = np.degrees(np.unwrap(f.col("psi_p")))
    t = f.t
    settled = [(60.0, 100.0, 90.0), (110.0, 150.0, 0.0), (10.0, 50.0, 0.0)]
    errs = [float(np.max(np.abs(psi[(t >= a) & (t < b)] - ref))) for a, b, ref in settled]
    over_up = psi[(t >= 50) & (t < 100)].max() - 90.0
    over_down = -psi[t >= 100].min()
    t90 = t_cross(t[t >= 50], psi[t >= 50], 0.9 * 90.0) - 50.0
    print(f"\nFig. 14 case: commanded 0 -> 90 -> 0 deg; 90 % of the first step after {t90:.2f} s "
          f"(brake saturated {f.saturated[(t >= 50) & (t < 60)].mean() * 100:.0f} % of the first 10 s); "
          f"overshoot {over_up:.2f} / {over_down:.2f} deg; tracking error 10 s after each step "
          f"{errs[0]:.3f} / {errs[1]:.3f} deg")
    assert max(errs) < 0.5
    assert over_up < 2.0 and over_down < 2.0


def test_large_heading_error_saturates_without_overshoot_blow_up(vehicle, ndi, x0):
    """170 deg command: the brake saturates (no integrator, so no windup) and the heading
    converges without passing the command by more than a few degrees."""
    f = fly(vehicle, ndi, x0, 40.0, commands=dict(mode=2, psi_cmd=170.0 * DEG))
    psi = np.degrees(np.unwrap(f.col("psi_p")))
    sat_time = f.saturated.sum() * 0.01
    over = psi.max() - 170.0
    k_end = int(np.flatnonzero(f.saturated)[-1])
    print(f"\n170 deg step: saturated {sat_time:.1f} s, overshoot {over:.2f} deg, error 10 s after "
          f"saturation ended {abs(psi[min(k_end + 1000, len(psi) - 1)] - 170.0):.3f} deg, final "
          f"{psi[-1] - 170.0:.4f} deg")
    assert sat_time > 5.0 and np.all(np.abs(f.delta_a) <= 0.24)
    assert over < 3.0
    assert abs(psi[-1] - 170.0) < 0.1


# ----- model mismatch -------------------------------------------------------------------------

@pytest.mark.parametrize("scale", [0.8, 1.2])
def test_twenty_percent_control_derivative_mismatch_stays_stable(vehicle, x0, scale):
    """Onboard Cn_da, Cl_da scaled by 0.8 / 1.2, plant nominal, with the disturbance observer
    (default omega_d = 40 rad/s). The observer estimates the yaw acceleration the onboard
    model misses and the inversion removes it: the yaw rate settles on the command (the
    seed's law alone keeps a steady error of x1.93 / x0.65 here), within a faster (x 0.8)
    or slower (x 1.2) first-order-like response. The heading loop converges. Figures
    printed; asserted: stability (decaying oscillation, convergence) and bounded degradation."""
    c = NDIController(NDIConfig(), vehicle.scaled(Cn_da=scale, Cl_da=scale))
    r_cmd = 2.0 * DEG
    f = fly(vehicle, c, x0, 60.0, commands=dict(mode=1, r_cmd=r_cmd))
    y = f.col("r_p") / r_cmd
    t = f.t
    final = float(np.mean(y[t >= 50.0]))
    tau = t_cross(t, y / final, 1.0 - math.exp(-1.0))
    swing_early = float(np.ptp(y[(t >= 5.0) & (t < 15.0)]))
    swing_late = float(np.ptp(y[t >= 50.0]))
    g = fly(vehicle, c, x0, 40.0, commands=dict(mode=2, psi_cmd=90.0 * DEG))
    psi = np.degrees(np.unwrap(g.col("psi_p")))
    s = fly(vehicle, c, x0, 30.0, commands=dict(mode=2, psi_cmd=5.0 * DEG))
    psi5 = np.degrees(s.col("psi_p"))
    print(f"\nmismatch x{scale}: yaw-rate step settles at {final:.4f} r_cmd (nominal 1.000), 63 % of "
          f"that after {tau:.3f} s (nominal 0.200 s), peak {y.max():.3f}, peak-to-peak {swing_early:.4f} "
          f"(5-15 s) -> {swing_late:.2e} (50-60 s); 5 deg heading step peak {psi5.max():.3f} deg (ideal "
          f"cascade {ideal_cascade_step(s.t).max() * 5:.3f}), error at 30 s {psi5[-1] - 5:.4f} deg; "
          f"90 deg step overshoot {psi.max() - 90:.2f} deg, error at 40 s {psi[-1] - 90:.4f} deg")
    assert swing_late < 0.5 * swing_early + 1e-6 and swing_late < 1e-3     # decaying: stable
    assert final == pytest.approx(1.0, abs=0.005)
    assert 0.1 < tau < 0.35
    assert psi.max() - 90.0 < 2.0 and abs(psi[-1] - 90.0) < 0.05
    assert psi5.max() - 5.0 < 0.5 and abs(psi5[-1] - 5.0) < 0.05


def test_the_observer_removes_the_seed_laws_limit_cycle(vehicle, x0):
    """Onboard Cn_da, Cl_da x 0.8, yaw-rate hold in the glide after a brief 5 deg/s command:
    the seed's law (omega_d = 0) falls into a sustained limit cycle (the exact r0 cancellation
    with a too large correction destabilises the lateral mode near 0.62 rad/s, limited by
    the |delta_a| kink), the observer damps it out."""
    onboard = vehicle.scaled(Cn_da=0.8, Cl_da=0.8)
    swings = {}
    default = NDIConfig().omega_d
    for wd in (0.0, default):
        c = NDIController(NDIConfig(omega_d=wd), onboard)
        f = fly(vehicle, c, x0, 200.0, commands=lambda t, x: dict(mode=1, r_cmd=5.0 * DEG if t < 5.0 else 0.0))
        late = f.t >= 150.0
        swings[wd] = (float(np.ptp(f.delta_a[late])), float(np.ptp(f.col("r_p")[late])))
    print(f"\nx0.8 glide hold, delta_a / r_p peak-to-peak over 150-200 s: seed's law {swings[0.0][0]:.3f} / "
          f"{math.degrees(swings[0.0][1]):.2f} deg/s, with the observer {swings[default][0]:.1e} / "
          f"{math.degrees(swings[default][1]):.1e} deg/s")
    assert swings[0.0][0] > 0.1                      # the limit cycle of the seed's law
    assert swings[default][0] < 1e-6 and swings[default][1] < 1e-6


def test_the_observer_is_invisible_with_an_exact_onboard_model(vehicle, x0, ndi):
    """With the plant's own model onboard the observer sees no disturbance: the yaw-rate step
    and the heading step equal the seed's law's within 2e-3 of the step (the trapezoidal
    prediction over a step errs by O(h^3))."""
    seed = NDIController(NDIConfig(omega_d=0.0), vehicle, b_nominal=ndi.b_nominal)
    for cmd, col in ((dict(mode=1, r_cmd=2.0 * DEG), "r_p"), (dict(mode=2, psi_cmd=5.0 * DEG), "psi_p")):
        a = fly(vehicle, ndi, x0, 5.0, commands=cmd)
        b = fly(vehicle, seed, x0, 5.0, commands=cmd)
        step = cmd.get("r_cmd", cmd.get("psi_cmd"))
        assert np.max(np.abs(a.col(col) - b.col(col))) < 2e-3 * step


# ----- plant-side brake actuator ----------------------------------------------------------

def test_brake_actuator_lag_and_rate_limit():
    lag = BrakeActuator(BrakeActuatorConfig(time_constant=0.2))
    xs = [lag.step(0.2, 0.01) for _ in range(20)]          # 0.2 s = one time constant
    assert xs[-1] == pytest.approx(0.2 * (1 - math.exp(-1.0)), rel=1e-9)
    rate = BrakeActuator(BrakeActuatorConfig(rate_max=0.1))
    xs = [rate.step(0.24, 0.01) for _ in range(100)]        # 1 s at 0.1 /s
    assert xs[-1] == pytest.approx(0.1, rel=1e-9) and max(np.diff(xs)) <= 0.001 + 1e-12
    assert BrakeActuator().step(0.5, 0.01) == 0.24            # travel limit, no lag: pass-through


def test_brake_actuator_state_round_trip_and_validation():
    a = BrakeActuator(BrakeActuatorConfig(time_constant=0.1, rate_max=1.0))
    a.step(0.2, 0.05)
    s = json.loads(json.dumps(a.get_state()))
    b = BrakeActuator(BrakeActuatorConfig(time_constant=0.1, rate_max=1.0))
    b.set_state(s)
    assert b.step(0.1, 0.01) == a.step(0.1, 0.01)
    for bad in ({}, {"schema": "brake_actuator/1", "delta_a": 0.5}, {"schema": "brake_actuator/1", "delta_a": "x"}):
        with pytest.raises(ModelInputError):
            b.set_state(bad)
    for kwargs in (dict(time_constant=-1.0), dict(rate_max=0.0), dict(delta_a_max=0.5)):
        with pytest.raises(ModelInputError):
            BrakeActuatorConfig(**kwargs)
    with pytest.raises(ModelInputError, match="delta_a_cmd"):
        a.step(float("nan"), 0.01)
