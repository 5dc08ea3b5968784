"""The plant's communication step against RK4's stability (models.integrators, Parafoil9DOF.fmu).

Facts from outside the code: the stability polynomial of RK4, R(z) = 1 + z + z^2/2 + z^3/6 +
z^4/24, equals 1 again on the negative real axis at the real root of z^3 + 4 z^2 + 12 z + 24
(-2.7853, numpy.roots) and has |R(iy)|^2 = 1 - y^6/72 + y^8/576 on the imaginary axis (stable
to 2 sqrt 2); the region's edge along any ray is the smallest positive root of the degree-8
polynomial |R(s d)|^2 - 1 (numpy.roots). RK4 applied to the linearised plant x' = J x is the
matrix polynomial R(h J): its spectral radius (LAPACK) crosses 1 at the limit. The nonlinear
plant integrated by RK4 just above the limit diverges, just below it settles back. A flight
whose step is above the limit, taken by the FMU in sub-steps, equals the flight at a small
step to RK4's accuracy.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException

from parafoil_cosim.models import components, dynamics, integrators, trim as trim_mod
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.integrators import (RK4_REAL_AXIS_LIMIT, SubstepGuard, plant_step_limit,
                                               rk4_amplification, rk4_stability_radius)
from parafoil_cosim.models.vehicle import default_vehicle

from test_fmu_parafoil import FMI_DISCARD, Host, direct_flight  # noqa: E402  (tests/ is on sys.path)

MU9 = math.radians(9.0)
TRIMS = [(0.0, 0.0), (0.0, 1.0), (0.12, 0.0), (0.24, 0.0)]


@pytest.fixture(scope="module")
def params():
    return dynamics.model_params(default_vehicle().with_rigging(MU9))


def _trim_state(da, ds, rho=1.225):
    return trim_mod.trim(da, ds, vehicle=default_vehicle().with_rigging(MU9), rho=rho).state_list(0.0, 0.0, 1000.0, 0.0)


def _rk4_matrix(J, h):
    A = h * J
    A2 = A @ A
    return np.eye(len(J)) + A + A2 / 2 + A2 @ A / 6 + A2 @ A2 / 24


def _spectral_radius(J, h):
    return max(abs(np.linalg.eigvals(_rk4_matrix(J, h))))


# ----- RK4's stability region ----------------------------------------------------------------

def test_the_real_axis_limit_is_the_root_of_the_cubic():
    roots = np.roots([1.0, 4.0, 12.0, 24.0])
    real = roots[np.argmin(abs(roots.imag))].real
    assert RK4_REAL_AXIS_LIMIT == pytest.approx(-real, rel=1e-14)
    assert RK4_REAL_AXIS_LIMIT == pytest.approx(2.785293563405282, rel=1e-14)
    assert rk4_amplification(-RK4_REAL_AXIS_LIMIT) == pytest.approx(1.0, abs=1e-14)
    assert abs(rk4_amplification(-RK4_REAL_AXIS_LIMIT + 1e-6)) < 1.0 < abs(rk4_amplification(-RK4_REAL_AXIS_LIMIT - 1e-6))
    assert rk4_stability_radius(-1.0) == pytest.approx(RK4_REAL_AXIS_LIMIT, rel=1e-12)


def test_on_the_imaginary_axis_the_limit_is_two_sqrt_two():
    assert rk4_stability_radius(3j) == pytest.approx(2.0 * math.sqrt(2.0), rel=1e-12)
    # a growing mode is judged by its mirror image in the left half-plane
    assert rk4_stability_radius(1.0 + 2.0j) == rk4_stability_radius(-1.0 + 2.0j)


@pytest.mark.parametrize("deg", np.linspace(90.0, 180.0, 37))
def test_the_radius_along_a_ray_is_the_smallest_root_of_the_degree_8_polynomial(deg):
    d = complex(math.cos(math.radians(deg)), math.sin(math.radians(deg)))
    a = [1.0, 1.0, 1 / 2, 1 / 6, 1 / 24]
    # |R(s d)|^2 = sum_n c_n s^n with c_n = sum_{j+k=n} a_j a_k Re(d^j conj(d)^k); minus 1, over s
    c = [sum(a[j] * a[n - j] * (d ** j * d.conjugate() ** (n - j)).real
             for j in range(max(0, n - 4), min(4, n) + 1)) for n in range(9)]
    low = c[1:]                                       # (|R|^2 - 1) / s, lowest power first
    while abs(low[0]) < 1e-12:                        # on the imaginary axis: 1 - y^6/72 + y^8/576
        low = low[1:]
    q = np.roots(low[::-1])
    positive = [r.real for r in q if abs(r.imag) < 1e-9 and r.real > 1e-9]
    edge = min(positive)
    assert 2.5 < edge < 3.0                           # the bracket the bisection relies on
    assert rk4_stability_radius(d) == pytest.approx(edge, rel=1e-9)


# ----- the plant's limit ---------------------------------------------------------------------

def test_the_right_hand_side_does_not_depend_on_the_position(params):
    x = _trim_state(0.12, 0.0)
    cols = dynamics.jacobian_columns(0.0, x, (0.12, 0.0, 3.0, -2.0, 0.5, 1.1), params, "x", range(3))
    assert all(v == 0.0 for col in cols for v in col)


@pytest.mark.parametrize("da, ds", TRIMS)
def test_the_plants_limit_is_where_rk4_on_the_linearised_plant_stops_being_stable(params, da, ds):
    x = _trim_state(da, ds)
    u = (da, ds, 0.0, 0.0, 0.0, 1.225)
    limit, lam = plant_step_limit(x, u, params)
    J = dynamics.rhs_jacobian(0.0, x, u, params)
    lam_np = np.linalg.eigvals(J)
    fastest = lam_np[np.argmax(abs(lam_np))]
    assert abs(lam) == pytest.approx(abs(fastest), rel=0.25)     # a fast mode sets it
    assert _spectral_radius(J, 0.999 * limit) <= 1.0 + 1e-12      # the neutral modes stay at 1
    assert _spectral_radius(J, 1.001 * limit) > 1.0 + 1e-5
    assert 0.15 < limit < 0.35


@pytest.mark.parametrize("factor, diverges", [(0.97, False), (1.03, True)])
def test_rk4_on_the_plant_diverges_just_above_the_limit_and_not_below(params, factor, diverges):
    x0 = _trim_state(0.0, 0.0)
    u = [0.0, 0.0, 0.0, 0.0, 0.0, 1.225]
    dt = factor * plant_step_limit(x0, u, params)[0]
    x = list(x0)
    x[9] += 1e-5                                   # a roll-rate disturbance
    motion = (3, 4, 6, 7, 9, 10, 11, 12, 13, 14)   # attitudes and rates (the position moves on)
    grew = False
    for k in range(400):
        try:
            x = integrators.integrate_step(x, u, params, k * dt, dt, 1)
        except ModelInputError:
            grew = True
            break
        if max(abs(x[i] - x0[i]) for i in motion) > 1.0:
            grew = True
            break
    assert grew is diverges
    if not diverges:
        assert max(abs(x[i] - x0[i]) for i in motion) < 1e-6


# ----- the sub-step guard ----------------------------------------------------------------------

def test_the_sub_step_is_the_smaller_of_h_over_n_substeps_and_the_safe_step(params):
    x = _trim_state(0.0, 0.0)
    u = (0.0, 0.0, 0.0, 0.0, 0.0, 1.225)
    g = SubstepGuard()
    g.estimate(x, u, params)
    safe = g.MARGIN * g.limit
    assert g.substeps(x, u, params, 0.01, 1) == 1
    assert g.substeps(x, u, params, 0.01, 7) == 7
    assert g.substeps(x, u, params, 0.5, 10) == 10                 # h / 10 = 0.05 s is below the safe step
    n = g.substeps(x, u, params, 0.5, 1)
    assert n == math.ceil(0.5 / safe) and 0.5 / n <= safe < 0.5 / (n - 1)
    with pytest.raises(ModelInputError, match=r"largest step accepted here is (\S+) s") as info:
        g.substeps(x, u, params, 1e6, 1)
    largest = float(info.value.args[0].rsplit("accepted here is ", 1)[1].split(" s")[0])
    assert largest == pytest.approx(g.MAX_SUBSTEPS * safe, rel=1e-3)
    assert g.substeps(x, u, params, 0.99 * largest, 1) <= g.MAX_SUBSTEPS


def test_the_limit_is_estimated_rarely(params, monkeypatch):
    x = _trim_state(0.0, 0.0)
    u = (0.0, 0.0, 0.0, 0.0, 0.0, 1.225)
    calls = []
    real = integrators.plant_step_limit
    monkeypatch.setattr(integrators, "plant_step_limit", lambda *a: calls.append(1) or real(*a))
    g = SubstepGuard()
    g.estimate(x, u, params)
    for _ in range(10000):                  # far below the limit: never again
        g.substeps(x, u, params, 0.01, 1)
    assert len(calls) == 1
    for _ in range(300):                    # close to it: after REFRESH_SUBSTEPS sub-steps
        g.substeps(x, u, params, 0.15, 1)
    assert len(calls) == 1 + (300 * 2) // g.REFRESH_SUBSTEPS
    fast = list(x)
    fast[15] *= 1.5                         # |V_air| up by half: re-estimated at once
    g.substeps(fast, u, params, 0.15, 1)
    assert len(calls) == 2 + (300 * 2) // g.REFRESH_SUBSTEPS
    g.substeps(fast, u[:5] + (0.5,), params, 0.15, 1)       # so is a density 60 % lower
    assert len(calls) == 3 + (300 * 2) // g.REFRESH_SUBSTEPS


def _envelope(params):
    """(limit, rho, |V_air|) at trims across the declared densities and brakes, and at releases
    (level, at rest in the air, 0.5 to 100 m/s): the states between which a flight moves."""
    vehicle = default_vehicle().with_rigging(MU9)
    out = []
    for rho in (0.05, 1.225, 2.0):
        for da in (0.0, 0.24):
            for ds in (0.0, 0.5, 1.0):
                x = trim_mod.trim(da, ds, vehicle=vehicle, rho=rho).state_list(0.0, 0.0, 1000.0, 0.0)
                u = (da, ds, 0.0, 0.0, 0.0, rho)
                out.append((plant_step_limit(x, u, params)[0], rho, SubstepGuard._speed(x, u)))
        for v0 in (0.5, 5.0, 12.0, 30.0, 100.0):
            x = [0.0, 0.0, 1000.0] + [0.0] * 12 + [v0, 0.0, 0.0]
            out.append((plant_step_limit(x, (0.0,) * 5 + (rho,), params)[0], rho, v0))
    return out


@pytest.mark.slow
def test_the_margins_cover_what_the_scaling_does_not_follow(params):
    """From any state of the envelope to any other, the limit there is at least the estimate
    (scaled by rho |V_air|) divided by RECHECK, so a step that skips the refresh is stable;
    and where rho and |V_air| stay within MOVED of the estimate's (no refresh before
    REFRESH_SUBSTEPS sub-steps), at least MARGIN times it, so the safe step is stable."""
    g = SubstepGuard
    pts = _envelope(params)
    worst_far, worst_near = math.inf, math.inf
    for a in pts:
        for b in pts:
            scaled = a[0] * min(1.0, a[1] * a[2] / (b[1] * b[2]))
            ratio = b[0] / scaled
            worst_far = min(worst_far, ratio)
            if abs(b[1] - a[1]) <= g.MOVED * a[1] and abs(b[2] - a[2]) <= g.MOVED * a[2]:
                worst_near = min(worst_near, ratio)
    assert worst_far > 1.0 / g.RECHECK
    assert worst_near > g.MARGIN


def test_the_guard_state_round_trips_and_bad_ones_are_refused(params):
    g = SubstepGuard()
    assert g.get_state() is None
    g.estimate(_trim_state(0.0, 0.0), (0.0, 0.0, 0.0, 0.0, 0.0, 1.225), params)
    h = SubstepGuard()
    h.set_state(g.get_state())
    assert h.get_state() == g.get_state()
    for bad in ([g.SCHEMA, -1.0, 0.0, 0.0, 1.2, 12.0, 0], [g.SCHEMA, 0.2, math.nan, 0.0, 1.2, 12.0, 0],
                ["other", 0.2, 0.0, 0.0, 1.2, 12.0, 0], [g.SCHEMA, 0.2, 0.0, 0.0, 1.2, 12.0, 1.5],
                [g.SCHEMA, 0.2, 0.0, 0.0, -1.2, 12.0, 0], "x"):
        with pytest.raises(ModelInputError, match="sub-step state"):
            h.set_state(bad)
    assert h.get_state() == g.get_state()


def test_the_component_keeps_its_sub_steps_through_a_saved_state():
    a = components.ParafoilComponent()
    a.set("start_trimmed", False)            # a release: the state moves far
    a.initialize(0.0)
    for k in range(3):
        a.do_step(0.15 * k, 0.15)
    saved = a.get_state()
    for k in range(3, 8):
        a.do_step(0.15 * k, 0.15)
    end = list(a.x)
    b = components.ParafoilComponent()
    b.set("start_trimmed", False)
    b.initialize(0.0)
    b.set_state(saved)
    for k in range(3, 8):
        b.do_step(0.15 * k, 0.15)
    assert b.x == end


# ----- through the FMU -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def fmu(built_fmus):
    return built_fmus["Parafoil9DOF"]


def _turn(fmu, h, n_substeps=1, stop=20.0, every=0.5):
    """The plant's states every `every` s of a turn entered from the glide (delta_a = 0.12)."""
    with Host(fmu, f"h{h}") as host:
        host.init(n_substeps=n_substeps)
        host.set(delta_a=0.12)
        rows, n, m = [], int(round(stop / h)), int(round(every / h))
        for k in range(n):
            host.fmu.doStep(k * h, h)
            if (k + 1) % m == 0:
                rows.append(host.get(*dynamics.STATE_NAMES))
        assert not host.errors()
    return np.array(rows)


def test_a_step_above_the_limit_flies_like_a_small_step(fmu):
    """h = 0.5 s is more than twice the plant's limit (plain RK4 at that step blows up):
    the FMU takes it in sub-steps below the safe step (0.1 s here) and meets the h = 0.01 s
    flight to RK4's accuracy: centimetres in position, a fraction of a degree in attitude, and an error that falls like dt^4 (RK4's order) when the sub-step is halved (from 0.05 s)."""
    ref = _turn(fmu, 0.01)
    auto = _turn(fmu, 0.5)                       # 5 sub-steps of 0.1 s, chosen by the FMU
    half = _turn(fmu, 0.5, n_substeps=10)        # 0.05 s
    quarter = _turn(fmu, 0.5, n_substeps=20)     # 0.025 s
    span = ref.max(axis=0) - ref.min(axis=0)
    err = np.abs(auto - ref).max(axis=0)
    assert err[:3].max() < 0.01                                   # m
    assert err[3:9].max() < 0.01                                   # rad: within 0.6 deg
    ratio = np.abs(half - ref).max() / np.abs(quarter - ref).max()
    assert 10.0 < ratio < 22.0, ratio                              # 2^4 = 16
    assert math.degrees(abs(auto[-1][5])) > 90.0                    # it turned
    with pytest.raises(ModelInputError, match="non-finite"):       # plain RK4 at h = 0.5 s blows up
        direct_flight(40, h=0.5, u=(0.12, 0.0, 0.0, 0.0, 0.0, 1.225))


def test_with_n_substeps_the_fmu_takes_at_least_that_many(fmu):
    with Host(fmu) as host:
        host.init(n_substeps=10)
        for k in range(4):
            host.fmu.doStep(0.5 * k, 0.5)
        got = host.get(*dynamics.STATE_NAMES)
    assert got == direct_flight(4, h=0.5, n_sub=10)[-1].tolist()


def test_a_step_that_would_need_too_many_sub_steps_is_discarded_naming_the_largest(fmu):
    with Host(fmu) as host:
        host.init()
        x = host.get(*dynamics.STATE_NAMES)
        with pytest.raises(FMICallException) as exc:
            host.fmu.doStep(0.0, 1e6)
        assert exc.value.status == FMI_DISCARD
        msg = host.errors()[-1]
        assert "1000 sub-steps" in msg and "2.7853 on the real axis" in msg, msg
        largest = float(msg.rsplit("largest step accepted here is ", 1)[1].split(" s")[0])
        assert 50.0 < largest < 200.0
        assert host.get(*dynamics.STATE_NAMES) == x                          # unchanged
        host.fmu.doStep(0.0, 0.99 * largest)                                  # and that one is taken
        assert host.get("h")[0] < x[2]
