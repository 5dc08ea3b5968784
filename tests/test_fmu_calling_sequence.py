"""FMI 2.0's calling sequence and doStep's arguments, in all three FMUs (fmus/common.AdapterBase).

The facts are the FMI 2.0 standard's (section 4.2.4, co-simulation state machine):
fmi2Instantiate -> fmi2SetupExperiment -> fmi2EnterInitializationMode -> (set start
values) -> fmi2ExitInitializationMode -> fmi2DoStep ... -> fmi2Terminate, fmi2Reset back to
the start; a fixed parameter is set only before fmi2ExitInitializationMode; fmi2DoStep's
currentCommunicationPoint is the end of the previous step (or the start time, or the time of
a state set by fmi2SetFMUstate) and its step size is > 0. A call out of order or with bad
arguments returns fmi2Error through the project's binary, says why in the log and changes
nothing: the FMU can be driven correctly afterwards.
"""

from __future__ import annotations

import math

import pytest
from fmpy.fmi1 import FMICallException
from pythonfmu.enums import Fmi2Status

from parafoil_cosim.fmus import common
from parafoil_cosim.fmus.parafoil9dof import Parafoil9DOF

from test_fmu_parafoil import FMI_ERROR, Host, direct_slave  # noqa: E402  (tests/ is on sys.path)

MODELS = ("Parafoil9DOF", "WindAtmosphere", "NDIController")
OUTPUT = {"Parafoil9DOF": "h", "WindAtmosphere": "rho", "NDIController": "distance_to_target"}
FIXED = {"Parafoil9DOF": ("mu", 0.2), "WindAtmosphere": ("dT", 5.0), "NDIController": ("omega_r", 4.0)}


def _refused(host, call, *args, says):
    """`call` returns fmi2Error and logs a message containing every fragment of `says`."""
    n = len(host.errors())
    with pytest.raises(FMICallException) as exc:
        call(*args)
    assert exc.value.status == FMI_ERROR
    new = host.errors()[n:]
    assert new and all(s in new[-1] for s in says), new


def _close(host):
    """Free the instance whatever its mode (terminate is refused before initialization)."""
    try:
        host.fmu.terminate()
    except FMICallException:
        pass
    host.fmu.freeInstance()


@pytest.fixture(params=MODELS)
def host(request, built_fmus):
    h = Host(built_fmus[request.param], request.param)
    h.model = request.param
    yield h
    _close(h)


def test_lifecycle_calls_out_of_order_are_errors_and_change_nothing(host):
    f = host.fmu
    _refused(host, f.enterInitializationMode, says=["fmi2EnterInitializationMode", "'instantiated'",
                                                    "fmi2SetupExperiment"])
    _refused(host, f.exitInitializationMode, says=["fmi2ExitInitializationMode", "'instantiated'"])
    _refused(host, f.doStep, 0.0, 0.01, says=["doStep", "'instantiated'"])
    _refused(host, f.terminate, says=["fmi2Terminate", "'instantiated'"])
    f.setupExperiment(startTime=0.0)
    _refused(host, f.setupExperiment, 0.0, says=["fmi2SetupExperiment", "'experiment set up'"])
    _refused(host, f.exitInitializationMode, says=["'experiment set up'", "'initialization'"])
    f.enterInitializationMode()
    _refused(host, f.enterInitializationMode, says=["'initialization'"])
    _refused(host, f.doStep, 0.0, 0.01, says=["doStep", "'initialization'", "fmi2ExitInitializationMode"])
    f.exitInitializationMode()
    _refused(host, f.exitInitializationMode, says=["'stepping'"])
    name, value = FIXED[host.model]
    with pytest.raises(FMICallException) as exc:
        host.set(**{name: value})
    assert exc.value.status == FMI_ERROR and f"parameter {name} is fixed" in host.errors()[-1]
    f.doStep(0.0, 0.01)                                        # the right calls still work
    f.terminate()
    _refused(host, f.doStep, 0.01, 0.01, says=["'terminated'"])
    _refused(host, f.terminate, says=["'terminated'"])
    with pytest.raises(FMICallException) as exc:
        host.set(**{name: value})
    assert exc.value.status == FMI_ERROR and "after fmi2Terminate" in host.errors()[-1]
    f.reset()                                                  # back to the start
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    f.doStep(0.0, 0.01)


@pytest.mark.parametrize("start, stop, says", [
    (math.nan, None, "startTime = nan"),
    (math.inf, None, "startTime = inf"),
    (0.0, math.nan, "stopTime = nan"),
    (10.0, 5.0, "stopTime = 5.0 s; expected a finite time >= startTime = 10.0 s"),
])
def test_setup_experiment_needs_a_finite_start_and_a_later_stop(host, start, stop, says):
    _refused(host, host.fmu.setupExperiment, None, start, stop, says=[says])
    host.fmu.setupExperiment(startTime=2.0)                    # nothing changed: it can be set up now
    host.fmu.enterInitializationMode()
    host.fmu.exitInitializationMode()
    host.fmu.doStep(2.0, 0.01)


@pytest.mark.parametrize("t, h, says", [
    (math.nan, 0.01, "currentCommunicationPoint is not a finite time"),
    (math.inf, 0.01, "currentCommunicationPoint is not a finite time"),
    (-math.inf, 0.01, "currentCommunicationPoint is not a finite time"),
    (0.03, 0.0, "0 < h < inf"),
    (0.03, -0.01, "0 < h < inf"),
    (0.03, math.nan, "0 < h < inf"),
    (0.03, math.inf, "0 < h < inf"),
    (1.0, 0.01, "the FMU is at t = 0.03 s"),                   # skipping ahead
    (0.02, 0.01, "the FMU is at t = 0.03 s"),                  # repeating a step
    (0.03 * (1 + 1e-7), 0.01, "relative tolerance 1e-09"),
])
def test_a_step_with_bad_arguments_is_an_error_and_the_fmu_steps_on(host, t, h, says):
    host.init()
    for k in range(3):
        host.fmu.doStep(0.01 * k, 0.01)
    y = host.get(OUTPUT[host.model])
    _refused(host, host.fmu.doStep, t, h, says=[says])
    assert host.get(OUTPUT[host.model]) == y
    host.fmu.doStep(0.03 * (1 + 1e-12), 0.01)                  # the FMU's time, to rounding
    host.fmu.doStep(0.04, 0.01)


def test_after_set_fmu_state_the_restored_time_is_the_current_one(host):
    host.init()
    host.fmu.doStep(0.0, 0.01)
    state = host.fmu.getFMUState()
    for k in range(1, 5):
        host.fmu.doStep(0.01 * k, 0.01)
    host.fmu.setFMUState(state)
    _refused(host, host.fmu.doStep, 0.05, 0.01, says=["the FMU is at t = 0.01 s", "to go ahead"])
    host.fmu.doStep(0.01, 0.01)
    host.fmu.freeFMUState(state)


def test_a_step_can_start_at_any_setup_start_time(host):
    host.init(start_time=-5.0)
    _refused(host, host.fmu.doStep, 0.0, 0.01, says=["the FMU is at t = -5.0 s"])
    host.fmu.doStep(-5.0, 0.01)


def test_under_pythonfmus_binary_the_refusals_are_false_and_latched(tmp_path):
    """pythonfmu's binary reads doStep's result as a bool and ignores the other calls' statuses:
    a refused doStep is False (fmi2Discard), a refused lifecycle call is reported by the next
    doStep."""
    from parafoil_cosim.fmus import build as fmu_build

    (tmp_path / "vehicle.json").write_bytes(fmu_build.vehicle_json())
    s = Parafoil9DOF(instance_name="p", resources=str(tmp_path))
    assert s.exit_initialization_mode() == Fmi2Status.error
    s.setup_experiment(0.0)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    assert s.do_step(0.0, 0.01) is False                      # the latched exitInitializationMode refusal
    assert any("fmi2ExitInitializationMode called in mode 'instantiated'" in m.msg for m in s.log_queue)
    assert s.do_step(0.5, 0.01) is False                      # not at the FMU's time
    assert s.do_step(0.0, 0.01) is True
    own = Parafoil9DOF(instance_name="q", resources=str(tmp_path), fmi_binary="test")
    assert own.do_step(0.0, 0.01) == Fmi2Status.error          # the project's binary: an int status


def test_the_lifecycle_table_is_fmi_2_0s():
    assert common.LIFECYCLE["fmi2SetupExperiment"] == ((common.INSTANTIATED,), common.EXPERIMENT)
    assert common.LIFECYCLE["fmi2EnterInitializationMode"] == ((common.EXPERIMENT,), common.INITIALIZATION)
    assert common.LIFECYCLE["fmi2ExitInitializationMode"] == ((common.INITIALIZATION,), common.STEPPING)
    assert common.LIFECYCLE["fmi2Terminate"][1] == common.TERMINATED


def test_a_direct_slave_refuses_a_step_at_another_time(resources):
    s = direct_slave(resources)
    assert s.do_step(0.0, 0.01) is True
    assert s.do_step(0.0, 0.01) is False                      # repeated
    assert any("the FMU is at t = 0.01 s" in m.msg for m in s.log_queue)
    assert s.do_step(0.01, 0.01) is True


@pytest.fixture(scope="module")
def resources(tmp_path_factory):
    from parafoil_cosim.fmus import build as fmu_build

    d = tmp_path_factory.mktemp("resources")
    (d / "vehicle.json").write_bytes(fmu_build.vehicle_json())
    return d
