"""The master with the direct backend: coupling, schedules, stop conditions, failures, files."""

import json
import math

import numpy as np
import pytest

from parafoil_cosim.models.dynamics import model_params
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.integrators import simulate
from parafoil_cosim.models.trim import trim
from parafoil_cosim.models.vehicle import default_vehicle
from parafoil_cosim.orchestration.master import CoSimError, StopWhen, run
from parafoil_cosim.orchestration.runner import run_scenario
from parafoil_cosim.orchestration.scenarios import ScenarioError, load_scenario, parse_value
from parafoil_cosim.orchestration.system import SystemError_, load_system, system_from_dict


@pytest.fixture(scope="module")
def system():
    return load_system("default")


def test_default_system_connects_by_name(system):
    conns = set(system.connections)
    assert ("controller.delta_a", "parafoil.delta_a") in conns
    assert ("parafoil.h", "wind.h") in conns
    assert ("wind.rho", "parafoil.rho") in conns
    assert ("parafoil.r_p", "controller.r_p") in conns
    assert ("wind.wind_n", "controller.wind_n") in conns
    # every plant input except the symmetric brake is fed
    fed = system.inputs_fed()
    assert {f"parafoil.{v}" for v in ("delta_a", "wind_n", "wind_e", "wind_d", "rho")} <= fed
    assert "parafoil.delta_s" not in fed


def test_open_loop_master_run_equals_the_model_alone(system):
    """In calm air the co-simulated plant is the same RK4 integration as the model alone, so
    the trajectories agree to rounding once the model is given the density sequence the wind
    unit produced (Gauss-Seidel: in step k the plant uses the wind's output of that step,
    the density at its height at t_k)."""
    res = run(system, backend="direct", parameters={"controller": {"mode": 0, "delta_a_open": 0.1},
                                                    "parafoil": {"h0": 1000.0}},
              t_stop=5.0, h=0.01, progress=False)
    rho = res["wind.rho"]
    v = default_vehicle()
    params = model_params(v)
    x0 = trim(0.1, 0.0, vehicle=v, rho=float(rho[0])).state(0, 0, 1000.0, 0.0)
    rhos = iter(rho[1:])
    t, X = simulate(x0, params, 5.0, 0.01, lambda t, x: (0.1, 0.0, 0.0, 0.0, 0.0, next(rhos)))
    np.testing.assert_allclose(res["parafoil.h"], X[:, 2], atol=1e-9)
    np.testing.assert_allclose(res["parafoil.psi_p"], X[:, 5], atol=1e-12)


def test_jacobi_delays_the_command_by_one_step(system):
    """Under Jacobi coupling the plant sees the controller's output of the previous step."""
    sysj = system_from_dict({**_doc(), "coupling": "jacobi"})
    kw = dict(backend="direct", parameters={"controller": {"mode": 1}},
              schedules={"controller.r_cmd": [(0.0, 0.0), (0.5, 0.1)]}, t_stop=2.0, h=0.01, progress=False)
    gs = run(system, **kw)
    ja = run(sysj, **kw)
    da_gs, da_ja = gs["controller.delta_a"], ja["controller.delta_a"]
    k = int(np.argmax(np.abs(da_gs) > 1e-9))
    assert k > 0 and abs(da_ja[k]) > 1e-9          # both compute the command at the same step
    # but the Jacobi plant reacts one step later: its yaw rate lags
    r_gs, r_ja = gs["parafoil.r_p"], ja["parafoil.r_p"]
    assert abs(r_gs[k + 1]) > 0 and abs(r_ja[k + 1]) < abs(r_gs[k + 1])
    assert abs(r_gs[-1] - r_ja[-1]) < 0.01 * abs(r_gs[-1])


def _doc():
    import tomllib
    from parafoil_cosim.orchestration.system import SYSTEMS_DIR
    with open(SYSTEMS_DIR / "default.toml", "rb") as fh:
        return tomllib.load(fh)


def test_stop_condition_and_touchdown_interpolation(system):
    res = run(system, backend="direct", parameters={"controller": {"mode": 0}, "parafoil": {"h0": 30.0}},
              t_stop=60.0, h=0.01, stop_when=StopWhen("parafoil.h", 9.1), progress=False)
    assert res.stop_reason.startswith("parafoil.h below")
    td = res.touchdown
    assert td["parafoil.h"] == pytest.approx(9.1, abs=1e-9)
    descent = 4.39   # m/s, the trimmed glide
    assert td["time"] == pytest.approx((30.0 - 9.1) / descent, rel=0.02)


def test_a_failing_unit_names_itself_and_keeps_the_partial_result(system):
    with pytest.raises(CoSimError) as info:
        run(system, backend="direct", parameters={"controller": {"mode": 2}},
            schedules={"controller.psi_cmd": [(0.0, 0.0), (1.0, float("nan"))]},
            t_stop=5.0, h=0.01, progress=False)
    err = info.value
    assert err.instance == "controller" and err.time == pytest.approx(1.0)
    assert "psi_cmd" in str(err) and "controller (NDIController)" in str(err)
    assert err.partial is not None and err.partial.final_time == pytest.approx(1.0)
    assert len(err.partial.time) == 101


def test_bad_system_descriptions_are_refused_by_key():
    doc = _doc()
    with pytest.raises(SystemError_, match="coupling"):
        system_from_dict({**doc, "coupling": "newton"})
    with pytest.raises(SystemError_, match="Parafoil10DOF"):
        system_from_dict({**doc, "components": {**doc["components"], "parafoil": "Parafoil10DOF"}})
    with pytest.raises(SystemError_, match="fed twice"):
        system_from_dict({**doc, "connections": [["wind.rho", "parafoil.rho"], ["wind.T", "parafoil.rho"]]})


def test_scenario_values_and_overrides():
    assert parse_value("90 deg", "x") == pytest.approx(math.pi / 2)
    assert parse_value("15.66 deg/s", "x") == pytest.approx(math.radians(15.66))
    with pytest.raises(ScenarioError, match="furlong"):
        parse_value("3 furlong", "x")
    sc = load_scenario("landing").with_overrides(["wind.profile=B", "parafoil.h0=400"])
    assert sc.parameters["wind"]["profile"] == "B" and sc.parameters["parafoil"]["h0"] == 400.0
    with pytest.raises(ScenarioError, match="no variable 'h00'"):
        load_scenario("glide").with_overrides(["parafoil.h00=3"])
    with pytest.raises(ScenarioError, match=r"within \[0.0, 30000.0\]"):
        load_scenario("glide").with_overrides(["parafoil.h0=-5"])
    with pytest.raises(ScenarioError, match="built-in"):
        load_scenario("nope")
    with pytest.raises(ScenarioError, match="must be one of calm, constant, log, A, B, C, D, table"):
        load_scenario("landing").with_overrides(["wind.profile=E"])
    assert load_scenario("landing").with_overrides(["wind.profile=b"]).parameters["wind"]["profile"] == "b"


def test_run_scenario_writes_result_summary_and_plot(tmp_path):
    sc = load_scenario("glide").with_overrides(stop=3.0)
    s = run_scenario(sc, tmp_path, backend="direct", progress=False)
    header = (tmp_path / "result.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "time" and "parafoil.h" in header and "controller.delta_a" in header
    data = np.loadtxt(tmp_path / "result.csv", delimiter=",", skiprows=1)
    assert data.shape[0] == 301
    summary = json.loads((tmp_path / "summary.json").read_text())
    for key in ("scenario", "step", "stop_reason", "final_time", "touchdown", "wall_time_s"):
        assert key in summary
    assert summary["final_time"] == pytest.approx(3.0)
    assert (tmp_path / "flight.png").stat().st_size > 10000
    assert s["scenario"] == "glide"


def test_bad_step_is_refused(system):
    with pytest.raises(ModelInputError, match="step"):
        run(system, backend="direct", t_stop=1.0, h=-0.01, progress=False)


def test_output_interval_samples_the_result_without_changing_the_flight(system):
    """Reading the unconnected outputs only every 0.1 s changes what is recorded, not the
    co-simulation: the sampled rows equal the full-rate rows at the same times, and the
    touchdown (interpolated in the last step) is the same."""
    kw = dict(backend="direct", parameters={"controller": {"mode": 2}, "parafoil": {"h0": 60.0}},
              schedules={"controller.psi_cmd": [(0.0, 0.0), (2.0, 0.5)]}, t_stop=30.0, h=0.01,
              stop_when=StopWhen("parafoil.h", 9.1), progress=False)
    full = run(system, **kw)
    samp = run(system, output_interval=0.1, **kw)
    assert len(samp.time) < len(full.time) / 9
    idx = np.searchsorted(full.time, samp.time)
    np.testing.assert_allclose(samp.time, full.time[idx], atol=1e-12)
    np.testing.assert_allclose(samp.data, full.data[idx], rtol=0, atol=1e-12)
    for key in ("time", "parafoil.x_n", "parafoil.y_e", "parafoil.psi_p"):
        assert samp.touchdown[key] == pytest.approx(full.touchdown[key], abs=1e-9)
    with pytest.raises(ModelInputError, match="multiple"):
        run(system, backend="direct", t_stop=1.0, h=0.01, output_interval=0.015, progress=False)


def test_a_refused_component_state_changes_nothing():
    """set_state checks the whole state (values and the turbulence generator) before it changes
    anything: a corrupted generator state leaves the component exactly as it was."""
    import copy
    from parafoil_cosim.models.components import WindComponent
    w = WindComponent()
    w.set("profile", "A")
    w.set("turbulence", "light")
    w.initialize(0.0)
    w.do_step(0.0, 0.01)
    before = copy.deepcopy(w.get_state())
    other = copy.deepcopy(before)
    other["time"] = 5.0
    other["values"]["wind_n"] = 99.0
    other["field"]["turbulence"]["zeta"] = ["not a number"] * 5
    with pytest.raises(ModelInputError):
        w.set_state(other)
    assert w.get_state() == before
