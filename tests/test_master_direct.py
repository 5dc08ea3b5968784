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
from parafoil_cosim.orchestration.master import CoSimError, run
from parafoil_cosim.orchestration.runner import run_scenario
from parafoil_cosim.orchestration.runspec import RunSpec, RunSpecError, quantity
from parafoil_cosim.orchestration.scenarios import load_scenario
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
    res = run(RunSpec(system=system, backend="direct", parameters={"controller": {"mode": 0, "delta_a_open": 0.1},
                                                                   "parafoil": {"h0": 1000.0}},
                      stop_time=5.0, step=0.01), progress=False)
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
              schedules={"controller.r_cmd": [(0.0, 0.0), (0.5, 0.1)]}, stop_time=2.0, step=0.01)
    gs = run(RunSpec(system=system, **kw), progress=False)
    ja = run(RunSpec(system=sysj, **kw), progress=False)
    da_gs, da_ja = gs["controller.delta_a"], ja["controller.delta_a"]
    k = int(np.argmax(np.abs(da_gs) > 1e-9))
    assert k > 0 and abs(da_ja[k]) > 1e-9          # both compute the command at the same step
    # but the Jacobi plant reacts one step later: its yaw rate lags
    r_gs, r_ja = gs["parafoil.r_p"], ja["parafoil.r_p"]
    assert abs(r_gs[k + 1]) > 0 and abs(r_ja[k + 1]) < abs(r_gs[k + 1])
    assert abs(r_gs[-1] - r_ja[-1]) < 0.01 * abs(r_gs[-1])


def test_schedules_hold_each_points_value_from_the_first_step_at_or_after_its_time(system):
    """Two schedules whose points fall on steps and between them: the value recorded for a
    step (held over it) is that of the last point at or before the step's start time, each
    schedule on its own; 1e-12 s of rounding in a step's time does not delay a point."""
    psi = [(0.0, 0.0), (0.025, 0.1), (0.03, 0.2), (0.1, -0.3), (0.47, 0.4)]
    r = [(0.0, 0.05), (0.3, -0.05)]
    res = run(RunSpec(system=system, backend="direct", parameters={"controller": {"mode": 2}},
                      schedules={"controller.psi_cmd": psi, "controller.r_cmd": r}, stop_time=0.6, step=0.01),
              progress=False)
    starts = res.time[1:] - 0.01            # row k holds the step that starts at t_k
    for name, points in (("controller.psi_cmd", psi), ("controller.r_cmd", r)):
        expected = [max((p for p in points if p[0] <= t + 1e-9), key=lambda p: p[0])[1] for t in starts]
        assert res[name][1:].tolist() == expected, name


def _doc():
    import tomllib
    from parafoil_cosim.orchestration.system import SYSTEMS_DIR
    with open(SYSTEMS_DIR / "default.toml", "rb") as fh:
        return tomllib.load(fh)


def test_stop_condition_and_touchdown_interpolation(system, glide):
    res = run(RunSpec(system=system, backend="direct", parameters={"controller": {"mode": 0}, "parafoil": {"h0": 30.0}},
                      stop_time=60.0, step=0.01, stop_below=("parafoil.h", 9.1)), progress=False)
    assert res.stop_reason.startswith("parafoil.h below")
    td = res.touchdown
    assert td["parafoil.h"] == pytest.approx(9.1, abs=1e-9)
    descent = glide.descent_rate     # the trimmed glide (the air near the ground is sea level's)
    assert td["time"] == pytest.approx((30.0 - 9.1) / descent, rel=0.02)


def test_a_failing_unit_names_itself_and_keeps_the_partial_result(system, glide):
    """Gliding from 5 m with no stop condition, the plant goes below the ground: the wind unit,
    whose height input must be >= 0, fails in the first step whose start height is negative,
    after h0 / descent rate (the trimmed glide's, an independent computation)."""
    spec = RunSpec(system=system, backend="direct", parameters={"controller": {"mode": 0}, "parafoil": {"h0": 5.0}},
                   stop_time=5.0, step=0.01)
    with pytest.raises(CoSimError) as info:
        run(spec, progress=False)
    err = info.value
    descent = glide.airspeed * math.sin(glide.gamma)
    assert err.instance == "wind" and err.time == pytest.approx(5.0 / descent, abs=0.011)
    assert "wind (WindAtmosphere) failed at t = " in str(err) and "input h = -" in str(err)
    assert err.partial is not None and err.partial.final_time == pytest.approx(err.time)
    assert len(err.partial.time) == round(err.time / 0.01) + 1
    assert err.partial["parafoil.h"][-1] < 0.0 < err.partial["parafoil.h"][-2]


def test_bad_system_descriptions_are_refused_by_key_all_at_once():
    doc = _doc()
    with pytest.raises(SystemError_, match="coupling"):
        system_from_dict({**doc, "coupling": "newton"})
    with pytest.raises(SystemError_, match="Parafoil10DOF"):
        system_from_dict({**doc, "components": {**doc["components"], "parafoil": "Parafoil10DOF"}})
    with pytest.raises(SystemError_, match="fed twice"):
        system_from_dict({**doc, "connections": [["wind.rho", "parafoil.rho"], ["wind.T", "parafoil.rho"]]})
    with pytest.raises(SystemError_) as info:
        system_from_dict({**doc, "coupling": "newton", "order": ["wind"], "colour": "red",
                          "initial_links": [["parafoil.h", "wind.h"]]})
    text = str(info.value)
    assert text.startswith("4 problems:") and "\n" not in text
    for words in ("coupling = 'newton'", "gauss-seidel, jacobi", "order = ['wind']", "colour", "allowed:",
                  "initial link source parafoil.h is not parameter"):
        assert words in text, words


def test_scenario_values_and_overrides():
    assert quantity("90 deg", "x", "rad") == pytest.approx(math.pi / 2)
    assert quantity("15.66 deg/s", "x", "rad/s") == pytest.approx(math.radians(15.66))
    assert quantity("2 km", "x", "m") == 2000.0
    with pytest.raises(RunSpecError, match="furlong"):
        quantity("3 furlong", "x")
    with pytest.raises(RunSpecError, match="'deg' measures rad"):
        quantity("3 deg", "x", "m")
    sc = load_scenario("landing").with_overrides(["wind.profile=B", "parafoil.h0=400"])
    assert sc.parameters["wind"]["profile"] == "B" and sc.parameters["parafoil"]["h0"] == 400.0
    assert sc.overrides == ("wind.profile=B", "parafoil.h0=400")
    with pytest.raises(RunSpecError, match="no variable 'h00'"):
        load_scenario("glide").with_overrides(["parafoil.h00=3"])
    with pytest.raises(RunSpecError, match=r"within \[0.0, "):
        load_scenario("glide").with_overrides(["parafoil.h0=-5"])
    with pytest.raises(RunSpecError, match="built-in"):
        load_scenario("nope")
    with pytest.raises(RunSpecError, match="must be one of calm, constant, log, A, B, C, D, table"):
        load_scenario("landing").with_overrides(["wind.profile=E"])
    assert load_scenario("landing").with_overrides(["wind.profile=b"]).parameters["wind"]["profile"] == "b"


def test_run_scenario_writes_result_summary_and_plot(tmp_path):
    sc = load_scenario("glide").with_overrides(stop=3.0, backend="direct")
    s = run_scenario(sc, tmp_path, progress=False)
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
        RunSpec(system=system, backend="direct", stop_time=1.0, step=-0.01)


def test_output_interval_samples_the_result_without_changing_the_flight(system):
    """Reading the unconnected outputs only every 0.1 s changes what is recorded, not the
    co-simulation: the sampled rows equal the full-rate rows at the same times, and the
    touchdown (interpolated in the last step) is the same."""
    kw = dict(backend="direct", parameters={"controller": {"mode": 2}, "parafoil": {"h0": 60.0}},
              schedules={"controller.psi_cmd": [(0.0, 0.0), (2.0, 0.5)]}, stop_time=30.0, step=0.01,
              stop_below=("parafoil.h", 9.1))
    full = run(RunSpec(system=system, **kw), progress=False)
    samp = run(RunSpec(system=system, output_interval=0.1, **kw), progress=False)
    assert len(samp.time) < len(full.time) / 9
    idx = np.searchsorted(full.time, samp.time)
    np.testing.assert_allclose(samp.time, full.time[idx], atol=1e-12)
    np.testing.assert_allclose(samp.data, full.data[idx], rtol=0, atol=1e-12)
    for key in ("time", "parafoil.x_n", "parafoil.y_e", "parafoil.psi_p"):
        assert samp.touchdown[key] == pytest.approx(full.touchdown[key], abs=1e-9)
    with pytest.raises(ModelInputError, match="multiple"):
        RunSpec(system=system, backend="direct", stop_time=1.0, step=0.01, output_interval=0.015)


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
