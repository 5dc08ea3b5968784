"""The compiled modules: in use where they were built, the same code as their source, and
never mixed up with another copy of the package (the FMUs bundle the package under names of
their own, in the host's process)."""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

import parafoil_cosim.models as models
from parafoil_cosim.fmus import native_build
from parafoil_cosim.models import compiled

MODELS_DIR = Path(models.__file__).parent
PURE = os.environ.get("PARAFOIL_COSIM_PURE_PYTHON", "") in ("1", "true", "yes")
BUILT = compiled.binary_of(MODELS_DIR / "eq4.py") is not None


def _run(code: str, cwd: Path):
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def test_every_listed_module_runs_from_its_current_binary_where_a_compiler_was_there():
    if PURE:
        pytest.skip("PARAFOIL_COSIM_PURE_PYTHON=1: nothing is compiled")
    if not BUILT and native_build.compiler_command() is None:
        pytest.skip("no C compiler here")
    import importlib
    for name in compiled.MODELS:
        source = MODELS_DIR / f"{name}.py"
        assert compiled.binary_of(source) is not None, f"{name} was not compiled"
        assert compiled.is_current(source), f"the binary of {name} is not the one compiled from {name}.py"
        assert compiled.is_compiled(importlib.import_module(f"parafoil_cosim.models.{name}")), name


def test_the_fmus_adapter_is_compiled_from_its_source_where_a_compiler_was_there():
    """fmus/common.py, compiled into the models folder under its name inside the FMUs, and
    stamped with the digest of the text it was compiled from (the FMI 2.0 FMUs' text)."""
    if PURE:
        pytest.skip("PARAFOIL_COSIM_PURE_PYTHON=1: nothing is compiled")
    if not BUILT and native_build.compiler_command() is None:
        pytest.skip("no C compiler here")
    folder, name = compiled.ADAPTER_SOURCE
    source = MODELS_DIR.parent / folder / f"{name}.py"
    inside = MODELS_DIR / f"{compiled.ADAPTER}.py"       # where the FMU build writes its text
    assert compiled.binary_of(inside) is not None
    assert inside.with_suffix(compiled.STAMP_SUFFIX).read_text(encoding="ascii").strip() == \
        compiled.source_digest(source)


@pytest.mark.skipif(not BUILT, reason="the package is not compiled here")
def test_a_bundled_copy_imports_its_own_modules_and_leaves_the_hosts_alone(tmp_path):
    """A copy of the package under another name, loaded after the host's modules (as an FMU is
    in our master's process): its compiled modules import the copy's siblings, it enters no
    module under the host's names, and the host's later imports get the host's modules."""
    shutil.copytree(MODELS_DIR, tmp_path / "pfc_copy", ignore=shutil.ignore_patterns("__pycache__"))
    r = _run(f"""
        import sys
        import parafoil_cosim.models.errors as host_errors
        import parafoil_cosim.models.trim                 # host modules loaded first
        sys.path.insert(0, {str(tmp_path)!r})
        import pfc_copy.components as c
        import pfc_copy.controller as k
        copy_errors = sys.modules["pfc_copy.errors"]
        assert c.ModelInputError is copy_errors.ModelInputError
        assert c.ModelInputError is not host_errors.ModelInputError
        onboard = k.onboard_model(None)                   # imports .vehicle lazily, inside a function
        assert type(onboard) is k.ParafoilOnboard
        assert "pfc_copy.vehicle" in sys.modules
        for name, mod in list(sys.modules.items()):
            if name.startswith("parafoil_cosim."):
                assert "pfc_copy" not in str(getattr(mod, "__file__", "")), name
        import parafoil_cosim.models.parawing as host_parawing
        assert "pfc_copy" not in str(host_parawing.PARAWING40_FILE), host_parawing.PARAWING40_FILE
        assert host_parawing.PARAWING40_FILE.is_file()
        print("ok")
    """, tmp_path)
    assert r.stdout.strip() == "ok"


@pytest.mark.skipif(not BUILT, reason="the package is not compiled here")
def test_an_edited_source_wins_over_its_stale_binary(tmp_path):
    copy = tmp_path / "pfc_edited"
    shutil.copytree(MODELS_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    src = copy / "atmosphere.py"
    src.write_text(src.read_text() + "\nEDITED_HERE = 42\n")
    r = _run(f"""
        import sys, warnings
        sys.path.insert(0, {str(tmp_path)!r})
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            import pfc_edited.atmosphere as a
            import pfc_edited.wind as w                   # unedited: its binary
        assert a.EDITED_HERE == 42 and a.__file__.endswith("atmosphere.py"), a.__file__
        assert not w.__file__.endswith(".py"), w.__file__
        messages = [str(x.message) for x in caught]
        assert any("atmosphere does not match atmosphere.py" in m for m in messages), messages
        print("ok")
    """, tmp_path)
    assert r.stdout.strip() == "ok"


def _plain_copy(module_name: str):
    """The module's Python source loaded as a second, uncompiled module of the same package."""
    import importlib.util
    source = MODELS_DIR / f"{module_name}.py"
    spec = importlib.util.spec_from_file_location(f"parafoil_cosim.models._plain_{module_name}", source)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod            # dataclasses look their module up while it executes
    try:
        spec.loader.exec_module(mod)
    finally:
        del sys.modules[spec.name]
    return mod


def test_the_typed_guidance_geometry_is_its_python_source_bit_for_bit():
    """The guidance's pure geometry is typed for the compiler (C doubles and libm); Python's
    math calls the same libm, so the compiled functions return the very same floats as the
    source run by the interpreter, over headings, winds and airspeeds of every quadrant."""
    import numpy as np

    from parafoil_cosim.models import guidance
    plain = _plain_copy("guidance")
    assert not compiled.is_compiled(plain)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        course, n, e, pn, pe = rng.uniform(-7.0, 7.0), *rng.normal(0.0, 300.0, 4)
        va, wn, we = rng.uniform(0.0, 15.0), *rng.normal(0.0, 6.0, 2)
        h_from, h_to, z0 = rng.uniform(0.0, 600.0), rng.uniform(0.0, 30.0), rng.choice([0.0, 0.05, 2.0])
        for f, args in (("bearing", (n, e, pn, pe)),
                        ("wind_corrected_heading", (course, va, wn, we)),
                        ("ground_speed_along", (course, va, wn, we)),
                        ("line_following_course", (n, e, pn, pe, course, 1 / 40, 1.05)),
                        ("log_shear_mean_factor", (h_from, h_to, z0))):
            assert getattr(guidance, f)(*args) == getattr(plain, f)(*args), (f, args)


def test_the_typed_control_laws_are_their_python_source_bit_for_bit():
    """The NDI laws' arithmetic is typed for the compiler (C doubles, libm, Python's float
    modulo): the compiled functions return the very floats of the source run by the
    interpreter, over every quadrant of heading error, bank angles through the cos phi floor,
    singular and regular inversions (NaN effectiveness too), clipped and free brakes, and
    observer steps down to zero."""
    import math

    import numpy as np

    from parafoil_cosim.models import controller
    plain = _plain_copy("controller")
    assert not compiled.is_compiled(plain)
    rng = np.random.default_rng(11)
    nan = math.nan
    for _ in range(3000):
        psi_cmd, psi_p = rng.uniform(-20.0, 20.0, 2)
        phi_p = rng.choice([rng.uniform(-1.6, 1.6), math.pi / 2, -math.pi / 2 + 1e-4, 0.0])
        theta_p, q_p, r_p, r_cmd, r_dot = rng.normal(0.0, 0.4, 5)
        r0, r_odd, r_even = rng.choice([nan, 0.0, rng.normal()]), *rng.normal(0.0, 1.5, 2)
        b, thr = rng.choice([-1.4, 0.3, 2.0]), rng.choice([0.0, 0.05, 0.5])
        d_max, omega, dt = rng.uniform(0.0, 0.5), rng.uniform(0.0, 50.0), rng.choice([0.0, -1.0, 1e-9, 0.01, 3.0])
        for f, args in (("wrap_angle", (psi_cmd - psi_p,)),
                        ("wrap_angle", (rng.choice([-math.pi, math.pi, 3 * math.pi, -0.0, 0.0]),)),
                        ("heading_law", (psi_cmd, psi_p, phi_p, theta_p, q_p, omega)),
                        ("heading_law", (psi_cmd, psi_p, phi_p, theta_p, q_p, omega, 0.3)),
                        ("yaw_rate_law", (r_cmd, r_p, omega, r_dot)),
                        ("invert_yaw_affine", (r_dot, r0, r_odd, r_even, b, thr)),
                        ("clip_brake", (r_dot, d_max)),
                        ("observer_gain", (omega, dt))):
            ours, theirs = getattr(controller, f)(*args), getattr(plain, f)(*args)
            assert np.array_equal(np.asarray(ours, dtype=object).astype(float),
                                  np.asarray(theirs, dtype=object).astype(float), equal_nan=True), (f, args)
            assert np.signbit(np.asarray(ours, dtype=float)).tolist() == \
                np.signbit(np.asarray(theirs, dtype=float)).tolist(), (f, args)


ORCHESTRATION_DIR = MODELS_DIR.parent / "orchestration"


def test_the_masters_fmi_calls_from_c_are_in_use_where_a_compiler_was_there():
    from parafoil_cosim.orchestration import master
    if PURE:
        pytest.skip("PARAFOIL_COSIM_PURE_PYTHON=1: nothing is compiled")
    if not BUILT and native_build.compiler_command() is None:
        pytest.skip("no C compiler here")
    for name in compiled.ORCHESTRATION_PYX:
        source = ORCHESTRATION_DIR / f"{name}.pyx"
        assert compiled.binary_of(source) is not None and compiled.is_current(source), name
    assert master.fmi_calls() is not None


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_fmi_calls_from_c_give_the_flight_ctypes_gives_and_its_errors(built_fmus, built_fmus3, fmi_version,
                                                                      monkeypatch):
    """The master's units call the FMUs from C (orchestration/fmi_calls.pyx) where it is compiled and
    through ctypes where not: the same flight bit for bit, and the same error, naming the call and
    its status, when a unit refuses a step."""
    from parafoil_cosim.orchestration import master
    from parafoil_cosim.orchestration.runspec import RunSpec
    from parafoil_cosim.orchestration.scenarios import load_scenario
    if master.fmi_calls() is None:
        pytest.skip("the FMI calls from C are not compiled here")
    folder = str(next(iter((built_fmus if fmi_version == 2 else built_fmus3).values())).parent)
    spec = load_scenario("heading-tracking").with_overrides(fmus=folder, stop=20, fmi_version=fmi_version)
    # a glide from 5 m: below the ground the wind unit's height input (>= 0) fails the step
    below = RunSpec(system="default", parameters={"controller": {"mode": 0}, "parafoil": {"h0": 5.0}},
                    stop_time=3.0, step=0.01, fmus=folder, fmi_version=fmi_version)
    flights, errors = [], []
    for calls in (master.fmi_calls(), None):
        monkeypatch.setattr(master, "_FMI_CALLS", [calls])
        sim = master.CoSimulation(spec, progress=False)
        sim.load()
        sim.instantiate()
        assert all((type(getattr(u, "_calls", None)).__name__ == "FmiCalls") == (calls is not None)
                   for u in sim.units.values())
        sim.abort()
        r = master.run(spec, progress=False)
        flights.append((r.columns, r.time, r.data))
        with pytest.raises(master.CoSimError) as info:
            master.run(below, progress=False)
        errors.append(str(info.value))
    (cols_c, t_c, y_c), (cols_p, t_p, y_p) = flights
    assert cols_c == cols_p and (t_c == t_p).all() and (y_c == y_p).all()
    assert errors[0] == errors[1], errors
    assert f"fmi{fmi_version}DoStep returned fmi{fmi_version}Discard" in errors[0], errors[0]


def test_the_recorded_row_from_c_holds_what_numpys_assignment_stores():
    """`fmi_calls.store_row` (the master's recording of a row from C) against numpy's own
    assignment of the same lists: the same doubles for floats, ints, bools and numpy scalars,
    a refusal of what is not a number, and of a row that does not fit the buffer."""
    import numpy as np

    from parafoil_cosim.orchestration import master
    calls = master.fmi_calls()
    if calls is None:
        pytest.skip("the master's calls from C are not compiled here")
    first = [0.1, -2.5e-300, 3, True, np.float64(7.25), -0.0, float("nan"), 1e308]
    rest = [np.float32(0.3), 5]
    ours, numpys = np.zeros((3, 12)), np.zeros((3, 12))
    calls.store_row(ours, 1, first, rest)
    numpys[1, :len(first)] = first
    numpys[1, len(first):len(first) + len(rest)] = rest
    assert ours.tobytes() == numpys.tobytes()
    with pytest.raises(TypeError):
        calls.store_row(ours, 0, [1.0, "x"], [])
    with pytest.raises(IndexError, match="does not fit"):
        calls.store_row(ours, 3, first, rest)
    with pytest.raises(IndexError, match="does not fit"):
        calls.store_row(ours, 0, first * 2, rest)


def test_the_input_range_sweep_decides_as_pythons_comparisons_compiled_and_plain():
    """`input_ranges.within` and `finite` (the per-step input checks' sweep, compiled with C
    doubles) against Python's own comparisons and math.isfinite, on random values, the ends of
    the ranges, NaN, the infinities, ints and bools, in the binary and in the plain source."""
    import math
    import random

    from parafoil_cosim.models import input_ranges
    big = sys.float_info.max
    rng = random.Random(7)
    cases = []
    for _ in range(400):
        n = rng.randint(0, 6)
        lo = tuple(rng.choice([-big, rng.uniform(-10, 0), 0.0, 1]) for _ in range(n))
        hi = tuple(max(a, rng.choice([big, rng.uniform(0, 10), 0.0, 3])) for a in lo)
        vals = tuple(rng.choice([rng.uniform(-12, 12), a, b, math.nan, math.inf, -math.inf, 2, True, -0.0,
                                 math.nextafter(a, -math.inf), math.nextafter(b, math.inf)])
                     for a, b in zip(lo, hi))
        cases.append((vals, lo, hi))
    for module in (input_ranges, _plain_copy("input_ranges")):
        for vals, lo, hi in cases:
            expected = all(a <= v <= b for v, a, b in zip(vals, lo, hi))
            assert module.within(vals, lo, hi) is expected, (module, vals, lo, hi)
            assert module.finite(vals) is all(math.isfinite(v) for v in vals), (module, vals)
