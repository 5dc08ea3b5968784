"""Benchmark of the closed loop: the 150 s heading-tracking flight at h = 0.01 s through the
three FMUs (fmpy master) and through the direct backend, measured in the same run.

Targets: at least 100x real time through the FMUs on one core, and FMU overhead
(FMU wall time / direct wall time) at most 1.5x.

    python benchmarks/bench_cosim.py [--repeat N] [--fmus DIR]
"""

import argparse
import statistics

from parafoil_cosim.orchestration.files import ensure_fmus
from parafoil_cosim.orchestration.master import run
from parafoil_cosim.orchestration.scenarios import load_scenario


def flight(sc, backend, fmus, output_interval=None):
    folder = str(next(iter(fmus.values())).parent)
    res = run(sc.with_overrides(backend=backend, fmus=folder, output_interval=output_interval), progress=False)
    return res.wall_time_s, res.final_time


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3, help="flights per backend, alternating (best taken)")
    ap.add_argument("--fmus", default=None, help="folder with the FMUs (built if missing)")
    args = ap.parse_args()
    sc = load_scenario("heading-tracking")
    fmus = ensure_fmus(args.fmus)
    T = None
    print(f"heading-tracking flight at h = {sc.step} s, best of {args.repeat} per case, alternating")
    for label, oi in (("every output recorded every step", None),
                      ("outputs recorded every 0.1 s (connected signals every step)", 0.1)):
        walls = {"fmu": [], "direct": []}
        for _ in range(args.repeat):
            for backend in ("fmu", "direct"):
                w, T = flight(sc, backend, fmus, oi)
                walls[backend].append(w)
        fmu, direct = min(walls["fmu"]), min(walls["direct"])
        print(f"{label}: {T:.0f} s flight, {int(round(T / sc.step))} steps")
        print(f"  FMU backend:    {fmu:.3f} s wall, {T / fmu:.0f}x real time (target >= 100x); "
              f"median {statistics.median(walls['fmu']):.3f} s")
        print(f"  direct backend: {direct:.3f} s wall, {T / direct:.0f}x real time; "
              f"median {statistics.median(walls['direct']):.3f} s")
        print(f"  FMU overhead: {fmu / direct:.2f}x (target <= 1.5x); "
              f"{(fmu - direct) / (T / sc.step) * 1e6:.1f} us per communication step")


if __name__ == "__main__":
    main()
