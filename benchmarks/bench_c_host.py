"""The three FMUs in a C host (tests/fmu_c_host/host.c) against our Python master, same run.

The 150 s heading-tracking flight at h = 0.01 s, every output recorded after every step,
Gauss-Seidel, stepped by our master (fmpy, orchestration.master.run) and by the C host started
with a clean environment (no Python variables: the FMUs' binary starts the interpreter itself).
The stepping loop alone is timed in both. Target: C host / master at most 1.5.
Also printed: the C host with every unit on a worker thread of its own (libcosim's way), free
and on one CPU, the time spent inside the FMI calls from the main thread and from worker
threads (no thread state is created per call, so on one CPU they should be alike), and
whether the results are equal.

    python benchmarks/bench_c_host.py [--repeat N] [--fmus DIR]
"""

import argparse
import dataclasses
import os
import statistics
import sys
import tempfile
from pathlib import Path

import numpy as np

from parafoil_cosim.orchestration.master import run
from parafoil_cosim.orchestration.files import ensure_fmus
from parafoil_cosim.orchestration.scenarios import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
import c_host  # noqa: E402


def master_flight(sc, fmus):
    spec = dataclasses.replace(sc, stop_below=None).with_overrides(fmus=str(next(iter(fmus.values())).parent))
    res = run(spec, progress=False)
    return res.wall_time_s, res


def host_flight(host, sc, unpacked, tmp, threads=False, csv=False, cpus=None):
    out = tmp / "host.csv"
    plan = c_host.write_plan(tmp / "plan.txt", sc, unpacked, threads=threads, csv_path=out if csv else None)
    r = c_host.run_host(host, "run", plan, cpus=cpus)
    if r.returncode != 0:
        raise SystemExit(f"the C host failed:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}")
    wall = float(r.stdout.split("stepping_seconds")[1].split()[0])
    in_fmi = float(r.stdout.split("in_fmi_seconds")[1].split()[0])
    return (wall, in_fmi), (c_host.read_csv(out, sc, unpacked) if csv else None)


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
        walls = {"master": [], "host": [], "threads": [], "threads1": []}
        in_fmi = {"host": [], "threads": [], "threads1": []}
        one_cpu = {sorted(os.sched_getaffinity(0))[0]}
        for _ in range(args.repeat):
            walls["master"].append(master_flight(sc, fmus)[0])
            for key, threads, cpus in (("host", False, None), ("threads", True, None), ("threads1", True, one_cpu)):
                (wall, fmi), _ = host_flight(host, sc, unpacked, tmp, threads=threads, cpus=cpus)
                walls[key].append(wall)
                in_fmi[key].append(fmi)
    T, n = sc.stop_time, int(round(sc.stop_time / sc.step))
    best = {k: min(v) for k, v in walls.items()}
    print(f"heading-tracking, {T:.0f} s at h = {sc.step} s ({n} steps), every output recorded, "
          f"best of {args.repeat}, alternating")
    for key, label in (("master", "our master (fmpy, Python)"), ("host", "C host, clean environment"),
                       ("threads", "C host, a worker thread per unit"),
                       ("threads1", "the same on one CPU")):
        print(f"  {label:<34} {best[key]:.3f} s stepping ({T / best[key]:.0f}x real time, "
              f"{best[key] / n * 1e6:.1f} us per step); median {statistics.median(walls[key]):.3f} s")
    print(f"  C host / master: {best['host'] / best['master']:.2f} (target <= 1.5); "
          f"worker threads / master: {best['threads'] / best['master']:.2f}")
    fmi_main, fmi_threads, fmi_one = min(in_fmi["host"]), min(in_fmi["threads"]), min(in_fmi["threads1"])
    print(f"  time inside the FMI calls: {fmi_main:.3f} s from the main thread; from worker threads "
          f"{fmi_threads:.3f} s ({fmi_threads / fmi_main:.2f}x), {fmi_one:.3f} s on one CPU "
          f"({fmi_one / fmi_main:.2f}x: what the workers add across CPUs is the interpreter's data moving "
          f"between cores; the rest of a threaded loop is the host's hand-over)")
    print(f"  results of the C host and the master bit-identical: {'yes' if equal else 'NO'}")


if __name__ == "__main__":
    main()
