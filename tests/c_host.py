"""Drive the C host of tests/fmu_c_host/host.c: compile it, unpack FMUs, write its plan.

A plan is the closed loop our master runs (orchestration.master.run), written out for a C
program: the system's units in order with every output recorded, its connections, the
scenario's parameters, initial links and schedules as start values and scheduled inputs.
Used by the tests and by benchmarks/bench_c_host.py.
"""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import zipfile
from dataclasses import dataclass
from pathlib import Path

HOST_C = Path(__file__).resolve().parent / "fmu_c_host" / "host.c"


HOST3_C = HOST_C.with_name("host3.c")


def compile_host(out_dir, source: Path = HOST_C) -> Path:
    """The C host (host.c: FMI 2.0 closed loops; HOST3_C: the FMI 3.0 script host)."""
    exe = Path(out_dir) / source.stem
    subprocess.run(["gcc", "-O2", "-Wall", "-Wextra", "-Werror", "-o", str(exe), str(source),
                    "-ldl", "-lpthread"], check=True, capture_output=True, text=True)
    return exe


def clean_env(**extra) -> dict:
    """An environment with nothing Python in it (as a C tool started from a fresh shell has)."""
    env = {"PATH": "/usr/local/bin:/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"),
           "LANG": "C.UTF-8"}
    env.update(extra)
    return env


@dataclass(frozen=True)
class Unpacked:
    root: Path
    model: str
    guid: str
    vr: dict            # variable name -> value reference

    @property
    def library(self) -> Path:
        return self.root / "binaries" / "linux64" / f"{self.model}.so"

    @property
    def uri(self) -> str:
        return (self.root / "resources").as_uri()


def unpack(fmu, dest) -> Unpacked:
    from fmpy import read_model_description

    dest = Path(dest)
    if dest.exists():
        shutil.rmtree(dest)
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(dest)
    md = read_model_description(str(fmu))
    return Unpacked(dest, md.coSimulation.modelIdentifier, md.guid,
                    {v.name: v.valueReference for v in md.modelVariables})


def _value_line(kind: str, unit: str, vr: int, value) -> str:
    if kind == "Real":
        return f"real\t{unit}\t{vr}\t{float(value)!r}"
    if kind in ("Integer", "Enumeration"):
        return f"integer\t{unit}\t{vr}\t{int(value)}"
    if kind == "Boolean":
        return f"boolean\t{unit}\t{vr}\t{1 if value else 0}"
    return f"string\t{unit}\t{vr}\t{value}"


def write_plan(path, scenario, unpacked: dict, *, coupling: str | None = None, threads: bool = False,
               tstate: bool = False, csv_path=None, stop_time: float | None = None) -> Path:
    """The plan of `scenario` (orchestration.scenarios.Scenario) over the unpacked FMUs
    {model identifier: Unpacked}; the same calls our master makes for it."""
    system = scenario.system
    lines = [f"step\t{scenario.step!r}",
             f"steps\t{int(round((stop_time or scenario.stop_time) / scenario.step))}",
             f"coupling\t{'jacobi' if (coupling or system.coupling) == 'jacobi' else 'gs'}",
             f"threads\t{1 if threads else 0}"]
    if tstate:
        lines.append("tstate")
    if csv_path is not None:
        lines.append(f"csv\t{csv_path}")
    for inst in system.order:
        u = unpacked[system.components[inst]]
        lines.append(f"unit\t{inst}\t{u.library}\t{u.guid}\t{u.uri}")
    links = {dst: src for src, dst in list(system.initial_links) + list(scenario.initial_links or [])}
    for inst in system.order:
        u = unpacked[system.components[inst]]
        params = scenario.parameters.get(inst, {})
        for name, value in params.items():
            lines.append(_value_line(system.var(inst, name).type, inst, u.vr[name], value))
        for ref in [d for d in links if d.split(".", 1)[0] == inst]:
            src_inst, src_var = links[ref].split(".", 1)
            value = scenario.parameters.get(src_inst, {}).get(src_var, system.var(src_inst, src_var).start)
            var = ref.split(".", 1)[1]
            lines.append(_value_line(system.var(inst, var).type, inst, u.vr[var], value))
        for name in system.variables(inst, "output"):
            lines.append(f"output\t{inst}\t{u.vr[name]}")
    for src, dst in system.connections:
        si, sv = src.split(".", 1)
        di, dv = dst.split(".", 1)
        lines.append(f"link\t{si}\t{unpacked[system.components[si]].vr[sv]}\t{di}\t"
                     f"{unpacked[system.components[di]].vr[dv]}")
    for ref, points in scenario.schedules.items():
        inst, var = ref.split(".", 1)
        vr = unpacked[system.components[inst]].vr[var]
        for t, v in sorted(points, key=lambda p: p[0]):
            lines.append(f"schedule\t{inst}\t{vr}\t{float(t)!r}\t{float(v)!r}")
    path = Path(path)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def read_csv(path, scenario, unpacked: dict) -> dict:
    """The host's CSV as {"time": [...], "instance.variable": [...]}."""
    system = scenario.system
    names = {}
    for inst in system.order:
        u = unpacked[system.components[inst]]
        by_vr = {vr: n for n, vr in u.vr.items()}
        for name in system.variables(inst, "output"):
            names[f"{inst}.{u.vr[name]}"] = f"{inst}.{by_vr[u.vr[name]]}"
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = ["time"] + [names[h] for h in rows[0][1:]]
    cols = {h: [] for h in header}
    for row in rows[1:]:
        for h, v in zip(header, row):
            cols[h].append(float(v))
    return cols


def run_host(host, *args, env=None, timeout=600, cpus=None) -> subprocess.CompletedProcess:
    """Run the host (`cpus`: the set of CPUs it may run on, e.g. {0})."""
    pin = None if cpus is None else (lambda: os.sched_setaffinity(0, cpus))
    return subprocess.run([str(host), *map(str, args)], env=clean_env() if env is None else env,
                          capture_output=True, text=True, timeout=timeout, preexec_fn=pin)
