"""The co-simulation master: fixed communication step, Gauss-Seidel or Jacobi coupling.

Two backends step the same system description:

* ``fmu`` (the product): each instance is an FMU loaded with fmpy's FMU2Slave; one
  batched fmi2SetReal of the unit's connected inputs and one batched fmi2GetReal of all
  its outputs per step, through ctypes arrays built once.
* ``direct``: the same components (`models.components`) stepped in Python without FMI:
  the reference for co-simulation error and FMU overhead.

Life cycle (FMI 2.0 co-simulation): instantiate -> setupExperiment -> enterInitializationMode
-> parameters and start values -> exitInitializationMode, unit by unit in the system's
order, each seeing the initial outputs of the units before it -> the step loop
(t = k h from an integer counter, so time never drifts) -> terminate -> freeInstance.
Every FMI status is checked; a failing unit ends the run with a `CoSimError` naming the
instance, the time and the reason (with the messages the FMU logged), and the rows
recorded so far stay available (`CoSimError.partial`).
"""

from __future__ import annotations

import atexit
import math
import shutil
import sys
import time as _time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..models.errors import ModelInputError
from .system import System, component_classes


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

    def bind(self, inputs, outputs):
        self.inputs, self.outputs = list(inputs), list(outputs)

    def set_start(self, name, value):
        self.comp.set(name, value)

    def initialize(self, t0, t_stop):
        self.comp.initialize(t0)

    def set_inputs(self, values):
        vals = self.comp.values
        for name, v in zip(self.inputs, values):
            vals[name] = v

    def set_input(self, name, value):
        self.comp.values[name] = float(value)

    def do_step(self, t, h):
        self.comp.do_step(t, h)

    def get_outputs(self):
        get = self.comp.get
        return [get(n) for n in self.outputs]

    def bind_fast(self, names):
        self._fast = list(names)

    def get_fast(self):
        get = self.comp.get
        return [get(n) for n in self._fast]

    def get_state(self):
        return self.comp.get_state()

    def set_state(self, s):
        self.comp.set_state(s)

    def messages(self):
        return []

    def terminate(self):
        pass


class FMUUnit:
    """An FMU instance through fmpy's FMU2Slave, with batched value references."""

    _extracted: dict[str, str] = {}   # FMU path -> unzip dir, per process

    def __init__(self, instance: str, model: str, fmu_path: Path):
        import ctypes

        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, \
            fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE, fmi2Real, fmi2ValueReference
        from fmpy.fmi2 import calloc, free  # noqa: F401  (fmpy's allocators)

        self.instance, self.model, self.path = instance, model, str(fmu_path)
        key = self.path
        if key not in FMUUnit._extracted:
            FMUUnit._extracted[key] = extract(self.path)
            if len(FMUUnit._extracted) == 1:
                atexit.register(FMUUnit._cleanup)
        self.unzipdir = FMUUnit._extracted[key]
        md = read_model_description(self.path)
        if md.coSimulation is None or md.coSimulation.modelIdentifier != model:
            raise CoSimError(f"{fmu_path} is not a co-simulation FMU of model {model!r}", instance)
        self.vars = {v.name: v for v in md.modelVariables}
        self._log: list[str] = []

        def logger(component, instanceName, status, category, message):
            text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
            self._log.append(f"[{category.decode() if isinstance(category, bytes) else category}] {text}")

        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(logger)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self._callbacks = cb          # keep the ctypes callbacks alive
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.unzipdir,
                             modelIdentifier=model, instanceName=instance)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)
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

    def _check(self, fname, status):
        if status > 1:    # fmi2Warning
            names = {2: "fmi2Discard", 3: "fmi2Error", 4: "fmi2Fatal", 5: "fmi2Pending"}
            raise CoSimError(f"{fname} returned {names.get(status, status)}", self.instance)

    @staticmethod
    def _cleanup():
        """Remove the folders this process extracted FMUs into."""
        for d in FMUUnit._extracted.values():
            shutil.rmtree(d, ignore_errors=True)
        FMUUnit._extracted.clear()

    def _vr(self, name):
        v = self.vars.get(name)
        if v is None:
            raise CoSimError(f"{self.instance} ({self.model}): FMU has no variable {name!r}", self.instance)
        return v

    def bind(self, inputs, outputs):
        ctypes, fmi2Real, fmi2ValueReference = self._ct
        self.inputs, self.outputs = list(inputs), list(outputs)
        self._in_vr = (fmi2ValueReference * len(inputs))(*[self._vr(n).valueReference for n in inputs])
        self._in_buf = (fmi2Real * len(inputs))()
        self._out_vr = (fmi2ValueReference * len(outputs))(*[self._vr(n).valueReference for n in outputs])
        self._out_buf = (fmi2Real * len(outputs))()
        self._c_n_in, self._c_n_out = ctypes.c_size_t(len(inputs)), ctypes.c_size_t(len(outputs))

    def bind_fast(self, names):
        ctypes, fmi2Real, fmi2ValueReference = self._ct
        self._fast_vr = (fmi2ValueReference * len(names))(*[self._vr(n).valueReference for n in names])
        self._fast_buf = (fmi2Real * len(names))()
        self._c_n_fast = ctypes.c_size_t(len(names))

    def get_fast(self):
        status = self._get_real(self._comp, self._fast_vr, self._c_n_fast, self._fast_buf)
        if status > 1:
            self._check("fmi2GetReal", status)
        return self._fast_buf[:]

    def set_start(self, name, value):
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

    def initialize(self, t0, t_stop):
        self.fmu.setupExperiment(startTime=t0, stopTime=t_stop)
        self.fmu.enterInitializationMode()
        for name, value in getattr(self, "_pending", []):
            self.set_start(name, value)
        self._pending = []
        self.fmu.exitInitializationMode()

    def queue_start(self, name, value):
        self._pending = getattr(self, "_pending", []) + [(name, value)]

    def set_inputs(self, values):
        buf = self._in_buf
        buf[:] = values
        status = self._set_real(self._comp, self._in_vr, self._c_n_in, buf)
        if status > 1:
            self._check("fmi2SetReal", status)

    def set_input(self, name, value):
        self.fmu.setReal([self._vr(name).valueReference], [float(value)])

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
        return list(self._log)

    def terminate(self):
        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()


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

    def __getitem__(self, name: str) -> np.ndarray:
        return self.data[:, self.columns.index(name)]

    @property
    def final_time(self) -> float:
        return float(self.time[-1]) if len(self.time) else 0.0

    def write_csv(self, path: Path):
        header = ",".join(["time"] + self.columns)
        table = np.column_stack([self.time, self.data]) if len(self.time) else np.empty((0, 1 + len(self.columns)))
        np.savetxt(path, table, delimiter=",", header=header, comments="", fmt="%.10g")


@dataclass
class StopWhen:
    """Stop when `variable` ('instance.variable') falls below `below` (e.g. touchdown)."""

    variable: str
    below: float


def _schedule_value(points, t):
    """Piecewise-constant schedule [(t0, v0), (t1, v1), ...] at time t."""
    v = points[0][1]
    for ti, vi in points:
        if t + 1e-12 >= ti:
            v = vi
        else:
            break
    return v


def run(system: System, *, backend: str = "fmu", fmus: dict[str, Path] | None = None,
        parameters: dict[str, dict[str, object]] | None = None,
        schedules: dict[str, list[tuple[float, float]]] | None = None,
        initial_links: list[tuple[str, str]] | None = None,
        t_stop: float = 150.0, h: float = 0.01, t0: float = 0.0, stop_when: StopWhen | None = None,
        progress: bool | None = None, output_interval: float | None = None) -> Result:
    """Run one co-simulation of `system` and return its recorded result.

    parameters: instance -> {variable: value} applied as start values before initialization.
    schedules: "instance.variable" -> piecewise-constant [(t, value), ...] for unconnected inputs.
    initial_links: ("a.param", "b.input"): b's input starts at a's parameter value (positions
    before the source is initialized).
    output_interval: the result's sampling [s], a multiple of h (default h: every step).
    Between output instants only the connected outputs (and the stop variable) are read.
    """
    if not (isinstance(h, (int, float)) and math.isfinite(h) and h > 0):
        raise ModelInputError(f"communication step h = {h!r} s must be a positive number")
    if not (isinstance(t_stop, (int, float)) and math.isfinite(t_stop) and t_stop > t0):
        raise ModelInputError(f"stop time = {t_stop!r} s must be a finite number after the start {t0}")
    n_steps = int(round((t_stop - t0) / h))
    if n_steps < 1:
        raise ModelInputError(f"stop time {t_stop} s and step {h} s give no communication step")
    every = 1
    if output_interval is not None:
        if not (isinstance(output_interval, (int, float)) and math.isfinite(output_interval)
                and output_interval >= h * (1 - 1e-9)):
            raise ModelInputError(f"output interval = {output_interval!r} s must be a number >= the step {h} s")
        every = int(round(output_interval / h))
        if abs(every * h - output_interval) > 1e-9 * max(1.0, output_interval):
            raise ModelInputError(f"output interval = {output_interval} s is not a multiple of the step {h} s")
    parameters = parameters or {}
    schedules = schedules or {}
    if backend not in ("fmu", "direct"):
        raise ModelInputError(f"backend = {backend!r}; expected 'fmu' or 'direct'")

    # ---- units and bindings ----
    units = {}
    for inst in system.order:
        model = system.components[inst]
        if backend == "direct":
            units[inst] = DirectUnit(inst, model)
        else:
            if not fmus or model not in fmus:
                raise ModelInputError(f"no FMU given for model {model!r} (instance {inst!r})")
            units[inst] = FMUUnit(inst, model, Path(fmus[model]))
    outputs = {inst: system.variables(inst, "output") for inst in system.order}
    columns = [f"{inst}.{v}" for inst in system.order for v in outputs[inst]]
    col_index = {c: i for i, c in enumerate(columns)}
    fed = {dst: src for src, dst in system.connections}
    sched_items = []
    for ref, points in schedules.items():
        inst, var = ref.split(".", 1)
        if inst not in units:
            raise ModelInputError(f"schedule {ref}: unknown instance {inst!r}")
        if system.var(inst, var).causality != "input":
            raise ModelInputError(f"schedule {ref}: {var} is not an input of {inst}")
        if ref in fed:
            raise ModelInputError(f"schedule {ref}: the input is connected to {fed[ref]}")
        sched_items.append((inst, var, sorted(points, key=lambda p: p[0])))
    sched_cols = [f"{inst}.{var}" for inst, var, _ in sched_items]
    in_names, in_src = {}, {}
    for inst in system.order:
        ins = [v for v in system.variables(inst, "input") if f"{inst}.{v}" in fed]
        in_names[inst] = ins
        in_src[inst] = [col_index[fed[f"{inst}.{v}"]] for v in ins]
        units[inst].bind(ins, outputs[inst])
    offsets, pos = {}, 0
    for inst in system.order:
        offsets[inst] = (pos, pos + len(outputs[inst]))
        pos += len(outputs[inst])

    latest = [0.0] * len(columns)
    result_cols = columns + sched_cols
    n_alloc = n_steps // every + 2
    rows = np.empty((n_alloc, len(result_cols)))
    times = np.empty(n_alloc)
    n_rows = 0
    current = "initialization"

    def fail(exc, inst, t):
        msgs = units[inst].messages() if inst in units else []
        detail = "; ".join(m for m in msgs[-5:]) if msgs else ""
        reason = str(exc) if not detail else f"{exc} -- FMU log: {detail}"
        part = Result(result_cols, times[:n_rows].copy(), rows[:n_rows].copy(),
                      stop_reason=f"error in {inst} at t = {t:.6g} s",
                      messages={i: u.messages() for i, u in units.items()})
        model = system.components.get(inst, "?")
        return CoSimError(f"{inst} ({model}) failed at t = {t:.6g} s: {reason}", inst, t, part)

    try:
        # ---- initialization, unit by unit in order ----
        initialized = set()
        links = {dst: src for src, dst in list(system.initial_links) + list(initial_links or [])}
        for inst in system.order:
            current = inst
            unit = units[inst]
            setter = unit.queue_start if backend == "fmu" else unit.set_start
            for name, value in parameters.get(inst, {}).items():
                system.var(inst, name)   # validates the name
                setter(name, value)
            for inst_s, var_s, points in sched_items:
                if inst_s == inst:
                    setter(var_s, _schedule_value(points, t0))
            for name in system.variables(inst, "input"):
                ref = f"{inst}.{name}"
                src = fed.get(ref)
                if src is not None and src.split(".", 1)[0] in initialized:
                    setter(name, latest[col_index[src]])
                elif ref in links:
                    li, lv = links[ref].split(".", 1)
                    val = parameters.get(li, {}).get(lv, system.var(li, lv).start)
                    setter(name, val)
            unit.initialize(t0, t_stop)
            a, b = offsets[inst]
            latest[a:b] = unit.get_outputs()
            initialized.add(inst)
        times[0] = t0
        rows[0, :len(columns)] = latest
        for j, (inst_s, var_s, points) in enumerate(sched_items):
            rows[0, len(columns) + j] = _schedule_value(points, t0)
        n_rows = 1
    except CoSimError:
        raise
    except Exception as exc:  # noqa: BLE001 - reported with the unit's name
        raise fail(exc, current, t0) from exc

    stop_idx = col_index[stop_when.variable] if stop_when else None
    if stop_when and latest[stop_idx] < stop_when.below:
        raise ModelInputError(f"{stop_when.variable} starts at {latest[stop_idx]}, already below the "
                              f"stop height {stop_when.below}")
    order = [units[i] for i in system.order]
    # outputs read every step: the connected ones and the stop variable; the rest only at
    # output instants (every `every` steps, and at the last step)
    needed = {src for src, _dst in system.connections}
    if stop_when:
        needed.add(stop_when.variable)
    plan = []
    for inst in system.order:
        a, b = offsets[inst]
        fast = [n for n in outputs[inst] if f"{inst}.{n}" in needed]
        fast_pos = [col_index[f"{inst}.{n}"] for n in fast]
        if every > 1:
            units[inst].bind_fast(fast)
        plan.append((units[inst], in_src[inst], a, b, fast_pos))
    jacobi = system.coupling == "jacobi"
    bar = _progress(n_steps, progress)
    stop_reason = "stop time"
    wall0 = _time.perf_counter()
    k = 0
    last_sched = [None] * len(sched_items)
    prev = list(latest)
    n_cols = len(columns)
    try:
        for k in range(n_steps):
            t = t0 + k * h
            full = every == 1 or (k + 1) % every == 0 or k == n_steps - 1
            for j, (inst_s, var_s, points) in enumerate(sched_items):
                v = _schedule_value(points, t)
                if v != last_sched[j]:      # piecewise constant: set only on a change
                    units[inst_s].set_input(var_s, v)
                    last_sched[j] = v
            if stop_idx is not None:
                prev[:] = latest
            if jacobi:
                snapshot = list(latest)
                for unit, src, a, b, fp in plan:
                    current = unit.instance
                    if src:
                        unit.set_inputs([snapshot[i] for i in src])
                for unit, src, a, b, fp in plan:
                    current = unit.instance
                    unit.do_step(t, h)
                for unit, src, a, b, fp in plan:
                    current = unit.instance
                    if full:
                        latest[a:b] = unit.get_outputs()
                    elif fp:
                        for i, v in zip(fp, unit.get_fast()):
                            latest[i] = v
            else:
                for unit, src, a, b, fp in plan:
                    current = unit.instance
                    if src:
                        unit.set_inputs([latest[i] for i in src])
                    unit.do_step(t, h)
                    if full:
                        latest[a:b] = unit.get_outputs()
                    elif fp:
                        for i, v in zip(fp, unit.get_fast()):
                            latest[i] = v
            stopped = stop_idx is not None and latest[stop_idx] < stop_when.below
            if stopped and not full:
                for unit, src, a, b, fp in plan:
                    current = unit.instance
                    latest[a:b] = unit.get_outputs()
                full = True
            if full:
                times[n_rows] = t0 + (k + 1) * h
                rows[n_rows, :n_cols] = latest
                for j, v in enumerate(last_sched):
                    rows[n_rows, n_cols + j] = v      # the value held over this step
                n_rows += 1
            if bar is not None and (k & 63) == 0:
                bar.update(k + 1 - bar.n)
            if stopped:
                stop_reason = f"{stop_when.variable} below {stop_when.below:g}"
                break
    except Exception as exc:  # noqa: BLE001
        if bar is not None:
            bar.close()
        err = fail(exc, current, t0 + k * h)
        for u in order:
            try:
                u.terminate()
            except Exception:  # noqa: BLE001
                pass
        raise err from exc
    wall = _time.perf_counter() - wall0
    if bar is not None:
        bar.update(n_steps - bar.n)
        bar.close()
    for u in order:
        u.terminate()
    res = Result(result_cols, times[:n_rows].copy(), rows[:n_rows].copy(), stop_reason=stop_reason,
                 wall_time_s=wall, messages={i: u.messages() for i, u in units.items()})
    if stop_idx is not None and stop_reason != "stop time":
        fresh = None if every == 1 else {col_index[c] for c in needed}
        res.touchdown = _crossing(columns, prev, latest, t0 + k * h, h, stop_idx, stop_when.below, fresh)
    return res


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
