"""Instructions a closed-loop step costs, counted by valgrind's callgrind: repeatable where
wall-clock times are not (the count does not depend on what else the machine is doing).

Flies the heading-tracking scenario twice in child processes under callgrind, for a short
and a longer stop time, and divides the difference of the two processes' instruction totals
by the extra steps: start-up, imports and initialization cancel. PYTHONHASHSEED is fixed so
that both children hash, and so look up, alike, and numpy's BLAS runs on one thread: its idle
worker threads would otherwise spin for as long as the scheduler lets them, and callgrind
counts their instructions too. A before/after comparison of a change to
the per-step code is then a comparison of two numbers that do not move with the machine's
load (`bench_cosim.py` gives the seconds). Needs valgrind; takes about a minute.

    python benchmarks/bench_instructions.py [--short 2] [--long 12] [--backend direct fmu]
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile

from parafoil_cosim.orchestration.files import ensure_fmus
from parafoil_cosim.orchestration.scenarios import load_scenario

_FLIGHT = """
import sys
from parafoil_cosim.orchestration.master import run
from parafoil_cosim.orchestration.scenarios import load_scenario
backend, stop, fmus = sys.argv[1], float(sys.argv[2]), sys.argv[3]
kw = dict(backend=backend, stop=stop)
if backend == "fmu":
    kw["fmus"] = fmus
run(load_scenario("heading-tracking").with_overrides(**kw), progress=False)
"""


def _count(backend: str, stop: float, fmus: str, workdir: str) -> int:
    """Instructions of a whole child process flying to `stop`."""
    out = os.path.join(workdir, f"cg-{backend}-{stop:g}.out")
    env = dict(os.environ, PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, "-c",
                    _FLIGHT, backend, str(stop), fmus], env=env, check=True, capture_output=True)
    with open(out) as f:
        m = re.search(r"^summary:\s*(\d+)", f.read(), re.M)
    if m is None:
        sys.exit(f"bench_instructions: no summary line in callgrind's output {out}")
    return int(m.group(1))


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--short", type=float, default=2.0, help="stop time of the short flight [s]")
    ap.add_argument("--long", type=float, default=12.0, help="stop time of the long flight [s]")
    ap.add_argument("--backend", nargs="+", default=["direct", "fmu"], choices=["direct", "fmu"])
    a = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("bench_instructions: valgrind is not on PATH; this benchmark needs it")
    if not a.long > a.short > 0.0:
        sys.exit(f"bench_instructions: --short {a.short} and --long {a.long}; expected 0 < short < long")
    h = load_scenario("heading-tracking").step
    k0, k1 = int(round(a.short / h)), int(round(a.long / h))
    steps = k1 - k0
    fmus = str(next(iter(ensure_fmus().values())).parent)
    with tempfile.TemporaryDirectory() as d:
        per_step = {}
        for backend in a.backend:
            per_step[backend] = (_count(backend, a.long, fmus, d) - _count(backend, a.short, fmus, d)) / steps
            print(f"{backend:6s} backend: {per_step[backend]:9.0f} instructions a step "
                  f"(heading-tracking, h = {h:g} s, steps {k0}-{k1})")
        if len(per_step) == 2:
            print(f"FMU / direct: {per_step['fmu'] / per_step['direct']:.2f}; the FMI layer "
                  f"{per_step['fmu'] - per_step['direct']:.0f} instructions a step")


if __name__ == "__main__":
    main()
