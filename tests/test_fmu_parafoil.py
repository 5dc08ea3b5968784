"""Parafoil9DOF.fmu and the adapter infrastructure (fmus/common.py, fmus/build.py).

Layers: adapter tests call the slave class from the source tree directly; integration
tests use the FMU built once per session (`built_fmus`) through fmpy, as a master would.
The slave is a `common.ComponentAdapter` over `models.components.ParafoilComponent`: the
interface is the component's, the physics (trim, input checks, RK4, derived outputs) too.
Expected glide figures: the model's own trimmed glide at the FMU's default density (sea
level), computed here with `models.trim`; exactness figures: the FMU must reproduce the
model's own `trim` + `integrate_step` to the last bit (it holds no physics).
"""

from __future__ import annotations

import json
import math
import random
import re
import shutil
import struct
import subprocess
import sys
import zipfile
from ctypes import byref
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description, simulate_fmu
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from parafoil_cosim.fmus import build as fmu_build
from parafoil_cosim.fmus import common
from parafoil_cosim.fmus.parafoil9dof import Parafoil9DOF
from parafoil_cosim.models import components, dynamics, integrators, trim as trim_mod
from parafoil_cosim.models.vehicle import DEFAULT_VEHICLE_FILE, default_vehicle

MU9 = math.radians(9.0)
DERIVED = ("alpha_p", "beta_p", "V_a", "gamma", "ground_speed", "F_c_n", "F_c_e", "F_c_d")
PARAMETERS = ("mu", "x0_n", "y0_e", "h0", "psi0", "start_trimmed", "V0", "n_substeps", "vehicle_file")
BRAKE = ("brake_time_constant", "brake_rate_max", "brake_dead_band", "delta_a_actual")   # declared last
FMI_DISCARD = 2
FMI_ERROR = 3


# ----- helpers -----------------------------------------------------------------------------

class Host:
    """An fmpy FMU2Slave instance with logging on, a capturing logger and access by name."""

    def __init__(self, fmu_path, instance="p"):
        self.md = read_model_description(str(fmu_path))
        self.unzip = extract(str(fmu_path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.messages: list[tuple[int, str, str]] = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        from fmpy import calloc, free
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        from fmpy.logging import addLoggerProxy
        addLoggerProxy(byref(cb))
        self._callbacks = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzip,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)

    def _log(self, env, instance, status, category, message):
        self.messages.append((status, (category or b"").decode(), message.decode()))

    def vr(self, *names):
        return [self.vars[n].valueReference for n in names]

    def set(self, **values):
        for name, value in values.items():
            kind = self.vars[name].type
            setter = {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger,
                      "Boolean": self.fmu.setBoolean, "String": self.fmu.setString}[kind]
            setter(self.vr(name), [value])

    def get(self, *names):
        return self.fmu.getReal(self.vr(*names))

    def init(self, start_time=0.0, **values):
        self.fmu.setupExperiment(startTime=start_time)
        self.fmu.enterInitializationMode()
        self.set(**values)
        self.fmu.exitInitializationMode()
        return self

    def errors(self):
        return [m for s, _c, m in self.messages if s >= FMI_ERROR]

    def close(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
            shutil.rmtree(self.unzip, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run(host, n, h=0.01, t0=0.0, names=dynamics.STATE_NAMES + DERIVED):
    """n steps; returns the outputs after each step (batched getReal), shape (n, len(names))."""
    vrs = host.vr(*names)
    rows = []
    for k in range(n):
        host.fmu.doStep(t0 + k * h, h)
        rows.append(host.fmu.getReal(vrs))
    return np.array(rows)


def direct_flight(n, h=0.01, u=(0.0, 0.0, 0.0, 0.0, 0.0, 1.225), mu=MU9, n_sub=1):
    """The same flight with the model alone: trim, then integrate_step."""
    v = default_vehicle().with_rigging(mu)
    params = dynamics.model_params(v)
    x = trim_mod.trim(u[0], u[1], vehicle=v, rho=u[5]).state(0.0, 0.0, 1000.0, 0.0).tolist()
    rows = []
    for k in range(n):
        x = integrators.integrate_step(x, list(u), params, k * h, h, n_sub)
        rows.append(x)
    return np.array(rows)


@pytest.fixture(scope="module")
def fmu(built_fmus):
    return built_fmus["Parafoil9DOF"]


@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    """A resources folder as the FMU has it, for driving the slave class directly."""
    d = tmp_path_factory.mktemp("resources")
    (d / "vehicle.json").write_bytes(fmu_build.vehicle_json())
    return d


def direct_slave(resources, **values):
    s = Parafoil9DOF(instance_name="direct", resources=str(resources))
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in values.items():
        s._set_one(s._VR[name], value)
    s.exit_initialization_mode()
    return s


# ----- adapter: declarations ---------------------------------------------------------------

def test_interface_is_generated_from_the_component():
    """The FMU's variables are ParafoilComponent.VARIABLES, in order, with their attributes."""
    names = [v.name for v in Parafoil9DOF.VARIABLES]
    assert names == [v.name for v in components.ParafoilComponent.VARIABLES]
    assert names == list(PARAMETERS + dynamics.INPUT_NAMES + dynamics.STATE_NAMES + DERIVED + BRAKE)
    spec = {v.name: v for v in Parafoil9DOF.VARIABLES}
    for cv in components.ParafoilComponent.VARIABLES:
        v = spec[cv.name]
        assert (v.causality, v.type, v.description, v.min, v.max) == \
            (cv.causality, cv.type, cv.description, cv.min, cv.max), cv.name
        assert v.variability == cv.effective_variability
        if cv.type == "Real":
            assert (v.unit, v.display_unit) == (cv.unit, cv.display_unit), cv.name
        if cv.causality != "output":
            assert v.start == cv.start and type(v.start) is type(cv.start), cv.name
    for name, unit, desc in zip(dynamics.STATE_NAMES, dynamics.STATE_UNITS, dynamics.STATE_DESCRIPTIONS):
        assert (spec[name].unit, spec[name].description, spec[name].causality) == (unit, desc, "output")
        assert spec[name].depends_on == () and not spec[name].lazy      # computed in doStep only
    for name, unit in zip(dynamics.INPUT_NAMES, dynamics.INPUT_UNITS):
        assert (spec[name].unit, spec[name].causality) == (unit, "input")
    assert all(spec[n].lazy for n in DERIVED)
    assert spec["delta_a_actual"].depends_on == () and not spec["delta_a_actual"].lazy
    assert (spec["delta_a"].min, spec["delta_a"].max) == (-dynamics.DELTA_A_MAX, dynamics.DELTA_A_MAX)


def test_declaration_errors_are_caught_when_the_class_is_defined():
    with pytest.raises(ValueError, match="needs a unit"):
        class _NoUnit(common.AdapterBase):   # noqa: F841
            VARIABLES = (common.Var("y", "Real", "output", "continuous", "an output"),)
    with pytest.raises(ValueError, match="not an input"):
        class _BadDep(common.AdapterBase):   # noqa: F841
            VARIABLES = (common.Var("y", "Real", "output", "continuous", "an output", unit="1",
                                    depends_on=("nope",)),)
    with pytest.raises(ValueError, match="unknown variables"):
        common.component_variables(components.ParafoilComponent, {"no_such": {"lazy": True}})
    with pytest.raises(ValueError, match="unknown FMI metadata"):
        common.component_variables(components.ParafoilComponent, {"h": {"lazzy": True}})
    with pytest.raises(ValueError, match="named like the component"):
        class Plant(common.ComponentAdapter):   # noqa: F841
            COMPONENT = components.ParafoilComponent


# ----- adapter: behaviour of the class itself ---------------------------------------------------

def test_adapter_steps_exactly_like_integrate_step(resources):
    s = direct_slave(resources)
    for k in range(20):
        assert s.do_step(k * 0.01, 0.01) is True
    got = s.get_real([s._VR[n] for n in dynamics.STATE_NAMES])
    assert got == direct_flight(20)[-1].tolist()


def test_adapter_never_raises_on_bad_calls(resources):
    s = direct_slave(resources)
    s.set_real([s._VR["rho"]], [math.nan])
    assert s.do_step(0.0, 0.01) is False
    s.set_real([s._VR["rho"]], [1.225])
    assert math.isnan(s.get_real([999])[0])
    assert s.do_step(0.0, 0.01) is False             # the bad value reference is reported here
    s.set_integer([s._VR["mu"]], [3])                 # wrong type
    s.set_real([s._VR["h"]], [5.0])                   # an output
    assert s.do_step(0.0, 0.01) is False
    assert s.do_step(0.0, 0.01) is True
    msgs = [m.msg for m in s.log_queue]
    assert any("rho = nan" in m for m in msgs)
    assert any("value reference 999" in m for m in msgs)
    assert any("h has causality output" in m for m in msgs)


def test_state_bytes_from_anywhere_are_validated_not_trusted(resources):
    s = direct_slave(resources)
    s.do_step(0.0, 0.01)
    good = Parafoil9DOF._fmu_state_to_bytes(s._get_fmu_state())
    assert isinstance(Parafoil9DOF._fmu_state_from_bytes(good), dict)
    head = common.STATE_HEADER.size
    bad = {
        "empty": b"",
        "truncated": good[:-5],
        "flipped payload bit": good[:head + 20] + bytes([good[head + 20] ^ 1]) + good[head + 21:],
        "wrong magic": b"X" + good[1:],
        "future version": good[:8] + struct.pack("<H", 99) + good[10:],
        "pickle": b"\x80\x04\x95" + b"\x00" * 60,
    }
    # a correct checksum over a hostile payload: wrong model, huge sub-step count, bad structure
    doc = json.loads(good[head:])
    hostile = [_sealed(doc, change) for change in (
        lambda d: d.update(model="Other"),
        lambda d: d["state"]["values"].__setitem__(Parafoil9DOF._VR["n_substeps"], 2 ** 30),
        lambda d: d["state"].__setitem__("mode", "hacked"),
        lambda d: d["state"].__setitem__("values", [[[[]]]]),
        lambda d: d["state"]["internal"].__setitem__("component", [1, 2]),
        lambda d: d["state"]["internal"]["component"].__setitem__("model", "WindAtmosphere"),
        lambda d: d["state"]["internal"]["component"].__setitem__("values", {"n_substeps": 2 ** 30}))]
    rng = random.Random(5)
    fuzz = [bytes(rng.randrange(256) for _ in range(rng.randrange(200))) for _ in range(50)]
    for data in list(bad.values()) + hostile + fuzz:
        assert isinstance(Parafoil9DOF._fmu_state_from_bytes(data), common.InvalidState)


def _sealed(doc, change):
    """Serialized-state bytes of `doc` after `change`, with a correct header and checksum."""
    d = json.loads(json.dumps(doc))
    change(d)
    payload = json.dumps(d).encode()
    return common.STATE_HEADER.pack(common.STATE_MAGIC, 1, 0, len(payload),
                                    __import__("hashlib").sha256(payload).digest()) + payload


def test_a_state_the_component_refuses_is_rejected_and_nothing_changes(resources):
    """A well-formed document with a non-finite plant state: the component's own validation
    refuses it when it is set; the FMU keeps its state and says why."""
    s = direct_slave(resources)
    s.do_step(0.0, 0.01)
    good = Parafoil9DOF._fmu_state_to_bytes(s._get_fmu_state())
    doc = json.loads(good[common.STATE_HEADER.size:])
    data = _sealed(doc, lambda d: d["state"]["internal"]["component"].__setitem__("x", [1e400] * 18))
    state = Parafoil9DOF._fmu_state_from_bytes(data)
    assert isinstance(state, dict)                       # well-formed: deep checks happen on restore
    s.do_step(0.01, 0.01)
    before = dict(s._store), list(s.comp.x)
    s._set_fmu_state(state)
    assert any("rejected state" in m.msg and "finite" in m.msg for m in s.log_queue)
    assert (dict(s._store), list(s.comp.x)) == before
    assert s.do_step(0.02, 0.01) is False                # latched until a valid state is set
    s._set_fmu_state(Parafoil9DOF._fmu_state_from_bytes(good))
    assert s.do_step(0.01, 0.01) is True


def test_log_messages_are_printf_safe(resources):
    s = direct_slave(resources)
    s.log_error("100% brake")
    assert s.log_queue[-1].msg == "100%% brake"


# ----- the built FMU: archive and modelDescription ---------------------------------------------

def test_fmpy_validation_finds_no_problem(fmu):
    assert validate_fmu(str(fmu)) == []


def test_archive_bundles_the_model_under_a_build_unique_name(fmu):
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
        slave = zf.read("resources/slavemodule.txt").decode().strip()
        info = json.loads(zf.read("resources/build_info.json"))
        sources = {n: zf.read(n).decode() for n in names if n.endswith(".py") and "/pythonfmu/" not in n}
    assert re.fullmatch(r"pfc_parafoil9dof_[0-9a-f]{8}_slave", slave), slave
    package = info["package"]
    assert re.fullmatch(r"pfc_models_[0-9a-f]{8}", package), package
    assert info["slave_module"] == slave and info["model_identifier"] == "Parafoil9DOF"
    for module in ("__init__", "components", "dynamics", "integrators", "trim", "vehicle", "errors",
                   "fmu_common"):
        assert f"resources/{package}/{module}.py" in names
    assert "resources/vehicle.json" in names and "binaries/linux64/Parafoil9DOF.so" in names
    assert f"resources/{package}/components.py" in names
    assert "class Parafoil9DOF(" in sources[f"resources/{slave}.py"]
    for name, text in sources.items():
        assert not re.search(r"^\s*(from|import) parafoil_cosim", text, re.MULTILINE), name


def test_bundle_tag_changes_with_the_content():
    spec = fmu_build.FMU_SPECS["Parafoil9DOF"]
    files = [("models/a.py", b"x = 1\n")]
    assert fmu_build.bundle_tag(spec, files) == fmu_build.bundle_tag(spec, list(files))
    assert fmu_build.bundle_tag(spec, files) != fmu_build.bundle_tag(spec, [("models/a.py", b"x = 2\n")])
    assert re.fullmatch(r"[0-9a-f]{8}", fmu_build.bundle_tag(spec, files))


def test_model_description_is_complete(fmu):
    md = read_model_description(str(fmu))
    units = {u.name: u for u in md.unitDefinitions}
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert md.coSimulation.modelIdentifier == "Parafoil9DOF"
    de = md.defaultExperiment
    assert (float(de.startTime), float(de.stopTime), float(de.stepSize)) == (0.0, 150.0, 0.01)
    assert [d.name for d in units["rad"].displayUnits] == ["deg"]
    v = {x.name: x for x in md.modelVariables}
    for x in md.modelVariables:
        assert x.description, x.name
        if x.type == "Real":
            assert x.unit in units, x.name
            if x.unit == "rad":
                assert x.displayUnit == "deg", x.name
    assert (v["delta_a"].min, v["delta_a"].max) == ("-0.24", "0.24")
    assert (v["delta_s"].min, v["delta_s"].max) == ("0.0", "1.0")
    assert float(v["rho"].min) > 0
    assert float(v["mu"].start) == MU9 and v["mu"].displayUnit == "deg"      # exact, not 16 digits
    assert (v["mu"].min, v["mu"].max) == ("-0.5", "0.5")
    assert v["n_substeps"].variability == "fixed" and v["h0"].variability == "fixed"     # as declared
    assert v["start_trimmed"].start == "true" and float(v["h0"].start) == 1000.0
    for name in dynamics.STATE_NAMES + DERIVED + ("delta_a_actual",):
        assert (v[name].causality, v[name].initial, v[name].start) == ("output", "calculated", None)
    assert (v["brake_rate_max"].unit, v["brake_rate_max"].start) == ("1/s", "0.0")

    deps = {u.variable.name: {d.name for d in u.dependencies} for u in md.outputs}
    assert all(deps[n] == set() for n in dynamics.STATE_NAMES + ("delta_a_actual",))   # no direct feedthrough
    assert deps["alpha_p"] == {"wind_n", "wind_e", "wind_d"}
    assert deps["gamma"] == set() and deps["ground_speed"] == set()
    assert deps["F_c_d"] == set(dynamics.INPUT_NAMES)
    init = {u.variable.name: {d.name for d in u.dependencies} for u in md.initialUnknowns}
    assert set(init) == set(dynamics.STATE_NAMES + DERIVED + ("delta_a_actual",))
    assert init["delta_a_actual"] == {"delta_a"}          # the actuator starts on the command
    assert init["h"] == {"h0"} and init["psi_p"] == {"psi0"}
    assert {"delta_s", "mu", "start_trimmed", "vehicle_file"} <= init["theta_p"]
    assert "n_substeps" not in set().union(*init.values())


# ----- the built FMU: simulation -------------------------------------------------------------------

def test_simulate_fmu_glides_at_the_trimmed_descent_rate(fmu):
    r = simulate_fmu(str(fmu), stop_time=10.0, output_interval=0.01)
    assert r["time"][-1] == pytest.approx(10.0)
    assert r["h"][0] == 1000.0
    descent = (r["h"][0] - r["h"][-1]) / 10.0
    glide = trim_mod.trim(0.0, 0.0)
    assert descent == pytest.approx(glide.descent_rate, abs=1e-6)
    assert r["u_c"][-1] == pytest.approx(glide.ground_speed, abs=1e-6)
    assert np.allclose(r["w_c"], descent, atol=1e-6)                 # a steady glide from t = 0
    assert np.allclose(r["gamma"], np.arctan2(r["w_c"], np.hypot(r["u_c"], r["v_c"])), atol=0, rtol=1e-12)
    assert np.allclose(r["ground_speed"], np.hypot(r["u_c"], r["v_c"]), atol=0, rtol=1e-12)
    assert np.all(r["V_a"] > 10.0)


def test_fmu_reproduces_the_model_bit_for_bit(fmu):
    with Host(fmu) as host:
        host.init()
        got = run(host, 200, names=dynamics.STATE_NAMES)
    assert np.array_equal(got, direct_flight(200))


def test_derived_outputs_are_the_models_and_follow_the_inputs_without_a_step(fmu):
    with Host(fmu) as host:
        host.init()
        run(host, 10)
        x = host.get(*dynamics.STATE_NAMES)
        u = [0.1, 0.3, 3.0, -2.0, 0.5, 1.0]
        host.set(**dict(zip(dynamics.INPUT_NAMES, u)))
        got = dict(zip(DERIVED, host.get(*DERIVED)))
        assert host.get(*dynamics.STATE_NAMES) == x                   # states: no feedthrough
    sol = dynamics.solve_system(x, u, dynamics.model_params(default_vehicle().with_rigging(MU9)))
    assert (got["alpha_p"], got["beta_p"], got["V_a"]) == (sol.alpha_p, sol.beta_p, sol.V_a)
    assert [got["F_c_n"], got["F_c_e"], got["F_c_d"]] == sol.F_c.tolist()


def test_get_set_state_reproduces_the_outputs_bit_for_bit(fmu):
    with Host(fmu) as host:
        host.init()
        run(host, 50)
        state = host.fmu.getFMUState()
        first = run(host, 30, t0=0.5)
        host.set(delta_a=0.2)                                        # wander off, then go back
        run(host, 7, t0=0.8)
        host.fmu.setFMUState(state)
        again = run(host, 30, t0=0.5)
        host.fmu.freeFMUState(state)
    assert np.array_equal(first, again)


def test_serialized_state_restores_in_a_fresh_instance_bit_for_bit(fmu):
    with Host(fmu, "a") as a:
        a.init(delta_s=0.5, n_substeps=2)
        run(a, 40)
        a.set(delta_a=-0.1, wind_e=2.0)
        state = a.fmu.getFMUState()
        data = a.fmu.serializeFMUState(state)
        a.fmu.freeFMUState(state)
        expected = run(a, 25, t0=0.4)
    assert bytes(data[:8]) == common.STATE_MAGIC
    with Host(fmu, "b") as b:
        b.init()                                                    # other inputs and parameters
        restored = b.fmu.deSerializeFMUstate(data)
        b.fmu.setFMUState(restored)
        b.fmu.freeFMUState(restored)
        got = run(b, 25, t0=0.4)
        assert not b.errors()
    assert np.array_equal(expected, got)


def test_corrupted_state_is_rejected_with_a_message_and_the_fmu_survives(fmu):
    with Host(fmu) as host:
        host.init()
        run(host, 5)
        good_state = host.fmu.getFMUState()
        data = bytearray(host.fmu.serializeFMUState(good_state))
        data[-3] ^= 0x20
        h_before = host.get("h")
        with pytest.raises(FMICallException) as exc:
            host.fmu.deSerializeFMUstate(bytes(data))
        assert exc.value.status == FMI_ERROR
        assert any("not a state of this FMU" in m and "checksum" in m for m in host.errors())
        assert host.get("h") == h_before                            # kept its state
        host.fmu.doStep(0.05, 0.01)                                 # and steps on
        assert host.get("h") < h_before
        host.fmu.setFMUState(good_state)                            # the good state restores
        assert host.get("h") == h_before
        host.fmu.freeFMUState(good_state)


@pytest.mark.parametrize("name, value, text", [
    ("rho", math.nan, "rho = nan"),
    ("delta_a", 0.5, "delta_a = 0.5"),
    ("delta_s", -0.1, "delta_s = -0.1"),
    ("wind_n", math.inf, "wind_n = inf"),
])
def test_bad_input_discards_the_step_with_a_logged_message(fmu, name, value, text):
    with Host(fmu) as host:
        host.init()
        run(host, 3)
        x = host.get(*dynamics.STATE_NAMES)
        host.set(**{name: value})
        with pytest.raises(FMICallException) as exc:
            host.fmu.doStep(0.03, 0.01)
        assert exc.value.status == FMI_DISCARD
        errors = host.errors()
        assert len(errors) == 1 and text in errors[0] and "at t = 0.03 s" in errors[0], errors
        assert host.get(*dynamics.STATE_NAMES) == x                 # the step was not taken
        host.set(**{name: {"rho": 1.225}.get(name, 0.0)})
        host.fmu.doStep(0.03, 0.01)                                 # and the flight goes on


def test_fmu_runs_the_code_it_was_built_from_not_the_hosts(fmu, monkeypatch):
    import parafoil_cosim.models.dynamics as host_dynamics
    import parafoil_cosim.models.integrators as host_integrators

    def sabotage(*args, **kwargs):
        raise AssertionError("the FMU called the host's parafoil_cosim")

    glide_sink = trim_mod.trim(0.0, 0.0).descent_rate          # the host's, before the sabotage
    monkeypatch.setattr(host_integrators, "integrate_step", sabotage)
    monkeypatch.setattr(host_integrators, "rk4_step", sabotage)
    monkeypatch.setattr(host_dynamics, "_rhs_real", sabotage)
    monkeypatch.setattr(trim_mod, "trim", sabotage)
    with Host(fmu) as host:
        host.init()
        w_c = host.get("w_c")[0]
        h = run(host, 100, names=("h",))[:, 0]
        assert not host.errors()
        slave_name = Path(host.unzip, "resources", "slavemodule.txt").read_text().strip()
        package = json.loads(Path(host.unzip, "resources", "build_info.json").read_text())["package"]
        slave = sys.modules[slave_name]
        assert slave.Parafoil9DOF.__module__ == slave_name
        assert slave.Parafoil9DOF.COMPONENT is sys.modules[package + ".components"].ParafoilComponent
        bundled_integrators = sys.modules[package + ".integrators"]
        assert bundled_integrators.integrate_step is not sabotage
        root = Path(fmu_build.MODELS_DIR).resolve().parent
        for mod in (slave, slave.components, slave.dynamics, bundled_integrators, slave._common,
                    slave.dynamics._eq4):
            assert root not in Path(mod.__file__).resolve().parents
            assert "resources" in Path(mod.__file__).parts
        # the compiled model core travels with the FMU and is used there as on the host, and so
        # do the other compiled modules
        assert slave.dynamics.COMPILED == host_dynamics.COMPILED
        from parafoil_cosim.models import compiled
        for mod in (slave.components, bundled_integrators, slave._common):
            assert compiled.is_compiled(mod) == host_dynamics.COMPILED, mod.__file__
    assert w_c == pytest.approx(glide_sink, abs=1e-6)
    assert h[-1] == pytest.approx(1000.0 - w_c * 1.0, abs=1e-6)     # a steady glide for 1 s


_HOST_AFTER_FMUS = """
import json, sys
from fmpy import simulate_fmu
for path in sys.argv[1:] + sys.argv[1:2]:          # a second instance of the first one too
    simulate_fmu(path, stop_time=0.05, output_interval=0.01)
import pythonfmu
from pythonfmu import builder
print(json.dumps({"pythonfmu": pythonfmu.__file__, "builder": builder.__file__,
                  "resources_on_path": [p for p in sys.path if "resources" in p]}))
"""


def test_a_python_host_keeps_its_own_path_and_pythonfmu_after_loading_fmus(built_fmus):
    """fmpy extracts an FMU into a folder it deletes afterwards; the folder holds the copy of
    pythonfmu the builder bundles. The host's own pythonfmu (the installed one, found by a
    fresh interpreter) is what it imports after running FMUs, and its path is as it was."""
    import subprocess

    installed = subprocess.run([sys.executable, "-c", "import pythonfmu; print(pythonfmu.__file__)"],
                               capture_output=True, text=True, check=True).stdout.strip()
    paths = [str(built_fmus[m]) for m in ("WindAtmosphere", "Parafoil9DOF")]
    out = subprocess.run([sys.executable, "-c", _HOST_AFTER_FMUS, *paths], capture_output=True,
                         text=True, check=True)
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    assert seen["pythonfmu"] == installed
    assert Path(seen["builder"]).parent == Path(installed).parent
    assert seen["resources_on_path"] == []


_SHARED_PACKAGE = """
import json, os, sys
from fmpy import simulate_fmu
first, second, package = sys.argv[1:4]
start = json.loads(sys.argv[4])
simulate_fmu(first, stop_time=0.05, output_interval=0.01)      # extracted, run, folder deleted
pkg = sys.modules[package]
seen = {"first_path_gone": not any(os.path.isdir(p) for p in pkg.__path__),
        "before": sorted(m for m in sys.modules if m.startswith(package + "."))}
r = simulate_fmu(second, stop_time=0.05, output_interval=0.01, start_values=start)
seen["after"] = {m: sys.modules[m].__file__ for m in sys.modules if m.startswith(package + ".")}
seen["last"] = {name: float(r[name][-1]) for name in r.dtype.names}
seen["host_modules"] = sorted(m for m in sys.modules if m.startswith("parafoil_cosim"))
print(json.dumps(seen))
"""


@pytest.mark.parametrize("first, second, start, needs", [
    # the controller needs modules the wind did not load (the controller, the guidance, ...)
    ("WindAtmosphere", "NDIController", {}, "controller"),
    # the wind reads the NASA profiles, package data, after the sensors loaded its module
    ("Sensors", "WindAtmosphere", {"profile": "B"}, "wind"),
])
def test_the_fmus_of_a_build_share_one_package_even_after_the_first_ones_folder_is_gone(
        built_fmus, first, second, start, needs):
    """All FMUs of one build bundle the same model package under one name (a digest of its
    content), so a process loads it once. fmpy deletes an FMU's extraction folder after a
    run; the FMU loaded next imports what the first did not need from its own copy of the
    package, compiled where the host's modules are, reads the package's data from it, and
    nothing enters the host's parafoil_cosim names."""
    from parafoil_cosim.models import dynamics as host_dynamics

    infos = {}
    for model in (first, second):
        with zipfile.ZipFile(built_fmus[model]) as zf:
            infos[model] = json.loads(zf.read("resources/build_info.json"))
    package = infos[first]["package"]
    assert infos[second]["package"] == package and infos[first]["slave_module"] != infos[second]["slave_module"]
    out = subprocess.run([sys.executable, "-c", _SHARED_PACKAGE, str(built_fmus[first]), str(built_fmus[second]),
                          package, json.dumps(start)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    seen = json.loads(out.stdout.strip().splitlines()[-1])
    module = f"{package}.{needs}"
    assert seen["first_path_gone"] and module in seen["after"]
    assert (module in seen["before"]) == (needs == "wind")
    assert all("resources" in Path(f).parts for f in seen["after"].values() if f)
    assert (Path(seen["after"][module]).suffix == ".so") == host_dynamics.COMPILED
    assert all(math.isfinite(v) for v in seen["last"].values())
    assert seen["host_modules"] == []
    if needs == "wind":          # profile B: a wind from the NASA table, not the calm default
        assert math.hypot(seen["last"]["wind_n"], seen["last"]["wind_e"]) > 1.0


@pytest.mark.filterwarnings("ignore:the compiled module eq4 does not match")
def test_two_builds_of_different_code_run_side_by_side(fmu, tmp_path):
    """A build from a modified model (gravity 9.0) and the normal one, in one process.

    A steady glide's speed scales with sqrt(g) (the enclosed air is buoyant, the apparent
    mass does not act in a steady state), so the variant descends sqrt(9.0 / 9.80665)
    times slower.
    """
    models = tmp_path / "models"
    shutil.copytree(fmu_build.MODELS_DIR, models, ignore=shutil.ignore_patterns("__pycache__"))
    src = (models / "eq4.py").read_text()
    assert "\nG0 = 9.80665\n" in src
    # the edited source must win over a compiled core built from the original one
    (models / "eq4.py").write_text(src.replace("\nG0 = 9.80665\n", "\nG0 = 9.0\n"))
    variant = fmu_build.build_fmu("Parafoil9DOF", tmp_path / "out", models_dir=models)
    with Host(fmu, "normal") as a, Host(variant, "variant") as b:
        a.init()
        b.init()
        for k in range(200):                                        # interleaved, as a master does
            a.fmu.doStep(k * 0.01, 0.01)
            b.fmu.doStep(k * 0.01, 0.01)
        wa, wb = a.get("w_c")[0], b.get("w_c")[0]
        assert not a.errors() and not b.errors()
        slaves = {Path(h.unzip, "resources", "slavemodule.txt").read_text() for h in (a, b)}
    assert len(slaves) == 2
    assert wa == pytest.approx(trim_mod.trim(0.0, 0.0).descent_rate, abs=1e-6)
    assert wb / wa == pytest.approx(math.sqrt(9.0 / 9.80665), rel=1e-6)


# ----- the built FMU: parameters and initialisation -----------------------------------------------

def test_initial_unknowns_are_computed_in_initialization_mode(fmu):
    with Host(fmu) as host:
        host.fmu.setupExperiment(startTime=0.0)
        host.fmu.enterInitializationMode()
        host.set(h0=500.0, x0_n=-20.0, psi0=math.pi / 2)
        x_n, h, psi_p, v_c = host.get("x_n", "h", "psi_p", "v_c")
        host.fmu.exitInitializationMode()
        assert (x_n, h, psi_p) == (-20.0, 500.0, math.pi / 2)
        assert v_c == pytest.approx(trim_mod.trim(0.0, 0.0).ground_speed, abs=1e-6)   # heading east


def test_trimmed_start_is_a_glide_relative_to_the_start_wind(fmu):
    with Host(fmu) as still, Host(fmu, "windy") as windy:
        still.init()
        windy.init(wind_n=-5.0, wind_e=2.0)
        s = dict(zip(dynamics.STATE_NAMES + DERIVED, still.get(*dynamics.STATE_NAMES, *DERIVED)))
        w = dict(zip(dynamics.STATE_NAMES + DERIVED, windy.get(*dynamics.STATE_NAMES, *DERIVED)))
        assert w["u_c"] == pytest.approx(s["u_c"] - 5.0) and w["v_c"] == pytest.approx(s["v_c"] + 2.0)
        assert (w["alpha_p"], w["V_a"]) == pytest.approx((s["alpha_p"], s["V_a"]), rel=1e-12)
        run(windy, 100)
        assert windy.get("w_c")[0] == pytest.approx(s["w_c"], abs=1e-6)   # still steady


def test_untrimmed_start_is_the_documented_simple_state(fmu):
    with Host(fmu) as host:
        host.init(start_trimmed=False, psi0=math.radians(30), h0=800.0)
        x = dict(zip(dynamics.STATE_NAMES, host.get(*dynamics.STATE_NAMES)))
        run(host, 300)
        assert not host.errors()
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert x["h"] == 800.0 and x["psi_p"] == x["psi_b"] == math.radians(30)
    assert (x["u_c"], x["v_c"], x["w_c"]) == pytest.approx((12.0 * c, 12.0 * s, 0.0))
    for name in ("phi_p", "theta_p", "phi_b", "theta_b", "p_p", "q_p", "r_p", "p_b", "q_b", "r_b"):
        assert x[name] == 0.0


def test_invalid_parameter_fails_initialization_and_every_step_says_why(fmu):
    with Host(fmu) as host:
        with pytest.raises(FMICallException) as exc:              # exitInitializationMode says so
            host.init(mu=0.7)
        assert exc.value.status == FMI_ERROR
        assert any("mu = 0.7" in m and "[-0.5, 0.5]" in m for m in host.errors())
        for _ in range(2):
            with pytest.raises(FMICallException) as exc:
                host.fmu.doStep(0.0, 0.01)
            assert exc.value.status == FMI_DISCARD
        assert "initialization failed: parameter mu = 0.7" in host.errors()[-1]


def test_missing_vehicle_file_is_reported(fmu, tmp_path):
    with Host(fmu) as host:
        with pytest.raises(FMICallException) as exc:
            host.init(vehicle_file=str(tmp_path / "nope.toml"))
        assert exc.value.status == FMI_ERROR
        assert any("nope.toml" in m and "does not exist" in m for m in host.errors())


def test_vehicle_file_parameter_loads_another_vehicle(fmu, tmp_path):
    """A payload twice as heavy glides about sqrt(W2/W1) faster (steady glide: L, D ~ V^2)."""
    text = DEFAULT_VEHICLE_FILE.read_text()
    line = 'mass = { value = 135.0, unit = "kg", source = "Toglia & Vendittelli 2010" }'
    assert text.count(line) == 1
    path = tmp_path / "heavy.toml"
    path.write_text(text.replace(line, line.replace("135.0", "270.0")))
    v = default_vehicle()
    ratio = math.sqrt((2 * v.m_b + v.m_s) / (v.m_b + v.m_s))
    with Host(fmu) as base, Host(fmu, "heavy") as heavy:
        base.init()
        heavy.init(vehicle_file=str(path))
        assert not heavy.errors()
        w0, w1 = base.get("w_c")[0], heavy.get("w_c")[0]
    assert w1 / w0 == pytest.approx(ratio, rel=0.05)


def test_fixed_parameter_is_refused_while_stepping(fmu):
    with Host(fmu) as host:
        host.init()
        run(host, 2)
        with pytest.raises(FMICallException) as exc:                 # the call reports the refusal
            host.set(mu=0.2)
        assert exc.value.status == FMI_ERROR                           # not allowed now (FMI 2.0)
        assert any("parameter mu is fixed" in m for m in host.errors())
        host.fmu.doStep(0.02, 0.01)                                  # and the FMU steps on
        with pytest.raises(FMICallException) as exc:
            host.fmu.setInteger(host.vr("n_substeps"), [5])           # fixed as well (component)
        assert exc.value.status == FMI_ERROR
        assert "parameter n_substeps is fixed" in host.errors()[-1]
        host.fmu.doStep(0.03, 0.01)
        assert host.fmu.getInteger(host.vr("n_substeps")) == [1]
        assert host.fmu.getReal(host.vr("mu")) == [MU9]


def test_substeps_refine_the_same_flight(fmu):
    u = (0.1, 0.0, 0.0, 0.0, 0.0, 1.225)
    with Host(fmu) as one, Host(fmu, "four") as four:
        one.init(delta_a=0.1)
        four.init(delta_a=0.1, n_substeps=4)
        a = run(one, 100, names=dynamics.STATE_NAMES)
        b = run(four, 100, names=dynamics.STATE_NAMES)
    assert np.array_equal(b, direct_flight(100, u=u, n_sub=4))
    assert not np.array_equal(a, b)
    assert np.allclose(a, b, rtol=1e-8, atol=1e-8)


def test_reset_starts_a_fresh_flight(fmu):
    with Host(fmu) as host:
        host.init(h0=700.0)
        run(host, 50)
        host.fmu.reset()
        host.init()
        assert host.get("h") == [1000.0]
        run(host, 5)
        assert not host.errors()


# ----- command line ------------------------------------------------------------------------------

def test_build_and_fmu_env_subcommands(tmp_path, capsys):
    import argparse

    from parafoil_cosim.fmus.host_env import add_fmu_env_subcommand

    parser = argparse.ArgumentParser(prog="parafoil-cosim")
    sub = parser.add_subparsers(dest="command")
    fmu_build.add_build_subcommand(sub)
    add_fmu_env_subcommand(sub)
    args = parser.parse_args(["build", "--out", str(tmp_path), "--fmu", "Parafoil9DOF"])
    assert args.func(args) == 0
    assert (tmp_path / "Parafoil9DOF.fmu").is_file()
    assert "Parafoil9DOF.fmu" in capsys.readouterr().out
    args = parser.parse_args(["fmu-env"])
    assert args.func(args) == 0
    assert "export LD_PRELOAD=" in capsys.readouterr().out
    with pytest.raises(fmu_build.BuildError, match="unknown FMU"):
        fmu_build.build_fmus(tmp_path, ["NoSuchFMU"])


def test_fmus_run_on_a_host_without_a_toml_reader(built_fmus):
    """Python 3.10 has no tomllib: the FMUs carry their vehicle as JSON and must load and step
    in a process where importing tomllib/tomli fails."""
    import subprocess
    import sys
    code = (
        "import sys; sys.modules['tomllib'] = None; sys.modules['tomli'] = None\n"
        "from fmpy import simulate_fmu\n"
        f"r = simulate_fmu({str(built_fmus['Parafoil9DOF'])!r}, stop_time=1.0, output_interval=0.01,"
        " output=['h'], debug_logging=True)\n"
        f"c = simulate_fmu({str(built_fmus['NDIController'])!r}, stop_time=0.1, output_interval=0.01,"
        " output=['delta_a'], debug_logging=True)\n"
        "print(r['h'][0] - r['h'][-1])\n")
    # -X faulthandler: should the process crash, stderr shows where
    out = subprocess.run([sys.executable, "-X", "faulthandler", "-c", code], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    # m in 1 s: the trimmed glide
    assert float(out.stdout.strip().splitlines()[-1]) == pytest.approx(trim_mod.trim(0.0, 0.0).descent_rate,
                                                                       abs=1e-6)
