"""Benchmark of campaign throughput: runs per minute with 1 and 2 worker processes, and the
parallel efficiency (rate with 2 workers / (2 x rate with 1 worker)).

Each measurement is a whole `run_campaign` call on a fresh output folder: pool start-up,
FMU loading in each worker, every run, the SQLite writes (plots off), timed by the wall
clock. By default the first 12 runs of the built-in landing-accuracy campaign (about 100 s
flights of the three FMUs each), so pool start-up is amortised over several runs per worker.

Target: at least 85 % efficiency with 2 workers on this 2-core machine.

    python benchmarks/bench_campaign.py [--campaign NAME_OR_FILE] [--runs N] [--repeat N] [--backend fmu|direct]
"""

import argparse
import os
import statistics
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
    print(f"  parallel efficiency with 2 workers: {100.0 * eff:.1f} % (target >= 85 %)")


if __name__ == "__main__":
    main()
