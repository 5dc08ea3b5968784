"""Run a scenario end to end (the master, result files, summary, plot) and replay a recorded run.

`run_scenario` writes, per run (each variant into a folder of its own):

* result.csv: time, then every output of every unit and every scheduled input;
* summary.json: the outcome (stop reason, final time, touchdown, wall time), the run
  specification as run (`"run"`: `RunSpec.to_document`, every override included) and its
  provenance (`"provenance"`: package version, the SHA-256 of every file the run read, the
  FMUs' GUIDs, which model core each unit ran);
* flight.png, titled with the scenario and its overrides.

`replay` runs a summary.json's "run" again and checks, stage by stage, that the run reads the
same files (by hash) with the same package version and model core as recorded: an exact replay
then writes the same result.csv, bit for bit; otherwise it is refused naming what differs
(unless changes are allowed, each then reported).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from ..models.controller import ControlMode
from . import metrics
from .files import default_fmu_dir, ensure_fmus, fmu_folder, is_file, read_document, writable_folder  # noqa: F401
from .master import CoSimError, CoSimulation, Result
from .plots import wrap_deg
from .runspec import RunSpec, RunSpecError, _slug, spec_from_document


class ReplayError(RunSpecError):
    """A recorded run cannot be replayed exactly: what it read differs from what it would read."""


def title(spec: RunSpec) -> str:
    """The plot's title: the scenario, what was overridden, its description ('$' escaped: the
    text is shown as written, not as matplotlib mathtext)."""
    if spec.overrides:
        text = f"{spec.name} with {', '.join(spec.overrides)}\n(scenario: {spec.description})"
    else:
        text = f"{spec.name}: {spec.description}"
    return text.replace("$", r"\$")


def free_joint(spec: RunSpec) -> bool:
    """Whether the run's plants all have the seed's free joint: no yaw stiffness and no yaw
    damping between payload and canopy (their vehicle files, or the built-in vehicle)."""
    from ..models.vehicle import default_vehicle, load_vehicle
    plants = [inst for inst in spec.system.order if spec.system.components[inst] == "Parafoil9DOF"]
    for inst in plants:
        path = str(spec.value(f"{inst}.vehicle_file")).strip()
        v = load_vehicle(path) if path else default_vehicle()
        if v.K_yaw != 0.0 or v.C_yaw != 0.0:
            return False
    return bool(plants)


def run_scenario(spec: RunSpec, out_dir, *, progress: bool | None = None, plots: bool = True,
                 recorded: dict | None = None, allow_changes: bool = False, replay_of: str | None = None,
                 warn=None) -> dict:
    """Run every run of `spec` (its variants, or itself); write result.csv, summary.json and the
    plot into out_dir (a variant into out_dir/<variant>/; then out_dir/summary.json lists them).

    The output folders are created and checked first. recorded: {variant: provenance} of a
    replay (see `replay`). Raises CoSimError (after writing the partial result) if a run fails.
    """
    out_dir = writable_folder(out_dir, "output folder (--out)", RunSpecError)
    runs = spec.runs()
    dirs = {r.variant: (writable_folder(out_dir / _slug(r.variant), "output folder", RunSpecError)
                        if r.variant else out_dir) for r in runs}
    warn = warn or (lambda text: print(f"parafoil-cosim run: warning: {text}", file=sys.stderr))
    summaries, results = [], []
    for r in runs:
        vdir = dirs[r.variant]
        notes: list[str] = []
        try:
            res = _fly(r, progress, None if recorded is None else recorded.get(r.variant, {}), allow_changes,
                       notes, warn, replay_of)
        except CoSimError as exc:
            if exc.partial is not None:
                exc.partial.write_csv(vdir / "result.csv")
                summary = _summary(r, exc.partial, error=str(exc), replay_of=replay_of, notes=notes)
                (vdir / "summary.json").write_text(json.dumps(summary, indent=2))
            raise
        res.write_csv(vdir / "result.csv")
        summary = _summary(r, res, replay_of=replay_of, notes=notes)
        (vdir / "summary.json").write_text(json.dumps(summary, indent=2))
        summaries.append(summary)
        results.append((r.variant or "", res))
    if plots:
        from .plots import plot_flight
        plot_flight(results, out_dir / "flight.png", title=title(spec), free_joint=[free_joint(r) for r in runs])
    if spec.variants:
        top = {"scenario": spec.name, "step": spec.step, "backend": spec.backend, "run": spec.to_document(),
               "variants": summaries}
        if replay_of is not None:
            top["replay_of"] = replay_of
        (out_dir / "summary.json").write_text(json.dumps(top, indent=2))
        return top
    return summaries[0]


def _fly(spec: RunSpec, progress, recorded: dict | None, allow_changes: bool, notes: list, warn, replay_of):
    """The master's stages; for a replay, what is read is compared with the record after the
    load stage (files, version) and after instantiation (model core), before anything runs."""
    sim = CoSimulation(spec, progress=progress)

    def check(diffs):
        if not diffs:
            return
        if not allow_changes:
            sim.abort()
            raise ReplayError(f"cannot replay {replay_of} exactly: " + "; ".join(diffs)
                              + " (--allow-changes runs it anyway)")
        for d in diffs:
            warn(f"not an exact replay: {d}")
        notes.extend(diffs)

    if recorded is not None:
        check(_missing_fmus(spec, recorded))
    sim.load()
    if recorded is not None:
        check(_differences(recorded, sim.provenance, ("version", "files")))
    sim.instantiate()
    if recorded is not None:
        check(_differences(recorded, sim.provenance, ("model_core",)))
    sim.initialize()
    sim.step()
    return sim.finish()


def _table(value) -> dict:
    """A record's table as a dict (a record is read from a file: any value may be anything)."""
    return value if isinstance(value, dict) else {}


def _missing_fmus(spec: RunSpec, recorded: dict) -> list[str]:
    """Recorded FMUs the replay would not find (it would build new ones, with other hashes)."""
    if spec.backend != "fmu":
        return []
    folder = fmu_folder(spec.fmus, spec.fmi_version)
    return [f"FMU {model}: none in {folder} (recorded: {_table(info).get('path')})"
            for model, info in sorted(_table(recorded.get("fmus")).items(), key=lambda kv: str(kv[0]))
            if not is_file(folder / f"{model}.fmu")]


def _differences(recorded: dict, now: dict, parts) -> list[str]:
    """What the replay reads (or runs) that differs from the record, one text per difference."""
    out = []
    if not recorded:
        return ["the record has no provenance (version, file hashes, model core) to compare with"]
    if "version" in parts and recorded.get("version") != now.get("version"):
        out.append(f"package version {recorded.get('version')!r} recorded, {now.get('version')!r} now")
    if "files" in parts:
        files = recorded.get("files")
        rec = {str(f.get("what")): f for f in (files if isinstance(files, list) else []) if isinstance(f, dict)}
        cur = {f["what"]: f for f in now.get("files", [])}
        for what in sorted(set(rec) | set(cur)):
            a, b = rec.get(what), cur.get(what)
            if a is None:
                out.append(f"{what} {b['path']} is read now but not by the recorded run")
            elif b is None:
                out.append(f"{what} {a.get('path')!r} was read by the recorded run, not now")
            elif a.get("sha256") != b["sha256"]:
                out.append(f"{what} {b['path']} changed: SHA-256 {str(a.get('sha256'))[:16]}... recorded, "
                           f"{b['sha256'][:16]}... now")
    if "model_core" in parts:
        rec, cur = _table(recorded.get("model_core")), now.get("model_core", {})
        for inst in sorted(set(map(str, rec)) | set(cur)):
            if rec.get(inst) != cur.get(inst):
                out.append(f"model core of {inst}: {rec.get(inst)!r} recorded, {cur.get(inst)!r} now")
    return out


def replay(summary_path, out_dir, *, fmus=None, allow_changes: bool = False, progress: bool | None = None,
           plots: bool = True, warn=None) -> dict:
    """Run a recorded run (a summary.json written by run_scenario) again into out_dir.

    Exact by default: refused (ReplayError naming each difference) when a file the run reads
    has another SHA-256 than recorded, the package version or a unit's model core differs, or a
    recorded FMU is missing; the result is then the recorded one bit for bit. The FMUs are
    looked for in `fmus`, else where the recorded run found them.
    """
    path = Path(summary_path)
    doc = read_document(path, "summary", RunSpecError)
    run_doc = doc.get("run")
    if not isinstance(run_doc, dict):
        raise RunSpecError(f"{str(path)!r} has no \"run\" record: it is not the summary.json of a run")
    spec = spec_from_document(run_doc, what="recorded run")
    if spec.variants:
        entries = doc.get("variants") if isinstance(doc.get("variants"), list) else []
        recorded = {e.get("variant"): _table(e.get("provenance")) for e in entries if isinstance(e, dict)}
    else:
        recorded = {spec.variant: _table(doc.get("provenance"))}
    if spec.backend == "fmu":
        folder = fmus if fmus is not None else spec.fmus
        if folder is None:
            paths = [Path(str(i.get("path", ""))) for p in recorded.values()
                     for i in _table(p.get("fmus")).values() if isinstance(i, dict)]
            parents = {p.parent for p in paths}
            if len(parents) == 1 and all(is_file(p) for p in paths):
                folder = str(parents.pop())
        if folder is not None:
            spec = spec.with_overrides(fmus=folder)
    out = Path(out_dir)
    if out.resolve() == path.resolve().parent:
        raise RunSpecError(f"--out {str(out)!r} is the folder of the recorded run {str(path)!r}: the replay would "
                           f"overwrite it; give another --out")
    return run_scenario(spec, out, progress=progress, plots=plots, recorded=recorded, allow_changes=allow_changes,
                        replay_of=str(path), warn=warn)


def _has_target(spec: RunSpec) -> bool:
    """Whether the run has a landing target: the controller in guidance mode at some time, or a
    target set. A miss distance means nothing otherwise."""
    if "controller" not in spec.system.components:
        return False
    c = spec.parameters.get("controller", {})
    modes = [spec.value("controller.mode")] + [v for _t, v in spec.schedules.get("controller.mode", ())]
    return int(ControlMode.GUIDANCE) in modes or "target_n" in c or "target_e" in c


def _summary(spec: RunSpec, res: Result, error: str | None = None, replay_of: str | None = None,
             notes=()) -> dict:
    s = {"scenario": spec.name, "variant": spec.variant, "backend": spec.backend,
         "step": spec.step, "stop_reason": res.stop_reason if error is None else "error",
         "final_time": res.final_time, "wall_time_s": res.wall_time_s,
         "real_time_factor": (res.final_time / res.wall_time_s) if res.wall_time_s > 0 else None,
         "touchdown": None}
    if error is not None:
        s["error"] = error
    td = res.touchdown
    if td is not None:
        s["touchdown"] = {
            "time": td["time"], "x_n": td["parafoil.x_n"], "y_e": td["parafoil.y_e"],
            "height": td["parafoil.h"], "psi_p_deg": wrap_deg(math.degrees(td["parafoil.psi_p"])),
            "ground_speed": td.get("parafoil.ground_speed"),
            "descent_rate": td["parafoil.w_c"],
            "miss_distance": metrics.miss_distance(res, {
                "controller.target_n": _param(spec, "controller.target_n"),
                "controller.target_e": _param(spec, "controller.target_e")}) if _has_target(spec) else None,
        }
    if len(res.time) > 1 and "parafoil.r_p" in res.columns:
        n = len(res.time)
        tail = slice(max(0, n - max(2, int(5.0 / spec.step))), n)
        s["final"] = {
            "h": float(res["parafoil.h"][-1]),
            "psi_p_deg": wrap_deg(math.degrees(float(res["parafoil.psi_p"][-1]))),
            "r_p_deg_s_last_5s": math.degrees(float(res["parafoil.r_p"][tail].mean())),
            "alpha_p_deg": math.degrees(float(res["parafoil.alpha_p"][-1])),
            "gamma_deg": math.degrees(float(res["parafoil.gamma"][-1])),
            "V_a": float(res["parafoil.V_a"][-1]),
        }
    s["run"] = spec.to_document()
    s["provenance"] = res.provenance
    if replay_of is not None:
        s["replay_of"] = replay_of
        s["replay_exact"] = not notes
        if notes:
            s["replay_differences"] = list(notes)
    return s


def _param(spec: RunSpec, key: str) -> float:
    if key.split(".", 1)[0] not in spec.system.components:
        return 0.0
    return float(spec.value(key))
