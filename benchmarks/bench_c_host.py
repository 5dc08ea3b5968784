"""The three FMUs in a C host (tests/fmu_c_host/host.c) against our Python master, same run.

The 150 s heading-tracking flight at h = 0.01 s, every output recorded after every step,
Gauss-Seidel, stepped by our master (fmpy, orchestration.master.run) and by the C host started
with a clean environment (no Python variables: the FMUs' binary starts the interpreter itself).
The stepping loop alone is timed in both. Target: C host / master at most 1.5.
Also printed: the C host with every unit on a worker thread of its own (libcosim's way), and
whether both results are equal.

    python benchmarks/bench_c_host.py [--repeat N] [--fmus DIR]
"""

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from parafoil_cosim.orchestration.master import run
from parafoil_cosim.orchestration.runner import ensure_fmus
from parafoil_cosim.orchestration.scenarios import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import c_host  # noqa: E402


def master_flight(sc, fmus):
    res = run(sc.system, fmus=fmus, parameters=sc.parameters, schedules=sc.schedules,
              initial_links=sc.initial_links, t_stop=sc.stop_time, h=sc.step, progress=False)
    return res.wall_time_s, res


def host_flight(host, sc, unpacked, tmp, threads=False, csv=False):
    out = tmp / "host.csv"
    plan = c_host.write_plan(tmp / "plan.txt", sc, unpacked, threads=threads, csv_path=out if csv else None)
    r = c_host.run_host(host, "run", plan)
    if r.returncode != 0:
        raise SystemExit(f"the C host failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    wall = float(r.stdout.split("stepping_seconds")[1].split()[0])
    return wall, (c_host.read_csv(out, sc, unpacked) if csv else None)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5, help="flights per case, alternating (best taken)")
    ap.add_argument("--fmus", default=None, help="folder with the FMUs (built if missing)")
    args = ap.parse_args()
    sc = load_scenario("heading-tracking")
    fmus = ensure_fmus(args.fmus)
    with tempfile.TemporaryDirectory(prefix="bench_c_host_") as d:
        tmp = Path(d)
        host = c_host.compile_host(tmp)
        unpacked = {m: c_host.unpack(p, tmp / m) for m, p in fmus.items()}
        _, res = master_flight(sc, fmus)
        _, cols = host_flight(host, sc, unpacked, tmp, csv=True)
        equal = all(np.array_equal(np.array(v), res[k]) for k, v in cols.items() if k != "time")
        walls = {"master": [], "host": [], "threads": []}
        for _ in range(args.repeat):
            walls["master"].append(master_flight(sc, fmus)[0])
            walls["host"].append(host_flight(host, sc, unpacked, tmp)[0])
            walls["threads"].append(host_flight(host, sc, unpacked, tmp, threads=True)[0])
    T, n = sc.stop_time, int(round(sc.stop_time / sc.step))
    best = {k: min(v) for k, v in walls.items()}
    print(f"heading-tracking, {T:.0f} s at h = {sc.step} s ({n} steps), every output recorded, "
          f"best of {args.repeat}, alternating")
    for key, label in (("master", "our master (fmpy, Python)"), ("host", "C host, clean environment"),
                       ("threads", "C host, a worker thread per unit")):
        print(f"  {label:<34} {best[key]:.3f} s stepping ({T / best[key]:.0f}x real time, "
              f"{best[key] / n * 1e6:.1f} us per step); median {statistics.median(walls[key]):.3f} s")
    print(f"  C host / master: {best['host'] / best['master']:.2f} (target <= 1.5); "
          f"worker threads / master: {best['threads'] / best['master']:.2f}")
    print(f"  results of the C host and the master bit-identical: {'yes' if equal else 'NO'}")


if __name__ == "__main__":
    main()
