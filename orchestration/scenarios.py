"""Scenarios: a system, its parameters, input schedules, stop time, step and stop condition.

A scenario is a TOML file (built-in ones in `scenarios/`, by name):

    name = "turn-rate"
    description = "..."
    system = "default"                 # built-in system name or a file
    stop_time = 100.0                  # s
    step = 0.01                        # s, the communication step
    stop_below = ["parafoil.h", 0.0]   # optional: stop when the variable falls below
    output_interval = 0.1              # optional: result sampling (default: every step)

    [parameters]                       # start values / parameters by instance.variable
    "controller.mode" = 1

    [schedule]                         # piecewise-constant inputs, [[t, value], ...]
    "controller.r_cmd" = [[0.0, 0.0], [5.0, "15.66 deg/s"]]

    [[variants]]                       # optional: several runs of the same scenario
    name = "delta_a=0.05"
    parameters = { "controller.delta_a_open" = 0.05 }

Values are SI numbers or strings with a unit ("90 deg", "15.66 deg/s", "2 km") for the
convenience of people writing them; they are converted to SI on loading.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..models.errors import ModelInputError
from .files import builtin_names, read_toml, resolve
from .system import System, load_system


SCENARIOS_DIR = Path(__file__).parent / "scenarios"
DEFAULT_SCENARIO = "heading-tracking"

_UNITS = {"": 1.0, "rad": 1.0, "deg": math.pi / 180.0, "rad/s": 1.0, "deg/s": math.pi / 180.0,
          "m": 1.0, "km": 1000.0, "ft": 0.3048, "m/s": 1.0, "kt": 0.514444, "s": 1.0, "min": 60.0,
          "kg/m3": 1.0, "K": 1.0}
_VALUE_RE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/0-9]*)\s*$")


class ScenarioError(ModelInputError):
    """A scenario file or override is not valid (names the key and the value)."""


def parse_value(text, where: str):
    """A number, a bool, or a string "<number> <unit>" converted to SI; other strings stay."""
    if isinstance(text, bool) or isinstance(text, (int, float)):
        if isinstance(text, float) and not math.isfinite(text):
            raise ScenarioError(f"{where} = {text!r} is not finite")
        return text
    if not isinstance(text, str):
        raise ScenarioError(f"{where} = {text!r} is not a number or a string")
    s = text.strip()
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    m = _VALUE_RE.match(s)
    if m:
        number, unit = m.groups()
        if unit not in _UNITS:
            raise ScenarioError(f"{where} = {text!r}: unknown unit {unit!r}; known: "
                                f"{', '.join(u for u in _UNITS if u)}")
        v = float(number) * _UNITS[unit]
        if not unit and re.fullmatch(r"[-+]?\d+", number):
            return int(number)
        return v
    return s


@dataclass
class Scenario:
    name: str
    description: str
    system: System
    stop_time: float
    step: float
    parameters: dict[str, dict[str, object]] = field(default_factory=dict)
    schedules: dict[str, list[tuple[float, object]]] = field(default_factory=dict)
    stop_below: tuple[str, float] | None = None
    initial_links: list[tuple[str, str]] = field(default_factory=list)
    variants: list[tuple[str, dict[str, dict[str, object]]]] = field(default_factory=list)
    source: str = ""
    output_interval: float | None = None   # s; None: every communication step

    def with_overrides(self, sets: list[str] | None = None, step: float | None = None,
                       stop: float | None = None, output_interval: float | None = None) -> "Scenario":
        s = copy.deepcopy(self)
        if output_interval is not None:
            s.output_interval = _positive("--output-interval", output_interval)
        if step is not None:
            s.step = _positive("--step", step)
        if stop is not None:
            s.stop_time = _positive("--stop", stop)
        for item in sets or []:
            if "=" not in item:
                raise ScenarioError(f"--set {item!r}: expected INSTANCE.VARIABLE=VALUE")
            key, value = item.split("=", 1)
            inst, var = _ref(s.system, key.strip(), "--set")
            s.parameters.setdefault(inst, {})[var] = _check_param(s.system, inst, var,
                                                                   parse_value(value, f"--set {key}"),
                                                                   f"--set {key}")
            s.schedules.pop(f"{inst}.{var}", None)
        return s


def _positive(name, v):
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ScenarioError(f"{name} = {v!r} must be a positive number of seconds")
    return float(v)


def _ref(system: System, key: str, where: str) -> tuple[str, str]:
    if "." not in key:
        raise ScenarioError(f"{where}: {key!r} is not INSTANCE.VARIABLE (instances: "
                            f"{', '.join(system.components)})")
    inst, var = key.split(".", 1)
    if inst not in system.components:
        raise ScenarioError(f"{where}: unknown instance {inst!r} in {key!r}; instances: "
                            f"{', '.join(system.components)}")
    try:
        system.var(inst, var)
    except ModelInputError:
        allowed = [v for c in ("parameter", "input") for v in system.variables(inst, c)]
        raise ScenarioError(f"{where}: {inst} ({system.components[inst]}) has no variable {var!r}; "
                            f"settable: {', '.join(allowed)}") from None
    return inst, var


def _check_param(system: System, inst: str, var: str, value, where: str):
    v = system.var(inst, var)
    if v.causality == "output":
        raise ScenarioError(f"{where}: {inst}.{var} is an output and cannot be set")
    if v.type == "Real":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} expects a number [{v.unit}]")
        value = float(value)
        if (v.min is not None and value < v.min) or (v.max is not None and value > v.max):
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} must be within [{v.min}, {v.max}] {v.unit}")
    elif v.type == "Integer":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} expects an integer")
        if (v.min is not None and value < v.min) or (v.max is not None and value > v.max):
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} must be within [{v.min}, {v.max}]")
    elif v.type == "Boolean":
        if not isinstance(value, bool):
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} expects true or false")
    else:
        value = str(value)
        if v.choices is not None and value.strip().lower() not in {c.lower() for c in v.choices}:
            raise ScenarioError(f"{where} = {value!r}: {inst}.{var} must be one of {', '.join(v.choices)}")
    return value


def _params_from(system, table, where) -> dict[str, dict[str, object]]:
    out: dict[str, dict[str, object]] = {}
    if not isinstance(table, dict):
        raise ScenarioError(f"{where} must be a table of \"instance.variable\" = value")
    for key, raw in table.items():
        inst, var = _ref(system, key, where)
        out.setdefault(inst, {})[var] = _check_param(system, inst, var,
                                                     parse_value(raw, f"{where} {key}"), f"{where} {key}")
    return out


def scenario_from_dict(doc: dict, source: str = "<dict>") -> Scenario:
    known = {"name", "description", "system", "stop_time", "step", "stop_below", "parameters",
             "schedule", "variants", "initial_links", "output_interval"}
    for key in doc:
        if key not in known:
            raise ScenarioError(f"scenario {source}: unknown key {key!r}; allowed: {', '.join(sorted(known))}")
    system = load_system(doc.get("system", "default"))
    name = str(doc.get("name", Path(source).stem))
    params = _params_from(system, doc.get("parameters", {}), f"scenario {name}: [parameters]")
    schedules = {}
    for key, points in doc.get("schedule", {}).items():
        inst, var = _ref(system, key, f"scenario {name}: [schedule]")
        if not (isinstance(points, list) and points
                and all(isinstance(p, list) and len(p) == 2 for p in points)):
            raise ScenarioError(f"scenario {name}: schedule {key} must be a list of [time, value] pairs")
        pts = []
        for t, v in points:
            tt = parse_value(t, f"scenario {name}: schedule {key} time")
            if not isinstance(tt, (int, float)) or tt < 0:
                raise ScenarioError(f"scenario {name}: schedule {key} time {t!r} must be >= 0")
            pts.append((float(tt), _check_param(system, inst, var, parse_value(v, f"schedule {key}"),
                                                f"scenario {name}: schedule {key}")))
        schedules[f"{inst}.{var}"] = pts
    stop_below = doc.get("stop_below")
    if stop_below is not None:
        if not (isinstance(stop_below, list) and len(stop_below) == 2):
            raise ScenarioError(f"scenario {name}: stop_below = {stop_below!r} must be [\"inst.var\", value]")
        inst, var = _ref(system, stop_below[0], f"scenario {name}: stop_below")
        stop_below = (f"{inst}.{var}", float(parse_value(stop_below[1], "stop_below")))
    links = [tuple(p) for p in doc.get("initial_links", [])]
    variants = []
    for i, var in enumerate(doc.get("variants", [])):
        vname = str(var.get("name", f"variant-{i}"))
        variants.append((vname, _params_from(system, var.get("parameters", {}),
                                             f"scenario {name}: variant {vname}")))
    return Scenario(name=name, description=str(doc.get("description", "")), system=system,
                    stop_time=_positive("stop_time", parse_value(doc.get("stop_time", 150.0), "stop_time")),
                    step=_positive("step", parse_value(doc.get("step", 0.01), "step")),
                    parameters=params, schedules=schedules, stop_below=stop_below,
                    initial_links=links, variants=variants, source=source,
                    output_interval=(_positive("output_interval", parse_value(doc["output_interval"],
                                                                               "output_interval"))
                                     if "output_interval" in doc else None))


def builtin_scenarios() -> list[str]:
    return builtin_names(SCENARIOS_DIR)


def load_scenario(ref: str | Path | None = None) -> Scenario:
    """A built-in scenario by name, or a scenario file."""
    ref = ref or DEFAULT_SCENARIO
    p = resolve(ref, SCENARIOS_DIR, "scenario", ScenarioError)
    doc, _text = read_toml(p, "scenario", ScenarioError)
    return scenario_from_dict(doc, str(p))
