"""Print the README's generated figure sections from the model and the analyses.

    python tools/readme_figures.py              # every section
    python tools/readme_figures.py vehicle      # one section: vehicle, scenarios, joint, linear, rk4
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


def _trim(delta_a, delta_s, vehicle=None):
    from parafoil_cosim.models.trim import trim
    return trim(delta_a=delta_a, delta_s=delta_s, mu=MU9, vehicle=vehicle)


def _riser_twist():
    from parafoil_cosim.models.vehicle import DATA_DIR, load_vehicle
    return load_vehicle(DATA_DIR / "toglia135-riser-twist.toml")


def _deg(x, digits=1):
    return f"{round(math.degrees(x), digits) + 0.0:.{digits}f}"      # + 0.0: no "-0.0"


# the seed's figures as ranges (their axes), the quantity and how to read it off a trim
SEED_ROWS = (
    ("`delta_a = 0.24` turn: alpha_p", "5-20 deg (Fig. 9, 11), 8-20 (Fig. 13)", 0.24, 0.0, "alpha"),
    ("glide angle in that turn", "15-35 deg (Fig. 9, 11)", 0.24, 0.0, "gamma"),
    ("canopy pitch theta_p in that turn", "-5..-15 deg (Fig. 9, 11), -6..-14 (Fig. 13)", 0.24, 0.0, "theta"),
    ("sideslip beta_p in that turn", "+-4 deg (Fig. 9, 11), -1..4 (Fig. 13)", 0.24, 0.0, "beta"),
    ("sink rate in that turn (sea level)", "<= 5.0 m/s (Fig. 13), <= 5.3 (Fig. 11)", 0.24, 0.0, "sink"),
    ("r_p in that turn", "15.66 deg/s (Fig. 13's command)", 0.24, 0.0, "r_p"),
    ("`delta_a = 0.12`: r_p, bank, sideslip / those of 0.24", "about half (Fig. 11 text)", 0.12, 0.0, "half"),
    ("`delta_a = 0.05`: glide angle - the glide's", "nearly the same, pre-stall (Fig. 11 text)", 0.05, 0.0,
     "dgamma"),
    ("full symmetric brake: sink rate (sea level)", "about 5 m/s (Fig. 5)", 0.0, 1.0, "sink"),
    ("zero-brake glide: glide angle", "15-30 deg, pre-stall (Fig. 3-4)", 0.0, 0.0, "gamma"),
)


def _seed_value(vehicle, da, ds, what) -> str:
    from parafoil_cosim.models.trim import trim
    t = trim(da, ds, mu=MU9, vehicle=vehicle)
    stall = " post-stall" if t.post_stall else " pre-stall"
    if what == "alpha":
        return f"{_deg(t.alpha_p)} deg{stall}"
    if what == "gamma":
        return f"{_deg(t.gamma)} deg{stall if da == 0.0 else ''}"
    if what == "theta":
        return f"{_deg(t.theta_p)} deg"
    if what == "beta":
        return f"{_deg(t.beta_p)} deg"
    if what == "sink":
        return f"{t.descent_rate:.2f} m/s{stall if ds else ''}"
    if what == "r_p":
        return f"{_deg(t.r_p, 2)} deg/s"
    if what == "half":
        full = trim(0.24, 0.0, mu=MU9, vehicle=vehicle)
        return (f"{t.r_p / full.r_p:.2f}, {t.phi_p / full.phi_p:.2f}, {t.beta_p / full.beta_p:.2f};"
                f"{stall}")
    if what == "dgamma":
        g = trim(0.0, 0.0, mu=MU9, vehicle=vehicle)
        return f"{_deg(t.gamma - g.gamma)} deg{stall}"
    raise ValueError(what)


def _ld_peak(path) -> float:
    from parafoil_cosim.models import aero_construction as ac
    from parafoil_cosim.models.vehicle import read_vehicle_document
    doc = read_vehicle_document(path)
    k = {n: float(e["value"]) for n, e in doc["aero"]["construction"].items()}
    return ac.lift_to_drag_peak(k)[0]


def _munk_rows() -> list:
    """The default's trims with and without the Munk moment of the apparent mass."""
    from dataclasses import replace

    from parafoil_cosim.models.errors import ModelInputError
    from parafoil_cosim.models.trim import trim
    from parafoil_cosim.models.vehicle import default_vehicle
    out = []
    for label, da, ds in TRIM_ROWS:
        cells = []
        for munk in (False, True):
            try:
                t = trim(da, ds, mu=MU9, vehicle=replace(default_vehicle(), munk_moment=munk))
                cells.append(f"{_deg(t.alpha_p)} / {_deg(t.gamma)} deg{'' if t.stable else ' (unstable)'}")
            except ModelInputError:
                cells.append("no trim")
        out.append(f"| {label} | {cells[0]} | {cells[1]} |")
    return out


def _known_differences(v) -> str:
    """Where the default falls outside what the seed says, in numbers."""
    from parafoil_cosim.models.trim import stall_angle, trim
    half, full = trim(0.12, 0.0, mu=MU9, vehicle=v), trim(0.24, 0.0, mu=MU9, vehicle=v)
    a_st = stall_angle(v)
    out = []
    if not half.post_stall:
        out.append(f"the `delta_a = 0.12` turn trims {_deg(a_st - half.alpha_p)} deg below the stall angle "
                   f"({_deg(a_st)} deg, where the lift curve breaks), not past it as the seed says (the stall "
                   f"would have to lie between the mu = 6 deg glide and that turn, "
                   f"{_deg(trim(0.0, 0.0, mu=math.radians(6.0), vehicle=v).alpha_p)} and {_deg(half.alpha_p)} deg, and "
                   f"every construction tried that does so folds the full-brake turn into a deep stall)")
    if not -14.0 <= math.degrees(full.theta_p) <= -6.0:
        out.append(f"the full-brake turn's canopy pitch, {_deg(full.theta_p)} deg, is inside Fig. 9 and 11's "
                   f"-5..-15 deg but not Fig. 13's -6..-14")
    if not out:
        return "Every row above lies inside the seed's ranges."
    return "Known differences from the seed: " + "; ".join(out) + "."


def vehicle() -> str:
    """The default vehicle against the seed's figures (and the previous default), its trims at
    mu = 9 deg, and the Munk-moment option."""
    from parafoil_cosim.models.vehicle import DATA_DIR, DEFAULT_VEHICLE_FILE, load_vehicle
    previous_file = DATA_DIR / "toglia135-previous.toml"
    previous, default = load_vehicle(previous_file), load_vehicle(DEFAULT_VEHICLE_FILE)
    lines = ["The default against what survives of the seed's figures (their axis ranges; sea level,",
             "`mu = 9 deg`; `toglia135-previous.toml` is the first default, kept for comparison):", "",
             "| | paper (figure axes) | previous default | default |", "|---|---|---|---|"]
    for label, paper, da, ds, what in SEED_ROWS:
        lines.append(f"| {label} | {paper} | {_seed_value(previous, da, ds, what)} | "
                     f"{_seed_value(default, da, ds, what)} |")
    lines.append(f"| L/D peak of the tables | about 3.5 (Fig. 2) | {_ld_peak(previous_file):.2f} | "
                 f"{_ld_peak(DEFAULT_VEHICLE_FILE):.2f} |")
    lines += ["", "What the default vehicle does at `mu = 9 deg` (`parafoil-cosim trim ...`):", "",
              "| controls | alpha_p | glide angle | airspeed | heading rate / r_p | stable |",
              "|---|---|---|---|---|---|"]
    for label, da, ds in TRIM_ROWS:
        t = _trim(da, ds)
        stall = "post-stall" if t.post_stall else "pre-stall"
        rates = "0" if da == 0.0 else f"{_deg(t.turn_rate, 2)} / {_deg(t.r_p, 2)} deg/s"
        lines.append(f"| {label} | {_deg(t.alpha_p)} deg ({stall}) | {_deg(t.gamma)} deg | "
                     f"{t.airspeed:.1f} m/s | {rates} | {'yes' if t.stable else 'no'} |")
    lines += ["", _known_differences(default)]
    lines += ["", "The Munk moment of the apparent mass (`[apparent_mass] munk_moment`), alpha_p / glide "
                  "angle:", "", "| controls | without (default) | with |", "|---|---|---|"]
    lines += _munk_rows()
    return "\n".join(lines) + "\n"


def scenarios() -> str:
    """The built-in scenarios' table, its figures from the trims the scenarios settle in."""
    glide, brake = _trim(0.0, 0.0), _trim(0.0, 1.0)
    right, sweep = _trim(0.24, 0.0), [_trim(da, 0.0) for da in (0.05, 0.12, 0.24)]
    twist = _trim(0.24, 0.0, _riser_twist())
    rows = [
        ("`glide`", "sec. IV", f"the stable pre-stall glide: alpha {_deg(glide.alpha_p)} deg, gamma "
                               f"{_deg(glide.gamma)} deg"),
        ("`full-brake`", "Fig. 5-7", f"full brake at 5 s: alpha goes post-stall (to {_deg(brake.alpha_p)} deg), "
                                     f"the glide steepens to {_deg(brake.gamma)} deg"),
        ("`turn-right`, `turn-left`", "Fig. 8-10", f"+-0.24 brake at 5 s: mirrored steady turns, r_p "
                                                   f"{_deg(right.r_p)} deg/s"),
        ("`turn-riser-twist`", "Fig. 8-10", f"`turn-right` with the riser-twist vehicle (plant and onboard model): the "
                                            f"payload turns with the canopy, psi_b - psi_p {_deg(twist.z[4])} deg in the "
                                            f"steady turn (r_p {_deg(twist.r_p)} deg/s)"),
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
    from parafoil_cosim.models import parawing as pw
    wing = pw.load_parawing()
    pg, pt = pw.trim_glide(wing, rho=1.225), pw.trim_turn(wing, 0.04, rho=1.225)
    from parafoil_cosim.models.parawing_control import ParawingOnboard
    w_r, w_psi = ParawingOnboard(wing).design_bandwidths()
    rows += [
        ("`parawing-glide`", "NASA study", f"the 40.2 m keel parawing in the plant's place (system `parawing`, open "
                                           f"loop): the trimmed glide at {pg.glide_speed:.2f} m/s over the ground "
                                           f"(the study: 8.8 m/s), sinking at {pg.sink_rate:.2f} m/s"),
        ("`parawing-turn`", "NASA study", f"the parawing with Delta_L_C/l_k = 0.04 at 5 s: the reels take 2 s, then "
                                          f"a steady turn at {_deg(pt.turn_rate)} deg/s (the study: about 4 deg/s)"),
        ("`parawing-heading`", "NASA study", f"the NDI flies the parawing (its onboard model; omega_r = "
                                             f"{w_r:.3f}, omega_psi = {w_psi:.3f} rad/s from its reels): heading "
                                             f"steps of 30 and -60 deg, the reels at their rate on each step"),
        ("`parawing-landing`", "NASA study", "the study's task with its own vehicle: wind A, the study's site, the "
                                             "landing pattern fitted to the parawing, flown through the reels: it "
                                             "touches down on grass (see \"The NASA parawing\" for the campaigns)"),
        ("`landing-sensors`", "NASA study", "`landing` on what a real system knows (system `parafoil-ndi-sensors`): "
                                            "the typical sensor suite, the wind estimated in flight, the typical "
                                            "brake winch"),
        ("`landing-error-sources`", "NASA study", "`landing` with each error source of the typical suite alone, the "
                                                  "study's knowledge, all together, against the ideal suite (10 "
                                                  "variants; see \"Sensors, wind estimation and actuators\")"),
        ("`parawing-landing-sensors`", "NASA study", "`parawing-landing` on the typical sensor suite (system "
                                                     "`parawing-ndi-sensors`), the parawing's glide as the wind "
                                                     "estimator's airspeed model"),
    ]
    lines = ["| scenario | seed | what it shows with the default vehicle |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines) + "\n"


def _flight(name: str):
    """(time, {state: values}) of a built-in scenario flown with the direct backend."""
    from parafoil_cosim.models.dynamics import STATE_NAMES
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario

    res = run(load_scenario(name).with_overrides(backend="direct"), progress=False)
    return res.time, {n: res[f"parafoil.{n}"] for n in STATE_NAMES}


def joint() -> str:
    """The payload's yaw in `turn-right` (free joint) and `turn-riser-twist`, flown."""
    import numpy as np

    def heading_rate(x, body):
        phi, theta, q, r = (x[f"{n}_{body}"] for n in ("phi", "theta", "q", "r"))
        return (q * np.sin(phi) + r * np.cos(phi)) / np.cos(theta)

    t, x = _flight("turn-right")
    if np.max(np.abs(x["r_b"] - x["r_b"][0])) >= 1e-12:
        raise SystemExit("turn-right: the payload's yaw rate is no longer conserved")
    psi_p, psi_b = np.unwrap(x["psi_p"]), np.unwrap(x["psi_b"])
    rate, tilt = heading_rate(x, "p"), np.arccos(np.cos(x["phi_b"]) * np.cos(x["theta_b"]))
    m = t >= 20.0
    phi = x["phi_b"][m] - x["phi_b"][m].mean()
    i = np.flatnonzero((phi[:-1] < 0.0) & (phi[1:] >= 0.0))
    up = t[m][i] - phi[i] * (t[m][i + 1] - t[m][i]) / (phi[i + 1] - phi[i])
    periods, turns, coning = [], [], []
    for a, b in zip(up[:-1], up[1:]):
        w = (t >= a) & (t < b)
        periods.append(b - a)
        turns.append(2.0 * math.pi / rate[w].mean())
        coning.append(2.0 * math.pi / (rate[w].mean() * math.cos(tilt[w].mean())))
    span = lambda v: f"{min(v):.1f}-{max(v):.1f} s"  # noqa: E731
    text = (f"Flown (`--backend direct`, 100 s): in `turn-right` the payload's `r_b` stays at its initial "
            f"value (to 1e-12 rad/s) and `psi_b` spans {_deg(np.ptp(psi_b), 0)} deg while `psi_p` winds "
            f"through {_deg(psi_p[-1] - psi_p[0], 0)} deg; `phi_b` swings between "
            f"{_deg(x['phi_b'][m].min())} and {_deg(x['phi_b'][m].max())} deg with periods of {span(periods)} "
            f"(`2 pi / (Omega cos beta)`: {span(coning)}; the turn periods {span(turns)}).")
    t, x = _flight("turn-riser-twist")
    dpsi = np.unwrap(x["psi_b"]) - np.unwrap(x["psi_p"])
    twist = _trim(0.24, 0.0, _riser_twist()).z[4]
    late = np.max(np.abs(dpsi[t >= 35.0] - twist))
    text += (f" In `turn-riser-twist` `psi_b - psi_p` peaks at {_deg(np.max(np.abs(dpsi)))} deg in the turn "
             f"entry and stays within {math.degrees(late):.3f} deg of its steady-turn trim value "
             f"({_deg(twist)} deg) after 35 s.")
    import textwrap
    return "\n".join(textwrap.wrap(text, 96)) + "\n"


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


def fmu_linear() -> str:
    """The FMU-level linear analysis of our FMUs (built here) beside the model-level sampled-data
    analysis at the same step, coupling and operating points, and the step-response fallback."""
    import tempfile

    from parafoil_cosim.fmus.build import build_fmus
    from parafoil_cosim.orchestration.fmu_linear import FmuAnalysis, FmuLinearConfig
    from parafoil_cosim.orchestration.linear import Analysis, LinearConfig
    h = 0.01
    with tempfile.TemporaryDirectory() as d:
        build_fmus(d, names=["WindAtmosphere", "NDIController", "Parafoil9DOF"])
        snap = FmuAnalysis(FmuLinearConfig(fmu_dir=d)).report()
        steps = FmuAnalysis(FmuLinearConfig(fmu_dir=d, method="steps")).report()
    g, t = snap["operating_points"]["glide"], snap["operating_points"]["turn"]
    mg = Analysis(LinearConfig(rho=g["rho"]))
    mt = Analysis(LinearConfig(rho=t["rho"], turn_delta_a=t["delta_a"]))
    s = mg.sampled(h, "gauss-seidel")
    dom, dom_t = mg.sampled_dominant_poles(h), mt.sampled_dominant_poles(h)

    def poles(ps):
        ps = [complex(*p) if not isinstance(p, complex) else p for p in ps]
        return ", ".join(f"{p.real:.3f} +- {abs(p.imag):.3f}j" if abs(p.imag) > 1e-9 else f"{p.real:.3f}"
                         for p in ps if p.imag >= -1e-9 or abs(p.imag) <= 1e-9)

    def rel(a, b):
        return f"{100 * (a / b - 1):+.3f} %"

    rows = [("inner loop `r_cmd -> r_p` bandwidth, glide [rad/s]", s["inner_bandwidth"],
             snap["inner"]["bandwidth"], steps["inner"]["bandwidth"]),
            ("inner loop bandwidth, steady turn [rad/s]", mt.sampled_turn_bandwidth(h),
             snap["inner_turn"]["bandwidth"], steps["inner_turn"]["bandwidth"]),
            ("heading loop gain crossover [rad/s]", s["outer_crossover"], snap["outer"]["crossover"],
             steps["outer"]["crossover"])]
    lines = ["| figure (h = 0.01 s, Gauss-Seidel) | model level (Python models, sampled) | FMUs, snapshots and pulses "
             "| FMUs, step fallback |", "|---|---|---|---|"]
    for name, m, a, b in rows:
        lines.append(f"| {name} | {m:.4f} | {a:.4f} ({rel(a, m)}) | {b:.4f} ({rel(b, m)}) |")
    pm = s["outer_phase_margin_deg"]
    lines.append(f"| its phase margin [deg] | {pm:.3f} | {snap['outer']['phase_margin_deg']:.3f} "
                 f"({snap['outer']['phase_margin_deg'] - pm:+.3f} deg) | {steps['outer']['phase_margin_deg']:.3f} "
                 f"({steps['outer']['phase_margin_deg'] - pm:+.3f} deg) |")
    for name, m, key in (("dominant poles, inner loop (glide) [1/s]", dom["inner"], "inner"),
                         ("dominant poles, inner loop (turn) [1/s]", dom_t["inner_turn"], "inner_turn"),
                         ("dominant poles, heading loop closed [1/s]", dom["outer"], "outer")):
        lines.append(f"| {name} | {poles(m)} | {poles(snap[key]['dominant_poles'])} | "
                     f"{poles(steps[key]['dominant_poles'])} |")
    zd, zdt = snap["zero_dynamics"], snap["zero_dynamics_turn"]
    n_model = len(mg.zero_dynamics("yaw_rate")["modes"]), len(mt.zero_dynamics("turn")["modes"])
    lines.append(f"| zero-dynamics modes identified, glide / turn | {n_model[0]} / {n_model[1]} (all, continuous) | "
                 f"{len(zd['modes'])} / {len(zdt['modes'])}, slowest {zd['max_real']:.3f} / {zdt['max_real']:.3f} 1/s "
                 f"| not identified |")
    worst = max(abs(steps[k][f] / r - 1) for k, f, r in (("inner", "bandwidth", s["inner_bandwidth"]),
                                                         ("outer", "crossover", s["outer_crossover"])))
    text = (f"\nOperating points as the FMUs flew them: the glide after {g['time']:g} s (rho {g['rho']:.4f} kg/m3), "
            f"the turn at r_cmd {t['r_cmd_deg_s']:.3f} deg/s (rho {t['rho']:.4f} kg/m3, delta_a {t['delta_a']:.4f}); "
            f"the model-level analysis at the same densities and turn. Snapshot experiments: "
            f"{snap['runs']} runs of {snap['experiments'][0]['steps']} steps, pulse amplitude "
            f"{snap['experiments'][0]['amplitude']:.0e}, the largest distortion "
            f"{max(e['distortion'] for e in snap['experiments']):.1e}. The step fallback is within "
            f"{100 * worst:.1f} % on the bandwidth and crossover and "
            f"{abs(steps['outer']['phase_margin_deg'] - pm):.2f} deg on the phase margin.\n")
    return "\n".join(lines) + "\n" + text


def rk4() -> str:
    """The plant's RK4 step limit at the trimmed glide, as the FMU computes it."""
    from parafoil_cosim.models.dynamics import model_params
    from parafoil_cosim.models.integrators import RK4_REAL_AXIS_LIMIT, SubstepGuard, plant_step_limit
    from parafoil_cosim.models.vehicle import default_vehicle

    glide = _trim(0.0, 0.0)
    params = model_params(default_vehicle().with_rigging(MU9))
    limit, lam = plant_step_limit(glide.state_list(0.0, 0.0, 1000.0, 0.0), [0.0, 0.0, 0.0, 0.0, 0.0, 1.225],
                                  params)
    mode = (f"{lam.real:.1f} 1/s" if abs(lam.imag) < 1e-9 else
            f"{lam.real:.2f} +- {abs(lam.imag):.2f}j 1/s, whose step leaves RK4's stability region first")
    return (f"At the trimmed glide the limit is {limit:.3f} s (the limiting mode at {mode}; "
            f"`|lambda h| <= {RK4_REAL_AXIS_LIMIT:.4f}` on the real axis), so a sub-step is at most "
            f"{SubstepGuard.MARGIN * limit:.3f} s there.\n")


def bifurcation() -> str:
    """The special points of the default vehicle's straight-glide branches, mu -12..15 deg
    (the seed's Fig. 3-4 span -10..15), each with its simulation on both sides."""
    from parafoil_cosim.models.vehicle import default_vehicle
    from parafoil_cosim.orchestration.bifurcation import bifurcation_diagram, confirm_diagram
    v = default_vehicle()
    d = confirm_diagram(bifurcation_diagram(vehicle=v, mu_from=math.radians(-12.0),
                                            mu_to=math.radians(15.0)), v)
    lines = ["Special points of the default vehicle's straight glides, `mu` from -12 to 15 deg "
             "(the seed's Fig. 3-4 span -10..15; `parafoil-cosim bifurcation --mu-from -12`), each simulated "
             "on both sides:", "",
             "| brake | kind | mu | alpha_p / glide angle | critical eigenvalues | stable side | simulation |",
             "|---|---|---|---|---|---|---|"]
    order = {"zero": 0, "half": 1, "full": 2}
    for sp in sorted(d.special, key=lambda q: (order.get(q.brake, 3), q.mu)):
        if sp.kind == "hopf":
            eig = f"+-{sp.frequency:.3f}j 1/s (period {sp.period:.2f} s)"
        elif sp.kind == "table_end":
            eig = "the tables' end (alpha 80 deg)"
        else:
            eig = f"{sp.critical[0][0]:.1e} 1/s" if sp.critical else "-"
        conf = sp.confirmation.summary if sp.confirmation is not None else "-"
        lines.append(f"| {sp.brake} | {sp.kind} | {_deg(sp.mu, 2)} deg | {_deg(sp.alpha_p)} / "
                     f"{_deg(sp.gamma)} deg | {eig} | {sp.stable_side or '-'} | {conf} |")
    if not d.special:
        lines.append("| - | none found | | | | | |")
    return "\n".join(lines) + "\n"


def sensors() -> str:
    """The sensor suites of models.sensors, each figure with where it comes from."""
    from dataclasses import fields

    from parafoil_cosim.models import sensors as sn
    names = [n for n in sn.SUITE_NAMES if n != "ideal"]
    lines = ["| figure | source | " + " | ".join(names) + " | unit | where the typical and degraded values come from |",
             "|---|---|" + "---|" * len(names) + "---|---|"]
    for f in fields(sn.SensorSuite):
        vals = []
        for n in names:
            v = getattr(sn.SUITES[n], f.name)
            unit = sn.FIGURE_UNITS.get(f.name, "")
            if isinstance(v, bool):
                vals.append("yes" if v else "no")
            elif isinstance(v, str):
                vals.append(v)
            elif unit in ("rad", "rad/s"):
                vals.append(f"{math.degrees(v):g}")
            else:
                vals.append(f"{v:g}")
        unit = {"rad": "deg", "rad/s": "deg/s"}.get(sn.FIGURE_UNITS.get(f.name, ""), sn.FIGURE_UNITS.get(f.name, ""))
        lines.append(f"| `{f.name}` | {sn.FIGURE_SOURCE[f.name]} | " + " | ".join(vals)
                     + f" | {unit} | {sn.figure_source(f.name)} |")
    return "\n".join(lines) + "\n"


SECTIONS = {"vehicle": vehicle, "bifurcation": bifurcation, "scenarios": scenarios, "joint": joint, "linear": linear, "rk4": rk4,
            "sensors": sensors, "fmu_linear": fmu_linear}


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
