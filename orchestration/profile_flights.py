"""The flights the build profiles the compiled modules on (profile-guided optimisation).

Where the C compiler is GCC, the build (setup.py) compiles the per-step modules twice: first
instrumented to count what runs, then, after these flights have run on the instrumented
binaries, optimised with those counts. The compiler lays out and inlines the code that runs
often as hot and optimises code that never ran for size, so the flights cover every kind of
unit the product steps: the parafoil and the parawing, the NDI controller in each control
mode with the landing guidance and its landing-site logic, the ideal and the typical sensor
suites with the brake actuator, the wind profiles with and without turbulence. They fly on
the direct backend (the compiled model code the FMUs run, without FMI), and their results are
discarded: only the counts matter.

    python -m parafoil_cosim.orchestration.profile_flights [SHARE COUNT]

flies the flights whose index modulo COUNT is SHARE (default: all), so that the build can fly
them in COUNT processes at once (the counts of processes that exit add up).
"""

from __future__ import annotations

import sys

# (built-in scenario, overrides); a scenario with variants flies its first
FLIGHTS = (
    ("parawing-landing-sensors", {}),
    ("landing-sensors", {}),                                    # typical suite, brake actuator
    # the ideal suite (its first variant) and the study's landing site: the landing-accuracy
    # campaign's runs
    ("landing-error-sources", {"controller.landing_site": "study"}),
    ("heading-tracking", {}),
    ("landing", {"wind.turbulence": "light"}),
    ("turn-riser-twist", {}),
    ("turn-rate", {}),                                          # yaw-rate command
    ("full-brake", {}),                                         # open loop
    ("parawing-turn", {}),
)


def specs(share: int = 0, count: int = 1) -> list:
    """The run specifications of the flights of this share, on the direct backend."""
    from .scenarios import load_scenario
    out = []
    for i, (name, values) in enumerate(FLIGHTS):
        if i % count != share:
            continue
        spec = load_scenario(name)
        if spec.variants:
            spec = spec.runs()[0]
        out.append(spec.with_overrides(values=values, backend="direct", origin="profile flights"))
    return out


def fly(share: int = 0, count: int = 1) -> int:
    """Fly the flights of this share; returns how many were flown."""
    from .master import run
    flights = specs(share, count)
    for spec in flights:
        run(spec, progress=False)
    return len(flights)


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if args and (len(args) != 2 or not all(a.isdigit() for a in args) or not int(args[0]) < int(args[1])):
        print(f"profile_flights: {' '.join(args)!r}; expected SHARE COUNT, integers with 0 <= SHARE < COUNT",
              file=sys.stderr)
        return 2
    share, count = (int(args[0]), int(args[1])) if args else (0, 1)
    fly(share, count)
    return 0


if __name__ == "__main__":
    sys.exit(main())
