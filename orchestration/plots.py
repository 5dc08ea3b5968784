"""Figures of a flight: ground track, height, heading, rates, angles, controls (degrees here)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

R2D = 180.0 / math.pi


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


def plot_flight(results, path: Path, title: str = "") -> Path:
    """One PNG with the key signals of one or more runs [(label, Result), ...]."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 3, figsize=(14, 11))
    ax = axes.ravel()
    for label, res in results:
        t = res.time
        lab = label or None
        ax[0].plot(_col(res, "parafoil.y_e"), _col(res, "parafoil.x_n"), label=lab)
        ax[1].plot(t, _col(res, "parafoil.h"), label=lab)
        ax[2].plot(t, _col(res, "parafoil.psi_p") * R2D, label=lab or "psi_p")
        psi_cmd = _col(res, "controller.psi_cmd_used")
        if psi_cmd is None:
            psi_cmd = _col(res, "controller.psi_cmd")
        if psi_cmd is not None and np.any(psi_cmd != 0):
            psi = _col(res, "parafoil.psi_p")
            # the command is an angle: draw it on the same turn as the (unwrapped) heading
            near = psi + np.angle(np.exp(1j * (psi_cmd - psi)))
            ax[2].plot(t, near * R2D, "--", label="psi_cmd")
        ax[3].plot(t, _col(res, "parafoil.r_p") * R2D, label=lab or "r_p")
        r_cmd = _col(res, "controller.r_cmd_used")
        if r_cmd is not None and np.any(r_cmd != 0):
            ax[3].plot(t, r_cmd * R2D, "--", label="r_cmd")
        ax[4].plot(t, _col(res, "parafoil.alpha_p") * R2D, label=lab)
        ax[5].plot(t, _col(res, "parafoil.gamma") * R2D, label=lab)
        line, = ax[6].plot(t, _col(res, "parafoil.phi_p") * R2D, label=lab or "phi_p")
        # with several runs, the dotted companion lines take the run's colour
        same = {"color": line.get_color()} if lab else {}
        ax[6].plot(t, _col(res, "parafoil.phi_b") * R2D, ":", label=None if lab else "phi_b", **same)
        da = _col(res, "controller.delta_a")
        if da is not None:
            ax[7].plot(t, da, label=lab or "delta_a", **same)
        ds = _col(res, "parafoil.delta_s")
        if ds is not None:
            ax[7].plot(t, ds, ":", label=None if lab else "delta_s", **same)
        ax[8].plot(t, _col(res, "parafoil.V_a"), label=lab or "airspeed", **same)
        gs = _col(res, "parafoil.ground_speed")
        if gs is not None:
            ax[8].plot(t, gs, ":", label=None if lab else "ground speed", **same)
    titles = [("ground track", "east [m]", "north [m]"), ("height", "time [s]", "h [m]"),
              ("heading", "time [s]", "psi [deg]"), ("canopy yaw rate", "time [s]", "r_p [deg/s]"),
              ("angle of attack", "time [s]", "alpha_p [deg]"), ("glide angle", "time [s]", "gamma [deg]"),
              ("bank", "time [s]", "phi [deg]"), ("brakes", "time [s]", "delta [-]"),
              ("speeds", "time [s]", "[m/s]")]
    for a, (tt, xl, yl) in zip(ax, titles):
        a.set_title(tt)
        a.set_xlabel(xl)
        a.set_ylabel(yl)
        a.grid(True, alpha=0.3)
        if a.get_legend_handles_labels()[0]:
            a.legend(fontsize=8)
    ax[0].set_aspect("equal", adjustable="datalim")
    if title:
        fig.suptitle(title if len(title) < 140 else title[:137] + "...", fontsize=10)
    return save_figure(fig, path, dpi=90)
