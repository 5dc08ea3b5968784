"""Linear analysis of the NDI closed loop.

Verifies: the design references against the numbers of shared/notes/reference-data.md
(the ideal cascade), the python-control loop built on the model code against an
independent linearisation (the model's exact complex-step Jacobian closed with the
controller gain), the bandwidth / crossover / zero-dynamics checks for the default
vehicle, the sampled-data model against nonlinear simulations, the degradation with a
mismatched onboard model against a nonlinear simulation, and the step responses of the
FMU co-simulation (through the master) against the linear predictions.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from parafoil_cosim.models.dynamics import model_params, rhs_jacobian
from parafoil_cosim.models.trim import reduced_jacobian, reduced_rhs, trim
from parafoil_cosim.models.vehicle import default_vehicle
from parafoil_cosim.models.controller import NDIConfig
from parafoil_cosim.orchestration.linear import (HF, Analysis, LinearConfig, add_linear_subcommand,
                                                 combine_checks, dt_bandwidth, first_failure, hf_to_ned,
                                                 ideal_loops, is_stable, margins, minimal, ned_to_hf,
                                                 plant_system, predicted_step, report_text,
                                                 time_to_fraction)

sys.path.insert(0, str(Path(__file__).parent))
from closed_loop import fly  # noqa: E402

D = math.radians


@pytest.fixture(scope="module")
def nominal():
    return Analysis(LinearConfig())


@pytest.fixture(scope="module")
def report(nominal):
    return nominal.report()


# ----- references -------------------------------------------------------------------------

def test_ideal_cascade_matches_the_reference_notes():
    """reference-data.md: 5/(s+5) has a -3 dB bandwidth of 4.988 rad/s; 10/(s^2+5s+10) has
    poles -2.5 +- 1.94j and a 2.79 rad/s bandwidth; the broken outer loop crosses 0 dB at
    1.87 rad/s with 69.5 deg phase margin."""
    ref = ideal_loops(5.0, 2.0)
    assert ref["inner_bandwidth"] == pytest.approx(4.988, abs=5e-4)
    assert ref["closed_bandwidth"] == pytest.approx(2.79, abs=5e-3)
    assert ref["crossover"] == pytest.approx(1.87, abs=5e-3)
    assert ref["phase_margin_deg"] == pytest.approx(69.5, abs=0.05)
    p = ref["closed_poles"]
    assert [round(z.real, 3) for z in p] == [-2.5, -2.5]
    assert sorted(round(z.imag, 2) for z in p) == [-1.94, 1.94]


def test_discrete_bandwidth_and_margins_agree_with_python_control_in_the_limit():
    """dt_bandwidth and the discrete margins (our own: python-control 0.10.2's bandwidth fails
    on discrete systems) tend to python-control's continuous figures as h -> 0."""
    import control
    ref = ideal_loops(5.0, 2.0)
    G = control.ss(control.c2d(ref["inner"], 1e-4))
    assert dt_bandwidth(G) == pytest.approx(ref["inner_bandwidth"], rel=1e-3)
    L = control.ss(control.c2d(ref["L"], 1e-4))
    m = margins(L)
    assert m["crossover"] == pytest.approx(ref["crossover"], rel=1e-3)
    assert m["phase_margin_deg"] == pytest.approx(ref["phase_margin_deg"], abs=0.05)


def _delayed_integrator(k: float, n_delay: int, h: float):
    import control
    den = np.zeros(n_delay + 2)
    den[0], den[1] = 1.0, -1.0                      # (z - 1) z^n_delay
    return control.ss(control.tf([k], den, dt=h))


@pytest.mark.parametrize("n_delay", [0, 2, 4, 7])
def test_phase_margin_of_a_delayed_sampled_integrator(n_delay):
    """L(z) = k z^-n / (z - 1): |L(e^{j w h})| = k / (2 sin(w h / 2)) crosses 1 at
    w h = 2 asin(k/2), where its phase is -90 deg - w h / 2 - n w h. The margin is 180 deg
    plus that phase, wrapped to (-180, 180]; negative (with 4 or 7 steps of delay) exactly
    when the closed loop L / (1 + L) is unstable (one crossover: the Nyquist criterion)."""
    import control
    h, theta = 0.1, 0.5
    L = _delayed_integrator(2.0 * math.sin(theta / 2.0), n_delay, h)
    m = margins(L)
    assert m["crossover"] == pytest.approx(theta / h, rel=1e-9)
    phase = -90.0 - math.degrees(theta / 2.0) - n_delay * math.degrees(theta)
    pm = 180.0 + phase
    pm = pm - 360.0 * math.floor((pm + 180.0) / 360.0) if pm <= -180.0 else pm
    assert -180.0 < m["phase_margin_deg"] <= 180.0
    assert m["phase_margin_deg"] == pytest.approx(pm, abs=1e-7)
    assert (m["phase_margin_deg"] > 0) == is_stable(control.feedback(L, 1))


def _independent_margin(L):
    """First downward crossing of |L| = 1 on a dense grid (python-control's own frequency
    response), interpolated in log-log; phase margin = 180 deg + the phase there, wrapped
    by the rule of angles: the representative of that angle in (-180, 180]."""
    import control
    w_max = math.pi / L.dt if L.isdtime(strict=True) else 1e3
    w = np.geomspace(1e-3, w_max, 400001)[:-1]
    g = np.asarray(control.frequency_response(L, w).complex).ravel()
    lm = np.log(np.abs(g))
    j = int(np.nonzero((lm[:-1] >= 0.0) & (lm[1:] < 0.0))[0][0])
    f = lm[j] / (lm[j] - lm[j + 1])
    wc = math.exp(math.log(w[j]) + f * (math.log(w[j + 1]) - math.log(w[j])))
    ph = np.unwrap(np.angle(g[j:j + 2]))
    pm = 180.0 + math.degrees(ph[0] + f * (ph[1] - ph[0]))
    return wc, (pm + 180.0) % 360.0 - 180.0 if (pm + 180.0) % 360.0 != 0.0 else 180.0


def test_phase_margins_in_range_and_equal_to_an_independent_frequency_response(nominal, mismatched):
    """Continuous and sampled loops of the real analysis, among them one whose unwrapped phase
    at the crossover is +230 deg (the seed's law, onboard x 0.8: the inner loop is open-loop
    unstable) and one that lags beyond -180 deg (observer, x 0.8, Jacobi at h = 0.3 s: the
    heading loop goes unstable): every margin is in (-180, 180] and equals the independent
    figure; the unstable sampled loop has a negative margin."""
    loops = [nominal.outer_open_tf(), mismatched[0.8, False].outer_open_tf(),
             mismatched[1.2, False].outer_open_tf(),
             minimal(nominal.sampled_loop("heading_error", 0.01, "jacobi", "psi_p")),
             minimal(mismatched[0.8, True].sampled_loop("heading_error", 0.3, "jacobi", "psi_p"))]
    for L in loops:
        m = margins(L)
        wc, pm = _independent_margin(L)
        assert -180.0 < m["phase_margin_deg"] <= 180.0
        assert m["crossover"] == pytest.approx(wc, rel=1e-4)
        assert m["phase_margin_deg"] == pytest.approx(pm, abs=0.02)
    r = mismatched[0.8, True].sampled(0.3, "jacobi")
    assert not r["outer_stable"] and r["outer_phase_margin_deg"] < 0.0


# ----- the loop is built on the model code ------------------------------------------------

def test_heading_frame_plant_matches_reduced_dynamics_at_any_heading():
    """The plant's update function (models.dynamics.rhs in heading-frame coordinates) gives the
    reduced rates of models.trim.reduced_rhs whatever the heading, and the coordinates are
    one-to-one."""
    v = default_vehicle()
    tr = trim(0.05, 0.0, vehicle=v)
    sysp = plant_system(v)
    u = (0.05, 0.0, 0.0, 0.0, 0.0, 1.225)
    ref = reduced_rhs(tr.z * 1.01, u, model_params(v))
    for psi in (0.0, 1.0, -2.5):
        xh = np.concatenate([[10.0, -20.0, 900.0, psi], tr.z * 1.01])
        d = np.asarray(sysp._rhs(0.0, xh, np.array([0.05])))
        assert np.allclose(d[4:], ref, atol=1e-12)
        assert np.allclose(ned_to_hf(hf_to_ned(xh)), xh, atol=1e-12)


@pytest.mark.parametrize("which", ["turn", "yaw_rate"])
def test_linearised_plant_equals_the_exact_reduced_jacobian(nominal, which):
    """The plant's central-difference linearisation (control.linearize at +-eps) equals, in its
    14 reduced states, the exact complex-step Jacobian of models.trim.reduced_jacobian, in
    the steady turn and in the glide; its delta_a column equals the derivative of
    models.trim.reduced_rhs (in the glide: its odd part, the kink of |delta_a| at 0)."""
    op = nominal.ops[which]
    z = op.x_op[4:]
    P = model_params(default_vehicle())
    J = reduced_jacobian(z, (op.delta_a, 0.0, 0.0, 0.0, 0.0, 1.225), P)
    A = np.asarray(op.plant.A)
    assert np.allclose(A[4:, 4:], J, atol=1e-7 * np.max(np.abs(J)))
    e = 1e-6
    gp = reduced_rhs(z, (op.delta_a + e, 0.0, 0.0, 0.0, 0.0, 1.225), P)
    gm = reduced_rhs(z, (op.delta_a - e, 0.0, 0.0, 0.0, 0.0, 1.225), P)
    assert np.allclose(np.asarray(op.plant.B)[4:, 0], (gp - gm) / (2 * e), atol=1e-6)


def test_linearised_closed_loop_equals_complex_step_jacobian_closed_with_the_gain(nominal):
    """In the glide (an equilibrium of all but the position), the interconnected loop's
    linearisation equals the plant's exact complex-step Jacobian in NED states
    (models.dynamics.rhs_jacobian), transformed to the heading frame, plus B_delta_a times
    the controller gain. The longitudinal rows of B are zero there (the describing-function
    linearisation of |delta_a| at 0; the complex step takes the right-hand derivative)."""
    op = nominal.ops["yaw_rate"]
    xn = np.array(hf_to_ned(op.x_op[:18]))
    u = [op.delta_a, 0.0, 0.0, 0.0, 0.0, 1.225]
    P = model_params(default_vehicle())
    Jx = rhs_jacobian(0.0, xn, u, P, "x")
    Ju = rhs_jacobian(0.0, xn, u, P, "u")[:, [0]]
    T = np.empty((18, 18))      # d(heading-frame state)/d(NED state), central differences
    for j in range(18):
        e = np.zeros(18)
        e[j] = 1e-6
        T[:, j] = (ned_to_hf(xn + e) - ned_to_hf(xn - e)) / 2e-6
    A_plant = T @ Jx @ np.linalg.inv(T)
    B_plant = T @ Ju
    longitudinal = [HF[n] for n in ("x_n", "h", "theta_p", "theta_b", "q_p", "q_b", "u_h", "w_h")]
    B_plant[longitudinal] = 0.0
    assert np.allclose(np.asarray(op.plant.A), A_plant, atol=1e-6 * np.max(np.abs(A_plant)))
    assert np.allclose(np.asarray(op.plant.B), B_plant, atol=1e-6 * np.max(np.abs(B_plant)))
    K = op.controller              # with the disturbance observer: one state, z_obs
    assert K.nstates == 1
    A_cl = np.block([[A_plant + B_plant @ op.gain[:18][None, :], B_plant @ np.asarray(K.C)],
                     [np.asarray(K.B)[:, :18], np.asarray(K.A)]])
    assert np.allclose(np.asarray(op.closed.A), A_cl, atol=1e-6 * np.max(np.abs(A_cl)))


def test_operating_points_are_the_trims(nominal):
    """find_operating_point returns the trimmed glide (delta_a 0) and, with the exact onboard
    model, the plant's delta_a = 0.05 turn commanded at its own yaw rate."""
    g = nominal.ops["yaw_rate"]
    assert abs(g.delta_a) < 1e-12
    assert np.allclose(g.x_op[4:18], nominal.glide.z, atol=1e-8)
    assert g.x_op[18] == pytest.approx(0.0, abs=1e-10)      # the observer: z_obs = r_p, no disturbance
    t = nominal.ops["turn"]
    assert t.delta_a == pytest.approx(0.05, abs=1e-9)
    assert t.x_op[HF["r_p"]] == pytest.approx(nominal.turn.r_p, abs=1e-10)


# ----- the checks for the default vehicle ----------------------------------------------------

def test_inner_bandwidth_within_10_percent_of_omega_r(report):
    """The check compares control.bandwidth of r_cmd -> r_p with that of omega_r/(s+omega_r)."""
    i = report["inner"]
    assert i["ok"] and i["stable"]
    assert abs(i["bandwidth"] / i["design"] - 1.0) <= 0.10
    # the exact inversion makes the loop exactly first order at -omega_r: the zero dynamics
    # are unobservable from r_p
    assert i["order"] == 1
    assert i["bandwidth"] == pytest.approx(4.988, abs=1e-3)
    assert i["dc_gain"] == pytest.approx(1.0, abs=1e-6)
    assert i["dominant_pole"][0] == pytest.approx(-5.0, abs=1e-6)
    t = report["inner_turn"]
    assert t["ok"] and t["dc_gain"] == pytest.approx(1.0, abs=1e-6)
    assert t["bandwidth"] == pytest.approx(4.988, abs=1e-3)


def test_outer_crossover_within_10_percent_of_the_ideal_cascade(report):
    """The check compares the gain crossover of the loop broken at the heading error with the
    ideal cascade's 1.873 rad/s (not omega_psi = 2 itself); phase margin and closed-loop
    poles match the ideal 69.5 deg and -2.5 +- 1.94j."""
    o = report["outer"]
    assert o["ok"]
    assert abs(o["crossover"] / o["design"] - 1.0) <= 0.10
    assert o["design"] == pytest.approx(1.873, abs=1e-3)
    assert o["phase_margin_deg"] == pytest.approx(69.5, abs=0.5)
    assert o["crossover_over_omega_psi"] == pytest.approx(0.936, abs=0.005)
    assert o["order"] == 2
    re = sorted(p[0] for p in o["poles"])
    im = sorted(p[1] for p in o["poles"])
    assert re == pytest.approx([-2.5, -2.5], abs=1e-3)
    assert im == pytest.approx([-1.936, 1.936], abs=1e-3)
    assert o["closed_loop_bandwidth"] == pytest.approx(2.79, abs=5e-3)


def test_zero_dynamics_stable_and_structural_modes_listed_apart(report):
    z = report["zero_dynamics"]
    assert z["stable"] and z["max_real"] < -0.1
    # 11 modes of the plant's zero dynamics and the disturbance observer's, at -omega_d
    assert len(z["modes"]) == 12
    assert min(p[0] for p in z["modes"]) == pytest.approx(-NDIConfig().omega_d, abs=1e-6)
    assert z["loop_poles"] == [pytest.approx([-5.0, 0.0], abs=1e-6)]
    s = z["structural"]
    assert s["count"] == 6
    assert s["states"] == ["x_n", "y_e", "h", "psi_p", "dpsi", "r_b"]
    assert report["zero_dynamics_turn"]["stable"]
    assert report["ok"]


# ----- sampled data -------------------------------------------------------------------------

def test_sampled_data_gives_a_concrete_largest_step(report):
    """Both couplings tolerate a concrete largest step, limited by the inner bandwidth leaving
    its 10 % band (Gauss-Seidel's falls with h, Jacobi's rises: the observer takes its step of
    delay for a model error and compensates it), the same as the master warns above; the
    product's default h = 0.01 s passes; small steps tend to the continuous loop (the ideal
    5/(s + 5) inner loop, the ideal cascade's heading crossover)."""
    from parafoil_cosim.orchestration.master import STEP_LIMIT
    lh = report["sampled_largest_h"]
    for coupling in ("gauss-seidel", "jacobi"):
        assert 0.01 < lh[coupling]["h"] < 0.2
        assert round(lh[coupling]["h"], 3) == STEP_LIMIT[coupling]
    assert "inner bandwidth" in lh["gauss-seidel"]["limited_by"]
    at = lh["gauss-seidel"]["at_limit"]
    assert at["inner_bandwidth"] / 4.988 == pytest.approx(0.90, abs=0.002)
    row = next(r for r in report["sampled"] if r["h"] == 0.01)
    assert row["ok"] and row["jacobi"]["ok"]
    first = report["sampled"][0]
    assert first["h"] == 0.002 and first["inner_bandwidth"] == pytest.approx(4.988, rel=0.01)
    assert first["outer_crossover"] == pytest.approx(1.873, rel=0.01)


def test_the_seeds_static_law_tolerates_less_sampling_delay(report):
    """Without the observer (omega_d = 0, the seed's law) Jacobi's step of delay goes
    uncompensated: its largest step is well below the observer's, and below Gauss-Seidel's."""
    a = Analysis(LinearConfig(ndi=NDIConfig(omega_d=0.0)))
    gs, jc = a.largest_h("gauss-seidel")["h"], a.largest_h("jacobi")["h"]
    assert jc < 0.5 * report["sampled_largest_h"]["jacobi"]["h"]
    assert jc < gs


def test_first_failure_ends_the_first_passing_interval_of_a_non_monotonic_curve():
    """A figure 1 - 0.12 exp(-((h - 0.05)/0.01)^2) with a 10 % band leaves the band on
    h in 0.05 -+ 0.01 sqrt(ln 1.2) and comes back; everything fails beyond 0.3 s. The end of
    the first passing interval is 0.05 - 0.01 sqrt(ln 1.2), not a crossing further up."""
    def passes(h):
        return abs(0.12 * math.exp(-((h - 0.05) / 0.01) ** 2)) <= 0.10 and h < 0.3

    lo, hi = first_failure(passes, 1e-3, 0.5)
    assert lo == pytest.approx(0.05 - 0.01 * math.sqrt(math.log(1.2)), rel=2e-4)
    assert passes(lo) and not passes(hi) and 0.0 < hi - lo <= 1e-4 * hi
    assert first_failure(lambda h: True, 1e-3, 0.5) == (0.5, None)
    assert first_failure(lambda h: False, 1e-3, 0.5) == (None, 1e-3)


def test_largest_h_is_the_end_of_the_first_passing_interval_of_the_real_curve(mismatched):
    """Observer, onboard x 0.8, Gauss-Seidel: every h below the reported largest step passes
    (on a grid of its own, not the scan's) and the step just above fails."""
    a = mismatched[0.8, True]
    r = a.largest_h("gauss-seidel")
    assert 0.0 < r["first_failure"] - r["h"] <= 1e-3 * r["h"]
    assert not a.sampled(r["first_failure"], "gauss-seidel")["ok"]
    for h in np.linspace(1e-3, r["h"], 120):
        assert a.sampled(float(h), "gauss-seidel")["ok"], h


@pytest.mark.parametrize("h", [0.01, 0.05])
def test_sampled_model_predicts_the_nonlinear_sampled_loop(nominal, h):
    """The ZOH-discretised linear loop (Gauss-Seidel) reproduces a nonlinear closed-loop
    simulation with the controller held over h (tests/closed_loop.fly) at every sample."""
    step = D(1.0)
    f = fly(default_vehicle(), nominal.ctrl, nominal.glide.state(), 3.0, h=h,
            commands={"mode": 1, "r_cmd": step})
    y = f.col("r_p") / step
    yp = predicted_step(nominal, "inner", f.t, h=h)
    n = min(len(y), len(yp))
    assert np.max(np.abs(y[:n] - yp[:n])) < 2e-3
    assert time_to_fraction(f.t, y, final=1.0) == pytest.approx(time_to_fraction(f.t[:n], yp[:n], final=1.0),
                                                                abs=1e-3)


# ----- robustness -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def mismatched():
    """Onboard Cn_da and Cl_da x 0.8 and x 1.2: with the seed's static law and with the
    disturbance observer (the default)."""
    seed = LinearConfig(ndi=NDIConfig(omega_d=0.0))
    return {(f, obs): Analysis(LinearConfig() if obs else seed, factor=f)
            for f in (0.8, 1.2) for obs in (False, True)}


def test_the_seeds_law_is_not_robust_to_a_twenty_percent_mismatch(mismatched):
    """The seed's law, onboard Cn_da and Cl_da x 1.2 (effectiveness overestimated): the
    yaw-rate loop falls short of the command at DC and fails the bandwidth check; x 0.8
    (underestimated): a lateral oscillation of the loop goes unstable (the exact r0
    cancellation with too large a correction turns part of the natural yaw dynamics around)
    and the steady turn is lost with it. The heading loop stays stable in both (its
    integrator removes the steady error) but its crossover moves by more than 10 %."""
    hi = mismatched[1.2, False].report(sampled=False)
    assert not hi["inner"]["ok"] and hi["inner"]["stable"]
    assert hi["inner"]["dc_gain"] < 0.9
    assert hi["outer"]["stable"] and hi["outer"]["closed_loop_dc_gain"] == pytest.approx(1.0, abs=1e-6)
    assert hi["outer"]["relative_error"] < -0.1
    lo = mismatched[0.8, False].report(sampled=False)
    assert not lo["inner"]["stable"]
    unstable = [p for p in lo["inner"]["poles"] if p[0] > 0]
    assert len(unstable) == 2 and unstable[0][1] != 0.0          # an oscillatory pair
    assert not lo["inner_turn"].get("stable", False)             # no stable closed-loop steady turn
    assert lo["outer"]["stable"] and lo["outer"]["relative_error"] > 0.1
    assert not lo["ok"] and not hi["ok"]


def test_with_the_observer_a_twenty_percent_mismatch_stays_stable(mismatched):
    """With the disturbance observer (omega_d = 40 rad/s) both mismatches leave every loop
    stable, the yaw rate exact at DC (the observer integrates the model error away) and
    every design check passed: the inner bandwidth within 10 % (faster when the effectiveness
    is underestimated, x 0.8, slower at x 1.2), heading crossover within 2 %, zero dynamics
    as damped as with the exact model."""
    for f, sign in ((0.8, 1.0), (1.2, -1.0)):
        r = mismatched[f, True].report(sampled=False)
        for key in ("inner", "inner_turn"):
            assert r[key]["stable"] and r[key]["dc_gain"] == pytest.approx(1.0, abs=1e-6)
        assert 0.0 < sign * r["inner"]["relative_error"] < 0.1
        assert r["outer"]["stable"] and r["outer"]["ok"] and abs(r["outer"]["relative_error"]) < 0.02
        assert r["outer"]["closed_loop_dc_gain"] == pytest.approx(1.0, abs=1e-6)
        assert r["zero_dynamics"]["stable"] and r["zero_dynamics"]["max_real"] < -0.1
        assert r["ok"]


def test_mismatch_behaviour_confirmed_by_nonlinear_simulation(mismatched):
    """Seed's law: x 1.2 settles at the linear DC gain, x 0.8 a small command step excites the
    predicted oscillation (period 2 pi / 0.62 s), growing. Observer: the same x 0.8 flight
    settles on the command, the oscillation dying out."""
    v = default_vehicle()
    a = mismatched[1.2, False]
    step = D(0.5)
    f = fly(v, a.ctrl, a.glide.state(), 40.0, h=0.01, commands={"mode": 1, "r_cmd": step})
    assert f.col("r_p")[-1] / step == pytest.approx(a.inner_report()["dc_gain"], rel=0.01)
    step = D(0.05)
    for obs in (False, True):
        b = mismatched[0.8, obs]
        f = fly(v, b.ctrl, b.glide.state(), 80.0, h=0.01, commands={"mode": 1, "r_cmd": step})
        y = f.col("r_p") / step - (1.0 if obs else b.inner_report()["dc_gain"])
        # peak-to-peak swing over the first and the last 20 s
        first, last = y[(f.t > 10) & (f.t < 30)], y[f.t > 60]
        if obs:
            assert np.ptp(last) < 0.01 * np.ptp(first) and abs(y[-1]) < 1e-3
        else:
            assert np.ptp(last) > 3.0 * np.ptp(first)


# ----- FMU co-simulation against the linear analysis -------------------------------------------

@pytest.fixture(scope="module")
def fmus(built_fmus):
    """The folder of the session's FMUs."""
    return next(iter(built_fmus.values())).parent


def _run(fmus, scenario: str, schedule: dict, h: float, t_stop: float, coupling: str | None = None):
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario
    spec = load_scenario(scenario).with_overrides(step=h, stop=t_stop, coupling=coupling, backend="fmu",
                                                  fmus=str(fmus))
    return run(replace(spec, schedules=schedule), progress=False)


@pytest.mark.parametrize("coupling, h", [("gauss-seidel", 0.01), ("jacobi", 0.01), ("gauss-seidel", 0.04)])
def test_fmu_yaw_rate_step_matches_the_linear_time_constant(nominal, fmus, coupling, h):
    """turn-rate scenario through the master with the three FMUs, r_cmd stepped by 1 deg/s at
    1 s: the time to 63 % of the step equals the linear loop's (1/omega_r = 0.2 s for the
    continuous loop, within 10 %; the sampled linear loop's at this h and coupling, within
    2 ms), and every sample follows the sampled linear step response."""
    step = D(1.0)
    res = _run(fmus, "turn-rate", {"controller.r_cmd": [(0.0, 0.0), (1.0, step)]}, h, 4.0, coupling)
    t = res.time
    k0 = int(round(1.0 / h))
    ts, y = t[k0:] - t[k0], res["parafoil.r_p"][k0:] / step
    tau_fmu = time_to_fraction(ts, y, final=1.0)
    tau_ct = -1.0 / nominal.inner_report()["dominant_pole"][0]
    assert tau_fmu == pytest.approx(tau_ct, rel=0.10 if coupling == "gauss-seidel" and h <= 0.01 else 0.5)
    yp = predicted_step(nominal, "inner", ts, h=h, coupling=coupling)
    n = min(len(y), len(yp))
    assert tau_fmu == pytest.approx(time_to_fraction(ts[:n], yp[:n], final=1.0), abs=2e-3)
    assert np.max(np.abs(y[:n] - yp[:n])) < 0.01


def test_fmu_heading_step_matches_the_linear_closed_loop(nominal, fmus):
    """heading-tracking system, psi_cmd stepped by 2 deg at 1 s: rise time and overshoot of
    psi_p equal those of the linear psi_cmd -> psi_p (control.step_info), and the samples
    follow the sampled linear response."""
    import control
    step = D(2.0)
    h = 0.01
    res = _run(fmus, "heading-tracking", {"controller.psi_cmd": [(0.0, 0.0), (1.0, step)]}, h, 7.0)
    k0 = int(round(1.0 / h))
    ts, y = res.time[k0:] - res.time[k0], res["parafoil.psi_p"][k0:] / step
    info_fmu = control.step_info(y, ts, yfinal=1.0)
    info_lin = control.step_info(nominal.outer_closed_tf(), T=ts)
    assert info_fmu["RiseTime"] == pytest.approx(info_lin["RiseTime"], rel=0.05)
    assert info_fmu["Overshoot"] == pytest.approx(info_lin["Overshoot"], abs=1.0)
    yp = predicted_step(nominal, "outer", ts, h=h)
    n = min(len(y), len(yp))
    assert np.max(np.abs(y[:n] - yp[:n])) < 0.01


# ----- command line -------------------------------------------------------------------------

def _parse(argv):
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    add_linear_subcommand(sub)
    return p.parse_args(argv)


def test_cli_json_report_and_plots(tmp_path, capsys):
    args = _parse(["linear", "--json", "--h", "0.01", "0.08", "--out", str(tmp_path), "--no-robustness"])
    assert args.func(args) == 0
    doc = json.loads(capsys.readouterr().out)
    for key in ("inner", "outer"):
        for field in ("design", "bandwidth", "poles", "ok"):
            assert field in doc[key]
        assert doc[key]["ok"] is True
        assert all(len(p) == 2 for p in doc[key]["poles"])
    assert doc["outer"]["bandwidth"] == doc["outer"]["crossover"]
    assert [r["h"] for r in doc["sampled"]] == [0.01, 0.08]
    for r in doc["sampled"]:
        assert {"h", "inner_bandwidth", "outer_crossover"} <= set(r)
    assert doc["sampled"][1]["ok"] is False        # 0.08 s is beyond the Gauss-Seidel limit
    for f in ("linear.json", "inner_bode.png", "outer_open_bode.png", "outer_closed_bode.png", "steps.png"):
        assert (tmp_path / f).stat().st_size > 1000


def test_cli_exit_status_fails_with_a_mismatched_onboard_model(tmp_path, capsys):
    """The seed's law (--omega-d 0) fails with the 1.2 mismatch; the default observer passes."""
    args = _parse(["linear", "--mismatch", "1.2", "--omega-d", "0", "--h", "0.01", "--out", str(tmp_path),
                   "--no-plots"])
    assert args.func(args) == 1
    out = capsys.readouterr().out
    assert "inner loop r_cmd -> r_p (glide)   [FAIL]" in out
    assert "Cn_da and Cl_da x 1.2" in out
    args = _parse(["linear", "--mismatch", "1.2", "--h", "0.01", "--out", str(tmp_path), "--no-plots"])
    assert args.func(args) == 0
    assert "inner loop r_cmd -> r_p (glide)   [PASS]" in capsys.readouterr().out


def test_an_empty_zero_dynamics_set_is_no_check(mismatched):
    """Observer, onboard x 0.8, in the steady turn: the loop r_cmd -> r_p is of full order, so
    every mode but the structural neutral ones is one of its poles (their count adds up to
    the closed loop's order) and no zero-dynamics mode is left. That set is neither a pass
    nor a failure; the glide's set (with modes) decides the check."""
    a = mismatched[0.8, True]
    doc = a.report(sampled=False)
    zt = doc["zero_dynamics_turn"]
    assert zt["modes"] == [] and zt["stable"] is None and zt["max_real"] is None
    assert len(zt["loop_poles"]) + zt["structural"]["count"] == a.ops["turn"].closed.nstates
    assert doc["zero_dynamics"]["modes"] and doc["checks"]["zero_dynamics"] is True
    text = report_text(doc)
    line = next(ln for ln in text.splitlines() if "in the steady turn:" in ln)
    assert "no zero-dynamics mode" in line and "PASS" not in line and "inf" not in line
    assert combine_checks(None, None) is None
    assert combine_checks(None, True) is True and combine_checks(True, False) is False


def test_cli_exit_status_is_the_design_checks_and_says_so(tmp_path, capsys):
    """The seed's law (--omega-d 0): the loop analysed passes its four design checks, so the
    exit status is 0, while both robustness runs fail (x 0.8 unstable, x 1.2 at 65 % DC
    gain); the report says that the robustness runs do not set the exit status."""
    args = _parse(["linear", "--omega-d", "0", "--h", "0.01", "--out", str(tmp_path), "--no-plots"])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "robustness, onboard Cn_da and Cl_da x 0.8   [FAIL]" in out
    assert "robustness, onboard Cn_da and Cl_da x 1.2   [FAIL]" in out
    assert ("exit status 0: set by these 4 design checks alone; the robustness runs are reported, not checked "
            "(2 of 2 fail") in out
    doc = json.loads((tmp_path / "linear.json").read_text())
    assert doc["ok"] is True and not any(r["ok"] for r in doc["robustness"])
