"""One value store per FMU instance (fmus/common.AdapterBase, ComponentAdapter).

The FMU's variables and its component's values are one dict: what a set writes the
component reads, what the component computes a get returns, with nothing copied between
them, also after FMU states are set (in place, or into a component rebuilt for another
configuration). Batched gets and sets of a tuple of value references (what the project's
binary passes) give what one call per variable gives.
"""

from __future__ import annotations

import itertools
import math

import pytest

from parafoil_cosim.fmus import build as fmu_build
from parafoil_cosim.fmus import common
from parafoil_cosim.fmus.ndi_controller import NDIController
from parafoil_cosim.fmus.parafoil9dof import Parafoil9DOF
from parafoil_cosim.fmus.wind_atmosphere import WindAtmosphere
from parafoil_cosim.models.dynamics import STATE_NAMES


OTHER = {"Parafoil9DOF": {"mu": 0.1}, "WindAtmosphere": {"dT": 5.0}, "NDIController": {"omega_r": 4.0}}


@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    d = tmp_path_factory.mktemp("resources")
    (d / "vehicle.json").write_bytes(fmu_build.vehicle_json())
    return d


def _slave(cls, resources, binary=True, **values):
    s = cls(instance_name="s", resources=str(resources), **({"fmi_binary": "test"} if binary else {}))
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    for name, value in values.items():
        s._set_one(s._VR[name], value)
    s.exit_initialization_mode()
    return s


@pytest.mark.parametrize("cls", [Parafoil9DOF, WindAtmosphere, NDIController], ids=lambda c: c.__name__)
def test_the_variables_and_the_components_values_are_one_dict(cls, resources):
    s = _slave(cls, resources)
    assert s._store is s.comp.values
    state = s._get_fmu_state()
    assert state["values"] == [s._store[n] for n in s._NAMES]
    assert s.do_step(0.0, 0.01) is True
    s._set_fmu_state(state)                                   # same configuration: in place
    assert s._store is s.comp.values and s._failed is None
    other = _slave(cls, resources, **OTHER[cls.__name__])
    before = other.comp
    other._set_fmu_state(state)                               # another configuration: rebuilt
    assert other.comp is not before and other._store is other.comp.values
    assert [other._store[n] for n in other._NAMES] == state["values"]


def test_what_a_set_writes_the_component_reads_and_what_it_computes_a_get_returns(resources):
    s = _slave(Parafoil9DOF, resources)
    vr = tuple(s._VR[n] for n in ("delta_a", "rho"))
    s.set_real(vr, (0.1, 1.1))
    assert (s.comp.values["delta_a"], s.comp.values["rho"]) == (0.1, 1.1)
    s.do_step(0.0, 0.01)
    out = tuple(s._VR[n] for n in STATE_NAMES)
    assert list(s.get_real(out)) == s.comp.x
    assert s.get_real([s._VR["V_a"]]) == [s.comp.derived()["V_a"]]          # lazy, after the step


def test_batched_calls_give_what_one_call_per_variable_gives(resources):
    a = _slave(Parafoil9DOF, resources)
    b = _slave(Parafoil9DOF, resources)
    inputs = tuple(a._VR[n] for n in ("delta_a", "delta_s", "wind_n", "rho"))
    outputs = tuple(i for i, v in enumerate(a._SPEC) if v.causality == "output")
    for k in range(30):
        u = (0.2 * math.sin(0.3 * k), 0.1, 0.5 * k, 1.2)
        a.set_real(inputs, u)                                  # tuple: the cached path
        for vr, x in zip(inputs, u):
            b.set_real([vr], [x])                              # one by one
        assert a.do_step(0.01 * k, 0.01) and b.do_step(0.01 * k, 0.01)
        got = a.get_real(outputs)
        assert isinstance(got, tuple)                          # the itemgetter's tuple, for the binary
        assert list(got) == [b.get_real([vr])[0] for vr in outputs] == b.get_real(list(outputs))


def test_the_cache_is_bounded_and_never_wrong(resources):
    s = _slave(WindAtmosphere, resources)
    s.do_step(0.0, 0.01)
    reals = sorted(s._REAL_VRS)
    combos = list(itertools.islice(itertools.permutations(reals, 3), common.CALL_CACHE_SIZE + 50))
    for vrs in combos:
        assert list(s.get_real(vrs)) == [s._store[s._NAMES[i]] for i in vrs]
    assert len(type(s)._GET_CACHE) <= common.CALL_CACHE_SIZE


def test_a_batch_with_a_value_reference_of_another_type_takes_the_checked_path(resources):
    s = _slave(NDIController, resources, binary=False)
    mode = s._VR["mode"]
    got = s.get_real((s._VR["delta_a"], mode))                 # mode is an Integer
    assert math.isnan(got[1])
    assert s.do_step(0.0, 0.01) is False                       # a get's refusal shows at the next step
    assert "value reference" in s.log_queue[-1].msg and "not a Real" in s.log_queue[-1].msg
    s.set_real((s._VR["psi_cmd"], mode), (0.5, 1.0))           # refused as a whole call
    assert s.do_step(0.0, 0.01) is False
    assert s.do_step(0.0, 0.01) is True
