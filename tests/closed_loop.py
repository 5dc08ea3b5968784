"""A small direct closed-loop simulation for the controller and guidance tests.

Plant: the 9-DOF model (``integrate_step``, RK4, one sub-step) at a fixed step h = 0.01 s.
Controller: evaluated once per step at the sampled state; its delta_a is held over the
step (zero-order hold, as a co-simulation master does). Wind and density constant.
This is a test fixture, not the product's master.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parafoil_cosim.models.dynamics import IDX, model_params
from parafoil_cosim.models.integrators import integrate_step

H = 0.01


@dataclass
class Flight:
    t: np.ndarray            # (n+1,)
    x: np.ndarray            # (n+1, 18)
    delta_a: np.ndarray      # (n+1,) command applied from t[k] to t[k+1] (last entry repeated)
    saturated: np.ndarray
    singular: np.ndarray
    phase: list              # guidance phase per sample (None outside mode 3)

    def col(self, name):
        return self.x[:, IDX[name]]


def fly(plant_vehicle, controller, x0, t_end, *, wind=(0.0, 0.0, 0.0), rho=1.225, delta_s=0.0,
        commands=None, h=H, stop=None) -> Flight:
    """Fly the closed loop from x0 for t_end seconds (or until stop(t, x) is true).

    commands(t, x) -> dict of keyword arguments for ``controller.command`` (mode, r_cmd,
    psi_cmd, ...), or a constant dict.
    """
    params = model_params(plant_vehicle)
    controller.reset_observer()          # a new flight: no history from an earlier one
    x = [float(v) for v in x0]
    n = int(round(t_end / h))
    ts, xs, das, sats, sings, phases = [0.0], [x], [], [], [], []
    wind = tuple(float(w) for w in wind)
    for k in range(n):
        t = k * h
        kw = commands(t, x) if callable(commands) else (commands or {})
        out = controller.command(x, delta_s, wind, rho, dt=h, **kw)
        das.append(out.delta_a)
        sats.append(out.saturated)
        sings.append(out.singular)
        phases.append(out.guidance.phase if out.guidance is not None else None)
        u = (out.delta_a, delta_s, wind[0], wind[1], wind[2], rho)
        x = integrate_step(x, u, params, t, h, 1)
        ts.append((k + 1) * h)
        xs.append(x)
        if stop is not None and stop(ts[-1], x):
            break
    das.append(das[-1])
    sats.append(sats[-1])
    sings.append(sings[-1])
    phases.append(phases[-1])
    return Flight(np.array(ts), np.array(xs), np.array(das), np.array(sats), np.array(sings), phases)
