"""Linear analysis of the co-simulated FMUs, identified through FMI (orchestration/fmu_linear.py).

Verifies: the eigensystem realization against a python-control system with known poles; the
analysis's stepping of the FMUs against the master's run (bit for bit, both couplings); the
FMU-level figures of our FMUs against the model-level sampled-data analysis (an independent
method: the Python models linearised analytically and discretised exactly, against the FMUs
identified from their I/O) within 1 %; a PD heading controller FMU that is not ours (tests/fmu_pd)
against the model-level plant linearisation closed with the PD law in python-control, sampled at
the communication step; the step-response fallback (forced on our FMUs, and chosen for an FMU
that cannot save its state) against the same references with its coarser tolerance; the command
line's errors.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest

from parafoil_cosim.orchestration.fmu_linear import (FmuAnalysis, FmuLinearConfig, FmuLinearError, FmuSystem,
                                                     era)

HERE = Path(__file__).parent
PD_SCRIPT = HERE / "fmu_pd" / "pd_heading_controller.py"
PD_SYSTEM = HERE / "fmu_pd" / "pd_system.toml"
PD_GAINS = (0.4, 0.1)          # K_p, K_d: the start values in pd_heading_controller.py
H = 0.01


def _close(got, want, rel=0.01, small=0.01, near=0.1):
    """Within rel of want, or within `small` absolute when |want| < near."""
    return abs(got - want) <= (small if abs(want) < near else rel * abs(want))


def _poles_match(got, want, rel=0.01):
    """Every pole of `want` has one of `got` within rel (0.01 1/s absolute within 0.1 1/s of 0)."""
    got = [complex(*p) if not isinstance(p, complex) else p for p in got]
    want = [complex(*p) if not isinstance(p, complex) else p for p in want]
    if len(got) != len(want):
        return False
    return all(min(abs(g - w) for g in got) <= (0.01 if abs(w) < 0.1 else rel * abs(w)) for w in want)


# ----- fixtures ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def fmu_dir(built_fmus):
    return next(iter(built_fmus.values())).parent


@pytest.fixture(scope="module")
def ours(fmu_dir):
    return FmuAnalysis(FmuLinearConfig(fmu_dir=fmu_dir))


@pytest.fixture(scope="module")
def ours_doc(ours):
    return ours.report()


@pytest.fixture(scope="module")
def model(ours_doc):
    """The model-level analyses at the FMUs' operating points (the density of each, the turn's
    brake)."""
    from parafoil_cosim.orchestration.linear import Analysis, LinearConfig
    g, t = ours_doc["operating_points"]["glide"], ours_doc["operating_points"]["turn"]
    return {"glide": Analysis(LinearConfig(rho=g["rho"])),
            "turn": Analysis(LinearConfig(rho=t["rho"], turn_delta_a=t["delta_a"]))}


def _pd_folder(tmp, fmu_dir, state: bool) -> Path:
    from pythonfmu.builder import FmuBuilder
    d = tmp / ("pd_state" if state else "pd_nostate")
    d.mkdir()
    for m in ("WindAtmosphere", "Parafoil9DOF"):
        shutil.copy(fmu_dir / f"{m}.fmu", d)
    FmuBuilder.build_FMU(PD_SCRIPT, dest=d / "NDIController.fmu", canGetAndSetFMUstate=state)
    return d


@pytest.fixture(scope="module")
def pd_dirs(tmp_path_factory, fmu_dir):
    tmp = tmp_path_factory.mktemp("pd")
    return {"state": _pd_folder(tmp, fmu_dir, True), "nostate": _pd_folder(tmp, fmu_dir, False)}


def pd_oracle(rho: float):
    """The PD law closed analytically on the model-level plant linearisation (linear.py's
    `plant_system` at the trimmed glide, central differences), discretised with a zero-order
    hold at H: the loop broken at the heading error e -> psi_p (delta_a_k = K_p e_k - K_d r_k) and
    closed psi_cmd -> psi_p (delta_a_k = K_p (psi_cmd_k - psi_k) - K_d r_k)."""
    import control

    from parafoil_cosim.models.trim import trim
    from parafoil_cosim.models.vehicle import default_vehicle
    from parafoil_cosim.orchestration.linear import (HF, dominant_poles, dt_bandwidth, dt_margins, linearize_central,
                                                     minimal, ned_to_hf, plant_system, sampled_poles)
    v = default_vehicle()
    g = trim(0.0, 0.0, vehicle=v, rho=rho)
    x0 = ned_to_hf(g.state())
    lin = linearize_central(plant_system(v, rho=rho), x0, [0.0])
    n = len(x0)
    d = control.c2d(control.ss(lin.A, lin.B, np.eye(n), np.zeros((n, 1))), H)
    Ad, Bd = np.asarray(d.A), np.asarray(d.B)
    kp, kd = PD_GAINS
    c = np.zeros((1, n))
    c[0, HF["psi_p"]] = 1.0
    K = np.zeros((1, n))
    K[0, HF["r_p"]] = -kd
    L = control.ss(Ad + Bd @ K, kp * Bd, c, 0.0, dt=H)
    K[0, HF["psi_p"]] = -kp
    T = minimal(control.ss(Ad + Bd @ K, kp * Bd, c, 0.0, dt=H))
    m = dt_margins(L)
    return {"crossover": m["crossover"], "phase_margin_deg": m["phase_margin_deg"], "closed_loop_bandwidth":
            dt_bandwidth(T), "dominant_poles": dominant_poles(sampled_poles(T))}


# ----- the identification algorithm ------------------------------------------------------------

def test_era_recovers_the_poles_of_a_known_discrete_system():
    """A python-control system with known poles (-0.4 +- 2j, -6, -30 1/s, discretised at H):
    ERA of its pulse response gives its order and its poles, SISO and with two outputs."""
    import control
    poles = [-0.4 + 2j, -0.4 - 2j, -6.0, -30.0]
    G = control.ss(control.zpk([-3.0], poles, 50.0))
    G = control.ss(G.A, G.B, np.vstack([G.C, G.C @ G.A + 0.5 * G.C]), np.zeros((2, 1)))
    Gd = control.c2d(G, H)
    _, y = control.impulse_response(Gd, T=np.arange(400) * H)
    y = np.asarray(y).reshape(2, -1).T                  # (400, 2); y[0] is D = 0
    want = np.sort_complex(np.exp(np.array(poles) * H))
    for markov in (y[1:, :1], y[1:]):
        sys, S = era(markov[:, :, None], H)
        assert sys.nstates == 4
        assert np.allclose(np.sort_complex(np.linalg.eigvals(sys.A)), want, atol=1e-9)
        assert S[4] < 1e-9 * S[0]                       # nothing beyond the true order


# ----- the FMUs as the master steps them ---------------------------------------------------------

@pytest.mark.parametrize("coupling", ["gauss-seidel", "jacobi"])
def test_the_analysis_steps_the_fmus_as_the_master_does(fmu_dir, coupling):
    """An unperturbed run of FmuSystem and the master's run of the same system and start values
    record the same floats."""
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.runspec import RunSpec, load_system
    system = dataclasses.replace(load_system("default"), coupling=coupling)
    rec = ["parafoil.r_p", "parafoil.psi_p", "parafoil.h", "parafoil.V_a", "controller.delta_a", "wind.rho"]
    fs = FmuSystem(fmu_dir, system, H, commands={"controller": ["r_cmd"]}, record=rec)
    fs.start({"controller": {"mode": 1}})
    ours = fs.run(200, lambda k, inst, fed: [0.1])
    fs.terminate()
    res = run(RunSpec(system=system, parameters={"controller": {"mode": 1, "r_cmd": 0.1}}, stop_time=2.0, step=H,
                      fmus=str(fmu_dir)), progress=False)
    assert np.array_equal(np.column_stack([res[c] for c in rec])[1:], ours)


# ----- our FMUs against the model-level analysis ---------------------------------------------------

def test_the_experiments_are_reproducible_and_linear(ours_doc):
    """Every run from a snapshot repeats the unperturbed run exactly, and the two amplitudes'
    Markov parameters agree far within the 1 % the figures are held to."""
    assert ours_doc["method"] == "snapshot"
    assert {e["channel"] for e in ours_doc["experiments"]} == {"inner", "outer_open", "outer_closed", "inner_turn"}
    for e in ours_doc["experiments"]:
        assert e["repeat_difference"] == 0.0
        assert e["distortion"] < 1e-4


def test_fmu_level_figures_equal_the_model_level_sampled_analysis(ours_doc, model):
    """Inner bandwidth (glide and turn), heading crossover, phase margin and the dominant
    closed-loop poles of the FMUs as identified equal those of the model-level sampled-data
    loop at the same step, coupling and operating point within 1 % (poles within 0.1 1/s of
    zero: 0.01 1/s)."""
    mg, mt = model["glide"], model["turn"]
    s = mg.sampled(H, "gauss-seidel")
    dom = mg.sampled_dominant_poles(H, "gauss-seidel")
    dom_t = mt.sampled_dominant_poles(H, "gauss-seidel")
    d = ours_doc
    assert _close(d["inner"]["bandwidth"], s["inner_bandwidth"])
    assert _close(d["inner_turn"]["bandwidth"], mt.sampled_turn_bandwidth(H, "gauss-seidel"))
    assert _close(d["outer"]["crossover"], s["outer_crossover"])
    assert _close(d["outer"]["phase_margin_deg"], s["outer_phase_margin_deg"])
    assert _poles_match(d["inner"]["dominant_poles"], dom["inner"])
    assert _poles_match(d["inner_turn"]["dominant_poles"], dom_t["inner_turn"])
    assert _poles_match(d["outer"]["dominant_poles"], dom["outer"])
    assert d["ok"] and d["checks"]["inner"] and d["checks"]["outer"]


def test_identified_zero_dynamics_are_modes_of_the_model(ours_doc, model):
    """Every zero-dynamics mode identified from the FMUs' outputs is a mode of the model-level
    sampled closed loop at the same operating point (within 2 %): identification finds a
    subset of them, and nothing else."""
    for key, op, m in (("zero_dynamics", None, model["glide"]), ("zero_dynamics_turn", "turn", model["turn"])):
        A = np.asarray(m.sampled_loop("yaw_rate", H, "gauss-seidel", "r_p", op=op).A)
        ref = np.log(np.linalg.eigvals(A).astype(complex)) / H
        got = [complex(*z) for z in ours_doc[key]["modes"]]
        assert got, key
        for z in got:
            assert np.min(np.abs(ref - z)) <= 0.02 * abs(z), (key, z)


# ----- a controller that is not ours --------------------------------------------------------------

@pytest.fixture(scope="module")
def pd_doc(pd_dirs):
    return FmuAnalysis(FmuLinearConfig(fmu_dir=pd_dirs["state"], system=str(PD_SYSTEM))).report()


def test_a_pd_heading_controller_fmu_is_analysed_against_its_analytic_loop(pd_doc):
    """The PD controller FMU in the controller's place: the crossover, phase margin, closed-loop
    bandwidth and dominant poles identified equal those of the model-level plant closed with the
    PD law analytically (within 1 %); it has no yaw-rate loop, so the inner checks do not apply,
    and its crossover is far from the NDI design, so the outer check fails."""
    ref = pd_oracle(pd_doc["operating_points"]["glide"]["rho"])
    o = pd_doc["outer"]
    assert pd_doc["controller"]["model_identifier"] == "PDHeadingController"
    assert pd_doc["controller"]["commands"] == ["psi_cmd"]
    assert _close(o["crossover"], ref["crossover"])
    assert _close(o["phase_margin_deg"], ref["phase_margin_deg"])
    assert _close(o["closed_loop_bandwidth"], ref["closed_loop_bandwidth"])
    assert _poles_match(o["dominant_poles"], ref["dominant_poles"])
    assert pd_doc["checks"]["inner"] is None and pd_doc["checks"]["outer"] is False and not pd_doc["ok"]


# ----- the step-response fallback -----------------------------------------------------------------

FALLBACK_REL = 0.02            # the fallback's figures against the references
FALLBACK_PM_DEG = 1.5


def test_the_step_fallback_on_our_fmus_is_within_its_tolerance(fmu_dir, model):
    """Forced on our FMUs, the step-response method gives the model-level figures within 2 %
    (phase margin 1.5 deg); it identifies no zero dynamics."""
    d = FmuAnalysis(FmuLinearConfig(fmu_dir=fmu_dir, method="steps")).report()
    s = model["glide"].sampled(H, "gauss-seidel")
    assert d["method"] == "steps"
    assert abs(d["inner"]["bandwidth"] / s["inner_bandwidth"] - 1) < FALLBACK_REL
    assert abs(d["outer"]["crossover"] / s["outer_crossover"] - 1) < FALLBACK_REL
    assert abs(d["outer"]["phase_margin_deg"] - s["outer_phase_margin_deg"]) < FALLBACK_PM_DEG
    assert d["checks"]["zero_dynamics"] is None and "step method" in d["zero_dynamics"]["error"]


def test_an_fmu_that_cannot_save_its_state_is_identified_from_step_responses(pd_dirs):
    """The PD FMU built without canGetAndSetFMUstate: the analysis says so, identifies it from
    step responses, and matches its analytic loop within the fallback's tolerance; the
    snapshot method is refused naming the FMU."""
    with pytest.raises(FmuLinearError, match=r"controller \(NDIController.fmu\) cannot save and restore"):
        FmuAnalysis(FmuLinearConfig(fmu_dir=pd_dirs["nostate"], system=str(PD_SYSTEM), method="snapshot"))
    d = FmuAnalysis(FmuLinearConfig(fmu_dir=pd_dirs["nostate"], system=str(PD_SYSTEM))).report()
    assert d["method"] == "steps" and d["snapshot_support"]["controller"] is False
    assert any("canGetAndSetFMUstate" in n for n in d["notes"])
    ref = pd_oracle(d["operating_points"]["glide"]["rho"])
    assert abs(d["outer"]["crossover"] / ref["crossover"] - 1) < FALLBACK_REL
    assert abs(d["outer"]["phase_margin_deg"] - ref["phase_margin_deg"]) < FALLBACK_PM_DEG


@pytest.mark.slow
def test_fmu_level_figures_equal_the_model_level_under_jacobi_coupling(fmu_dir, model):
    """The default system with Jacobi coupling (the command one step late): the same figures
    as the model-level Jacobi loop within 1 %, the delay's fast pole pair included."""
    from parafoil_cosim.orchestration.runspec import load_system
    system = dataclasses.replace(load_system("default"), coupling="jacobi", name="parafoil-ndi-jacobi")
    a = FmuAnalysis(FmuLinearConfig(fmu_dir=fmu_dir, system=system))
    d = a.report()
    m = model["glide"]
    s = m.sampled(H, "jacobi")
    dom = m.sampled_dominant_poles(H, "jacobi")
    assert _close(d["inner"]["bandwidth"], s["inner_bandwidth"])
    assert _close(d["outer"]["crossover"], s["outer_crossover"])
    assert _close(d["outer"]["phase_margin_deg"], s["outer_phase_margin_deg"])
    assert _poles_match(d["inner"]["dominant_poles"], dom["inner"])
    assert _poles_match(d["outer"]["dominant_poles"], dom["outer"])


# ----- the command line ---------------------------------------------------------------------------

def _cli(args, capsys):
    from parafoil_cosim.orchestration.cli import main
    code = main(["linear"] + [str(a) for a in args])
    return code, capsys.readouterr()


def test_cli_runs_a_user_controller_and_writes_its_report(pd_dirs, tmp_path, capsys):
    """The PD controller through the command line: exit status 1 (its heading loop misses the
    NDI design), the report names the controller and the loops it has, linear.json and the plots."""
    import json
    code, out = _cli(["--fmus", pd_dirs["state"], "--system", PD_SYSTEM, "--out", tmp_path], capsys)
    assert code == 1, out.err
    assert "PDHeadingController" in out.out and "no yaw-rate command r_cmd" in out.out
    doc = json.loads((tmp_path / "linear.json").read_text())
    assert doc["checks"]["outer"] is False and doc["method"] == "snapshot"
    assert {p.name for p in tmp_path.glob("*.png")} == {"outer_open_bode.png", "outer_closed_bode.png", "steps.png"}


def test_cli_errors_name_what_is_wrong(tmp_path, fmu_dir, pd_dirs, capsys):
    """Bad input: one line naming the offending value and what was expected, exit status 2."""
    empty = tmp_path / "empty"
    empty.mkdir()
    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(fmu_dir / "Sensors.fmu", other / "Thing.fmu")
    open_loop = tmp_path / "open.toml"
    open_loop.write_text(PD_SYSTEM.read_text().replace('["controller.delta_a", "parafoil.delta_a"]', ""))
    unwired = tmp_path / "unwired.toml"
    unwired.write_text(PD_SYSTEM.read_text().replace('["parafoil.psi_p", "controller.psi_p"], ', ""))
    cases = [
        (["--fmus", tmp_path / "nowhere"], "not a folder"),
        (["--fmus", empty], "no NDIController.fmu"),
        (["--fmus", other], "FMUs there: Thing.fmu"),
        (["--fmus", pd_dirs["state"]], "no variable 'wind_n'; expected the destination of connection "
                                       "wind.wind_n -> controller.wind_n"),
        (["--fmus", pd_dirs["state"], "--system", open_loop], "does not close the loop"),
        (["--fmus", pd_dirs["state"], "--system", unwired], "controller.psi_p is fed by no connection"),
        (["--fmus", fmu_dir, "--h", "0.01", "0.02"], "give one communication step"),
        (["--fmus", fmu_dir, "--mismatch", "0.8"], "not with --fmus"),
        (["--system", PD_SYSTEM], "only with --fmus"),
        (["--fmus", pd_dirs["nostate"], "--system", PD_SYSTEM, "--method", "snapshot"], "canGetAndSetFMUstate false"),
    ]
    for args, text in cases:
        code, out = _cli(args + ["--no-plots", "--out", tmp_path / "out"], capsys)
        assert code == 2 and text in out.err and len(out.err.strip().splitlines()) == 1, (args, out.err)
