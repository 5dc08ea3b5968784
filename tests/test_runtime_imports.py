"""What the FMUs import at run time: the plant and the controller need the standard library only.

The FMUs run inside a host's embedded Python, and what they import the user must install.
The plant (`models.components.ParafoilComponent`) and the controller
(`models.components.ControllerComponent`, with `models.controller` and `models.guidance`)
are created, initialized (trimmed start and release; heading and guidance modes), stepped
and their state got, serialised and set in a fresh interpreter whose import system refuses
numpy and scipy; they must give the same numbers as with numpy importable, and leave
neither in sys.modules. The wind component keeps numpy (its turbulence generator and saved
states depend on it) and must fail cleanly, naming numpy, when numpy is refused.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import pytest

_SCRIPT = textwrap.dedent('''
    import json, math, sys

    REFUSED = ("numpy", "scipy")

    class Refuse:
        """A meta-path finder in front of all others: numpy and scipy cannot be imported."""

        @staticmethod
        def find_spec(name, path=None, target=None):
            if name.partition(".")[0] in REFUSED:
                raise ModuleNotFoundError(f"No module named {name!r} (refused by the test)", name=name)
            return None

    if REFUSE:
        sys.meta_path.insert(0, Refuse)
    assert not [m for m in sys.modules if m.partition(".")[0] in REFUSED], "numpy loaded at start-up"
    before = set(sys.modules)

    from parafoil_cosim.models import components as C
    from parafoil_cosim.models.dynamics import STATE_NAMES

    H = 0.02
    N = 300

    def round_trip(state):
        return json.loads(json.dumps(state))       # what the FMU serialises (JSON)

    def plant(trimmed, settings):
        p = C.ParafoilComponent()
        p.set("start_trimmed", trimmed)
        for name, value in settings.items():
            p.set(name, value)
        p.initialize(0.0)
        return p

    def run_plant(trimmed, settings):
        p = plant(trimmed, settings)
        r0 = p.get("r_p")
        for k in range(N):
            p.do_step(k * H, H)
        saved = round_trip(p.get_state())
        p.do_step(N * H, H)
        q = plant(trimmed, settings)
        q.set_state(saved)
        q.do_step(N * H, H)
        assert q.x == p.x, "plant: restored state steps differently"
        out = {n: p.get(n) for n in ("alpha_p", "beta_p", "V_a", "gamma", "F_c_d", "r_p", "h")}
        out["r_p0"] = r0
        return out

    def controller(mode, settings):
        c = C.ControllerComponent()
        c.set("mode", mode)
        for name, value in settings.items():
            c.set(name, value)
        return c

    def run_loop(mode, settings, h0=600.0):
        p = plant(True, {"h0": h0, "x0_n": -400.0})
        c = controller(mode, settings)
        for name in STATE_NAMES:
            c.set(name, p.get(name))
        c.initialize(0.0)
        for k in range(N):
            for name in STATE_NAMES:
                c.set(name, p.get(name))
            c.do_step(k * H, H)
            p.set("delta_a", c.get("delta_a"))
            p.do_step(k * H, H)
        saved = round_trip(c.get_state())
        for name in STATE_NAMES:
            c.set(name, p.get(name))
        c.do_step(N * H, H)
        d = controller(mode, settings)
        for name in STATE_NAMES:
            d.set(name, saved["values"][name])
        d.initialize(0.0)
        d.set_state(saved)
        for name in STATE_NAMES:
            d.set(name, p.get(name))
        d.do_step(N * H, H)
        outs = ("delta_a", "r_cmd_used", "psi_cmd_used", "d_hat", "guidance_phase", "distance_to_target")
        assert [d.get(n) for n in outs] == [c.get(n) for n in outs], "controller: restored state differs"
        return {"psi_p": p.get("psi_p"), "r_p": p.get("r_p"), **{n: c.get(n) for n in outs}}

    results = {
        "plant_trimmed_turn": run_plant(True, {"delta_a": 0.05}),
        "plant_trimmed_brake": run_plant(True, {"delta_s": 1.0}),
        "plant_release": run_plant(False, {"V0": 13.0, "delta_a": -0.1}),
        "heading": run_loop(2, {"psi_cmd": math.radians(45.0)}),
        "guidance": run_loop(3, {"target_n": 200.0, "target_e": 100.0, "calibrate_guidance": True}),
    }
    used = sorted(set(sys.modules) - before)
    loaded = [m for m in sys.modules if m.partition(".")[0] in REFUSED]
    try:
        C.WindComponent()
        wind = "ok"
    except ModuleNotFoundError as exc:
        wind = exc.name
    print(json.dumps({"results": results, "modules": used, "refused_loaded": loaded, "wind": wind,
                      "numpy_after_wind": "numpy" in sys.modules}))
''')


def _run(refuse: bool, tmp_path) -> dict:
    script = f"REFUSE = {refuse}\n" + _SCRIPT
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("runtime")
    return {"refused": _run(True, tmp), "normal": _run(False, tmp)}


def test_plant_and_controller_run_without_numpy_and_scipy(runs):
    """Created, initialized (trimmed and released; heading and guidance modes, the guidance
    calibrated on the onboard model), stepped 300 times, state serialised and restored, with
    numpy and scipy refused by the import system: nothing fails and neither is loaded."""
    r = runs["refused"]
    assert r["refused_loaded"] == []
    res = r["results"]
    # the trimmed starts are trims: the yaw rate holds over 6 s
    for case in ("plant_trimmed_turn", "plant_trimmed_brake"):
        assert res[case]["r_p"] == pytest.approx(res[case]["r_p0"], abs=1e-6)
    assert res["plant_trimmed_turn"]["r_p"] > 0.05
    # the heading loop has turned the canopy to the 45 deg command
    assert abs(res["heading"]["psi_p"] - 0.7853981633974483) < 0.05
    assert res["guidance"]["guidance_phase"] >= 0


def test_the_results_do_not_depend_on_numpy_being_importable(runs):
    assert runs["refused"]["results"] == runs["normal"]["results"]


def test_plant_and_controller_leave_numpy_and_scipy_unloaded(runs):
    """In a normal interpreter (numpy installed) the plant and controller import neither, and
    the modules they import are the standard library's and the model package's."""
    r = runs["normal"]
    assert r["refused_loaded"] == []
    foreign = [m for m in r["modules"] if m.partition(".")[0] not in sys.stdlib_module_names
               and not m.startswith("parafoil_cosim")]
    # besides: the compiled core's Cython runtime objects (_cython_3_x, cython_runtime), and
    # Cython's pure-Python shadow module where Cython happens to be installed (optional:
    # models._cython_shim stands in for it)
    assert all(m.startswith(("_cython_", "cython")) for m in foreign), foreign
    assert "parafoil_cosim.models.wind" not in r["modules"]
    assert r["wind"] == "ok" and r["numpy_after_wind"]        # the wind component does use numpy


def test_the_wind_component_needs_numpy_and_says_so(runs):
    assert runs["refused"]["wind"] == "numpy"
