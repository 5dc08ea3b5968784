"""What one co-simulation runs: the system and the run specification, frozen and validated.

Every way of saying what to run produces a `RunSpec`, and the master (`master.run`) takes
nothing else:

* a scenario file (`scenarios.load_scenario`: `spec_from_document` of its TOML);
* overrides of it (`RunSpec.with_overrides`: `--set KEY=VALUE`, `--step`, `--stop`,
  `--output-interval`, `--coupling`, `--backend`, `--fmus`, a campaign's values);
* a campaign run (`campaign.RunPlan.spec_for`: the campaign's scenario with its values);
* a recorded run (`spec_from_document` of the "run" record in a summary.json, which
  `RunSpec.to_document` wrote in the same format as a scenario file);
* the Python API: ``RunSpec(system="default", parameters={"parafoil": {"h0": 600.0}}, ...)``.

Constructing a `RunSpec` (or a `System`) validates it: `_validate_spec` (`_validate_system`)
applies every rule and collects every problem; a `RunSpecError` then lists all of them, each
naming where the value came from, the key, the value and what is allowed. Values are
normalized on the way (units to SI, integers to floats for Real variables, relative file
names to absolute paths) and frozen (`FrozenMap`, tuples).

The rules, in one place:

* system: instance names (no '.'), known models, an order listing each instance once, a
  coupling of COUPLINGS, connections from an output to an input, each input fed at most
  once, initial links from a parameter to an input;
* a setting ("instance.variable" = value, in `parameters`, a schedule or a variant): the
  instance and the variable exist; outputs are not settable; an input fed by a connection is
  not settable (the connection overwrites it at initialization); the value has the
  variable's type (Real: a finite number, optionally with a unit of the variable's
  dimension, "90 deg"; Integer: an integer; Boolean: true or false; String: text without
  NUL) and lies in its declared range or choices;
* schedules: unconnected Real, Integer or Boolean inputs, a non-empty list of [time, value]
  pairs with strictly increasing finite times, not also given a start value;
* times: finite numbers in seconds (units allowed), step > 0, stop time after the start
  time with at least one step, output interval a multiple of the step;
* recording: the result (one row per output interval, a column per output and schedule) must
  fit in this machine's memory: a tiny step is refused before anything runs, naming the
  number of steps and the memory it would need;
* stop condition: an output of an instance and a finite level in its unit;
* backend: one of BACKENDS; variants: distinct names, their settings as above.

Files named by parameters (vehicle files, wind tables) are resolved here (relative to the
document that names them, or to the working directory for `--set`) and read, hashed and
checked by the master when it loads the run (`master.CoSimulation.load`).
"""

from __future__ import annotations

import math
import numbers
import os
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from ..models.components import Component, ParafoilComponent, WindComponent
from ..models.errors import ModelInputError
from .files import read_document, resolve

SYSTEMS_DIR = Path(__file__).parent / "systems"
COUPLINGS = ("gauss-seidel", "jacobi")
BACKENDS = ("fmu", "direct")
SCHEDULE_TYPES = ("Real", "Integer", "Boolean")

# variables that name files the components read, and when they read them:
# (model, variable) -> (what the file is, the condition on the unit's values)
FILE_PARAMETERS = {
    ("Parafoil9DOF", "vehicle_file"): ("vehicle file", lambda v: bool(str(v["vehicle_file"]).strip())),
    ("Parawing6DOF", "vehicle_file"): ("parawing file", lambda v: bool(str(v["vehicle_file"]).strip())),
    ("NDIController", "onboard_vehicle_file"):
        ("onboard vehicle file", lambda v: bool(str(v["onboard_vehicle_file"]).strip())),
    ("WindAtmosphere", "table_file"): ("wind table", lambda v: str(v["profile"]).strip().lower() == "table"),
}


def component_classes() -> dict[str, type[Component]]:
    """Model name -> component class (the direct backend's units, the FMUs' interfaces)."""
    from ..models.components import ControllerComponent
    from ..models.parawing_component import ParawingComponent
    from ..models.sensors_component import SensorsComponent
    return {c.MODEL_NAME: c for c in (ParafoilComponent, WindComponent, ControllerComponent, ParawingComponent,
                                      SensorsComponent)}


# ----- problems ------------------------------------------------------------------------------

def _shown(value) -> str:
    """A value for a message: its repr, shortened when very long (a 100,000-digit number, not a
    file name)."""
    text = repr(value)
    if len(text) > 300:
        n = len(value) if isinstance(value, str) else len(text)
        text = f"{text[:100]}... ({n} characters)"
    return text


@dataclass(frozen=True)
class Problem:
    """One refused value: where it came from, its key, the value and what is allowed."""

    where: str
    key: str | None
    value: Any
    expected: str
    has_value: bool = True

    def __str__(self) -> str:
        head = f"{self.where}: " if self.where else ""
        if self.key is None:
            return head + self.expected
        if not self.has_value:
            return f"{head}{self.key}: {self.expected}"
        return f"{head}{self.key} = {_shown(self.value)}: {self.expected}"


class RunSpecError(ModelInputError):
    """A run specification (or a system, a scenario, an override, a campaign) is not valid.

    `problems` lists every problem found; the message is one line naming them all."""

    def __init__(self, problems):
        if isinstance(problems, str):
            problems = [Problem("", None, None, problems)]
        unique = list({str(p): p for p in problems}.values())
        self.problems = tuple(unique)
        if len(unique) == 1:
            text = str(unique[0])
        else:
            text = f"{len(unique)} problems: " + "; ".join(f"({i}) {p}" for i, p in enumerate(unique, 1))
        super().__init__(text.replace("\n", " "))


class SystemError_(RunSpecError):
    """A system description is not valid."""


class _Refused(Exception):
    """Internal: a value refused, with what is expected (turned into a Problem by the caller)."""


# ----- frozen values ---------------------------------------------------------------------------

class FrozenMap(dict):
    """A read-only dict: hashable, picklable, JSON-serializable."""

    __slots__ = ()

    def _frozen(self, *args, **kwargs):
        raise TypeError("a run specification is frozen: make a new one with RunSpec.with_overrides "
                        "or dataclasses.replace")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = __ior__ = _frozen

    def __hash__(self):
        return hash(tuple(self.items()))

    def __reduce__(self):
        return (FrozenMap, (dict(self),))

    def __copy__(self):
        return self

    def __deepcopy__(self, memo):
        return self


# ----- numbers and units --------------------------------------------------------------------------

# unit -> (factor to SI, SI unit)
UNITS = {"rad": (1.0, "rad"), "deg": (math.pi / 180.0, "rad"), "rad/s": (1.0, "rad/s"),
         "deg/s": (math.pi / 180.0, "rad/s"), "m": (1.0, "m"), "km": (1000.0, "m"), "ft": (0.3048, "m"),
         "m/s": (1.0, "m/s"), "kt": (1852.0 / 3600.0, "m/s"), "s": (1.0, "s"), "min": (60.0, "s"),
         "kg/m3": (1.0, "kg/m3"), "K": (1.0, "K")}
# unambiguous (no backtracking over long digit strings): digits [. digits] | . digits, exponent, unit
_NUMBER = re.compile(r"([-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z][A-Za-z0-9/]*)?")
_INTEGER = re.compile(r"[-+]?\d+")


def _unit_text(unit: str | None) -> str:
    return f" [{unit}]" if unit and unit != "1" else ""


def _number(raw, unit: str | None = None) -> float:
    """A finite number in SI: a number, or text '<number> [unit]' with a unit of `unit`'s
    dimension (None: any unit; '1': none). Raises _Refused."""
    if isinstance(raw, bool) or not isinstance(raw, (numbers.Real, str)):
        raise _Refused(f"expected a number{_unit_text(unit)}")
    if isinstance(raw, str):
        m = _NUMBER.fullmatch(raw.strip())
        if m is None:
            raise _Refused(f"expected a number{_unit_text(unit)}, optionally with a unit (e.g. '90 deg'); "
                           f"units: {', '.join(UNITS)}")
        text, u = m.groups()
        value = float(text)
        if u:
            if u not in UNITS:
                raise _Refused(f"unknown unit {u!r}; units: {', '.join(UNITS)}")
            factor, si = UNITS[u]
            if unit is not None and si != unit:
                raise _Refused(f"the unit {u!r} measures {si}, this value is in "
                               f"{unit if unit != '1' else 'no unit'}")
            value *= factor
    else:
        value = float(raw)
    if not math.isfinite(value):
        raise _Refused(f"expected a finite number{_unit_text(unit)}")
    return value


def parse_value(raw, where: str = ""):
    """An untyped value (a campaign's auxiliary factor or table entry): numbers and text with a
    unit become SI floats, 'true'/'false' booleans, other text stays. Raises RunSpecError."""
    if isinstance(raw, bool):
        return raw
    if isinstance(raw, numbers.Real) and not isinstance(raw, bool):
        if isinstance(raw, float) and not math.isfinite(raw):
            raise RunSpecError([Problem(where, None, raw, f"{_shown(raw)} is not finite")])
        return raw
    if not isinstance(raw, str):
        raise RunSpecError([Problem(where, None, raw, f"{_shown(raw)} is not a number or a text")])
    s = raw.strip()
    if s.lower() in ("true", "false"):
        return s.lower() == "true"
    if _INTEGER.fullmatch(s) and len(s) <= 20:
        return int(s)
    if _NUMBER.fullmatch(s):
        try:
            return _number(s)
        except _Refused as exc:
            raise RunSpecError([Problem(where, None, raw, f"{_shown(raw)}: {exc}")]) from None
    return s


def quantity(raw, where: str, unit: str | None = None) -> float:
    """A finite number in SI (see `_number`); RunSpecError naming `where` otherwise."""
    try:
        return _number(raw, unit)
    except _Refused as exc:
        raise RunSpecError([Problem(where, None, raw, f"{_shown(raw)}: {exc}")]) from None


def _coerce(var, model: str, raw):
    """`raw` as a value of the variable `var` (a models.components.Var); raises _Refused."""
    if var.type == "Real":
        value = _number(raw, var.unit or "1")
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            raise _Refused(f"must be within [{var.min}, {var.max}]{(' ' + var.unit) if var.unit else ''}"
                           + (f" (got {value!r} {var.unit})" if isinstance(raw, str) else ""))
        return value
    if var.type == "Integer":
        value = None
        if isinstance(raw, numbers.Integral) and not isinstance(raw, bool):
            value = int(raw)
        elif isinstance(raw, str) and _INTEGER.fullmatch(raw.strip()):
            try:
                value = int(raw.strip())
            except ValueError:            # beyond Python's digit limit: far outside any range
                raise _Refused(f"must be within [{var.min}, {var.max}]") from None
        span = f" within [{var.min}, {var.max}]" if var.min is not None or var.max is not None else ""
        if value is None:
            raise _Refused(f"{model}'s {var.name} is an Integer: expected an integer{span}")
        if (var.min is not None and value < var.min) or (var.max is not None and value > var.max):
            raise _Refused(f"must be within [{var.min}, {var.max}]")
        return value
    if var.type == "Boolean":
        if isinstance(raw, bool):
            return raw
        if isinstance(raw, str) and raw.strip().lower() in ("true", "false"):
            return raw.strip().lower() == "true"
        raise _Refused(f"{model}'s {var.name} is a Boolean: expected true or false")
    if not isinstance(raw, str):
        raise _Refused(f"{model}'s {var.name} is a String: expected text"
                       + (f", one of {', '.join(var.choices)}" if var.choices else ""))
    if "\x00" in raw:
        raise _Refused("a text value cannot contain a NUL character")
    try:
        raw.encode("utf-8")
    except UnicodeEncodeError:
        raise _Refused("a text value must be valid Unicode (it is passed to the FMU as UTF-8)") from None
    if var.choices is not None and raw.strip().lower() not in {c.lower() for c in var.choices}:
        raise _Refused(f"must be one of {', '.join(var.choices)}")
    return raw


# ----- the system ---------------------------------------------------------------------------------

def _pair(item) -> tuple | None:
    if isinstance(item, (list, tuple)) and len(item) == 2 and all(isinstance(x, str) for x in item):
        return (item[0], item[1])
    return None


@dataclass(frozen=True)
class System:
    """Which components, how they connect and in which order they step (validated)."""

    name: str
    components: Mapping[str, str]                     # instance -> model name
    order: tuple = ()                                 # default: the components' order
    coupling: str = "gauss-seidel"
    connections: tuple = ()                           # (("inst.out", "inst.in"), ...)
    initial_links: tuple = ()                         # (("a.parameter", "b.input"), ...)
    source: str = field(default="", compare=False)    # the file it was read from, if any

    def __post_init__(self):
        values, problems = _validate_system(self)
        if problems:
            raise SystemError_(problems)
        for k, v in values.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "_fed", {dst: src for src, dst in self.connections})

    def variables(self, instance: str, causality: str) -> list[str]:
        cls = component_classes()[self.components[instance]]
        return [v.name for v in cls.VARIABLES if v.causality == causality]

    def var(self, instance: str, name: str):
        """The declaration (models.components.Var) of instance.name; SystemError_ if none."""
        model = self.components.get(instance)
        if model is not None:
            for v in component_classes()[model].VARIABLES:
                if v.name == name:
                    return v
        raise SystemError_([Problem(f"system {self.name!r}", f"{instance}.{name}", None,
                                    f"{model or 'no'} instance {instance!r} has no variable {name!r}",
                                    has_value=False)])

    @property
    def fed(self) -> dict[str, str]:
        """input "inst.var" -> the output "inst.var" that feeds it."""
        return dict(self._fed)

    def inputs_fed(self) -> set[str]:
        return set(self._fed)

    def to_document(self) -> dict:
        """The system as a document system_from_dict reads back (explicit connections)."""
        return {"name": self.name, "coupling": self.coupling, "order": list(self.order),
                "components": dict(self.components), "connections": [list(c) for c in self.connections],
                "initial_links": [list(c) for c in self.initial_links], "source": self.source}


def _validate_system(s: System) -> tuple[dict, list[Problem]]:
    where = f"system {s.name!r}"
    problems: list[Problem] = []
    out: dict = {}
    if not isinstance(s.name, str):
        problems.append(Problem("system", "name", s.name, "expected text"))
        where = "system"
    classes = component_classes()
    comps = s.components
    if not isinstance(comps, Mapping) or not comps:
        problems.append(Problem(where, "components", comps, "must map instance names to model names "
                                                          f"({', '.join(sorted(classes))})"))
        return out, problems
    good = {}
    for inst, model in comps.items():
        if not isinstance(inst, str) or not inst or "." in inst:
            problems.append(Problem(where, "components", inst, "an instance name must be non-empty text "
                                                               "without '.'"))
        elif not isinstance(model, str) or model not in classes:
            problems.append(Problem(where, f"components.{inst}", model,
                                    f"is not a known model; allowed: {', '.join(sorted(classes))}"))
        else:
            good[inst] = model
    out["components"] = FrozenMap(good)
    order = s.order if s.order else tuple(comps)
    if not isinstance(order, (list, tuple)) or not all(isinstance(o, str) for o in order) \
            or sorted(order) != sorted(str(c) for c in comps) or len(set(order)) != len(order):
        problems.append(Problem(where, "order", list(order) if isinstance(order, (list, tuple)) else order,
                                f"must list each component once: {', '.join(map(str, comps))}"))
    else:
        out["order"] = tuple(order)
    if s.coupling not in COUPLINGS:
        problems.append(Problem(where, "coupling", s.coupling, f"allowed: {', '.join(COUPLINGS)}"))

    def variable(ref, what, causality):
        inst, _, name = ref.partition(".")
        if inst not in good:
            return f"{what} {ref} names unknown instance {inst!r}; instances: {', '.join(comps)}"
        for v in classes[good[inst]].VARIABLES:
            if v.name == name:
                return None if v.causality in causality else f"{what} {ref} is not {' or '.join(causality)}"
        return f"{what} {ref}: {good[inst]} has no variable {name!r}"

    conns, seen = [], {}
    items = s.connections if isinstance(s.connections, (list, tuple)) else None
    if items is None:
        problems.append(Problem(where, "connections", s.connections, "must be a list of [\"a.out\", \"b.in\"]"))
        items = ()
    for item in items:
        pair = _pair(item)
        if pair is None:
            problems.append(Problem(where, "connection", item, "must be [\"instance.output\", \"instance.input\"]"))
            continue
        src, dst = pair
        bad = variable(src, "connection source", ("output",)) or variable(dst, "connection destination", ("input",))
        if bad:
            problems.append(Problem(where, "connection", [src, dst], bad))
            continue
        if dst in seen and seen[dst] != src:
            problems.append(Problem(where, "connection", [src, dst], f"input {dst} is fed twice "
                                                                     f"({seen[dst]} and {src})"))
            continue
        seen[dst] = src
        conns.append(pair)
    out["connections"] = tuple(dict.fromkeys(conns))
    links = []
    items = s.initial_links if isinstance(s.initial_links, (list, tuple)) else None
    if items is None:
        problems.append(Problem(where, "initial_links", s.initial_links,
                                "must be a list of [\"a.parameter\", \"b.input\"]"))
        items = ()
    for item in items:
        pair = _pair(item)
        bad = "must be [\"a.parameter\", \"b.input\"]" if pair is None else (
            variable(pair[0], "initial link source", ("parameter",))
            or variable(pair[1], "initial link destination", ("input",)))
        if bad:
            problems.append(Problem(where, "initial link", item, bad))
        else:
            links.append(pair)
    out["initial_links"] = tuple(links)
    if not isinstance(s.source, str):
        out["source"] = str(s.source)
    return out, problems


SYSTEM_KEYS = ("name", "coupling", "order", "components", "connect_by_name", "connections", "initial_links",
               "source")


def system_from_dict(doc: dict, source: str = "") -> System:
    """A validated System from a system document (TOML table or a record's "system")."""
    problems: list[Problem] = []
    if not isinstance(doc, dict):
        raise SystemError_([Problem("system", None, doc, f"a system must be a table; got {_shown(doc)}")])
    name = doc.get("name", Path(source).stem if source else "system")
    where = f"system {name!r}"
    for key in doc:
        if key not in SYSTEM_KEYS:
            problems.append(Problem(where, key, doc[key], f"unknown key; allowed: {', '.join(SYSTEM_KEYS)}"))
    comps = doc.get("components")
    classes = component_classes()
    conns = list(doc.get("connections", [])) if isinstance(doc.get("connections", []), list) else None
    if conns is None:
        problems.append(Problem(where, "connections", doc.get("connections"),
                                "must be a list of [\"a.out\", \"b.in\"]"))
        conns = []
    by_name = doc.get("connect_by_name", [])
    if not isinstance(by_name, list):
        problems.append(Problem(where, "connect_by_name", by_name, "must be a list of [source, destination]"))
        by_name = []
    derived = []
    for item in by_name:
        # [source, destination] or [source, destination, suffix]: the output named the input's
        # name with the suffix appended feeds the input ("_meas": x_n_meas -> x_n)
        suffix = ""
        pair = item
        if isinstance(item, list) and len(item) == 3 and isinstance(item[2], str):
            pair, suffix = item[:2], item[2]
        ok = _pair(pair) is not None and isinstance(comps, dict) and all(
            p in comps and comps[p] in classes for p in pair)
        if not ok:
            problems.append(Problem(where, "connect_by_name", item,
                                    "must be [source instance, destination instance] of known components, "
                                    "optionally with a third item, the suffix of the source's output names"))
            continue
        src, dst = pair
        outs = {v.name for v in classes[comps[src]].VARIABLES if v.causality == "output"}
        found = [[f"{src}.{v.name}{suffix}", f"{dst}.{v.name}"] for v in classes[comps[dst]].VARIABLES
                 if v.causality == "input" and v.name + suffix in outs]
        if suffix and not found:
            problems.append(Problem(where, "connect_by_name", item,
                                    f"no output of {src} is named an input of {dst} followed by {suffix!r}"))
        derived += found
    links = doc.get("initial_links", [])
    order = doc.get("order", ())
    src_path = doc.get("source", source)
    try:
        system = System(name=name, components=comps if comps is not None else {},
                        order=tuple(order) if isinstance(order, list) else order,
                        coupling=doc.get("coupling", "gauss-seidel"),
                        connections=tuple(derived + conns),
                        initial_links=tuple(links) if isinstance(links, list) else links,
                        source=src_path if isinstance(src_path, str) else "")
    except SystemError_ as exc:
        problems += exc.problems
        system = None
    if problems:
        raise SystemError_(problems)
    return system


def load_system(ref: "str | Path | dict | System" = "default", base_dir: Path | None = None) -> System:
    """A system by built-in name ('default'), file (relative to base_dir first), dict or System."""
    if isinstance(ref, System):
        return ref
    if isinstance(ref, dict):
        return system_from_dict(ref)
    if not isinstance(ref, (str, Path)):
        raise SystemError_([Problem("", "system", ref, "expected a built-in system name, a file or a table")])
    p = resolve(ref, SYSTEMS_DIR, "system", SystemError_, base_dir)
    doc = read_document(p, "system", SystemError_)
    return system_from_dict(doc, str(p.resolve()))


# ----- settings ---------------------------------------------------------------------------------------

def _split(system: System, key) -> tuple[str, str]:
    """instance, variable of a settable key; raises _Refused (no value involved)."""
    if not isinstance(key, str) or "." not in key:
        raise _Refused(f"is not INSTANCE.VARIABLE (instances: {', '.join(system.components)})")
    inst, var = key.split(".", 1)
    if inst not in system.components:
        raise _Refused(f"unknown instance {inst!r}; instances: {', '.join(system.components)}")
    return inst, var


def _settable_var(system: System, key, *, schedule: bool = False):
    """The declaration of a settable variable; raises _Refused (key rules only)."""
    inst, name = _split(system, key)
    model = system.components[inst]
    fed = system._fed
    decl = {v.name: v for v in component_classes()[model].VARIABLES}
    v = decl.get(name)
    if v is None:
        allowed = [n for n, d in decl.items() if d.causality == "parameter"
                   or (d.causality == "input" and f"{inst}.{n}" not in fed)]
        raise _Refused(f"{inst} ({model}) has no variable {name!r}; settable: {', '.join(allowed)}")
    if v.causality == "output":
        raise _Refused(f"{inst}.{name} is an output of {model} and cannot be set")
    if v.causality == "input" and key in fed:
        raise _Refused(f"the input is fed by {fed[key]} (a connection of system {system.name!r}), which "
                       f"overwrites it at initialization: it cannot be set; set a parameter instead")
    if schedule:
        if v.causality != "input":
            raise _Refused(f"{inst}.{name} is a parameter of {model}: schedules are for inputs")
        if v.type not in SCHEDULE_TYPES:
            raise _Refused(f"{inst}.{name} is a {v.type} input: schedules take {', '.join(SCHEDULE_TYPES)} inputs")
    return v


def settable(system: System, key: str, where: str = ""):
    """The declaration of the settable variable `key` ("instance.variable"); RunSpecError else."""
    try:
        return _settable_var(system, key)
    except _Refused as exc:
        raise RunSpecError([Problem(where, str(key), None, str(exc), has_value=False)]) from None


def check_setting(system: System, key: str, raw, where: str = ""):
    """`raw` as the value of the settable variable `key`, by the rules of a run specification
    (type, range, choices, not an output, not a connected input); RunSpecError else."""
    try:
        v = _settable_var(system, key)
        return _coerce(v, system.components[key.split(".", 1)[0]], raw)
    except _Refused as exc:
        raise RunSpecError([Problem(where, str(key), raw, str(exc))]) from None


def file_value(system: System, key: str, raw, base_dir: Path | None):
    """A value for `key` with a relative file name made absolute against `base_dir` (the folder
    of the document that names it; None: the working directory). Other values unchanged."""
    inst, _, name = str(key).partition(".")
    model = system.components.get(inst) if isinstance(system, System) else None
    if (model, name) in FILE_PARAMETERS and isinstance(raw, str) and raw.strip() and "\x00" not in raw:
        p = Path(raw.strip())
        if not p.is_absolute():
            return os.path.abspath(os.path.join(base_dir or os.getcwd(), p))
        return str(p)
    return raw


# ----- the run specification -----------------------------------------------------------------------

def _memory_bytes() -> int | None:
    """This machine's physical memory, if the platform tells."""
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not POSIX
        return None


def _bytes_text(n: int) -> str:
    for unit, size in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20), ("kiB", 2 ** 10)):
        if n >= size:
            return f"{n / size:,.1f} {unit}"
    return f"{n} B"


# a variant runs in OUT/<its name>: not these (the folder itself, its parent, the files written beside)
RESERVED_FOLDER_NAMES = (".", "..", "summary.json", "flight.png", "result.csv")


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.=" else "_" for c in name)


@dataclass(frozen=True)
class RunSpec:
    """One co-simulation: what runs, on which backend, for how long, what is recorded.

    system: a System, a built-in system name, a system file or a system table.
    parameters: instance -> {variable: value}: parameters and start values of unconnected inputs.
    schedules: "instance.variable" -> ((time, value), ...), piecewise constant, for unconnected inputs.
    initial_links: (("a.parameter", "b.input"), ...) beyond the system's own.
    start_time, stop_time, step [s]: t = start_time + k step, k = 1 .. round((stop - start) / step).
    stop_below: ("instance.output", level): stop when the output falls below the level.
    output_interval [s]: the result's sampling, a multiple of step (None: every step).
    backend: "fmu" (the FMUs, from the folder `fmus`, None: the per-version cache) or "direct".
    fmi_version: 2 or 3, the FMI version of the FMUs the fmu backend runs (each has its cache).
    name, description, source: the scenario and its file; variant: the variant this run is.
    variants: ((name, {instance: {variable: value}}), ...): the scenario's runs (`runs()`).
    overrides: what was changed from the scenario file, "key=value" as given, in order.
    origins: where each value came from ("--set", "scenario landing [parameters]"), for messages.
    Values may be given with units ("90 deg"); they are stored in SI.
    """

    system: Any = "default"
    parameters: Mapping = field(default_factory=FrozenMap)
    schedules: Mapping = field(default_factory=FrozenMap)
    initial_links: tuple = ()
    start_time: Any = 0.0
    stop_time: Any = 150.0
    step: Any = 0.01
    stop_below: Any = None
    output_interval: Any = None
    backend: str = "fmu"
    fmus: Any = None
    fmi_version: Any = 2
    name: str = ""
    description: str = ""
    source: str = ""
    variant: Any = None
    variants: tuple = ()
    overrides: tuple = ()
    origins: Mapping = field(default_factory=FrozenMap, compare=False, repr=False)

    def __post_init__(self):
        values = _validate_spec(self)
        for k, v in values.items():
            object.__setattr__(self, k, v)

    # ----- derived views -----
    @property
    def coupling(self) -> str:
        return self.system.coupling

    @property
    def n_steps(self) -> int:
        return int(round((self.stop_time - self.start_time) / self.step))

    @property
    def every(self) -> int:
        """Steps per recorded row."""
        return 1 if self.output_interval is None else int(round(self.output_interval / self.step))

    def value(self, key: str):
        """The start value of "instance.variable": set, scheduled (at the start) or declared."""
        inst, name = key.split(".", 1)
        if name in self.parameters.get(inst, {}):
            return self.parameters[inst][name]
        if key in self.schedules:
            return schedule_value(self.schedules[key], self.start_time)
        return self.system.var(inst, name).start

    def files_read(self) -> list[tuple[str, str, str]]:
        """(key, path, what) of the files named by parameters that the components read."""
        out = []
        for inst in self.system.order:
            model = self.system.components[inst]
            names = {n for (m, n) in FILE_PARAMETERS if m == model}
            if not names:
                continue
            vals = {v.name: self.value(f"{inst}.{v.name}") for v in component_classes()[model].VARIABLES
                    if v.causality != "output"}
            for name in sorted(names):
                what, reads = FILE_PARAMETERS[(model, name)]
                if reads(vals):
                    out.append((f"{inst}.{name}", str(vals[name]).strip(), what))
        return out

    def runs(self) -> tuple["RunSpec", ...]:
        """The runs of this specification: itself, or one per variant."""
        if not self.variants:
            return (self,)
        out = []
        for vname, vparams in self.variants:
            params = {i: dict(v) for i, v in self.parameters.items()}
            scheds = dict(self.schedules)
            for inst, vals in vparams.items():
                params.setdefault(inst, {}).update(vals)
                for name in vals:
                    scheds.pop(f"{inst}.{name}", None)
            out.append(replace(self, parameters=params, schedules=scheds, variant=vname, variants=()))
        return tuple(out)

    # ----- new specifications from this one -----
    def with_overrides(self, sets=(), *, values: Mapping | None = None, step=None, stop=None,
                       output_interval=None, coupling=None, backend=None, fmus=None,
                       fmi_version=None, origin: str | None = None) -> "RunSpec":
        """A new validated specification with overrides (every problem reported at once).

        sets: "INSTANCE.VARIABLE=VALUE" texts (--set; file names relative to the working
        directory); values: {"instance.variable": value} (a campaign's); a set or value of a
        scheduled input replaces its schedule, and applies to every variant. step, stop,
        output_interval, coupling, backend, fmus replace those of this specification (None:
        keep). `origin` names where they come from in messages (default: the CLI
        options). Each override is recorded in `overrides`.
        """
        problems: list[Problem] = []
        params = {i: dict(v) for i, v in self.parameters.items()}
        scheds = dict(self.schedules)
        variants = [(n, {i: dict(v) for i, v in p.items()}) for n, p in self.variants]
        origins = dict(self.origins)
        overrides = list(self.overrides)
        system = self.system

        def put(key, value, where, text):
            if "." not in key:
                problems.append(Problem(where, key, value, f"is not INSTANCE.VARIABLE (instances: "
                                                           f"{', '.join(system.components)})"))
                return
            inst, name = key.split(".", 1)
            params.setdefault(inst, {})[name] = file_value(system, key, value, None)
            scheds.pop(key, None)
            for _n, vp in variants:
                vp.get(inst, {}).pop(name, None)
            origins[key] = where
            overrides.append(text)

        for item in sets or ():
            where = origin or "--set"
            if not isinstance(item, str) or "=" not in item:
                problems.append(Problem(where, None, item, f"{_shown(item)}: expected INSTANCE.VARIABLE=VALUE"))
                continue
            key, value = item.split("=", 1)
            put(key.strip(), value.strip(), where, f"{key.strip()}={value.strip()}")
        for key, value in (values or {}).items():
            put(str(key), value, origin or "values", f"{key}={value!r}")
        kwargs: dict = {}
        for fname, value, option in (("step", step, "--step"), ("stop_time", stop, "--stop"),
                                     ("output_interval", output_interval, "--output-interval")):
            if value is None:
                continue
            kwargs[fname] = value
            origins[fname] = origin or option
            overrides.append(f"{fname}={value}")
        if coupling is not None:
            try:
                system = replace(system, coupling=coupling)
                overrides.append(f"coupling={coupling}")
            except SystemError_:
                problems.append(Problem(origin or "--coupling", "coupling", coupling,
                                        f"allowed: {', '.join(COUPLINGS)}"))
        if backend is not None:
            kwargs["backend"] = backend
            origins["backend"] = origin or "--backend"
        if fmus is not None:
            kwargs["fmus"] = fmus
            origins["fmus"] = origin or "--fmus"
        if fmi_version is not None:
            kwargs["fmi_version"] = fmi_version
            origins["fmi_version"] = origin or "--fmi-version"
        try:
            new = replace(self, system=system, parameters=params, schedules=scheds,
                          variants=tuple(variants), origins=origins, overrides=tuple(overrides), **kwargs)
        except RunSpecError as exc:
            problems += exc.problems
        if problems:
            raise RunSpecError(problems)
        return new

    # ----- the record -----
    def to_document(self) -> dict:
        """The specification as a document (JSON-serializable, the scenario file's format plus
        what a scenario does not say) that spec_from_document reads back to an equal RunSpec."""
        flat = lambda params: {f"{i}.{n}": v for i, vals in params.items() for n, v in vals.items()}  # noqa: E731
        return {
            "name": self.name, "description": self.description, "source": self.source,
            "variant": self.variant, "overrides": list(self.overrides), "system": self.system.to_document(),
            "start_time": self.start_time, "stop_time": self.stop_time, "step": self.step,
            "stop_below": list(self.stop_below) if self.stop_below else None,
            "output_interval": self.output_interval, "backend": self.backend, "fmus": self.fmus,
            "parameters": flat(self.parameters),
            "schedule": {k: [list(p) for p in pts] for k, pts in self.schedules.items()},
            "initial_links": [list(p) for p in self.initial_links],
            "variants": [{"name": n, "parameters": flat(p)} for n, p in self.variants],
            # FMI 2.0 runs keep the record they had before FMI 3.0 existed
            **({"fmi_version": self.fmi_version} if self.fmi_version != 2 else {}),
        }


def schedule_value(points, t):
    """Piecewise-constant schedule ((t0, v0), (t1, v1), ...) at time t."""
    return schedule_at(points, t)[0]


def schedule_at(points, t):
    """(the schedule's value at time t, the time of its next point after t or inf): the value
    holds while time + 1e-12 stays below that next time (the points' times increase)."""
    v = points[0][1]
    for ti, vi in points:
        if t + 1e-12 >= ti:
            v = vi
        else:
            return v, ti
    return v, math.inf


def _validate_spec(s: RunSpec) -> dict:
    """Every rule of a run specification; returns the normalized fields or raises RunSpecError
    listing every problem."""
    return _SpecCheck(s).run()


class _SpecCheck:
    """The rules of a RunSpec, a method per group; each records its problems and the normalized
    values (`out`) and goes on, so that every problem is found in one pass."""

    def __init__(self, s: RunSpec):
        self.s = s
        self.problems: list[Problem] = []
        self.origins = s.origins if isinstance(s.origins, Mapping) else {}
        self.out: dict = {"origins": FrozenMap({str(k): str(v) for k, v in self.origins.items()})}
        self.base = f"scenario {s.name}" if isinstance(s.name, str) and s.name else "run"
        self.system: System | None = None
        self.n_steps = self.every = None

    def run(self) -> dict:
        self.meta()
        self.load_system()
        self.times()
        if self.system is not None:
            self.out["parameters"] = self.settings(self.s.parameters, "parameters", self.base)
            self.schedules()
            self.initial_links()
            self.stop_condition()
            self.variants()
            self.recording()
        if self.problems:
            raise RunSpecError(self.problems)
        return self.out

    def where(self, key) -> str:
        return self.origins.get(key, self.base)

    def bad(self, key, value, expected, has_value=True):
        self.problems.append(Problem(self.where(key), key, value, expected, has_value))

    # ----- the groups -----
    def meta(self):
        s = self.s
        for key in ("name", "description", "source"):
            if not isinstance(getattr(s, key), str):
                self.bad(key, getattr(s, key), "expected text")
        if s.variant is not None and not isinstance(s.variant, str):
            self.bad("variant", s.variant, "expected text or nothing")
        if not isinstance(s.overrides, (list, tuple)) or not all(isinstance(o, str) for o in s.overrides):
            self.bad("overrides", s.overrides, "expected a list of texts")
        else:
            self.out["overrides"] = tuple(s.overrides)
        if s.backend not in BACKENDS:
            self.bad("backend", s.backend, f"allowed: {', '.join(BACKENDS)}")
        version = {2: 2, 3: 3, "2": 2, "3": 3, "2.0": 2, "3.0": 3}.get(
            s.fmi_version if not isinstance(s.fmi_version, (bool, float)) else None)
        if version is None:
            self.bad("fmi_version", s.fmi_version, "expected 2 (FMI 2.0) or 3 (FMI 3.0)")
        else:
            self.out["fmi_version"] = version
        if s.fmus is not None:
            if isinstance(s.fmus, (str, Path)) and str(s.fmus).strip() and "\x00" not in str(s.fmus):
                self.out["fmus"] = os.path.abspath(str(s.fmus))
            else:
                self.bad("fmus", s.fmus, "expected the folder of the FMUs (or nothing: the per-version cache)")

    def load_system(self):
        try:
            self.system = self.out["system"] = load_system(self.s.system)
        except RunSpecError as exc:
            self.problems += [replace(p, where=p.where or self.where("system")) for p in exc.problems]

    def times(self):
        s, times = self.s, {}
        for key in ("start_time", "stop_time", "step"):
            try:
                times[key] = self.out[key] = _number(getattr(s, key), "s")
            except _Refused as exc:
                self.bad(key, getattr(s, key), str(exc))
        oi = None
        if s.output_interval is not None:
            try:
                oi = self.out["output_interval"] = _number(s.output_interval, "s")
            except _Refused as exc:
                self.bad("output_interval", s.output_interval, str(exc))
        if "step" in times and not times["step"] > 0:
            self.bad("step", s.step, "the communication step must be a positive number of seconds")
            del times["step"]
        if len(times) < 3:
            return
        t0, t1, h = times["start_time"], times["stop_time"], times["step"]
        if not t1 > t0:
            return self.bad("stop_time", s.stop_time, f"must be after the start time {t0!r} s")
        if not math.isfinite((t1 - t0) / h):
            return self.bad("step", s.step, f"{t1 - t0:g} s at this step is more steps than can be counted")
        n_steps = int(round((t1 - t0) / h))
        if n_steps < 1:
            return self.bad("step", s.step, f"is longer than the run ({t1 - t0:g} s): no communication step")
        every = 1
        if oi is not None:
            if oi < h * (1 - 1e-9):
                return self.bad("output_interval", s.output_interval, f"must be at least the step {h!r} s")
            every = int(round(oi / h))
            if abs(every * h - oi) > 1e-9 * max(1.0, oi):
                return self.bad("output_interval", s.output_interval, f"must be a multiple of the step {h!r} s")
        self.n_steps, self.every, self.span = n_steps, every, t1 - t0

    def settings(self, table, label, default_where, keyed=True) -> FrozenMap:
        """{instance: {variable: value}} by the rules of a setting (see `_settable_var`, `_coerce`)."""
        if not isinstance(table, Mapping):
            self.bad(label, table, "must map instance names to {variable: value} tables")
            return FrozenMap()
        res: dict = {}
        for inst, vals in table.items():
            if not isinstance(vals, Mapping):
                self.bad(f"{label}.{inst}", vals, "must be a table of {variable: value}")
                continue
            for name, raw in vals.items():
                key = f"{inst}.{name}"
                try:
                    v = _settable_var(self.system, key)
                    res.setdefault(inst, {})[name] = _coerce(v, self.system.components[inst], raw)
                except _Refused as exc:
                    self.problems.append(Problem(self.origins.get(key, default_where) if keyed else default_where,
                                                 key, raw, str(exc)))
        return FrozenMap({i: FrozenMap(v) for i, v in res.items()})

    def schedules(self):
        s, system, scheds = self.s, self.system, {}
        self.out["schedules"] = FrozenMap()
        if not isinstance(s.schedules, Mapping):
            return self.bad("schedules", s.schedules, "must map \"instance.variable\" to [[time, value], ...]")
        params = self.out["parameters"]
        for key, points in s.schedules.items():
            w, k = self.origins.get(f"schedule {key}", self.base), f"schedule {key}"
            try:
                v = _settable_var(system, key, schedule=True)
            except _Refused as exc:
                self.problems.append(Problem(w, k, None, str(exc), has_value=False))
                continue
            inst, name = key.split(".", 1)
            if name in params.get(inst, {}):
                self.problems.append(Problem(w, k, None, "the input is also given a start value: give one or "
                                                         "the other", has_value=False))
            if not (isinstance(points, (list, tuple)) and points and all(
                    isinstance(p, (list, tuple)) and len(p) == 2 for p in points)):
                self.problems.append(Problem(w, k, points, "must be a non-empty list of [time, value] pairs"))
                continue
            pts, last = [], None
            for t_raw, v_raw in points:
                try:
                    t = _number(t_raw, "s")
                except _Refused as exc:
                    self.problems.append(Problem(w, f"{k} time", t_raw, str(exc)))
                    continue
                if last is not None and not t > last:
                    self.problems.append(Problem(w, f"{k} time", t_raw, f"must be after the previous time {last!r} s"))
                last = t
                try:
                    pts.append((t, _coerce(v, system.components[inst], v_raw)))
                except _Refused as exc:
                    self.problems.append(Problem(w, f"{k} at t = {t:g} s", v_raw, str(exc)))
            scheds[key] = tuple(pts)
        self.out["schedules"] = FrozenMap(scheds)

    def initial_links(self):
        s, system, links = self.s, self.system, []
        self.out["initial_links"] = ()
        if not isinstance(s.initial_links, (list, tuple)):
            return self.bad("initial_links", s.initial_links, "must be a list of [\"a.parameter\", \"b.input\"]")
        for item in s.initial_links:
            pair = _pair(item)
            if pair is None:
                self.bad("initial_links", item, "each must be [\"a.parameter\", \"b.input\"]")
                continue
            try:
                a, b = (system.var(*_split(system, ref)) for ref in pair)
                if a.causality != "parameter" or b.causality != "input":
                    raise _Refused("must go from a parameter to an input")
                links.append(pair)
            except _Refused as exc:
                self.bad("initial_links", list(pair), str(exc))
            except SystemError_ as exc:
                self.bad("initial_links", list(pair), exc.problems[0].expected)
        self.out["initial_links"] = tuple(links)

    def stop_condition(self):
        sb = self.s.stop_below
        if sb is None:
            return
        if not (isinstance(sb, (list, tuple)) and len(sb) == 2 and isinstance(sb[0], str)):
            return self.bad("stop_below", sb, "must be [\"instance.output\", level]")
        try:
            inst, name = _split(self.system, sb[0])
            v = self.system.var(inst, name)
            if v.causality != "output":
                raise _Refused(f"{sb[0]} is not an output of {self.system.components[inst]}")
            self.out["stop_below"] = (sb[0], _number(sb[1], v.unit or "1"))
        except _Refused as exc:
            self.bad("stop_below", list(sb), str(exc))
        except SystemError_ as exc:
            self.bad("stop_below", list(sb), exc.problems[0].expected)

    def variants(self):
        s, variants, slugs = self.s, [], {}
        self.out["variants"] = ()
        if not isinstance(s.variants, (list, tuple)):
            return self.bad("variants", s.variants, "must be a list of (name, parameters)")
        for item in s.variants:
            if not (isinstance(item, (list, tuple)) and len(item) == 2 and isinstance(item[0], str) and item[0]):
                self.bad("variants", item, "each variant must be (a non-empty name, its parameters)")
                continue
            vname, vparams = item
            slug = _slug(vname)
            if slug in RESERVED_FOLDER_NAMES:
                self.bad("variants", vname, f"cannot be a variant's folder name (reserved: "
                                            f"{', '.join(RESERVED_FOLDER_NAMES)})")
            elif slug in slugs:
                self.bad("variants", vname, f"gives the same folder name as variant {slugs[slug]!r}")
            else:
                slugs[slug] = vname
                where = self.origins.get(f"variant {vname}", f"{self.base} variant {vname}")
                variants.append((vname, self.settings(vparams, f"variant {vname}", where, keyed=False)))
        self.out["variants"] = tuple(variants)

    def recording(self):
        """The result must fit in memory: a row per output instant, a column per output and schedule."""
        if self.n_steps is None:
            return
        system, s = self.system, self.s
        n_cols = 1 + sum(len(system.variables(i, "output")) for i in system.order) + len(self.out["schedules"])
        n_rows = self.n_steps // self.every + 2
        need, mem = n_rows * n_cols * 8, _memory_bytes()
        if mem is not None and need > mem:
            key = "step" if s.output_interval is None else "output_interval"
            self.bad(key, getattr(s, key), f"{self.span:g} s at a step of {self.out['step']!r} s is "
                                           f"{self.n_steps:,} steps; recording {n_rows:,} rows of {n_cols} columns "
                                           f"needs {_bytes_text(need)}, more than this machine's {_bytes_text(mem)} "
                                           f"of memory: take a larger step or an output_interval")


# ----- documents (scenario files, records) --------------------------------------------------------

DOCUMENT_KEYS = ("name", "description", "system", "start_time", "stop_time", "step", "stop_below",
                 "output_interval", "backend", "fmus", "parameters", "schedule", "initial_links", "variants",
                 "variant", "overrides", "source", "fmi_version")


def spec_from_document(doc, *, source: str = "", base_dir: Path | None = None, what: str = "scenario") -> RunSpec:
    """A validated RunSpec from a scenario document (a TOML file's table) or a record (the "run"
    of a summary.json). Relative file names resolve against base_dir (the document's folder).
    Every problem of the document and of its values is reported at once."""
    problems: list[Problem] = []
    if not isinstance(doc, dict):
        raise RunSpecError([Problem(f"{what} {source}".strip(), None, doc, "must be a table of keys")])
    name = doc.get("name", Path(source).stem if source else "")
    if not isinstance(name, str):
        problems.append(Problem(f"{what} {source}".strip(), "name", name, "expected text"))
        name = Path(source).stem if source else ""
    where = f"{what} {name}" if name else what
    for key in doc:
        if key not in DOCUMENT_KEYS:
            problems.append(Problem(where, key, doc[key], f"unknown key; allowed: {', '.join(DOCUMENT_KEYS)}"))
    origins: dict[str, str] = {}
    kwargs: dict = {"name": name, "source": doc.get("source", source)}
    for key in ("description", "start_time", "stop_time", "step", "output_interval", "backend", "variant",
                "fmi_version"):
        if key in doc and doc[key] is not None:
            kwargs[key] = doc[key]
    for key in ("overrides",):
        if key in doc:
            kwargs[key] = tuple(doc[key]) if isinstance(doc[key], list) else doc[key]
    if doc.get("fmus") is not None:
        f = doc["fmus"]
        kwargs["fmus"] = os.path.join(base_dir, f) if isinstance(f, str) and base_dir and f else f
    if doc.get("stop_below") is not None:
        kwargs["stop_below"] = doc["stop_below"]

    system = None
    sref = doc.get("system", "default")
    try:
        system = system_from_dict(sref) if isinstance(sref, dict) else load_system(sref, base_dir)
        kwargs["system"] = system
    except RunSpecError as exc:
        problems += [replace(p, where=p.where or where) for p in exc.problems]

    def table(key, sec):
        t = doc.get(key, {})
        if not isinstance(t, dict):
            problems.append(Problem(where, f"[{sec}]", t, "must be a table of \"instance.variable\" = ..."))
            return {}
        return t

    def nested(t, sec, label):
        res: dict = {}
        for key, raw in t.items():
            if not isinstance(key, str) or "." not in key:
                problems.append(Problem(f"{where} [{sec}]", key, raw, "is not INSTANCE.VARIABLE"))
                continue
            inst, var = key.split(".", 1)
            res.setdefault(inst, {})[var] = file_value(system, key, raw, base_dir) if system else raw
            if label:
                origins[key] = f"{where} [{sec}]"
        return res

    kwargs["parameters"] = nested(table("parameters", "parameters"), "parameters", True)
    scheds = {}
    for key, points in table("schedule", "schedule").items():
        scheds[key] = points
        origins[f"schedule {key}"] = f"{where} [schedule]"
    kwargs["schedules"] = scheds
    links = doc.get("initial_links", [])
    if not isinstance(links, list):
        problems.append(Problem(where, "initial_links", links, "must be a list of [\"a.parameter\", \"b.input\"]"))
    else:
        kwargs["initial_links"] = tuple(tuple(p) if isinstance(p, list) else p for p in links)
    variants = doc.get("variants", [])
    if not isinstance(variants, list):
        problems.append(Problem(where, "variants", variants, "must be a list of tables "
                                                             "{ name = ..., parameters = { ... } }"))
    else:
        vs = []
        for i, v in enumerate(variants):
            if not isinstance(v, dict) or set(v) - {"name", "parameters"}:
                problems.append(Problem(where, f"variants[{i}]", v, "must be a table { name = \"...\", "
                                                                    "parameters = { \"inst.var\" = value } }"))
                continue
            vname = v.get("name", f"variant-{i}")
            vp = v.get("parameters", {})
            if not isinstance(vp, dict):
                problems.append(Problem(f"{where} variant {vname}", "parameters", vp,
                                        "must be a table of \"instance.variable\" = value"))
                continue
            vs.append((vname, nested(vp, f"variant {vname}", False)))
            if isinstance(vname, str):
                origins[f"variant {vname}"] = f"{where} variant {vname}"
        kwargs["variants"] = tuple(vs)
    for key in ("step", "stop_time", "start_time", "output_interval", "stop_below", "backend", "initial_links"):
        origins.setdefault(key, where)
    kwargs["origins"] = origins
    spec = None
    if system is not None:
        try:
            spec = RunSpec(**kwargs)
        except RunSpecError as exc:
            problems += exc.problems
    if problems:
        raise RunSpecError(problems)
    return spec
