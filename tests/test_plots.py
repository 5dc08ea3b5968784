"""The flight figure (orchestration/plots.py).

Verifies: angles are wrapped to (-180, 180] (congruent modulo 360 and in range), the
heading tick labels are wrapped while the heading curve stays continuous, the yaw-rate
axis covers the measured rate and the realisable command but not the command's spikes
(which are marked with their peak), and with several runs the legend names the line
styles. One figure is drawn from a real heading-tracking flight (direct backend).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from parafoil_cosim.orchestration import plots
from parafoil_cosim.orchestration.master import Result
from parafoil_cosim.orchestration.plots import (heading_label, heading_tick_step, off_scale_peaks,
                                                rate_axis_limits, wrap_deg)

D = math.radians


def _result(t, **cols) -> Result:
    names = sorted(cols)
    return Result(names, np.asarray(t, dtype=float), np.column_stack([np.asarray(cols[n], dtype=float)
                                                                       for n in names]))


def _flight(t, psi, r_p, r_cmd=None, saturated=None, phi_b_offset=0.02) -> Result:
    """A result with every column plot_flight reads (SI units)."""
    n = len(t)
    cols = {"parafoil.x_n": np.cumsum(np.cos(psi)) * 0.1, "parafoil.y_e": np.cumsum(np.sin(psi)) * 0.1,
            "parafoil.h": 1000.0 - 5.0 * t, "parafoil.psi_p": psi, "parafoil.r_p": r_p,
            "parafoil.alpha_p": np.full(n, D(9.0)), "parafoil.gamma": np.full(n, D(20.0)),
            "parafoil.phi_p": 0.5 * r_p, "parafoil.phi_b": 0.5 * r_p + phi_b_offset,
            "parafoil.V_a": np.full(n, 12.5), "parafoil.ground_speed": np.full(n, 11.7),
            "controller.delta_a": np.clip(r_p, -0.24, 0.24)}
    if r_cmd is not None:
        cols["controller.r_cmd_used"] = r_cmd
        cols["controller.psi_cmd_used"] = psi
    if saturated is not None:
        cols["controller.saturated"] = saturated
    return _result(t, **cols)


@pytest.fixture
def figures(monkeypatch):
    """The figures plot_flight lays out, kept open (they are still written)."""
    kept = []

    def keep(fig, path, dpi=110):
        fig.canvas.draw()
        kept.append(fig)
        fig.tight_layout()
        fig.savefig(path, dpi=dpi)
        return path

    monkeypatch.setattr(plots, "save_figure", keep)
    yield kept
    import matplotlib.pyplot as plt
    for f in kept:
        plt.close(f)


def _labels(ax) -> list:
    lo, hi = ax.get_ylim()
    return [t.get_text() for t, v in zip(ax.get_yticklabels(), ax.get_yticks()) if lo <= v <= hi]


def _legend_texts(ax) -> list:
    leg = ax.get_legend()
    return [t.get_text() for t in leg.get_texts()] if leg is not None else []


# ----- angles ------------------------------------------------------------------------------

@pytest.mark.parametrize("a", [0.0, 179.9, 180.0, -180.0, 190.0, -190.0, 359.9, 540.0, 1610.0, -1610.0, 2296.1])
def test_wrap_is_congruent_modulo_360_and_in_range(a):
    w = wrap_deg(a)
    assert -180.0 < w <= 180.0
    assert math.isclose(math.remainder(w - a, 360.0), 0.0, abs_tol=1e-9)


def test_wrap_of_arrays():
    assert np.allclose(wrap_deg([180.0, -180.0, 1610.0, -0.5]), [180.0, 180.0, 170.0, -0.5])


def test_heading_labels_are_wrapped_with_the_turns_when_the_axis_spans_more_than_one():
    assert heading_label(270.0) == "-90"
    assert heading_label(-180.0) == "180"
    assert heading_label(810.0, turns=True) == "90 (+2 turns)"
    assert heading_label(-360.0, turns=True) == "0 (-1 turn)"
    assert heading_label(90.0, turns=True) == "90"
    # at most MAX_TICKS intervals, and a divisor or multiple of a turn
    for span in (3.0, 40.0, 135.0, 375.0, 1000.0, 2300.0, 20000.0):
        s = heading_tick_step(span)
        assert span / s <= plots.MAX_TICKS
        assert (360.0 / s).is_integer() or (s / 360.0).is_integer()


# ----- the yaw-rate axis --------------------------------------------------------------------

def test_rate_axis_covers_the_measured_and_realisable_rates_only():
    measured = [np.array([-17.0, 0.0, 16.5])]
    realisable = [np.array([-15.0, 18.0])]
    lo, hi = rate_axis_limits(measured, realisable)
    assert lo < -17.0 and hi > 18.0
    assert hi - lo < 1.3 * (18.0 + 17.0)
    lo, hi = rate_axis_limits([np.zeros(5)])
    assert lo < 0.0 < hi


def test_off_scale_peaks_are_the_extremes_of_each_excursion():
    t = np.arange(10.0)
    y = np.array([0, 30, 260, 40, 0, 0, -90, -20, 0, 0], dtype=float)
    assert off_scale_peaks(t, y, -25.0, 25.0) == [(2.0, 260.0), (6.0, -90.0)]


def test_heading_step_figure_is_scaled_to_the_canopy_not_to_the_command_spike(tmp_path, figures):
    """A heading step: r_cmd jumps to 260 deg/s while the brake is saturated, the canopy turns
    at 17 deg/s. The yaw-rate axis shows the canopy's rate (it spans at least half the axis)
    and the command where it is realisable; the spike is marked with its peak."""
    t = np.arange(0.0, 40.0, 0.01)
    step = (t >= 10.0) & (t < 16.0)
    r_p = np.where(step, D(17.0) * (1.0 - np.exp(-(t - 10.0) / 0.3)), 0.0)
    r_cmd = np.where(step, D(260.0) * np.exp(-(t - 10.0) / 2.0), 0.0)
    sat = (step & (r_cmd > D(20.0))).astype(float)
    plots.plot_flight([("", _flight(t, np.cumsum(r_p) * 0.01, r_p, r_cmd, sat))], tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 10000
    ax = figures[0].axes[3]
    lo, hi = ax.get_ylim()
    rp = np.degrees(r_p)
    assert lo <= rp.min() and hi >= rp.max()
    assert rp.max() - rp.min() >= 0.5 * (hi - lo)
    free = np.degrees(r_cmd[sat < 0.5])
    assert lo <= free.min() and hi >= free.max()
    assert hi < 100.0
    assert any(a.get_text() == "+260" for a in ax.texts)
    assert any("clipped" in s for s in _legend_texts(ax))


# ----- the heading axis ---------------------------------------------------------------------

@pytest.mark.parametrize("turn_rate_deg_s", [0.0, 2.0, 17.0])
def test_heading_ticks_are_wrapped_and_the_curve_is_continuous(tmp_path, figures, turn_rate_deg_s):
    """A steady right turn from 150 deg (several turns at 17 deg/s), or steps around north:
    every tick label is a heading in (-180, 180] (with its turn count where the axis spans
    more than a turn); the curve is the unwrapped heading, without jumps."""
    t = np.arange(0.0, 130.0, 0.05)
    if turn_rate_deg_s:
        psi = wrap_deg(150.0 + turn_rate_deg_s * t) * math.pi / 180.0      # as a wrapping source would give
    else:
        psi = D(170.0) + D(30.0) * np.sin(t / 10.0)
    r_p = np.gradient(np.unwrap(psi), t)
    plots.plot_flight([("", _flight(t, psi, r_p))], tmp_path / "h.png")
    ax = figures[0].axes[2]
    labels = _labels(ax)
    lo, hi = ax.get_ylim()
    values = [v for v in ax.get_yticks() if lo <= v <= hi]
    assert len(labels) == len(values) >= 2
    for text, v in zip(labels, values):
        m = re.fullmatch(r"(-?\d+(?:\.\d+)?)(?: \(([+-]\d+) turns?\))?", text)
        assert m, text
        w, n = float(m.group(1)), int(m.group(2) or 0)
        assert -180.0 < w <= 180.0
        assert w == pytest.approx(wrap_deg(v), abs=1e-6)
        if hi - lo > 360.0:
            assert w + 360.0 * n == pytest.approx(v)
        else:
            assert n == 0
    y = ax.lines[0].get_ydata()
    assert np.max(np.abs(np.diff(y))) < 10.0
    assert np.allclose(y, np.degrees(np.unwrap(psi)))


# ----- several runs -------------------------------------------------------------------------

def test_several_runs_legend_names_colours_and_line_styles(tmp_path, figures):
    t = np.arange(0.0, 20.0, 0.1)
    runs = [(f"delta_a={da}", _flight(t, D(r) * t, np.full(len(t), D(r)))) for da, r in
            ((0.05, 4.3), (0.12, 8.7), (0.24, 15.7))]
    plots.plot_flight(runs, tmp_path / "s.png")
    fig = figures[0]
    bank, speeds = fig.axes[6], fig.axes[8]
    texts = _legend_texts(bank)
    assert [s for s in texts if s.startswith("delta_a=")] == ["delta_a=0.05", "delta_a=0.12", "delta_a=0.24"]
    assert "solid: phi_p (canopy)" in texts and "dotted: phi_b (payload)" in texts
    texts = _legend_texts(speeds)
    assert "solid: airspeed" in texts and "dotted: ground speed" in texts
    # each run's dotted companion has the run's colour
    solid = [ln for ln in bank.lines if ln.get_linestyle() == "-" and len(ln.get_xdata()) > 1]
    dotted = [ln for ln in bank.lines if ln.get_linestyle() == ":" and len(ln.get_xdata()) > 1]
    assert [ln.get_color() for ln in solid] == [ln.get_color() for ln in dotted]
    assert len({ln.get_color() for ln in solid}) == 3


# ----- a real flight ------------------------------------------------------------------------

def test_heading_tracking_flight_figure(tmp_path, figures):
    """The default scenario's first heading step (0 -> 90 deg at 10 s), direct backend: the
    outer loop asks for well over 100 deg/s while the brake saturates; the canopy turns at
    about 17 deg/s. The yaw-rate axis is set by the canopy, the spike marked."""
    from parafoil_cosim.orchestration.master import run
    from parafoil_cosim.orchestration.scenarios import load_scenario
    res = run(load_scenario("heading-tracking").with_overrides(stop=30.0, backend="direct"), progress=False)
    plots.plot_flight([("", res)], tmp_path / "flight.png")
    ax = figures[0].axes[3]
    lo, hi = ax.get_ylim()
    r_p = np.degrees(res["parafoil.r_p"])
    r_cmd = np.degrees(res["controller.r_cmd_used"])
    assert r_cmd.max() > 100.0 and r_p.max() < 30.0
    assert lo <= r_p.min() and hi >= r_p.max() and hi < 0.5 * r_cmd.max()
    assert rate_axis_limits([r_p])[1] <= hi
    peaks = [a.get_text() for a in ax.texts]
    assert f"{r_cmd.max():+.0f}" in peaks
    assert all(-180.0 < float(s.split()[0]) <= 180.0 for s in _labels(figures[0].axes[2]))


def test_the_controllers_start_values_are_not_drawn_as_a_command(tmp_path, figures):
    """Row 0 of a result holds the controller's start values (psi_cmd_used = 0) before it has
    computed a command; a guided flight heading south (180 deg) asked for 170 deg from the
    first step on: the heading axis covers 170-180 deg, not a command of 0."""
    t = np.arange(0.0, 20.0, 0.01)
    psi = np.full(len(t), D(180.0)) - D(10.0) * (1.0 - np.exp(-t))
    cmd = np.full(len(t), D(170.0))
    cmd[0] = 0.0
    res = _flight(t, psi, np.gradient(psi, t), r_cmd=np.gradient(psi, t))
    res.data[:, res.columns.index("controller.psi_cmd_used")] = cmd
    plots.plot_flight([("", res)], tmp_path / "g.png")
    lo, hi = figures[0].axes[2].get_ylim()
    assert lo <= 170.0 and hi >= 180.0 and hi - lo < 30.0


def test_a_long_list_of_overrides_is_wrapped_in_the_title_never_cut():
    from parafoil_cosim.orchestration.plots import _title_lines
    overrides = ", ".join(f"wind.variable_{i}={i} deg" for i in range(20))
    text = _title_lines(f"landing with {overrides}\n(scenario: " + "a long description " * 20 + ")")
    lines = text.split("\n")
    assert " ".join(lines[:-1]).replace("\n", " ") == f"landing with {overrides}"     # every override kept
    assert all(len(line) <= 160 for line in lines) and lines[-1].endswith("...")


# ----- the free joint's note ----------------------------------------------------------------

def _notes(ax) -> list:
    return [a.get_text() for a in ax.texts if a.get_text().startswith("free joint")]


def test_the_bank_panel_explains_the_free_joint_only_for_runs_that_have_one(tmp_path, figures):
    t = np.arange(0.0, 20.0, 0.1)
    run = _flight(t, D(15.0) * t, np.full(len(t), D(15.0)))
    plots.plot_flight([("", run)], tmp_path / "a.png", free_joint=[True])
    plots.plot_flight([("", run)], tmp_path / "b.png", free_joint=[False])
    plots.plot_flight([("", run)], tmp_path / "c.png")
    plots.plot_flight([("free", run), ("riser", run)], tmp_path / "d.png", free_joint=[True, False])
    assert _notes(figures[0].axes[6]) == [plots.FREE_JOINT_NOTE]
    assert "see README" in plots.FREE_JOINT_NOTE
    assert _notes(figures[1].axes[6]) == _notes(figures[2].axes[6]) == []
    assert _notes(figures[3].axes[6]) == [plots.FREE_JOINT_NOTE + " (run free)"]
