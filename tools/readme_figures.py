"""Print the README's generated figure sections from the model and the analyses.

    python tools/readme_figures.py              # every section
    python tools/readme_figures.py vehicle      # one section: vehicle, scenarios, linear
    python tools/readme_figures.py --write      # rewrite them in README.md

Each section sits in the README between ``<!-- figures:NAME:begin -->`` and
``<!-- figures:NAME:end -->``; a test regenerates them and compares, so a figure the README
states is the one the code gives (measured speeds and campaign statistics are not here: they
come from the benchmarks and the campaign command, and say so).
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MU9 = math.radians(9.0)

# the controls of the default vehicle's trim table, and how the README names them
TRIM_ROWS = (("no brake", 0.0, 0.0), ("full symmetric brake", 0.0, 1.0), ("`delta_a = 0.05`", 0.05, 0.0),
             ("`delta_a = 0.12`", 0.12, 0.0), ("`delta_a = 0.24`", 0.24, 0.0))


def _trim(delta_a, delta_s):
    from parafoil_cosim.models.trim import trim
    return trim(delta_a=delta_a, delta_s=delta_s, mu=MU9)


def _deg(x, digits=1):
    return f"{math.degrees(x):.{digits}f}"


def _calibration_scale() -> str:
    """The factor on the Snowflake Cn_da, as the vehicle file states it."""
    from parafoil_cosim.models.vehicle import DEFAULT_VEHICLE_FILE
    m = re.search(r"Cn_da = \{[^}]*x ([0-9.]+) so that", DEFAULT_VEHICLE_FILE.read_text())
    if not m:
        raise SystemExit("the vehicle file no longer states the Cn_da calibration factor")
    return m.group(1)


def vehicle() -> str:
    """The calibration paragraph and the trim table of the default vehicle at mu = 9 deg."""
    turn = _trim(0.24, 0.0)
    lines = [
        f"**Calibration.** The lateral control derivatives `Cn_da`, `Cl_da` are the Snowflake values",
        f"(their ratio kept) multiplied by {_calibration_scale()} so that in the steady full asymmetric "
        f"brake turn",
        f"(`delta_a = 0.24`, `mu = 9 deg`, sea-level density) the canopy yaw rate `r_p` reaches the",
        f"seed's 15.66 deg/s: that is the yaw-rate command of the seed's Fig. 13, chosen there to match",
        f"the open-loop full-brake turn (the trim gives {_deg(turn.r_p, 2)} deg/s). The heading rate of "
        f"that turn is {_deg(turn.turn_rate, 1)} deg/s",
        f"(`psi_dot = r_p / (cos phi cos theta)` with the canopy banked {_deg(turn.phi_p)} deg and pitched "
        f"{_deg(turn.theta_p)} deg).",
        "",
        "What the default vehicle does at `mu = 9 deg` (`parafoil-cosim trim ...`):",
        "",
        "| controls | alpha_p | glide angle | airspeed | heading rate / r_p | stable |",
        "|---|---|---|---|---|---|",
    ]
    rows = []
    for label, da, ds in TRIM_ROWS:
        t = _trim(da, ds)
        stall = "post-stall" if t.post_stall else "pre-stall"
        rates = "0" if da == 0.0 else f"{_deg(t.turn_rate, 2)} / {_deg(t.r_p, 2)} deg/s"
        lines.append(f"| {label} | {_deg(t.alpha_p)} deg ({stall}) | {_deg(t.gamma)} deg | "
                     f"{t.airspeed:.1f} m/s | {rates} | {'yes' if t.stable else 'no'} |")
    lo, hi = _turn_fold()
    lines += ["", "At zero brake the pre-stall glide is the only trim (the strong nose-down post-stall pitching",
              "moment of the construction removes the deep-stall branch), so the vehicle recovers to the",
              f"glide when a turn ends; between `delta_a` of {lo:.3f} and {hi:.3f} the pre-stall turn branch",
              "folds and the turn goes post-stall, as the seed describes."]
    ld_tables, ld_linear = _lift_to_drag()
    lines += ["", f"Known differences from the seed: the tables' L/D peaks at {ld_tables:.2f} (the seed's Fig. 2 "
                  f"near 3.5; the linear model alone peaks at {ld_linear:.2f} before the stall blend cuts it)."]
    return "\n".join(lines) + "\n"


def _turn_fold(lo: float = 0.05, hi: float = 0.24, resolution: float = 0.005) -> tuple[float, float]:
    """The delta_a interval (of width `resolution`) where the followed turn trim jumps from the
    pre-stall branch to the post-stall one (angle of attack up by more than 5 deg)."""
    a_lo = _trim(lo, 0.0).alpha_p
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if _trim(mid, 0.0).alpha_p - a_lo > math.radians(5.0):
            hi = mid
        else:
            lo = mid
    return lo, hi


def _lift_to_drag() -> tuple[float, float]:
    """The peak L/D of the default vehicle's zero-brake tables, and of the linear model they are
    constructed from (tools/construct_aero_tables.py) before its stall blend."""
    import importlib.util

    from parafoil_cosim.models.vehicle import default_vehicle

    t = default_vehicle().tables
    tables = max(cl / cd for cl, cd in zip(t.CL[0], t.CD[0]))
    spec = importlib.util.spec_from_file_location("construct", ROOT / "tools" / "construct_aero_tables.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    k = mod.CONSTRUCTION
    linear = max((k["CL0"] + k["CLalpha"] * a) / (k["CD0"] + k["CD_lines"] + k["CDalpha2"] * a * a)
                 for a in (i * 1e-5 for i in range(0, 100001)))
    return tables, linear


def scenarios() -> str:
    """The built-in scenarios' table, its figures from the trims the scenarios settle in."""
    glide, brake = _trim(0.0, 0.0), _trim(0.0, 1.0)
    right, sweep = _trim(0.24, 0.0), [_trim(da, 0.0) for da in (0.05, 0.12, 0.24)]
    rows = [
        ("`glide`", "sec. IV", f"the stable pre-stall glide: alpha {_deg(glide.alpha_p)} deg, gamma "
                               f"{_deg(glide.gamma)} deg"),
        ("`full-brake`", "Fig. 5-7", f"full brake at 5 s: alpha goes post-stall (to {_deg(brake.alpha_p)} deg), "
                                     f"the glide steepens to {_deg(brake.gamma)} deg"),
        ("`turn-right`, `turn-left`", "Fig. 8-10", f"+-0.24 brake at 5 s: mirrored steady turns, r_p "
                                                   f"{_deg(right.r_p)} deg/s"),
        ("`turn-sweep`", "Fig. 11", f"delta_a 0.05 / 0.12 / 0.24: a {'post' if sweep[0].post_stall else 'pre'}-stall "
                                    f"turn at {_deg(sweep[0].r_p)} deg/s, then turns at {_deg(sweep[1].r_p)} and "
                                    f"{_deg(sweep[2].r_p)} deg/s "
                                    f"({'post' if sweep[1].post_stall else 'pre'}-stall, "
                                    f"{'post' if sweep[2].post_stall else 'pre'}-stall)"),
        ("`turn-rate`", "Fig. 13", "NDI yaw-rate command 15.66 deg/s: settles on the rate of the open-loop "
                                   "full-brake turn"),
        ("`heading-tracking` (default)", "Fig. 14", "heading steps 0, 90, -45, 45, 0 deg: each followed as the "
                                                    "omega_r = 5 / omega_psi = 2 cascade predicts, the brake "
                                                    "saturating on large steps"),
        ("`landing`", "NASA study", "guided landing in wind A from 600 m, 500 m upwind: home, lose height, turn "
                                    "into the wind, touchdown at 9.1 m"),
    ]
    lines = ["| scenario | seed | what it shows with the default vehicle |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines) + "\n"


def _linear_docs():
    from parafoil_cosim.models.controller import NDIConfig
    from parafoil_cosim.orchestration.linear import LinearConfig, analyse

    ours = analyse(LinearConfig())
    seed = analyse(LinearConfig(ndi=NDIConfig(omega_d=0.0)))
    return ours, seed


def _pct(x):
    return f"{100.0 * x:+.1f} %"


def linear() -> str:
    """The figures of the linear analysis (the default controller, and the seed's law with
    omega_d = 0 where the README compares them)."""
    ours, seed = _linear_docs()
    inner, outer, zd = ours["inner"], ours["outer"], ours["zero_dynamics"]
    pole = outer["poles"][0]
    lh, lh_seed = ours["sampled_largest_h"], seed["sampled_largest_h"]
    rob = {r["factor"]: r for r in ours["robustness"]}
    rob_seed = {r["factor"]: r for r in seed["robustness"]}
    n_zd = len(zd["modes"])
    observer = [m for m in zd["modes"] if abs(m[1]) == 0.0 and m[0] < -20.0]

    def seed_verdict(f):
        r = rob_seed[f]["inner"]
        return "unstable" if not r["stable"] else f"DC gain {r['dc_gain']:.2f}"

    lines = [
        "| figure | the analysis | the design (ideal loops) |",
        "|---|---|---|",
        f"| inner loop `r_cmd -> r_p`: bandwidth (-3 dB), glide / turn | {inner['bandwidth']:.3f} / "
        f"{ours['inner_turn']['bandwidth']:.3f} rad/s | {inner['design']:.3f} rad/s (`omega_r/(s + omega_r)`, "
        f"omega_r = {ours['omega_r']:g}) |",
        f"| outer loop broken at the heading error: gain crossover | {outer['crossover']:.3f} rad/s | "
        f"{outer['design']:.3f} rad/s (the ideal cascade, {100 * (1 - outer['design'] / ours['omega_psi']):.1f} % "
        f"below omega_psi = {ours['omega_psi']:g}) |",
        f"| its phase margin | {outer['phase_margin_deg']:.1f} deg | {outer['design_phase_margin_deg']:.1f} deg |",
        f"| closed loop `psi_cmd -> psi_p`: poles, bandwidth | {pole[0]:.2f} +- {abs(pole[1]):.2f}j 1/s, "
        f"{outer['closed_loop_bandwidth']:.2f} rad/s | {outer['design_poles'][0][0]:.2f} +- "
        f"{abs(outer['design_poles'][0][1]):.2f}j 1/s, {outer['design_closed_loop_bandwidth']:.2f} rad/s |",
        f"| zero dynamics (modes of the plant the inner loop leaves, structural ones apart) | {n_zd} modes, "
        f"{'all stable' if zd['stable'] else 'NOT all stable'}, the slowest at {zd['max_real']:.3f} 1/s"
        + (f"; the disturbance observer's at {observer[0][0]:.0f} 1/s" if observer else "") + " | - |",
        f"| largest communication step with both loops within {100 * ours['tolerance']:.0f} % of design, "
        f"Gauss-Seidel / Jacobi | {lh['gauss-seidel']['h']:.3f} / {lh['jacobi']['h']:.3f} s (the seed's static law, "
        f"`--omega-d 0`: {lh_seed['gauss-seidel']['h']:.3f} / {lh_seed['jacobi']['h']:.3f} s) | - |",
    ]
    lo, hi = rob[0.8], rob[1.2]
    ok = all(r["ok"] for r in (lo, hi))
    lines.append(
        f"| robustness, onboard Cn_da and Cl_da x 0.8 / x 1.2: inner bandwidth, heading crossover | "
        f"{_pct(lo['inner']['relative_error'])} / {_pct(hi['inner']['relative_error'])}, "
        f"{_pct(lo['outer']['relative_error'])} / {_pct(hi['outer']['relative_error'])}; "
        f"{'every design check passed' if ok else 'NOT every design check passed'} (the seed's law: x 0.8 "
        f"{seed_verdict(0.8)}, x 1.2 {seed_verdict(1.2)}) | within "
        f"{100 * ours['tolerance']:.0f} % |")
    return "\n".join(lines) + "\n"


def rk4() -> str:
    """The plant's RK4 step limit at the trimmed glide, as the FMU computes it."""
    from parafoil_cosim.models.dynamics import model_params
    from parafoil_cosim.models.integrators import RK4_REAL_AXIS_LIMIT, SubstepGuard, plant_step_limit
    from parafoil_cosim.models.vehicle import default_vehicle

    glide = _trim(0.0, 0.0)
    params = model_params(default_vehicle().with_rigging(MU9))
    limit, lam = plant_step_limit(glide.state_list(0.0, 0.0, 1000.0, 0.0), [0.0, 0.0, 0.0, 0.0, 0.0, 1.225],
                                  params)
    return (f"At the trimmed glide the limit is {limit:.3f} s (the fastest mode at {lam.real:.1f} 1/s; "
            f"`|lambda h| <= {RK4_REAL_AXIS_LIMIT:.4f}` on the real axis), so a sub-step is at most "
            f"{SubstepGuard.MARGIN * limit:.3f} s there.\n")


SECTIONS = {"vehicle": vehicle, "scenarios": scenarios, "linear": linear, "rk4": rk4}


def block(name: str) -> re.Pattern:
    return re.compile(rf"(<!-- figures:{name}:begin -->\n)(.*?)(<!-- figures:{name}:end -->)", re.S)


def write(names) -> None:
    text = README.read_text()
    for name in names:
        pattern = block(name)
        if not pattern.search(text):
            raise SystemExit(f"README.md has no figures:{name} section")
        body = SECTIONS[name]()
        text = pattern.sub(lambda m: m.group(1) + body + m.group(3), text)
    README.write_text(text)


def main(argv) -> int:
    names = [a for a in argv if not a.startswith("--")] or list(SECTIONS)
    unknown = [n for n in names if n not in SECTIONS]
    if unknown:
        print(f"unknown section(s) {unknown}; expected {list(SECTIONS)}", file=sys.stderr)
        return 2
    if "--write" in argv:
        write(names)
        return 0
    for n in names:
        print(f"<!-- figures:{n}:begin -->\n{SECTIONS[n]()}<!-- figures:{n}:end -->\n")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
