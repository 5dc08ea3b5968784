"""Scenarios: the run specification of a TOML file (built-in ones in `scenarios/`, by name).

    name = "turn-rate"
    description = "..."
    system = "default"                 # built-in system name, a file or an inline table
    stop_time = 100.0                  # s
    step = 0.01                        # s, the communication step
    stop_below = ["parafoil.h", 0.0]   # optional: stop when the output falls below the level
    output_interval = 0.1              # optional: result sampling (default: every step)
    backend = "fmu"                    # optional: "fmu" (default) or "direct"

    [parameters]                       # parameters and start values by instance.variable
    "controller.mode" = 1

    [schedule]                         # piecewise-constant inputs, [[t, value], ...]
    "controller.r_cmd" = [[0.0, 0.0], [5.0, "15.66 deg/s"]]

    [[variants]]                       # optional: several runs of the same scenario
    name = "delta_a=0.05"
    parameters = { "controller.delta_a_open" = 0.05 }

Values are SI numbers or text with a unit ("90 deg", "15.66 deg/s", "2 km"), converted to
SI on loading; file names (vehicle files, wind tables) are relative to the scenario's folder.
Loading gives a validated `runspec.RunSpec` (`runspec.spec_from_document` reads the file's
table, the one validator checks it); a summary.json's "run" record has the same format.
"""

from __future__ import annotations

from pathlib import Path

from .files import builtin_names, read_document, resolve
from .runspec import RunSpec, RunSpecError, spec_from_document

SCENARIOS_DIR = Path(__file__).parent / "scenarios"
DEFAULT_SCENARIO = "heading-tracking"


def builtin_scenarios() -> list[str]:
    return builtin_names(SCENARIOS_DIR)


def load_scenario(ref: str | Path | None = None) -> RunSpec:
    """The run specification of a built-in scenario (by name) or a scenario file."""
    ref = ref or DEFAULT_SCENARIO
    p = resolve(ref, SCENARIOS_DIR, "scenario", RunSpecError)
    doc = read_document(p, "scenario", RunSpecError)
    path = p.resolve()
    return spec_from_document(doc, source=str(path), base_dir=path.parent)
