"""The `parafoil-cosim` command line.

Degrees appear only here (arguments and reports); everything below works in SI units.
Errors from bad input are printed as one line naming the value, with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from ..models.errors import ModelInputError, VehicleFileError
from .argtypes import finite_float

EXIT_BAD_INPUT = 2


# ----- trim ------------------------------------------------------------------------------

PARAWING_NAMES = {"parawing": "parawing40", "parawing40": "parawing40", "parawing7": "parawing7"}


def _trim_vehicle(spec):
    """("parafoil" | "parawing", vehicle) of --vehicle: None (the built-in parafoil), a parawing
    name (parawing = parawing40, parawing7) or a vehicle file, told apart by its content."""
    from ..models.vehicle import load_vehicle, read_vehicle_document
    if spec is None:
        return "parafoil", load_vehicle(None)
    if spec.strip().lower() in PARAWING_NAMES:
        from ..models.parawing import load_parawing
        return "parawing", load_parawing(PARAWING_NAMES[spec.strip().lower()])
    doc = read_vehicle_document(spec)
    if "wing" in doc and "controls" in doc:
        from ..models.parawing import load_parawing
        return "parawing", load_parawing(spec)
    return "parafoil", load_vehicle(spec)


def _cmd_trim_parawing(args, vehicle) -> int:
    from ..models import parawing as pw
    if args.delta_s != 0.0:
        raise ModelInputError(f"--delta-s = {args.delta_s:g}: the parawing has no symmetric brake (its "
                              f"lateral control is --delta-a, Delta_L/l_k)")
    dL = args.delta_a
    if abs(dL) > vehicle.delta_L_max:
        raise ModelInputError(f"--delta-a = {dL:g} is outside the parawing's travel Delta_L/l_k in "
                              f"[-{vehicle.delta_L_max:g}, {vehicle.delta_L_max:g}]")
    if not (0.05 <= args.rho <= 2.0):
        raise ModelInputError(f"--rho = {args.rho:g} kg/m3 is outside [0.05, 2] kg/m3")
    t = pw.trim_turn(vehicle, dL, rho=args.rho) if dL != 0.0 else pw.trim_glide(vehicle, rho=args.rho)
    deg = math.degrees
    straight = abs(t.turn_rate) < 1e-9
    d = {"vehicle": vehicle.name, "configuration": vehicle.configuration, "delta_L": t.delta_L,
         "delta_l": t.delta_l, "rho": args.rho, "airspeed": t.V_R, "alpha_deg": deg(t.alpha),
         "beta_deg": deg(t.beta), "glide_speed": t.glide_speed, "sink_rate": t.sink_rate,
         "glide_angle_deg": deg(t.glide_angle), "turn_rate_deg_s": deg(t.turn_rate),
         "turn_radius": None if straight else t.turn_radius, "phi_deg": deg(t.phi), "theta_deg": deg(t.theta),
         "body_rates_deg_s": [deg(t.p), deg(t.q), deg(t.r)], "stable": t.stable,
         "eigenvalues": [[e.real, e.imag] for e in t.eigenvalues], "residual": t.residual}
    if args.json:
        print(json.dumps(d, indent=2))
        return 0
    rows = [
        ("vehicle", f"{vehicle.name} (parawing, configuration {vehicle.configuration})", ""),
        ("controls", f"Delta_L/l_k = {dL:g}, Delta_l/l_k = 0", ""),
        ("trim", "straight glide" if straight else "steady turn", ""),
        ("alpha", f"{d['alpha_deg']:.3f}", "deg"),
        ("beta", f"{d['beta_deg']:.3f}", "deg"),
        ("airspeed", f"{t.V_R:.3f}", "m/s"),
        ("glide angle gamma", f"{d['glide_angle_deg']:.3f}", "deg"),
        ("descent rate", f"{t.sink_rate:.3f}", "m/s"),
        ("turn (heading) rate", f"{d['turn_rate_deg_s']:.3f}", "deg/s"),
        ("turn radius", "-" if straight else f"{t.turn_radius:.1f}", "m"),
        ("bank / pitch", f"{d['phi_deg']:.3f} / {d['theta_deg']:.3f}", "deg"),
        ("body rates p, q, r", ", ".join(f"{a:.3f}" for a in d["body_rates_deg_s"]), "deg/s"),
        ("stable", "yes" if t.stable else "NO", ""),
    ]
    _print_trim(rows, "eigenvalues (1/s) of u, v, w, p, q, r, phi, theta:", d["eigenvalues"])
    return 0


def _print_trim(rows, eigen_title: str, eigenvalues) -> None:
    """A trim's (name, value, unit) rows aligned, then its eigenvalues."""
    w = max(len(r[0]) for r in rows)
    for name, value, unit in rows:
        print(f"  {name:<{w}}  {value} {unit}".rstrip())
    print(f"  {eigen_title}")
    for re_, im in eigenvalues:
        print(f"    {re_:+10.4f} {im:+10.4f}j")


def _cmd_trim(args) -> int:
    from ..models.trim import trim

    kind, vehicle = _trim_vehicle(args.vehicle)
    if kind == "parawing":
        return _cmd_trim_parawing(args, vehicle)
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
        ("turn (heading) rate", f"{d['turn_rate_deg_s']:.3f}", "deg/s"),
        ("canopy yaw rate r_p", f"{d['r_p_deg_s']:.3f}", "deg/s"),
        ("turn radius", "-" if d["turn_radius"] is None else f"{d['turn_radius']:.1f}", "m"),
        ("bank canopy / payload", f"{d['phi_p_deg']:.3f} / {d['phi_b_deg']:.3f}", "deg"),
        ("pitch canopy / payload", f"{d['theta_p_deg']:.3f} / {d['theta_b_deg']:.3f}", "deg"),
        ("joint force (N, E, D)", ", ".join(f"{f:.1f}" for f in d["joint_force_N"]), "N"),
        ("stable", "yes" if result.stable else "NO", ""),
    ]
    _print_trim(rows, "eigenvalues (1/s), neutral modes removed:", d["eigenvalues"])
    if d["neutral_eigenvalues"]:
        print(f"  neutral modes: {len(d['neutral_eigenvalues'])} (payload spin about its link: "
              f"the joint has no yaw stiffness)")
    return 0


# ----- run -------------------------------------------------------------------------------

def _is_record(ref) -> bool:
    """Whether `ref` names a summary.json of a run (a JSON file with a "run" record)."""
    from .files import is_file
    if not isinstance(ref, str) or not ref.lower().endswith(".json") or not is_file(ref):
        return False
    try:
        doc = json.loads(Path(ref).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and "run" in doc


def _cmd_run(args) -> int:
    from .master import CoSimError
    from .runner import replay, run_scenario
    from .runspec import RunSpecError
    from .scenarios import load_scenario

    progress = None if not args.no_progress else False
    if _is_record(args.scenario):
        given = [opt for opt, v in (("--set", args.set), ("--step", args.step), ("--stop", args.stop),
                                    ("--output-interval", args.output_interval), ("--coupling", args.coupling),
                                    ("--backend", args.backend), ("--fmi-version", args.fmi_version)) if v]
        if given:
            raise RunSpecError(f"{args.scenario} is a recorded run, replayed as recorded: {', '.join(given)} "
                               f"cannot be given with it (write a scenario file to change it)")
        run = lambda: replay(args.scenario, Path(args.out), fmus=args.fmus, allow_changes=args.allow_changes,  # noqa: E731
                             progress=progress)
    else:
        if args.allow_changes:
            raise RunSpecError("--allow-changes applies to the replay of a recorded run (a summary.json) only")
        spec = load_scenario(args.scenario).with_overrides(
            args.set, step=args.step, stop=args.stop, output_interval=args.output_interval,
            coupling=args.coupling, backend=args.backend, fmus=args.fmus, fmi_version=args.fmi_version)
        run = lambda: run_scenario(spec, Path(args.out), progress=progress)  # noqa: E731
    try:
        summary = run()
    except CoSimError as exc:
        print(f"parafoil-cosim run: error: {_one_line(exc)} (the result up to the failure is in {args.out})",
              file=sys.stderr)
        return 1
    runs = summary.get("variants", [summary])
    for s in runs:
        name = s["scenario"] + (f" [{s['variant']}]" if s.get("variant") else "")
        coupling = s["run"]["system"]["coupling"]
        rtf = s["real_time_factor"]
        line = (f"{name}: {s['stop_reason']} at t = {s['final_time']:.2f} s, flight computed in "
                f"{s['wall_time_s']:.2f} s ({'-' if rtf is None else f'{rtf:.0f}'}x real time, {s['backend']} "
                f"backend, {coupling} coupling)")
        print(line)
        td = s.get("touchdown")
        if td:
            miss = "" if td.get("miss_distance") is None else f", miss distance {td['miss_distance']:.1f} m"
            print(f"  touchdown at ({td['x_n']:.1f}, {td['y_e']:.1f}) m, heading {td['psi_p_deg']:.1f} deg{miss}")
        f = s.get("final")
        if f:
            print(f"  final: h = {f['h']:.1f} m, heading {f['psi_p_deg']:.1f} deg, yaw rate "
                  f"{f['r_p_deg_s_last_5s']:.2f} deg/s (last 5 s), alpha_p {f['alpha_p_deg']:.1f} deg, "
                  f"gamma {f['gamma_deg']:.1f} deg")
    if "replay_of" in summary:
        exact = all(s.get("replay_exact", True) for s in runs)
        print(f"replay of {summary['replay_of']}: {'exact' if exact else 'NOT exact (changes allowed)'}")
    print(f"results: {Path(args.out) / 'result.csv' if 'variants' not in summary else args.out}, "
          f"{Path(args.out) / 'summary.json'}, {Path(args.out) / 'flight.png'}")
    return 0


def _cmd_scenarios(args) -> int:
    from .scenarios import builtin_scenarios, load_scenario
    for name in builtin_scenarios():
        print(f"{name:18s} {load_scenario(name).description}")
    return 0


def _cmd_export_ssp(args) -> int:
    from .files import ensure_fmus, writable_file
    from .runspec import RunSpecError
    from .scenarios import load_scenario
    from .system import export_ssp, ssp_component_names, ssp_name, ssp_strings_left_out

    spec = load_scenario(args.scenario).with_overrides(args.set, step=args.step, stop=args.stop)
    system = spec.system
    # the names and the output file first: a system that cannot be exported fails before any
    # FMU is built
    renamed = {system.name: ssp_name(system.name, "system name")}
    renamed.update(ssp_component_names(system))
    renamed = {a: b for a, b in renamed.items() if a != b}
    out = writable_file(args.out, "--out", RunSpecError)
    fmus = ensure_fmus(args.fmus, sorted(set(system.components.values())))
    out = export_ssp(spec, fmus, out)
    print(f"{out}: system {system.name!r} with the parameters of scenario {spec.name!r}, step "
          f"{spec.step:g} s, stop time {spec.stop_time:g} s")
    note = "parafoil-cosim export-ssp: note:"
    if renamed:
        print(f"{note} SSP names are identifiers: " + ", ".join(f"{a!r} -> {b!r}" for a, b in renamed.items()),
              file=sys.stderr)
    for s in ssp_strings_left_out(system, fmus, spec.parameters):
        if s.lost:
            print(f"parafoil-cosim export-ssp: warning: {s.instance}.{s.name} = {s.value!r} is not in the "
                  f"SSP (OMSimulator takes no String values): other tools run the FMU's start value "
                  f"{s.start!r}", file=sys.stderr)
    for ref in spec.schedules:
        print(f"{note} the schedule of {ref} is not in the SSP (SSP 1.0 has no input schedules): "
              f"other tools hold the input at its start value", file=sys.stderr)
    if spec.variants:
        print(f"{note} scenario {spec.name!r} has variants: the SSP binds its base parameters",
              file=sys.stderr)
    if spec.stop_below:
        print(f"{note} the stop condition {spec.stop_below[0]} < {spec.stop_below[1]:g} is not in the "
              f"SSP: other tools run to the stop time", file=sys.stderr)
    if system.coupling != "jacobi":
        print(f"{note} OMSimulator and libcosim step every unit from the previous outputs (Jacobi); "
              f"`parafoil-cosim run --coupling jacobi` computes what they do", file=sys.stderr)
    return 0


def _one_line(exc) -> str:
    return " ".join(str(exc).split())


# ----- campaign ----------------------------------------------------------------------------

def _add_campaign_subcommand(sub):
    from .campaign import BACKENDS
    c = sub.add_parser(
        "campaign", help="run a test campaign (grid / Monte Carlo runs, metrics, requirements, report)",
        description="Run a campaign file (or a built-in campaign: landing-accuracy) on a local process pool "
                    "or a Dask cluster; every run is stored in DIR/campaign.sqlite as it finishes; then "
                    "write the report: DIR/summary.json, DIR/report.txt, DIR/dispersion.png, "
                    "DIR/histograms.png, DIR/miss_by_level.png, DIR/sensitivity.png (tables per grid factor and "
                    "a sensitivity analysis of the miss distance and the heading error). Angles are shown in "
                    "degrees. Exit status 1 if a requirement fails "
                    "(or cannot be decided: a report over part of the planned runs), 2 on bad input, 130 when "
                    "interrupted (the finished runs stay in DIR/campaign.sqlite: --resume finishes).")
    c.add_argument("file", nargs="?", metavar="FILE", help="campaign TOML file or built-in campaign name")
    c.add_argument("--out", default=None, metavar="DIR", help="output folder (default ./out/<campaign name>)")
    c.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: the CPU count; 0: in this process, no pool)")
    c.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on the Dask cluster at ADDRESS (tcp://host:8786); 'local' starts a LocalCluster "
                        "of --workers processes")
    c.add_argument("--resume", action="store_true", help="run only the runs missing from DIR's database")
    c.add_argument("--runs", type=int, default=None, metavar="N", help="only the first N runs")
    c.add_argument("--grid", action="append", default=[], metavar="NAME=V1,V2,...",
                   help="sweep NAME (an instance.variable or an auxiliary factor) over these values: they "
                        "replace the file's [grid] values of NAME, or NAME becomes a new grid factor after the "
                        "file's; a NAME in [parameters] is swept instead (a drawn or derived one is refused); "
                        "values (split at commas) are numbers, true/false or text, with a unit if wanted "
                        "('0 deg,90 deg'; quote a text that reads as a number: '\"1\"'); "
                        "repeatable. A changed grid is another campaign definition: its runs do not mix with "
                        "a database of the file's (give another --out)")
    c.add_argument("--only", default=None, metavar="INDEX[,INDEX...]",
                   help="re-run these runs alone in this process (full-rate result in DIR/only/), print their "
                        "values and metrics (angles in degrees) and compare them with DIR's database if it "
                        "has them")
    c.add_argument("--backend", choices=BACKENDS, default=None,
                   help="fmu (the FMUs, default unless the campaign says otherwise) or direct")
    c.add_argument("--fmus", default=None, metavar="DIR", help="folder with the FMUs (built there if missing)")
    c.add_argument("--traces", default=None, metavar="WHICH",
                   help="per-run traces in DIR/traces/: none, failed (default), all, or indices 3,17")
    c.add_argument("--report-only", action="store_true", help="only rewrite the report from DIR's database")
    c.add_argument("--dry-run", action="store_true",
                   help="check the file and print the runs' values (angles in degrees); run nothing")
    c.add_argument("--list", action="store_true", help="list the built-in campaigns")
    c.add_argument("--no-progress", action="store_true", help="no progress bar")
    c.add_argument("--no-plots", action="store_true", help="no PNG plots")
    c.set_defaults(func=_cmd_campaign)
    return c


def _campaign_warning(message: str):
    print(f"parafoil-cosim campaign: warning: {_one_line(message)}", file=sys.stderr)


def _campaign_error(message: str):
    print(f"parafoil-cosim campaign: error: {_one_line(message)}", file=sys.stderr)


def _parse_indices(text: str, what: str, runs: int) -> tuple[int, ...]:
    from .campaign import CampaignError
    try:
        out = tuple(int(s) for s in text.split(",") if s.strip())
    except ValueError:
        raise CampaignError(f"{what} {text!r}: expected run indices like 3 or 3,17") from None
    if not out or any(not 0 <= i < runs for i in out):
        raise CampaignError(f"{what} {text!r}: expected run indices within [0, {runs - 1}] (the campaign's runs)")
    return out


def _shown(campaign, values: dict, metrics: bool = False) -> tuple[dict, dict]:
    """(values, units) as the command line shows them: angles in degrees, NaN as null."""
    from .metrics import display, in_display_unit
    out, units = {}, {}
    for k, v in values.items():
        if isinstance(v, float) and math.isnan(v):
            v, u = None, display(k, 0.0)[1] if metrics else ""
        else:
            v, u = display(k, v) if metrics else in_display_unit(v, campaign.unit_of(k))
        out[k] = v
        if u:
            units[k] = u
    return out, units


def _requirements_line(summary: dict, out: Path):
    """The one stderr line of a campaign whose requirements are not met (or not decided)."""
    if summary["requirements_passed"] is False:
        names = [v["name"] for v in summary["requirements"] if v["verdict"] == "fail"]
        _campaign_error(f"requirement(s) not met: {'; '.join(names)} (report: {out / 'report.txt'})")
    else:
        _campaign_error(f"requirements not decided: {summary['runs_missing']} of the {summary['runs_planned']} planned "
                        f"runs are not recorded (run again with --resume; report: {out / 'report.txt'})")


def _cmd_campaign(args) -> int:
    from .campaign import TRACE_MODES, CampaignError, builtin_campaigns, check_runs, load_campaign, with_grid
    from .campaign_run import EXIT_INTERRUPTED, exit_status, run_campaign

    if args.list:
        for name in builtin_campaigns():
            print(f"{name:20s} {load_campaign(name).description}")
        return 0
    if not args.file:
        raise CampaignError("campaign: give a campaign FILE or a built-in name (--list shows them)")
    campaign = with_grid(load_campaign(args.file), args.grid)
    out = Path(args.out) if args.out else Path("out") / campaign.name
    runs = check_runs(args.runs) if args.runs is not None else campaign.runs
    traces = None
    if args.traces is not None:
        traces = args.traces if args.traces in TRACE_MODES else _parse_indices(args.traces, "--traces", runs)
    if args.dry_run:
        values = campaign.all_factors(runs)
        print(f"campaign {campaign.name}: {runs} run(s) of scenario {campaign.scenario.name!r}, seed "
              f"{campaign.seed}, {campaign.n_cells} grid cell(s); values are valid (angles in degrees)")
        for i, facs in enumerate(values):
            shown, units = _shown(campaign, facs)
            print(json.dumps({"index": i, "group": campaign.group_of(facs), **shown}))
        return 0
    if args.only is not None:
        return _cmd_only(campaign, out, _parse_indices(args.only, "--only", runs), args)
    if args.report_only:
        return _cmd_report_only(campaign, out, runs, args)
    outcome = run_campaign(campaign, out, workers=args.workers, dask=args.dask, resume=args.resume, runs=args.runs,
                           backend=args.backend, fmu_dir=args.fmus, progress=False if args.no_progress else None,
                           plots=not args.no_plots, traces=traces, warn=_campaign_warning)
    print(outcome.report)
    if outcome.interrupted:
        print(f"parafoil-cosim campaign: interrupted; {outcome.summary['runs_total']} run(s) are in "
              f"{out / 'campaign.sqlite'}: run again with --resume to finish", file=sys.stderr)
        return EXIT_INTERRUPTED
    status = exit_status(outcome.summary)
    if status:
        _requirements_line(outcome.summary, out)
    return status


def _cmd_report_only(campaign, out: Path, runs: int, args) -> int:
    from .campaign_report import write_report
    from .campaign_run import exit_status, open_results

    store = open_results(campaign, out)
    try:
        summary, text = write_report(campaign, store, out, plots=not args.no_plots, runs_planned=runs)
    finally:
        store.close()
    print(text)
    status = exit_status(summary)
    if status:
        _requirements_line(summary, out)
    return status


def _cmd_only(campaign, out: Path, indices, args) -> int:
    import numpy as np
    from .campaign_run import recorded_runs, run_single, same_result

    recorded = recorded_runs(campaign, out, indices, args.backend)
    problems = []
    d = out / "only"
    d.mkdir(parents=True, exist_ok=True)
    for i in indices:
        rec, facs = run_single(campaign, i, backend=args.backend, fmu_dir=args.fmus)
        if rec.get("trace") is not None:
            cols, t, data = rec["trace"]
            np.savetxt(d / f"run_{i:05d}.csv", np.column_stack([t, data]), delimiter=",",
                       header=",".join(["time"] + cols), comments="", fmt="%.10g")
        factors, funits = _shown(campaign, facs)
        metrics, munits = _shown(campaign, rec["metrics"], metrics=True)
        doc = {"index": i, "group": campaign.group_of(facs), "factors": factors, "status": rec["status"],
               "error": rec["error"], "stop_reason": rec["stop_reason"], "sim_time_s": rec["sim_time_s"],
               "metrics": metrics, "units": funits | munits}
        if i in recorded:
            doc["identical_to_recorded"] = same_result(recorded[i], rec)
            if not doc["identical_to_recorded"]:
                problems.append(f"run {i} differs from the one recorded in {out}")
        (d / f"run_{i:05d}.json").write_text(json.dumps(doc, indent=2))
        print(json.dumps(doc, indent=2))
        if rec["status"] != "ok":
            problems.append(f"run {i} failed: {rec['error']}")
    print(f"full-rate results in {d}")
    if problems:
        _campaign_error("; ".join(problems))
    return 1 if problems else 0


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (`prog: error: message`, exit status 2), no usage dump."""

    def error(self, message):
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    from .runspec import BACKENDS, COUPLINGS

    p = _Parser(
        prog="parafoil-cosim",
        description="Guided parafoil-payload co-simulation: 9-DOF dynamics, wind/atmosphere, "
                    "NDI control, FMUs, analyses and campaigns.")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    t = sub.add_parser("trim", help="steady glide or turn of the 9-DOF model (or the parawing) and its stability",
                       description="Trim the 9-DOF parafoil-payload model in still air at the given "
                                   "brakes and rigging angle, or the 6-DOF parawing (--vehicle parawing) "
                                   "at the given tip-line input; print the trim and the eigenvalues.")
    t.add_argument("--delta-s", type=finite_float, default=0.0, metavar="X",
                   help="symmetric brake, 0 (none) .. 1 (full) (default 0)")
    t.add_argument("--delta-a", type=finite_float, default=0.0, metavar="Y",
                   help="asymmetric brake d/c, -0.24 .. 0.24, positive = right brake; for the parawing "
                        "the tip-line input Delta_L/l_k within its travel (default 0)")
    t.add_argument("--mu", type=finite_float, default=9.0, metavar="DEG",
                   help="rigging angle in degrees, positive nose down (default 9; parafoil only)")
    t.add_argument("--rho", type=finite_float, default=1.225, metavar="KG_M3",
                   help="air density in kg/m3 (default 1.225, sea level)")
    t.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle file (TOML), a parafoil's or a parawing's, or parawing (= parawing40) / "
                        "parawing7; default: the built-in 135 kg parafoil")
    t.add_argument("--json", action="store_true", help="print one JSON object instead of a table")
    t.set_defaults(func=_cmd_trim)

    # the run options are passed on as given: the run specification's validator checks them
    r = sub.add_parser("run", help="run a co-simulation scenario (default: heading-tracking), or replay a run",
                       description="Run a named scenario or a scenario file through the FMUs (or the "
                                   "direct backend); write DIR/result.csv, DIR/summary.json and "
                                   "DIR/flight.png. Instances: parafoil, wind, controller. Given a "
                                   "DIR/summary.json, replay that run exactly (refused, naming what "
                                   "differs, when a file it reads, the package version or the model core "
                                   "changed).")
    r.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help="built-in scenario name (see `parafoil-cosim scenarios`), a TOML file, or the "
                        "summary.json of a run to replay; default heading-tracking")
    r.add_argument("--out", default="out", metavar="DIR", help="output folder (default ./out)")
    r.add_argument("--step", default=None, metavar="H",
                   help="communication step in s, or with a unit (default: the scenario's, 0.01)")
    r.add_argument("--stop", default=None, metavar="T", help="stop time in s, or with a unit ('10 min')")
    r.add_argument("--output-interval", default=None, metavar="DT",
                   help="sampling of the result in s, a multiple of the step (default: every step); "
                        "the unconnected outputs are read only then")
    r.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE",
                   help="set a parameter or the start value of an unconnected input, e.g. wind.profile=B "
                        "or controller.psi_cmd='30 deg' (repeatable; SI unless a unit is given)")
    r.add_argument("--backend", default=None, metavar="{" + ",".join(BACKENDS) + "}",
                   help="fmu (default): the three FMUs through fmpy; direct: the same models "
                        "wired in Python, the reference for co-simulation error and FMU overhead")
    r.add_argument("--fmus", default=None, metavar="DIR",
                   help="folder with the FMUs (built there if missing); default: a per-version cache")
    r.add_argument("--fmi-version", default=None, metavar="{2,3}",
                   help="FMI version of the FMUs: 2 (default) or 3 (the FMI 3.0 builds, in their own cache; "
                        "the same results)")
    r.add_argument("--coupling", default=None, metavar="{" + ",".join(COUPLINGS) + "}",
                   help="gauss-seidel: each unit sees the outputs of the units before it in the system's "
                        "order at t; jacobi: every unit sees the outputs of t (the controller's command "
                        "arrives one step late), what OMSimulator and libcosim compute "
                        "(default: the system's, gauss-seidel)")
    r.add_argument("--allow-changes", action="store_true",
                   help="replay a summary.json even when what it reads changed (each change is reported; "
                        "the result may then differ from the recorded one)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.set_defaults(func=_cmd_run)

    sc = sub.add_parser("scenarios", help="list the built-in scenarios",
                        description="List the built-in scenarios with what each shows.")
    sc.set_defaults(func=_cmd_scenarios)

    e = sub.add_parser("export-ssp", help="export the system as an SSP file",
                       description="Write the system (FMUs, connections, a scenario's parameters, stop "
                                   "time and step) as an SSP 1.0 archive that OMSimulator, libcosim and "
                                   "FMPy import as written. Names become identifiers (parafoil-ndi -> "
                                   "parafoil_ndi); String connectors and values are left out (the FMUs' "
                                   "start values apply), and so are input schedules and the stop "
                                   "condition, which SSP 1.0 cannot express: each is noted in the file.")
    e.add_argument("--out", required=True, metavar="FILE", help="SSP file to write, e.g. system.ssp")
    e.add_argument("--scenario", default=None, help="scenario whose parameters to bind (default "
                                                   "heading-tracking)")
    e.add_argument("--set", action="append", default=[], metavar="INSTANCE.VARIABLE=VALUE")
    e.add_argument("--step", default=None, metavar="H",
                   help="communication step in s (default: the scenario's, 0.01)")
    e.add_argument("--stop", default=None, metavar="T",
                   help="stop time in s (default: the scenario's)")
    e.add_argument("--fmus", default=None, metavar="DIR", help="folder with the FMUs")
    e.set_defaults(func=_cmd_export_ssp)

    from ..fmus.build import add_build_subcommand
    from ..fmus.host_env import add_fmu_env_subcommand
    from .bifurcation import add_bifurcation_subcommand
    from .cross_check import add_cross_check_subcommand
    from .linear import add_linear_subcommand
    from .verify import add_verify_subcommand
    add_build_subcommand(sub)
    add_fmu_env_subcommand(sub)
    add_linear_subcommand(sub)
    add_bifurcation_subcommand(sub)
    _add_campaign_subcommand(sub)
    add_verify_subcommand(sub)
    add_cross_check_subcommand(sub)
    return p


def main(argv=None) -> int:
    """The command line; bad input is one line on stderr with exit status 2, never a traceback."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:             # --help, or an option refused (one line already printed)
        return exc.code if isinstance(exc.code, int) else 0
    prog = f"parafoil-cosim {args.command}"
    from ..fmus.build import BuildError
    try:
        return args.func(args)
    except BuildError as exc:             # the FMUs could not be built here (the machine, not the input)
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
        return 1
    except (ModelInputError, VehicleFileError) as exc:
        print(f"{prog}: error: {_one_line(exc)}", file=sys.stderr)
    except UnicodeDecodeError as exc:     # a file given that is not text (read by a model's loader)
        print(f"{prog}: error: a file given is not UTF-8 text (byte {exc.start}: {exc.reason})", file=sys.stderr)
    except OSError as exc:                # a file or folder given that cannot be read or written
        where = f" {str(exc.filename)!r}" if exc.filename else ""
        print(f"{prog}: error: cannot use{where}: {_one_line(exc.strerror or exc)}", file=sys.stderr)
    return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
