"""The 9-DOF model against independent facts: conservation laws, symmetries, published
apparent-mass values, finite differences, an adaptive solver and the seed's behaviours."""

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from parafoil_cosim.models import dynamics as dyn
from parafoil_cosim.models.apparent_mass import lissaman_brown
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.integrators import integrate_step, simulate
from parafoil_cosim.models.trim import trim
from oracles import dcm

G = 9.80665
RHO0 = 1.225


@pytest.fixture(scope="module")
def params(vehicle):
    return dyn.model_params(vehicle)


# ----- apparent mass: published fixtures ---------------------------------------------------

def test_lissaman_brown_reproduces_published_fixture():
    """Lissaman & Brown AIAA 93-1236 example (notes): b 14.3, c 5.8, t 0.87, arc 2.16 m."""
    am = lissaman_brown(1.225, 14.3, 5.8, 0.87, 2.16)
    expected = (9.37, 18.74, 336.4, 4715.0, 435.0, 178.0)
    for got, want in zip(am, expected):
        assert got == pytest.approx(want, rel=5e-3)


def test_lissaman_brown_toglia_geometry():
    """Toglia geometry 7 x 3 x 0.3 m, flat: A,B,C = 0.514, 0.088, 42.4 kg; IA,IB,IC = 145.6, 15.0, 2.10."""
    am = lissaman_brown(1.225, 7.0, 3.0, 0.3, 0.0)
    expected = (0.514, 0.088, 42.4, 145.6, 15.0, 2.10)
    for got, want in zip(am, expected):
        assert got == pytest.approx(want, rel=5e-3)


# ----- conservation laws in vacuum -----------------------------------------------------------

def _momenta(x, v):
    """Total linear momentum, angular momentum about the system CG, and energy with rho = 0."""
    phip, thp, psp, phb, thb, psb = x[3:9]
    wp, wb, Vc = np.array(x[9:12]), np.array(x[12:15]), np.array(x[15:18])
    rC = np.array([x[0], x[1], -x[2]])
    Tp, Tb = dcm(phip, thp, psp), dcm(phb, thb, psb)
    r_cp, r_cb = np.array(v.r_cp), np.array(v.r_cb)
    pos_p, pos_b = rC + Tp.T @ r_cp, rC + Tb.T @ r_cb
    vel_p, vel_b = Vc + Tp.T @ np.cross(wp, r_cp), Vc + Tb.T @ np.cross(wb, r_cb)
    m_p, m_b = v.m_s, v.m_b
    rG = (m_p * pos_p + m_b * pos_b) / (m_p + m_b)
    L = m_p * vel_p + m_b * vel_b
    Ip, Ib = np.array(v.I_s), np.array(v.I_b)
    H = (m_p * np.cross(pos_p - rG, vel_p) + m_b * np.cross(pos_b - rG, vel_b)
         + Tp.T @ Ip @ wp + Tb.T @ Ib @ wb)
    E = (0.5 * m_p * vel_p @ vel_p + 0.5 * m_b * vel_b @ vel_b + 0.5 * wp @ Ip @ wp
         + 0.5 * wb @ Ib @ wb - G * (m_p * pos_p[2] + m_b * pos_b[2]))
    return L, H, E


def test_vacuum_tumble_conserves_angular_momentum_and_energy(params, vehicle):
    """With rho = 0 (no aerodynamics, no enclosed or apparent air) the two bodies linked at C
    only feel gravity: the system CG falls at g, the angular momentum about it and the total
    energy are conserved. This checks every coupling term of the 12x12 system of eq. 4."""
    x = [0, 0, 1000, 0.3, -0.2, 0.5, -0.4, 0.25, -0.6, 0.8, -0.5, 1.2, -1.0, 0.7, 0.4, 3.0, -2.0, 1.0]
    u = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]   # rho = 0 is legal for the unchecked right-hand side
    L0, H0, E0 = _momenta(x, vehicle)
    h, t = 0.001, 0.0
    for _ in range(2000):
        x = integrate_step(x, u, params, t, h)
        t += h
    L1, H1, E1 = _momenta(x, vehicle)
    m = vehicle.m_s + vehicle.m_b
    np.testing.assert_allclose(L1 - L0, [0, 0, m * G * t], atol=1e-6 * m * G * t)
    np.testing.assert_allclose(H1, H0, atol=1e-7 * np.linalg.norm(H0))
    assert E1 == pytest.approx(E0, rel=1e-8, abs=1e-6)


def test_joint_force_is_internal_in_vacuum(params, vehicle):
    """In vacuum the joint force is what keeps the links rigid; with no rotation and a common
    free fall it must vanish (both bodies fall at g without pulling on each other)."""
    x = [0, 0, 1000, 0.1, 0.2, 0.3, -0.1, 0.05, 0.4, 0, 0, 0, 0, 0, 0, 5.0, 1.0, 2.0]
    sol = dyn.solve_system(x, (0, 0, 0, 0, 0, 0.0), params)
    np.testing.assert_allclose(sol.F_c, 0.0, atol=1e-9)
    np.testing.assert_allclose(sol.V_c_dot, [0, 0, G], atol=1e-9)


def test_yaw_spring_conserves_angular_momentum(vehicle):
    """The optional joint yaw spring/damper is an internal torque pair: H is still conserved."""
    from dataclasses import replace
    v = replace(vehicle, K_yaw=50.0, C_yaw=5.0)
    p = dyn.model_params(v)
    x = [0, 0, 1000, 0.2, -0.1, 0.0, -0.2, 0.1, 0.8, 0.3, 0.2, -0.5, 0.1, -0.2, 1.5, 0, 0, 0]
    u = [0.0] * 6
    _, H0, _ = _momenta(x, v)
    t = 0.0
    for _ in range(1000):
        x = integrate_step(x, u, p, t, 0.001)
        t += 0.001
    _, H1, _ = _momenta(x, v)
    np.testing.assert_allclose(H1, H0, atol=1e-7 * np.linalg.norm(H0))
    # and it does act: the relative yaw rate changed
    assert abs((x[14] - x[11]) - (1.5 - (-0.5))) > 0.05


# ----- solving eq. 4 --------------------------------------------------------------------------

def test_block_system_satisfies_its_equations(params, glide):
    """The solution z of A z = B really solves the assembled 12x12 system, and A is well posed."""
    x = glide.state()
    x[9:15] = [0.1, -0.2, 0.3, -0.1, 0.05, 0.2]
    A, B = dyn.system_matrices(x, (0.1, 0.3, 1.0, -2.0, 0.5, 1.1), params)
    z = np.linalg.solve(A, B)
    sol = dyn.solve_system(x, (0.1, 0.3, 1.0, -2.0, 0.5, 1.1), params)
    np.testing.assert_allclose(np.concatenate([sol.omega_b_dot, sol.omega_p_dot, sol.V_c_dot, sol.F_c]),
                               z, rtol=1e-10, atol=1e-9)
    assert np.linalg.cond(A) < 1e6


def _random_points(glide, n, seed=7):
    """States scattered around the glide (rates, attitudes, velocities) and random inputs."""
    rng = np.random.default_rng(seed)
    x0 = glide.state()
    for _ in range(n):
        x = x0 + rng.normal(0.0, 0.3, 18)
        x[15:18] += rng.normal(0.0, 3.0, 3)
        u = [rng.uniform(-0.24, 0.24), rng.uniform(0.0, 1.0), *rng.normal(0.0, 3.0, 3),
             rng.uniform(0.6, 1.3)]
        yield x.tolist(), u


def test_the_plants_joint_outputs_are_the_assembled_systems_joint_force(params, glide):
    """The flat (alpha_p, beta_p, V_a, F_c) the plant publishes every step: F_c is the last
    three unknowns of the assembled 12x12 system (LAPACK), the air data the solution's."""
    for x, u in _random_points(glide, 20, seed=11):
        A, B = dyn.system_matrices(x, u, params)
        z = np.linalg.solve(A, B)
        alpha, beta, V, fn, fe, fd = dyn.joint_outputs(x, u, params)
        np.testing.assert_allclose([fn, fe, fd], z[9:12], rtol=1e-9, atol=1e-8)
        sol = dyn.solve_system_tuple(x, u, params)
        assert (alpha, beta, V) == (sol.alpha_p, sol.beta_p, sol.V_a)


def test_block_elimination_solves_the_assembled_system_everywhere(params, glide):
    """The closed-form elimination of eq. 4 equals LAPACK on the assembled 12x12 system, and
    the NDI's affine yaw terms equal the r_p_dot row of A^-1 applied to B and its partials."""
    for x, u in _random_points(glide, 60):
        A, B = dyn.system_matrices(x, u, params)
        z = np.linalg.solve(A, B)
        sol = dyn.solve_system(x, u, params)
        got = np.concatenate([sol.omega_b_dot, sol.omega_p_dot, sol.V_c_dot, sol.F_c])
        np.testing.assert_allclose(got, z, rtol=1e-9, atol=1e-9 * np.abs(z).max())
        # r_p_dot(delta_a) from the assembled system, at +-delta_a: affine on each branch
        ya = dyn.yaw_acceleration_affine(x, u, params)
        for da in (u[0], -u[0], 0.0):
            _A, Bd = dyn.system_matrices(x, [da, *u[1:]], params)
            r_dot = np.linalg.solve(A, Bd)[dyn.Z_R_P_DOT]
            assert ya.at(da) == pytest.approx(r_dot, rel=1e-9, abs=1e-9)


def test_compiled_core_is_the_python_source(params, glide):
    """The Cython-compiled core and the plain-Python eq4 give the same numbers (both IEEE
    doubles through the same libm functions: equal to the last bit here, 1e-13 allowed)."""
    plain = dyn._load_core("float")
    assert not plain.COMPILED
    for x, u in _random_points(glide, 100, seed=3):
        for what in (dyn._eq4.RHS, dyn._eq4.YAW_AFFINE):
            a = np.array(dyn._eq4.evaluate(x, u, params.packed, what))
            b = np.array(plain.evaluate(x, u, params.packed, what))
            np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_the_rk4_step_is_the_stability_polynomial_on_a_linear_system():
    """RK4 on x' = lambda x multiplies x by 1 + z + z^2/2 + z^3/6 + z^4/24, z = lambda dt,
    in the compiled core and in the plain source alike, and both give the same bits on the
    plant."""
    plain = dyn._load_core("float")
    lam = [-3.0, -0.5, 0.0, 0.25, -40.0]

    def f(t, x, u, P):
        return [l * v for l, v in zip(lam, x)]
    x, dt = [1.0, -2.0, 0.5, 3.0, 0.125], 0.05
    for core in (dyn._eq4, plain):
        got = core.rk4_staged(f, 0.0, x, (), (), (), None, dt)
        for l, v0, v1 in zip(lam, x, got):
            z = l * dt
            assert v1 == pytest.approx(v0 * (1 + z + z * z / 2 + z ** 3 / 6 + z ** 4 / 24), rel=1e-14, abs=1e-300)


def test_the_compiled_rk4_step_is_the_python_sources_bit_for_bit(params, glide):
    plain = dyn._load_core("float")
    for x, u in _random_points(glide, 20, seed=5):
        x = [float(v) for v in x]
        a = dyn._eq4.rk4_staged(dyn._eq4.rhs, 0.0, x, u, u, u, params, 0.01)
        b = plain.rk4_staged(plain.rhs, 0.0, x, u, u, u, params, 0.01)
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)


def test_installed_core_is_compiled_where_a_compiler_exists():
    """A broken build configuration would silently cost a factor of ~15 in speed."""
    import os
    import shutil
    import sysconfig
    if os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") in ("1", "true", "yes"):
        # set at install time (and here): the switch must have worked
        assert not dyn.COMPILED, "PARAFOIL_COSIM_PURE_PYTHON=1 is set but the installed core is compiled"
        return
    cc = (sysconfig.get_config_var("CC") or "cc").split()[0]
    if shutil.which(cc) and sysconfig.get_paths().get("include") and \
            Path(sysconfig.get_paths()["include"], "Python.h").exists():
        assert dyn.COMPILED, ("a C compiler and Python headers are here but the model core is not "
                              "compiled: reinstall (pip install .) with Cython available")


def test_complex_step_jacobian_matches_finite_differences(params, glide):
    x = glide.state()
    x[9:15] = [0.05, -0.02, 0.1, 0.02, 0.01, 0.08]
    u = np.array([0.1, 0.2, 1.0, -1.0, 0.3, 1.1])
    J = dyn.rhs_jacobian(0.0, x, u, params)
    Ju = dyn.rhs_jacobian(0.0, x, u, params, wrt="u")
    for base, Jx, wrt in ((x, J, "x"), (u, Ju, "u")):
        Jfd = np.empty_like(Jx)
        for j in range(len(base)):
            e = 1e-6 * max(1.0, abs(base[j]))
            bp, bm = np.array(base, float), np.array(base, float)
            bp[j] += e
            bm[j] -= e
            if wrt == "x":
                fp, fm = dyn.rhs(0, bp, u, params), dyn.rhs(0, bm, u, params)
            else:
                fp, fm = dyn.rhs(0, x, bp, params), dyn.rhs(0, x, bm, params)
            Jfd[:, j] = (fp - fm) / (2 * e)
        np.testing.assert_allclose(Jx, Jfd, rtol=1e-5, atol=1e-5 * np.abs(Jx).max())


def test_trim_jacobian_matches_finite_differences(params, glide):
    from parafoil_cosim.models.trim import reduced_jacobian, reduced_rhs
    u = (0.05, 0.0, 0.0, 0.0, 0.0, RHO0)
    z = glide.z + 0.01
    J = reduced_jacobian(z, u, params)
    Jfd = np.empty_like(J)
    for j in range(14):
        e = 1e-6 * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += e
        zm[j] -= e
        Jfd[:, j] = (reduced_rhs(zp, u, params) - reduced_rhs(zm, u, params)) / (2 * e)
    np.testing.assert_allclose(J, Jfd, rtol=1e-5, atol=1e-6 * np.abs(J).max())


# ----- integrator -----------------------------------------------------------------------------

def _rk4_errors(x0, u, params, T, steps):
    ref = solve_ivp(lambda t, x: dyn.rhs(t, x, u, params), (0, T), x0, method="DOP853",
                    rtol=1e-12, atol=1e-12).y[:, -1]
    errs = []
    for h in steps:
        x = list(map(float, x0))
        for k in range(int(round(T / h))):
            x = integrate_step(x, u, params, k * h, h)
        errs.append(np.max(np.abs(np.array(x) - ref)))
    return errs


def test_rk4_converges_at_fourth_order_against_adaptive_solver(params):
    """On a smooth problem (the vacuum tumble: no table kinks) RK4 errors against DOP853
    (rtol 1e-12) shrink by 2^4 = 16 per halving of the step."""
    x0 = [0, 0, 1000, 0.3, -0.2, 0.5, -0.4, 0.25, -0.6, 0.8, -0.5, 1.2, -1.0, 0.7, 0.4, 3.0, -2.0, 1.0]
    errs = _rk4_errors(x0, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), params, 2.0, (0.04, 0.02, 0.01))
    assert errs[0] / errs[1] == pytest.approx(16, rel=0.25)
    assert errs[1] / errs[2] == pytest.approx(16, rel=0.25)


def test_rk4_at_100_hz_matches_adaptive_solver_in_flight(params, glide):
    """With aerodynamics the 100 Hz RK4 flight agrees with DOP853 to a few 1e-5 after 2 s of a
    disturbed start, and halving the step from 50 Hz cuts the error by more than ten (fourth
    order: sixteen)."""
    x0 = glide.state()
    x0[9:15] = [0.2, 0.1, -0.1, -0.3, 0.2, 0.1]
    errs = _rk4_errors(x0, (0.1, 0.2, 2.0, -1.0, 0.0, RHO0), params, 2.0, (0.02, 0.01))
    assert errs[0] / errs[1] > 10.0
    assert errs[1] < 3e-5          # m, rad, m/s


# ----- symmetries -----------------------------------------------------------------------------

MIRROR = np.array([1, -1, 1, -1, 1, -1, -1, 1, -1, -1, 1, -1, -1, 1, -1, 1, -1, 1], dtype=float)


def test_left_and_right_brake_give_mirrored_trajectories(params, glide):
    """+delta_a and -delta_a: y, roll, yaw and their rates change sign, nothing else."""
    x0 = glide.state()
    _, Xr = simulate(x0, params, 20.0, 0.01, (0.24, 0.0, 0, 0, 0, RHO0))
    _, Xl = simulate(x0, params, 20.0, 0.01, (-0.24, 0.0, 0, 0, 0, RHO0))
    np.testing.assert_allclose(Xl, Xr * MIRROR, atol=1e-9)
    # right brake turns right (seed Fig. 8): positive yaw rate and cross range
    assert Xr[-1, dyn.IDX["r_p"]] > 0.0
    assert Xr[:, dyn.IDX["y_e"]].max() > 30.0


def test_uniform_wind_is_galilean(params, glide):
    """In a uniform steady wind the air-relative motion equals the still-air motion and the
    ground track is offset by wind x time."""
    W = np.array([3.0, -4.0, 0.5])
    x_still = glide.state()
    x_wind = x_still.copy()
    x_wind[15:18] += W
    T = 15.0
    _, Xs = simulate(x_still, params, T, 0.01, (0.12, 0.1, 0, 0, 0, RHO0))
    t, Xw = simulate(x_wind, params, T, 0.01, (0.12, 0.1, *W, RHO0))
    offset = np.outer(t, [W[0], W[1], -W[2]])
    np.testing.assert_allclose(Xw[:, 0:3] - offset, Xs[:, 0:3], atol=1e-8)
    np.testing.assert_allclose(Xw[:, 3:15], Xs[:, 3:15], atol=1e-10)
    np.testing.assert_allclose(Xw[:, 15:18] - W, Xs[:, 15:18], atol=1e-10)


# ----- steady glide: force balance ------------------------------------------------------------

def test_steady_glide_forces_balance_the_weights(params, vehicle, glide):
    """In a steady glide the joint force carries the payload's weight less its own drag's
    vertical share, and the aerodynamic forces carry the structure's weight."""
    x = glide.state()
    u = (0.0, 0.0, 0.0, 0.0, 0.0, RHO0)
    sol = dyn.solve_system(x, u, params)
    Tp = dcm(*x[3:6])
    Tb = dcm(*x[6:9])
    Fa_ned = Tp.T @ sol.F_canopy_aero
    Fb_ned = Tb.T @ sol.F_payload_aero
    W_b, W_s = vehicle.m_b * G, vehicle.m_s * G
    # payload: weight + drag - F_c = 0
    np.testing.assert_allclose(sol.F_c, Fb_ned + [0, 0, W_b], atol=1e-6 * W_b)
    assert sol.F_c[2] == pytest.approx(W_b + Fb_ned[2], rel=1e-9)
    # whole system: aerodynamic forces carry the structural weight (enclosed air is buoyant)
    np.testing.assert_allclose(Fa_ned + Fb_ned, [0, 0, -(W_b + W_s)], atol=1e-6 * W_b)
    np.testing.assert_allclose(sol.V_c_dot, 0.0, atol=1e-9)


def test_trimmed_glide_stays_trimmed(params, glide):
    x0 = glide.state()
    _, X = simulate(x0, params, 30.0, 0.01, (0.0, 0.0, 0, 0, 0, RHO0))
    np.testing.assert_allclose(X[-1, 3:], x0[3:], atol=1e-7)
    assert X[-1, 0] == pytest.approx(x0[15] * 30.0, rel=1e-9)



def test_glides_of_vehicles_differing_in_their_delta_a_derivatives_are_each_their_own(vehicle):
    """A straight glide (delta_a = 0) is shared between vehicles that differ only in the
    derivatives multiplying delta_a: each gets, bit for bit, the trim solved for itself alone
    (the uncached solver, the oracle), scaled up, down or to zero (a flipped sign makes another
    glide, whose zeros have the other sign); a turn (delta_a != 0) is not shared."""
    import dataclasses

    from parafoil_cosim.models import trim as trim_module

    def fields(t):
        return [repr(getattr(t, f.name)) for f in dataclasses.fields(t)]

    variants = [vehicle.scaled(Cn_da=0.83, Cl_da=1.17), vehicle.scaled(Cn_da=1.21, CL_da=0.5, CD_da=2.0),
                vehicle.scaled(Cm_da=0.0, CY_da=-1.0), vehicle]
    trim_module._trim_cached.cache_clear()
    for v in variants:
        assert fields(trim(0.0, 0.05, vehicle=v, rho=1.1)) == fields(trim_module._trim(0.0, 0.05, None, v, 1.1))
    info = trim_module._trim_cached.cache_info()
    assert (info.misses, info.hits) == (2, 2)          # the flipped sign is a glide of its own
    trim(0.05, 0.05, vehicle=variants[0], rho=1.1)
    trim(0.05, 0.05, vehicle=variants[1], rho=1.1)
    assert trim_module._trim_cached.cache_info().misses == 4


@pytest.mark.parametrize("mu_deg, delta_s, rho", [(9.0, 0.0, 1.17), (9.0, 0.6, 0.8), (-6.0, 0.3, 1.05),
                                                    (20.0, 1.0, 1.3)])
def test_a_glide_at_any_density_is_the_search_at_that_density(vehicle, mu_deg, delta_s, rho):
    """Dimensional analysis of a straight steady glide in still air: no rate, so the weight
    balances forces that are all 0.5 rho V^2 times functions of the angles; the glide at rho
    has the sea-level glide's angles and its speeds times sqrt(1.225 / rho). The trim at rho
    is checked against that law, against the equations of motion at rho (zero rates of the
    reduced states) and against the search from guesses run at rho itself (the oracle)."""
    from parafoil_cosim.models import trim as trim_module

    v = vehicle.with_rigging(math.radians(mu_deg))
    params = dyn.model_params(v)
    tr = trim_module._trim(0.0, delta_s, None, v, rho)
    sea = trim_module._trim(0.0, delta_s, None, v, RHO0)
    assert tr.alpha_p == pytest.approx(sea.alpha_p, abs=1e-10)
    assert tr.gamma == pytest.approx(sea.gamma, abs=1e-10)
    assert tr.airspeed == pytest.approx(sea.airspeed * math.sqrt(RHO0 / rho), rel=1e-10)
    assert np.max(np.abs(trim_module.reduced_rhs(tr.z, (0.0, delta_s, 0.0, 0.0, 0.0, rho), params))) < 1e-10
    found = trim_module.find_trims(0.0, delta_s, params, rho)
    oracle = ([g for g in found if g.stable] or found)[0]
    np.testing.assert_allclose(tr.z, oracle.z, atol=1e-10)
    np.testing.assert_allclose(tr.eigenvalues, oracle.eigenvalues, atol=1e-9)
    assert tr.stable == oracle.stable
    # the eigenvalues are those at rho, not the sea-level ones scaled (the apparent masses
    # grow with the density while the vehicle's own masses do not)
    assert np.max(np.abs(tr.eigenvalues - sea.eigenvalues)) > 1e-3


def test_a_reference_glide_that_does_not_map_to_the_density_is_not_used(vehicle, monkeypatch):
    """Were the sea-level glide not the one at rho up to the speed scale (here: the glide of
    another rigging angle handed in as the reference), the trim at rho is searched at rho."""
    from parafoil_cosim.models import trim as trim_module

    search = trim_module.find_trims
    searched = []

    def spy(delta_a, delta_s, params, rho=1.225, **kw):
        searched.append(rho)
        return search(delta_a, delta_s, params, rho, **kw)

    other = search(0.0, 0.0, dyn.model_params(vehicle.with_rigging(math.radians(3.0))), RHO0)
    oracle = search(0.0, 0.0, dyn.model_params(vehicle), 1.1)[0]
    monkeypatch.setattr(trim_module, "find_trims", spy)
    trim_module._trim(0.0, 0.0, None, vehicle, 1.15)
    assert searched in ([], [RHO0])                 # a glide that maps: no search at 1.15
    searched.clear()
    monkeypatch.setattr(trim_module, "_reference_glides", lambda v, ds: tuple(other))
    tr = trim_module._trim(0.0, 0.0, None, vehicle, 1.1)
    assert searched == [1.1]
    np.testing.assert_allclose(tr.z, oracle.z, atol=1e-10)
    assert abs(tr.alpha_p - other[0].alpha_p) > 1e-3


def test_a_step_whose_state_overflows_is_refused_with_the_state_before_it_kept(params, glide):
    """RK4 over a step far beyond the model's time scales overflows the state to inf and NaN:
    the step is refused by name (its time, its size), and the state passed in is untouched."""
    x = list(glide.state())
    before = list(x)
    with pytest.raises(ModelInputError, match=r"non-finite during the step at t = 0 s \(h = 1e\+300 s, 1 sub-steps\)"):
        integrate_step(x, (0.0, 0.0, 0.0, 0.0, 0.0, RHO0), params, 0.0, 1e300, 1)
    assert x == before
    # a sane step from the same state is finite
    assert all(math.isfinite(v) for v in integrate_step(x, (0.0, 0.0, 0.0, 0.0, 0.0, RHO0), params, 0.0, 0.01, 1))

# ----- the seed's behaviours at mu = 9 deg ------------------------------------------------------

SEED_TURN_RATE = 15.66  # deg/s, seed Fig. 13 / sec. V


def test_zero_brake_glide_is_pre_stall_stable_and_15_to_30_deg(glide):
    assert glide.stable and not glide.post_stall
    assert 15.0 < math.degrees(glide.gamma) < 30.0
    assert 0.0 < math.degrees(glide.alpha_p) < 15.0


def test_full_symmetric_brake_trims_post_stall_with_a_steeper_glide(vehicle, glide):
    full = trim(0.0, 1.0, vehicle=vehicle)
    assert full.post_stall and full.stable
    assert math.degrees(full.gamma) > math.degrees(glide.gamma) + 3.0
    assert full.airspeed < glide.airspeed


def test_full_asymmetric_brake_turns_at_the_seed_rate(vehicle):
    """Seed Fig. 9/13: the canopy yaw rate r_p of the steady delta_a = 0.24 turn is 15.66 deg/s
    (the command of its Fig. 13); the heading rate psi_dot = r_p / (cos phi cos theta)."""
    right = trim(0.24, 0.0, vehicle=vehicle)
    left = trim(-0.24, 0.0, vehicle=vehicle)
    assert math.degrees(right.r_p) == pytest.approx(SEED_TURN_RATE, rel=0.10)
    assert math.degrees(left.r_p) == pytest.approx(-SEED_TURN_RATE, rel=0.10)
    assert math.degrees(right.turn_rate) == pytest.approx(SEED_TURN_RATE, rel=0.10)
    assert right.post_stall


def test_half_asymmetric_brake_turns_about_half_as_fast_post_stall(vehicle):
    full = trim(0.24, 0.0, vehicle=vehicle)
    half = trim(0.12, 0.0, vehicle=vehicle)
    assert half.turn_rate / full.turn_rate == pytest.approx(0.5, abs=0.1)
    # (the seed has this turn post-stall; the default's stall lies just past it: README)
    # seed: the half-brake glide slope is only a little less than the full-brake one
    assert 0.0 < math.degrees(full.gamma - half.gamma) < 8.0


def test_small_asymmetric_brake_stays_pre_stall_near_the_zero_brake_glide(vehicle, glide):
    small = trim(0.05, 0.0, vehicle=vehicle)
    assert not small.post_stall
    assert math.degrees(small.gamma) == pytest.approx(math.degrees(glide.gamma), abs=3.0)
    assert small.turn_rate > 0


# ----- bad input --------------------------------------------------------------------------------

@pytest.mark.parametrize("u, word", [
    ((float("nan"), 0, 0, 0, 0, 1.2), "delta_a"),
    ((0, float("inf"), 0, 0, 0, 1.2), "delta_s"),
    ((0.3, 0, 0, 0, 0, 1.2), "delta_a"),
    ((0, -0.1, 0, 0, 0, 1.2), "delta_s"),
    ((0, 0, 0, float("nan"), 0, 1.2), "wind_e"),
    ((0, 0, 0, 0, 0, 1225.0), "rho"),
])
def test_bad_inputs_are_refused_by_name(u, word):
    with pytest.raises(ModelInputError, match=word):
        dyn.check_inputs(u)


def test_a_state_gone_non_finite_inside_a_step_is_reported_not_crashed(params, glide):
    """The hot path does not check its inputs: a NaN airspeed (alpha NaN) must still keep the
    table lookup inside the table and come out as NaN derivatives, which the integrator
    reports by name and time."""
    x = glide.state().tolist()
    x[dyn.IDX["u_c"]] = float("nan")
    d = dyn.rhs_tuple(0.0, x, (0.0, 0.0, 0.0, 0.0, 0.0, 1.2), params)
    assert any(math.isnan(v) for v in d)
    with pytest.raises(ModelInputError, match="non-finite"):
        integrate_step(x, (0.0, 0.0, 0.0, 0.0, 0.0, 1.2), params, 3.0, 0.01)


def test_bad_state_is_refused_by_name(glide):
    x = glide.state()
    x[dyn.IDX["q_b"]] = float("nan")
    with pytest.raises(ModelInputError, match="q_b"):
        dyn.check_state(x)
    x = glide.state()
    x[dyn.IDX["theta_p"]] = math.pi / 2
    with pytest.raises(ModelInputError, match="theta_p"):
        dyn.check_state(x)


def test_simulate_refuses_bad_inputs_before_stepping(params, glide):
    with pytest.raises(ModelInputError, match="delta_a"):
        simulate(glide.state(), params, 1.0, 0.01, (0.5, 0, 0, 0, 0, 1.2))
