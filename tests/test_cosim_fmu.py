"""The three FMUs (Parafoil9DOF, WindAtmosphere, NDIController) together: interfaces generated
from `models.components`, validation, the closed loop through the master against the direct
backend, the seed's qualitative results through the FMUs, FMU state, failures (the SSP export: test_ssp.py).

All FMUs come from the session fixture `built_fmus` (built once). Figures:

* glide (seed, sec. IV): the model's pre-stall trim at mu = 9 deg, glide angle 15-30 deg;
* full brake (seed Fig. 5-7): alpha_p past the stall angle, a steeper glide;
* full asymmetric brake (seed Fig. 8-10): r_p ~ +-15.66 deg/s near the ground; at 1000 m the
  lower density gives a slightly faster turn (about 16.2 deg/s): within 10 %;
* NDI yaw-rate command 15.66 deg/s (seed Fig. 13): r_p settles within 2 %;
* NDI heading tracking (seed Fig. 14): the heading follows each command within a few degrees
  once settled (about 10 s after a step with omega_psi = 2, omega_r = 5 and saturation).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from parafoil_cosim.fmus import common
from parafoil_cosim.fmus.ndi_controller import NDIController
from parafoil_cosim.fmus.parafoil9dof import Parafoil9DOF
from parafoil_cosim.fmus.wind_atmosphere import WindAtmosphere
from parafoil_cosim.models import components
from parafoil_cosim.models.dynamics import STATE_NAMES
from parafoil_cosim.orchestration.master import CoSimError, run
from parafoil_cosim.orchestration.runner import run_scenario
from parafoil_cosim.orchestration.runspec import RunSpec
from parafoil_cosim.orchestration.scenarios import load_scenario

from test_fmu_parafoil import FMI_DISCARD, FMI_ERROR, Host  # noqa: E402  (tests/ is on sys.path)

MODELS = ("Parafoil9DOF", "WindAtmosphere", "NDIController")
SLAVES = {"Parafoil9DOF": Parafoil9DOF, "WindAtmosphere": WindAtmosphere, "NDIController": NDIController}
COMPONENTS = {"Parafoil9DOF": components.ParafoilComponent, "WindAtmosphere": components.WindComponent,
              "NDIController": components.ControllerComponent}
D = math.degrees
R_TURN = 15.66          # deg/s, the seed's full-brake turn rate (its Fig. 13 command)


def fmu_dir(built_fmus) -> str:
    return str(Path(built_fmus["Parafoil9DOF"]).parent)


def fly(built_fmus, name, stop=None, backend="fmu", h=None, **overrides):
    """Run a built-in scenario (optionally shortened) through the master."""
    sc = load_scenario(name).with_overrides([f"{k}={v}" for k, v in overrides.items()], stop=stop, step=h,
                                            backend=backend, fmus=fmu_dir(built_fmus))
    return run(sc, progress=False)


def at(res, name, t):
    """The recorded value of `name` at the last sample not after t."""
    i = int(np.searchsorted(res.time, t + 1e-9)) - 1
    return res[name][i]


def fmu_errors(res):
    return [m for msgs in res.messages.values() for m in msgs if "Error" in m]


# ----- interfaces and validation --------------------------------------------------------------

@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation_is_clean(built_fmus, model):
    assert validate_fmu(str(built_fmus[model])) == []


@pytest.mark.parametrize("model", MODELS)
def test_the_interface_is_the_components_declaration(built_fmus, model):
    """Names, order, causality, type, variability, units, ranges, start values and descriptions
    of the built modelDescription are those of models.components (one source of truth)."""
    comp = COMPONENTS[model]
    assert [v.name for v in SLAVES[model].VARIABLES] == [v.name for v in comp.VARIABLES]
    md = read_model_description(str(built_fmus[model]))
    assert md.coSimulation.modelIdentifier == comp.MODEL_NAME == model
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    mv = md.modelVariables
    assert [v.name for v in mv] == [v.name for v in comp.VARIABLES]
    assert [v.valueReference for v in mv] == list(range(len(mv)))
    for v, cv in zip(mv, comp.VARIABLES):
        assert (v.causality, v.type, v.variability, v.description) == \
            (cv.causality, cv.type, cv.effective_variability, cv.description), cv.name
        if cv.type == "Real":
            assert (v.unit, v.displayUnit) == (cv.unit, cv.display_unit), cv.name
            for attr in ("min", "max"):
                want = getattr(cv, attr)
                got = getattr(v, attr)
                assert (got is None and want is None) or float(got) == want, (cv.name, attr)
        if cv.causality in ("parameter", "input"):
            got = {"Real": float, "Integer": int, "Boolean": lambda s: s == "true", "String": str}[cv.type](v.start)
            assert got == cv.start, cv.name
    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    lazy = {v.name for v in SLAVES[model].VARIABLES if v.lazy}
    for name in comp().names("output"):
        if name not in lazy:
            assert deps[name] == set(), name                    # computed in doStep: no feedthrough


def test_interface_counts(built_fmus):
    kinds = ("parameter", "input", "output")
    counts = {m: {c: len(COMPONENTS[m]().names(c)) for c in kinds} for m in MODELS}
    for m in MODELS:
        md = read_model_description(str(built_fmus[m]))
        assert {c: sum(v.causality == c for v in md.modelVariables) for c in kinds} == counts[m]
    print("FMU interfaces (parameters, inputs, outputs):", counts)
    assert counts["WindAtmosphere"] == {"parameter": 10, "input": 3, "output": 6}
    assert counts["Parafoil9DOF"]["input"] == 6 and counts["Parafoil9DOF"]["output"] == 27     # with delta_a_actual
    # the controller's measured inputs are named exactly like the plant's outputs
    plant_out = set(components.ParafoilComponent().names("output"))
    assert set(STATE_NAMES) <= set(components.ControllerComponent().names("input")) & plant_out


def test_string_and_integer_parameters_in_initialization_mode(built_fmus):
    """setString/setInteger in Initialization Mode reach the component: profile A, moderate
    turbulence with a seed give the same wind as the component stepped directly."""
    params = dict(profile="A", wind_from=math.radians(30.0), turbulence="moderate", seed=11)
    ref = components.WindComponent()
    for k, v in params.items():
        ref.set(k, v)
    ref.set("h", 300.0)
    ref.initialize(0.0)
    with Host(built_fmus["WindAtmosphere"], "w") as host:
        host.init(h=300.0, **params)
        got = [x.decode() if isinstance(x, bytes) else x for x in host.fmu.getString(host.vr("profile", "turbulence"))]
        assert got == ["A", "moderate"]
        assert host.fmu.getInteger(host.vr("seed")) == [11]
        names = ("wind_n", "wind_e", "wind_d", "rho", "T", "p")
        assert host.get(*names) == [ref.get(n) for n in names]
        for k in range(50):
            hk = 300.0 - 2.0 * k
            host.set(x_n=3.0 * k, h=hk)
            ref.values["x_n"], ref.values["h"] = 3.0 * k, hk
            host.fmu.doStep(0.01 * k, 0.01)
            ref.do_step(0.01 * k, 0.01)
            assert host.get(*names) == [ref.get(n) for n in names]
        assert not host.errors()
    assert ref.get("wind_n") != 0.0


def test_an_unknown_profile_fails_initialization_with_the_reason(built_fmus):
    with Host(built_fmus["WindAtmosphere"], "w") as host:
        with pytest.raises(FMICallException) as failed:      # exitInitializationMode reports it
            host.init(profile="hurricane")
        assert failed.value.status == FMI_ERROR
        assert any("initialization failed" in m and "hurricane" in m for m in host.errors()), host.errors()


# ----- FMU state through fmpy, each FMU --------------------------------------------------------

def _plant_trajectory(n=200):
    """Plant states of a right turn, to feed the controller (the component alone)."""
    p = components.ParafoilComponent()
    p.set("delta_a", 0.1)
    p.initialize(0.0)
    xs = [list(p.x)]
    for k in range(n):
        p.do_step(0.01 * k, 0.01)
        xs.append(list(p.x))
    return xs


_XS = None


def _controller_inputs(k):
    global _XS
    if _XS is None:
        _XS = _plant_trajectory()
    return dict(zip(STATE_NAMES, _XS[k % len(_XS)]))


CASES = {
    # model: (parameters of the flight, other parameters of a fresh instance, inputs at step k)
    "Parafoil9DOF": (dict(delta_s=0.2, h0=800.0), dict(h0=500.0),
                     lambda k: {"delta_a": 0.1 * math.sin(0.05 * k), "wind_e": 1.0}),
    "WindAtmosphere": (dict(profile="log", wind_speed=6.0, turbulence="severe", seed=3), dict(profile="calm"),
                       lambda k: {"x_n": 1.5 * k, "h": 400.0 - k}),
    "NDIController": (dict(mode=3, target_n=400.0, target_e=-200.0), dict(omega_r=3.0),
                      _controller_inputs),
}


def _drive(host, k0, n, inputs):
    vrs = [v.valueReference for v in host.md.modelVariables if v.type == "Real" and v.causality == "output"]
    rows = []
    for k in range(k0, k0 + n):
        host.set(**inputs(k))
        host.fmu.doStep(0.01 * k, 0.01)
        rows.append(host.fmu.getReal(vrs))
    return np.array(rows)


@pytest.mark.parametrize("model", MODELS)
def test_get_step_set_step_is_bit_for_bit(built_fmus, model):
    params, _other, inputs = CASES[model]
    with Host(built_fmus[model], "a") as host:
        host.init(**params)
        _drive(host, 0, 50, inputs)
        state = host.fmu.getFMUState()
        first = _drive(host, 50, 30, inputs)
        _drive(host, 80, 7, lambda k: inputs(k // 3))                # wander off
        host.fmu.setFMUState(state)
        again = _drive(host, 50, 30, inputs)
        host.fmu.freeFMUState(state)
        assert not host.errors()
    assert np.array_equal(first, again)
    assert np.ptp(first, axis=0).max() > 0                           # the outputs do move


@pytest.mark.parametrize("model", MODELS)
def test_serialized_state_restores_in_another_instance_bit_for_bit(built_fmus, model):
    """The bytes restore in a fresh instance initialized with other fixed parameters: the
    adapter rebuilds the component with the state's parameters, then sets its state
    (the plant's 18 states, the turbulence generator with its PCG64 state, the guidance)."""
    params, other, inputs = CASES[model]
    with Host(built_fmus[model], "a") as a:
        a.init(**params)
        _drive(a, 0, 40, inputs)
        state = a.fmu.getFMUState()
        data = a.fmu.serializeFMUState(state)
        a.fmu.freeFMUState(state)
        expected = _drive(a, 40, 25, inputs)
    assert bytes(data[:8]) == common.STATE_MAGIC
    with Host(built_fmus[model], "b") as b:
        b.init(**other)
        restored = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUState(restored)
        b.fmu.freeFMUState(restored)
        got = _drive(b, 40, 25, inputs)
        assert not b.errors()
    assert np.array_equal(expected, got)


def test_wind_state_carries_the_random_generator():
    """The wind's FMU state holds WindField.get_state() (PCG64 state included) and no pickle."""
    s = WindAtmosphere(instance_name="w")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in dict(profile="constant", wind_speed=5.0, turbulence="light", seed=9).items():
        s._set_one(s._VR[name], value)
    s.exit_initialization_mode()
    s.do_step(0.0, 0.01)
    snap = s._get_fmu_state()
    comp_state = snap["internal"]["component"]
    assert comp_state["field"] == json.loads(json.dumps(s.comp.field.get_state()))
    assert "PCG64" in json.dumps(comp_state)
    data = WindAtmosphere._fmu_state_to_bytes(snap)
    assert b"pickle" not in data and data[8:10] == b"\x01\x00"


# ----- the closed loop through the master ---------------------------------------------------------

def test_all_three_fmus_in_one_process_equal_the_direct_backend(built_fmus):
    """Gauss-Seidel closed loop (heading tracking, 20 s) through the FMUs and through the
    components directly: one code, so the trajectories agree to rounding (in fact exactly)."""
    fmu = fly(built_fmus, "heading-tracking", stop=20.0)
    direct = fly(built_fmus, "heading-tracking", stop=20.0, backend="direct")
    assert fmu.columns == direct.columns and fmu.stop_reason == "stop time"
    assert len(fmu.time) == 2001 and fmu.final_time == pytest.approx(20.0)
    np.testing.assert_allclose(fmu.data, direct.data, rtol=1e-12, atol=1e-12)
    assert not fmu_errors(fmu)
    # the three FMUs of one build ran one bundled copy of the model package (loaded once in
    # this process, whichever FMU came first), none of them the host's parafoil_cosim
    infos = []
    for model in ("Parafoil9DOF", "WindAtmosphere", "NDIController"):
        with zipfile.ZipFile(built_fmus[model]) as zf:
            infos.append(json.loads(zf.read("resources/build_info.json")))
    assert len({i["package"] for i in infos}) == 1 and len({i["slave_module"] for i in infos}) == 3
    for i in infos:
        component = getattr(sys.modules[i["slave_module"]], i["model_identifier"]).COMPONENT
        assert getattr(sys.modules[i["package"] + ".components"], component.__name__) is component
        assert getattr(components, component.__name__) is not component


def test_landing_in_turbulent_profile_wind_equals_the_direct_backend(built_fmus):
    """String (profile, turbulence) and Integer (mode 3, seed) parameters through the master,
    Dryden turbulence and the landing guidance: FMU and direct runs agree to rounding."""
    kw = {"wind.turbulence": "moderate", "wind.seed": 5}
    fmu = fly(built_fmus, "landing", stop=8.0, **kw)
    direct = fly(built_fmus, "landing", stop=8.0, backend="direct", **kw)
    np.testing.assert_allclose(fmu.data, direct.data, rtol=1e-12, atol=1e-12)
    assert np.ptp(fmu["wind.wind_d"]) > 0.01                          # turbulence acts
    assert np.all(fmu["controller.guidance_phase"][1:] >= 0)         # the guidance runs
    assert fmu["controller.guidance_phase"][0] == -1.0


def test_later_runs_in_a_process_instantiate_the_loaded_fmus_afresh(built_fmus, monkeypatch):
    """A process's later runs take the FMUs it has loaded (fmpy looks their FMI functions up
    once) and instantiate them afresh: run A, a different run B, then A again; the two A's are
    equal bit for bit (nothing of B's instances lives on), and only the first run created
    fmpy objects."""
    import fmpy.fmi2

    from fmpy_objects import fmpy_objects_created

    created = fmpy_objects_created(monkeypatch, fmpy.fmi2.FMU2Slave)
    a = {"wind.turbulence": "moderate", "wind.seed": 5}
    first = fly(built_fmus, "landing", stop=6.0, **a)
    assert sorted(created) == sorted(MODELS)
    other = fly(built_fmus, "landing", stop=6.0, **{"wind.turbulence": "light", "wind.seed": 9,
                                                    "parafoil.h0": 300.0})
    again = fly(built_fmus, "landing", stop=6.0, **a)
    assert len(created) == len(MODELS)
    assert not np.array_equal(other.data, first.data)
    assert np.array_equal(again.data, first.data)


def test_the_fmus_run_their_own_code_not_the_hosts(built_fmus, monkeypatch):
    def sabotage(*args, **kwargs):
        raise AssertionError("an FMU called the host's parafoil_cosim")

    for cls in (components.ParafoilComponent, components.WindComponent, components.ControllerComponent):
        monkeypatch.setattr(cls, "do_step", sabotage)
        monkeypatch.setattr(cls, "initialize", sabotage)
    res = fly(built_fmus, "turn-rate", stop=2.0)
    assert res.final_time == pytest.approx(2.0) and not fmu_errors(res)


def test_co_simulation_error_shrinks_with_the_step(built_fmus):
    """Closed loop through the FMUs at h = 0.02 and 0.01 against a reference at h = 0.0025
    (direct backend): the error of the zero-order-hold coupling is first order in h."""
    T = 20.0
    ref = fly(built_fmus, "heading-tracking", stop=T, backend="direct", h=0.0025)
    errors = {}
    for h in (0.02, 0.01):
        res = fly(built_fmus, "heading-tracking", stop=T, h=h)
        grid = np.arange(0.0, T + 1e-9, 0.02)
        e = []
        for name in ("parafoil.psi_p", "parafoil.x_n", "parafoil.y_e", "parafoil.h", "parafoil.r_p"):
            a = np.interp(grid, res.time, res[name])
            b = np.interp(grid, ref.time, ref[name])
            e.append(np.max(np.abs(a - b)))
        errors[h] = np.array(e)
    print("max |error| at h = 0.02, 0.01 (psi_p, x_n, y_e, h, r_p):", errors[0.02], errors[0.01])
    assert np.all(errors[0.01] < 0.6 * errors[0.02])
    assert errors[0.01][0] < math.radians(0.2)                       # heading within 0.2 deg


# ----- the seed's qualitative results through the FMUs ------------------------------------------

def _trim_at_1000_m(delta_a, delta_s):
    """The model's own trim at the density of 1000 m, where the scenarios start."""
    from parafoil_cosim.models.atmosphere import air_at_height
    from parafoil_cosim.models.trim import trim
    return trim(delta_a, delta_s, rho=air_at_height(1000.0).rho)


def test_glide_is_the_steady_pre_stall_trim(built_fmus):
    """Through the FMUs the glide holds the model's trim (independent solver), pre-stall and
    inside the seed's glide-angle range (Fig. 4: 15-30 deg)."""
    res = fly(built_fmus, "glide", stop=10.0)
    alpha, gamma = np.degrees(res["parafoil.alpha_p"]), np.degrees(res["parafoil.gamma"])
    tr = _trim_at_1000_m(0.0, 0.0)
    assert alpha[-1] == pytest.approx(D(tr.alpha_p), abs=0.15) and gamma[-1] == pytest.approx(D(tr.gamma), abs=0.15)
    assert not tr.post_stall and 15.0 <= gamma[-1] <= 30.0
    assert np.ptp(alpha) < 0.01 and np.ptp(gamma) < 0.05             # steady (density drifts)
    assert not fmu_errors(res)


def test_full_brake_goes_post_stall_and_steepens_the_glide(built_fmus):
    """Seed Fig. 5-7: the full brake takes the canopy past the stall into a steeper steady glide."""
    from parafoil_cosim.models.trim import stall_angle
    from parafoil_cosim.models.vehicle import default_vehicle
    res = fly(built_fmus, "full-brake", stop=20.0)
    glide = _trim_at_1000_m(0.0, 0.0)
    assert D(at(res, "parafoil.alpha_p", 4.9)) == pytest.approx(D(glide.alpha_p), abs=0.15)
    assert res["parafoil.alpha_p"][-1] > stall_angle(default_vehicle())
    assert D(res["parafoil.gamma"][-1]) > D(glide.gamma) + 3.0
    late = res.time > 15.0
    assert np.ptp(np.degrees(res["parafoil.alpha_p"][late])) < 0.5  # a new steady glide


def test_full_asymmetric_brake_turns_are_mirror_images(built_fmus):
    right = fly(built_fmus, "turn-right", stop=30.0)
    left = fly(built_fmus, "turn-left", stop=30.0)
    r_right, r_left = np.degrees(right["parafoil.r_p"]), np.degrees(left["parafoil.r_p"])
    np.testing.assert_allclose(r_left, -r_right, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(left["parafoil.y_e"], -right["parafoil.y_e"], rtol=1e-9, atol=1e-6)
    np.testing.assert_allclose(left["parafoil.h"], right["parafoil.h"], rtol=1e-12)
    steady = right.time > 20.0
    assert r_right[steady].mean() == pytest.approx(R_TURN, rel=0.10)    # 1000 m: slightly faster
    assert r_right[steady].mean() > R_TURN
    assert np.ptp(r_right[steady]) < 0.1


def test_ndi_yaw_rate_command_settles_on_the_commanded_rate(built_fmus):
    res = fly(built_fmus, "turn-rate", stop=20.0)
    r = np.degrees(res["parafoil.r_p"])
    assert abs(at(res, "parafoil.r_p", 4.9)) < 1e-9                      # before the command
    settled = res.time > 15.0                                            # after a saturated dip
    assert np.all(np.abs(r[settled] / R_TURN - 1.0) < 0.02)
    assert abs(r[-1] / R_TURN - 1.0) < 0.001
    assert not fmu_errors(res)


def _heading_errors(res, settle=10.0):
    """Heading error (deg) in the windows ending at each command change, `settle` s after it."""
    psi = np.degrees(np.unwrap(res["parafoil.psi_p"]))
    cmd = np.degrees(res["controller.psi_cmd"])
    change = np.flatnonzero(np.diff(cmd) != 0) + 1
    bounds = list(res.time[change]) + [res.time[-1] + 1e-9]
    out = []
    starts = [0.0] + list(res.time[change])
    for t0, t1 in zip(starts, bounds):
        w = (res.time >= t0 + (settle if t0 > 0 else 0.0)) & (res.time < t1)
        if w.any():
            out.append(float(np.max(np.abs(psi[w] - cmd[w]))))
    return out


def test_heading_tracking_follows_the_first_commands(built_fmus):
    res = fly(built_fmus, "heading-tracking", stop=65.0)               # 0 -> 90 -> -45 deg
    errs = _heading_errors(res)
    assert len(errs) == 3 and max(errs) < 2.0, errs
    assert res["controller.saturated"].max() == 1.0                   # large steps saturate


@pytest.mark.slow
def test_heading_tracking_whole_flight(built_fmus):
    res = fly(built_fmus, "heading-tracking")
    errs = _heading_errors(res)
    assert res.final_time == pytest.approx(150.0) and len(errs) == 5
    assert max(errs) < 2.0, errs


# ----- failures -------------------------------------------------------------------------------------

def _below_ground(built_fmus, **kw) -> RunSpec:
    """A glide from 5 m with no stop condition: the plant goes below the ground, where the wind
    unit's height input (>= 0) fails the step."""
    return RunSpec(system="default", parameters={"controller": {"mode": 0}, "parafoil": {"h0": 5.0}},
                   stop_time=3.0, step=0.01, fmus=fmu_dir(built_fmus), **kw)


def test_a_failing_unit_ends_the_run_naming_the_real_cause_and_keeps_the_partial_result(built_fmus, glide):
    """The error names the unit, the time (h0 over the trimmed glide's descent rate, within a
    step) and the FMU's own reason; of the FMU's log only errors and warnings are quoted, not its
    information messages (the instance logs "instantiated in ..." with logging on)."""
    with pytest.raises(CoSimError) as info:
        run(_below_ground(built_fmus), progress=False)
    err = info.value
    text = str(err)
    descent = glide.airspeed * math.sin(glide.gamma)
    assert err.instance == "wind" and err.time == pytest.approx(5.0 / descent, abs=0.011)
    assert text.startswith(f"wind (WindAtmosphere) failed at t = {err.time:.6g} s: fmi2DoStep returned fmi2Discard")
    assert "FMU log: [logStatusError]" in text and "input h = -" in text and "outside [0.0, " in text, text
    logged = err.partial.messages["wind"]
    assert any(m.startswith("[logAll] instantiated in") for m in logged), logged
    assert "[logAll]" not in text and "instantiated in" not in text
    assert err.partial is not None and len(err.partial.time) == round(err.time / 0.01) + 1
    assert err.partial.final_time == pytest.approx(err.time)
    assert np.all(np.isfinite(err.partial["parafoil.h"]))


def test_run_scenario_writes_the_partial_result_and_the_error(built_fmus, tmp_path):
    with pytest.raises(CoSimError):
        run_scenario(_below_ground(built_fmus, name="below-ground"), tmp_path, progress=False, plots=False)
    rows = np.loadtxt(tmp_path / "result.csv", delimiter=",", skiprows=1)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_reason"] == "error" and summary["backend"] == "fmu"
    assert "input h = -" in summary["error"] and "wind" in summary["error"]
    assert rows[-1, 0] == pytest.approx(summary["final_time"]) and rows[-1, 0] < 3.0
    assert summary["run"]["parameters"]["parafoil.h0"] == 5.0


def test_the_fmus_survive_many_loads_from_deleted_folders(built_fmus):
    """pythonfmu 0.7 executes the slave script again at each fmi2Instantiate and drops a
    reference to the module's dict each time (see fmus/common.py); hosts delete extraction
    folders. 40 load/step/free cycles per FMU, all three interleaved, in a fresh process.
    The shared library is not unloaded (no freeLibrary): dlclose of a pythonfmu binary while
    the interpreter lives on corrupted the heap at exit once in CI (README, FMUs)."""
    script = textwrap.dedent(f"""
        import shutil, gc
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave
        paths = {[str(built_fmus[m]) for m in MODELS]!r}
        for i in range(40):
            for p in paths:
                md = read_model_description(p)
                d = extract(p)
                f = FMU2Slave(guid=md.guid, unzipDirectory=d,
                              modelIdentifier=md.coSimulation.modelIdentifier, instanceName="i%d" % i)
                f.instantiate()
                f.setupExperiment(startTime=0.0)
                f.enterInitializationMode()
                if i % 13 == 0:
                    f.exitInitializationMode()
                    f.doStep(0.0, 0.01)
                f.terminate()
                f.freeInstance()
                shutil.rmtree(d)
            gc.collect()
        print("ok")
    """)
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stdout[-2000:] + r.stderr[-2000:]


def test_discarded_step_status(built_fmus):
    """A bad value set on an input comes back as fmi2Discard of the next doStep (fmpy raises)."""
    from fmpy.fmi1 import FMICallException

    with Host(built_fmus["NDIController"], "c") as host:
        host.init(mode=1)
        host.set(r_cmd=float("nan"))
        with pytest.raises(FMICallException) as exc:
            host.fmu.doStep(0.0, 0.01)
        assert exc.value.status == FMI_DISCARD
        assert any("r_cmd = nan" in m and "at t = 0.0 s" in m for m in host.errors()), host.errors()


# ----- the adapter's data flow (in process) ------------------------------------------------------------

class _Toy(components.Component):
    MODEL_NAME = "Toy"
    VARIABLES = (
        components.Var("y0", "parameter", start=1.0, unit="1", description="initial y"),
        components.Var("k", "parameter", start=2.0, unit="1", variability="tunable", description="gain"),
        components.Var("u", "input", start=0.0, unit="1", description="input"),
        components.Var("y", "output", unit="1", description="dy/dt = k u"),
    )

    def initialize(self, t0=0.0):
        self.values["y"] = self.values["y0"]
        super().initialize(t0)

    def do_step(self, t, h):
        self.values["y"] += self.values["k"] * self.values["u"] * h
        self.time = t + h


class Toy(common.ComponentAdapter):
    COMPONENT = _Toy


def test_inputs_and_tunable_parameters_are_written_through_to_the_component():
    s = Toy(instance_name="t")
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s._set_one(s._VR["y0"], 3.0)
    s.exit_initialization_mode()
    assert s.get_real([s._VR["y"]]) == [3.0]
    s.set_real([s._VR["u"], s._VR["k"]], [1.0, 10.0])                    # the fast path
    assert (s.comp.values["u"], s.comp.values["k"]) == (1.0, 10.0)
    assert s.do_step(0.0, 0.5) is True
    assert s.get_real([s._VR["y"]]) == [8.0]
    s.set_real([s._VR["y0"]], [0.0])                                      # fixed: refused
    assert s.comp.values["y0"] == 3.0 and s.do_step(0.5, 0.5) is False
    assert s.do_step(0.5, 0.0) is False                                   # h = 0
    assert any("step size" in m.msg for m in s.log_queue)
    assert s.do_step(0.5, 0.5) is True and s.get_real([s._VR["y"]]) == [13.0]



def test_one_variable_per_call_gives_what_one_batched_call_gives(built_fmus):
    """Tools such as OMSimulator set every input and read every output with a call of its own:
    the plant flown that way equals the plant flown with batched calls, derived (lazy)
    outputs included, bit for bit."""
    with Host(built_fmus["Parafoil9DOF"], "one") as one, Host(built_fmus["Parafoil9DOF"], "batched") as batch:
        one.init()
        batch.init()
        inputs = one.vr("delta_a", "delta_s", "wind_n", "rho")
        outputs = [v.valueReference for v in one.md.modelVariables if v.causality == "output"]
        for k in range(60):
            u = [0.1 * math.sin(0.1 * k), 0.2, 1.0 + 0.05 * k, 1.2]
            for vr, value in zip(inputs, u):
                one.fmu.setReal([vr], [value])
            batch.fmu.setReal(inputs, u)
            if k % 7 == 0:                          # a read between set and step as well
                assert [one.fmu.getReal([vr])[0] for vr in outputs] == batch.fmu.getReal(outputs)
            one.fmu.doStep(0.01 * k, 0.01)
            batch.fmu.doStep(0.01 * k, 0.01)
            assert [one.fmu.getReal([vr])[0] for vr in outputs] == batch.fmu.getReal(outputs)
        assert batch.get("psi_p")[0] != 0.0                                  # it turned
