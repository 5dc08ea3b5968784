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

With --campaign NAME --run I, the flight is that run of the campaign instead (its scenario,
system and factor values; e.g. the landing-accuracy campaign's guided landings through the
four FMUs of the sensor system): the per-step figure behind the campaign's throughput.

    python benchmarks/bench_instructions.py [--short 2] [--long 12] [--backend direct fmu]
                                            [--campaign landing-accuracy --run 5]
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
backend, stop, fmus, campaign, index = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4], int(sys.argv[5])
if campaign:
    from parafoil_cosim.orchestration.campaign import load_campaign
    c = load_campaign(campaign)
    plan = c.plan(fmus if backend == "fmu" else None, backend, "failed")
    spec = plan.spec_for(index, c.factors(index)).with_overrides(stop=stop)
else:
    from parafoil_cosim.orchestration.scenarios import load_scenario
    kw = dict(backend=backend, stop=stop)
    if backend == "fmu":
        kw["fmus"] = fmus
    spec = load_scenario("heading-tracking").with_overrides(**kw)
run(spec, progress=False)
"""


def _count(backend: str, stop: float, fmus: str, workdir: str, campaign: str, index: int) -> int:
    """Instructions of a whole child process flying to `stop`."""
    out = os.path.join(workdir, f"cg-{backend}-{stop:g}.out")
    env = dict(os.environ, PYTHONHASHSEED="0", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, "-c",
                    _FLIGHT, backend, str(stop), fmus, campaign, str(index)], env=env, check=True,
                   capture_output=True)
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
    ap.add_argument("--campaign", default="", help="fly a run of this campaign (name or file) instead")
    ap.add_argument("--run", type=int, default=0, help="the campaign's run index")
    a = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("bench_instructions: valgrind is not on PATH; this benchmark needs it")
    if not a.long > a.short > 0.0:
        sys.exit(f"bench_instructions: --short {a.short} and --long {a.long}; expected 0 < short < long")
    if a.campaign:
        from parafoil_cosim.orchestration.campaign import CampaignError, load_campaign
        try:
            c = load_campaign(a.campaign)
            factors = c.factors(a.run)
        except CampaignError as exc:
            sys.exit(f"bench_instructions: {exc}")
        spec = c.plan(None, "direct", "failed").spec_for(a.run, factors)
        h, what = spec.step, f"campaign {c.name}, run {a.run}"
        models = sorted(set(spec.system.components.values()))
    else:
        h, what, models = load_scenario("heading-tracking").step, "heading-tracking", None
    k0, k1 = int(round(a.short / h)), int(round(a.long / h))
    steps = k1 - k0
    fmus = str(next(iter((ensure_fmus(models=models) if models else ensure_fmus()).values())).parent)
    with tempfile.TemporaryDirectory() as d:
        per_step = {}
        for backend in a.backend:
            per_step[backend] = (_count(backend, a.long, fmus, d, a.campaign, a.run)
                                 - _count(backend, a.short, fmus, d, a.campaign, a.run)) / steps
            print(f"{backend:6s} backend: {per_step[backend]:9.0f} instructions a step "
                  f"({what}, h = {h:g} s, steps {k0}-{k1})")
        if len(per_step) == 2:
            print(f"FMU / direct: {per_step['fmu'] / per_step['direct']:.2f}; the FMI layer "
                  f"{per_step['fmu'] - per_step['direct']:.0f} instructions a step")


if __name__ == "__main__":
    main()
