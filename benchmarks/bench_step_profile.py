"""Where the time of one communication step goes: the closed loop's units and the master.

Flies a scenario (default: the 150 s heading-tracking flight at h = 0.01 s) on both backends
through the master's own stepping loop, with each unit's calls timed: the inputs set, the
step, the outputs read, per unit and per step in microseconds, and the master's own work (the
loop's wall time minus the units' calls). Timing each call adds a little to every call (the
timer's own cost, measured and subtracted), so the loop runs slower here than in
bench_cosim.py; the shares are what this measures.

    python benchmarks/bench_step_profile.py [--scenario NAME] [--fmus DIR] [--repeat N] [--fmi-version 2|3]
"""

import argparse
import time

from parafoil_cosim.orchestration.files import ensure_fmus
from parafoil_cosim.orchestration.master import CoSimulation
from parafoil_cosim.orchestration.scenarios import load_scenario

CALLS = ("set_inputs", "do_step", "get_outputs", "get_fast")


def _timer_cost(n=200000):
    """(the time a timed call's own reading adds to what it measures, the whole cost a
    wrapper adds to a call) in seconds, measured on a call that does nothing."""
    class _Nothing:
        instance = "nothing"

        def do_step(self, *a):
            return None
    plain, wrapped, totals = _Nothing(), _Nothing(), {}
    _instrument(wrapped, totals)
    clock = time.perf_counter
    t0 = clock()
    for _ in range(n):
        plain.do_step(0.0, 0.0)
    t1 = clock()
    for _ in range(n):
        wrapped.do_step(0.0, 0.0)
    t2 = clock()
    inside = totals[("nothing", "do_step")] / n - (t1 - t0) / n
    return max(inside, 0.0), max((t2 - t1) / n - (t1 - t0) / n, 0.0)


def _instrument(unit, totals):
    clock = time.perf_counter
    for name in CALLS:
        fn = getattr(unit, name, None)
        if fn is None:
            continue

        def timed(*args, _fn=fn, _key=(unit.instance, name)):
            t0 = clock()
            out = _fn(*args)
            totals[_key] = totals.get(_key, 0.0) + (clock() - t0)
            return out
        setattr(unit, name, timed)


def profile(spec):
    cs = CoSimulation(spec, progress=False)
    cs.load()
    cs.instantiate()
    cs.initialize()
    totals: dict = {}
    for unit in cs.units.values():
        _instrument(unit, totals)
    cs.step()
    n = cs._last[1] + 1             # the steps taken (a stop condition may end the flight early)
    wall = cs.wall
    cs.finish()
    return wall, n, totals, list(cs.units)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="heading-tracking")
    ap.add_argument("--fmus", default=None, help="folder with the FMUs (built if missing)")
    ap.add_argument("--repeat", type=int, default=3, help="flights per backend (the fastest is shown)")
    ap.add_argument("--fmi-version", type=int, choices=(2, 3), default=2, help="FMI version of the FMUs")
    args = ap.parse_args()
    sc = load_scenario(args.scenario).with_overrides(fmi_version=args.fmi_version)
    fmus = ensure_fmus(args.fmus, sorted(set(sc.system.components.values())), fmi_version=args.fmi_version)
    folder = str(next(iter(fmus.values())).parent)
    tick, wrapper = _timer_cost()
    print(f"{sc.name}: up to {sc.n_steps} steps at h = {sc.step} s, fastest of {args.repeat} per backend; "
          f"the timers add {tick * 1e6:.2f} us to what a call measures and {wrapper * 1e6:.2f} us to the "
          f"step per call, both subtracted")
    for backend in ("fmu", "direct"):
        best = None
        for _ in range(args.repeat):
            r = profile(sc.with_overrides(backend=backend, fmus=folder))
            if best is None or r[0] < best[0]:
                best = r
        wall, n, totals, order = best
        per = {k: (v / n - tick) * 1e6 for k, v in totals.items()}
        print(f"\n{backend} backend: {wall:.3f} s for {n} steps = {wall / n * 1e6:.1f} us a step "
              f"({n * sc.step / wall:.0f}x real time with the timers)")
        print(f"  {'unit':12s} {'set inputs':>11s} {'step':>8s} {'get outputs':>12s} {'total':>8s}   (us a step)")
        used = 0.0
        for inst in order:
            s = per.get((inst, "set_inputs"), 0.0)
            d = per.get((inst, "do_step"), 0.0)
            g = per.get((inst, "get_outputs"), 0.0) + per.get((inst, "get_fast"), 0.0)
            used += s + d + g
            print(f"  {inst:12s} {s:11.1f} {d:8.1f} {g:12.1f} {s + d + g:8.1f}")
        # what is left of the step, less the wrappers' cost, is the master's own loop
        # (recording, scheduling, the stop test, the lists it hands the units)
        master = wall / n * 1e6 - used - wrapper * 1e6 * len(totals)
        print(f"  {'master':12s} {'':11s} {'':8s} {'':12s} {master:8.1f}   (the loop's own work)")


if __name__ == "__main__":
    main()
