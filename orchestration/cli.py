"""The `parafoil-cosim` command line.

Degrees appear only here (arguments and reports); everything below works in SI units.
Errors from bad input are printed as one line naming the value, with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from ..models.errors import ModelInputError, VehicleFileError

EXIT_BAD_INPUT = 2


def _finite(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return v


# ----- trim ------------------------------------------------------------------------------

def _cmd_trim(args) -> int:
    from ..models.trim import trim
    from ..models.vehicle import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    result = trim(delta_a=args.delta_a, delta_s=args.delta_s, mu=math.radians(args.mu),
                  vehicle=vehicle, rho=args.rho)
    d = result.as_dict()
    d["post_stall"] = result.post_stall
    d["vehicle"] = vehicle.name
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    kind = "straight glide" if abs(result.turn_rate) < 1e-9 else "steady turn"
    rows = [
        ("vehicle", vehicle.name, ""),
        ("controls", f"delta_s = {args.delta_s:g}, delta_a = {args.delta_a:g}", ""),
        ("rigging angle mu", f"{args.mu:.3f}", "deg"),
        ("trim", f"{kind}, {'post-stall' if result.post_stall else 'pre-stall'}", ""),
        ("alpha_p", f"{d['alpha_p_deg']:.3f}", "deg"),
        ("beta_p", f"{d['beta_p_deg']:.3f}", "deg"),
        ("airspeed", f"{d['airspeed']:.3f}", "m/s"),
        ("glide angle gamma", f"{d['gamma_deg']:.3f}", "deg"),
        ("descent rate", f"{d['descent_rate']:.3f}", "m/s"),
        ("turn rate", f"{d['turn_rate_deg_s']:.3f}", "deg/s"),
        ("turn radius", "-" if d["turn_radius"] is None else f"{d['turn_radius']:.1f}", "m"),
        ("bank canopy / payload", f"{d['phi_p_deg']:.3f} / {d['phi_b_deg']:.3f}", "deg"),
        ("pitch canopy / payload", f"{d['theta_p_deg']:.3f} / {d['theta_b_deg']:.3f}", "deg"),
        ("joint force (N, E, D)", ", ".join(f"{f:.1f}" for f in d["joint_force_N"]), "N"),
        ("stable", "yes" if result.stable else "NO", ""),
    ]
    w = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"  {name:<{w}}  {value} {unit}".rstrip())
    print("  eigenvalues (1/s), neutral modes removed:")
    for re_, im in d["eigenvalues"]:
        print(f"    {re_:+10.4f} {im:+10.4f}j")
    if d["neutral_eigenvalues"]:
        print(f"  neutral modes: {len(d['neutral_eigenvalues'])} (payload spin about its link: "
              f"the joint has no yaw stiffness)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="parafoil-cosim",
        description="Guided parafoil-payload co-simulation: 9-DOF dynamics, wind/atmosphere, "
                    "NDI control, FMUs, analyses and campaigns.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    t = sub.add_parser("trim", help="steady glide or turn of the 9-DOF model and its stability",
                       description="Trim the 9-DOF parafoil-payload model in still air at the given "
                                   "brakes and rigging angle; print the trim and the eigenvalues.")
    t.add_argument("--delta-s", type=_finite, default=0.0, metavar="X",
                   help="symmetric brake, 0 (none) .. 1 (full) (default 0)")
    t.add_argument("--delta-a", type=_finite, default=0.0, metavar="Y",
                   help="asymmetric brake d/c, -0.24 .. 0.24, positive = right brake (default 0)")
    t.add_argument("--mu", type=_finite, default=9.0, metavar="DEG",
                   help="rigging angle in degrees, positive nose down (default 9)")
    t.add_argument("--rho", type=_finite, default=1.225, metavar="KG_M3",
                   help="air density in kg/m3 (default 1.225, sea level)")
    t.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle file (TOML); default: the built-in 135 kg vehicle")
    t.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    t.set_defaults(func=_cmd_trim)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except (ModelInputError, VehicleFileError) as exc:
        print(f"parafoil-cosim {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
