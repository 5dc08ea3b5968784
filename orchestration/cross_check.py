"""FMI Cross-Check artefacts of every FMU, for FMI 2.0 and 3.0.

The FMI Cross-Check layout (the one fmpy.cross_check reads and validates):

    <out>/fmus/<fmi version>/cs/<platform>/parafoil-cosim/<version>/<Model>/
        <Model>.fmu         the FMU
        <Model>_ref.opt     StartTime, StopTime, StepSize, RelTol ("name, value" lines)
        <Model>_in.csv      the inputs over time (where the FMU has inputs)
        <Model>_ref.csv     the reference result: time, then every output by its exact name
        ReadMe.txt          how the files were made

with <fmi version> 2.0 or 3.0 and <platform> linux64 (FMI 2.0) or x86_64-linux (FMI 3.0).

Where the numbers come from: each FMU's unit flies in a built-in scenario (`CROSS_CHECK`),
the first `WINDOW` seconds, on the direct backend (the same components stepped in Python
without FMI: another path than any FMU). Every value the master gives the unit is recorded:
the inputs set before initialization (the rows one step before and at the start time) and
before each step (the row at that step's start time; the start time appears twice, the second
row the inputs of the first step, which an importer applies after the first, as an event: an
event at the table's first row fmpy would not see, hence the row before), and its outputs after
initialization and after each step are the reference. The unit's own parameters stay at the
FMU's start values, since the layout carries no parameter file; the other units keep the
scenario's. An importer that steps the FMU alone with the inputs of `_in.csv` at StepSize
computes the reference, to rounding (fmpy's steps are t_(k+1) - t_k, a few ulps from the master's
h: tests/test_fmi3.py).
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

# model -> (built-in scenario, the instance of the model in its system)
CROSS_CHECK = {
    "Parafoil9DOF": ("heading-tracking", "parafoil"),
    "WindAtmosphere": ("heading-tracking", "wind"),
    "NDIController": ("heading-tracking", "controller"),
    "Parawing6DOF": ("parawing-heading", "parafoil"),
    "Sensors": ("landing-sensors", "sensors"),
}
WINDOW = 12.0          # s: past the first heading step of the heading scenarios (at 10 s)
REL_TOL = 1e-4         # the options file's RelTol (no FMU has a tolerance of its own: fixed steps)
PLATFORM = {2: "linux64", 3: "x86_64-linux"}
TOOL = "parafoil-cosim"


def reference_run(model: str):
    """(spec, inputs, result) of the model's unit in its scenario: `inputs` = (names, rows),
    each row (time, values) as the master set them (see the module's docstring)."""
    from ..models.errors import ModelInputError
    from .master import CoSimulation
    from .runspec import component_classes
    from .scenarios import load_scenario

    if model not in CROSS_CHECK:
        raise ModelInputError(f"no cross-check scenario for {model!r}; known: {', '.join(CROSS_CHECK)}")
    scenario, inst = CROSS_CHECK[model]
    spec = load_scenario(scenario)
    if spec.system.components.get(inst) != model:
        raise ModelInputError(f"scenario {scenario}: instance {inst!r} is not a {model}")
    declared = {v.name: v for v in component_classes()[model].VARIABLES}
    params = {i: {n: v for n, v in vals.items() if i != inst or declared[n].causality != "parameter"}
              for i, vals in spec.parameters.items()}
    spec = replace(spec, parameters=params, stop_time=spec.start_time + WINDOW, output_interval=None,
                   backend="direct", variants=(), name=f"{scenario} (cross-check of {model})")

    names = [v.name for v in declared.values() if v.causality == "input"]
    current = {n: declared[n].start for n in names}
    rows: list[tuple[float, list]] = []
    sim = CoSimulation(spec, progress=False)
    sim.load()
    sim.instantiate()
    unit = sim.units[inst]
    queue_start, set_inputs, set_input = unit.queue_start, unit.set_inputs, unit.set_input
    initialize, do_step = unit.initialize, unit.do_step

    def rec_queue(name, value):
        if name in current:
            current[name] = value
        queue_start(name, value)

    def rec_inputs(values):
        current.update(zip(unit.inputs, values))
        set_inputs(values)

    def rec_input(name, value):
        current[name] = value
        set_input(name, value)

    def rec_initialize(t0, t_stop):
        # one step before the start too: fmpy applies an event only after the first row
        rows.append((t0 - spec.step, [current[n] for n in names]))
        rows.append((t0, [current[n] for n in names]))
        initialize(t0, t_stop)

    def rec_step(t, h):
        rows.append((t, [current[n] for n in names]))
        do_step(t, h)

    unit.queue_start, unit.set_inputs, unit.set_input = rec_queue, rec_inputs, rec_input
    unit.initialize, unit.do_step = rec_initialize, rec_step
    sim.initialize()
    sim.step()
    result = sim.finish()
    t_end = float(result.time[-1])
    rows.append((t_end, list(rows[-1][1])))       # the table reaches the stop time
    return spec, (names, rows), result


def _text(value) -> str:
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value)
    raise TypeError(f"{value!r} is not a number")


def _write_csv(path: Path, names, rows) -> None:
    with open(path, "w", encoding="ascii", newline="\n") as f:
        f.write(",".join(['"time"'] + [f'"{n}"' for n in names]) + "\n")
        for t, values in rows:
            f.write(",".join([repr(float(t))] + [_text(v) for v in values]) + "\n")


def write_artefacts(out, fmu_paths: dict[int, dict[str, Path]], models=None) -> list[Path]:
    """The cross-check folders of the FMUs `fmu_paths` = {FMI version: {model: .fmu}} under
    out/fmus/...; returns the folders. The reference of a model is computed once for both
    versions (the FMUs compute the same numbers)."""
    from .files import package_version

    out = Path(out)
    version = package_version()
    models = list(CROSS_CHECK) if models is None else list(models)
    folders = []
    for model in models:
        spec, (in_names, in_rows), result = reference_run(model)
        inst = CROSS_CHECK[model][1]
        outputs = [c.split(".", 1)[1] for c in result.columns if c.split(".", 1)[0] == inst]
        ref_rows = [(float(t), [float(result[f"{inst}.{n}"][k]) for n in outputs])
                    for k, t in enumerate(result.time)]
        for fmi_version, paths in sorted(fmu_paths.items()):
            if model not in paths:
                continue
            d = out / "fmus" / f"{fmi_version}.0" / "cs" / PLATFORM[fmi_version] / TOOL / version / model
            d.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(paths[model], d / f"{model}.fmu")
            (d / f"{model}_ref.opt").write_text(
                f"StartTime, {spec.start_time!r}\nStopTime, {float(result.time[-1])!r}\n"
                f"StepSize, {spec.step!r}\nRelTol, {REL_TOL!r}\n", encoding="ascii")
            if in_names:
                _write_csv(d / f"{model}_in.csv", in_names, in_rows)
            _write_csv(d / f"{model}_ref.csv", outputs, ref_rows)
            (d / "ReadMe.txt").write_text(
                f"{model} (FMI {fmi_version}.0 co-simulation), exported by parafoil-cosim {version}.\n\n"
                f"Reference: the unit {inst!r} of the built-in scenario {spec.name.split(' (')[0]!r}, its first "
                f"{WINDOW:g} s, computed by parafoil-cosim's master on its direct backend (the same model code "
                f"without FMI), every communication step of {spec.step:g} s. {model}_in.csv holds every input "
                f"value the master gave the unit: the rows one step before and at the start time before "
                f"initialization, the next at the start time again for the first step (an event: applied after "
                f"initialization), then one row per step. The unit's parameters are at the FMU's start "
                f"values.\n\n"
                f"Made by: parafoil-cosim cross-check --out DIR\n"
                f"Check:   python -m fmpy.cross_check --fmus_dir DIR/fmus --simulate (FMI 2.0), or fmpy's "
                f"simulate_fmu with the options above and the input file (FMI 3.0)\n", encoding="utf-8")
            folders.append(d)
    return folders


# ----- command line ----------------------------------------------------------------------------

def _cmd_cross_check(args) -> int:
    import time

    from .files import ensure_fmus, writable_folder
    from ..models.errors import ModelInputError

    t0 = time.perf_counter()
    out = writable_folder(args.out, "--out", ModelInputError)
    versions = (2, 3) if args.fmi_version == "both" else (int(args.fmi_version),)
    models = args.fmu or list(CROSS_CHECK)
    paths = {v: ensure_fmus(Path(args.fmus) / f"fmi{v}" if args.fmus else None, models, fmi_version=v)
             for v in versions}
    for d in write_artefacts(out, paths, models):
        print(d)
    print(f"cross-check artefacts of {len(models)} FMU(s), FMI {' and '.join(f'{v}.0' for v in versions)}, "
          f"in {time.perf_counter() - t0:.1f} s")
    return 0


def add_cross_check_subcommand(subparsers) -> None:
    p = subparsers.add_parser(
        "cross-check", help="write the FMI Cross-Check artefacts of the FMUs",
        description="Write every FMU with its reference result, input file and options in the FMI "
                    "Cross-Check layout (DIR/fmus/<2.0|3.0>/cs/<platform>/parafoil-cosim/<version>/<Model>/): "
                    f"the first {WINDOW:g} s of a built-in scenario, the unit's inputs as the master gave them.")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--fmi-version", default="both", choices=("2", "3", "both"),
                   help="the FMUs of FMI 2.0, 3.0 or both (default)")
    p.add_argument("--fmu", action="append", choices=sorted(CROSS_CHECK), metavar="NAME",
                   help=f"FMU (repeatable; default all: {', '.join(CROSS_CHECK)})")
    p.add_argument("--fmus", default=None, metavar="DIR",
                   help="where the FMUs are (DIR/fmi2, DIR/fmi3; built there if missing); default: the caches")
    p.set_defaults(func=_cmd_cross_check)
