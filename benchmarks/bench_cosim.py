"""Benchmark of the closed loop: the 150 s heading-tracking flight at h = 0.01 s through the
three FMUs (fmpy master) and through the direct backend, measured in the same run, and the
floor of the Python FMI path in the same run (fmi_floor.py: three trivial pythonfmu FMUs with
the units' numbers of inputs and outputs, stepped through the master's FMU unit).

Targets: at least 250x real time through the FMUs and 500x on the direct backend, every output
recorded; the FMI cost per step (FMU minus direct) within 1.3x of the floor. FMU/direct is
printed.

    python benchmarks/bench_cosim.py [--repeat N] [--fmus DIR]
"""

import argparse
import statistics

from fmi_floor import floor_per_step

from parafoil_cosim.orchestration.files import ensure_fmus
from parafoil_cosim.orchestration.master import CoSimulation, run
from parafoil_cosim.orchestration.scenarios import load_scenario


def flight(sc, backend, fmus, output_interval=None):
    folder = str(next(iter(fmus.values())).parent)
    res = run(sc.with_overrides(backend=backend, fmus=folder, output_interval=output_interval), progress=False)
    return res.wall_time_s, res.final_time


def unit_shapes(sc, folder):
    """(inputs, outputs) of each unit of the scenario's system, in stepping order."""
    sim = CoSimulation(sc.with_overrides(backend="fmu", fmus=folder))
    sim.load()
    sim.instantiate()
    try:
        return [(len(sim.units[i].inputs), len(sim.units[i].outputs)) for i in sim.spec.system.order]
    finally:
        sim.abort()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3, help="flights per backend, alternating (best taken)")
    ap.add_argument("--fmus", default=None, help="folder with the FMUs (built if missing)")
    args = ap.parse_args()
    sc = load_scenario("heading-tracking")
    fmus = ensure_fmus(args.fmus)
    T = None
    folder = str(next(iter(fmus.values())).parent)
    shapes = unit_shapes(sc, folder)
    floor = floor_per_step(shapes, sc.n_steps, sc.step, repeat=args.repeat)
    print(f"floor of the FMI path: three trivial pythonfmu FMUs with (inputs, outputs) {shapes}: "
          f"{floor:.1f} us a step")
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
        cost = (fmu - direct) / (T / sc.step) * 1e6
        print(f"  FMU backend:    {fmu:.3f} s wall, {T / fmu:.0f}x real time (target >= 250x); "
              f"median {statistics.median(walls['fmu']):.3f} s")
        print(f"  direct backend: {direct:.3f} s wall, {T / direct:.0f}x real time (target >= 500x); "
              f"median {statistics.median(walls['direct']):.3f} s")
        print(f"  FMI cost: {cost:.1f} us per communication step, {cost / floor:.2f}x the floor "
              f"(target <= 1.3x); FMU/direct {fmu / direct:.2f}x")


if __name__ == "__main__":
    main()
