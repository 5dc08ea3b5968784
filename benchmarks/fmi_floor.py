"""The floor of the Python FMI path: what a step of the closed loop costs through the FMI calls
alone, with units that compute nothing.

Three trivial pythonfmu FMUs (pythonfmu's own binary and slave class; a do_step that returns at
once), each with as many Real inputs and outputs as the unit it stands for, are stepped through
the master's own FMU unit (`orchestration.master.FMUUnit`: one fmi2SetReal, fmi2DoStep and
fmi2GetReal per unit per step) in the master's Gauss-Seidel order. Used by bench_cosim.py.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

# imported before any FMU is loaded: a loaded FMU puts its resources folder, with the copy of
# pythonfmu it carries (no binaries in it), in front of sys.path
from pythonfmu.builder import FmuBuilder

_SCRIPT = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {name}(Fmi2Slave):
    """A unit that computes nothing: {n_in} Real inputs, {n_out} Real outputs."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for i in range({n_in}):
            setattr(self, f"u{{i}}", 0.0)
            self.register_variable(Real(f"u{{i}}", causality=Fmi2Causality.input))
        for i in range({n_out}):
            setattr(self, f"y{{i}}", 0.0)
            self.register_variable(Real(f"y{{i}}", causality=Fmi2Causality.output))

    def do_step(self, current_time, step_size):
        return True
'''


def build_trivial(folder: Path, name: str, n_in: int, n_out: int) -> Path:
    """A trivial pythonfmu FMU `name`.fmu in `folder` (pythonfmu's builder and binary)."""
    script = folder / f"{name}.py"
    script.write_text(_SCRIPT.format(name=name, n_in=n_in, n_out=n_out), encoding="utf-8")
    return Path(FmuBuilder.build_FMU(script, dest=folder))


def floor_per_step(shapes, n_steps: int, h: float = 0.01, repeat: int = 3) -> float:
    """Fastest of `repeat` loops of `n_steps` steps over trivial FMUs of `shapes` [(n_in, n_out),
    one per unit, in stepping order], in us a step."""
    from fmpy import read_model_description

    from parafoil_cosim.orchestration.master import FMUUnit

    with tempfile.TemporaryDirectory() as d:
        units = []
        for k, (n_in, n_out) in enumerate(shapes):
            name = f"Trivial{k}"
            path = build_trivial(Path(d), name, n_in, n_out)
            md = read_model_description(str(path))
            unit = FMUUnit(f"trivial{k}", name, path, md, f"trivial{k}")
            unit.instantiate()
            unit.bind([f"u{i}" for i in range(n_in)], [f"y{i}" for i in range(n_out)])
            unit.initialize(0.0, n_steps * h)
            units.append((unit, [0.0] * n_in))
        best = float("inf")
        try:
            for _ in range(repeat):
                t0 = time.perf_counter()
                for k in range(n_steps):
                    t = k * h
                    for unit, inputs in units:
                        unit.set_inputs(inputs)
                        unit.do_step(t, h)
                        unit.get_outputs()
                best = min(best, time.perf_counter() - t0)
        finally:
            for unit, _ in units:
                unit.terminate()
    return best / n_steps * 1e6
