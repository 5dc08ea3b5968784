"""The flights the build profiles the compiled modules on (orchestration/profile_flights.py).

Code they never reach is compiled as cold (optimised for size, which runs slower),
so they must reach every unit kind and mode the built-in scenarios fly; and a flight that fails
makes the build fall back to binaries without a profile, so every one of them must fly.
"""

import subprocess
import sys

import pytest

from parafoil_cosim.orchestration import profile_flights
from parafoil_cosim.orchestration.scenarios import builtin_scenarios, load_scenario


def test_flights_reach_every_unit_kind_and_mode_of_the_builtin_scenarios():
    specs = profile_flights.specs()
    flown = {kind for s in specs for kind in s.system.components.values()}
    builtin = {kind for name in builtin_scenarios() for kind in load_scenario(name).system.components.values()}
    assert builtin <= flown, f"no profile flight steps {sorted(builtin - flown)}"

    def values(instance, name):
        return {s.parameters.get(instance, {}).get(name) for s in specs}

    # every control mode of the NDI controller: open loop, yaw rate, heading, guidance
    assert {0, 1, 2, 3} <= values("controller", "mode")
    # the landing guidance with and without the sensor unit's errors
    assert {"ideal", "typical"} <= values("sensors", "suite")
    # the brake actuator's lag, and the turbulence filters
    assert any(v for v in values("parafoil", "brake_time_constant") if v)
    assert values("wind", "turbulence") - {None, "none"}
    # both plants in closed loop with the landing guidance
    guided = {s.system.components["parafoil"] for s in specs if s.parameters["controller"].get("mode") == 3}
    assert guided == {"Parafoil9DOF", "Parawing6DOF"}


@pytest.mark.parametrize("args", [["1"], ["2", "2"], ["a", "2"], ["0", "1", "2"], ["-1", "2"]])
def test_bad_arguments_are_refused_by_name(args, capsys):
    assert profile_flights.main(args) == 2
    err = capsys.readouterr().err
    assert repr(" ".join(args)) in err and "SHARE COUNT" in err


@pytest.mark.slow
def test_every_flight_flies_as_the_build_runs_it():
    # as the build runs them: a fresh interpreter, the module's command line, one share of two
    for share in (0, 1):
        r = subprocess.run([sys.executable, "-m", "parafoil_cosim.orchestration.profile_flights", str(share), "2"],
                           capture_output=True, text=True, timeout=600)
        assert r.returncode == 0, r.stderr[-2000:]


def test_no_installed_binary_is_instrumented():
    # an instrumented binary would count every step and write its counts into whatever folder
    # it runs in (an FMU host's, a user's), so only the build's own first compile may have them
    from pathlib import Path

    import parafoil_cosim.models as models
    import parafoil_cosim.orchestration as orchestration
    binaries = [f for pkg in (models, orchestration) for folder in pkg.__path__
                for f in Path(folder).glob("*.so")]
    instrumented = [f.name for f in binaries if b"__gcov_" in f.read_bytes()]
    assert not instrumented, f"instrumented binaries installed: {instrumented}"
