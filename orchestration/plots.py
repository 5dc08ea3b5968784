"""Figures of a flight: ground track, height, heading, rates, angles, controls (degrees here).

How `plot_flight` shows what it shows:

* heading: the curves are continuous (a steady turn is a straight line, never a sawtooth
  of jumps by 360 deg) and the tick labels are wrapped to (-180, 180] deg, with the number
  of whole turns from zero after the label when the axis spans more than one turn
  ("90 (+2 turns)" is 810 deg on the curve);
* canopy yaw rate: the axis covers the measured r_p and the command r_cmd while the brake
  is not saturated (the command the loop can follow). The outer loop's r_cmd at a heading
  step, while the brake is saturated, can be ten times what the canopy can turn: those
  parts are clipped at the axis and marked with their peak value, and the saturated
  intervals are shaded;
* several runs (variants): the colour is the run, the line style the signal, and the
  legend says which style is which signal;
* bank: on the seed's free joint (no yaw stiffness or damping at the joint) the payload's
  yaw rate r_b is conserved, so it does not turn with the canopy and its bank swings at the
  turn period; the panel says so (`FREE_JOINT_NOTE`) for the runs with a free joint.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

R2D = 180.0 / math.pi
MAX_TICKS = 8                                   # heading ticks per axis, at most
TICK_STEPS_DEG = (1.0, 2.0, 5.0, 10.0, 15.0, 30.0, 45.0, 90.0, 180.0)


def wrap_deg(a):
    """Angle(s) in degrees wrapped to (-180, 180]."""
    w = 180.0 - np.mod(180.0 - np.asarray(a, dtype=float), 360.0)
    return float(w) if np.ndim(w) == 0 else w


def save_figure(fig, path, dpi: int = 110) -> Path:
    """Lay out, write and close a matplotlib figure; returns its path."""
    import matplotlib.pyplot as plt
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def _col(res, name):
    return res[name] if name in res.columns else None


def _commanded(res, name):
    """A command the controller computed, NaN in the first row: that row holds the
    controller's start values, from before it has computed anything (row k holds the
    command computed at the step before it)."""
    y = _col(res, name)
    if y is None or len(y) < 2:
        return y
    y = np.array(y, dtype=float)
    y[0] = np.nan
    return y


# ----- heading axis -------------------------------------------------------------------------

def heading_tick_step(span_deg: float, max_ticks: int = MAX_TICKS) -> float:
    """Tick spacing [deg] for a heading axis spanning span_deg: the smallest of 1, 2, 5, 10,
    15, 30, 45, 90, 180 deg or a whole number of turns giving at most max_ticks intervals."""
    for s in TICK_STEPS_DEG:
        if span_deg / s <= max_ticks:
            return s
    return 360.0 * math.ceil(span_deg / (360.0 * max_ticks))


def heading_label(value_deg: float, turns: bool = False) -> str:
    """Tick label of a point on a continuous heading curve: the heading wrapped to
    (-180, 180], followed by the whole turns from zero if `turns` (an axis spanning more
    than one turn, where a wrapped value alone would be ambiguous) and there are any."""
    w = wrap_deg(value_deg)
    n = int(round((value_deg - w) / 360.0))
    text = f"{round(w, 6) + 0.0:g}"              # + 0.0: no "-0"
    if turns and n:
        text += f" ({n:+d} turn{'s' if abs(n) > 1 else ''})"
    return text


def _heading_axis(ax):
    """Ticks at multiples of a step chosen from the view, labelled by `heading_label`."""
    from matplotlib import ticker

    class HeadingLocator(ticker.Locator):
        def __call__(self):
            return self.tick_values(*self.axis.get_view_interval())

        def tick_values(self, vmin, vmax):
            lo, hi = min(vmin, vmax), max(vmin, vmax)
            step = heading_tick_step(max(hi - lo, 1e-9))
            return np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step

    def label(v, pos=None):
        lo, hi = ax.get_ylim()
        return heading_label(v, turns=abs(hi - lo) > 360.0)

    ax.yaxis.set_major_locator(HeadingLocator())
    ax.yaxis.set_major_formatter(ticker.FuncFormatter(label))
    ax.tick_params(axis="y", labelsize=8)


# ----- yaw-rate axis ------------------------------------------------------------------------

def rate_axis_limits(measured, commands=(), pad: float = 0.08, min_span: float = 1.0) -> tuple:
    """(low, high) of a rate axis [the data's unit]: every finite sample of the measured
    rates and of the commands, padded by `pad` of the range on each side (at least
    min_span wide). Pass the commands where they are realisable, not their spikes."""
    parts = [np.asarray(m, dtype=float).ravel() for m in measured]
    parts += [np.asarray(c, dtype=float).ravel() for c in commands]
    v = np.concatenate(parts) if parts else np.zeros(0)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (-0.5 * min_span, 0.5 * min_span)
    lo, hi = float(np.min(v)), float(np.max(v))
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * min_span, mid + 0.5 * min_span
    d = pad * (hi - lo)
    return (lo - d, hi + d)


def _segments(mask) -> list:
    """[(start, stop)] index ranges (stop exclusive) where mask is true."""
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    edges = np.flatnonzero(np.diff(m.astype(int)))
    return list(zip(edges[0::2], edges[1::2]))


def off_scale_peaks(t, y, lo: float, hi: float) -> list:
    """[(time, peak)] of each stretch of y outside [lo, hi]: its largest excursion."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    out = []
    for a, b in _segments((y > hi) | (y < lo)):
        seg = y[a:b]
        k = a + int(np.argmax(np.abs(seg - 0.5 * (lo + hi))))
        out.append((float(t[k]), float(y[k])))
    return out


def _mark_off_scale(ax, peaks, lo, hi, color, label, max_text: int = 12):
    """A triangle at the clip level at each off-scale peak, with the peak's value."""
    for k, (tp, yp) in enumerate(peaks):
        top = yp > hi
        ax.plot([tp], [hi if top else lo], "^" if top else "v", color=color, ms=6, ls="none",
                label=label if k == 0 else None)
        if k < max_text:
            ax.annotate(f"{yp:+.0f}", (tp, hi if top else lo), xytext=(4, 2),
                        textcoords="offset points", fontsize=7, color=color)


# ----- the figure ---------------------------------------------------------------------------

STYLE_WORDS = {"-": "solid", "--": "dashed", ":": "dotted"}
FREE_JOINT_NOTE = "free joint (seed): payload yaw rate conserved; see README"


def _title_lines(title: str, width: int = 160) -> str:
    """The first line (the run: scenario and overrides) wrapped, never cut; later lines (the
    description) cut to one line each."""
    import textwrap

    first, *rest = title.split("\n")
    lines = textwrap.wrap(first, width) or [""]
    lines += [r if len(r) <= width else r[:width - 3] + "..." for r in rest]
    return "\n".join(lines)


def plot_flight(results, path: Path, title: str = "", free_joint=()) -> Path:
    """One PNG with the key signals of one or more runs [(label, Result), ...].

    free_joint: per run, whether its plant has the seed's free joint (no yaw stiffness or
    damping); the bank panel then carries `FREE_JOINT_NOTE` (naming the runs when only some
    of several have it). Empty: not known, no note."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    fig, axes = plt.subplots(3, 3, figsize=(14, 11))
    ax = axes.ravel()
    several = len(results) > 1 or bool(results and results[0][0])
    # panel -> (solid signal, {style: companion signal}); with several runs the legend
    # names the styles drawn
    styles = {2: ("psi_p", {"--": "psi_cmd"}), 3: ("r_p", {"--": "r_cmd"}),
              6: ("phi_p (canopy)", {":": "phi_b (payload)"}), 7: ("delta_a", {":": "delta_s"}),
              8: ("airspeed", {":": "ground speed"})}
    drawn = {i: set() for i in styles}
    rate_measured, rate_realisable, commands = [], [], []

    for k, (label, res) in enumerate(results):
        t = res.time
        c = f"C{k % 10}" if several else None     # several runs: the colour is the run
        run = label or None

        def plot(i, y, style="-", signal="", t=t, c=c, run=run):
            """Draw y on panel i; label: the run (several) or the signal (one run)."""
            if style != "-" and i in drawn:
                drawn[i].add(style)
            lab = (run if style == "-" else None) if several else (signal or None)
            return ax[i].plot(t, y, style, color=c, label=lab)[0]

        ax[0].plot(_col(res, "parafoil.y_e"), _col(res, "parafoil.x_n"), color=c, label=run)
        plot(1, _col(res, "parafoil.h"))
        psi = np.unwrap(_col(res, "parafoil.psi_p"))
        plot(2, psi * R2D, signal="psi_p")
        psi_cmd = _commanded(res, "controller.psi_cmd_used")
        if psi_cmd is None:
            psi_cmd = _col(res, "controller.psi_cmd")
        if psi_cmd is not None and np.nanmax(np.abs(psi_cmd)) > 0:
            # the command is an angle: draw it on the same turn as the (continuous) heading
            plot(2, (psi + np.angle(np.exp(1j * (psi_cmd - psi)))) * R2D, "--", "psi_cmd")
        r_p = _col(res, "parafoil.r_p") * R2D
        plot(3, r_p, signal="r_p")
        rate_measured.append(r_p)
        r_cmd = _commanded(res, "controller.r_cmd_used")
        if r_cmd is not None and np.nanmax(np.abs(r_cmd)) > 0:
            sat = _col(res, "controller.saturated")
            free = np.ones(len(t), dtype=bool) if sat is None else (sat < 0.5)
            rate_realisable.append(r_cmd[free] * R2D)
            commands.append((plot, t, r_cmd * R2D))
            if sat is not None and not several:
                for j, (a, b) in enumerate(_segments(sat >= 0.5)):
                    ax[3].axvspan(t[a], t[min(b, len(t) - 1)], color="grey", alpha=0.15, lw=0,
                                  label="brake saturated" if j == 0 else None)
        plot(4, _col(res, "parafoil.alpha_p") * R2D)
        plot(5, _col(res, "parafoil.gamma") * R2D)
        plot(6, _col(res, "parafoil.phi_p") * R2D, signal="phi_p (canopy)")
        plot(6, _col(res, "parafoil.phi_b") * R2D, ":", "phi_b (payload)")
        da = _col(res, "controller.delta_a")
        if da is not None:
            plot(7, da, signal="delta_a")
        ds = _col(res, "parafoil.delta_s")
        if ds is not None:
            plot(7, ds, ":", "delta_s")
        plot(8, _col(res, "parafoil.V_a"), signal="airspeed")
        gs = _col(res, "parafoil.ground_speed")
        if gs is not None:
            plot(8, gs, ":", "ground speed")

    # the yaw-rate axis: what the canopy does and the command it can follow; the command
    # beyond that is drawn clipped to it, each clipped stretch marked with its peak
    lo = hi = None
    if rate_measured:
        lo, hi = rate_axis_limits(rate_measured, rate_realisable)
        for j, (plot, t, r_cmd) in enumerate(commands):
            line = plot(3, np.clip(r_cmd, lo, hi), "--", "r_cmd")
            _mark_off_scale(ax[3], off_scale_peaks(t, r_cmd, lo, hi), lo, hi, line.get_color(),
                            "r_cmd clipped (peak, deg/s)" if j == 0 else None)

    titles = [("ground track", "east [m]", "north [m]"), ("height", "time [s]", "h [m]"),
              ("heading", "time [s]", "psi [deg], in (-180, 180]"), ("canopy yaw rate", "time [s]", "r_p [deg/s]"),
              ("angle of attack", "time [s]", "alpha_p [deg]"), ("glide angle", "time [s]", "gamma [deg]"),
              ("bank", "time [s]", "phi [deg]"), ("brakes", "time [s]", "delta [-]"),
              ("speeds", "time [s]", "[m/s]")]
    for i, (a, (tt, xl, yl)) in enumerate(zip(ax, titles)):
        a.set_title(tt)
        a.set_xlabel(xl)
        a.set_ylabel(yl)
        a.grid(True, alpha=0.3)
        handles = a.get_legend_handles_labels()[0]
        if several and i in styles and drawn[i]:
            main, companions = styles[i]
            handles += [Line2D([], [], color="k", ls="-", label=f"solid: {main}")]
            handles += [Line2D([], [], color="k", ls=s, label=f"{STYLE_WORDS[s]}: {companions[s]}")
                        for s in companions if s in drawn[i]]
        if not handles:
            continue
        if i == 3 and lo is not None:
            # room above the data for the legend, which would otherwise cover a clipped stretch
            ncol = 2
            rows = math.ceil(len(handles) / ncol)
            a.set_ylim(lo, hi + (0.08 + 0.09 * rows) * (hi - lo))
            a.legend(handles=handles, fontsize=7, ncol=ncol, loc="upper center")
        else:
            a.legend(handles=handles, fontsize=8)
    free = [label for (label, _), f in zip(results, free_joint) if f]
    if free:
        note = FREE_JOINT_NOTE
        if several and len(free) < len(results):
            note += f" ({'run' if len(free) == 1 else 'runs'} {', '.join(free)})"
        ax[6].set_title("bank", pad=14)
        ax[6].annotate(note, (0.5, 1.0), xycoords="axes fraction", xytext=(0, 3), textcoords="offset points",
                       ha="center", va="bottom", fontsize=7)
    _heading_axis(ax[2])
    ax[0].set_aspect("equal", adjustable="datalim")
    if title:
        fig.suptitle(_title_lines(title), fontsize=10)
    return save_figure(fig, path, dpi=90)
