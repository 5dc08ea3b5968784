"""Every input of every FMU is checked at every step against its declaration (models.components).

The declared ranges in the components' VARIABLES are the rule (they are what the
modelDescription.xml promises a host): a value that is NaN, infinite, or outside [min, max]
by as little as one ulp is refused at the next doStep (fmi2Discard) naming the input, the
value and the time, whether or not the current mode uses the input; the FMU keeps its state
and steps on once the value is put right. The range ends themselves are accepted. The direct
backend, which steps the same components without FMI, refuses the same values.
"""

from __future__ import annotations

import math
import timeit

import pytest
from fmpy.fmi1 import FMICallException

from parafoil_cosim.fmus import build as fmu_build
from parafoil_cosim.fmus.ndi_controller import NDIController
from parafoil_cosim.fmus.parafoil9dof import Parafoil9DOF
from parafoil_cosim.fmus.wind_atmosphere import WindAtmosphere
from parafoil_cosim.models import components, dynamics
from parafoil_cosim.models.errors import ModelInputError

from test_fmu_parafoil import FMI_DISCARD, Host  # noqa: E402  (tests/ is on sys.path)

SLAVES = (Parafoil9DOF, WindAtmosphere, NDIController)


@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    d = tmp_path_factory.mktemp("resources")
    (d / "vehicle.json").write_bytes(fmu_build.vehicle_json())
    return d


def _slave(cls, resources):
    s = cls(instance_name="s", resources=str(resources))
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.01) is True
    return s


def _bad_values(v):
    """Values outside the declaration of input v: not finite, and just outside each end."""
    out = [math.nan, math.inf, -math.inf]
    if v.max is not None:
        out += [math.nextafter(v.max, math.inf), 1e300] if v.type == "Real" else [int(v.max) + 1]
    if v.min is not None:
        out += [math.nextafter(v.min, -math.inf), -1e300] if v.type == "Real" else [int(v.min) - 1]
    return out if v.type == "Real" else out[3:]


def _inputs(cls):
    return [v for v in cls.VARIABLES if v.causality == "input" and v.type in ("Real", "Integer")]


@pytest.mark.parametrize("cls", SLAVES, ids=lambda c: c.__name__)
def test_every_value_outside_an_inputs_declaration_discards_the_step(cls, resources):
    s = _slave(cls, resources)
    t = 0.01
    cases = 0
    for v in _inputs(cls):
        vr = s._VR[v.name]
        setter = s.set_real if v.type == "Real" else s.set_integer
        for bad in _bad_values(v):
            before = dict(s._store)
            setter([vr], [bad])
            assert s.do_step(t, 0.01) is False, (v.name, bad)
            msg = s.log_queue[-1].msg
            assert f"input {v.name} = {bad}" in msg and f"at t = {t:.6g} s" in msg, msg
            assert ("not finite" in msg) if not math.isfinite(bad) else ("is outside" in msg), msg
            assert {k: x for k, x in s._store.items() if k != v.name} == \
                   {k: x for k, x in before.items() if k != v.name}          # nothing moved
            cases += 1
            setter([vr], [v.start])
        for end in (v.min, v.max):                                          # the ends are inside
            if end is not None:
                setter([vr], [end if v.type == "Real" else int(end)])
                assert s.do_step(t, 0.01) is True, (v.name, end, s.log_queue[-1].msg)
                t += 0.01
                setter([vr], [v.start])
    assert cases >= 3 * len(_inputs(cls))


def test_the_controller_refuses_bad_values_in_inputs_its_mode_ignores(resources):
    s = _slave(NDIController, resources)                 # mode 2: heading; r_cmd, delta_a_open unused
    for name, bad in (("r_cmd", math.nan), ("r_cmd", 1e300), ("delta_a_open", math.inf),
                      ("psi_cmd", math.nextafter(100.0, math.inf)), ("wind_e", -math.inf)):
        s.set_real([s._VR[name]], [bad])
        assert s.do_step(0.01, 0.01) is False
        assert f"input {name} = {bad}" in s.log_queue[-1].msg
        s.set_real([s._VR[name]], [0.0])
    s.set_integer([s._VR["mode"]], [4])
    assert s.do_step(0.01, 0.01) is False
    assert "input mode = 4" in s.log_queue[-1].msg and "3 guidance" in s.log_queue[-1].msg
    s.set_integer([s._VR["mode"]], [2])
    assert s.do_step(0.01, 0.01) is True


@pytest.mark.parametrize("model, name, value", [
    ("Parafoil9DOF", "rho", math.nextafter(0.05, 0.0)),
    ("WindAtmosphere", "h", -1e-300),
    ("NDIController", "psi_cmd", 1e300),
    ("NDIController", "u_c", math.nan),
])
def test_through_the_binary_the_refusal_is_a_discard(built_fmus, model, name, value):
    with Host(built_fmus[model], model) as host:
        host.init()
        host.fmu.doStep(0.0, 0.01)
        host.set(**{name: value})
        with pytest.raises(FMICallException) as exc:
            host.fmu.doStep(0.01, 0.01)
        assert exc.value.status == FMI_DISCARD
        assert f"input {name} = {value}" in host.errors()[-1]
        host.set(**{name: {"rho": 1.225, "h": 1000.0}.get(name, 0.0)})
        host.fmu.doStep(0.01, 0.01)


@pytest.mark.parametrize("comp_cls", [components.ParafoilComponent, components.WindComponent,
                                      components.ControllerComponent], ids=lambda c: c.MODEL_NAME)
def test_the_direct_backends_components_refuse_the_same(comp_cls):
    c = comp_cls()
    c.initialize(0.0)
    for v in _inputs(comp_cls):
        good = c.values[v.name]
        for bad in _bad_values(v)[:2]:
            c.values[v.name] = bad                     # how the direct master sets inputs
            with pytest.raises(ModelInputError, match=f"input {v.name} = "):
                c.do_step(0.0, 0.01)
        c.values[v.name] = good
    c.do_step(0.0, 0.01)


def test_the_plants_declared_input_ranges_are_the_models():
    plant = {v.name: (v.min, v.max) for v in components.ParafoilComponent.VARIABLES if v.causality == "input"}
    assert tuple(plant) == dynamics.INPUT_NAMES == components.ParafoilComponent.INPUTS
    assert plant == dynamics.INPUT_RANGES
    ctrl = {v.name: (v.min, v.max) for v in components.ControllerComponent.VARIABLES}
    for name in ("delta_s", "wind_n", "wind_e", "wind_d", "rho"):
        assert ctrl[name] == dynamics.INPUT_RANGES[name]
    for name, (lo, hi) in dynamics.INPUT_RANGES.items():        # and check_inputs applies them
        u = [0.0, 0.0, 0.0, 0.0, 0.0, 1.2]
        i = dynamics.INPUT_NAMES.index(name)
        for ok in (lo, hi):
            u[i] = ok
            dynamics.check_inputs(u)
        for bad in (math.nextafter(lo, -math.inf), math.nextafter(hi, math.inf)):
            u[i] = bad
            with pytest.raises(ModelInputError, match=name):
                dynamics.check_inputs(u)


def test_checking_every_input_of_the_closed_loop_costs_a_few_microseconds():
    comps = [components.ParafoilComponent(), components.WindComponent(), components.ControllerComponent()]
    for c in comps:
        c.initialize(0.0)
    checks = [(c._check_inputs, c.values) for c in comps]

    def all_three():
        for check, values in checks:
            check(values, 0.0)

    per_step = min(timeit.repeat(all_three, number=2000, repeat=7)) / 2000
    assert per_step < 10e-6, per_step
