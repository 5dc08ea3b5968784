"""Benchmark of campaign throughput: runs per minute with 1 and 2 worker processes, and the
parallel efficiency (rate with 2 workers / (2 x rate with 1 worker)).

Each measurement is a whole `run_campaign` call on a fresh output folder: pool start-up,
FMU loading in each worker, every run, the SQLite writes (plots off), timed by the wall
clock. By default the first 12 runs of the built-in landing-accuracy campaign (flights of
about 130 s through the sensor system's four FMUs), so pool start-up is amortised over several
runs per worker.

Also the start-up a worker pays before its first run, measured in a fresh process: the
imports, then the first run's loading (model descriptions, hashes), instantiation (FMU
extraction, the libraries and the interpreter state inside them) and initialization, against
the same stages of its second run.

Targets: at least 90 % efficiency with 2 workers on this 2-core machine; 200 runs of the
built-in landing-accuracy campaign in at most 90 s (`--runs 200 --repeat 1`).

    python benchmarks/bench_campaign.py [--campaign NAME_OR_FILE] [--runs N] [--repeat N] [--backend fmu|direct]
"""

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

from parafoil_cosim.orchestration.campaign import load_campaign
from parafoil_cosim.orchestration.campaign_run import run_campaign
from parafoil_cosim.orchestration.runner import ensure_fmus


def measure(campaign, runs, workers, backend):
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        out = run_campaign(campaign, d, workers=workers, runs=runs, backend=backend, progress=False, plots=False)
        wall = time.perf_counter() - t0
    assert out.summary["runs_total"] == runs, out.summary
    return wall, out.summary["runs_failed"], out.summary["run_wall_time_s"] / runs


_STARTUP = """
import time
t0 = time.perf_counter()
from parafoil_cosim.orchestration.campaign import load_campaign
from parafoil_cosim.orchestration.master import CoSimulation
from parafoil_cosim.orchestration.runner import default_fmu_dir
t1 = time.perf_counter()
c = load_campaign({name!r})
plan = c.plan(str(default_fmu_dir()), {backend!r}, "all")
for i in (0, 1):
    sim = CoSimulation(plan.spec_for(i, c.factors(i)), progress=False)
    a = time.perf_counter(); sim.load()
    b = time.perf_counter(); sim.instantiate()
    d = time.perf_counter(); sim.initialize()
    e = time.perf_counter(); sim.abort()
    print(i, t1 - t0, b - a, d - b, e - d)
"""


def worker_startup(campaign, backend):
    """(imports, [load, instantiate, initialize] of the first run, the same of the second) [s],
    in a fresh interpreter as a worker starts."""
    code = _STARTUP.format(name=campaign.source or campaign.name, backend=backend)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(r.stderr[-2000:])
    rows = [list(map(float, line.split()[1:])) for line in r.stdout.splitlines() if line[:1] in "01"]
    return rows[0][0], rows[0][1:], rows[1][1:]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--campaign", default="landing-accuracy", help="campaign name or file (default landing-accuracy)")
    ap.add_argument("--runs", type=int, default=12, help="runs per measurement (default 12)")
    ap.add_argument("--repeat", type=int, default=2, help="measurements per worker count, alternating (best taken)")
    ap.add_argument("--backend", default=None, choices=("fmu", "direct"), help="default: the campaign's (fmu)")
    args = ap.parse_args()
    campaign = load_campaign(args.campaign)
    if (args.backend or campaign.backend) == "fmu":
        ensure_fmus()                       # built once, outside the measurements
    imports, first, second = worker_startup(campaign, args.backend or campaign.backend)
    print(f"worker start-up: imports {imports:.2f} s; first run: load {first[0]:.3f} s, instantiate {first[1]:.3f} s, "
          f"initialize {first[2]:.3f} s; second run: {second[0]:.3f} / {second[1]:.3f} / {second[2]:.3f} s")
    walls = {1: [], 2: []}
    per_run = {1: [], 2: []}
    for _ in range(args.repeat):
        for w in (1, 2):
            wall, failed, mean_run = measure(campaign, args.runs, w, args.backend)
            walls[w].append(wall)
            per_run[w].append(mean_run)
            if failed:
                print(f"  warning: {failed} run(s) failed with {w} worker(s)")
    rate = {w: 60.0 * args.runs / min(walls[w]) for w in walls}
    eff = rate[2] / (2.0 * rate[1])
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"campaign {campaign.name}: first {args.runs} runs, backend {args.backend or campaign.backend}, "
          f"{os.cpu_count()} CPUs, best of {args.repeat} each, alternating (load average before the end: {load:.2f})")
    for w in (1, 2):
        print(f"  {w} worker{'s' if w > 1 else ' '}: {min(walls[w]):6.2f} s wall, {rate[w]:6.1f} runs/min "
              f"(median {60.0 * args.runs / statistics.median(walls[w]):.1f}); one run {min(per_run[w]):.2f} s "
              f"in its worker")
    print(f"  parallel efficiency with 2 workers: {100.0 * eff:.1f} % (target >= 90 %)")


if __name__ == "__main__":
    main()
