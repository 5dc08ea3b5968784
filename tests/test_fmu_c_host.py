"""A C program (tests/fmu_c_host/host.c, compiled here with gcc) runs the FMUs.

This is the recipe of fmus/host_env.py in action: LD_PRELOAD of libpython, PYTHONHOME,
PYTHONPATH, and a file:/// resource URI. Expected: Parafoil9DOF glides as the brief says,
about 4.4 m/s descent, so h drops about 4.4 m in 100 steps of 0.01 s; WindAtmosphere gives
the US Standard Atmosphere density at its start height of 1000 m (1.1117 kg/m3).
"""

from __future__ import annotations

import io
import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description

from parafoil_cosim.fmus.host_env import host_env, print_host_env

HOST_C = Path(__file__).parent / "fmu_c_host" / "host.c"

pytestmark = [
    pytest.mark.skipif(shutil.which("gcc") is None, reason="gcc not available"),
    pytest.mark.skipif(host_env().libpython is None, reason="this Python has no shared libpython"),
]


@pytest.fixture(scope="module")
def c_host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("c_host") / "host"
    subprocess.run(["gcc", "-O1", "-Wall", "-Werror", "-o", str(exe), str(HOST_C), "-ldl"],
                   check=True, capture_output=True, text=True)
    return exe


def _unpack(fmu, d):
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(d)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    return d, md.guid, vr, md.coSimulation.modelIdentifier


@pytest.fixture(scope="module")
def unpacked(built_fmus, tmp_path_factory):
    return _unpack(built_fmus["Parafoil9DOF"], tmp_path_factory.mktemp("unpacked"))


def _run(c_host, unpacked, env, steps=100, variable="h"):
    d, guid, vr, model = unpacked
    uri = (d / "resources").as_uri()
    assert uri.startswith("file:///")
    lib = d / "binaries" / "linux64" / f"{model}.so"
    return subprocess.run([str(c_host), str(lib), guid, uri, str(vr[variable]), str(steps), "0.01"],
                          env=env, capture_output=True, text=True, timeout=300)


def test_c_host_steps_the_fmu_and_it_glides(c_host, unpacked):
    r = _run(c_host, unpacked, host_env().environ())
    assert r.returncode == 0, r.stdout + r.stderr
    values = dict(line.split() for line in r.stdout.splitlines() if line.startswith(("start", "end")))
    start, end = float(values["start"]), float(values["end"])
    assert start == 1000.0
    assert start - end == pytest.approx(4.4, abs=0.15)
    assert "done" in r.stdout


def test_c_host_steps_the_wind_fmu(c_host, built_fmus, tmp_path):
    r = _run(c_host, _unpack(built_fmus["WindAtmosphere"], tmp_path), host_env().environ(), variable="rho")
    assert r.returncode == 0, r.stdout + r.stderr
    values = dict(line.split() for line in r.stdout.splitlines() if line.startswith(("start", "end")))
    assert float(values["start"]) == pytest.approx(1.1117, abs=1e-4)
    assert float(values["end"]) == float(values["start"])           # still at 1000 m


def test_without_the_host_environment_the_fmu_cannot_load(c_host, unpacked):
    env = {k: v for k, v in os.environ.items() if k not in ("LD_PRELOAD", "PYTHONHOME", "PYTHONPATH")}
    r = _run(c_host, unpacked, env, steps=1)
    assert r.returncode == 3
    assert "undefined symbol" in r.stderr


def test_print_host_env_gives_shell_exports():
    buf = io.StringIO()
    print_host_env(buf)
    lines = buf.getvalue().splitlines()
    exports = {ln.split("=", 1)[0][len("export "):]: ln for ln in lines if ln.startswith("export ")}
    assert set(exports) == {"LD_PRELOAD", "PYTHONHOME", "PYTHONPATH"}
    assert str(host_env().libpython) in exports["LD_PRELOAD"]
    assert host_env().libpython.name.startswith("libpython3")
