"""The report of a campaign: the summary table per group, requirement verdicts, a published
reference side by side, plots, DIR/summary.json and DIR/report.txt.

Everything here is computed from the runs recorded in the campaign's database, so a report
can be rewritten at any time (``--report-only``) and an interrupted-then-resumed campaign
gives the same report as an uninterrupted one.

Statistics: over the runs that ended ok and whose metric applies (finite); s.d. is the
sample standard deviation (n - 1), percentiles interpolate linearly (numpy's default).
Angles are shown in degrees.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from . import metrics as _metrics
from .plots import save_figure

R2D = 180.0 / math.pi


# ----- statistics ------------------------------------------------------------------------------

def _values(rows, metric) -> np.ndarray:
    v = np.array([r["metrics"].get(metric, math.nan) for r in rows if r["status"] == "ok"], dtype=float)
    return v[np.isfinite(v)]


def stats(v: np.ndarray) -> dict:
    n = len(v)
    if n == 0:
        return {"n": 0, "mean": None, "sd": None, "min": None, "max": None, "median": None, "p95": None}
    return {"n": n, "mean": float(np.mean(v)), "sd": float(np.std(v, ddof=1)) if n > 1 else None,
            "min": float(np.min(v)), "max": float(np.max(v)), "median": float(np.median(v)),
            "p95": float(np.percentile(v, 95.0))}


def statistic(v: np.ndarray, name: str) -> float | None:
    if len(v) == 0:
        return None
    if name == "sd":
        return float(np.std(v, ddof=1)) if len(v) > 1 else None
    if name in ("mean", "min", "max", "median"):
        return float(getattr(np, name)(v))
    if name == "abs_mean":
        return float(np.mean(np.abs(v)))
    if name == "abs_max":
        return float(np.max(np.abs(v)))
    return float(np.percentile(v, float(name[1:])))        # pNN


def _groups(campaign, rows) -> list[str]:
    """Group labels in the grid's order (else first appearance), 'all' last."""
    from .campaign import _label
    order = []
    for name, values in campaign.grid:
        if name == campaign.group_by:
            order = [_label(v) for v in values]
    for r in rows:
        if r["group"] not in order:
            order.append(r["group"])
    return [g for g in order if any(r["group"] == g for r in rows)]


def _deg(x):
    return None if x is None else x * R2D


def table_row(campaign, rows, heading_rows=None) -> dict:
    """The study's Table I columns for one group of runs (miss in m, heading error in deg)."""
    heading_rows = rows if heading_rows is None else heading_rows
    miss = _values(rows, "miss_distance")
    he = _values(heading_rows, "heading_error")
    ms, hs = stats(miss), stats(he)
    within = float(100.0 * np.mean(np.abs(he) <= campaign.heading_tolerance)) if len(he) else None
    return {"runs": len(rows), "ok": sum(r["status"] == "ok" for r in rows),
            "failed": sum(r["status"] != "ok" for r in rows),
            "not_landed": sum(r["status"] == "ok" and r["metrics"].get("landed", 1.0) < 0.5 for r in rows),
            "miss_mean": ms["mean"], "miss_sd": ms["sd"], "miss_p95": ms["p95"],
            "heading_error_mean": _deg(hs["mean"]), "heading_error_sd": _deg(hs["sd"]),
            "percent_heading_within": within, "heading_runs": hs["n"]}


# ----- requirements ----------------------------------------------------------------------------

def _shown(metric, x):
    if x is None:
        return None
    return _metrics.display(metric, x)[0]


def evaluate(req, rows) -> dict:
    scope = [r for r in rows if req.groups is None or r["group"] in req.groups]
    out = {"name": req.name, "groups": list(req.groups) if req.groups else "all", "runs": len(scope)}
    if req.kind == "failures":
        nf = sum(r["status"] != "ok" for r in scope)
        ok = nf <= req.max_failed_runs
        out.update(kind="failures", value=nf, limit=f"<= {req.max_failed_runs}",
                   detail=f"{nf} failed run(s), at most {req.max_failed_runs} allowed")
    elif req.kind == "statistic":
        v = _values(scope, req.metric)
        s = statistic(v, req.statistic)
        unit = _metrics.display(req.metric, 0.0)[1]
        u = f" {unit}" if unit else ""
        bounds = []
        if req.max is not None:
            bounds.append(f"<= {_shown(req.metric, req.max):.4g}{u}")
        if req.min is not None:
            bounds.append(f">= {_shown(req.metric, req.min):.4g}{u}")
        if s is None:
            ok, detail = False, f"{req.statistic} of {req.metric}: no values (of {len(scope)} runs)"
        else:
            ok = (req.max is None or s <= req.max) and (req.min is None or s >= req.min)
            detail = (f"{req.statistic} of {req.metric} = {_shown(req.metric, s):.4g}{u} over {len(v)} run(s); "
                      f"required {' and '.join(bounds)}")
        out.update(kind="statistic", metric=req.metric, statistic=req.statistic, value=_shown(req.metric, s),
                   unit=unit, limit=" and ".join(bounds), n=len(v), detail=detail)
    else:
        v = _values(scope, req.metric)
        cond, x = req.condition
        unit = _metrics.display(req.metric, 0.0)[1]
        hit = np.abs(v) <= x if cond == "within" else (v <= x if cond == "below" else v >= x)
        pct = float(100.0 * np.mean(hit)) if len(v) else None
        ok = pct is not None and pct >= req.at_least_percent
        sym = {"within": "|x| <=", "below": "x <=", "above": "x >="}[cond]
        detail = (f"{'n/a' if pct is None else f'{pct:.1f}'} % of {len(v)} run(s) with {req.metric} {sym} "
                  f"{_shown(req.metric, x):.4g}{' ' + unit if unit else ''}; required >= {req.at_least_percent:g} %")
        out.update(kind="percent", metric=req.metric, value=pct, unit="%", limit=f">= {req.at_least_percent:g}",
                   n=len(v), detail=detail)
    out["verdict"] = "pass" if ok else "fail"
    return out


# ----- the report ------------------------------------------------------------------------------

def _clean(x):
    """JSON-safe: NaN and inf as null, numpy scalars as Python numbers."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x


def summarize(campaign, rows, runs_planned: int | None = None, extra: dict | None = None) -> dict:
    groups = _groups(campaign, rows)
    table = {g: table_row(campaign, [r for r in rows if r["group"] == g]) for g in groups}
    hrows = rows if campaign.heading_groups is None else [r for r in rows if r["group"] in campaign.heading_groups]
    table["all"] = table_row(campaign, rows, hrows)
    names = []
    for r in rows:
        for k in r["metrics"]:
            if k not in names:
                names.append(k)
    per_metric = {}
    for g in groups + ["all"]:
        sel = rows if g == "all" else [r for r in rows if r["group"] == g]
        per_metric[g] = {}
        for m in names:
            s = stats(_values(sel, m))
            unit = _metrics.display(m, 0.0)[1]
            per_metric[g][m] = {k: (_shown(m, v) if k != "n" else v) for k, v in s.items()} | {"unit": unit}
    verdicts = [evaluate(q, rows) for q in campaign.requirements]
    failed = [{"index": r["index"], "group": r["group"], "error": r["error"]} for r in rows if r["status"] != "ok"]
    summary = {
        "campaign": campaign.name, "description": campaign.description, "source": campaign.source,
        "scenario": campaign.scenario.name, "seed": campaign.seed, "group_by": campaign.group_by,
        "runs_planned": runs_planned if runs_planned is not None else campaign.runs,
        "runs_total": len(rows), "runs_ok": sum(r["status"] == "ok" for r in rows), "runs_failed": len(failed),
        "runs_not_landed": table["all"]["not_landed"],
        "run_wall_time_s": float(sum(r["wall_time_s"] or 0.0 for r in rows)),
        "heading_tolerance_deg": campaign.heading_tolerance * R2D,
        "heading_groups": list(campaign.heading_groups) if campaign.heading_groups else "all",
        "table": table, "metrics": per_metric, "requirements": verdicts,
        "requirements_passed": all(v["verdict"] == "pass" for v in verdicts),
        "failed_runs": failed,
    }
    if campaign.reference:
        summary["reference"] = campaign.reference | {"groups": {
            g: {k: (v * R2D if k.startswith("heading_error") else v) for k, v in row.items()}
            for g, row in campaign.reference["groups"].items()}}
    summary.update(extra or {})
    return _clean(summary)


def _f(x, fmt=".1f"):
    return "-" if x is None else format(x, fmt)


def format_report(summary: dict) -> str:
    s = summary
    tol = s["heading_tolerance_deg"]
    lines = [f"campaign {s['campaign']}: {s['runs_total']} of {s['runs_planned']} run(s) recorded, "
             f"{s['runs_ok']} ok, {s['runs_failed']} failed, {s['runs_not_landed']} did not land "
             f"(scenario {s['scenario']}, seed {s['seed']}"
             + (f", backend {s['backend']}" if "backend" in s else "") + ")", ""]
    head = (f"{'group':>8} {'runs':>5} {'failed':>6} {'miss mean':>9} {'s.d.':>6} {'p95':>6} "
            f"{'hdg err mean':>12} {'s.d.':>6} {'% <= ' + format(tol, 'g') + ' deg':>12}")
    lines += [f"Terminal accuracy per {s['group_by'] or 'campaign'} (miss distance in m, heading error in deg "
              f"= flight-path direction minus the direction into the wind)", head, "-" * len(head)]
    for g, row in s["table"].items():
        lines.append(f"{g:>8} {row['runs']:>5} {row['failed']:>6} {_f(row['miss_mean']):>9} {_f(row['miss_sd']):>6} "
                     f"{_f(row['miss_p95']):>6} {_f(row['heading_error_mean']):>12} {_f(row['heading_error_sd']):>6} "
                     f"{_f(row['percent_heading_within']):>12}")
    if s.get("heading_groups") not in (None, "all"):
        lines.append(f"  ('all' heading columns over groups {', '.join(s['heading_groups'])} only)")
    ref = s.get("reference")
    if ref:
        lab = ref.get("label", "reference")
        lines += ["", f"Side by side with {lab}: {ref.get('citation', '')}"]
        if ref.get("note"):
            lines.append(f"  {ref['note']}")
        head = (f"{'group':>8} | {'runs':>9} | {'miss mean':>13} | {'miss s.d.':>13} | {'hdg err mean':>13} | "
                f"{'hdg err s.d.':>13} | {'% <= ' + format(tol, 'g') + ' deg':>13}")
        lines += [f"{'':>8} | {'this/ref':>9} | {'this/ref':>13} | {'this/ref':>13} | {'this/ref':>13} | "
                  f"{'this/ref':>13} | {'this/ref':>13}", head, "-" * len(head)]
        keys = ("runs", "miss_mean", "miss_sd", "heading_error_mean", "heading_error_sd", "percent_heading_within")
        for g, row in s["table"].items():
            rrow = ref["groups"].get(g, {})
            cells = []
            for k in keys:
                a, b = row.get(k), rrow.get(k)
                ours = _f(a, "d" if k == "runs" else ".1f")
                theirs = "n/a" if b is None else _f(b, ".0f" if k == "runs" else ".1f")
                cells.append(f"{ours + ' / ' + theirs:>{9 if k == 'runs' else 13}}")
            lines.append(f"{g:>8} | " + " | ".join(cells))
    if s["requirements"]:
        lines += ["", "Requirements:"]
        for v in s["requirements"]:
            lines.append(f"  [{v['verdict'].upper():4}] {v['name']}: {v['detail']}"
                         + (f" (groups {', '.join(v['groups'])})" if v["groups"] != "all" else ""))
        lines.append("  all requirements met" if s["requirements_passed"] else "  REQUIREMENT(S) NOT MET")
    if s["failed_runs"]:
        lines += ["", f"Failed runs ({len(s['failed_runs'])}):"]
        for f in s["failed_runs"][:20]:
            lines.append(f"  run {f['index']} ({f['group']}): {f['error']}")
        if len(s["failed_runs"]) > 20:
            lines.append(f"  ... and {len(s['failed_runs']) - 20} more in summary.json")
    return "\n".join(lines)


def write_report(campaign, store, out_dir: Path, *, plots: bool = True, runs_planned: int | None = None,
                 extra: dict | None = None) -> tuple[dict, str]:
    """Write DIR/summary.json, DIR/report.txt and (plots) DIR/dispersion.png, DIR/histograms.png."""
    out_dir = Path(out_dir)
    n = runs_planned if runs_planned is not None else campaign.runs
    rows = store.rows(limit=n)
    summary = summarize(campaign, rows, n, extra)
    if plots and rows:
        summary["plots"] = [str(p) for p in plot_campaign(campaign, rows, out_dir)]
    text = format_report(summary)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    (out_dir / "report.txt").write_text(text + "\n")
    return summary, text


# ----- plots -----------------------------------------------------------------------------------

def plot_campaign(campaign, rows, out_dir: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = _groups(campaign, rows)
    colors = {g: plt.cm.tab10(i % 10) for i, g in enumerate(groups)}
    ok = [r for r in rows if r["status"] == "ok" and math.isfinite(r["metrics"].get("miss_north", math.nan))]
    paths = []

    fig, ax = plt.subplots(figsize=(8, 8))
    extent = max([abs(r["metrics"]["miss_north"]) for r in ok] + [abs(r["metrics"]["miss_east"]) for r in ok]
                 + [50.0])
    arrow = 0.08 * extent
    for g in groups:
        sel = [r for r in ok if r["group"] == g]
        if not sel:
            continue
        e = np.array([r["metrics"]["miss_east"] for r in sel])
        n = np.array([r["metrics"]["miss_north"] for r in sel])
        ax.scatter(e, n, s=18, color=colors[g], label=f"{g} ({len(sel)})", zorder=3)
        for r, x, y in zip(sel, e, n):
            flat = campaign.flat_parameters(r["params"])
            if str(flat.get("wind.profile", "calm")).lower() in ("calm", "table"):
                continue
            to = float(flat.get("wind.wind_from", 0.0)) + math.pi          # the wind blows toward
            ax.annotate("", xy=(x + arrow * math.sin(to), y + arrow * math.cos(to)), xytext=(x, y),
                        arrowprops=dict(arrowstyle="->", color=colors[g], lw=0.8, alpha=0.7), zorder=2)
    for rad in (50.0, 100.0, 150.0):
        if rad <= 1.3 * extent:
            ax.add_patch(plt.Circle((0, 0), rad, fill=False, ls=":", color="0.5"))
            ax.text(rad * 0.707, rad * 0.707, f"{rad:.0f} m", color="0.4", fontsize=8)
    ax.plot([0], [0], "k+", ms=14, mew=2, zorder=4)
    lim = 1.15 * extent
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_aspect("equal")
    ax.set_xlabel("east of the target [m]")
    ax.set_ylabel("north of the target [m]")
    ax.set_title(f"{campaign.name}: touchdown points (arrows: wind direction, downwind)")
    ax.grid(alpha=0.3)
    if ok:
        ax.legend(title=campaign.group_by or None, loc="upper right", fontsize=8)
    paths.append(save_figure(fig, out_dir / "dispersion.png"))

    fig, axes = plt.subplots(1, 2, figsize=(13, 4.8))
    for ax, metric, label, scale in ((axes[0], "miss_distance", "miss distance [m]", 1.0),
                                     (axes[1], "heading_error", "heading error at touchdown [deg]", R2D)):
        data = [_values([r for r in rows if r["group"] == g], metric) * scale for g in groups]
        data_all = np.concatenate(data) if data else np.array([])
        if len(data_all):
            bins = np.histogram_bin_edges(data_all, bins=min(30, max(5, len(data_all) // 4)))
            ax.hist([d for d in data], bins=bins, stacked=True, color=[colors[g] for g in groups],
                    label=groups)
        ax.set_xlabel(label)
        ax.set_ylabel("runs")
        ax.grid(alpha=0.3)
        if len(data_all):
            ax.legend(title=campaign.group_by or None, fontsize=8)
    if campaign.heading_tolerance:
        for x in (-campaign.heading_tolerance * R2D, campaign.heading_tolerance * R2D):
            axes[1].axvline(x, color="k", ls="--", lw=0.8)
    fig.suptitle(f"{campaign.name}: {len(rows)} run(s)")
    paths.append(save_figure(fig, out_dir / "histograms.png"))
    return paths
