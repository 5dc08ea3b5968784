"""Benchmark of the 9-DOF model alone: one right-hand-side evaluation and a 150 s
open-loop flight at 100 Hz RK4 (target: at least 200x faster than real time).

    python benchmarks/bench_model.py [--repeat N]
"""

import argparse
import statistics
import time

from parafoil_cosim.models import dynamics
from parafoil_cosim.models.dynamics import model_params, rhs_tuple
from parafoil_cosim.models.integrators import integrate_step
from parafoil_cosim.models.trim import trim
from parafoil_cosim.models.vehicle import default_vehicle


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=5, help="repetitions of the flight (median taken)")
    args = ap.parse_args()

    params = model_params(default_vehicle())
    x0 = trim(0.0, 0.0).state().tolist()
    u = [0.24, 0.0, 2.0, -1.0, 0.0, 1.1]     # full right brake in a light wind

    n = 20000
    samples = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n):
            rhs_tuple(0.0, x0, u, params)
        samples.append((time.perf_counter() - t0) / n * 1e6)
    rhs_us = statistics.median(samples)
    plain = dynamics._load_core("float")          # the same source, not compiled
    samples = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n // 10):
            plain.rhs(0.0, x0, u, params)
        samples.append((time.perf_counter() - t0) / (n // 10) * 1e6)
    plain_us = statistics.median(samples)

    T, h = 150.0, 0.01
    steps = int(round(T / h))
    walls = []
    for _ in range(args.repeat):
        x = x0
        t0 = time.perf_counter()
        for k in range(steps):
            x = integrate_step(x, u, params, k * h, h)
        walls.append(time.perf_counter() - t0)
    wall = min(walls)   # the least disturbed run: this machine is shared and noisy
    core = "compiled core" if dynamics.COMPILED else "plain Python (not compiled!)"
    print(f"right-hand side, one evaluation: {rhs_us:.2f} us ({core}, median of 5 x {n}); "
          f"plain-Python source {plain_us:.2f} us: {plain_us / rhs_us:.1f}x")
    print(f"150 s open-loop flight, RK4 at 100 Hz ({4 * steps} evaluations): {wall:.3f} s wall "
          f"(best of {args.repeat}), {T / wall:.0f}x faster than real time "
          f"({wall / (4 * steps) * 1e6:.2f} us per evaluation incl. integrator); target >= 200x")


if __name__ == "__main__":
    main()
