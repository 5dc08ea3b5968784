"""Run a scenario end to end: FMUs, master, result files, summary and plots."""

from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path

from ..models.errors import ModelInputError
from . import metrics
from .master import CoSimError, Result, StopWhen, run
from .scenarios import Scenario

MODELS = ("Parafoil9DOF", "WindAtmosphere", "NDIController")


def _source_hash() -> str:
    """Hash of what an FMU bundles (sources, data, the compiled core): a changed model means
    new FMUs."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for sub in ("models", "fmus"):
        for p in sorted((root / sub).rglob("*")):
            if p.is_file() and p.suffix not in (".pyc", ".pyo") and "__pycache__" not in p.parts \
                    and not p.name.startswith("."):
                h.update(p.relative_to(root).as_posix().encode())
                h.update(p.read_bytes())
    return h.hexdigest()[:12]


def default_fmu_dir() -> Path:
    base = os.environ.get("PARAFOIL_COSIM_FMU_DIR")
    if base:
        return Path(base)
    cache = Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache"))
    return cache / "parafoil-cosim" / f"fmus-{_source_hash()}"


def ensure_fmus(directory: Path | None = None, models=MODELS) -> dict[str, Path]:
    """The FMUs in `directory` (default: a cache keyed by the source hash), built if missing."""
    d = Path(directory) if directory is not None else default_fmu_dir()
    paths = {m: d / f"{m}.fmu" for m in models}
    missing = [m for m, p in paths.items() if not p.exists()]
    if missing:
        from ..fmus.build import build_fmus
        d.mkdir(parents=True, exist_ok=True)
        build_fmus(d, names=missing)
    return paths


def run_scenario(scenario: Scenario, out_dir: Path, *, backend: str = "fmu", fmu_dir: Path | None = None,
                 progress: bool | None = None, plots: bool = True) -> dict:
    """Run every variant of `scenario`; write result.csv, summary.json and plots into out_dir.

    With variants each goes into out_dir/<variant>/ and out_dir/summary.json lists them.
    Raises CoSimError (after writing the partial result) if a run fails.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    fmus = ensure_fmus(fmu_dir, sorted(set(scenario.system.components.values()))) if backend == "fmu" else None
    variants = scenario.variants or [("", {})]
    summaries, results = [], []
    for vname, vparams in variants:
        params = {k: dict(v) for k, v in scenario.parameters.items()}
        for inst, vals in vparams.items():
            params.setdefault(inst, {}).update(vals)
        vdir = out_dir / _slug(vname) if vname else out_dir
        vdir.mkdir(parents=True, exist_ok=True)
        stop = StopWhen(*scenario.stop_below) if scenario.stop_below else None
        try:
            res = run(scenario.system, backend=backend, fmus=fmus, parameters=params,
                      schedules=scenario.schedules, initial_links=scenario.initial_links,
                      t_stop=scenario.stop_time, h=scenario.step, stop_when=stop, progress=progress,
                      output_interval=scenario.output_interval)
        except CoSimError as exc:
            if exc.partial is not None:
                exc.partial.write_csv(vdir / "result.csv")
                summary = _summary(scenario, vname, exc.partial, backend, error=str(exc))
                (vdir / "summary.json").write_text(json.dumps(summary, indent=2))
            raise
        res.write_csv(vdir / "result.csv")
        summary = _summary(scenario, vname, res, backend)
        (vdir / "summary.json").write_text(json.dumps(summary, indent=2))
        summaries.append(summary)
        results.append((vname, res))
    if plots:
        from .plots import plot_flight
        plot_flight(results, out_dir / "flight.png", title=f"{scenario.name}: {scenario.description}")
    if scenario.variants:
        top = {"scenario": scenario.name, "step": scenario.step, "backend": backend,
               "variants": summaries}
        (out_dir / "summary.json").write_text(json.dumps(top, indent=2))
        return top
    return summaries[0]


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in name)


def _summary(scenario: Scenario, variant: str, res: Result, backend: str, error: str | None = None) -> dict:
    s = {"scenario": scenario.name, "variant": variant or None, "backend": backend,
         "step": scenario.step, "stop_reason": res.stop_reason if error is None else "error",
         "final_time": res.final_time, "wall_time_s": res.wall_time_s,
         "real_time_factor": (res.final_time / res.wall_time_s) if res.wall_time_s > 0 else None,
         "touchdown": None}
    if error is not None:
        s["error"] = error
    td = res.touchdown
    if td is not None:
        s["touchdown"] = {
            "time": td["time"], "x_n": td["parafoil.x_n"], "y_e": td["parafoil.y_e"],
            "height": td["parafoil.h"], "psi_p_deg": math.degrees(td["parafoil.psi_p"]),
            "ground_speed": td.get("parafoil.ground_speed"),
            "descent_rate": td["parafoil.w_c"],
            "miss_distance": metrics.miss_distance(res, {
                "controller.target_n": _param(scenario, "controller", "target_n"),
                "controller.target_e": _param(scenario, "controller", "target_e")}),
        }
    if len(res.time) > 1 and "parafoil.r_p" in res.columns:
        n = len(res.time)
        tail = slice(max(0, n - max(2, int(5.0 / scenario.step))), n)
        s["final"] = {
            "h": float(res["parafoil.h"][-1]),
            "psi_p_deg": math.degrees(float(res["parafoil.psi_p"][-1])),
            "r_p_deg_s_last_5s": math.degrees(float(res["parafoil.r_p"][tail].mean())),
            "alpha_p_deg": math.degrees(float(res["parafoil.alpha_p"][-1])),
            "gamma_deg": math.degrees(float(res["parafoil.gamma"][-1])),
            "V_a": float(res["parafoil.V_a"][-1]),
        }
    return s


def _param(scenario: Scenario, inst: str, name: str) -> float:
    if inst not in scenario.system.components:
        return 0.0
    v = scenario.parameters.get(inst, {}).get(name)
    if v is None:
        try:
            v = scenario.system.var(inst, name).start
        except ModelInputError:
            return 0.0
    return float(v)
