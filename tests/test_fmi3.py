"""The FMI 3.0 builds (build --fmi-version 3): valid, typed, the same model as the FMI 2.0 builds.

Expected values from outside the FMI 3.0 code: the FMI 2.0 builds of the same models (the
interface an FMI 3.0 FMU must keep: units, ranges, start values, dependencies; the results the
master computes with them), the models' own declarations (the Enumerations' items are the
components' choices), fmpy's validator and its simulation loop, and for the C host a Python
host (fmpy) making the same calls.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import c_host  # noqa: E402


@pytest.fixture(scope="module")
def descriptions(built_fmus, built_fmus3):
    from fmpy import read_model_description

    return {m: (read_model_description(str(built_fmus[m])), read_model_description(str(built_fmus3[m])))
            for m in built_fmus3}


def test_every_fmi3_fmu_validates_and_carries_the_fmi3_binary(built_fmus3):
    from fmpy.validation import validate_fmu

    for model, path in built_fmus3.items():
        assert validate_fmu(str(path)) == [], model
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
            assert f"binaries/x86_64-linux/{model}.so" in names
            assert not [n for n in names if n.startswith(("binaries/linux64", "binaries/win", "sources/"))]
            assert b'fmiVersion="3.0"' in zf.read("modelDescription.xml")
            # the adapter's FMI 3.0 text is not the one the installed binary was compiled from:
            # neither that binary nor its stamp travels (the text runs as Python, with no warning)
            adapter = [n for n in names if "/fmu_common." in n]
            assert [n.rsplit("/", 1)[1] for n in adapter] == ["fmu_common.py"], adapter
            assert b"\nFMI_VERSION = 3\n" in zf.read(adapter[0])


def _names(deps):
    return None if deps is None else sorted(d.name for d in deps)     # None: on every known


def test_fmi3_keeps_the_fmi2_interface_and_types_it_better(descriptions):
    """Names, value references, causality, descriptions, units, display units, ranges, start
    values, default experiment and output dependencies as in the FMI 2.0 build."""
    kinds = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean", "String": "String"}
    retyped = {("NDIController", "saturated"): "Boolean", ("NDIController", "singular"): "Boolean",
               ("NDIController", "guidance_phase"): "Int32", ("NDIController", "mode"): "Int32",
               ("WindAtmosphere", "profile"): "Enumeration", ("WindAtmosphere", "turbulence"): "Enumeration",
               ("NDIController", "landing_site"): "Enumeration", ("Sensors", "suite"): "Enumeration",
               ("Sensors", "ahrs_mount"): "Enumeration"}
    for model, (md2, md3) in descriptions.items():
        v3 = {v.name: v for v in md3.modelVariables}
        assert v3["time"].causality == "independent" and v3["time"].unit == "s"
        assert (md3.defaultExperiment.startTime, md3.defaultExperiment.stopTime, md3.defaultExperiment.stepSize) == \
            (md2.defaultExperiment.startTime, md2.defaultExperiment.stopTime, md2.defaultExperiment.stepSize)
        assert md3.coSimulation.canGetAndSetFMUstate and md3.coSimulation.canSerializeFMUstate
        for v in md2.modelVariables:
            w = v3[v.name]
            assert w.type == retyped.get((model, v.name), kinds[v.type]), (model, v.name, w.type)
            assert (w.valueReference, w.causality, w.description) == (v.valueReference, v.causality, v.description)
            if w.type == "Float64":
                assert (w.unit, w.displayUnit, w.min, w.max, w.start) == (v.unit, v.displayUnit, v.min, v.max, v.start)
                assert w.variability == v.variability
            elif w.type == "Int32" and v.type == "Integer":
                assert (w.min, w.max, w.start) == (v.min, v.max, v.start)
        dep2 = {u.variable.name: _names(u.dependencies) for u in md2.outputs}
        dep3 = {u.variable.name: _names(u.dependencies) for u in md3.outputs}
        assert dep3 == dep2, model
        init2 = {u.variable.name: _names(u.dependencies) for u in md2.initialUnknowns}
        init3 = {u.variable.name: _names(u.dependencies) for u in md3.initialUnknowns}
        assert init3 == init2, model


def test_the_enumerations_are_the_components_choices_and_keep_the_start_values(descriptions):
    from parafoil_cosim.models.wind import PROFILE_NAMES, TURBULENCE_LEVELS

    md2, md3 = descriptions["WindAtmosphere"]
    v3 = {v.name: v for v in md3.modelVariables}
    v2 = {v.name: v for v in md2.modelVariables}
    for name, choices in (("profile", PROFILE_NAMES), ("turbulence", TURBULENCE_LEVELS)):
        items = [(i.name, int(i.value)) for i in v3[name].declaredType.items]
        assert items == [(c, k + 1) for k, c in enumerate(choices)]
        assert items[int(v3[name].start) - 1][0] == v2[name].start       # calm, none
    mode = {v.name: v for v in descriptions["NDIController"][1].modelVariables}["mode"]
    assert (mode.type, mode.min, mode.max, mode.start) == ("Int32", "0", "3", "2")   # the four modes


@pytest.mark.slow
def test_the_master_flies_heading_tracking_with_fmi3_as_with_fmi2(built_fmus, built_fmus3):
    """parafoil-cosim run --fmi-version 3: the same flight as FMI 2.0 to 1e-12 (in fact bit for bit)."""
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario

    spec = load_scenario("heading-tracking")
    r2 = run(spec.with_overrides(fmus=str(built_fmus["NDIController"].parent)), progress=False)
    r3 = run(spec.with_overrides(fmus=str(built_fmus3["NDIController"].parent), fmi_version=3), progress=False)
    assert r3.columns == r2.columns and r3.stop_reason == r2.stop_reason
    np.testing.assert_array_equal(r3.time, r2.time)
    assert np.max(np.abs(r3.data - r2.data)) <= 1e-12
    assert r3.provenance["fmus"]["NDIController"]["guid"] != r2.provenance["fmus"]["NDIController"]["guid"]
    # the flags recorded as numbers, as FMI 2.0's Reals: the brake saturates on the 90 deg step
    assert set(np.unique(r3["controller.saturated"])) == {0.0, 1.0}


def test_later_fmi3_runs_in_a_process_instantiate_the_loaded_fmus_afresh(built_fmus3, monkeypatch):
    """As with FMI 2.0: run A, a different run B, A again; the two A's equal bit for bit, and
    only the first run created fmpy objects."""
    import fmpy.fmi3

    from fmpy_objects import fmpy_objects_created
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario

    created = fmpy_objects_created(monkeypatch, fmpy.fmi3.FMU3Slave)
    spec = load_scenario("heading-tracking").with_overrides(
        stop=3.0, fmus=str(built_fmus3["NDIController"].parent), fmi_version=3)
    first = run(spec, progress=False)
    assert len(created) == 3
    other = run(spec.with_overrides(["parafoil.h0=300.0"]), progress=False)
    again = run(spec, progress=False)
    assert len(created) == 3
    assert not np.array_equal(other.data, first.data)
    assert np.array_equal(again.data, first.data)


def test_the_run_refuses_fmus_of_the_other_version(built_fmus):
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.runspec import RunSpecError
    from parafoil_cosim.orchestration.scenarios import load_scenario

    spec = load_scenario("heading-tracking").with_overrides(stop=0.1, fmus=str(built_fmus["NDIController"].parent),
                                                             fmi_version=3)
    with pytest.raises(RunSpecError, match="is an FMI 2.0 FMU; the run asks for FMI 3.0"):
        run(spec, progress=False)
    with pytest.raises(RunSpecError, match="fmi_version"):
        load_scenario("heading-tracking").with_overrides(fmi_version=4)


def _slave(path, name="u"):
    from fmpy import extract, read_model_description
    from fmpy.fmi3 import FMU3Slave

    md = read_model_description(str(path))
    log = []
    fmu = FMU3Slave(guid=md.guid, unzipDirectory=extract(str(path)), modelIdentifier=md.coSimulation.modelIdentifier,
                    instanceName=name)
    fmu.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: log.append((status, msg.decode())))
    return fmu, {v.name: v.valueReference for v in md.modelVariables}, log


def test_state_get_set_and_serialization_restore_the_flight_bit_for_bit(built_fmus3):
    fmu, vr, log = _slave(built_fmus3["Parafoil9DOF"])
    out = [vr[n] for n in ("x_n", "h", "psi_p", "r_p", "alpha_p")]
    fmu.enterInitializationMode(startTime=0.0, stopTime=10.0)
    fmu.setFloat64([vr["delta_a"]], [0.1])
    fmu.exitInitializationMode()

    def fly(t, n):
        for k in range(n):
            fmu.doStep(t + k * 0.01, 0.01)
        return fmu.getFloat64(out)

    fly(0.0, 50)
    state = fmu.getFMUState()
    data = fmu.serializeFMUState(state)
    first = fly(0.5, 50)
    fmu.setFMUState(state)
    assert fly(0.5, 50) == first
    fmu.setFMUState(fmu.deserializeFMUState(data))
    assert fly(0.5, 50) == first
    from fmpy.fmi1 import FMICallException
    bad = bytearray(data)
    bad[len(bad) // 2] ^= 0x5A
    with pytest.raises(FMICallException):
        fmu.deserializeFMUState(bytes(bad))
    assert "fmi3DeserializeFMUState" in log[-1][1] and "checksum" in log[-1][1]
    assert fly(1.0, 1) != first                      # it flies on
    fmu.freeFMUState(state)
    fmu.terminate()
    fmu.freeInstance()


def test_bad_input_is_refused_as_in_the_fmi2_build_and_names_what_was_expected(built_fmus3):
    from fmpy.fmi1 import FMICallException

    fmu, vr, log = _slave(built_fmus3["WindAtmosphere"])
    with pytest.raises(FMICallException) as exc:          # an Enumeration item that does not exist
        fmu.setInt64([vr["profile"]], [9])
    assert exc.value.status == 2 and "1 = calm" in log[-1][1] and "8 = table" in log[-1][1]
    fmu.setInt64([vr["profile"]], [2])                    # constant
    fmu.setFloat64([vr["wind_speed"]], [5.0])
    fmu.setFloat64([vr["wind_from"]], [0.0])
    fmu.enterInitializationMode(startTime=0.0, stopTime=1.0)
    fmu.exitInitializationMode()
    assert fmu.getInt64([vr["profile"]]) == [2]
    assert fmu.getFloat64([vr["wind_n"]]) == [-5.0]       # from the north: blowing south
    with pytest.raises(FMICallException) as exc:          # a fixed parameter while stepping
        fmu.setFloat64([vr["wind_speed"]], [1.0])
    assert exc.value.status == 3 and "wind_speed is fixed" in log[-1][1]
    with pytest.raises(FMICallException) as exc:          # a step that does not start at the FMU's time
        fmu.doStep(0.5, 0.01)
    assert exc.value.status == 3 and "the FMU is at t = 0.0 s" in log[-1][1]
    with pytest.raises(FMICallException) as exc:          # a Float64 call on an Enumeration
        fmu.setFloat64([vr["profile"]], [1.0])
    assert exc.value.status == 3 and "setFloat64: value reference 0 is variable profile of type Enumeration" \
        in log[-1][1]
    fmu.setFloat64([vr["h"]], [float("nan")])
    with pytest.raises(FMICallException) as exc:          # a NaN input: the step is discarded
        fmu.doStep(0.0, 0.01)
    assert exc.value.status == 2 and "h = nan" in log[-1][1]
    assert not [m for _s, m in log if "fmi2" in m]        # every message names FMI 3.0 functions
    fmu.terminate()
    fmu.freeInstance()


def test_the_cross_check_artefacts_reproduce_in_fmpy(built_fmus, built_fmus3, tmp_path):
    """parafoil-cosim cross-check: every FMU of both versions in the FMI Cross-Check layout; fmpy's
    own checks pass, and fmpy stepping each FMU alone with the options and inputs computes the
    reference (from the master's direct backend) to rounding."""
    from fmpy import simulate_fmu
    from fmpy.cross_check import validate_result
    from fmpy.cross_check.validate_vendor_repo import validate_test_fmu
    from fmpy.util import read_csv, read_ref_opt_file

    from parafoil_cosim.orchestration.cli import main

    for version, fmus in ((2, built_fmus), (3, built_fmus3)):
        (tmp_path / "fmus" / f"fmi{version}").mkdir(parents=True)
        for m, p in fmus.items():
            shutil.copy(p, tmp_path / "fmus" / f"fmi{version}" / p.name)
    assert main(["cross-check", "--out", str(tmp_path / "xc"), "--fmus", str(tmp_path / "fmus")]) == 0
    folders = sorted(p.parent for p in (tmp_path / "xc" / "fmus").rglob("*_ref.csv"))
    assert len(folders) == 2 * len(built_fmus3)
    for d in folders:
        model = d.name
        assert validate_test_fmu(str(d)) == [], d
        opt = read_ref_opt_file(str(d / f"{model}_ref.opt"))
        ref = read_csv(str(d / f"{model}_ref.csv"))
        inputs = read_csv(str(d / f"{model}_in.csv")) if (d / f"{model}_in.csv").is_file() else None
        res = simulate_fmu(str(d / f"{model}.fmu"), start_time=opt["StartTime"], stop_time=opt["StopTime"],
                           output_interval=opt["StepSize"], input=inputs, output=list(ref.dtype.names[1:]))
        assert validate_result(res, ref, opt["StartTime"], opt["StopTime"]) is None, d
        np.testing.assert_array_equal(res["time"], ref["time"])
        for name in ref.dtype.names[1:]:
            # fmpy's step is t_(k+1) - t_k, a few ulps from the master's h: rounding, no more
            np.testing.assert_allclose(res[name].astype(float), ref[name], rtol=1e-9, atol=1e-9,
                                       err_msg=f"{d}: {name}")


# ----- the FMI 3.0 binary in a C host with no Python prepared -----------------------------------

@pytest.fixture(scope="module")
def host3(tmp_path_factory):
    if shutil.which("gcc") is None:
        pytest.skip("gcc is needed to compile the C host")
    return c_host.compile_host(tmp_path_factory.mktemp("host3"), c_host.HOST3_C)


@pytest.fixture(scope="module")
def controller3(built_fmus3, tmp_path_factory):
    from fmpy import read_model_description

    root = tmp_path_factory.mktemp("ndi3")
    with zipfile.ZipFile(built_fmus3["NDIController"]) as zf:
        zf.extractall(root)
    md = read_model_description(str(built_fmus3["NDIController"]))
    return root, md.guid, {v.name: v.valueReference for v in md.modelVariables}


def _script(vr):
    """Heading command in mode 2 with the plant's states held, a state saved after 50 steps."""
    lines = ["instantiate c1", "tstate", "init 0 2", f"seti {vr['mode']} 2", f"setf {vr['psi_cmd']} 1.5",
             f"setf {vr['u_c']} 12.0", f"setf {vr['w_c']} 4.0", f"setf {vr['theta_p']} -0.1", "exit"]
    outs = " ".join(str(vr[n]) for n in ("delta_a", "r_cmd_used", "psi_cmd_used", "d_hat"))
    for k in range(100):
        if k == 50:
            lines.append("save")
        lines += [f"step {k * 0.01!r} 0.01", f"getf {outs}", f"getb {vr['saturated']} {vr['singular']}",
                  f"geti {vr['guidance_phase']}"]
    lines.append("restore")
    for k in range(50, 100):
        lines += [f"step {k * 0.01!r} 0.01", f"getf {outs}"]
    return lines + ["corrupt", "restore", "tstate", "terminate", "free"]


def _python_replay(path, lines):
    """The same calls through fmpy in this process: the expected values."""
    fmu, _vr, _log = _slave(path, "c1")
    out, saved = [], None
    for line in lines:
        cmd, *args = line.split()
        if cmd == "init":
            fmu.enterInitializationMode(startTime=float(args[0]), stopTime=float(args[1]))
        elif cmd == "exit":
            fmu.exitInitializationMode()
        elif cmd == "seti":
            fmu.setInt32([int(args[0])], [int(float(args[1]))])
        elif cmd == "setf":
            fmu.setFloat64([int(args[0])], [float(args[1])])
        elif cmd == "step":
            fmu.doStep(float(args[0]), float(args[1]))
            out.append(f"step {float(args[0])!r} {float(args[0]) + float(args[1])!r}")
        elif cmd == "getf":
            out += [f"get f {v} {x!r}" for v, x in zip(args, fmu.getFloat64([int(a) for a in args]))]
        elif cmd == "getb":
            out += [f"get b {v} {int(x)}" for v, x in zip(args, fmu.getBoolean([int(a) for a in args]))]
        elif cmd == "geti":
            out += [f"get i {v} {x}" for v, x in zip(args, fmu.getInt32([int(a) for a in args]))]
        elif cmd == "save":
            saved = fmu.serializeFMUState(fmu.getFMUState())
        elif cmd == "restore" and saved is not None:
            fmu.setFMUState(fmu.deserializeFMUState(saved))
            saved = None
    fmu.terminate()
    fmu.freeInstance()
    return out


def _normalize(line):
    """A get or step line with its number as a float (C's %.17g and Python's repr agree on the value)."""
    parts = line.split()
    if parts[0] == "step":
        return ("step", float(parts[1]), float(parts[2]))
    return tuple(parts[:3]) + (float(parts[3]),)


@pytest.mark.parametrize("thread", [False, True], ids=["main thread", "worker thread"])
def test_the_fmi3_binary_in_a_c_host_without_python_equals_a_python_host(host3, controller3, built_fmus3, thread):
    """From a clean environment the binary starts a Python itself; the values equal fmpy's bit for
    bit; the calling thread (the host's main thread, or a worker thread it started, as libcosim
    steps its units) keeps one Python thread state; a restored state replays the same steps; a
    corrupted one is refused with the reason and the host goes on."""
    root, guid, vr = controller3
    lines = _script(vr)
    r = subprocess.run([str(host3), str(root / "binaries" / "x86_64-linux" / "NDIController.so"), guid,
                        str(root / "resources") + "/"] + (["thread"] if thread else []),
                       input="\n".join(lines) + "\n", capture_output=True, text=True, env=c_host.clean_env(),
                       timeout=300)
    assert r.returncode == 0, r.stderr
    got = r.stdout.splitlines()
    # the one failure is the corrupted state's; fmi3DoStep's flags stay false
    assert [ln for ln in got if ln.startswith(("status", "flags"))] == ["status restore 3"]
    assert any("started by the FMU" in ln for ln in got if ln.startswith("log 0"))
    assert any(ln.startswith("log 3 logStatusError fmi3DeserializeFMUState") for ln in got)
    (first, last) = [ln for ln in got if ln.startswith("tstate")]
    assert first == last and int(first.split()[1]) > 0
    values = [_normalize(ln) for ln in got if ln.startswith(("get ", "step "))]
    assert values == [_normalize(ln) for ln in _python_replay(built_fmus3["NDIController"], lines)]
    # the restored pass repeats the steps after the save exactly
    steps = [v for v in values if v[0] == "get" and v[1] == "f"]
    assert steps[-50 * 4:] == [v for i, v in enumerate(steps[:100 * 4]) if i >= 50 * 4]


@pytest.mark.parametrize("path, says", [("/nonexistent/resources/", "does not exist"),
                                        ("", "resourcePath is empty")])
def test_a_bad_resource_path_gives_a_null_instance_and_the_reason(host3, controller3, path, says):
    root, guid, _vr = controller3
    r = subprocess.run([str(host3), str(root / "binaries" / "x86_64-linux" / "NDIController.so"), guid, path],
                       input="instantiate c1\n", capture_output=True, text=True, env=c_host.clean_env(), timeout=60)
    assert r.returncode == 0 and "instance null" in r.stdout
    (line,) = [ln for ln in r.stdout.splitlines() if ln.startswith("log")]
    assert line.startswith("log 3 logStatusError fmi3InstantiateCoSimulation:") and says in line, line


@pytest.mark.slow
def test_memory_per_instantiate_free_cycle_stays_below_2_kB(host3, built_fmus3, tmp_path):
    """1000 cycles of instantiate, initialize, one step, terminate, free of the wind FMU, after
    300 to warm up, in a C host: the FMI 3.0 entry points free what they allocate, as the FMI
    2.0 ones do (pythonfmu's FMI 2.0 binary grew 14-30 kB per cycle, linearly)."""
    from fmpy import read_model_description

    with zipfile.ZipFile(built_fmus3["WindAtmosphere"]) as zf:
        zf.extractall(tmp_path)
    guid = read_model_description(str(built_fmus3["WindAtmosphere"])).guid
    r = subprocess.run([str(host3), str(tmp_path / "binaries" / "x86_64-linux" / "WindAtmosphere.so"), guid,
                        str(tmp_path / "resources") + "/"], input="cycles 1000 300\n", capture_output=True,
                       text=True, env=c_host.clean_env(), timeout=600)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    per_cycle = float(r.stdout.split("bytes_per_cycle")[1].split()[0])
    assert per_cycle < 2048, r.stdout[-500:]
