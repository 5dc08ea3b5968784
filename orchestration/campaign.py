"""Test campaigns: many runs of one scenario over swept and drawn factors, with metrics,
requirements and a report.

A campaign is a TOML file (built-in ones in `campaigns/`, by name)::

    name = "landing-accuracy"
    description = "..."
    scenario = "landing"          # built-in scenario or a file (relative to this file)
    runs = 200                    # number of runs (run indices 0 .. runs-1)
    seed = 1967                   # master seed
    backend = "fmu"               # or "direct" (the same models without FMI)
    stop_time = 600.0             # optional overrides of the scenario's stop time and step
    group_by = "wind.profile"     # the summary table's rows (a factor or a variable)
    metrics = ["miss_distance", "heading_error", "mypkg.metrics:flare"]   # default: all built-in
    traces = "failed"             # per-run traces: "none", "failed" (default), "all" or [3, 17]
    trace_every = 10              # keep every 10th recorded row in a trace

    [parameters]                  # fixed values over the scenario's, by instance.variable
    "controller.mode" = 3

    [grid]                        # swept: the full factorial, in this order
    "wind.profile" = ["A", "B", "C", "D"]

    [draw]                        # Monte Carlo draws: uniform, normal, choice, integer
    "wind.wind_from" = { distribution = "uniform", low = "-180 deg", high = "180 deg" }
    upwind = { distribution = "uniform", low = 500.0, high = 700.0 }    # auxiliary (no dot)
    lateral = { distribution = "normal", mean = 0.0, sd = 100.0, low = -250.0, high = 250.0 }
    "wind.seed" = { distribution = "integer", low = 0, high = 2147483646 }
    "controller.onboard_Cn_da_scale" = { distribution = "choice", values = [0.8, 1.0, 1.2] }

    [derived]                     # expressions of the values above, evaluated in order
    "parafoil.x0_n" = "controller.target_n + upwind * cos(wind.wind_from) - lateral * sin(wind.wind_from)"

    [[requirements]]              # verdicts in the report; the exit status is 1 if one fails
    name = "95 % of the landings within 150 m"
    metric = "miss_distance"
    statistic = "p95"             # mean, sd, min, max, median, abs_mean, abs_max, pNN
    max = 150.0

    [[requirements]]
    metric = "heading_error"
    within = "10 deg"             # |value| <= 10 deg (or below = X / above = X)
    at_least_percent = 55.0
    groups = ["A", "B", "C"]      # optional: only these groups

    [[requirements]]
    max_failed_runs = 0           # no run ends in an error

    [table]                       # the summary table (the study's Table I layout)
    heading_tolerance = "10 deg"
    heading_groups = ["A", "B", "C"]   # groups whose heading errors enter the "all" row

    [reference]                   # a published table to print side by side (optional)
    citation = "..."
    [reference.groups.A]
    runs = 56
    miss_mean = 58.4
    ...

Values are SI numbers or strings with a unit ("180 deg"), as in scenarios.

Runs and seeds. Run ``i`` takes grid cell ``i % n_cells`` (so the first N runs spread over the
grid) and, for every drawn factor, the generator ``numpy.random.default_rng([seed, i,
crc32(factor name)])``: a run's values depend only on the master seed, its index and the
factor's own definition, so any run can be re-run alone (``--only i``) with identical results,
and adding a factor does not change the others' draws. Every run's values are generated and
checked against the variables' declared types and ranges before any run starts.

Execution: a local process pool by default (``concurrent.futures.ProcessPoolExecutor``), or an
existing Dask cluster (``dask="tcp://..."``, ``"local"`` for a LocalCluster) through the same
``concurrent.futures`` interface (``Client.get_executor(pure=False)``). Each finished run is
written at once to ``DIR/campaign.sqlite`` (schema below), so an interrupted campaign loses
only the runs in flight and ``resume=True`` runs the missing ones. A run that raises (an FMU
error, a metric that raises) is recorded as failed with its message; the campaign goes on. A
run whose worker process dies (a crash inside an FMU) is re-run alone once, then recorded as
failed. Ctrl-C stops the pool's workers at once; the runs in flight are then missing, not
failed. Workers keep their extracted FMUs per process (the master's FMUUnit cache) and record
every communication step (the scenario's output_interval is not used: the metrics need every
step); traces are decimated to every ``trace_every``-th row.

SQLite schema (``DIR/campaign.sqlite``)::

    campaign(key TEXT PRIMARY KEY, value TEXT)         -- name, definition hash, file text, ...
    runs(run_index INTEGER PRIMARY KEY, grp TEXT, status TEXT ('ok' | 'failed'), error TEXT,
         stop_reason TEXT, sim_time_s REAL, wall_time_s REAL, worker TEXT, finished_at TEXT,
         params_json TEXT, metrics_json TEXT)
    params(run_index INTEGER, name TEXT, value, PRIMARY KEY (run_index, name))   -- the factors
    metrics(run_index INTEGER, name TEXT, value REAL, PRIMARY KEY (run_index, name))  -- SI, NULL = n/a
"""

from __future__ import annotations

import ast
import concurrent.futures as cf
import dataclasses
import datetime as _dt
import hashlib
import itertools
import json
import math
import multiprocessing
import os
import socket
import sqlite3
import sys
import time
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.errors import ModelInputError
from . import metrics as _metrics
from .files import builtin_names, read_toml, resolve
from .runspec import RunSpec, RunSpecError, System, check_setting, file_value, parse_value, settable
from .scenarios import load_scenario


CAMPAIGNS_DIR = Path(__file__).parent / "campaigns"
DB_NAME = "campaign.sqlite"
DISTRIBUTIONS = ("uniform", "normal", "choice", "integer")
STATISTICS = ("mean", "sd", "min", "max", "median", "abs_mean", "abs_max", "pNN (0-100, e.g. p95)")
BACKENDS = ("fmu", "direct")
TRACE_MODES = ("none", "failed", "all")
EXIT_REQUIREMENT_FAILED = 1
EXIT_INTERRUPTED = 130


class CampaignError(RunSpecError):
    """A campaign file, option or output folder is not valid (names the key and the value)."""


# ==============================================================================================
# Definition
# ==============================================================================================

@dataclass(frozen=True)
class Distribution:
    kind: str                       # one of DISTRIBUTIONS
    args: dict

    def draw(self, rng: np.random.Generator):
        a = self.args
        if self.kind == "uniform":
            return float(rng.uniform(a["low"], a["high"]))
        if self.kind == "integer":
            return int(rng.integers(a["low"], a["high"], endpoint=True))
        if self.kind == "choice":
            i = int(rng.choice(len(a["values"]), p=a.get("weights")))
            return a["values"][i]
        lo, hi = a.get("low", -math.inf), a.get("high", math.inf)
        for _ in range(1000):
            v = float(rng.normal(a["mean"], a["sd"]))
            if lo <= v <= hi:
                return v
        raise CampaignError(f"normal(mean={a['mean']}, sd={a['sd']}) truncated to [{lo}, {hi}]: no draw "
                            f"inside the bounds in 1000 tries")


@dataclass(frozen=True)
class Requirement:
    name: str
    kind: str                                  # "statistic" | "percent" | "failures"
    metric: str | None = None
    statistic: str | None = None
    max: float | None = None
    min: float | None = None
    condition: tuple[str, float] | None = None  # ("within" | "below" | "above", x)
    at_least_percent: float | None = None
    max_failed_runs: int | None = None
    groups: tuple[str, ...] | None = None


@dataclass
class Campaign:
    name: str
    description: str
    source: str
    base_dir: Path
    scenario: RunSpec                          # the scenario with the campaign's stop time and step
    runs: int
    seed: int
    backend: str
    fixed: dict[str, object]                   # "inst.var" -> value
    grid: list[tuple[str, list]]
    draws: list[tuple[str, Distribution]]
    derived: list[tuple[str, str, ast.Expression]]
    group_by: str | None
    builtin_metrics: list[str]
    custom_metrics: list[str]
    requirements: list[Requirement]
    traces: str | tuple[int, ...] = "failed"
    trace_every: int = 10
    heading_tolerance: float = math.radians(10.0)
    heading_groups: tuple[str, ...] | None = None
    reference: dict | None = None
    doc: dict = field(default_factory=dict)

    # ----- the runs -----
    @property
    def system(self) -> System:
        return self.scenario.system

    @property
    def n_cells(self) -> int:
        return math.prod(len(v) for _, v in self.grid) if self.grid else 1

    @property
    def factor_names(self) -> list[str]:
        return [n for n, _ in self.grid] + [n for n, _ in self.draws] + [n for n, _, _ in self.derived]

    def factors(self, index: int) -> dict[str, object]:
        """The factor values of run `index` (grid, draws, derived; auxiliaries included)."""
        if not isinstance(index, int) or index < 0:
            raise CampaignError(f"run index {index!r} must be an integer >= 0")
        out: dict[str, object] = {}
        if self.grid:
            cell = index % self.n_cells
            sizes = [len(v) for _, v in self.grid]
            for (name, values), j in zip(self.grid, _unravel(cell, sizes)):
                out[name] = values[j]
        for name, dist in self.draws:
            rng = np.random.default_rng([self.seed, index, zlib.crc32(name.encode())])
            out[name] = dist.draw(rng)
        if self.derived:
            ns = self.flat_parameters(out)
            ns["index"], ns["replicate"] = index, index // self.n_cells
            for name, text, tree in self.derived:
                try:
                    value = _eval(tree.body, ns)
                except Exception as exc:  # noqa: BLE001
                    raise CampaignError(f"campaign {self.name}: run {index}: [derived] {name} = {text!r} "
                                        f"failed: {type(exc).__name__}: {exc}") from None
                out[name] = value
                ns[name] = value
        for name, value in out.items():     # check and coerce (ints to floats for Real variables)
            if "." in name:
                try:
                    out[name] = check_setting(self.system, name, value, f"campaign {self.name}: run {index}")
                except RunSpecError as exc:
                    raise CampaignError(exc.problems) from None
        return out

    def flat_parameters(self, factors: dict) -> dict[str, object]:
        """Every variable's effective value by "inst.var" (start, scenario, fixed, factors)."""
        return _flat_parameters(self.system, self.scenario.parameters, self.fixed, factors)

    def group_of(self, factors: dict) -> str:
        if self.group_by is None:
            return "all"
        if self.group_by in factors:
            return _label(factors[self.group_by])
        return _label(self.flat_parameters(factors)[self.group_by])

    def validate_runs(self, n: int):
        """Generate and check every run's values before anything runs (raises CampaignError)."""
        for i in range(n):
            self.factors(i)

    def plan(self, fmu_dir: str | None = None, backend: str | None = None,
             traces: str | tuple[int, ...] | None = None) -> "RunPlan":
        # every communication step recorded (the metrics need them): the output interval is not used
        spec = dataclasses.replace(self.scenario, output_interval=None).with_overrides(
            backend=backend or self.backend, fmus=fmu_dir, origin=f"campaign {self.name}")
        return RunPlan(spec=spec, fixed=dict(self.fixed), campaign=self.name,
                       builtin_metrics=tuple(self.builtin_metrics), custom_metrics=tuple(self.custom_metrics),
                       search_dir=str(self.base_dir), traces=self.traces if traces is None else traces,
                       trace_every=self.trace_every)

    def definition_hash(self, backend: str | None = None) -> str:
        """What a run's result depends on (not the number of runs, requirements or report)."""
        scen = self.scenario.to_document()
        for key in ("source", "description", "fmus", "backend"):
            scen.pop(key, None)
        scen["system"].pop("source", None)
        d = {"scenario": scen, "seed": self.seed, "backend": backend or self.backend, "fixed": self.fixed,
             "grid": self.grid, "draws": [(n, d.kind, d.args) for n, d in self.draws],
             "derived": [(n, t) for n, t, _ in self.derived], "metrics": self.builtin_metrics,
             "custom_metrics": self.custom_metrics}
        return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _unravel(k: int, sizes: list[int]) -> list[int]:
    out = []
    for s in reversed(sizes):
        out.append(k % s)
        k //= s
    return out[::-1]


def _label(v) -> str:
    if isinstance(v, float) and v.is_integer():
        return str(int(v))
    return str(v)


def _flat_parameters(system: System, scen_params: dict, fixed: dict, factors: dict) -> dict[str, object]:
    flat: dict[str, object] = {}
    for inst in system.order:
        for c in ("parameter", "input"):
            for name in system.variables(inst, c):
                flat[f"{inst}.{name}"] = system.var(inst, name).start
    for inst, vals in scen_params.items():
        for name, v in vals.items():
            flat[f"{inst}.{name}"] = v
    flat.update(fixed)
    flat.update(factors)
    return flat


# ----- expressions ------------------------------------------------------------------------------

def _wrap(a):
    return math.remainder(a, math.tau)


_FUNCS = {"sin": math.sin, "cos": math.cos, "tan": math.tan, "asin": math.asin, "acos": math.acos,
          "atan": math.atan, "atan2": math.atan2, "sqrt": math.sqrt, "hypot": math.hypot, "exp": math.exp,
          "log": math.log, "abs": abs, "min": min, "max": max, "radians": math.radians,
          "degrees": math.degrees, "floor": math.floor, "ceil": math.ceil, "round": round, "wrap": _wrap}
_CONSTS = {"pi": math.pi, "tau": math.tau}
_BINOPS = {ast.Add: lambda a, b: a + b, ast.Sub: lambda a, b: a - b, ast.Mult: lambda a, b: a * b,
           ast.Div: lambda a, b: a / b, ast.Pow: lambda a, b: a ** b, ast.Mod: lambda a, b: a % b,
           ast.FloorDiv: lambda a, b: a // b}
_CMPOPS = {ast.Lt: lambda a, b: a < b, ast.LtE: lambda a, b: a <= b, ast.Gt: lambda a, b: a > b,
           ast.GtE: lambda a, b: a >= b, ast.Eq: lambda a, b: a == b, ast.NotEq: lambda a, b: a != b}


def _dotted(node) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def _compile(text, where: str, known: set[str]) -> ast.Expression:
    """Parse an expression and check it uses only arithmetic, the functions and known names."""
    if not isinstance(text, str):
        raise CampaignError(f"{where} = {text!r} must be an expression in a string")
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise CampaignError(f"{where} = {text!r} is not a valid expression: {exc.msg}") from None

    def check(node):
        if isinstance(node, (ast.Name, ast.Attribute)):
            name = _dotted(node)
            if name is None or (name not in known and name not in _CONSTS):
                raise CampaignError(f"{where} = {text!r}: unknown name {name!r}; use factors defined above, "
                                    f"instance.variable names, index, replicate, pi")
            return
        if isinstance(node, ast.Call):
            fname = node.func.id if isinstance(node.func, ast.Name) else None
            if fname not in _FUNCS or node.keywords:
                raise CampaignError(f"{where} = {text!r}: {ast.unparse(node.func)!r} is not an allowed "
                                    f"function; allowed: {', '.join(_FUNCS)}")
            for a in node.args:
                check(a)
            return
        if isinstance(node, ast.BinOp) and type(node.op) in _BINOPS:
            check(node.left), check(node.right)
            return
        if isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd, ast.Not)):
            check(node.operand)
            return
        if isinstance(node, ast.Compare) and all(type(o) in _CMPOPS for o in node.ops):
            check(node.left)
            for c in node.comparators:
                check(c)
            return
        if isinstance(node, ast.BoolOp):
            for v in node.values:
                check(v)
            return
        if isinstance(node, ast.IfExp):
            check(node.test), check(node.body), check(node.orelse)
            return
        if isinstance(node, ast.Constant) and isinstance(node.value, (int, float, str, bool)):
            return
        raise CampaignError(f"{where} = {text!r}: {type(node).__name__} is not allowed in an expression "
                            f"(arithmetic, comparisons, 'a if c else b' and function calls only)")

    check(tree.body)
    return tree


def _eval(node, ns):
    if isinstance(node, ast.Constant):
        return node.value
    if isinstance(node, (ast.Name, ast.Attribute)):
        name = _dotted(node)
        return ns[name] if name in ns else _CONSTS[name]
    if isinstance(node, ast.BinOp):
        return _BINOPS[type(node.op)](_eval(node.left, ns), _eval(node.right, ns))
    if isinstance(node, ast.UnaryOp):
        v = _eval(node.operand, ns)
        return -v if isinstance(node.op, ast.USub) else (+v if isinstance(node.op, ast.UAdd) else not v)
    if isinstance(node, ast.Call):
        return _FUNCS[node.func.id](*[_eval(a, ns) for a in node.args])
    if isinstance(node, ast.Compare):
        left = _eval(node.left, ns)
        for op, c in zip(node.ops, node.comparators):
            right = _eval(c, ns)
            if not _CMPOPS[type(op)](left, right):
                return False
            left = right
        return True
    if isinstance(node, ast.BoolOp):
        vals = (_eval(v, ns) for v in node.values)
        return all(vals) if isinstance(node.op, ast.And) else any(vals)
    if isinstance(node, ast.IfExp):
        return _eval(node.body, ns) if _eval(node.test, ns) else _eval(node.orelse, ns)
    raise CampaignError(f"cannot evaluate {ast.unparse(node)}")  # pragma: no cover - _compile checked


# ----- loading -----------------------------------------------------------------------------------

_KNOWN_KEYS = ("name", "description", "scenario", "runs", "seed", "backend", "stop_time", "step",
               "group_by", "metrics", "traces", "trace_every", "parameters", "grid", "draw", "derived",
               "requirements", "table", "reference")


def builtin_campaigns() -> list[str]:
    return builtin_names(CAMPAIGNS_DIR)


def load_campaign(ref: str | Path) -> Campaign:
    """A built-in campaign by name, or a campaign file; every key is checked."""
    p = resolve(ref, CAMPAIGNS_DIR, "campaign", CampaignError)
    doc, text = read_toml(p, "campaign", CampaignError)
    c = campaign_from_dict(doc, source=str(p), base_dir=p.resolve().parent)
    c.doc["__text__"] = text
    return c


def _int(doc, key, where, default=None, lo=None):
    v = doc.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int) or (lo is not None and v < lo):
        raise CampaignError(f"{where}: {key} = {v!r} must be an integer" + (f" >= {lo}" if lo is not None else ""))
    return v


def _number(v, where):
    x = parse_value(v, where)
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise CampaignError(f"{where} = {v!r} must be a number (SI, or a string with a unit such as '10 deg')")
    return float(x)


def campaign_from_dict(doc: dict, source: str = "<dict>", base_dir: Path | None = None) -> Campaign:
    """A validated campaign from a parsed TOML document; raises CampaignError."""
    try:
        return _campaign_from_dict(doc, source, base_dir)
    except CampaignError:
        raise
    except ModelInputError as exc:          # from the scenario and value checks
        raise CampaignError(str(exc)) from None


def _campaign_from_dict(doc: dict, source: str, base_dir: Path | None) -> Campaign:
    base_dir = Path(base_dir) if base_dir is not None else Path.cwd()
    name = str(doc.get("name", Path(source).stem))
    where = f"campaign {name}"
    for key in doc:
        if key not in _KNOWN_KEYS:
            raise CampaignError(f"{where}: unknown key {key!r}; allowed: {', '.join(_KNOWN_KEYS)}")

    # base scenario and its overrides
    sref = doc.get("scenario")
    if not isinstance(sref, str) or not sref:
        raise CampaignError(f"{where}: scenario = {sref!r} must name a built-in scenario or a scenario file")
    sp = base_dir / sref
    scenario = load_scenario(str(sp) if (sp.suffix == ".toml" and sp.exists()) else sref)
    try:
        scenario = scenario.with_overrides(step=doc.get("step"), stop=doc.get("stop_time"), origin=where)
    except RunSpecError as exc:
        raise CampaignError(exc.problems) from None
    system = scenario.system
    runs = _int(doc, "runs", where, None, 1) if "runs" in doc else None
    seed = _int(doc, "seed", where, 0, 0)
    backend = doc.get("backend", "fmu")
    if backend not in BACKENDS:
        raise CampaignError(f"{where}: backend = {backend!r}; allowed: {', '.join(BACKENDS)}")

    def value_for(key, raw, what):
        if "." not in key:
            return parse_value(raw, what)
        return check_setting(system, key, file_value(system, key, raw, base_dir), what.removesuffix(f" {key}"))

    def section(key):
        t = doc.get(key, {})
        if not isinstance(t, dict):
            raise CampaignError(f"{where}: [{key}] must be a table of \"instance.variable\" = ...")
        return t

    seen: dict[str, str] = {}

    def declare(key, sec):
        if not isinstance(key, str) or not key:
            raise CampaignError(f"{where}: [{sec}] has an empty key")
        if key in seen:
            raise CampaignError(f"{where}: {key!r} is given in both [{seen[key]}] and [{sec}]")
        if "." in key:
            settable(system, key, f"{where}: [{sec}]")
        elif sec in ("parameters",) or not key.isidentifier() or key in _FUNCS or key in _CONSTS \
                or key in ("index", "replicate"):
            raise CampaignError(f"{where}: [{sec}] {key!r} is neither instance.variable nor a valid "
                                f"auxiliary name (an identifier, not a function or constant name)")
        seen[key] = sec

    fixed = {}
    for key, raw in section("parameters").items():
        declare(key, "parameters")
        fixed[key] = value_for(key, raw, f"{where}: [parameters] {key}")

    grid = []
    for key, values in section("grid").items():
        declare(key, "grid")
        if not isinstance(values, list) or not values:
            raise CampaignError(f"{where}: [grid] {key} = {values!r} must be a non-empty list of values")
        grid.append((key, [value_for(key, v, f"{where}: [grid] {key}") for v in values]))

    draws = []
    for key, spec in section("draw").items():
        declare(key, "draw")
        draws.append((key, _distribution(spec, key, f"{where}: [draw] {key}", value_for)))

    known = set(_flat_parameters(system, scenario.parameters, {}, {})) | {"index", "replicate"}
    known |= {k for k in seen if "." not in k}
    derived = []
    for key, text in section("derived").items():
        declare(key, "derived")
        tree = _compile(text, f"{where}: [derived] {key}", known - {k for k in seen if seen[k] == "derived"}
                        | {n for n, _, _ in derived})
        derived.append((key, text, tree))

    n_cells = math.prod(len(v) for _, v in grid) if grid else 1
    if runs is None:
        runs = n_cells
    group_by = doc.get("group_by")
    if group_by is not None:
        if not isinstance(group_by, str) or group_by in ("index", "replicate") or (
                group_by not in seen and group_by not in known):
            raise CampaignError(f"{where}: group_by = {group_by!r} must name a factor or an instance.variable; "
                                f"factors: {', '.join(seen) or 'none'}")

    # metrics
    mlist = doc.get("metrics", list(_metrics.BUILTIN))
    if not isinstance(mlist, list) or not all(isinstance(m, str) for m in mlist):
        raise CampaignError(f"{where}: metrics = {mlist!r} must be a list of metric names")
    builtin, custom = [], []
    for m in mlist:
        if m in _metrics.BUILTIN:
            builtin.append(m)
        elif "." in m or ":" in m:
            try:
                _metrics.resolve(m, base_dir)
            except ModelInputError as exc:
                raise CampaignError(f"{where}: {exc}") from None
            custom.append(m)
        else:
            raise CampaignError(f"{where}: metrics: {m!r} is not a built-in metric ({', '.join(_metrics.BUILTIN)}) "
                                f"nor a dotted name 'module:function'")
    for needed in ("landed", "miss_distance", "miss_north", "miss_east", "heading_error"):   # the report's
        if needed not in builtin:
            builtin.append(needed)

    requirements = [_requirement(r, i, where, builtin, custom, grid, group_by)
                    for i, r in enumerate(doc.get("requirements", []))]

    traces = doc.get("traces", "failed")
    if isinstance(traces, list):
        if not all(isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in traces):
            raise CampaignError(f"{where}: traces = {traces!r}: a list must hold run indices (integers >= 0)")
        traces = tuple(traces)
    elif traces not in TRACE_MODES:
        raise CampaignError(f"{where}: traces = {traces!r}; allowed: {', '.join(TRACE_MODES)} or a list of "
                            f"run indices")
    trace_every = _int(doc, "trace_every", where, 10, 1)

    table = doc.get("table", {})
    if not isinstance(table, dict) or set(table) - {"heading_tolerance", "heading_groups"}:
        raise CampaignError(f"{where}: [table] allows heading_tolerance and heading_groups; got {table!r}")
    tol = _number(table.get("heading_tolerance", "10 deg"), f"{where}: [table] heading_tolerance")
    hg = table.get("heading_groups")
    if hg is not None and not (isinstance(hg, list) and all(isinstance(g, str) for g in hg)):
        raise CampaignError(f"{where}: [table] heading_groups = {hg!r} must be a list of group names")

    reference = _reference(doc.get("reference"), where)
    return Campaign(name=name, description=str(doc.get("description", "")), source=source, base_dir=base_dir,
                    scenario=scenario, runs=runs, seed=seed, backend=backend, fixed=fixed, grid=grid,
                    draws=draws, derived=derived, group_by=group_by, builtin_metrics=builtin,
                    custom_metrics=custom, requirements=requirements, traces=traces, trace_every=trace_every,
                    heading_tolerance=tol, heading_groups=tuple(hg) if hg is not None else None,
                    reference=reference, doc=dict(doc))


def _distribution(spec, key, where, value_for) -> Distribution:
    if not isinstance(spec, dict) or "distribution" not in spec:
        raise CampaignError(f"{where} = {spec!r} must be a table with 'distribution' = one of "
                            f"{', '.join(DISTRIBUTIONS)}")
    kind = spec["distribution"]
    allowed = {"uniform": ({"low", "high"}, set()), "normal": ({"mean", "sd"}, {"low", "high"}),
               "choice": ({"values"}, {"weights"}), "integer": ({"low", "high"}, set())}
    if kind not in allowed:
        raise CampaignError(f"{where}: distribution = {kind!r} is unknown; allowed: {', '.join(DISTRIBUTIONS)}")
    need, opt = allowed[kind]
    keys = set(spec) - {"distribution"}
    if need - keys or keys - need - opt:
        optional = f" (optional {', '.join(sorted(opt))})" if opt else ""
        raise CampaignError(f"{where}: a {kind} distribution takes {', '.join(sorted(need))}{optional}; "
                            f"got {', '.join(sorted(keys))}")
    args: dict = {}
    if kind == "choice":
        vals = spec["values"]
        if not isinstance(vals, list) or not vals:
            raise CampaignError(f"{where}: values = {vals!r} must be a non-empty list")
        args["values"] = [value_for(key, v, f"{where}: values") for v in vals]
        if "weights" in spec:
            w = spec["weights"]
            if (not isinstance(w, list) or len(w) != len(vals)
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x >= 0 for x in w)
                    or sum(w) <= 0):
                raise CampaignError(f"{where}: weights = {w!r} must be {len(vals)} numbers >= 0, not all zero")
            args["weights"] = [x / sum(w) for x in w]
        return Distribution(kind, args)
    if kind == "integer":
        for k in ("low", "high"):
            v = spec[k]
            if isinstance(v, bool) or not isinstance(v, int):
                raise CampaignError(f"{where}: {k} = {v!r} must be an integer")
            args[k] = v
    else:
        for k in need | (opt & keys):
            args[k] = _number(spec[k], f"{where}: {k}")
    if kind == "normal":
        if args["sd"] <= 0:
            raise CampaignError(f"{where}: sd = {spec['sd']!r} must be > 0")
        lo, hi = args.get("low", -math.inf), args.get("high", math.inf)
    else:
        lo, hi = args["low"], args["high"]
    if not lo <= hi:
        raise CampaignError(f"{where}: low = {spec.get('low')!r} must not exceed high = {spec.get('high')!r}")
    if "." in key:   # the bounds a draw can reach must be allowed values of the variable
        for k in ("low", "high"):
            if k in args:
                value_for(key, args[k], f"{where}: {k}")
    return Distribution(kind, args)


def _requirement(r, i, where, builtin, custom, grid, group_by) -> Requirement:
    w = f"{where}: requirement {i + 1}"
    if not isinstance(r, dict):
        raise CampaignError(f"{w} must be a table ([[requirements]])")
    name = str(r.get("name", f"requirement {i + 1}"))
    w = f"{where}: requirement {name!r}"
    groups = r.get("groups")
    if groups is not None:
        if not (isinstance(groups, list) and groups and all(isinstance(g, (str, int, float)) for g in groups)):
            raise CampaignError(f"{w}: groups = {groups!r} must be a non-empty list of group names")
        labels = None
        for n, values in grid:
            if n == group_by:
                labels = {_label(v) for v in values}
        groups = tuple(_label(g) for g in groups)
        if labels is not None and set(groups) - labels:
            raise CampaignError(f"{w}: groups {sorted(set(groups) - labels)} are not values of "
                                f"{group_by}; allowed: {', '.join(sorted(labels))}")
    keys = set(r) - {"name", "groups"}
    if "max_failed_runs" in r:
        if keys != {"max_failed_runs"}:
            raise CampaignError(f"{w}: max_failed_runs takes no other keys; got {', '.join(sorted(keys))}")
        v = r["max_failed_runs"]
        if isinstance(v, bool) or not isinstance(v, int) or v < 0:
            raise CampaignError(f"{w}: max_failed_runs = {v!r} must be an integer >= 0")
        return Requirement(name, "failures", max_failed_runs=v, groups=groups)
    metric = r.get("metric")
    if not isinstance(metric, str):
        raise CampaignError(f"{w}: needs metric = \"<name>\" (or max_failed_runs = N)")
    if metric not in builtin and not custom:
        hint = ("; add it to metrics" if metric in _metrics.BUILTIN else "")
        raise CampaignError(f"{w}: metric {metric!r} is not computed by this campaign ({', '.join(builtin)}){hint}")
    conds = [k for k in ("within", "below", "above") if k in r]
    if "statistic" in r:
        stat = r["statistic"]
        ok = stat in ("mean", "sd", "min", "max", "median", "abs_mean", "abs_max") or (
            isinstance(stat, str) and stat.startswith("p") and _is_percentile(stat[1:]))
        if not ok:
            raise CampaignError(f"{w}: statistic = {stat!r} is unknown; allowed: {', '.join(STATISTICS)}")
        extra = keys - {"metric", "statistic", "max", "min"}
        if extra or not ({"max", "min"} & keys):
            raise CampaignError(f"{w}: a statistic requirement takes max and/or min (a bound on the statistic)"
                                + (f"; unexpected: {', '.join(sorted(extra))}" if extra else ""))
        return Requirement(name, "statistic", metric=metric, statistic=stat,
                           max=_number(r["max"], f"{w}: max") if "max" in r else None,
                           min=_number(r["min"], f"{w}: min") if "min" in r else None, groups=groups)
    if len(conds) == 1:
        extra = keys - {"metric", conds[0], "at_least_percent"}
        if extra or "at_least_percent" not in r:
            raise CampaignError(f"{w}: a {conds[0]} requirement takes at_least_percent = Y"
                                + (f"; unexpected: {', '.join(sorted(extra))}" if extra else ""))
        pct = _number(r["at_least_percent"], f"{w}: at_least_percent")
        if not 0.0 <= pct <= 100.0:
            raise CampaignError(f"{w}: at_least_percent = {pct} must be within [0, 100]")
        x = _number(r[conds[0]], f"{w}: {conds[0]}")
        if conds[0] == "within" and x < 0:
            raise CampaignError(f"{w}: within = {r['within']!r} must be >= 0")
        return Requirement(name, "percent", metric=metric, condition=(conds[0], x), at_least_percent=pct,
                           groups=groups)
    raise CampaignError(f"{w}: give either statistic = ... with max/min, one of within/below/above with "
                        f"at_least_percent, or max_failed_runs = N; got {', '.join(sorted(keys)) or 'nothing'}")


def _is_percentile(s: str) -> bool:
    try:
        return 0.0 <= float(s) <= 100.0
    except ValueError:
        return False


_REF_COLUMNS = ("runs", "miss_mean", "miss_sd", "heading_error_mean", "heading_error_sd", "percent_heading_within")


def _reference(ref, where) -> dict | None:
    if ref is None:
        return None
    w = f"{where}: [reference]"
    if not isinstance(ref, dict) or not isinstance(ref.get("groups"), dict):
        raise CampaignError(f"{w} needs citation = \"...\" and [reference.groups.<group>] tables")
    extra = set(ref) - {"citation", "note", "groups", "label"}
    if extra:
        raise CampaignError(f"{w}: unknown key(s) {', '.join(sorted(extra))}; allowed: citation, label, note, groups")
    groups = {}
    for g, row in ref["groups"].items():
        if not isinstance(row, dict):
            raise CampaignError(f"{w}.groups.{g} must be a table of {', '.join(_REF_COLUMNS)}")
        out = {}
        for k, v in row.items():
            if k not in _REF_COLUMNS:
                raise CampaignError(f"{w}.groups.{g}: unknown column {k!r}; allowed: {', '.join(_REF_COLUMNS)}")
            if k.startswith("heading_error") and not (isinstance(v, str) and v.strip().endswith(("deg", "rad"))):
                raise CampaignError(f"{w}.groups.{g}.{k} = {v!r}: give the angle with its unit, e.g. \"-3.3 deg\"")
            out[k] = _number(v, f"{w}.groups.{g}.{k}")
        groups[str(g)] = out
    return {"citation": str(ref.get("citation", "")), "label": str(ref.get("label", "reference")),
            "note": str(ref.get("note", "")), "groups": groups}


# ==============================================================================================
# One run (in a worker process, a Dask worker, or here)
# ==============================================================================================

@dataclass
class RunPlan:
    """Everything a worker needs to fly a run: picklable, independent of the campaign file."""

    spec: RunSpec            # the campaign's scenario: stop time, step, backend, FMU folder
    fixed: dict
    campaign: str
    builtin_metrics: tuple
    custom_metrics: tuple
    search_dir: str | None
    traces: str | tuple
    trace_every: int

    def spec_for(self, index: int, factors: dict) -> RunSpec:
        """The run specification of run `index`: the scenario with the fixed values and the run's."""
        values = {k: v for k, v in itertools.chain(self.fixed.items(), factors.items()) if "." in k}
        return self.spec.with_overrides(values=values, origin=f"campaign {self.campaign}: run {index}")

    def wants_trace(self, index: int, failed: bool) -> bool:
        if isinstance(self.traces, tuple):
            return index in self.traces or failed
        return self.traces == "all" or (self.traces == "failed" and failed)


_WORKER_METRICS: dict[str, object] = {}        # per process: dotted name -> function


def execute_run(plan: RunPlan, index: int, factors: dict) -> dict:
    """Fly run `index` with its factor values; never raises: failures come back as records."""
    from .master import CoSimError, run
    if _STARTED is not None:
        _STARTED.put(index)
    t0 = time.perf_counter()
    rec = {"index": index, "status": "ok", "error": None, "metrics": {}, "stop_reason": None,
           "sim_time_s": None, "worker": f"{socket.gethostname()}:{os.getpid()}", "trace": None}
    res = None
    try:
        spec = plan.spec_for(index, factors)
        flat = _flat_parameters(plan.spec.system, plan.spec.parameters, plan.fixed, factors)
        customs = []
        for ref in plan.custom_metrics:
            if ref not in _WORKER_METRICS:
                _WORKER_METRICS[ref] = _metrics.resolve(ref, plan.search_dir)
            customs.append((ref, _WORKER_METRICS[ref]))
        res = run(spec, progress=False)
        rec["stop_reason"], rec["sim_time_s"] = res.stop_reason, res.final_time
        rec["metrics"] = _metrics.compute(res, flat, list(plan.builtin_metrics), customs)
    except CoSimError as exc:
        rec["status"], rec["error"] = "failed", str(exc)
        rec["stop_reason"] = "error"
        if res is None and exc.partial is not None:
            res = exc.partial
            rec["sim_time_s"] = res.final_time
    except Exception as exc:  # noqa: BLE001 - every failure is recorded, the campaign goes on
        rec["status"], rec["error"] = "failed", f"{type(exc).__name__}: {exc}"
        rec["stop_reason"] = rec["stop_reason"] or "error"
    if res is not None and len(res.time) and plan.wants_trace(index, rec["status"] != "ok"):
        n = len(res.time)
        keep = list(range(0, n, plan.trace_every))
        if keep[-1] != n - 1:
            keep.append(n - 1)
        rec["trace"] = (list(res.columns), res.time[keep].copy(), res.data[keep].copy())
    rec["wall_time_s"] = time.perf_counter() - t0
    return rec


# ==============================================================================================
# Results database
# ==============================================================================================

_SCHEMA = """
CREATE TABLE IF NOT EXISTS campaign (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS runs (
    run_index INTEGER PRIMARY KEY,
    grp TEXT,
    status TEXT NOT NULL CHECK (status IN ('ok', 'failed')),
    error TEXT,
    stop_reason TEXT,
    sim_time_s REAL,
    wall_time_s REAL,
    worker TEXT,
    finished_at TEXT,
    params_json TEXT NOT NULL,
    metrics_json TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS params (
    run_index INTEGER NOT NULL REFERENCES runs (run_index),
    name TEXT NOT NULL,
    value,
    PRIMARY KEY (run_index, name)
);
CREATE TABLE IF NOT EXISTS metrics (
    run_index INTEGER NOT NULL REFERENCES runs (run_index),
    name TEXT NOT NULL,
    value REAL,
    PRIMARY KEY (run_index, name)
);
"""


def _nan_to_none(v):
    return None if isinstance(v, float) and math.isnan(v) else v


class Store:
    """The campaign's SQLite file; one transaction per finished run (only this process writes)."""

    def __init__(self, path: Path):
        self.path = Path(path)
        self.conn = sqlite3.connect(str(self.path))
        self.conn.execute("PRAGMA journal_mode=WAL")
        self.conn.execute("PRAGMA synchronous=NORMAL")
        self.conn.executescript(_SCHEMA)

    def close(self):
        self.conn.close()

    def meta(self) -> dict[str, str]:
        return dict(self.conn.execute("SELECT key, value FROM campaign"))

    def set_meta(self, values: dict[str, object]):
        with self.conn:
            self.conn.executemany("INSERT OR REPLACE INTO campaign (key, value) VALUES (?, ?)",
                                  [(k, str(v)) for k, v in values.items()])

    def done(self) -> set[int]:
        return {r[0] for r in self.conn.execute("SELECT run_index FROM runs")}

    def record(self, rec: dict, group: str, factors: dict):
        metrics = {k: _nan_to_none(v) for k, v in rec["metrics"].items()}
        now = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
        i = rec["index"]
        with self.conn:
            self.conn.execute("DELETE FROM params WHERE run_index = ?", (i,))
            self.conn.execute("DELETE FROM metrics WHERE run_index = ?", (i,))
            self.conn.execute(
                "INSERT OR REPLACE INTO runs (run_index, grp, status, error, stop_reason, sim_time_s, wall_time_s, "
                "worker, finished_at, params_json, metrics_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (i, group, rec["status"], rec["error"], rec["stop_reason"], rec["sim_time_s"], rec["wall_time_s"],
                 rec["worker"], now, json.dumps(factors), json.dumps(metrics)))
            self.conn.executemany("INSERT INTO params (run_index, name, value) VALUES (?, ?, ?)",
                                  [(i, k, v) for k, v in factors.items()])
            self.conn.executemany("INSERT INTO metrics (run_index, name, value) VALUES (?, ?, ?)",
                                  [(i, k, v) for k, v in metrics.items()])

    def rows(self, limit: int | None = None) -> list[dict]:
        """Every recorded run, by index; metrics NaN where not applicable."""
        q = ("SELECT run_index, grp, status, error, stop_reason, sim_time_s, wall_time_s, worker, params_json, "
             "metrics_json FROM runs ORDER BY run_index")
        out = []
        for r in self.conn.execute(q):
            if limit is not None and r[0] >= limit:
                break
            m = {k: (math.nan if v is None else float(v)) for k, v in json.loads(r[9]).items()}
            out.append({"index": r[0], "group": r[1], "status": r[2], "error": r[3], "stop_reason": r[4],
                        "sim_time_s": r[5], "wall_time_s": r[6], "worker": r[7], "params": json.loads(r[8]),
                        "metrics": m})
        return out


# ==============================================================================================
# The campaign run
# ==============================================================================================

@dataclass
class Outcome:
    summary: dict
    report: str
    exit_status: int
    interrupted: bool = False
    ran: int = 0


def _write_trace(out_dir: Path, rec: dict):
    cols, t, data = rec["trace"]
    d = out_dir / "traces"
    d.mkdir(exist_ok=True)
    table = np.column_stack([t, data]) if len(t) else np.empty((0, 1 + len(cols)))
    np.savetxt(d / f"run_{rec['index']:05d}.csv", table, delimiter=",", header=",".join(["time"] + cols),
               comments="", fmt="%.10g")


def _open_store(campaign: Campaign, out_dir: Path, backend: str, resume: bool) -> Store:
    from .files import source_hash
    out_dir.mkdir(parents=True, exist_ok=True)
    store = Store(out_dir / DB_NAME)
    meta, done = store.meta(), store.done()
    dhash = campaign.definition_hash(backend)
    if meta and meta.get("definition_hash") != dhash:
        if resume or done:
            store.close()
            raise CampaignError(
                f"{out_dir / DB_NAME} holds campaign {meta.get('name')!r} (definition {meta.get('definition_hash')}), "
                f"not this definition of {campaign.name!r} ({dhash}, backend {backend}); its runs would not "
                f"match: use another --out folder")
    if done and not resume:
        store.close()
        raise CampaignError(f"{out_dir / DB_NAME} already holds {len(done)} run(s) of this campaign: "
                            f"use --resume to run the missing ones, or another --out folder")
    src = source_hash()[:12]
    if done and meta.get("model_source_hash") not in (None, src):
        print(f"campaign {campaign.name}: warning: the models changed since the recorded runs "
              f"({meta['model_source_hash']} -> {src}); resumed runs use the new models", file=sys.stderr)
    if not done:                         # a new database, or one whose campaign never finished a run
        store.set_meta({"name": campaign.name, "definition_hash": dhash, "source": campaign.source,
                        "seed": campaign.seed, "backend": backend, "model_source_hash": src,
                        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                        "campaign_toml": campaign.doc.get("__text__", json.dumps(
                            {k: v for k, v in campaign.doc.items() if k != "__text__"}, default=str))})
    return store


_STARTED_CTX = multiprocessing.get_context()
_STARTED = None        # in a pool worker: the queue that learns which runs started


def _pool_worker_init(started):
    """Pool workers leave Ctrl-C to the campaign process, which stops them (see _shutdown), and
    report each run they start (to find the run that was in flight when a worker died)."""
    import signal
    global _STARTED
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _STARTED = started


def _make_executor(workers: int, dask, started=None):
    """(executor, closer): a process pool, or the concurrent.futures face of a Dask client."""
    if dask is None:
        return cf.ProcessPoolExecutor(max_workers=workers, mp_context=_STARTED_CTX, initializer=_pool_worker_init,
                                      initargs=(started,)), None
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover
        raise CampaignError("--dask needs the 'distributed' package (pip install distributed)") from None
    closers = []
    if isinstance(dask, Client):
        client = dask
    elif dask == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
        client = Client(cluster)
        closers += [client.close, cluster.close]
    else:
        try:
            client = Client(str(dask), timeout="10s")
        except OSError as exc:
            raise CampaignError(f"--dask {dask}: cannot reach a Dask scheduler there: {exc}") from None
        closers.append(client.close)

    def close():
        for c in closers:
            try:
                c()
            except Exception:  # noqa: BLE001
                pass
    # pure=False: runs with equal arguments must never be merged into one task
    return client.get_executor(pure=False), close


def _progress(total: int, enabled: bool | None, name: str):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled or total == 0:
        return None
    from tqdm import tqdm
    return tqdm(total=total, unit="run", desc=name, dynamic_ncols=True, mininterval=0.5)


def run_campaign(campaign: Campaign, out_dir: str | Path, *, workers: int | None = None, dask=None,
                 resume: bool = False, runs: int | None = None, backend: str | None = None,
                 fmu_dir: str | Path | None = None, progress: bool | None = None, plots: bool = True,
                 traces=None) -> Outcome:
    """Run the campaign's missing runs into out_dir, then write its report.

    workers: processes of the local pool (default: the CPU count); 0 runs in this process.
    dask: None, "local" (a LocalCluster of `workers` processes), a scheduler address or a
    distributed.Client. runs: only the first N runs (default: the campaign's `runs`).
    """
    out_dir = Path(out_dir)
    backend = backend or campaign.backend
    if backend not in BACKENDS:
        raise CampaignError(f"backend = {backend!r}; allowed: {', '.join(BACKENDS)}")
    n = campaign.runs if runs is None else runs
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise CampaignError(f"--runs {n!r} must be a positive integer")
    if workers is None:
        workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise CampaignError(f"--workers {workers!r} must be an integer >= 0 (0: in this process)")
    campaign.validate_runs(n)
    store = _open_store(campaign, out_dir, backend, resume)
    try:
        todo = [i for i in range(n) if i not in store.done()]
        factors = {i: campaign.factors(i) for i in todo}
        fdir = None
        if backend == "fmu" and todo:
            from .runner import default_fmu_dir, ensure_fmus
            d = Path(fmu_dir) if fmu_dir else default_fmu_dir()
            ensure_fmus(d, sorted(set(campaign.system.components.values())))   # build once, here
            # the same machine (a pool, a LocalCluster) shares this folder; remote Dask workers use
            # their own per-version cache unless --fmus names a (shared) folder
            fdir = str(d.resolve()) if (dask is None or dask == "local" or fmu_dir) else None
        plan = campaign.plan(fdir, backend, traces)
        interrupted = False
        t_start = time.perf_counter()
        ui = {"bar": None}                  # the progress bar, made once the workers exist
        counts = {"ok": 0, "failed": 0}

        def make_bar():
            if ui["bar"] is None:
                ui["bar"] = _progress(len(todo), progress, campaign.name)

        def record(rec):
            i = rec["index"]
            store.record({k: v for k, v in rec.items() if k != "trace"}, campaign.group_of(factors[i]), factors[i])
            if rec.get("trace") is not None:
                _write_trace(out_dir, rec)
            counts[rec["status"]] += 1
            bar = ui["bar"]
            if bar is not None:
                bar.update(1)
                bar.set_postfix_str(f"ok {counts['ok']}, failed {counts['failed']}, "
                                    f"remaining {len(todo) - counts['ok'] - counts['failed']}")

        try:
            if todo and workers == 0 and dask is None:
                make_bar()
                for i in todo:
                    record(execute_run(plan, i, factors[i]))
            elif todo:
                n_workers = min(workers or 1, len(todo)) if dask is None else (workers or 2)
                _run_pool(plan, todo, factors, n_workers, dask, record, make_bar)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if ui["bar"] is not None:
                ui["bar"].close()
        elapsed = time.perf_counter() - t_start
        from .campaign_report import write_report
        summary, text = write_report(campaign, store, out_dir, plots=plots, runs_planned=n,
                                     extra={"backend": backend, "elapsed_s": elapsed, "runs_this_session":
                                            counts["ok"] + counts["failed"], "interrupted": interrupted,
                                            "executor": "in-process" if (workers == 0 and dask is None) else
                                            ("dask" if dask is not None else f"process pool ({workers})")})
    finally:
        store.close()
    status = EXIT_INTERRUPTED if interrupted else (0 if summary["requirements_passed"] else EXIT_REQUIREMENT_FAILED)
    return Outcome(summary, text, status, interrupted, counts["ok"] + counts["failed"])


def _failed(i: int, error: str) -> dict:
    return {"index": i, "status": "failed", "error": error, "metrics": {}, "stop_reason": "error",
            "sim_time_s": None, "wall_time_s": None, "worker": None, "trace": None}


def _run_pool(plan, todo, factors, workers, dask, record, make_bar):
    """Submit every run, record each as it finishes.

    A worker process that dies (a crash inside an FMU) breaks a ProcessPoolExecutor and every
    unfinished run in it. The runs that had started and not finished are the suspects: each is
    re-run alone in a fresh one-process pool (a second death records it as failed); the runs
    that had not started go to a new pool.
    """
    from concurrent.futures.process import BrokenProcessPool
    pending = list(todo)
    idle_breaks = 0
    while pending:
        started = _STARTED_CTX.SimpleQueue() if dask is None else None
        executor, close = _make_executor(workers, dask, started)
        broken = []
        try:
            futures = {executor.submit(execute_run, plan, i, factors[i]): i for i in pending}
            pending = []
            make_bar()                       # after the pool has forked its workers
            for fut in cf.as_completed(futures):
                i = futures[fut]
                try:
                    rec = fut.result()
                except BrokenProcessPool:
                    broken.append(i)
                    continue
                except Exception as exc:  # noqa: BLE001 - e.g. a Dask worker lost: the run failed
                    rec = _failed(i, f"executor: {type(exc).__name__}: {exc}")
                record(rec)
        except BaseException:
            _shutdown(executor, cancel=True)
            if close:
                close()
            raise
        _shutdown(executor, cancel=False)
        if close:
            close()
        if not broken:
            continue
        ran = set()
        while not started.empty():
            ran.add(started.get())
        ran &= set(broken)
        idle_breaks = 0 if ran else idle_breaks + 1
        if idle_breaks >= 2:
            raise CampaignError("the worker processes died twice before starting a run: the process pool "
                                "cannot work here (memory? a broken installation?)")
        for i in sorted(broken):
            if i not in ran:
                pending.append(i)
                continue
            alone, _ = _make_executor(1, None, None)
            try:
                record(alone.submit(execute_run, plan, i, factors[i]).result())
            except BrokenProcessPool:
                record(_failed(i, "the worker process died during this run (twice, the second time alone): "
                                  "a crash inside an FMU?"))
            finally:
                _shutdown(alone, cancel=False)


def _shutdown(executor, cancel: bool):
    """Shut an executor down; with cancel (an interrupt), stop this pool's own worker processes
    at once: the runs in flight are lost (not recorded) and a resume runs them again."""
    if cancel and isinstance(executor, cf.ProcessPoolExecutor):
        for proc in list((getattr(executor, "_processes", None) or {}).values()):
            try:
                proc.terminate()
            except Exception:  # noqa: BLE001
                pass
    try:
        executor.shutdown(wait=not cancel, cancel_futures=cancel)
    except TypeError:            # distributed's ClientExecutor: no cancel_futures
        if cancel:
            for f in list(getattr(executor, "_futures", ())):
                try:
                    f.cancel()
                except Exception:  # noqa: BLE001
                    pass
        executor.shutdown(wait=not cancel)


def run_single(campaign: Campaign, index: int, *, backend: str | None = None, fmu_dir=None):
    """Re-run one run of the campaign here, from the file and its index: (record, factors).

    The record is what a campaign stores for the run (status, metrics, ...), with a full-rate
    trace.
    """
    facs = campaign.factors(index)          # checked like every run's values
    backend = backend or campaign.backend
    fdir = None
    if backend == "fmu":
        from .runner import default_fmu_dir
        fdir = str(Path(fmu_dir) if fmu_dir else default_fmu_dir())
    plan = campaign.plan(fdir, backend, "all")
    plan.trace_every = 1
    rec = execute_run(plan, index, facs)
    return rec, facs


# ==============================================================================================
# Command line
# ==============================================================================================

def add_campaign_subcommand(subparsers):
    """Add `parafoil-cosim campaign` to the CLI's subparsers."""
    c = subparsers.add_parser(
        "campaign", help="run a test campaign (grid / Monte Carlo runs, metrics, requirements, report)",
        description="Run a campaign file (or a built-in campaign: landing-accuracy) on a local process pool "
                    "or a Dask cluster; every run is stored in DIR/campaign.sqlite as it finishes; then "
                    "write the report: DIR/summary.json, DIR/report.txt, DIR/dispersion.png, "
                    "DIR/histograms.png. Exit status 1 if a requirement fails, 2 on bad input.")
    c.add_argument("file", nargs="?", metavar="FILE", help="campaign TOML file or built-in campaign name")
    c.add_argument("--out", default=None, metavar="DIR", help="output folder (default ./out/<campaign name>)")
    c.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPU count; 0: in this process, no pool)")
    c.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (tcp://host:8786); 'local' starts a LocalCluster "
                        "of --workers processes")
    c.add_argument("--resume", action="store_true", help="run only the runs missing from DIR's database")
    c.add_argument("--runs", type=int, default=None, metavar="N", help="only the first N runs")
    c.add_argument("--only", default=None, metavar="INDEX[,INDEX...]",
                   help="re-run these runs alone in this process (full-rate result in DIR/only/), print their "
                        "values and metrics and compare them with DIR's database if it has them")
    c.add_argument("--backend", choices=BACKENDS, default=None,
                   help="fmu (the FMUs, default unless the campaign says otherwise) or direct")
    c.add_argument("--fmus", default=None, metavar="DIR", help="folder with the FMUs (built there if missing)")
    c.add_argument("--traces", default=None, metavar="WHICH",
                   help="per-run traces in DIR/traces/: none, failed (default), all, or indices 3,17")
    c.add_argument("--report-only", action="store_true", help="only rewrite the report from DIR's database")
    c.add_argument("--dry-run", action="store_true", help="check the file and print the runs' values; run nothing")
    c.add_argument("--list", action="store_true", help="list the built-in campaigns")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--no-plots", action="store_true", help="no PNG plots")
    c.set_defaults(func=_cmd_campaign)
    return c


def _parse_indices(text: str, what: str) -> tuple[int, ...]:
    try:
        out = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise CampaignError(f"{what} {text!r}: expected run indices like 3 or 3,17") from None
    if not out or any(i < 0 for i in out):
        raise CampaignError(f"{what} {text!r}: expected run indices >= 0")
    return out


def _cmd_campaign(args) -> int:
    if args.list:
        for name in builtin_campaigns():
            print(f"{name:20s} {load_campaign(name).description}")
        return 0
    if not args.file:
        raise CampaignError("campaign: give a campaign FILE or a built-in name (--list shows them)")
    campaign = load_campaign(args.file)
    out = Path(args.out) if args.out else Path("out") / campaign.name
    traces = None
    if args.traces is not None:
        traces = args.traces if args.traces in TRACE_MODES else _parse_indices(args.traces, "--traces")
    if args.dry_run:
        n = args.runs or campaign.runs
        campaign.validate_runs(n)
        print(f"campaign {campaign.name}: {n} run(s) of scenario {campaign.scenario.name!r}, seed {campaign.seed}, "
              f"{campaign.n_cells} grid cell(s); values are valid")
        for i in range(n):
            print(json.dumps({"index": i, "group": campaign.group_of(campaign.factors(i)), **campaign.factors(i)}))
        return 0
    if args.only is not None:
        return _cmd_only(campaign, out, _parse_indices(args.only, "--only"), args)
    if args.report_only:
        from .campaign_report import write_report
        if not (out / DB_NAME).exists():
            raise CampaignError(f"--report-only: {out / DB_NAME} does not exist")
        store = Store(out / DB_NAME)
        try:
            summary, text = write_report(campaign, store, out, plots=not args.no_plots,
                                         runs_planned=args.runs or campaign.runs)
        finally:
            store.close()
        print(text)
        return 0 if summary["requirements_passed"] else EXIT_REQUIREMENT_FAILED
    outcome = run_campaign(campaign, out, workers=args.workers, dask=args.dask, resume=args.resume, runs=args.runs,
                           backend=args.backend, fmu_dir=args.fmus, progress=False if args.no_progress else None,
                           plots=not args.no_plots, traces=traces)
    print(outcome.report)
    if outcome.interrupted:
        print(f"parafoil-cosim campaign: interrupted; {outcome.summary['runs_total']} run(s) are in {out / DB_NAME}: "
              f"run again with --resume to finish", file=sys.stderr)
    return outcome.exit_status


def _cmd_only(campaign: Campaign, out: Path, indices, args) -> int:
    recorded = {}
    if (out / DB_NAME).exists():
        store = Store(out / DB_NAME)
        try:
            if store.meta().get("definition_hash") == campaign.definition_hash(args.backend or campaign.backend):
                recorded = {r["index"]: r for r in store.rows() if r["index"] in indices}
        finally:
            store.close()
    status = 0
    d = out / "only"
    d.mkdir(parents=True, exist_ok=True)
    for i in indices:
        rec, facs = run_single(campaign, i, backend=args.backend, fmu_dir=args.fmus)
        if rec.get("trace") is not None:
            cols, t, data = rec["trace"]
            np.savetxt(d / f"run_{i:05d}.csv", np.column_stack([t, data]), delimiter=",",
                       header=",".join(["time"] + cols), comments="", fmt="%.10g")
        doc = {"index": i, "group": campaign.group_of(facs), "factors": facs, "status": rec["status"],
               "error": rec["error"], "stop_reason": rec["stop_reason"], "sim_time_s": rec["sim_time_s"],
               "metrics": {k: _nan_to_none(v) for k, v in rec["metrics"].items()}}
        if i in recorded:
            old = recorded[i]
            same = old["status"] == rec["status"] and all(
                (math.isnan(a) and math.isnan(rec["metrics"].get(k, 0.0))) or a == rec["metrics"].get(k)
                for k, a in old["metrics"].items()) and set(old["metrics"]) == set(rec["metrics"])
            doc["identical_to_recorded"] = same
            if not same:
                status = 1
        (d / f"run_{i:05d}.json").write_text(json.dumps(doc, indent=2))
        print(json.dumps(doc, indent=2))
        if rec["status"] != "ok":
            status = 1
    print(f"full-rate results in {d}")
    return status
