"""The aerodynamic tables as the model flies them: smooth splines, checked against scipy,
against finite differences across the knots, against a finer sampling, and the Munk
moment option against Lissaman & Brown's apparent masses."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from parafoil_cosim.models import aero_construction as ac
from parafoil_cosim.models import dynamics as dyn
from parafoil_cosim.models.integrators import integrate_step
from parafoil_cosim.models.numerics import natural_cubic_spline
from parafoil_cosim.models.trim import full_state, trim
from parafoil_cosim.models.vehicle import read_vehicle_document, DEFAULT_VEHICLE_FILE

RHO0 = 1.225


def _piece_values(coef, x, xs):
    """Evaluate flat spline coefficients at points xs (independently of the model)."""
    out = []
    for p in xs:
        i = min(max(np.searchsorted(x, p, side="right") - 1, 0), len(x) - 2)
        a, b, c, d = coef[4 * i:4 * i + 4]
        t = p - x[i]
        out.append(a + t * (b + t * (c + t * d)))
    return np.array(out)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_natural_cubic_spline_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    x = np.sort(rng.uniform(-1.0, 2.0, 12))
    y = rng.normal(size=12)
    coef = natural_cubic_spline(list(x), list(y))
    ref = CubicSpline(x, y, bc_type="natural")
    xs = np.linspace(x[0], x[-1], 301)
    np.testing.assert_allclose(_piece_values(coef, x, xs), ref(xs), atol=1e-12)


def test_natural_cubic_spline_reproduces_a_straight_line_and_refuses_bad_knots():
    coef = natural_cubic_spline([0.0, 1.0, 3.0, 4.0], [1.0, 3.0, 7.0, 9.0])
    np.testing.assert_allclose(coef[2::4], 0.0, atol=1e-14)      # no curvature
    np.testing.assert_allclose(coef[1::4], 2.0, atol=1e-14)      # slope 2 everywhere
    with pytest.raises(ValueError, match="strictly increasing"):
        natural_cubic_spline([0.0, 1.0, 1.0], [0.0, 1.0, 2.0])


def _glide_state_at_alpha(glide, alpha):
    """The trimmed glide's state with its velocity turned so the canopy sees `alpha`."""
    x = list(glide.state())
    V = math.hypot(x[15], x[17])
    gamma = glide.theta_p - alpha     # theta_p = alpha - gamma, in the glide's plane
    x[15], x[17] = V * math.cos(-gamma), V * math.sin(-gamma)
    return x


def test_model_jacobian_is_continuous_across_a_table_knot(vehicle, glide):
    """Across an alpha knot of the tables the exact Jacobian of the right-hand side changes
    by no more than across the same distance between knots: the spline is C2 (a
    piecewise-linear table would jump by the change of slope there)."""
    params = dyn.model_params(vehicle)
    u = (0.0, 0.0, 0.0, 0.0, 0.0, RHO0)
    knot = vehicle.tables.alpha[vehicle.tables.alpha.index(min(vehicle.tables.alpha, key=lambda a: abs(a - glide.alpha_p)))]
    eps = 1e-7

    def jac_at(alpha):
        x = _glide_state_at_alpha(glide, alpha)
        a = dyn.solve_system_tuple(x, u, params).alpha_p
        return np.array(dyn.rhs_jacobian(0.0, x, u, params)), a

    j_lo, a_lo = jac_at(knot - eps)
    j_hi, a_hi = jac_at(knot + eps)
    assert a_lo < knot < a_hi
    j_mid, _ = jac_at(knot + 0.5 * (vehicle.tables.alpha[1] - vehicle.tables.alpha[0]))
    scale = np.max(np.abs(j_mid))
    assert np.max(np.abs(j_hi - j_lo)) < 1e-5 * scale


def test_rk4_keeps_fourth_order_in_flight_through_table_knots(vehicle, glide):
    """A disturbed glide sweeps alpha across several knots; RK4 errors against a step 16x
    smaller shrink by 2^4 per halving, as on any smooth problem."""
    params = dyn.model_params(vehicle)
    u = (0.1, 0.2, 2.0, -1.0, 0.0, RHO0)
    x0 = list(glide.state())
    x0[9:15] = [0.2, 0.3, -0.1, -0.3, 0.2, 0.1]

    def run(h, T=1.6):
        x = x0[:]
        for k in range(int(round(T / h))):
            x = integrate_step(x, u, params, k * h, h)
        return np.array(x)

    ref = run(0.00125)
    e = [np.max(np.abs(run(h) - ref)) for h in (0.04, 0.02, 0.01)]
    assert e[0] / e[1] == pytest.approx(16.0, rel=0.3)
    assert e[1] / e[2] == pytest.approx(16.0, rel=0.3)


def _resampled(vehicle, step_deg):
    """The vehicle with its tables resampled from the construction every step_deg."""
    doc = read_vehicle_document(DEFAULT_VEHICLE_FILE)
    k = {n: float(e["value"]) for n, e in doc["aero"]["construction"].items()}
    alpha_deg = tuple(np.arange(-20.0, 80.0 + 1e-9, step_deg))
    t = ac.tables(k, alpha_deg)
    tables = replace(vehicle.tables, alpha=tuple(math.radians(a) for a in alpha_deg),
                     CL=tuple(map(tuple, t["CL"])), CD=tuple(map(tuple, t["CD"])),
                     Cm=tuple(map(tuple, t["Cm"])))
    return replace(vehicle, tables=tables)


@pytest.mark.parametrize("delta_a, delta_s", [(0.0, 0.0), (0.24, 0.0), (0.0, 1.0)])
def test_trims_do_not_depend_on_the_table_sampling(vehicle, delta_a, delta_s):
    """Tables sampled every 1 deg and every 0.5 deg from the same construction fly the same
    trims, to 0.01 deg of alpha (linear tables at 1 deg differ by up to a tenth of a degree
    near stall)."""
    coarse = trim(delta_a, delta_s, vehicle=_resampled(vehicle, 1.0))
    fine = trim(delta_a, delta_s, vehicle=_resampled(vehicle, 0.5))
    assert math.degrees(abs(coarse.alpha_p - fine.alpha_p)) < 0.01
    assert abs(coarse.descent_rate - fine.descent_rate) < 0.005


def test_the_file_tables_are_the_construction_sampled(vehicle):
    doc = read_vehicle_document(DEFAULT_VEHICLE_FILE)
    k = {n: float(e["value"]) for n, e in doc["aero"]["construction"].items()}
    t = ac.tables(k, tuple(doc["aero"]["tables"]["alpha_deg"]))
    for name in ("CL", "CD", "Cm"):
        for level, row in zip(("zero", "half", "full"), t[name]):
            assert doc["aero"]["tables"][f"{name}_{level}"] == pytest.approx(row, abs=1e-6)


def test_construction_refuses_a_parameter_outside_its_physical_range():
    doc = read_vehicle_document(DEFAULT_VEHICLE_FILE)
    k = {n: float(e["value"]) for n, e in doc["aero"]["construction"].items()}
    k["CN_max"] = 5.0
    with pytest.raises(ValueError, match=r"CN_max = 5.0 1 is outside its physical range \[0.8, 2.0\]"):
        ac.tables(k)


def test_munk_moment_adds_c_minus_a_times_u_w_to_the_pitch_equation(vehicle, glide):
    """With the option on, the canopy pitch row of eq. 4's right-hand side gains
    (M_C - M_A) u w, the Munk moment of the apparent masses; with the Toglia geometry at sea
    level Lissaman & Brown give A = 0.514 kg and C = 42.4 kg. Roll and yaw gain nothing in a
    symmetric glide (v = 0)."""
    x = list(glide.state())
    u = (0.0, 0.0, 0.0, 0.0, 0.0, RHO0)
    _, B_off = dyn.system_matrices(x, u, dyn.model_params(replace(vehicle, munk_moment=False)))
    _, B_on = dyn.system_matrices(x, u, dyn.model_params(replace(vehicle, munk_moment=True)))
    # air-relative velocity of the canopy CG, canopy axes (still air, q_p = 0 in the glide)
    sol = dyn.solve_system_tuple(x, u, dyn.model_params(vehicle))
    V, a = sol.V_a, sol.alpha_p
    u_c, w_c = V * math.cos(a), V * math.sin(a)
    d = B_on - B_off
    assert d[10] == pytest.approx((42.4 - 0.514) * u_c * w_c, rel=5e-3)
    assert d[10] > 0.0                                   # nose up: destabilising
    np.testing.assert_allclose(np.delete(d, 10), 0.0, atol=1e-9)


def test_munk_moment_switch_is_read_from_the_vehicle_file(tmp_path):
    from parafoil_cosim.models.errors import VehicleFileError
    from parafoil_cosim.models.vehicle import load_vehicle
    text = DEFAULT_VEHICLE_FILE.read_text()
    on = tmp_path / "munk.toml"
    assert "munk_moment = { value = false" in text
    on.write_text(text.replace("munk_moment = { value = false", "munk_moment = { value = true"))
    assert load_vehicle(on).munk_moment is True
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("munk_moment = { value = false", "munk_moment = { value = 1"))
    with pytest.raises(VehicleFileError, match="apparent_mass.munk_moment"):
        load_vehicle(bad)
