"""Shared base of the pythonfmu slaves: declared variables, rich XML, full FMU state, safe errors.

The project's three slaves are `ComponentAdapter` subclasses (bottom of this module): an
FMU over one `models.components` component, its variables generated from the component's
VARIABLES plus FMI-only metadata (dependencies, initial dependencies, lazy outputs), all
behaviour delegated to the component. `AdapterBase` below is the FMI layer they share.

A slave declares its interface once, as a tuple of `Var` (name, type, causality,
variability, unit, description, start, limits, dependencies), and implements four
hooks on `AdapterBase`:

    initialize()          compute the initial internal state from parameters and inputs
    step(t, h)            advance one communication step (raise to reject it)
    update_lazy()         fill the outputs declared ``lazy=True`` (computed only when read)
    internal_state() / restore_internal(d, values) / validate_internal(d)
                          the internal state beyond the variables, as JSON-able data

The base class does the rest:

* registers the variables with pythonfmu (value reference = position in the tuple) and
  keeps every value in one store, a dict by name (a component adapter's component holds
  its values in that same dict); a batched get or set of a tuple of value references is
  one cached itemgetter or one loop over cached names;
* enforces FMI 2.0's calling sequence (`LIFECYCLE`): a call out of order returns
  fmi2Error naming the mode and changes nothing; doStep(t, h) needs a finite t equal to the
  FMU's time (`TIME_TOLERANCE`) and 0 < h < inf, setupExperiment a finite start time;
* `to_xml` enriches pythonfmu's bare modelDescription: UnitDefinitions with display
  units, unit/displayUnit/min/max/nominal on every variable, exact start values
  (``repr`` of the double; pythonfmu writes 16 digits), Outputs with dependencies,
  InitialUnknowns, state capabilities, a deterministic GUID;
* FMU state get/set/serialize without pickle: a snapshot of every value, time, mode,
  error latches and the slave's internal state; serialized as a fixed header (magic,
  format version, payload length, SHA-256 of the payload) followed by UTF-8 JSON;
  bytes may come from anywhere: header, checksum, structure, types and parameter ranges
  are checked on deserialization, the internal part by its owner when it is set (a
  refused state changes nothing: restore_internal runs before any variable is touched);
* never lets an exception out of an FMI callback. pythonfmu 0.7 turns any exception
  into fmi2Fatal (and destroys the Python instance; in doStep the message is lost).
  Instead errors are logged through the FMU logger with fmi2Error status, naming the
  variable, value and time, and doStep returns False (fmi2Discard) for a step that cannot
  be taken. The other calls (set*, setupExperiment, enter/exitInitializationMode,
  terminate, setFMUstate), and doStep for a call out of order or with bad arguments,
  return the status of what they refused (an `Fmi2Status`: fmi2Discard for a refused
  value, fmi2Error for a call not allowed now; None is OK), which the project's own binary
  (fmus/native/fmi2_python.c) reports as the call's status. pythonfmu's binary ignores it
  (and reads doStep's result as a bool), so under that binary a refused call is latched
  and reported by the next doStep; so is a refused get (which returns values, not a
  status) under either binary.

The project's binary passes two more constructor arguments: ``fmu_guid`` (the GUID the host
read from modelDescription.xml, checked against this build's) and ``fmi_binary`` (its
name: it reports call statuses and hands messages to the printf-style FMI logger with '%'
escaped itself). It forwards errors and warnings always; pythonfmu's C layer forwards
messages only when the instance was created with loggingOn = true (or fmi2SetDebugLogging
enabled it).

FMI 3.0: the build bundles this module with ``FMI_VERSION = 3`` into the FMI 3.0 FMUs, whose
binary (fmus/native/fmi3_python.c) calls pythonfmu3's slave protocol (get_float64, set_int32,
get_int64, ...: aliases and the Enumeration calls below). The variables keep their values and
value references; what the host sees is `Var.kind` (Float64, Int32, Boolean for a Real flag,
Enumeration for a String with choices), converted at the get and set calls (`_conversions`), the
modelDescription is FMI 3.0's (`_fmi3_xml`), and the independent variable time has the value
reference after the variables.

This module imports only the standard library and pythonfmu: the build bundles it
into each FMU's model package, under that package's name.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
import sys
import traceback
import uuid
from dataclasses import dataclass
from typing import Any, ClassVar, Optional
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Slave
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.variables import Boolean, Integer, Real, String

# The FMI version this copy serves: the build writes 3 into the copy it bundles into an FMI 3.0
# FMU (whose binary speaks FMI 3.0 to the host and this module's slave protocol to the slave)
FMI_VERSION = 2

REAL, INTEGER, BOOLEAN, STRING = "Real", "Integer", "Boolean", "String"
_TYPES = {REAL: Real, INTEGER: Integer, BOOLEAN: Boolean, STRING: String}
# FMI 3.0 only: a String parameter with a fixed set of choices, an item number to the host
ENUMERATION = "Enumeration"
# the type names the host sees (messages, modelDescription.xml)
_KIND_NAMES = {2: {REAL: "Real", INTEGER: "Integer", BOOLEAN: "Boolean", STRING: "String"},
               3: {REAL: "Float64", INTEGER: "Int32", BOOLEAN: "Boolean", STRING: "String",
                   ENUMERATION: "Enumeration"}}[FMI_VERSION]
# FMI 3.0 types that say more than the value's own type: a 0/1 flag or a count computed as a
# Real is a Boolean or an Int32 to the host; a String with choices an Enumeration
_FMI3_TYPES = {REAL: (BOOLEAN, INTEGER), STRING: (ENUMERATION, STRING)}
_CAUSALITIES = ("parameter", "input", "output", "local")
_VARIABILITIES = ("constant", "fixed", "tunable", "discrete", "continuous")
INT32_MIN, INT32_MAX = -2 ** 31, 2 ** 31 - 1

# name -> (base-unit exponents, ((display unit, factor, offset), ...)); display = factor * value + offset
UNIT_DEFINITIONS: dict[str, tuple[dict[str, int], tuple[tuple[str, float, float], ...]]] = {
    "1": ({}, ()),
    "s": ({"s": 1}, ()),
    "1/s": ({"s": -1}, ()),
    "m": ({"m": 1}, (("km", 1e-3, 0.0), ("ft", 1.0 / 0.3048, 0.0))),
    "m/s": ({"m": 1, "s": -1}, (("km/h", 3.6, 0.0), ("kn", 3600.0 / 1852.0, 0.0))),
    "m/s2": ({"m": 1, "s": -2}, ()),
    "rad": ({"rad": 1}, (("deg", 180.0 / math.pi, 0.0),)),
    "rad/s": ({"rad": 1, "s": -1}, (("deg/s", 180.0 / math.pi, 0.0),)),
    "rad/s2": ({"rad": 1, "s": -2}, (("deg/s2", 180.0 / math.pi, 0.0),)),
    "kg": ({"kg": 1}, ()),
    "kg/m3": ({"kg": 1, "m": -3}, ()),
    "N": ({"kg": 1, "m": 1, "s": -2}, ()),
    "N.m": ({"kg": 1, "m": 2, "s": -2}, ()),
    "Pa": ({"kg": 1, "m": -1, "s": -2}, (("hPa", 0.01, 0.0),)),
    "K": ({"K": 1}, (("degC", 1.0, -273.15),)),
}

# FMU state serialization: header = magic, format version, reserved, payload length, SHA-256(payload)
STATE_MAGIC = b"PFCFMUST"
STATE_FORMAT_VERSION = 1
STATE_HEADER = struct.Struct("<8sHHI32s")
STATE_MAX_PAYLOAD = 4 * 1024 * 1024
MAX_MESSAGE = 4096

INSTANTIATED, EXPERIMENT, INITIALIZATION, STEPPING, TERMINATED = (
    "instantiated", "experiment set up", "initialization", "stepping", "terminated")
_MODES = (INSTANTIATED, EXPERIMENT, INITIALIZATION, STEPPING, TERMINATED)
# FMI 2.0 co-simulation's calling sequence: call -> (the modes it may come in, the mode after
# it). fmi2Reset (the binary makes a fresh instance) returns to INSTANTIATED from any mode.
LIFECYCLE = {
    "fmi2SetupExperiment": ((INSTANTIATED,), EXPERIMENT),
    "fmi2EnterInitializationMode": ((EXPERIMENT,), INITIALIZATION),
    "fmi2ExitInitializationMode": ((INITIALIZATION,), STEPPING),
    "fmi2Terminate": ((INITIALIZATION, STEPPING), TERMINATED),
}
CALLING_SEQUENCE = ("fmi2Instantiate, fmi2SetupExperiment, fmi2EnterInitializationMode, "
                    "fmi2ExitInitializationMode, fmi2DoStep..., fmi2Terminate; fmi2Reset starts again")
if FMI_VERSION == 3:
    # the binary's fmi3EnterInitializationMode calls setup_experiment, then
    # enter_initialization_mode, and names the FMI 3.0 functions in every message
    CALLING_SEQUENCE = ("fmi3InstantiateCoSimulation, fmi3EnterInitializationMode, fmi3ExitInitializationMode, "
                        "fmi3DoStep..., fmi3Terminate; fmi3Reset starts again")
# doStep(t, h) must start at the FMU's time to this relative tolerance (of the time, or of h
# near t = 0): hosts that add up their steps drift by a few ulps per step, never by this much
TIME_TOLERANCE = 1e-9
CALL_CACHE_SIZE = 256       # tuples of value references remembered per class (get and set)


# pythonfmu 0.7's fmi2Instantiate finds the slave class by executing the slave script again
# (Py_CompileString + PyEval_EvalCode with the module's dict as globals and a fresh locals
# dict), and then releases one reference to the module's dict that it never took (cf.
# pythonfmu issue #228: "Generated FMU can't be loaded second time"). So (1) module-level
# code of a slave script runs at every instantiation and must work when the extraction folder
# it was first imported from is gone (see import_package), and (2) a slave module whose dict
# is referenced by nothing but the module is freed after an instantiation or two: the process
# crashes, or the next instantiation fails with "module has no attribute ''". Every slave
# class (re-created by each of those executions) and every instance takes a reference back
# here: a few bytes per instantiation, never released.
_PYTHONFMU_DICT_REFS: list = []


def _hold_module_dict(module_name: str, n: int = 1) -> None:
    module = sys.modules.get(module_name)
    if module is not None:
        _PYTHONFMU_DICT_REFS.extend([vars(module)] * n)


class StepRejected(Exception):
    """Raised by a slave hook for an expected refusal; the message is logged as it is."""


class StateRejected(Exception):
    """Raised by restore_internal: the state is not restorable; nothing was changed."""


@dataclass(frozen=True)
class Var:
    """One FMI scalar variable, declared once; everything else is derived from it.

    ``depends_on``: inputs an output depends on directly within a step (ModelStructure/
    Outputs): () = no direct feedthrough, None = attribute left out (all inputs).
    ``init_depends_on``: knowns (inputs, parameters) a calculated output depends on in
    Initialization Mode (InitialUnknowns); None = attribute left out (all knowns).
    ``lazy``: a Real output computed by `update_lazy` only when it is read.
    """

    name: str
    type: str
    causality: str
    variability: str
    description: str
    start: Any = None
    unit: Optional[str] = None
    display_unit: Optional[str] = None
    min: Optional[float] = None
    max: Optional[float] = None
    nominal: Optional[float] = None
    depends_on: Optional[tuple[str, ...]] = None
    init_depends_on: Optional[tuple[str, ...]] = None
    lazy: bool = False
    choices: Optional[tuple[str, ...]] = None    # a String's allowed values
    fmi3_type: Optional[str] = None              # see `kind`

    @property
    def kind(self) -> str:
        """The type the host sees: the value's own type in FMI 2.0; in FMI 3.0 ``fmi3_type``
        when given (Boolean or Integer = Int32 for a Real output, Enumeration or String for a
        String), else an Enumeration for a String parameter with choices (all non-empty)."""
        if FMI_VERSION != 3:
            return self.type
        if self.fmi3_type is not None:
            return self.fmi3_type
        if self.type == STRING and self.causality == "parameter" and self.choices and all(self.choices):
            return ENUMERATION
        return self.type

    @property
    def initial(self) -> Optional[str]:
        if self.causality == "input":
            return None                      # FMI 2.0: no initial attribute on inputs
        if self.causality == "output":
            return "calculated" if self.start is None else "exact"
        return "exact"

    @property
    def needs_start(self) -> bool:
        return self.causality in ("input", "parameter") or self.initial == "exact"

    def check(self) -> None:
        """Raise ValueError if the declaration is inconsistent (called once per class)."""
        where = f"variable {self.name!r}"
        if self.type not in _TYPES:
            raise ValueError(f"{where}: type {self.type!r} is not one of {sorted(_TYPES)}")
        if self.causality not in _CAUSALITIES:
            raise ValueError(f"{where}: causality {self.causality!r} is not one of {_CAUSALITIES}")
        if self.variability not in _VARIABILITIES:
            raise ValueError(f"{where}: variability {self.variability!r} is not one of {_VARIABILITIES}")
        if not self.description.strip():
            raise ValueError(f"{where}: no description")
        if self.type == REAL and self.unit is None:
            raise ValueError(f"{where}: a Real needs a unit (use '1' for dimensionless)")
        if self.unit is not None and self.unit not in UNIT_DEFINITIONS:
            raise ValueError(f"{where}: unit {self.unit!r} is not in UNIT_DEFINITIONS")
        if self.display_unit is not None and self.display_unit not in [
                d[0] for d in UNIT_DEFINITIONS[self.unit][1]]:
            raise ValueError(f"{where}: display unit {self.display_unit!r} is not defined for {self.unit!r}")
        if self.type != REAL and self.variability == "continuous":
            raise ValueError(f"{where}: only Reals can be continuous")
        if self.causality == "parameter" and self.variability not in ("fixed", "tunable"):
            raise ValueError(f"{where}: a parameter is fixed or tunable")
        if self.causality == "input" and self.variability not in ("discrete", "continuous"):
            raise ValueError(f"{where}: an input is discrete or continuous")
        if self.needs_start and self.start is None:
            raise ValueError(f"{where}: needs a start value")
        if self.start is not None:
            _check_type(self.type, self.start, where)
            if self.type in (REAL, INTEGER):
                if self.min is not None and self.start < self.min:
                    raise ValueError(f"{where}: start {self.start} < min {self.min}")
                if self.max is not None and self.start > self.max:
                    raise ValueError(f"{where}: start {self.start} > max {self.max}")
        if (self.min is not None or self.max is not None) and self.type not in (REAL, INTEGER):
            raise ValueError(f"{where}: min/max only for Real and Integer")
        if self.lazy and not (self.type == REAL and self.causality == "output"):
            raise ValueError(f"{where}: only Real outputs can be lazy")
        if self.causality != "output" and (self.depends_on is not None or self.init_depends_on is not None):
            raise ValueError(f"{where}: dependencies are declared on outputs only")
        if self.fmi3_type is not None and self.fmi3_type not in _FMI3_TYPES.get(self.type, ()):
            raise ValueError(f"{where}: fmi3_type {self.fmi3_type!r} is not one FMI 3.0 carries a "
                             f"{self.type} as (expected one of {_FMI3_TYPES.get(self.type, ())})")
        if self.type == REAL and self.fmi3_type is not None and self.causality != "output":
            raise ValueError(f"{where}: only a Real output can be an FMI 3.0 {self.fmi3_type}")
        if self.fmi3_type == ENUMERATION and not (self.choices and all(self.choices)):
            raise ValueError(f"{where}: an Enumeration needs choices, none of them empty")

    def in_range(self, value) -> bool:
        if self.type not in (REAL, INTEGER):
            return True
        if value != value:
            return False
        return (self.min is None or value >= self.min) and (self.max is None or value <= self.max)

    def range_text(self) -> str:
        lo = "-inf" if self.min is None else repr(self.min)
        hi = "inf" if self.max is None else repr(self.max)
        u = f" {self.unit}" if self.unit and self.unit != "1" else ""
        return f"[{lo}, {hi}]{u}"


def _check_type(kind: str, value, where: str) -> None:
    if kind == REAL:
        ok = isinstance(value, float)
    elif kind == INTEGER:
        ok = isinstance(value, int) and not isinstance(value, bool) and INT32_MIN <= value <= INT32_MAX
    elif kind == BOOLEAN:
        ok = isinstance(value, bool)
    else:
        ok = isinstance(value, str)
    if not ok:
        raise ValueError(f"{where}: value {value!r} is not a valid {kind}")


def _finite(value) -> Optional[float]:
    """float(value) if that is a finite number, else None."""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        return None
    return v if v - v == 0.0 else None


def _fmt(value: float) -> str:
    """A double as the shortest text that reads back to the same double."""
    return repr(float(value))


class InvalidState:
    """What `_fmu_state_from_bytes` returns for bytes that are not a valid state of this FMU.

    The project's binary reads ``fmi_rejection`` and fails fmi2DeSerializeFMUstate with it;
    pythonfmu's binary hands the object on, and fmi2SetFMUstate refuses it.
    """

    __slots__ = ("reason",)

    def __init__(self, reason: str):
        self.reason = reason[:MAX_MESSAGE]

    @property
    def fmi_rejection(self) -> str:
        return self.reason


class AdapterBase(Fmi2Slave):
    """Base of the project's slaves. Subclasses set the class attributes below and the hooks."""

    VARIABLES: ClassVar[tuple[Var, ...]] = ()
    MODEL_IDENTIFIER: ClassVar[str] = ""        # defaults to the class name
    BUNDLE: ClassVar[str] = "source"            # bundle package name; makes the GUID
    INTERNAL_VERSION: ClassVar[int] = 1         # bump when internal_state() changes layout
    CAPABILITIES: ClassVar[dict[str, str]] = {
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "canNotUseMemoryManagementFunctions": "true",
        "needsExecutionTool": "true",   # a Python (resources/python-requires.txt: its modules)
    }
    generation_tool: ClassVar[str] = "parafoil-cosim"

    # derived per class by __init_subclass__
    _SPEC: ClassVar[tuple[Var, ...]]
    _VR: ClassVar[dict[str, int]]
    _NAMES: ClassVar[tuple[str, ...]]          # value reference -> name (the store's key)
    _ALL: ClassVar[Any]                        # store -> every value, in value-reference order
    _LAYOUT: ClassVar[str]
    _REAL_VRS: ClassVar[frozenset]
    _REAL_NAME: ClassVar[dict]
    _LAZY_NAME: ClassVar[dict]
    _LAZY_VRS: ClassVar[frozenset]
    _STEP_SETTABLE: ClassVar[dict[str, frozenset]]
    _STEP_SETTABLE_REAL: ClassVar[frozenset]
    _SETTABLE_REAL_NAME: ClassVar[dict]
    _GET_CACHE: ClassVar[dict]
    _TYPED_GET_CACHE: ClassVar[dict]
    _SET_CACHE: ClassVar[dict]

    def __init_subclass__(cls, **kwargs):
        super().__init_subclass__(**kwargs)
        _hold_module_dict(cls.__module__, 2)      # a margin: the instance's reference comes later
        if not cls.VARIABLES:
            return
        names = [v.name for v in cls.VARIABLES]
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ValueError(f"{cls.__name__}: duplicate variable names {dup}")
        for v in cls.VARIABLES:
            v.check()
        vr = {v.name: i for i, v in enumerate(cls.VARIABLES)}
        for v in cls.VARIABLES:
            for dep in v.depends_on or ():
                if dep not in vr or cls.VARIABLES[vr[dep]].causality != "input":
                    raise ValueError(f"{cls.__name__}: output {v.name} depends on {dep!r}, not an input")
            for dep in v.init_depends_on or ():
                if dep not in vr or cls.VARIABLES[vr[dep]].causality not in ("input", "parameter"):
                    raise ValueError(f"{cls.__name__}: initial dependency {dep!r} of {v.name} is "
                                     f"not an input or parameter")
        cls._SPEC = tuple(cls.VARIABLES)
        cls._VR = vr
        cls._NAMES = tuple(names)
        cls._ALL = _tuple_getter(cls._NAMES)
        if not cls.MODEL_IDENTIFIER:
            cls.MODEL_IDENTIFIER = cls.__name__
        layout = json.dumps([cls.MODEL_IDENTIFIER, cls.INTERNAL_VERSION,
                             [(v.name, v.type, v.causality, v.variability) for v in cls.VARIABLES]])
        cls._LAYOUT = hashlib.sha256(layout.encode()).hexdigest()[:16]
        # what the host sees (the kind): in FMI 2.0 each variable's own type
        cls._KIND = kinds = tuple(v.kind for v in cls.VARIABLES)
        cls._REAL_VRS = frozenset(i for i, k in enumerate(kinds) if k == REAL)
        cls._LAZY_VRS = frozenset(i for i, v in enumerate(cls.VARIABLES) if v.lazy)
        # tools that read and write one variable per call (OMSimulator does, for every
        # connection and every recorded signal) take these: Real vr -> name, lazy or not
        cls._REAL_NAME = {i: v.name for i, v in enumerate(cls.VARIABLES) if kinds[i] == REAL and not v.lazy}
        cls._LAZY_NAME = {i: v.name for i, v in enumerate(cls.VARIABLES) if v.lazy}
        cls._STEP_SETTABLE = {
            kind: frozenset(i for i, v in enumerate(cls.VARIABLES) if kinds[i] == kind and (
                v.causality == "input" or (v.causality == "parameter" and v.variability == "tunable")))
            for kind in _TYPES}
        # FMI 3.0: vr -> (the value to the host, the value from the host) where the kind is
        # not the value's own type; the value reference after the variables is the time
        cls._CONVERT = {i: _conversions(v) for i, v in enumerate(cls.VARIABLES) if kinds[i] != v.type}
        cls._TIME_VR = len(cls.VARIABLES) if FMI_VERSION == 3 else None
        cls._STEP_SETTABLE_REAL = cls._STEP_SETTABLE[REAL]
        cls._SETTABLE_REAL_NAME = {i: cls._NAMES[i] for i in cls._STEP_SETTABLE_REAL}
        # batched calls name the same value references every step: what each tuple of them
        # reads or writes is worked out once (see get_real, set_real)
        cls._GET_CACHE, cls._SET_CACHE, cls._TYPED_GET_CACHE = {}, {}, {}

    # ------------------------------------------------------------------ lifecycle ----

    def __init__(self, **kwargs):
        fmu_guid = kwargs.pop("fmu_guid", None)
        # the project's binary reports statuses and escapes messages; pythonfmu's does neither
        self._own_binary = kwargs.pop("fmi_binary", None) is not None
        super().__init__(**kwargs)
        cls = type(self)
        _hold_module_dict(cls.__module__)          # see _PYTHONFMU_DICT_REFS
        self.modelName = cls.MODEL_IDENTIFIER
        self.guid = uuid.uuid5(uuid.NAMESPACE_URL, f"urn:parafoil-cosim:{cls.MODEL_IDENTIFIER}:"
                                                   f"{cls.BUNDLE}:{cls._LAYOUT}")
        if fmu_guid and fmu_guid.strip("{}").lower() != str(self.guid):
            raise ValueError(f"fmuGUID {fmu_guid!r} is not this FMU's {{{self.guid}}}: the host read a "
                             f"modelDescription.xml of another build than the code in these resources")
        self._status = None                    # the status of the current call (see _take_status)
        # the one value store: variable name -> value (a component adapter's component keeps
        # its values in this same dict)
        self._store: dict = {v.name: _initial_value(v) for v in cls._SPEC}
        self.time: float = 0.0
        self._mode = INSTANTIATED
        self._failed: Optional[str] = None     # persistent: until a successful (re)initialization/restore
        self._pending: Optional[str] = None    # one-shot: reported by the next doStep
        self._lazy_dirty = True
        self._init_dirty = True
        for i, v in enumerate(cls._SPEC):
            self.register_variable(self._make_pythonfmu_var(i, v), nested=False)

    def _make_pythonfmu_var(self, i: int, v: Var):
        store, name = self._store, v.name

        def getter():
            return store[name]

        settable = v.causality in ("input", "parameter")
        kwargs = dict(causality=Fmi2Causality[v.causality], variability=Fmi2Variability[v.variability],
                      description=v.description, getter=getter,
                      setter=(lambda value: self._set_one(i, value)) if settable else None)
        if v.initial is not None and v.causality != "parameter":
            kwargs["initial"] = Fmi2Initial[v.initial]
        return _TYPES[v.type](v.name, start=v.start, **kwargs)

    def _lifecycle(self, call: str) -> bool:
        """Whether `call` may come now (FMI 2.0's calling sequence, `LIFECYCLE`); if not, the
        call is refused with fmi2Error naming the mode and what was expected, and nothing changes."""
        allowed, _after = LIFECYCLE[call]
        if self._mode in allowed:
            return True
        self._reject(f"{call} called in mode {self._mode!r}; expected in mode "
                     f"{' or '.join(repr(m) for m in allowed)} ({CALLING_SEQUENCE}); nothing changed",
                     status=Fmi2Status.error)
        return False

    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        if self._lifecycle("fmi2SetupExperiment"):
            t0 = _finite(start_time)
            t1 = None if stop_time is None else _finite(stop_time)
            if t0 is None:
                self._reject(f"fmi2SetupExperiment: startTime = {start_time!r} s; expected a finite time",
                             status=Fmi2Status.error)
            elif stop_time is not None and (t1 is None or t1 < t0):
                self._reject(f"fmi2SetupExperiment: stopTime = {stop_time!r} s; expected a finite time "
                             f">= startTime = {t0!r} s", status=Fmi2Status.error)
            else:
                self.time = t0
                self._mode = LIFECYCLE["fmi2SetupExperiment"][1]
        return self._take_status()

    def enter_initialization_mode(self):
        if self._lifecycle("fmi2EnterInitializationMode"):
            self._mode = LIFECYCLE["fmi2EnterInitializationMode"][1]
        return self._take_status()

    def exit_initialization_mode(self):
        if self._lifecycle("fmi2ExitInitializationMode"):
            self._ensure_initial_state()
            # also after a failed initialization: every doStep then says why (self._failed)
            self._mode = LIFECYCLE["fmi2ExitInitializationMode"][1]
            self._lazy_dirty = True
        return self._take_status()

    def terminate(self):
        if self._lifecycle("fmi2Terminate"):
            self._mode = LIFECYCLE["fmi2Terminate"][1]
        return self._take_status()

    def _release(self) -> None:
        """Called by the project's binary at fmi2FreeInstance: the registered variables'
        getters and setters hold the instance, so without this it would wait for the next
        full garbage collection (memory grows in a host that instantiates and frees in a loop)."""
        self.vars.clear()
        self.__dict__.clear()

    def do_step(self, current_time: float, step_size: float):
        """fmi2DoStep: True (OK), False (fmi2Discard: a step that cannot be taken, the reason
        logged) or, from the project's binary, fmi2Error for a call that breaks the calling
        sequence or its arguments (the FMU is unchanged and may be stepped correctly after)."""
        self._status = None
        t, h = current_time, step_size
        if self._mode is not STEPPING:
            return self._step_error(f"doStep at t = {t!r} s called in mode {self._mode!r}; expected "
                                    f"after fmi2ExitInitializationMode and before fmi2Terminate")
        bad = self._step_arguments(t, h)
        if bad is not None:
            return self._step_error(f"doStep at t = {t!r} s (h = {h!r} s) refused: {bad}")
        if self._failed is not None or self._pending is not None:
            return self._refuse_step(t)
        try:
            self.step(t, h)
        except Exception as exc:  # noqa: BLE001 - must not reach pythonfmu (fatal, message lost)
            self._log_exception(f"doStep at t = {t!r} s (h = {h!r} s) discarded", exc)
            return False
        self.time = t + h
        self._lazy_dirty = True
        return True

    def _step_arguments(self, t, h) -> Optional[str]:
        """What is wrong with doStep(t, h) at the FMU's current time, or None."""
        if _finite(t) is None:
            return "the currentCommunicationPoint is not a finite time"
        if not 0.0 < h < math.inf:
            return "the communication step size must be 0 < h < inf"
        now = self.time
        if abs(t - now) > TIME_TOLERANCE * max(abs(now), h):
            return (f"the FMU is at t = {now!r} s; a step starts where the previous one ended "
                    f"(relative tolerance {TIME_TOLERANCE:g}); to go {'back' if t < now else 'ahead'}, "
                    f"set a saved FMU state or reset")
        return None

    def _step_error(self, msg: str):
        self.log_error(msg)
        return Fmi2Status.error if self._own_binary else False

    def _refuse_step(self, t) -> bool:
        if self._pending is not None:
            msg, self._pending = self._pending, None
            self.log_error(f"doStep at t = {t!r} s discarded: {msg}")
        else:
            self.log_error(f"doStep at t = {t!r} s discarded: {self._failed}")
        return False

    def _ensure_initial_state(self) -> None:
        if not self._init_dirty:
            return
        self._init_dirty = False
        self._lazy_dirty = True
        try:
            self._check_parameters()
            self.initialize()
        except Exception as exc:  # noqa: BLE001
            self._fail(f"initialization failed: {_describe(exc)}")
            return
        self._failed = None

    def _check_parameters(self) -> None:
        store = self._store
        for v in self._SPEC:
            if v.causality == "parameter" and not v.in_range(store[v.name]):
                raise StepRejected(f"parameter {v.name} = {store[v.name]!r} is outside {v.range_text()}")

    # ------------------------------------------------------------------ hooks ----

    def initialize(self) -> None:
        """Compute the initial internal state from parameters and input start values."""

    def step(self, t: float, h: float) -> None:
        """Advance from t to t + h; raise (StepRejected, ValueError, ...) to discard the step."""
        raise StepRejected(f"{type(self).__name__} does not implement step()")

    def update_lazy(self) -> None:
        """Write the current values of the lazy outputs into the store."""

    def internal_state(self) -> dict:
        """JSON-able copy of the internal state beyond the variables (fresh lists)."""
        return {}

    def restore_internal(self, internal: dict, values: list) -> None:
        """Restore what internal_state() returned (checked by validate_internal); `values` are
        the snapshot's variable values (value-reference order), which the base class puts
        into the store afterwards. Raise StateRejected, having changed nothing, if the state
        cannot be restored."""

    @classmethod
    def validate_internal(cls, internal) -> dict:
        """Check untrusted internal state (from bytes); return it normalised or raise ValueError."""
        if internal != {}:
            raise ValueError("unexpected internal state")
        return {}

    # ------------------------------------------------------------------ logging ----

    def log_error(self, msg: str) -> None:
        self.log(self._log_text(msg), status=Fmi2Status.error, category="logStatusError")

    def log_warning(self, msg: str) -> None:
        self.log(self._log_text(msg), status=Fmi2Status.warning, category="logStatusWarning")

    def _log_text(self, msg: str) -> str:
        msg = msg[:MAX_MESSAGE]
        # pythonfmu's binary hands the message to the printf-style FMI logger as the format
        return msg if self._own_binary else msg.replace("%", "%%")

    def _fail(self, msg: str) -> None:
        """Log an error and latch it: every doStep is discarded until re-initialization/restore."""
        self._failed = msg[:MAX_MESSAGE]
        self._status = Fmi2Status.error
        self.log_error(msg)

    def _reject(self, msg: str, latch: bool = False, status=Fmi2Status.discard) -> None:
        """Log an error and make the current call return `status` (fmi2Discard: a refused
        value; fmi2Error: a call that is not allowed now); where that status does not reach
        the host (pythonfmu's binary, or `latch` for a call without a status), the next
        doStep is discarded with the message."""
        if latch or not self._own_binary:
            self._pending = msg[:MAX_MESSAGE]
        if self._status is None or self._status < status:
            self._status = status
        self.log_error(msg)

    def _take_status(self):
        """The status of the call now ending (None: OK), reset for the next one."""
        status, self._status = self._status, None
        return status

    def _log_exception(self, context: str, exc: BaseException) -> None:
        self.log_error(f"{context}: {_describe(exc)}")

    # ------------------------------------------------------------------ get/set ----
    #
    # Batched calls: the project's binary passes the value references as a tuple (the same
    # tuple object for the same references), so what a tuple reads or writes is looked up
    # in a per-class cache: one itemgetter over the store for a get (returned as the tuple it
    # gives; the binary reads any sequence), the names for a set. pythonfmu's binary passes
    # lists (not hashable) and wants a list back: the general path below serves those.

    def get_real(self, vrs):
        if len(vrs) == 1 and self._mode is not INITIALIZATION:
            name = self._REAL_NAME.get(vrs[0])
            if name is not None:
                return [self._store[name]]
            name = self._LAZY_NAME.get(vrs[0])
            if name is not None:
                if self._lazy_dirty:
                    self._refresh_lazy()
                return [self._store[name]]
        if self._mode is INITIALIZATION and self._init_dirty:
            self._ensure_initial_state()
        # (no try/except here: in this function it would slow the one-variable path above)
        entry = (self._GET_CACHE.get(vrs) or self._batched_getter(vrs)) if type(vrs) is tuple \
            else self._list_getter(vrs)
        if entry is not None:
            get, lazy = entry
            if lazy and self._lazy_dirty:
                self._refresh_lazy()
            return get(self._store)
        return self._get_checked(vrs, REAL)

    def _list_getter(self, vrs):
        """(store -> list of the values, any lazy output?) for a list of Real value references
        (pythonfmu's binary, Python callers), not cached; None if one is not a Real variable."""
        try:
            if not self._REAL_VRS.issuperset(vrs):
                return None
        except TypeError:                                # unhashable items: the checked path says so
            return None
        names = [self._NAMES[i] for i in vrs]
        return (lambda store: [store[n] for n in names]), not self._LAZY_VRS.isdisjoint(vrs)

    @classmethod
    def _batched_getter(cls, vrs: tuple):
        """(store -> tuple of the values, any lazy output?) for a tuple of Real value references,
        cached; None if one of them is not a Real variable."""
        try:
            if not vrs or not cls._REAL_VRS.issuperset(vrs):
                return None
        except TypeError:
            return None
        entry = (_tuple_getter([cls._NAMES[i] for i in vrs]), not cls._LAZY_VRS.isdisjoint(vrs))
        if len(cls._GET_CACHE) < CALL_CACHE_SIZE:
            cls._GET_CACHE[vrs] = entry
        return entry

    def get_integer(self, vrs):
        return self._get_typed(vrs, INTEGER)

    def get_boolean(self, vrs):
        return self._get_typed(vrs, BOOLEAN)

    def _get_typed(self, vrs, kind):
        """An Integer (Int32) or Boolean get: a tuple of value references (the project's binary,
        every step in FMI 3.0 for the flags) through a cached (names, conversions) entry; a list,
        a reference of another kind, initialization or a value without a value of the kind
        take the checked path, which says what is wrong."""
        if type(vrs) is tuple and self._mode is not INITIALIZATION:
            entry = self._TYPED_GET_CACHE.get((kind, vrs)) or self._typed_getter(kind, vrs)
            if entry is not None:
                names, convs, lazy = entry
                if lazy and self._lazy_dirty:
                    self._refresh_lazy()
                store = self._store
                try:
                    return [conv(store[name]) for name, conv in zip(names, convs)]
                except (TypeError, ValueError, OverflowError):
                    pass
        return self._get_checked(vrs, kind)

    @classmethod
    def _typed_getter(cls, kind, vrs: tuple):
        """(names, conversions to the host's value, any lazy output?) for a tuple of value
        references all of `kind`, cached; None otherwise."""
        n, kinds = len(cls._SPEC), cls._KIND
        if not vrs or not all(type(vr) is int and 0 <= vr < n and kinds[vr] == kind for vr in vrs):
            return None
        convs = tuple(cls._CONVERT[vr][0] if vr in cls._CONVERT else _same for vr in vrs)
        entry = (tuple(cls._NAMES[vr] for vr in vrs), convs, not cls._LAZY_VRS.isdisjoint(vrs))
        if len(cls._TYPED_GET_CACHE) < CALL_CACHE_SIZE:
            cls._TYPED_GET_CACHE[(kind, vrs)] = entry
        return entry

    def get_string(self, vrs):
        return self._get_checked(vrs, STRING)

    def _get_checked(self, vrs, kind):
        if self._mode is INITIALIZATION and self._init_dirty:
            self._ensure_initial_state()
        if self._lazy_dirty and not self._LAZY_VRS.isdisjoint(vrs):
            self._refresh_lazy()
        out = []
        status = self._status       # a get carries no status: its refusals show in the next doStep
        store, names, kinds, convert = self._store, self._NAMES, self._KIND, self._CONVERT
        name = _KIND_NAMES[kind]
        for vr in vrs:
            v = self._SPEC[vr] if isinstance(vr, int) and 0 <= vr < len(self._SPEC) else None
            if v is None and vr == self._TIME_VR and kind == REAL:
                out.append(self.time)              # FMI 3.0's independent variable
            elif v is None or kinds[vr] != kind:
                what = "no variable" if v is None else f"variable {v.name} of type {_KIND_NAMES[kinds[vr]]}"
                self._reject(f"get{name}: value reference {vr!r} is {what}, not a {name}", latch=True)
                out.append(_placeholder(kind))
            elif vr in convert:
                try:
                    out.append(convert[vr][0](store[names[vr]]))
                except (TypeError, ValueError, OverflowError, KeyError) as exc:
                    self._reject(f"get{name}: {v.name} = {store[names[vr]]!r} has no {name} value ({exc})",
                                 latch=True)
                    out.append(_placeholder(kind))
            else:
                out.append(store[names[vr]])
        self._status = status
        return out

    def set_real(self, vrs, values):
        if self._mode is STEPPING:
            # the hot path of a master: no per-value checks (the step checks its inputs)
            if len(vrs) == 1:
                name = self._SETTABLE_REAL_NAME.get(vrs[0])
                if name is not None:
                    self._store[name] = values[0]
                    self._lazy_dirty = True
                    return None
            else:
                names = (self._SET_CACHE.get(vrs) or self._batched_setter(vrs)) if type(vrs) is tuple \
                    else self._batched_setter(vrs, cache=False)
                if names is not None:
                    self._store.update(zip(names, values))
                    self._lazy_dirty = True
                    return None
        self._set_checked(vrs, values, REAL)
        return self._take_status()

    @classmethod
    def _batched_setter(cls, vrs, cache: bool = True):
        """The names of value references that can all be set while stepping (Real inputs,
        tunable Real parameters), cached for a tuple; None otherwise."""
        try:
            if not vrs or not cls._STEP_SETTABLE_REAL.issuperset(vrs):
                return None
        except TypeError:
            return None
        names = tuple(cls._NAMES[i] for i in vrs)
        if cache and len(cls._SET_CACHE) < CALL_CACHE_SIZE:
            cls._SET_CACHE[tuple(vrs)] = names
        return names

    def set_integer(self, vrs, values):
        self._set_checked(vrs, values, INTEGER)
        return self._take_status()

    def set_boolean(self, vrs, values):
        self._set_checked(vrs, values, BOOLEAN)
        return self._take_status()

    def set_string(self, vrs, values):
        self._set_checked(vrs, values, STRING)
        return self._take_status()

    def _set_checked(self, vrs, values, kind):
        kinds, name = self._KIND, _KIND_NAMES[kind]
        for vr, value in zip(vrs, values):
            v = self._SPEC[vr] if isinstance(vr, int) and 0 <= vr < len(self._SPEC) else None
            if v is None or kinds[vr] != kind:
                what = "no variable" if v is None else f"variable {v.name} of type {_KIND_NAMES[kinds[vr]]}"
                self._reject(f"set{name}: value reference {vr!r} is {what}, not a {name}; value ignored",
                             status=Fmi2Status.error)
                continue
            if vr in self._CONVERT:
                try:
                    value = self._CONVERT[vr][1](value)
                except (TypeError, ValueError, OverflowError, KeyError) as exc:
                    self._reject(f"set{name}: {v.name} = {value!r} is not valid ({exc}); value ignored")
                    continue
            self._set_one(vr, value)

    # FMI 3.0: the names of the slave protocol of pythonfmu3 (Fmi3Slave), which the binary calls,
    # and the Int64 calls, which carry the Enumerations
    get_float64 = get_real
    set_float64 = set_real
    get_int32 = get_integer
    set_int32 = set_integer

    def get_int64(self, vrs):
        return self._get_checked(vrs, ENUMERATION)

    def set_int64(self, vrs, values):
        self._set_checked(vrs, values, ENUMERATION)
        return self._take_status()

    def _set_one(self, i: int, value) -> None:
        v = self._SPEC[i]
        mode = self._mode
        if v.causality not in ("input", "parameter"):
            self._reject(f"{v.name} has causality {v.causality} and cannot be set (value {value!r} ignored)",
                         status=Fmi2Status.error)
            return
        if mode is TERMINATED:
            self._reject(f"{v.name} cannot be set after fmi2Terminate (value {value!r} ignored; "
                         f"fmi2Reset starts again)", status=Fmi2Status.error)
            return
        if v.causality == "parameter" and v.variability == "fixed" and mode is STEPPING:
            self._reject(f"parameter {v.name} is fixed: it can be set only before "
                         f"exitInitializationMode (at t = {self.time!r} s, value {value!r} ignored)",
                         status=Fmi2Status.error)
            return
        try:
            value = _coerce(v.type, value)
        except (TypeError, ValueError, OverflowError):
            self._reject(f"{v.name} = {value!r} is not a valid {v.type}; value ignored")
            return
        if v.causality == "parameter" and mode is STEPPING and not v.in_range(value):
            self._reject(f"parameter {v.name} = {value!r} at t = {self.time!r} s is outside "
                         f"{v.range_text()}; value ignored")
            return
        self._store[v.name] = value
        self._lazy_dirty = True
        if mode is not STEPPING:
            self._init_dirty = True

    def _refresh_lazy(self) -> None:
        self._lazy_dirty = False
        try:
            self.update_lazy()
        except Exception as exc:  # noqa: BLE001
            store, names = self._store, self._NAMES
            for i in self._LAZY_VRS:
                store[names[i]] = math.nan
            self.log_warning(f"derived outputs at t = {self.time!r} s set to NaN: {_describe(exc)}")

    # ------------------------------------------------------------------ FMU state ----

    def _get_fmu_state(self):
        try:
            return {
                "values": list(self._ALL(self._store)), "time": self.time, "mode": self._mode,
                "failed": self._failed, "pending": self._pending,
                "lazy_dirty": self._lazy_dirty, "init_dirty": self._init_dirty,
                "internal": self.internal_state(),
            }
        except Exception as exc:  # noqa: BLE001
            self._reject(f"getFMUstate failed: {_describe(exc)}")
            return InvalidState(f"the state could not be captured: {exc}")

    def _set_fmu_state(self, state):
        if isinstance(state, InvalidState):
            self._fail(f"setFMUstate: rejected state ({state.reason}); the FMU kept its previous "
                       f"state, further steps are discarded until a valid state is set")
            return self._take_status()
        try:
            self.restore_internal(state["internal"], state["values"])
        except StateRejected as exc:
            self._fail(f"setFMUstate: rejected state ({exc}); the FMU kept its previous state, "
                       f"further steps are discarded until a valid state is set")
            return self._take_status()
        except Exception as exc:  # noqa: BLE001
            self._fail(f"setFMUstate failed, the FMU state is undefined: {_describe(exc)}")
            return self._take_status()
        self._store.update(zip(self._NAMES, state["values"]))
        self.time = state["time"]
        self._mode = state["mode"]
        self._failed = state["failed"]
        self._pending = state["pending"]
        self._lazy_dirty = state["lazy_dirty"]
        self._init_dirty = state["init_dirty"]
        return self._take_status()

    @classmethod
    def _fmu_state_to_bytes(cls, state) -> bytes:
        if not isinstance(state, dict):
            return b""
        payload = json.dumps({"model": cls.MODEL_IDENTIFIER, "layout": cls._LAYOUT, "state": state},
                             separators=(",", ":"), allow_nan=True).encode("utf-8")
        header = STATE_HEADER.pack(STATE_MAGIC, STATE_FORMAT_VERSION, 0, len(payload),
                                   hashlib.sha256(payload).digest())
        return header + payload

    @classmethod
    def _fmu_state_from_bytes(cls, data):
        try:
            return cls._decode_state(bytes(data))
        except Exception as exc:  # noqa: BLE001 - untrusted bytes: anything wrong is a rejection
            return InvalidState(f"{type(exc).__name__}: {exc}")

    @classmethod
    def _decode_state(cls, data: bytes):
        n = STATE_HEADER.size
        if len(data) < n:
            return InvalidState(f"{len(data)} bytes is shorter than the {n}-byte header")
        magic, version, _reserved, length, digest = STATE_HEADER.unpack_from(data)
        if magic != STATE_MAGIC:
            return InvalidState("not a serialized state of a parafoil-cosim FMU (bad magic)")
        if version != STATE_FORMAT_VERSION:
            return InvalidState(f"state format version {version}; this FMU reads {STATE_FORMAT_VERSION}")
        if length != len(data) - n or length > STATE_MAX_PAYLOAD:
            return InvalidState(f"payload length {length} does not match the {len(data) - n} bytes given")
        payload = data[n:]
        if hashlib.sha256(payload).digest() != digest:
            return InvalidState("checksum mismatch (the bytes were altered or truncated)")
        doc = json.loads(payload.decode("utf-8"))
        if not isinstance(doc, dict) or set(doc) != {"model", "layout", "state"}:
            return InvalidState("payload is not a state document")
        if doc["model"] != cls.MODEL_IDENTIFIER:
            return InvalidState(f"state of model {doc['model']!r}, not {cls.MODEL_IDENTIFIER!r}")
        if doc["layout"] != cls._LAYOUT:
            return InvalidState(f"state layout {doc['layout']!r} differs from this build's {cls._LAYOUT!r} "
                                f"(different interface version)")
        return cls._validate_snapshot(doc["state"])

    @classmethod
    def _validate_snapshot(cls, s):
        keys = {"values", "time", "mode", "failed", "pending", "lazy_dirty", "init_dirty", "internal"}
        if not isinstance(s, dict) or set(s) != keys:
            return InvalidState("state document has the wrong fields")
        vals = s["values"]
        if not isinstance(vals, list) or len(vals) != len(cls._SPEC):
            return InvalidState(f"expected {len(cls._SPEC)} variable values")
        clean = []
        for v, value in zip(cls._SPEC, vals):
            if v.type == REAL and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            if v.type == STRING and isinstance(value, str) and len(value) > MAX_MESSAGE:
                return InvalidState(f"string {v.name} is too long")
            _check_type(v.type, value, f"variable {v.name}")
            if v.causality == "parameter" and not v.in_range(value):
                return InvalidState(f"parameter {v.name} = {value!r} is outside {v.range_text()}")
            clean.append(value)
        t = s["time"]
        if isinstance(t, int) and not isinstance(t, bool):
            t = float(t)
        if not isinstance(t, float) or not math.isfinite(t):
            return InvalidState(f"time {t!r} is not a finite number")
        if s["mode"] not in _MODES:
            return InvalidState(f"mode {s['mode']!r} is unknown")
        for k in ("failed", "pending"):
            if s[k] is not None and not (isinstance(s[k], str) and len(s[k]) <= MAX_MESSAGE):
                return InvalidState(f"field {k} is not a message")
        for k in ("lazy_dirty", "init_dirty"):
            if not isinstance(s[k], bool):
                return InvalidState(f"field {k} is not a Boolean")
        internal = cls.validate_internal(s["internal"])
        mode = next(m for m in _MODES if m == s["mode"])   # the interned constant
        return {"values": clean, "time": t, "mode": mode, "failed": s["failed"], "pending": s["pending"],
                "lazy_dirty": s["lazy_dirty"], "init_dirty": s["init_dirty"], "internal": internal}

    # ------------------------------------------------------------------ XML ----

    def to_xml(self, model_options: Optional[dict] = None) -> Element:
        root = self._fmi2_xml(model_options)
        return self._fmi3_xml(root) if FMI_VERSION == 3 else root

    def _fmi2_xml(self, model_options: Optional[dict] = None) -> Element:
        root = super().to_xml(model_options or {})
        cls = type(self)
        root.set("guid", "{" + str(self.guid) + "}")
        root.set("generationTool", f"{cls.generation_tool} ({root.get('generationTool')})")
        cs = root.find("CoSimulation")
        for key, value in cls.CAPABILITIES.items():
            cs.set(key, value)

        units = sorted({v.unit for v in cls._SPEC if v.unit is not None})
        if units:
            root.insert(list(root).index(cs) + 1, _unit_definitions(units))

        variables = root.find("ModelVariables")
        for sv, v in zip(list(variables), cls._SPEC):
            assert sv.get("name") == v.name
            typed = sv[0]
            typed.attrib.clear()
            if v.unit is not None:
                typed.set("unit", v.unit)
            if v.display_unit is not None:
                typed.set("displayUnit", v.display_unit)
            for key in ("min", "max", "nominal"):
                value = getattr(v, key)
                if value is not None:
                    typed.set(key, _fmt(value) if v.type == REAL else str(int(value)))
            if v.needs_start:
                typed.set("start", _xml_value(v.type, v.start))

        old = root.find("ModelStructure")
        structure = Element("ModelStructure")
        outputs = [(i, v) for i, v in enumerate(cls._SPEC) if v.causality == "output"]
        if outputs:
            node = SubElement(structure, "Outputs")
            for i, v in outputs:
                SubElement(node, "Unknown", self._unknown_attrs(i, v.depends_on))
            initial = [(i, v) for i, v in outputs if v.initial in ("approx", "calculated")]
            if initial:
                node = SubElement(structure, "InitialUnknowns")
                for i, v in initial:
                    SubElement(node, "Unknown", self._unknown_attrs(i, v.init_depends_on))
        root.insert(list(root).index(old), structure)
        root.remove(old)
        return root

    # FMI 3.0's modelDescription: the same model, units, log categories and default experiment
    # as FMI 2.0's, the variables with their FMI 3.0 kinds (`Var.kind`), the Enumerations'
    # items as TypeDefinitions, the independent variable time, dependencies by value reference
    _FMI3_CAPABILITIES = {
        "needsExecutionTool": "needsExecutionTool",
        "canBeInstantiatedOnlyOncePerProcess": "canBeInstantiatedOnlyOncePerProcess",
        "canGetAndSetFMUstate": "canGetAndSetFMUState",
        "canSerializeFMUstate": "canSerializeFMUState",
        "canHandleVariableCommunicationStepSize": "canHandleVariableCommunicationStepSize",
    }

    def _fmi3_xml(self, fmi2: Element) -> Element:
        cls = type(self)
        attrs = {k: v for k, v in fmi2.attrib.items()
                 if k not in ("fmiVersion", "guid", "numberOfEventIndicators", "variableNamingConvention")}
        root = Element("fmiModelDescription", {"fmiVersion": "3.0", **attrs,
                                               "instantiationToken": fmi2.get("guid"),
                                               "variableNamingConvention": "flat"})
        cs2 = fmi2.find("CoSimulation")
        cs = SubElement(root, "CoSimulation", {"modelIdentifier": cs2.get("modelIdentifier")})
        for key2, key3 in self._FMI3_CAPABILITIES.items():
            if cs2.get(key2) is not None:
                cs.set(key3, cs2.get(key2))
        cs.set("maxOutputDerivativeOrder", "0")
        cs.set("hasEventMode", "false")
        cs.set("providesIntermediateUpdate", "false")
        # the independent variable time has the unit s
        root.append(_unit_definitions(sorted({v.unit for v in cls._SPEC if v.unit is not None} | {"s"})))
        enums = [(i, v) for i, v in enumerate(cls._SPEC) if cls._KIND[i] == ENUMERATION]
        if enums:
            td = SubElement(root, "TypeDefinitions")
            for _i, v in enums:
                et = SubElement(td, "EnumerationType", {"name": self._enum_type(v)})
                for n, choice in enumerate(v.choices, start=1):
                    SubElement(et, "Item", {"name": choice, "value": str(n)})
        categories = SubElement(root, "LogCategories")
        for status in ("Warning", "Discard", "Error", "Fatal"):
            SubElement(categories, "Category", {"name": f"logStatus{status}",
                                                "description": f"Log messages with fmi3{status} status."})
        SubElement(categories, "Category", {"name": "logAll", "description": "Log all messages."})
        node = fmi2.find("DefaultExperiment")
        if node is not None:
            root.append(node)
        variables = SubElement(root, "ModelVariables")
        SubElement(variables, "Float64", {"name": "time", "valueReference": str(cls._TIME_VR),
                                          "causality": "independent", "variability": "continuous",
                                          "unit": "s", "description": "simulation time"})
        for i, v in enumerate(cls._SPEC):
            kind = cls._KIND[i]
            variability = v.variability
            if kind != REAL and variability == "continuous":
                variability = "discrete"              # only a Float64 changes continuously
            a = {"name": v.name, "valueReference": str(i), "description": v.description,
                 "causality": v.causality, "variability": variability}
            if v.initial is not None and v.causality != "parameter":
                a["initial"] = v.initial
            if kind == ENUMERATION:
                a["declaredType"] = self._enum_type(v)
            if v.unit is not None and kind == REAL:
                a["unit"] = v.unit
                if v.display_unit is not None:
                    a["displayUnit"] = v.display_unit
            if kind in (REAL, INTEGER):
                for key in ("min", "max", "nominal"):
                    value = getattr(v, key)
                    if value is not None and (kind == REAL or key != "nominal"):
                        a[key] = _fmt(value) if kind == REAL else str(int(value))
            start = None
            if v.needs_start:
                value = cls._CONVERT[i][0](v.start) if i in cls._CONVERT else v.start
                start = _xml_value(BOOLEAN if kind == BOOLEAN else (REAL if kind == REAL else STRING), value)
            if kind == STRING:
                node = SubElement(variables, "String", a)
                if start is not None:
                    SubElement(node, "Start", {"value": start})
            else:
                if start is not None:
                    a["start"] = start
                SubElement(variables, {REAL: "Float64", INTEGER: "Int32", BOOLEAN: "Boolean",
                                       ENUMERATION: "Enumeration"}[kind], a)
        structure = SubElement(root, "ModelStructure")
        outputs = [(i, v) for i, v in enumerate(cls._SPEC) if v.causality == "output"]
        for i, v in outputs:
            SubElement(structure, "Output", self._unknown3(i, v.depends_on))
        for i, v in outputs:
            if v.initial in ("approx", "calculated"):
                SubElement(structure, "InitialUnknown", self._unknown3(i, v.init_depends_on))
        return root

    def _enum_type(self, v: Var) -> str:
        return f"{type(self).MODEL_IDENTIFIER}.{v.name}"

    def _unknown3(self, i: int, deps) -> dict:
        attrs = {"valueReference": str(i)}
        if deps is not None:
            attrs["dependencies"] = " ".join(str(j) for j in sorted(self._VR[d] for d in deps))
        return attrs

    def _unknown_attrs(self, i: int, deps) -> dict:
        attrs = {"index": str(i + 1)}
        if deps is not None:
            attrs["dependencies"] = " ".join(str(j + 1) for j in sorted(self._VR[d] for d in deps))
        return attrs


# ====================================================================================
# ComponentAdapter: an FMU slave over a `models.components.Component`
# ====================================================================================

_FMI_KEYS = frozenset({"depends_on", "init_depends_on", "lazy", "exact", "variability", "nominal", "fmi3_type"})


def component_variables(component_cls, fmi: Optional[dict] = None) -> tuple[Var, ...]:
    """The FMI variables of a component class: its VARIABLES (name, causality, type, start,
    unit, display unit, range, variability, description) in its order, plus the FMI-only
    metadata ``fmi`` = {name: {key: value}} with the keys

    * ``depends_on``: inputs an output depends on within a step (default: () for outputs
      that the adapter updates only in doStep/initialization, None = all inputs for lazy ones);
    * ``init_depends_on``: knowns an output depends on in Initialization Mode (default None:
      all knowns);
    * ``lazy``: the output is computed by the component's ``derived()`` only when read;
    * ``exact``: the output's initial value is the component's start value (initial="exact");
      by default outputs are initial="calculated" (computed by the component's initialize);
    * ``variability``, ``nominal``: override or add these attributes;
    * ``fmi3_type``: the type FMI 3.0 shows (see `Var.kind`).
    """
    fmi = fmi or {}
    comp_vars = tuple(component_cls.VARIABLES)
    names = {v.name for v in comp_vars}
    unknown = sorted(set(fmi) - names)
    if unknown:
        raise ValueError(f"{component_cls.__name__}: FMI metadata for unknown variables {unknown}")
    out = []
    for cv in comp_vars:
        meta = dict(fmi.get(cv.name, {}))
        bad = sorted(set(meta) - _FMI_KEYS)
        if bad:
            raise ValueError(f"{component_cls.__name__}.{cv.name}: unknown FMI metadata {bad}")
        is_out = cv.causality == "output"
        lazy = bool(meta.get("lazy", False))
        start = cv.start if (not is_out or meta.get("exact", False)) else None
        kind = cv.type
        num = (lambda x: None if x is None else float(x)) if kind == REAL else \
              (lambda x: None if x is None else int(x))
        if start is not None and kind == REAL and not isinstance(start, bool):
            start = float(start)
        out.append(Var(
            cv.name, kind, cv.causality, meta.get("variability", cv.effective_variability),
            cv.description, start=start,
            unit=(cv.unit or "1") if kind == REAL else None,
            display_unit=cv.display_unit if kind == REAL else None,
            min=num(cv.min) if kind in (REAL, INTEGER) else None,
            max=num(cv.max) if kind in (REAL, INTEGER) else None,
            nominal=meta.get("nominal"),
            depends_on=meta.get("depends_on", (None if lazy else ()) if is_out else None),
            init_depends_on=meta.get("init_depends_on"),
            lazy=lazy, choices=getattr(cv, "choices", None), fmi3_type=meta.get("fmi3_type")))
    return tuple(out)


def import_package(package: str, modules, slave_file: Optional[str] = None) -> dict:
    """Import the modules `modules` of `package` now (with what they import) and return every
    module of the package then loaded, by short name.

    The FMUs of one build share their package (fmus/build.py): the first of them imported in
    a process loads it from its own extraction folder, and that folder may be gone when the
    next one needs a module the package has not loaded yet. So every FMU adds its own copy of
    the package's folder (beside its slave module, `slave_file`) to the package's search path:
    the copies are identical (the package's name is a digest of its content).

    An FMU's bundled code must be imported while its extraction folder exists: hosts
    delete the folder after use (fmpy's simulate_fmu does), while the modules stay in
    sys.modules for the next instance; a module imported lazily later would not be found.
    So `modules` lists every module the FMU uses, also those its code imports inside
    functions, and nothing more: what an FMU imports is what its host's Python must have
    (the wind model needs numpy, the plant and the controller only the standard library).
    Importing again is a lookup in sys.modules: pythonfmu 0.7 executes the slave script again
    at every fmi2Instantiate, possibly after the folder the package was imported from is gone.
    """
    import importlib
    import os

    loaded = sys.modules.get(package)
    if loaded is not None and slave_file:
        mine = os.path.join(os.path.dirname(os.path.abspath(slave_file)), package)
        if os.path.isdir(mine) and mine not in loaded.__path__:
            loaded.__path__.append(mine)
    importlib.import_module(package)
    for name in modules:
        importlib.import_module(f"{package}.{name}")
    prefix = package + "."
    return {name[len(prefix):]: m for name, m in list(sys.modules.items())
            if name.startswith(prefix) and "." not in name[len(prefix):]}


def _tuple_getter(names):
    """A function dict -> tuple of the values of `names` (operator.itemgetter, always a tuple)."""
    from operator import itemgetter

    if len(names) == 1:
        name = names[0]
        return lambda d: (d[name],)
    return itemgetter(*names)


class ComponentAdapter(AdapterBase):
    """An FMU over a component of `models.components`: no model logic of its own.

    The subclass sets ``COMPONENT`` (the component class; its MODEL_NAME is the model
    identifier and must be the subclass's name), ``FMI`` (FMI-only metadata, see
    `component_variables`) and optionally ``RESOURCE_DEFAULTS`` = {String parameter:
    file in the FMU's resources used when the parameter is left empty}.

    Data flow. There is one value store, the adapter's dict (what FMI get/set read and
    write, what the FMU state snapshots), and the component is built on it: the component's
    ``values`` is that same dict, so nothing is copied between the two.

    * initialization: a component is made on the store (`Component(values=store)`), every
      parameter and input is validated by its ``set`` (types, a String's choices), then
      `initialize(t0)` writes its outputs into the store;
    * stepping: a set writes the store, `do_step` is the component's and writes its outputs
      there;
    * lazy outputs: the component's ``derived()`` when one of them is read after a change;
    * FMU state: the component's own ``get_state()`` (JSON-able, whatever internal state it
      has: integrator state, turbulence generator, guidance) without its ``values``, which
      the variables carry; restored in place when the snapshot's fixed parameters are the
      ones the component was initialized with, otherwise into a component initialized with
      them on a scratch copy, which then moves onto the store; a component that refuses the
      state (its set_state validates) is rolled back.
    """

    COMPONENT: ClassVar[Any] = None
    FMI: ClassVar[dict] = {}
    RESOURCE_DEFAULTS: ClassVar[dict] = {}

    _PARAMETERS: ClassVar[tuple]
    _INPUT_STARTS: ClassVar[dict]
    _LAZY_NAMES: ClassVar[tuple]
    _FIXED_NAMES: ClassVar[tuple]

    def __init_subclass__(cls, **kwargs):
        comp = cls.__dict__.get("COMPONENT")
        if comp is not None:
            if cls.__name__ != comp.MODEL_NAME:
                raise ValueError(f"{cls.__name__}: the slave class must be named like the component's "
                                 f"MODEL_NAME {comp.MODEL_NAME!r} (the FMU's model identifier)")
            cls.VARIABLES = component_variables(comp, cls.__dict__.get("FMI", {}))
            cls.MODEL_IDENTIFIER = comp.MODEL_NAME
        super().__init_subclass__(**kwargs)
        if comp is None:
            return
        spec = cls._SPEC
        for name in cls.RESOURCE_DEFAULTS:
            v = spec[cls._VR[name]] if name in cls._VR else None
            if v is None or v.type != STRING or v.causality != "parameter":
                raise ValueError(f"{cls.__name__}: RESOURCE_DEFAULTS names {name!r}, not a String parameter")
        cls._PARAMETERS = tuple(v.name for v in spec if v.causality == "parameter")
        cls._INPUT_STARTS = {v.name: v.start for v in spec if v.causality == "input"}
        cls._LAZY_NAMES = tuple(v.name for v in spec if v.lazy)
        cls._FIXED_NAMES = tuple(v.name for v in spec if v.causality == "parameter" and v.variability == "fixed")
        if cls._LAZY_NAMES and not callable(getattr(comp, "derived", None)):
            raise ValueError(f"{cls.__name__}: lazy outputs need {comp.__name__}.derived()")

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.comp = None            # the component (on the store), once initialized
        self._comp_key = None       # the fixed parameters it was initialized with

    # ---- helpers --------------------------------------------------------------------
    def _key(self, values: dict) -> tuple:
        return tuple(values[n] for n in self._FIXED_NAMES)

    def resource_path(self, name: str) -> str:
        """Absolute path of a file in this instance's resources folder (raises if missing)."""
        import os
        import urllib.parse

        res = self.resources or ""
        if res.startswith("file:"):
            res = urllib.parse.unquote(urllib.parse.urlparse(res).path)
        elif not os.path.isdir(res) and "%" in res:
            res = urllib.parse.unquote(res)
        path = os.path.join(res, name)
        if not os.path.isfile(path):
            raise StepRejected(f"the FMU resource {path!r} is missing")
        return path

    def _new_component(self, values: dict, inputs: bool = True):
        """A component on the store `values`, its parameters (and inputs) validated there."""
        comp = self.COMPONENT(values)
        comp.default_files = {name: self.resource_path(file) for name, file in self.RESOURCE_DEFAULTS.items()
                              if not values[name].strip()}
        for name in self._PARAMETERS + (tuple(self._INPUT_STARTS) if inputs else ()):
            comp.set(name, values[name])
        return comp

    # ---- AdapterBase hooks --------------------------------------------------------------
    def initialize(self) -> None:
        store = self._store
        comp = self._new_component(store)
        comp.initialize(self.time)
        self.comp, self._comp_key = comp, self._key(store)

    def step(self, t: float, h: float) -> None:
        comp = self.comp
        if comp is None:
            raise StepRejected("the component is not initialized")
        comp.do_step(t, h)

    def update_lazy(self) -> None:
        store = self._store
        if self.comp is None or not self.comp.initialized:
            for name in self._LAZY_NAMES:
                store[name] = math.nan
            return
        d = self.comp.derived()
        for name in self._LAZY_NAMES:
            store[name] = d[name]

    # ---- FMU state ----------------------------------------------------------------------
    def internal_state(self) -> dict:
        if self.comp is None:
            return {"component": None}
        s = dict(self.comp.get_state())
        s.pop("values", None)
        # a deep copy in plain JSON types (fails here, not at serialization, if it is not JSON-able)
        return {"component": json.loads(json.dumps(s, allow_nan=True))}

    @classmethod
    def validate_internal(cls, internal) -> dict:
        if not isinstance(internal, dict) or set(internal) != {"component"}:
            raise ValueError("internal state must be {'component': ...}")
        c = internal["component"]
        if c is None:
            return {"component": None}
        if not isinstance(c, dict) or c.get("model") != cls.COMPONENT.MODEL_NAME or "values" in c:
            raise ValueError(f"the component state is not a {cls.COMPONENT.MODEL_NAME} state")
        return {"component": c}

    def restore_internal(self, internal, values) -> None:
        c = internal["component"]
        if c is None:
            self.comp, self._comp_key = None, None
            return
        full = json.loads(json.dumps(c, allow_nan=True))        # never alias the snapshot
        full["values"] = dict(zip(self._NAMES, values))
        key = self._key(full["values"])
        comp = self.comp
        if comp is not None and key == self._comp_key:
            backup = comp.get_state()
            try:
                comp.set_state(full)
            except Exception as exc:  # noqa: BLE001 - the component validates; roll back
                comp.set_state(backup)
                raise StateRejected(_describe(exc)) from None
            return
        # another configuration (or none yet): a component initialized with the snapshot's
        # parameters on a scratch store (inputs at their start values: they only shape the
        # state it replaces); it moves onto the store once it took the state
        try:
            scratch = dict(full["values"])
            scratch.update(self._INPUT_STARTS)
            fresh = self._new_component(scratch, inputs=False)
            fresh.initialize(float(c.get("time", 0.0)) if isinstance(c.get("time"), (int, float))
                             else 0.0)
            fresh.set_state(full)
        except Exception as exc:  # noqa: BLE001
            raise StateRejected(f"cannot rebuild the component for this state: {_describe(exc)}") from None
        fresh.use_store(self._store)
        self.comp, self._comp_key = fresh, key


def _unit_definitions(units) -> Element:
    """<UnitDefinitions> of the named units (UNIT_DEFINITIONS): base units and display units."""
    ud = Element("UnitDefinitions")
    for name in units:
        base, displays = UNIT_DEFINITIONS[name]
        u = SubElement(ud, "Unit", {"name": name})
        if base:
            SubElement(u, "BaseUnit", {k: str(e) for k, e in base.items()})
        for dname, factor, offset in displays:
            attrs = {"name": dname, "factor": _fmt(factor)}
            if offset:
                attrs["offset"] = _fmt(offset)
            SubElement(u, "DisplayUnit", attrs)
    return ud


def _initial_value(v: Var):
    if v.start is not None:
        return v.start
    return _placeholder(v.type)


def _placeholder(kind: str):
    return {REAL: math.nan, INTEGER: 0, BOOLEAN: False, STRING: "", ENUMERATION: 0}[kind]


def _same(x):
    return x


def _conversions(v: Var):
    """(value -> what the host gets, what the host sets -> value) of a variable whose FMI 3.0
    kind is not its own type: a Real flag as a Boolean, a Real count as an Int32 (outputs), a
    String's choices as an Enumeration whose items are numbered from 1 in the order of the
    choices (matched as the component matches them: case-insensitive, stripped)."""
    kind = v.kind
    if kind == BOOLEAN:
        return (lambda x: bool(x)), None
    if kind == INTEGER:
        return (lambda x: int(x)), None
    choices = tuple(v.choices)
    index = {c.strip().lower(): i + 1 for i, c in enumerate(choices)}

    def item(text):
        try:
            return index[str(text).strip().lower()]
        except KeyError:
            raise ValueError(f"not one of {', '.join(choices)}") from None

    def choice(number):
        if isinstance(number, bool) or not isinstance(number, int) or not 1 <= number <= len(choices):
            raise ValueError(f"expected an item 1..{len(choices)} of "
                             + ", ".join(f"{i + 1} = {c}" for i, c in enumerate(choices)))
        return choices[number - 1]

    return item, choice


def _coerce(kind: str, value):
    if kind == REAL:
        return float(value)
    if kind == INTEGER:
        if isinstance(value, float) and not value.is_integer():
            raise ValueError("not an integer")
        out = int(value)
        if not INT32_MIN <= out <= INT32_MAX:
            raise OverflowError("outside int32")
        return out
    if kind == BOOLEAN:
        return bool(value)
    if not isinstance(value, str):
        raise TypeError("not a string")
    return value


def _xml_value(kind: str, value) -> str:
    if kind == REAL:
        return _fmt(value)
    if kind == BOOLEAN:
        return "true" if value else "false"
    return str(value)


def _describe(exc: BaseException) -> str:
    """The message of an expected error; type and innermost frame of an unexpected one."""
    if isinstance(exc, (StepRejected, ValueError, ArithmeticError)):
        return str(exc) or type(exc).__name__
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" (at {frames[-1].filename.rsplit('/', 1)[-1]}:{frames[-1].lineno})" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"
