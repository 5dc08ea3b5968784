"""The payload's yaw about its link: the seed's free joint and the riser-twist variant.

On the seed's free joint nothing exerts a moment about the payload's own yaw axis (its
inertia is isotropic, its CG on the link, its drag at the CG): its yaw rate r_b is
conserved, so in a turn it does not turn with the canopy. The link's azimuth turns at the
turn rate Omega, i.e. about the link (tilted beta from the vertical) at Omega cos beta; the
payload, not spinning, turns back against it at that rate, so its tilt shows alternately as
bank and pitch with the period 2 pi / (Omega cos beta). With the riser-twist vehicle (a yaw
spring and damper at the joint) the payload follows the canopy: its relative heading is
bounded by the energy of a rate step and settles on the trim's static twist, which is the
yaw moment the payload needs in the steady turn divided by the stiffness.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from parafoil_cosim.models import dynamics as dyn
from parafoil_cosim.models.trim import trim
from parafoil_cosim.models.vehicle import DATA_DIR, default_vehicle, load_vehicle
from parafoil_cosim.orchestration.master import CoSimulation
from parafoil_cosim.orchestration.runner import free_joint
from parafoil_cosim.orchestration.scenarios import load_scenario
from oracles import dcm

ROOT = Path(__file__).resolve().parents[1]
RISER_TWIST = DATA_DIR / "toglia135-riser-twist.toml"
BRAKE_AT = 5.0            # both turn scenarios pull the brake at 5 s
SETTLED = 35.0            # s: the turn entry's transients are gone (slowest mode about -0.5 1/s)


def heading_rate(phi, theta, q, r):
    """psi_dot of 3-2-1 Euler angles."""
    return (q * np.sin(phi) + r * np.cos(phi)) / np.cos(theta)


def _isotropic_on_the_link(v) -> bool:
    I = np.array(v.I_b)
    return (np.allclose(I, I[0, 0] * np.eye(3), rtol=0, atol=1e-12 * I[0, 0])
            and v.r_cb[0] == 0.0 and v.r_cb[1] == 0.0)


@pytest.fixture(scope="module")
def riser():
    return load_vehicle(RISER_TWIST)


class Flight:
    """A scenario flown with the direct backend, with the plant's and the controller's
    model parameters as initialized."""

    def __init__(self, name: str, stop: float):
        sim = CoSimulation(load_scenario(name).with_overrides(stop=stop, backend="direct"), progress=False)
        sim.load()
        sim.instantiate()
        sim.initialize()
        self.plant_params = sim.units["parafoil"].comp.params
        self.onboard = sim.units["controller"].comp.ctrl
        sim.step()
        self.res = res = sim.finish()
        self.t = res.time
        g = {n: res[f"parafoil.{n}"] for n in dyn.STATE_NAMES}
        self.x = g
        self.psi_p, self.psi_b = np.unwrap(g["psi_p"]), np.unwrap(g["psi_b"])
        self.psi_p_dot = heading_rate(g["phi_p"], g["theta_p"], g["q_p"], g["r_p"])
        self.psi_b_dot = heading_rate(g["phi_b"], g["theta_b"], g["q_b"], g["r_b"])
        self.rho_end = float(res["wind.rho"][self.t >= self.t[-1] - 5.0].mean())


@pytest.fixture(scope="module")
def free_flight():
    return Flight("turn-right", 100.0)


@pytest.fixture(scope="module")
def riser_flight():
    return Flight("turn-riser-twist", 60.0)


# ----- the variant and its scenario ------------------------------------------------------------

def test_the_riser_twist_file_is_the_default_with_the_joint_spring_written_by_the_tool(tmp_path):
    """The variant is what tools/write_vehicle.py writes from the current default vehicle (run
    it after the default changes), and differs from the default only in its joint."""
    spec = importlib.util.spec_from_file_location("write_vehicle", ROOT / "tools" / "write_vehicle.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    fresh = tmp_path / "riser.toml"
    mod.write_riser_twist(out=fresh)
    assert RISER_TWIST.read_text() == fresh.read_text(), "stale: run python tools/write_vehicle.py"
    v, d = load_vehicle(RISER_TWIST), default_vehicle()
    assert (v.K_yaw, v.C_yaw) == (mod.RISER_TWIST["yaw_stiffness"][0], mod.RISER_TWIST["yaw_damping"][0])
    assert dataclasses.replace(v, name=d.name, K_yaw=d.K_yaw, C_yaw=d.C_yaw) == d


def test_the_scenario_is_turn_right_with_the_riser_twist_vehicle_for_plant_and_onboard_model():
    """Only the two vehicle files differ from turn-right; they resolve, relative to the scenario's
    folder, to the package's own data file (installed beside the scenarios)."""
    rt, tr = load_scenario("turn-riser-twist"), load_scenario("turn-right")
    assert Path(rt.parameters["parafoil"]["vehicle_file"]).samefile(RISER_TWIST)
    assert Path(rt.parameters["controller"]["onboard_vehicle_file"]).samefile(RISER_TWIST)
    strip = {i: {k: v for k, v in p.items() if not k.endswith("vehicle_file")} for i, p in rt.parameters.items()}
    assert strip == {i: dict(p) for i, p in tr.parameters.items()}
    assert (rt.schedules, rt.stop_time, rt.step, rt.stop_below) == (tr.schedules, tr.stop_time, tr.step,
                                                                     tr.stop_below)
    assert free_joint(tr) and not free_joint(rt)


# ----- the free joint (seed) --------------------------------------------------------------------

def test_free_joint_conserves_the_payload_yaw_rate_while_the_canopy_winds_up(free_flight):
    v = default_vehicle()
    assert v.K_yaw == 0.0 and v.C_yaw == 0.0, "turn-right flies the default vehicle: a free joint"
    assert _isotropic_on_the_link(v), "the conservation law needs an isotropic payload with its CG on the link"
    f = free_flight
    r_b = f.x["r_b"]
    assert np.max(np.abs(r_b - r_b[0])) < 1e-9
    wind_p = math.degrees(f.psi_p[-1] - f.psi_p[0])
    span_b = math.degrees(np.ptp(f.psi_b))
    assert wind_p > 2 * 360.0                 # the canopy turns several times ...
    assert span_b < 0.1 * wind_p              # ... the payload's heading stays near its start


def test_free_payload_bank_swings_with_the_coning_period_of_its_link(free_flight):
    """phi_b oscillates with period 2 pi / (Omega cos beta): Omega the canopy's heading rate,
    beta the payload's tilt from the vertical (arccos(cos phi_b cos theta_b))."""
    f = free_flight
    m = f.t >= BRAKE_AT + 15.0
    t, phi = f.t[m], f.x["phi_b"][m]
    x = phi - phi.mean()
    i = np.flatnonzero((x[:-1] < 0.0) & (x[1:] >= 0.0))
    up = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    assert len(up) >= 3
    tilt = np.arccos(np.cos(f.x["phi_b"]) * np.cos(f.x["theta_b"]))
    for a, b in zip(up[:-1], up[1:]):
        w = (f.t >= a) & (f.t < b)
        omega, beta = f.psi_p_dot[w].mean(), tilt[w].mean()
        assert b - a == pytest.approx(2.0 * math.pi / (omega * math.cos(beta)), rel=5e-3)
        assert b - a > 2.0 * math.pi / omega          # longer than the turn period
    assert np.ptp(phi) > 2.0 * math.radians(5.0)      # a swing, not a wobble


# ----- the riser-twist variant ---------------------------------------------------------------

def test_riser_twist_payload_follows_the_canopy(riser_flight, riser):
    """|psi_b - psi_p| stays below the deflection that takes up the relative spin's energy
    (Omega_max sqrt(I_zz / K)), then settles on the trim's static twist; the payload's heading
    rate converges to the canopy's and r_b to the trim's."""
    f = riser_flight
    assert f.plant_params.vehicle.K_yaw == riser.K_yaw > 0.0
    dpsi = f.psi_b - f.psi_p
    bound = np.max(np.abs(f.psi_p_dot)) * math.sqrt(riser.I_b[2][2] / riser.K_yaw)
    assert np.max(np.abs(dpsi)) < bound
    assert np.max(np.abs(dpsi)) > 0.1 * bound             # the spring did turn the payload
    assert math.degrees(f.psi_p[-1] - f.psi_p[0]) > 360.0
    tr = trim(0.24, 0.0, vehicle=riser, rho=f.rho_end)
    m = f.t >= SETTLED
    assert np.max(np.abs(dpsi[m] - tr.z[4])) < math.radians(0.05)
    assert np.max(np.abs(f.psi_b_dot[m] - f.psi_p_dot[m])) < math.radians(1e-3)
    tail = f.t >= f.t[-1] - 5.0
    assert float(f.x["r_b"][tail].mean()) == pytest.approx(tr.z[10], abs=math.radians(0.05))


def test_the_onboard_model_sees_the_plants_joint(riser_flight):
    """The NDI's yaw-acceleration model of turn-riser-twist has the plant's joint: at a twisted
    state with a relative yaw rate its r_p_dot at delta_a = 0 is the plant's."""
    f = riser_flight
    ctrl = f.onboard
    assert (ctrl.vehicle.K_yaw, ctrl.vehicle.C_yaw) == (f.plant_params.vehicle.K_yaw, f.plant_params.vehicle.C_yaw)
    x = [float(f.x[n][-1]) for n in dyn.STATE_NAMES]
    x[dyn.IDX["psi_b"]] += 0.3
    x[dyn.IDX["r_b"]] += 0.2
    u = [0.0, 0.0, 0.0, 0.0, 0.0, 1.1]
    ya = dyn.yaw_acceleration_affine(x, u, ctrl.params)
    plant = dyn.rhs(0.0, x, u, f.plant_params)[dyn.IDX["r_p"]]
    free = dyn.rhs(0.0, x, u, dyn.model_params(dataclasses.replace(f.plant_params.vehicle, K_yaw=0.0, C_yaw=0.0)))
    assert ya.r0 == pytest.approx(plant, rel=1e-12, abs=1e-12)
    assert abs(plant - free[dyn.IDX["r_p"]]) > 1e-3          # the joint matters at this state


def _static_twist(tr, v) -> tuple[float, float]:
    """(-tau / K, residual): the joint yaw moment tau the payload needs in the steady turn, from
    its moment balance about its CG, w x I w = r_cb x (T_b F_c) + tau T_b e3 (the link force
    of the canopy on the payload is -F_c, acting at C = CG - r_cb; drag acts at the CG)."""
    x = tr.state_list()
    Tb = dcm(*x[6:9])
    w = np.array(x[12:15])
    I = np.array(v.I_b)
    a = Tb[:, 2]
    rhs = np.cross(w, I @ w) - np.cross(np.array(v.r_cb), Tb @ tr.joint_force)
    tau = float(a @ rhs / (a @ a))
    return -tau / v.K_yaw, float(np.max(np.abs(rhs - tau * a)))


@pytest.mark.parametrize("payload", ["as_is", "anisotropic"])
def test_riser_twist_turn_trim_turns_both_bodies_together_at_the_static_twist(riser, payload):
    """The trim is regular (no neutral mode: the spring holds the payload's heading), both
    bodies rotate about the vertical at the turn rate (no relative spin; r_b is the turn rate's
    component on the payload's yaw axis, not r_p), and dpsi is the static twist. An anisotropic
    payload needs a yaw moment in the turn, so its static twist is not zero."""
    v = riser if payload == "as_is" else dataclasses.replace(riser, I_b=((4.0, 0.0, 0.0), (0.0, 8.0, 0.0),
                                                                          (0.0, 0.0, 5.625)))
    tr = trim(0.24, 0.0, vehicle=v)
    assert tr.stable and len(tr.neutral_eigenvalues_tuple) == 0 and len(tr.eigenvalues_tuple) == 14
    assert min(abs(e) for e in tr.eigenvalues_tuple) > 1e-3
    x = tr.state_list()
    Om = tr.turn_rate
    assert abs(Om) > math.radians(5.0)
    for angles, rates in ((x[3:6], x[9:12]), (x[6:9], x[12:15])):
        np.testing.assert_allclose(dcm(*angles).T @ np.array(rates), [0.0, 0.0, Om], atol=1e-10)
    d = dyn.rhs(0.0, x, (0.24, 0.0, 0.0, 0.0, 0.0, tr.rho), dyn.model_params(v))
    assert d[dyn.IDX["psi_b"]] == pytest.approx(d[dyn.IDX["psi_p"]], abs=1e-12)
    twist, residual = _static_twist(tr, v)
    assert residual < 1e-8
    assert tr.z[4] == pytest.approx(twist, abs=1e-10)
    if payload == "anisotropic":
        assert abs(twist) > 1e-5
    else:
        assert _isotropic_on_the_link(v) and abs(twist) < 1e-10


def test_the_free_joint_turn_trim_has_the_payload_spin_as_neutral_modes(riser):
    tr = trim(0.24, 0.0, vehicle=dataclasses.replace(riser, K_yaw=0.0, C_yaw=0.0))
    assert len(tr.neutral_eigenvalues_tuple) == 2 and len(tr.eigenvalues_tuple) == 12


def test_the_joint_moment_is_equal_and_opposite_about_the_vertical(riser):
    """The spring/damper adds tau e3 to the payload's rotational equations and -tau e3 to the
    canopy's (NED), tau = -K wrap(psi_b - psi_p) - C (psi_b_dot - psi_p_dot), and nothing else:
    the system's angular momentum changes only through the external moments."""
    free = dataclasses.replace(riser, K_yaw=0.0, C_yaw=0.0)
    x = [0.0, 0.0, 800.0, 0.15, -0.3, 1.0, -0.1, 0.05, 1.0 + 0.4 + 2 * math.pi,
         0.05, -0.1, 0.3, 0.2, 0.1, -0.6, 10.0, 2.0, 5.0]
    u = (0.1, 0.2, 1.0, -1.0, 0.0, 1.1)
    A1, B1 = dyn.system_matrices(x, u, dyn.model_params(riser))
    A0, B0 = dyn.system_matrices(x, u, dyn.model_params(free))
    np.testing.assert_array_equal(A1, A0)
    np.testing.assert_allclose(B1[:6], B0[:6], rtol=0, atol=1e-12)
    Tp, Tb = dcm(*x[3:6]), dcm(*x[6:9])
    rate = heading_rate(x[6], x[7], x[13], x[14]) - heading_rate(x[3], x[4], x[10], x[11])
    tau = -riser.K_yaw * 0.4 - riser.C_yaw * rate
    np.testing.assert_allclose(Tb.T @ (B1[6:9] - B0[6:9]), [0.0, 0.0, tau], atol=1e-10)
    np.testing.assert_allclose(Tp.T @ (B1[9:12] - B0[9:12]), [0.0, 0.0, -tau], atol=1e-10)


# ----- the linear analysis ---------------------------------------------------------------------

def test_the_linear_analysis_of_the_riser_twist_vehicle_has_no_payload_spin_mode(riser):
    """With the joint spring dpsi is solved for at the operating points (no equation dropped),
    and the structural modes are only the position and heading of C; the loops pass."""
    from parafoil_cosim.orchestration.linear import HF, Analysis, LinearConfig
    a = Analysis(LinearConfig(vehicle=riser))
    assert a.drop is None
    assert a.ctrl.vehicle.K_yaw == riser.K_yaw
    for which, tr in (("yaw_rate", a.glide), ("turn", a.turn)):
        assert a.ops[which].x_op[HF["dpsi"]] == pytest.approx(tr.z[4], abs=1e-9)
        z = a.zero_dynamics(which)
        assert z["structural"]["states"] == ["x_n", "y_e", "h", "psi_p"]
        assert z["stable"]
    assert a.inner_report()["ok"] and a.outer_report()["ok"]
