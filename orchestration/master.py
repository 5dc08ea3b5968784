"""The co-simulation master: fixed communication step, Gauss-Seidel or Jacobi coupling.

It runs a `runspec.RunSpec` (and nothing else) in stages, each a method of `CoSimulation`
(`run` calls them in turn):

1. load: the FMUs (built into the per-version cache if missing) and their model descriptions,
   every file the run reads checked (vehicle files and wind tables by the models' own
   loaders) and hashed (SHA-256): the run's provenance;
2. instantiate: a unit per instance, `fmu` (an FMU through fmpy's FMU2Slave; one batched
   fmi2SetReal of the unit's connected inputs and one batched fmi2GetReal of its outputs per
   step, straight through ctypes handles built once) or `direct` (the same components,
   `models.components`, stepped in Python without FMI: the reference for co-simulation error
   and FMU overhead); which model core (compiled or plain Python) each unit runs;
3. initialize: setupExperiment -> enterInitializationMode -> parameters and start values ->
   exitInitializationMode, unit by unit in the system's order, each seeing the initial
   outputs of the units before it; the first row recorded;
4. step: the loop (t = t0 + k h from an integer counter, so time never drifts), recording a
   row every output interval into a buffer allocated once (`Recorder`);
5. finish: terminate and free every unit; the `Result`, with the touchdown interpolated in
   the last step when the stop condition ended the run.

Every FMI status is checked; a failing unit ends the run with a `CoSimError` naming the
instance, the time and the reason (with the errors and warnings the FMU logged), and the rows
recorded so far stay available (`CoSimError.partial`).
"""

from __future__ import annotations

import atexit
import json
import math
import os
import platform
import shutil
import sys
import threading
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .files import PACKAGE_ROOT, ensure_fmus, is_file, package_version, sha256_file, source_hash
from ..models.components import tuple_getter
from .runspec import Problem, RunSpec, RunSpecError, component_classes, schedule_at, schedule_value

# The largest communication step for which the sampled-data study of the default controller and
# vehicle (orchestration/linear.py, `Analysis.largest_h`; README, Linear analysis) keeps both
# loops within 10 % of their design, by coupling [s]. A closed-loop run above it is warned of.
STEP_LIMIT = {"gauss-seidel": 0.066, "jacobi": 0.050}
# orchestration.fmi_calls (the per-step FMI calls from C) where it is compiled and current, else
# None: the ctypes calls (resolved once, on first use)
_FMI_CALLS: list = []


def fmi_calls():
    """The compiled per-step FMI calls (orchestration/fmi_calls.pyx), or None where they are not
    compiled or older than their source: the units then call through ctypes, to the same effect."""
    if not _FMI_CALLS:
        from ..models import compiled
        try:
            from . import fmi_calls as mod
        except ImportError:
            mod = None
        source = Path(__file__).with_name("fmi_calls.pyx")
        if mod is not None and not compiled.is_current(source):
            mod = None
        _FMI_CALLS.append(mod)
    return _FMI_CALLS[0]


def _address(ctypes, function) -> int:
    return ctypes.cast(function, ctypes.c_void_p).value


_FMI_STATUS = {0: "fmi2OK", 1: "fmi2Warning", 2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}


class CoSimError(RuntimeError):
    """A co-simulation failed; `partial` holds the result recorded up to the failure."""

    def __init__(self, message: str, instance: str | None = None, time: float | None = None,
                 partial: "Result | None" = None):
        super().__init__(message)
        self.instance = instance
        self.time = time
        self.partial = partial


# ----- units ---------------------------------------------------------------------------------

class DirectUnit:
    """A component stepped directly in Python."""

    def __init__(self, instance: str, model: str):
        self.instance = instance
        self.model = model
        self.comp = component_classes()[model]()
        self.inputs: list[str] = []
        self.outputs: list[str] = []

    def instantiate(self):
        pass

    def core(self) -> str:
        from ..models import dynamics
        return "compiled" if dynamics.COMPILED else "plain"

    def bind(self, inputs, outputs):
        self.inputs, self.outputs = list(inputs), list(outputs)
        self.get_outputs = self.comp.output_reader(self.outputs)

    def queue_start(self, name, value):
        self.comp.set(name, value)

    def initialize(self, t0, t_stop):
        self.comp.initialize(t0)

    def set_inputs(self, values):
        self.comp.values.update(zip(self.inputs, values))

    def set_input(self, name, value):
        self.comp.values[name] = value

    def do_step(self, t, h):
        self.comp.do_step(t, h)

    def get_outputs(self):
        get = self.comp.get
        return [get(n) for n in self.outputs]

    def bind_fast(self, names):
        self.get_fast = self.comp.output_reader(list(names))

    def get_state(self):
        return self.comp.get_state()

    def set_state(self, s):
        self.comp.set_state(s)

    def messages(self):
        return []

    def problems(self):
        return []

    def terminate(self):
        pass


class FMUUnit:
    """An FMU instance through fmpy's FMU2Slave, with batched value references."""

    _extracted: dict[tuple, str] = {}   # (FMU path, SHA-256) -> unzip dir, per process
    # (unzip dir, model) -> fmpy objects whose instance is freed: a run takes one and
    # instantiates it afresh, where a new one would cost fmpy milliseconds to look up the
    # library's FMI functions, on every run of a campaign worker. No library is unloaded while
    # the process runs Python (the README's FMU section: pythonfmu's binary must not be)
    _idle: dict[tuple, list] = {}
    _idle_lock = threading.Lock()
    IDLE_MAX = 8                        # freed objects kept per FMU

    def __init__(self, instance: str, model: str, fmu_path: Path, md, digest: str):
        from fmpy import extract

        self.instance, self.model, self.path = instance, model, str(fmu_path)
        key = (self.path, digest)            # a rebuilt FMU at the same path is extracted anew
        if key not in FMUUnit._extracted:
            FMUUnit._extracted[key] = extract(self.path)
            if len(FMUUnit._extracted) == 1:
                atexit.register(FMUUnit._cleanup)
        self.unzipdir = FMUUnit._extracted[key]
        self.md = md
        self.vars = {v.name: v for v in md.modelVariables}
        self._log: list[tuple[int, str, str]] = []       # (status, category, message)
        self.fmu = None
        self.live = False

    def instantiate(self):
        import ctypes

        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2Real, fmi2ValueReference
        from fmpy.fmi2 import calloc, free  # noqa: F401  (fmpy's allocators)

        def logger(component, instanceName, status, category, message):
            text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
            cat = category.decode("utf-8", "replace") if isinstance(category, bytes) else str(category)
            self._log.append((int(status), cat, text))

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb          # keep the ctypes callbacks alive
        self.fmu = fmu = self._take_idle() or FMU2Slave(guid=self.md.guid, unzipDirectory=self.unzipdir,
                                                        modelIdentifier=self.model, instanceName=self.instance)
        fmu.instantiate(callbacks=cb, loggingOn=True)
        self.live = True
        self._ct = (ctypes, fmi2Real, fmi2ValueReference)
        # The stepping calls go straight to the FMU's functions, bypassing fmpy's wrappers
        # (~1 us a call, ~10 calls a step), through a second handle on the library fmpy
        # loaded (no dlopen). fmi2SetReal/fmi2GetReal have no argtypes: their arguments are
        # ctypes objects built once in `bind` (per-call conversion is ~1 us of ~3 us).
        # Every status is checked here as fmpy would.
        lib = ctypes.CDLL(self.fmu.dll._name, handle=self.fmu.dll._handle)
        self._comp = ctypes.c_void_p(self.fmu.component)
        self._set_real, self._get_real, self._do_step = lib.fmi2SetReal, lib.fmi2GetReal, lib.fmi2DoStep
        self._set_real.restype = self._get_real.restype = self._do_step.restype = ctypes.c_int
        self._do_step.argtypes = (ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)

    def core(self) -> str:
        """Which model core the FMU's own bundled package runs in this process: "compiled",
        "plain" (Python), "not used" (the FMU does not load the core) or "unknown"."""
        try:
            info = json.loads((Path(self.unzipdir) / "resources" / "build_info.json").read_text())
            package = info["package"]
        except (OSError, ValueError, KeyError, TypeError):
            return "unknown"
        mod = sys.modules.get(f"{package}.dynamics")
        if mod is None:
            return "not used"
        return "compiled" if getattr(mod, "COMPILED", False) else "plain"

    def _take_idle(self):
        """An idle fmpy object of this FMU (`_idle`), named for this instance, or None."""
        with FMUUnit._idle_lock:
            idle = FMUUnit._idle.get((self.unzipdir, self.model))
            fmu = idle.pop() if idle else None
        if fmu is not None:
            fmu.instanceName = self.instance
        return fmu

    @staticmethod
    def _free(fmu) -> None:
        fmu.fmi2FreeInstance(fmu.component)

    def _check(self, fname, status):
        if status > 1:    # fmi2Warning
            raise CoSimError(f"{fname} returned {_FMI_STATUS.get(status, status)}", self.instance)

    @staticmethod
    def _cleanup():
        """Remove the folders this process extracted FMUs into (and the idle objects of their
        FMUs, whose libraries stay loaded)."""
        with FMUUnit._idle_lock:
            FMUUnit._idle.clear()
        for d in FMUUnit._extracted.values():
            shutil.rmtree(d, ignore_errors=True)
        FMUUnit._extracted.clear()

    def _vr(self, name):
        v = self.vars.get(name)
        if v is None:
            raise CoSimError(f"{self.instance} ({self.model}): the FMU {self.path} has no variable {name!r}",
                             self.instance)
        return v

    def bind(self, inputs, outputs):
        ctypes, fmi2Real, fmi2ValueReference = self._ct
        self.inputs, self.outputs = list(inputs), list(outputs)
        self._in_vr = (fmi2ValueReference * len(inputs))(*[self._vr(n).valueReference for n in inputs])
        self._in_buf = (fmi2Real * len(inputs))()
        self._out_vr = (fmi2ValueReference * len(outputs))(*[self._vr(n).valueReference for n in outputs])
        self._out_buf = (fmi2Real * len(outputs))()
        self._c_n_in, self._c_n_out = ctypes.c_size_t(len(inputs)), ctypes.c_size_t(len(outputs))
        calls = fmi_calls()
        if calls is not None:
            # the same calls from C: they take the place of the ctypes methods below
            c = self._calls = calls.FmiCalls(2, self._comp.value, _address(ctypes, self._set_real),
                                             _address(ctypes, self._get_real), _address(ctypes, self._do_step),
                                             list(self._in_vr), list(self._out_vr), self._check)
            self.set_inputs, self.do_step, self.get_outputs = c.set_inputs, c.do_step, c.get_outputs

    def bind_fast(self, names):
        ctypes, fmi2Real, fmi2ValueReference = self._ct
        self._fast_vr = (fmi2ValueReference * len(names))(*[self._vr(n).valueReference for n in names])
        self._fast_buf = (fmi2Real * len(names))()
        self._c_n_fast = ctypes.c_size_t(len(names))
        if getattr(self, "_calls", None) is not None:
            self._calls.bind_fast(list(self._fast_vr))
            self.get_fast = self._calls.get_fast

    def get_fast(self):
        status = self._get_real(self._comp, self._fast_vr, self._c_n_fast, self._fast_buf)
        if status > 1:
            self._check("fmi2GetReal", status)
        return self._fast_buf[:]

    def _set(self, name, value):
        v = self._vr(name)
        vr = [v.valueReference]
        if v.type == "Real":
            self.fmu.setReal(vr, [float(value)])
        elif v.type == "Integer" or v.type == "Enumeration":
            self.fmu.setInteger(vr, [int(value)])
        elif v.type == "Boolean":
            self.fmu.setBoolean(vr, [bool(value)])
        else:
            self.fmu.setString(vr, [str(value)])

    def queue_start(self, name, value):
        self._pending = getattr(self, "_pending", []) + [(name, value)]

    def initialize(self, t0, t_stop):
        self.fmu.setupExperiment(startTime=t0, stopTime=t_stop)
        self.fmu.enterInitializationMode()
        for name, value in getattr(self, "_pending", []):
            self._set(name, value)
        self._pending = []
        self.fmu.exitInitializationMode()

    def set_inputs(self, values):
        buf = self._in_buf
        buf[:] = values
        status = self._set_real(self._comp, self._in_vr, self._c_n_in, buf)
        if status > 1:
            self._check("fmi2SetReal", status)

    def set_input(self, name, value):
        self._set(name, value)

    def do_step(self, t, h):
        status = self._do_step(self._comp, t, h, 1)
        if status > 1:
            self._check("fmi2DoStep", status)

    def get_outputs(self):
        status = self._get_real(self._comp, self._out_vr, self._c_n_out, self._out_buf)
        if status > 1:
            self._check("fmi2GetReal", status)
        return self._out_buf[:]

    def get_state(self):
        return self.fmu.getFMUState()

    def set_state(self, s):
        self.fmu.setFMUState(s)

    def messages(self):
        """Everything the FMU logged, "[category] message"."""
        return [f"[{cat}] {text}" for _status, cat, text in self._log]

    def problems(self):
        """The errors and warnings the FMU logged (not its information messages)."""
        kinds = ("warning", "discard", "error", "fatal")
        return [f"[{cat}] {text}" for status, cat, text in self._log
                if status >= 1 or any(k in cat.lower() for k in kinds)]

    def terminate(self):
        """fmi2Terminate and fmi2FreeInstance; the fmpy object is kept for the process's next
        instance of this FMU (`_idle`) unless terminating failed."""
        if not self.live:
            return
        self.live = False
        fmu = self.fmu
        ok = False
        try:
            fmu.terminate()
            ok = True
        finally:
            self._free(fmu)
            fmu.component = None
            with FMUUnit._idle_lock:
                idle = FMUUnit._idle.setdefault((self.unzipdir, self.model), [])
                if ok and len(idle) < FMUUnit.IDLE_MAX:
                    idle.append(fmu)


# ----- results --------------------------------------------------------------------------------

@dataclass
class Result:
    columns: list[str]            # "instance.variable"
    time: np.ndarray
    data: np.ndarray              # (n_rows, n_columns)
    stop_reason: str = "stop time"
    wall_time_s: float = 0.0      # the stepping loop only
    touchdown: dict | None = None
    messages: dict = field(default_factory=dict)
    provenance: dict = field(default_factory=dict)   # version, files read with SHA-256, FMU GUIDs, core

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    @property
    def final_time(self) -> float:
        return float(self.time[-1]) if len(self.time) else 0.0

    def write_csv(self, path: Path):
        header = ",".join(["time"] + self.columns)
        table = np.column_stack([self.time, self.data]) if len(self.time) else np.empty((0, 1 + len(self.columns)))
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.10g")


class Recorder:
    """The result's rows, in a buffer allocated once for every output instant of the run (its
    size is bounded by the run specification's memory rule)."""

    def __init__(self, columns: list[str], n_rows: int):
        self.columns = columns
        self.rows = np.empty((n_rows, len(columns)))
        self.times = np.empty(n_rows)
        self.n = 0

    def result(self, **kw) -> Result:
        return Result(self.columns, self.times[:self.n].copy(), self.rows[:self.n].copy(), **kw)


# ----- the step warning -----------------------------------------------------------------------

_WARNED: set = set()


def _closed_loop(spec: RunSpec) -> bool:
    """Whether an NDI controller of the system feeds another unit in a closed-loop mode."""
    system = spec.system
    for inst, model in system.components.items():
        if model != "NDIController" or not any(src.split(".", 1)[0] == inst for src, _ in system.connections):
            continue
        modes = {spec.value(f"{inst}.mode")} | {v for _t, v in spec.schedules.get(f"{inst}.mode", ())}
        if any(m != 0 for m in modes):
            return True
    return False


def warn_step(spec: RunSpec) -> str | None:
    """Warn on stderr (one line, once per process) when a closed-loop run steps above the
    sampled-data study's limit; returns the warning, if any."""
    limit = STEP_LIMIT.get(spec.coupling)
    if limit is None or not spec.step > limit or not _closed_loop(spec):
        return None
    text = (f"warning: communication step {spec.step:g} s is above {limit:g} s, the largest step with which "
            f"the sampled-data study (README, Linear analysis) keeps the closed loop within 10 % of its design "
            f"under {spec.coupling} coupling")
    if (spec.step, spec.coupling) not in _WARNED:
        _WARNED.add((spec.step, spec.coupling))
        print(f"parafoil-cosim: {text}", file=sys.stderr)
    return text


# ----- the co-simulation ----------------------------------------------------------------------------

def _check_file(spec: RunSpec, key: str, path: str, what: str):
    """A file a component will read, checked by the models' own loader; RunSpecError naming key."""
    where = spec.origins.get(key, f"scenario {spec.name}" if spec.name else "run")

    def refuse(reason):
        raise RunSpecError([Problem(where, key, path, reason)])

    p = Path(path)
    if not is_file(p):
        refuse("is a folder, not a file" if os.path.isdir(path) else "no such file")
    from ..models.errors import ModelInputError, VehicleFileError
    try:
        if what == "wind table":
            from ..models.wind import load_wind_table
            load_wind_table(p)
        elif what == "parawing file":
            from ..models.parawing import load_parawing
            load_parawing(p)
        elif what == "onboard vehicle file":        # a parafoil's or a parawing's, as the controller reads it
            from ..models.components import load_onboard_vehicle
            load_onboard_vehicle(str(p), 0.0, 1.0, 1.0)
        else:
            from ..models.vehicle import load_vehicle
            load_vehicle(p)
    except (ModelInputError, VehicleFileError) as exc:
        refuse(f"not a valid {what}: {exc}")
    except UnicodeDecodeError as exc:
        refuse(f"not a valid {what}: not UTF-8 text (byte {exc.start}: {exc.reason})")
    except OSError as exc:
        refuse(f"cannot be read: {exc.strerror or exc}")


# (path, device, inode, size, mtime in ns) -> (model description, SHA-256): a campaign worker
# flies many runs with the same FMUs, and parsing and hashing them costs tens of ms per run
_FMU_INFO: dict[tuple, tuple] = {}


def _fmu_info(path):
    """(fmpy model description, SHA-256) of an FMU file, read once per process while the file
    is unchanged (the key holds its inode, size and modification time in ns)."""
    from fmpy import read_model_description
    try:
        st = os.stat(path)
    except OSError as exc:
        raise RunSpecError(f"FMU {str(path)!r} cannot be read: {exc}") from None
    key = (str(path), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)
    info = _FMU_INFO.get(key)
    if info is None:
        try:
            md = read_model_description(str(path))
        except Exception as exc:  # noqa: BLE001 - fmpy raises what the zip or XML parser raise
            raise RunSpecError(f"FMU {str(path)!r} cannot be read: {type(exc).__name__}: {exc}") from None
        info = _FMU_INFO[key] = (md, sha256_file(path))
        if len(_FMU_INFO) > 64:                 # rebuilt FMUs: keep the 64 newest entries
            del _FMU_INFO[next(iter(_FMU_INFO))]
    return info


class CoSimulation:
    """One run of a RunSpec, stage by stage: load, instantiate, initialize, step, finish."""

    def __init__(self, spec: RunSpec, *, progress: bool | None = None):
        if not isinstance(spec, RunSpec):
            raise RunSpecError(f"the master runs a RunSpec (runspec.RunSpec); got {type(spec).__name__}")
        if spec.variants:
            raise RunSpecError(f"scenario {spec.name} has {len(spec.variants)} variants: run each of its runs() "
                               f"(one RunSpec per variant)")
        self.spec = spec
        self.progress = progress
        self.units: dict = {}
        self.fmu_paths: dict = {}
        self._md: dict = {}
        self._digests: dict = {}
        self.provenance = {"package": "parafoil-cosim", "version": package_version(),
                           "python": platform.python_version(), "backend": spec.backend,
                           "files": [], "fmus": {}, "model_core": {}}
        self.recorder: Recorder | None = None
        self.stop_reason = "stop time"
        self.wall = 0.0

    # ----- 1. load ---------------------------------------------------------------------------
    def load(self):
        """Locate the FMUs (built if missing), read their model descriptions, check and hash
        every file the run reads."""
        spec = self.spec
        warn_step(spec)
        files = self.provenance["files"]

        def add(what, path, digest=None):
            files.append({"what": what, "path": str(path), "sha256": digest or sha256_file(path)})

        if spec.source and is_file(spec.source):
            add("scenario file", spec.source)
        if spec.system.source and is_file(spec.system.source):
            add("system file", spec.system.source)
        for key, path, what in spec.files_read():
            _check_file(spec, key, path, what)
            add(f"{what} {key}", path)
        if spec.backend == "fmu":
            self.fmu_paths = ensure_fmus(spec.fmus, sorted(set(spec.system.components.values())),
                                         fmi_version=spec.fmi_version)
            for model, path in sorted(self.fmu_paths.items()):
                md, digest = _fmu_info(path)
                if md.coSimulation is None or md.coSimulation.modelIdentifier != model:
                    raise RunSpecError(f"FMU {str(path)!r} is not a co-simulation FMU of model {model!r}")
                if md.fmiVersion != f"{spec.fmi_version}.0":
                    raise RunSpecError(f"FMU {str(path)!r} is an FMI {md.fmiVersion} FMU; the run asks for FMI "
                                       f"{spec.fmi_version}.0 (--fmi-version)")
                self._md[model] = md
                self._digests[model] = digest
                add(f"FMU {model}", path, self._digests[model])
                self.provenance["fmus"][model] = {"path": str(path), "guid": md.guid}
        else:
            add("model package", PACKAGE_ROOT / "models", source_hash(("models",)))

    # ----- 2. instantiate -----------------------------------------------------------------------
    def instantiate(self):
        """A unit per instance, bound to its connected inputs and its outputs."""
        spec, system = self.spec, self.spec.system
        for inst in system.order:
            model = system.components[inst]
            try:
                unit = DirectUnit(inst, model) if spec.backend == "direct" else \
                    _fmu_unit(spec.fmi_version)(inst, model, self.fmu_paths[model], self._md[model],
                                                self._digests[model])
                self.units[inst] = unit
                unit.instantiate()
            except Exception as exc:  # noqa: BLE001 - reported with the unit's name and log
                self.abort()
                raise self._error(exc, inst, spec.start_time, "could not be instantiated", partial=False) from exc
        self.outputs = {inst: system.variables(inst, "output") for inst in system.order}
        self.columns = [f"{inst}.{v}" for inst in system.order for v in self.outputs[inst]]
        self.col_index = {c: i for i, c in enumerate(self.columns)}
        self.fed = system.fed
        self.sched_items = [(inst, var, points) for inst, var, points in
                            ((*ref.split(".", 1), pts) for ref, pts in spec.schedules.items())]
        self.in_src, self.offsets, pos = {}, {}, 0
        try:
            for inst in system.order:
                ins = [v for v in system.variables(inst, "input") if f"{inst}.{v}" in self.fed]
                self.in_src[inst] = [self.col_index[self.fed[f"{inst}.{v}"]] for v in ins]
                self.units[inst].bind(ins, self.outputs[inst])
                self.offsets[inst] = (pos, pos + len(self.outputs[inst]))
                pos += len(self.outputs[inst])
        except CoSimError:
            self.abort()
            raise
        self.provenance["model_core"] = {inst: u.core() for inst, u in self.units.items()}

    # ----- 3. initialize ------------------------------------------------------------------------
    def initialize(self):
        """Parameters and start values, unit by unit in order; the first row recorded."""
        spec, system = self.spec, self.spec.system
        t0 = spec.start_time
        n_cols = len(self.columns)
        self.recorder = rec = Recorder(self.columns + [f"{i}.{v}" for i, v, _ in self.sched_items],
                                       spec.n_steps // spec.every + 2)
        self.latest = latest = [0.0] * n_cols
        initialized = set()
        links = {dst: src for src, dst in list(system.initial_links) + list(spec.initial_links)}
        current = system.order[0]
        try:
            for inst in system.order:
                current = inst
                unit = self.units[inst]
                for name, value in spec.parameters.get(inst, {}).items():
                    unit.queue_start(name, value)
                for inst_s, var_s, points in self.sched_items:
                    if inst_s == inst:
                        unit.queue_start(var_s, schedule_value(points, t0))
                for name in system.variables(inst, "input"):
                    ref = f"{inst}.{name}"
                    src = self.fed.get(ref)
                    if src is not None and src.split(".", 1)[0] in initialized:
                        unit.queue_start(name, latest[self.col_index[src]])
                    elif ref in links:
                        unit.queue_start(name, spec.value(links[ref]))
                unit.initialize(t0, spec.stop_time)
                a, b = self.offsets[inst]
                latest[a:b] = unit.get_outputs()
                initialized.add(inst)
            rec.times[0] = t0
            rec.rows[0, :n_cols] = latest
            for j, (_i, _v, points) in enumerate(self.sched_items):
                rec.rows[0, n_cols + j] = schedule_value(points, t0)
            rec.n = 1
        except Exception as exc:  # noqa: BLE001 - reported with the unit's name
            err = self._error(exc, current, t0, "failed")
            self.abort()
            raise err from exc
        if spec.stop_below:
            var, level = spec.stop_below
            start = latest[self.col_index[var]]
            if start < level:
                self.abort()
                raise RunSpecError([Problem(spec.origins.get("stop_below", f"scenario {spec.name}"), "stop_below",
                                            [var, level], f"{var} starts at {start!r}, already below the level")])

    # ----- 4. step --------------------------------------------------------------------------------
    def step(self):
        """The stepping loop (tuned: one batched set and get per unit per step)."""
        spec, system, units = self.spec, self.spec.system, self.units
        t0, h, n_steps, every = spec.start_time, spec.step, spec.n_steps, spec.every
        columns, col_index, latest = self.columns, self.col_index, self.latest
        sched_items = self.sched_items
        stop_when = spec.stop_below
        stop_idx = col_index[stop_when[0]] if stop_when else None
        stop_level = stop_when[1] if stop_when else None
        # outputs read every step: the connected ones and the stop variable; the rest only at
        # output instants (every `every` steps, and at the last step)
        needed = {src for src, _dst in system.connections}
        if stop_when:
            needed.add(stop_when[0])
        self._needed = needed
        plan = []
        for inst in system.order:
            a, b = self.offsets[inst]
            fast = [n for n in self.outputs[inst] if f"{inst}.{n}" in needed]
            fast_pos = [col_index[f"{inst}.{n}"] for n in fast]
            if every > 1:
                units[inst].bind_fast(fast)
            src = self.in_src[inst]
            plan.append((units[inst], tuple_getter(src) if src else None, a, b, fast_pos))
        jacobi = system.coupling == "jacobi"
        rec = self.recorder
        rows, times, n_rows = rec.rows, rec.times, rec.n
        calls = fmi_calls()
        store_row = calls.store_row if calls is not None else None
        bar = _progress(n_steps, self.progress)
        stop_reason = "stop time"
        current = system.order[0]
        wall0 = _time.perf_counter()
        k = 0
        last_sched = [None] * len(sched_items)
        next_point = -math.inf      # the earliest time a schedule changes its value
        prev = list(latest)
        n_cols = len(columns)
        try:
            for k in range(n_steps):
                t = t0 + k * h
                full = every == 1 or (k + 1) % every == 0 or k == n_steps - 1
                if t + 1e-12 >= next_point:
                    # a schedule's next point is reached (or this is the first step)
                    next_point = math.inf
                    for j, (inst_s, var_s, points) in enumerate(sched_items):
                        v, t_next = schedule_at(points, t)
                        if t_next < next_point:
                            next_point = t_next
                        if v != last_sched[j]:      # piecewise constant: set only on a change
                            current = inst_s
                            units[inst_s].set_input(var_s, v)
                            last_sched[j] = v
                if stop_idx is not None:
                    prev[:] = latest
                if jacobi:
                    snapshot = list(latest)
                    for unit, gather, a, b, fp in plan:
                        current = unit.instance
                        if gather is not None:
                            unit.set_inputs(gather(snapshot))
                    for unit, _, a, b, fp in plan:
                        current = unit.instance
                        unit.do_step(t, h)
                    for unit, _, a, b, fp in plan:
                        current = unit.instance
                        if full:
                            latest[a:b] = unit.get_outputs()
                        elif fp:
                            for i, v in zip(fp, unit.get_fast()):
                                latest[i] = v
                else:
                    for unit, gather, a, b, fp in plan:
                        current = unit.instance
                        if gather is not None:
                            unit.set_inputs(gather(latest))
                        unit.do_step(t, h)
                        if full:
                            latest[a:b] = unit.get_outputs()
                        elif fp:
                            for i, v in zip(fp, unit.get_fast()):
                                latest[i] = v
                stopped = stop_idx is not None and latest[stop_idx] < stop_level
                if stopped and not full:
                    for unit, _, a, b, fp in plan:
                        current = unit.instance
                        latest[a:b] = unit.get_outputs()
                    full = True
                if full:
                    times[n_rows] = t0 + (k + 1) * h
                    # the outputs, then each scheduled input's value held over this step
                    if store_row is not None:
                        store_row(rows, n_rows, latest, last_sched)
                    else:
                        rows[n_rows, :n_cols] = latest
                        for j, v in enumerate(last_sched):
                            rows[n_rows, n_cols + j] = v
                    n_rows += 1
                if bar is not None and (k & 63) == 0:
                    bar.update(k + 1 - bar.n)
                if stopped:
                    stop_reason = f"{stop_when[0]} below {stop_level:g}"
                    break
        except Exception as exc:  # noqa: BLE001
            rec.n = n_rows
            if bar is not None:
                bar.close()
            err = self._error(exc, current, t0 + k * h, "failed")
            self.abort()
            raise err from exc
        self.wall = _time.perf_counter() - wall0
        rec.n = n_rows
        if bar is not None:
            bar.update(n_steps - bar.n)
            bar.close()
        self.stop_reason = stop_reason
        self._last = (prev, k)

    # ----- 5. finish ---------------------------------------------------------------------------------
    def finish(self) -> Result:
        """Terminate and free every unit; the Result (touchdown interpolated in the last step)."""
        spec = self.spec
        failed = None
        for inst, u in self.units.items():
            try:
                u.terminate()
            except Exception as exc:  # noqa: BLE001
                failed = failed or (inst, exc)
        res = self.recorder.result(stop_reason=self.stop_reason, wall_time_s=self.wall,
                                   messages={i: u.messages() for i, u in self.units.items()},
                                   provenance=self.provenance)
        if spec.stop_below and self.stop_reason != "stop time":
            prev, k = self._last
            fresh = None if spec.every == 1 else {self.col_index[c] for c in self._needed}
            res.touchdown = _crossing(self.columns, prev, self.latest, spec.start_time + k * spec.step, spec.step,
                                      self.col_index[spec.stop_below[0]], spec.stop_below[1], fresh)
        if failed is not None:
            inst, exc = failed
            raise CoSimError(f"{inst} ({spec.system.components[inst]}) failed to terminate: {exc}", inst,
                             res.final_time, res)
        return res

    # ----- failures ------------------------------------------------------------------------------------
    def abort(self):
        """Free every unit (after a failure); errors while doing so are ignored."""
        for u in self.units.values():
            try:
                u.terminate()
            except Exception:  # noqa: BLE001
                pass

    def _error(self, exc, inst, t, what, partial=True) -> CoSimError:
        unit = self.units.get(inst)
        problems = unit.problems() if unit is not None else []
        detail = "; ".join(problems[-5:])
        reason = str(exc) if not detail else f"{exc} -- FMU log: {detail}"
        part = None
        if partial and self.recorder is not None:
            part = self.recorder.result(stop_reason=f"error in {inst} at t = {t:.6g} s",
                                        messages={i: u.messages() for i, u in self.units.items()},
                                        provenance=self.provenance)
        model = self.spec.system.components.get(inst, "?")
        return CoSimError(f"{inst} ({model}) {what} at t = {t:.6g} s: {reason}", inst, t, part)


def _fmu_unit(fmi_version: int):
    """The unit class of an FMU of `fmi_version` (2: FMUUnit, 3: fmi3_unit.FMU3Unit)."""
    if fmi_version == 3:
        from .fmi3_unit import FMU3Unit
        return FMU3Unit
    return FMUUnit


def run(spec: RunSpec, *, progress: bool | None = None) -> Result:
    """Run one co-simulation of `spec` through every stage and return its recorded result."""
    sim = CoSimulation(spec, progress=progress)
    sim.load()
    sim.instantiate()
    sim.initialize()
    sim.step()
    return sim.finish()


def _crossing(columns, before, after, t_before, h, idx, level, fresh) -> dict:
    """Every signal at the crossing of the stop level, interpolated linearly in the last step.

    With an output interval above h only the signals read every step are fresh in `before`;
    the others are reported at the last step.
    """
    y0, y1 = before[idx], after[idx]
    f = (y0 - level) / (y0 - y1) if y0 != y1 else 1.0
    out = {"time": float(t_before + f * h)}
    for i, name in enumerate(columns):
        if fresh is None or i in fresh:
            out[name] = float(before[i] + f * (after[i] - before[i]))
        else:
            out[name] = float(after[i])
    return out


def _progress(total, enabled):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled:
        return None
    try:
        from tqdm import tqdm
    except ImportError:  # pragma: no cover
        return None
    return tqdm(total=total, unit="step", desc="co-simulation", leave=False, mininterval=0.5)
