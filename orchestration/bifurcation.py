"""Trim and bifurcation analysis versus the rigging angle mu (seed section IV, Fig. 3-4).

The straight-glide trims of the 9-DOF model are followed in mu by pseudo-arclength
continuation, so folds (saddle-nodes, where the branch turns back in mu) do not stop
it, for each symmetric-brake setting. Stability at every point comes from the
eigenvalues of the reduced Jacobian (models.trim), and the special points between two
points are located and refined:

* fold: the mu component of the branch tangent changes sign (a real eigenvalue crosses
  zero there as well);
* Hopf: a complex pair crosses the imaginary axis;
* branch point: a real eigenvalue crosses zero with no fold in mu (symmetry breaking).

Unknowns and equations. The reduced state z (14, `models.trim.REDUCED_NAMES`) has one
neutral direction when the joint has no yaw stiffness: the payload spins freely about
its link, so the relative payload yaw dpsi is undetermined. As in `solve_trim`, dpsi is
held at its value at the start trim and removed from the unknowns; the reduced
equations then contain one redundant row (the left null vector of dg/dz: for the
default vehicle the payload yaw-rate row r_b_dot, identically zero because its inertia
is axisymmetric about the link). That row is dropped, which leaves 13 equations in the
13 remaining states and mu; every converged point is checked against all 14 equations.
The structurally neutral eigenvalues (as many as at the branch's first point, the
smallest in modulus) are set apart at every point; a fold's own eigenvalue, which
passes through zero, is not mistaken for one of them.

Continuation. Variables y = (w, mu), w the 13 free reduced states, with the scaling
`_SCALE` (velocities /10) so that an arclength step weighs angles, rates and speeds
alike. Tangent predictor, then Newton on [F(y) = 0, t.(y - y_pred) = 0] (pseudo-
arclength, Keller); the step adapts to Newton's convergence and moves at most a quarter
degree in mu and in alpha. dF/dw is the exact complex-step Jacobian
(`models.trim.reduced_jacobian`); dF/dmu is a central difference (mu enters through the
vehicle's geometry, rebuilt by `model_params`). A branch is followed both ways from its
start until it leaves [mu_from, mu_to] (landing exactly on the end), closes on itself,
or leaves the aerodynamic tables / physical domain.

Special points are refined by bisection in the arclength on the test function's
sign (the tangent's mu component for folds; for Hopf and real crossings, the count of
unstable eigenvalues), to 1e-9 in scaled arclength. The model's aerodynamic tables are
natural cubic splines in alpha (C2), so the eigenvalues vary smoothly along a branch and
a Hopf point is a true crossing of the axis (|Re lambda| ~ 1e-9 at the refined point).
Beyond the tables' ends the coefficients are held at their end values, so the slopes jump
there: a stability change located at a table end is reported as kind "table_end", not
as a bifurcation. Each special point carries mu, alpha_p, gamma, airspeed, its critical
eigenvalue(s) (a Hopf point's pair +-i omega, with omega and the period 2 pi / omega)
and which side of it is stable (for a fold, which of the two sheets).

Confirmation by simulation (`confirm_special_point`, `confirm_diagram`). The nonlinear
model (`models.integrators`, RK4 at h = 0.01 s, the FMUs' integrator) is run on each side
of a special point, at mu -+ dmu (0.5 deg, at most half the distance to the nearest other
special point of the branch), and alpha_p is measured over the last periods:

* Hopf and branch points: from the trim on that side, pushed 0.5 deg of alpha_p along
  the critical mode, for max(60 s, 40 periods, 4 / |Re lambda|) (at most 600 s); on the
  stable side the push decays, on the other it grows to a sustained oscillation (a limit
  cycle: amplitude and period reported) or departs to another state (where it ends is
  reported). A mode that does not move alpha_p (symmetry breaking) is not simulated;
* folds: on the side with no trim near it, from the fold's own state: the motion leaves
  the fold (where alpha_p ends, and the trim it lands on); on the side of the two
  sheets, the stable sheet's trim pushed toward the unstable one returns (it persists).

The verdict (`Confirmation.confirmed`) goes into the special points' JSON and CSV and the
text report ("confirmed by simulation: ..."); the CLI runs it unless --no-confirm (a few
seconds for the default diagram).

Starting trims: `models.trim.find_trims` at mu_from, mu_to and the vehicle's own mu;
a start already on a traced branch is skipped, so every separate branch through those
three sections is traced once (an isola not crossing them would be missed).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .argtypes import finite_float
from .plots import save_figure
from ..models.dynamics import model_params, solve_system, solve_system_tuple
from ..models.errors import ModelInputError
from ..models.integrators import integrate_step, simulate
from ..models.trim import (NEUTRAL_TOL, REDUCED_NAMES, TrimResult, find_trims, full_state,
                           reduced_jacobian, reduced_rhs, reduced_state, solve_trim)
from ..models.vehicle import Vehicle, default_vehicle

BRAKES = {"zero": 0.0, "half": 0.5, "full": 1.0}
I_DPSI = REDUCED_NAMES.index("dpsi")
FREE = tuple(i for i in range(14) if i != I_DPSI)
# scaling of the continuation variables: angles [rad] and rates [rad/s] as they are,
# velocities [m/s] / 10, mu [rad] as it is
_SCALE = np.array([1.0 if not n.endswith("_h") else 10.0 for i, n in enumerate(REDUCED_NAMES) if i != I_DPSI]
                  + [1.0])
_ALPHAS_START = (4.0, 8.0, 12.0, 16.0, 22.0, 30.0, 40.0, 50.0, 60.0, 70.0, 78.0)   # find_trims' guesses + 78
RESIDUAL_TOL = 1e-9       # max |g| of all 14 reduced equations at an accepted point [SI rates]


# ----- data ----------------------------------------------------------------------------

@dataclass
class BranchPoint:
    """One trim on a branch."""

    mu: float                     # rigging angle [rad]
    z: np.ndarray                 # reduced state (14)
    alpha_p: float                # [rad]
    gamma: float                  # glide angle, positive descending [rad]
    airspeed: float               # [m/s]
    eigenvalues: np.ndarray       # non-neutral eigenvalues of dg/dz
    n_neutral: int
    tangent_mu: float             # mu component of the (unit, scaled) tangent
    residual: float               # max |g| over all 14 equations
    s: float = 0.0                # scaled arclength from the branch start

    @property
    def stable(self) -> bool:
        return bool(np.all(self.eigenvalues.real < 0.0))

    @property
    def n_unstable(self) -> int:
        return int(np.sum(self.eigenvalues.real > 0.0))


@dataclass
class SpecialPoint:
    kind: str                     # "fold", "hopf", "branch", or "table_end" (a stability change
                                  # where alpha_p crosses the end of the aerodynamic tables)
    brake: str
    delta_s: float
    branch: int
    mu: float
    alpha_p: float
    gamma: float
    airspeed: float
    frequency: float              # Hopf: omega = Im lambda of the critical pair [rad/s]; else 0
    critical: list                # critical eigenvalue(s) at the point [[re, im], ...]: Hopf the pair
                                  # +-i omega, fold and branch point the real one through zero
    stable_side: str              # Hopf/branch: "mu-" or "mu+", the side of mu where the branch is
                                  # stable ("" if neither); fold: which sheet is stable
    sheets_side: str = ""         # fold: the side of mu ("mu-" or "mu+") on which its two sheets lie
    z: np.ndarray = field(repr=False, default=None)
    neighbours: tuple = field(repr=False, default=())   # the branch points (a, b) around it
    confirmation: "Confirmation | None" = field(repr=False, default=None)

    @property
    def period(self) -> float:
        """2 pi / omega of a Hopf point's critical pair [s] (nan for the other kinds)."""
        return 2.0 * math.pi / self.frequency if self.frequency > 0.0 else float("nan")

    def as_dict(self) -> dict:
        return {"kind": self.kind, "brake": self.brake, "delta_s": self.delta_s, "branch": self.branch,
                "mu_deg": math.degrees(self.mu), "alpha_p_deg": math.degrees(self.alpha_p),
                "gamma_deg": math.degrees(self.gamma), "airspeed": self.airspeed,
                "frequency_rad_s": self.frequency,
                "period_s": self.period if self.frequency > 0.0 else None,
                "critical_eigenvalues": self.critical, "stable_side": self.stable_side,
                "sheets_side": self.sheets_side,
                "confirmation": self.confirmation.as_dict() if self.confirmation is not None else None}


@dataclass
class SideRun:
    """One simulation of the nonlinear model on one side of a special point."""

    side: str                     # "mu-" or "mu+"
    mu: float                     # [rad]
    start: str                    # what the run starts from
    trim_alpha_p: float           # the trim on this side the run is measured against [rad]; nan if none
    trim_stable: bool | None      # that trim's linear verdict (None: no trim)
    eigenvalue: complex           # its eigenvalue of the mode pushed (nan: no push) [1/s]
    perturbation: float           # initial alpha_p - trim_alpha_p [rad] (nan: no trim)
    t_end: float                  # simulated time [s]
    alpha_end: float              # mean alpha_p over the final window [rad]
    amplitude: float              # half peak-to-peak of alpha_p over the final window [rad]
    amplitude_before: float       # the same over the window before it [rad]
    period: float                 # mean period of alpha_p over the final window [s] (nan: none)
    outcome: str                  # "decays", "limit cycle", "grows", "departs", "stays", "leaves",
                                  # "no trim", "not simulated"
    detail: str                   # what happened, one clause

    def as_dict(self) -> dict:
        def deg(v):
            return math.degrees(v) if math.isfinite(v) else None
        return {"side": self.side, "mu_deg": math.degrees(self.mu), "start": self.start,
                "trim_alpha_p_deg": deg(self.trim_alpha_p), "trim_stable": self.trim_stable,
                "eigenvalue": ([self.eigenvalue.real, self.eigenvalue.imag]
                               if math.isfinite(self.eigenvalue.real) else None),
                "perturbation_deg": deg(self.perturbation), "t_end_s": self.t_end,
                "alpha_p_end_deg": deg(self.alpha_end), "amplitude_deg": deg(self.amplitude),
                "amplitude_before_deg": deg(self.amplitude_before),
                "period_s": self.period if math.isfinite(self.period) else None,
                "outcome": self.outcome, "detail": self.detail}


@dataclass
class Confirmation:
    """The simulations on both sides of a special point and their verdict."""

    kind: str
    dmu: float                    # distance in mu of the runs from the point [rad]
    runs: list                    # SideRun, the mu- side first
    confirmed: bool | None        # None: nothing to confirm (no stable side, a table end)
    summary: str

    def as_dict(self) -> dict:
        return {"dmu_deg": math.degrees(self.dmu), "confirmed": self.confirmed, "summary": self.summary,
                "runs": [r.as_dict() for r in self.runs]}


@dataclass
class Branch:
    brake: str
    delta_s: float
    index: int
    points: list                  # BranchPoint, ordered along the branch
    special: list                 # SpecialPoint
    ends: tuple                   # why each end stopped (low-arclength end, high end)
    cont: "Continuation" = field(default=None, repr=False)

    def mu(self):
        return np.array([p.mu for p in self.points])

    def alpha(self):
        return np.array([p.alpha_p for p in self.points])

    def solutions_at(self, mu: float) -> list:
        """The exact trims of this branch at mu: every crossing of mu, corrected by Newton
        with mu fixed (list of BranchPoint)."""
        cont = self.cont
        out = []
        pts = self.points
        for a, b in zip(pts[:-1], pts[1:]):
            if (a.mu - mu) * (b.mu - mu) <= 0.0 and a.mu != b.mu:
                f = (mu - a.mu) / (b.mu - a.mu)
                z0 = a.z + f * (b.z - a.z)
                try:
                    out.append(cont.point_at_mu(z0, mu))
                except ModelInputError:
                    continue
        # a point exactly on mu is seen by two segments
        uniq = []
        for p in out:
            if all(abs(p.alpha_p - q.alpha_p) > 1e-7 for q in uniq):
                uniq.append(p)
        return uniq


@dataclass
class Diagram:
    vehicle: str
    mu_from: float
    mu_to: float
    branches: list
    rho: float = 1.225

    @property
    def special(self) -> list:
        return [s for b in self.branches for s in b.special]


# ----- continuation ---------------------------------------------------------------------

class Continuation:
    """Pseudo-arclength continuation of straight-glide trims in mu at one brake setting."""

    def __init__(self, vehicle: Vehicle, delta_s: float, rho: float = 1.225, delta_a: float = 0.0,
                 dpsi: float = 0.0, drop_row: int | None = None, mu_step: float = 1e-6,
                 n_structural: int | None = None):
        self.vehicle = vehicle
        self.u = [float(delta_a), float(delta_s), 0.0, 0.0, 0.0, float(rho)]
        self.dpsi = float(dpsi)
        self.mu_step = mu_step
        self._params = {}
        self._jz = None
        self._J_last = None           # (y, scaled dF/dy) of the last tangent: the chord Jacobian
        self.drop_row = drop_row
        # the number of structurally neutral eigenvalues: those |lambda| < NEUTRAL_TOL at the
        # first point analysed, unless given
        self.n_structural = n_structural
        t = vehicle.tables
        self.alpha_range = (t.alpha[0], t.alpha[-1])

    # -- model evaluation
    def params(self, mu: float):
        p = self._params.get(mu)
        if p is None:
            if not (math.isfinite(mu) and abs(mu) <= 0.5):
                raise ModelInputError(f"mu = {mu!r} rad left the rigging range [-0.5, 0.5] rad")
            if len(self._params) > 64:
                self._params.clear()
            p = model_params(self.vehicle.with_rigging(mu))
            self._params[mu] = p
        return p

    def z_of(self, w) -> np.ndarray:
        z = np.empty(14)
        z[list(FREE)] = w
        z[I_DPSI] = self.dpsi
        return z

    def choose_drop_row(self, z, mu) -> int:
        """The redundant equation: the largest entry of the left null vector of dg/dz
        (dpsi column removed)."""
        J = reduced_jacobian(z, self.u, self.params(mu))[:, list(FREE)]
        U, s, _ = np.linalg.svd(J)
        return int(np.argmax(np.abs(U[:, -1])))

    def rows(self):
        return [i for i in range(14) if i != self.drop_row]

    def F(self, y) -> np.ndarray:
        z = self.z_of(y[:-1])
        return reduced_rhs(z, self.u, self.params(y[-1]))[self.rows()]

    def reduced_jac(self, z, mu) -> np.ndarray:
        """dg/dz (14 x 14, complex step) at (z, mu); the last one is kept (the tangent, the
        next corrector and the eigenvalues all need the Jacobian at the same point)."""
        key = (z.tobytes(), float(mu))
        if self._jz is None or self._jz[0] != key:
            self._jz = (key, reduced_jacobian(z, self.u, self.params(mu)))
        return self._jz[1]

    def jac(self, y) -> np.ndarray:
        """dF/d(w, mu) (13 x 14), unscaled."""
        mu = float(y[-1])
        z = self.z_of(y[:-1])
        Jz = self.reduced_jac(z, mu)
        d = self.mu_step
        if not abs(mu) + d <= 0.5:
            raise ModelInputError(f"mu = {mu!r} rad left the rigging range [-0.5, 0.5] rad")
        gp = reduced_rhs(z, self.u, model_params(self.vehicle.with_rigging(mu + d)))
        gm = reduced_rhs(z, self.u, model_params(self.vehicle.with_rigging(mu - d)))
        J = np.empty((13, 14))
        r = self.rows()
        J[:, :13] = Jz[np.ix_(r, list(FREE))]
        J[:, 13] = ((gp - gm) / (2 * d))[r]
        return J

    # -- geometry in scaled variables (Y = y / SCALE)
    def tangent(self, y, prev=None) -> np.ndarray:
        """Unit tangent in scaled variables, oriented along `prev` (or increasing mu)."""
        Js = self.jac(y) * _SCALE
        self._J_last = (np.array(y), Js)
        ref = prev if prev is not None else np.eye(14)[13]
        A = np.vstack([Js, ref])
        rhs = np.zeros(14)
        rhs[-1] = 1.0
        t = np.linalg.solve(A, rhs)
        return t / np.linalg.norm(t)

    def correct(self, y_pred, t, max_iter=12, tol=1e-11):
        """Chord Newton on [F(y); t.(Y - Y_pred)] = 0 from y_pred, with the Jacobian of the last
        tangent computation when it is near (refreshed when convergence stalls); returns
        (y, iterations) or raises ModelInputError."""
        y = np.array(y_pred, dtype=float)
        Yp = y_pred / _SCALE
        Js = None
        if self._J_last is not None and np.linalg.norm((self._J_last[0] - y) / _SCALE) < 0.05:
            Js = self._J_last[1]
        prev_step = math.inf
        for it in range(1, max_iter + 1):
            if Js is None:
                Js = self.jac(y) * _SCALE
            Fv = self.F(y)
            c = float(t @ (y / _SCALE - Yp))
            try:
                dY = np.linalg.solve(np.vstack([Js, t]), -np.append(Fv, c))
            except np.linalg.LinAlgError:
                raise ModelInputError("singular corrector system") from None
            y = y + dY * _SCALE
            if not np.all(np.isfinite(y)):
                raise ModelInputError("corrector diverged")
            step = float(np.max(np.abs(dY)))
            if step < 1e-12 or (step < 1e-8 and np.max(np.abs(self.F(y))) < tol):
                return y, it
            if step > 0.5 * prev_step:
                Js = None                      # the chord stalls: take a fresh Jacobian
            prev_step = step
        raise ModelInputError("corrector did not converge")

    def point_at_mu(self, z0, mu) -> BranchPoint:
        """Newton with mu fixed from reduced state z0 (dpsi held): the trim of the branch at mu."""
        w = np.asarray(z0, dtype=float)[list(FREE)].copy()
        if self.drop_row is None:
            self.dpsi = float(np.asarray(z0)[I_DPSI])
            self.drop_row = self.choose_drop_row(z0, mu)
        p = self.params(mu)
        r = self.rows()
        for _ in range(20):
            z = self.z_of(w)
            g = reduced_rhs(z, self.u, p)[r]
            J = reduced_jacobian(z, self.u, p)[np.ix_(r, list(FREE))]
            try:
                dw = np.linalg.solve(J, -g)
            except np.linalg.LinAlgError:
                raise ModelInputError("singular Jacobian (a fold) at this mu") from None
            w = w + dw
            if not np.all(np.isfinite(w)):
                raise ModelInputError(f"no trim on this branch at mu = {math.degrees(mu):.4f} deg")
            if np.max(np.abs(dw)) < 1e-13:
                break
        y = np.append(w, mu)
        if np.max(np.abs(self.F(y))) > 1e-9:
            raise ModelInputError(f"no trim on this branch at mu = {math.degrees(mu):.4f} deg")
        return self.analyse(y, tangent_mu=float("nan"))

    def analyse(self, y, tangent_mu: float, s: float = 0.0) -> BranchPoint:
        mu = float(y[-1])
        z = self.z_of(y[:-1])
        p = self.params(mu)
        g = reduced_rhs(z, self.u, p)
        x = full_state(z)
        sol = solve_system(x, self.u, p)
        lam = np.linalg.eigvals(self.reduced_jac(z, mu))
        if self.n_structural is None:
            self.n_structural = int(np.sum(np.abs(lam) < NEUTRAL_TOL))
        order = np.argsort(np.abs(lam), kind="stable")
        modes = lam[order[self.n_structural:]]
        un, ve, wd = x[15], x[16], x[17]
        return BranchPoint(mu=mu, z=z, alpha_p=float(sol.alpha_p), gamma=math.atan2(wd, math.hypot(un, ve)),
                           airspeed=float(sol.V_a), eigenvalues=np.sort_complex(modes),
                           n_neutral=self.n_structural, tangent_mu=tangent_mu,
                           residual=float(np.max(np.abs(g))), s=s)

    def in_table(self, alpha: float) -> bool:
        lo, hi = self.alpha_range
        return lo <= alpha <= hi

    def at_table_end(self, alpha: float, tol: float = 1e-7) -> bool:
        """alpha_p [rad] at one end of the aerodynamic tables (where the slopes jump)."""
        return min(abs(alpha - a) for a in self.alpha_range) < tol

    def in_domain(self, pt: BranchPoint) -> str:
        lo, hi = self.alpha_range
        margin = math.radians(5.0)
        if not (lo - margin <= pt.alpha_p <= hi + margin):
            return (f"alpha_p = {math.degrees(pt.alpha_p):.2f} deg is more than 5 deg outside the "
                    f"aerodynamic tables")
        if abs(pt.z[1]) > 1.45 or abs(pt.z[3]) > 1.45:
            return "pitch beyond 83 deg"
        if pt.airspeed < 0.5:
            return "airspeed below 0.5 m/s"
        return ""

    # -- following
    def follow(self, start: TrimResult | np.ndarray, mu0: float, mu_from: float, mu_to: float, *,
               ds: float = 0.01, ds_min: float = 1e-6, ds_max: float = 0.02, max_points: int = 4000,
               max_dmu: float = math.radians(0.25), max_dalpha: float = math.radians(0.25)) -> tuple[list, tuple]:
        """Follow the branch through `start` (TrimResult or reduced state at mu0) both ways.

        Returns (points ordered by arclength, (reason the low end stopped, reason the high end stopped)).
        """
        z0 = start.z if isinstance(start, TrimResult) else np.asarray(start, dtype=float)
        self.dpsi = float(z0[I_DPSI])
        if self.drop_row is None:
            self.drop_row = self.choose_drop_row(z0, mu0)
        y0 = np.append(z0[list(FREE)], mu0)
        t0 = self.tangent(y0)
        first = self.analyse(y0, tangent_mu=float(t0[-1]))
        lo, hi = min(mu_from, mu_to), max(mu_from, mu_to)
        halves, reasons = [], []
        for sign in (-1.0, 1.0):
            pts, why = self._one_way(y0, sign * t0, first, lo, hi, ds, ds_min, ds_max, max_points, max_dmu,
                                     max_dalpha)
            halves.append(pts)
            reasons.append(why)
        back = halves[0][1:][::-1]
        for p in back:
            p.tangent_mu = -p.tangent_mu     # orient every tangent along increasing arclength
            p.s = -p.s
        pts = back + halves[1]
        s0 = pts[0].s
        for p in pts:
            p.s -= s0
        return pts, (reasons[0], reasons[1])

    def _one_way(self, y0, t0, first, lo, hi, ds, ds_min, ds_max, max_points, max_dmu, max_dalpha):
        pts = [BranchPoint(**{**first.__dict__, "tangent_mu": float(t0[-1])})]
        y, t, s = y0.copy(), t0.copy(), 0.0
        h = ds
        reason = "point limit"
        while len(pts) < max_points:
            h = min(h, max_dmu / max(abs(t[-1]), 1e-12))
            y_pred = y + h * t * _SCALE
            try:
                y_new, it = self.correct(y_pred, t)
            except ModelInputError:
                h *= 0.5
                if h < ds_min:
                    reason = "corrector failed (step below minimum)"
                    break
                continue
            # refuse steps that jumped too far from the prediction (a different branch)
            if np.linalg.norm((y_new - y_pred) / _SCALE) > 0.5 * h + 1e-9:
                h *= 0.5
                if h < ds_min:
                    reason = "corrector jumped (step below minimum)"
                    break
                continue
            t_new = self.tangent(y_new, t)
            s_new = s + float(np.linalg.norm((y_new - y) / _SCALE))
            mu_new = y_new[-1]
            if not (lo <= mu_new <= hi):
                edge = hi if mu_new > hi else lo
                try:
                    f = (edge - y[-1]) / (mu_new - y[-1])
                    z_edge = self.z_of(y[:-1] + f * (y_new[:-1] - y[:-1]))
                    p_edge = self.point_at_mu(z_edge, edge)
                    yt = np.append(p_edge.z[list(FREE)], edge)
                    te = self.tangent(yt, t)
                    p_edge.tangent_mu = float(te[-1])
                    p_edge.s = s + float(np.linalg.norm((yt - y) / _SCALE))
                    if p_edge.s - s > 1e-9:       # not the last point again (a start on the edge)
                        pts.append(p_edge)
                except ModelInputError:
                    pass
                reason = f"reached mu = {math.degrees(edge):g} deg"
                break
            pt = self.analyse(y_new, tangent_mu=float(t_new[-1]), s=s_new)
            d_alpha = abs(pt.alpha_p - pts[-1].alpha_p)
            if d_alpha > max_dalpha and h > ds_min:
                # at most a quarter degree of alpha per step: where alpha_p moves fast (near
                # folds) the branch stays resolved, so no pair of stability changes falls in
                # one interval and cancels unseen
                h = max(ds_min, h * 0.8 * max_dalpha / d_alpha)
                continue
            if pt.residual > RESIDUAL_TOL:
                reason = f"residual of the dropped equation {pt.residual:.3g}: not a trim"
                break
            why = self.in_domain(pt)
            if why:
                reason = why
                break
            pts.append(pt)
            # closed loop: back at the start, heading the same way
            if len(pts) > 10 and np.linalg.norm((y_new - y0) / _SCALE) < 0.5 * h and t_new @ t0 > 0.9:
                reason = "branch closed on itself"
                break
            y, t, s = y_new, t_new, s_new
            h = min(ds_max, h * (1.5 if it <= 3 else (1.0 if it <= 5 else 0.5)))
        return pts, reason

    # -- special points
    def _point_along(self, a: BranchPoint, chord_t, m: float) -> BranchPoint:
        """The branch point at scaled distance m from a along the unit chord direction
        chord_t (corrector with the arclength condition on the chord; tangent oriented
        along the chord, i.e. the direction of travel)."""
        ya = np.append(a.z[list(FREE)], a.mu)
        y, _ = self.correct(ya + m * chord_t * _SCALE, chord_t)
        tm = self.tangent(y, chord_t)
        return self.analyse(y, tangent_mu=float(tm[-1]), s=a.s + m)

    def locate(self, a: BranchPoint, b: BranchPoint, test) -> tuple:
        """Bisection in arclength between neighbouring points a, b for a sign/count change of
        test(point) (a value at a, another at b); returns the points just before and just
        after the change (1e-9 apart in scaled arclength)."""
        ya = np.append(a.z[list(FREE)], a.mu)
        yb = np.append(b.z[list(FREE)], b.mu)
        chord = (yb - ya) / _SCALE
        L = float(np.linalg.norm(chord))
        t = chord / L
        va = test(a)
        lo_s, hi_s = 0.0, L
        best = (a, b)
        for _ in range(60):
            if hi_s - lo_s < 1e-9:
                break
            m = 0.5 * (lo_s + hi_s)
            try:
                pm = self._point_along(a, t, m)
            except ModelInputError:
                break
            if test(pm) == va:
                lo_s, best = m, (pm, best[1])
            else:
                hi_s, best = m, (best[0], pm)
        return best


def _nearest_axis(p: BranchPoint, k=2) -> list:
    """The k eigenvalues of p nearest the imaginary axis, [[re, im], ...]."""
    lam = p.eigenvalues
    idx = np.argsort(np.abs(lam.real))[:k]
    return [[float(lam[i].real), float(lam[i].imag)] for i in idx]


def _critical(p: BranchPoint, oscillatory: bool) -> complex:
    """The critical eigenvalue at p: the complex one (Im > 0) nearest the imaginary axis, or the
    real one nearest zero."""
    lam = p.eigenvalues
    cands = lam[lam.imag > 1e-6] if oscillatory else lam[np.abs(lam.imag) <= 1e-6]
    if cands.size == 0:
        return complex("nan")
    return complex(cands[int(np.argmin(np.abs(cands.real)))])


def find_special_points(cont: Continuation, pts: list, brake: str, delta_s: float, branch: int) -> list:
    """Folds, Hopf and branch points between consecutive points of a branch, refined.

    An interval holds a fold when the tangent's mu component changes sign (located by
    bisection on that sign). Where the number of unstable eigenvalues changes, the change
    is located by bisection on the count and classified by the eigenvalues that changed
    side: a complex pair, a Hopf point; a real one, the fold's own crossing (already
    reported) or, with no fold in the interval, a branch point. A complex pair that meets
    on the real axis changes no count and is no event. A change located at an end of the
    aerodynamic tables is a "table_end": the eigenvalues jump across the axis there.

    The critical eigenvalue is taken at whichever of the two points bracketing the crossing
    has it nearer the axis. Which side is stable comes from those two points for Hopf and
    branch points, and from the interval's ends (one on each sheet) for a fold.
    """
    out = []
    for a, b in zip(pts[:-1], pts[1:]):
        fold = (np.isfinite(a.tangent_mu) and np.isfinite(b.tangent_mu)
                and (a.tangent_mu > 0) != (b.tangent_mu > 0))
        events = []
        if fold:
            p0, p1 = cont.locate(a, b, lambda q: q.tangent_mu > 0)
            events.append(("fold", p0, p1))
        if a.n_unstable != b.n_unstable:
            p0, p1 = cont.locate(a, b, lambda q: q.n_unstable)
            # what crossed: compare the real and the complex unstable counts either side
            d_cplx = _n_unstable(p1, complex_=True) - _n_unstable(p0, complex_=True)
            if d_cplx != 0:
                events.append(("hopf", p0, p1))
            elif not fold:
                events.append(("branch", p0, p1))
        for kind, p0, p1 in events:
            if cont.at_table_end(p1.alpha_p):
                kind = "table_end"
            side, sheets, omega = "", "", 0.0
            if kind == "fold":
                lo_a, hi_a = (a, b) if a.alpha_p < b.alpha_p else (b, a)
                side = {(True, True): "both sheets", (False, False): "neither sheet",
                        (True, False): "lower-alpha sheet", (False, True): "higher-alpha sheet"}[
                    (lo_a.stable, hi_a.stable)]
                sheets = "mu-" if a.mu < p1.mu else "mu+"
            elif p0.stable != p1.stable:
                stable_pt, other = (p0, p1) if p0.stable else (p1, p0)
                side = "mu-" if stable_pt.mu < other.mu else "mu+"
            if kind == "table_end":
                p, critical = p1, _nearest_axis(p0) + _nearest_axis(p1)
            else:
                cands = [(q, _critical(q, kind == "hopf")) for q in (p0, p1)]
                p, lc = min(cands, key=lambda c: abs(c[1].real) if np.isfinite(c[1].real) else np.inf)
                if kind == "hopf":
                    omega = lc.imag
                    critical = [[lc.real, lc.imag], [lc.real, -lc.imag]]
                else:
                    critical = [[lc.real, 0.0]]
            out.append(SpecialPoint(kind=kind, brake=brake, delta_s=delta_s, branch=branch, mu=p.mu,
                                    alpha_p=p.alpha_p, gamma=p.gamma, airspeed=p.airspeed, frequency=omega,
                                    critical=critical, stable_side=side, sheets_side=sheets, z=p.z.copy(),
                                    neighbours=(a, b)))
    return out


def _n_unstable(p: BranchPoint, complex_: bool) -> int:
    lam = p.eigenvalues
    c = np.abs(lam.imag) > 1e-6
    return int(np.sum((lam.real > 0) & (c if complex_ else ~c)))


def _covered(branches: list, tr: TrimResult, mu: float, tol=math.radians(0.01)) -> bool:
    for br in branches:
        for p in br.solutions_at(mu):
            if abs(p.alpha_p - tr.alpha_p) < tol:
                return True
    return False


def trace_brake(brake: str, vehicle: Vehicle | None = None, mu_from: float = math.radians(-10.0),
                mu_to: float = math.radians(15.0), rho: float = 1.225, ds_max: float = 0.02,
                extra_starts=()) -> list:
    """All branches of straight-glide trims at one brake setting over [mu_from, mu_to]."""
    v = vehicle if vehicle is not None else default_vehicle()
    if brake not in BRAKES:
        raise ModelInputError(f"brake = {brake!r}; expected one of {', '.join(BRAKES)}")
    ds = BRAKES[brake]
    starts = []
    for mu in [mu_from, mu_to, v.mu] + list(extra_starts):
        if not (min(mu_from, mu_to) <= mu <= max(mu_from, mu_to)):
            continue
        for tr in find_trims(0.0, ds, model_params(v.with_rigging(mu)), rho, alphas_deg=_ALPHAS_START):
            starts.append((mu, tr))
    branches: list[Branch] = []
    for mu, tr in starts:
        cont = Continuation(v, ds, rho)
        if branches and _covered(branches, tr, mu):
            continue
        pts, ends = cont.follow(tr, mu, mu_from, mu_to, ds_max=ds_max)
        br = Branch(brake=brake, delta_s=ds, index=len(branches), points=pts, special=[], ends=ends, cont=cont)
        br.special = find_special_points(cont, pts, brake, ds, br.index)
        branches.append(br)
    return branches


def bifurcation_diagram(brakes=("zero", "half", "full"), vehicle: Vehicle | None = None,
                        mu_from: float = math.radians(-10.0), mu_to: float = math.radians(15.0),
                        rho: float = 1.225) -> Diagram:
    v = vehicle if vehicle is not None else default_vehicle()
    branches = []
    for b in brakes:
        for br in trace_brake(b, v, mu_from, mu_to, rho):
            br.index = len(branches)
            for s in br.special:
                s.branch = br.index
            branches.append(br)
    return Diagram(vehicle=v.name, mu_from=mu_from, mu_to=mu_to, branches=branches, rho=rho)


# ----- output ---------------------------------------------------------------------------

def write_csv(diagram: Diagram, path: Path) -> Path:
    """One row per branch point: brake, branch, mu, alpha_p, gamma, stable, ..."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["brake", "delta_s", "branch", "mu_deg", "alpha_p_deg", "gamma_deg", "stable", "airspeed",
                    "n_unstable", "max_real_eig", "in_table"])
        for br in diagram.branches:
            for p in br.points:
                w.writerow([br.brake, br.delta_s, br.index, f"{math.degrees(p.mu):.6f}",
                            f"{math.degrees(p.alpha_p):.6f}", f"{math.degrees(p.gamma):.6f}",
                            int(p.stable), f"{p.airspeed:.6f}", p.n_unstable,
                            f"{float(np.max(p.eigenvalues.real)):.6g}", int(br.cont.in_table(p.alpha_p))])
    return path


def write_special_csv(diagram: Diagram, path: Path) -> Path:
    """One row per special point: where it is, its critical eigenvalue (for a Hopf point the one
    with Im > 0, its frequency and period), which side is stable, and the verdict of the
    confirmation by simulation (1, 0, or empty when there is none)."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["kind", "brake", "branch", "mu_deg", "alpha_p_deg", "gamma_deg", "frequency_rad_s",
                    "stable_side", "airspeed", "period_s", "critical_re", "critical_im", "sheets_side",
                    "confirmed"])
        for sp in diagram.special:
            re, im = sp.critical[0] if sp.kind != "table_end" else ("", "")
            conf = sp.confirmation.confirmed if sp.confirmation is not None else None
            w.writerow([sp.kind, sp.brake, sp.branch, f"{math.degrees(sp.mu):.6f}", f"{math.degrees(sp.alpha_p):.6f}",
                        f"{math.degrees(sp.gamma):.6f}", f"{sp.frequency:.6f}", sp.stable_side,
                        f"{sp.airspeed:.6f}", f"{sp.period:.6f}" if sp.frequency > 0.0 else "",
                        f"{re:.6g}" if re != "" else "", f"{im:.6g}" if im != "" else "", sp.sheets_side,
                        "" if conf is None else int(conf)])
    return path


def special_points_json(diagram: Diagram) -> dict:
    return {"vehicle": diagram.vehicle, "mu_from_deg": math.degrees(diagram.mu_from),
            "mu_to_deg": math.degrees(diagram.mu_to),
            "branches": [{"brake": b.brake, "delta_s": b.delta_s, "branch": b.index, "points": len(b.points),
                          "mu_range_deg": [math.degrees(float(np.min(b.mu()))), math.degrees(float(np.max(b.mu())))],
                          "alpha_range_deg": [math.degrees(float(np.min(b.alpha()))),
                                              math.degrees(float(np.max(b.alpha())))],
                          "ends": list(b.ends)} for b in diagram.branches],
            "special_points": [s.as_dict() for s in diagram.special]}


_COLORS = {"zero": "tab:blue", "half": "tab:green", "full": "tab:red"}
_MARKERS = {"hopf": dict(marker="s", color="k"), "fold": dict(marker="o", mfc="none"),
            "branch": dict(marker="^", mfc="none"), "table_end": dict(marker="s", mfc="none", mec="k")}
_LABELS = {"hopf": "Hopf point", "fold": "fold", "branch": "branch point",
           "table_end": "stability change at the end of the aero tables"}


def plot(diagram: Diagram, out_dir: Path) -> list:
    """Seed-style figures: alpha_p and gamma versus mu, full line stable, dashed unstable,
    squares at Hopf points, open circles at folds, triangles at branch points."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    out_dir = Path(out_dir)
    files = []
    for qty, label, fname in (("alpha_p", r"$\alpha_p$ [deg]", "bifurcation_alpha.png"),
                              ("gamma", r"$\gamma$ [deg]", "bifurcation_gamma.png")):
        fig, ax = plt.subplots(figsize=(7.5, 6))
        for br in diagram.branches:
            mu = np.degrees(br.mu())
            yv = np.degrees([getattr(p, qty) for p in br.points])
            st = np.array([p.stable for p in br.points])
            c = _COLORS.get(br.brake, "k")
            # split into runs of equal stability, sharing the boundary point
            start = 0
            for i in range(1, len(st) + 1):
                if i == len(st) or st[i] != st[start]:
                    j = min(i + 1, len(st))
                    ax.plot(mu[start:j], yv[start:j], "-" if st[start] else "--", color=c, lw=1.6)
                    start = i
        for s in diagram.special:
            val = math.degrees(s.alpha_p if qty == "alpha_p" else s.gamma)
            style = {"mec": _COLORS.get(s.brake, "k"), **_MARKERS[s.kind]}
            ax.plot(math.degrees(s.mu), val, ls="none", ms=7, zorder=5, **style)
        handles = [Line2D([], [], color=_COLORS[b], label=f"{b} brake") for b in _COLORS
                   if any(br.brake == b for br in diagram.branches)]
        handles += [Line2D([], [], color="k", ls="-", label="stable trim"),
                    Line2D([], [], color="k", ls="--", label="unstable trim")]
        kinds = {s.kind for s in diagram.special} | {"hopf", "fold"}
        handles += [Line2D([], [], ls="none", label=_LABELS[k], **{"mec": "k", **_MARKERS[k]})
                    for k in _MARKERS if k in kinds]
        ax.legend(handles=handles, loc="best", fontsize=9)
        ax.set_xlabel(r"rigging angle $\mu$ [deg]")
        ax.set_ylabel(label)
        ax.set_xlim(math.degrees(diagram.mu_from), math.degrees(diagram.mu_to))
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{diagram.vehicle}: straight-glide trims versus rigging angle")
        files.append(save_figure(fig, out_dir / fname, dpi=120))
    return files


def _describe(s: SpecialPoint) -> str:
    """The critical eigenvalue(s) and the stable side of a special point, for the report."""
    if s.kind == "hopf":
        re, im = s.critical[0]
        eig = (f"lambda = {re:.1e} +- {im:.4f}i 1/s (omega = {s.frequency:.4f} rad/s, "
               f"period {s.period:.3f} s)")
    elif s.kind == "table_end":
        eig = "eigenvalues nearest the axis " + ", ".join(f"{re:.4f}{im:+.4f}i" for re, im in s.critical)
    else:
        eig = f"lambda = {s.critical[0][0]:.1e} 1/s"
    side = {"mu-": "stable below it", "mu+": "stable above it", "": "unstable on both sides"}.get(
        s.stable_side, f"stable: {s.stable_side}")
    if s.kind == "fold":
        side = f"sheets for mu {'below' if s.sheets_side == 'mu-' else 'above'} it, {side}"
    return f"{eig}; {side}"


def report_text(diagram: Diagram) -> str:
    lines = [f"Trim branches of {diagram.vehicle}, mu from {math.degrees(diagram.mu_from):g} to "
             f"{math.degrees(diagram.mu_to):g} deg (straight glides, still air, rho = {diagram.rho:g} kg/m3)"]
    for br in diagram.branches:
        mu = np.degrees(br.mu())
        al = np.degrees(br.alpha())
        n_st = sum(p.stable for p in br.points)
        lines.append(f"  branch {br.index} ({br.brake} brake): {len(br.points)} points, "
                     f"mu {mu.min():.2f}..{mu.max():.2f} deg, alpha_p {al.min():.2f}..{al.max():.2f} deg, "
                     f"{n_st} stable / {len(br.points) - n_st} unstable; ends: {br.ends[0]}; {br.ends[1]}")
        out = [p for p in br.points if not br.cont.in_table(p.alpha_p)]
        if out:
            lines.append(f"    {len(out)} points beyond the aerodynamic tables (alpha_p up to "
                         f"{max(math.degrees(p.alpha_p) for p in out):.2f} deg, mu down to "
                         f"{min(math.degrees(p.mu) for p in out):.2f} deg): coefficients held at the table's end")
    if not diagram.special:
        lines.append("  no special points")
    for s in diagram.special:
        lines.append(f"  {s.kind:6s} {s.brake:4s} brake, branch {s.branch}: mu = {math.degrees(s.mu):8.4f} deg, "
                     f"alpha_p = {math.degrees(s.alpha_p):7.3f} deg, gamma = {math.degrees(s.gamma):7.3f} deg, "
                     f"V = {s.airspeed:6.3f} m/s; {_describe(s)}")
        if s.confirmation is not None:
            lines.append(f"    {s.confirmation.summary}")
    return "\n".join(lines)


# ----- confirmation by simulation ---------------------------------------------------------

CONFIRM_DMU = math.radians(0.5)       # distance in mu of the runs from the special point [rad]
CONFIRM_PUSH = math.radians(0.5)      # initial push of alpha_p along the critical mode [rad]
_H0 = 10000.0                         # start height of the runs [m] (nothing depends on it)


def _alpha_of(x, u, params) -> float:
    return float(solve_system_tuple(x, u, params).alpha_p)


def _run(x0, params, u, t_end: float, h: float):
    """RK4 from x0 for t_end, or until the state leaves the model's domain.

    Returns (t, alpha_p, the last state, why it stopped early or "")."""
    u = list(u)
    x = [float(v) for v in x0]
    ts, al = [0.0], [_alpha_of(x, u, params)]
    why = ""
    for k in range(max(1, int(round(t_end / h)))):
        try:
            x_new = integrate_step(x, u, params, k * h, h)
        except ModelInputError:
            why = f"left the model's domain at t = {k * h:.1f} s (non-finite state)"
            break
        if abs(x_new[4]) > 1.45 or abs(x_new[7]) > 1.45:
            why = f"left the model's domain at t = {k * h:.1f} s (pitch beyond 83 deg)"
            break
        x = x_new
        ts.append((k + 1) * h)
        al.append(_alpha_of(x, u, params))
    return np.array(ts), np.array(al), x, why


def _measure(t, alpha, window: float) -> dict:
    """alpha_p over the final window and the windows before it and at mid-run: mean, half
    peak-to-peak, and the mean period between upward crossings of the mean (nan if fewer than
    three crossings)."""
    t1 = t[-1]
    window = min(window, 0.25 * t1)

    def amp(lo, hi):
        seg = alpha[(t >= lo) & (t <= hi)]
        return 0.5 * float(np.ptp(seg)) if seg.size else float("nan")

    keep = t >= t1 - window
    tw, last = t[keep], alpha[keep]
    mean = float(np.mean(last))
    d = last - mean
    up = np.nonzero((d[:-1] < 0.0) & (d[1:] >= 0.0))[0]
    tc = tw[up] - d[up] * (tw[up + 1] - tw[up]) / (d[up + 1] - d[up])
    period = float(np.mean(np.diff(tc))) if tc.size >= 3 else float("nan")
    return {"mean": mean, "amp": amp(t1 - window, t1), "before": amp(t1 - 2 * window, t1 - window),
            "mid": amp(0.5 * t1 - window, 0.5 * t1), "period": period, "lo": float(np.min(last)),
            "hi": float(np.max(last))}


def _classify(alpha_trim: float, a0: float, m: dict, t_end: float, why: str) -> tuple:
    """(outcome, detail) of a run started from a trim pushed by a0 in alpha_p."""
    D = math.degrees
    amp, mean = m["amp"], m["mean"]
    if why:
        return "departs", why
    if abs(mean - alpha_trim) > max(amp, 0.5 * abs(a0)):
        osc = (f", oscillating +-{D(amp):.2f} deg (period {m['period']:.2f} s)"
               if amp > math.radians(0.05) and math.isfinite(m["period"]) else ", a steady glide")
        return "departs", f"departs to alpha_p = {D(mean):.2f} deg{osc} within {t_end:.0f} s"
    r_prev = amp / m["before"] if m["before"] > 0.0 else 1.0
    r_mid = amp / m["mid"] if m["mid"] > 0.0 else 1.0
    push = f"the {D(abs(a0)):.2f} deg push"
    if amp < 0.01 * abs(a0) or (r_mid < 0.8 and r_prev < 1.0):
        return "decays", f"{push} decays to {D(amp):.1e} deg in {t_end:.0f} s"
    if r_prev > 1.1 or (r_mid > 1.25 and r_prev > 1.02):
        return "grows", f"{push} grows to +-{D(amp):.2f} deg in {t_end:.0f} s, still growing"
    return "limit cycle", (f"{push} settles on a limit cycle of +-{D(amp):.3f} deg about alpha_p = "
                           f"{D(mean):.2f} deg, period {m['period']:.3f} s")


def _push(cont: Continuation, pt: BranchPoint, amount: float, lam_ref: complex | None = None,
          toward: BranchPoint | None = None) -> tuple:
    """The 18-state start of a run: trim pt displaced so that alpha_p moves by `amount`, along
    the eigenvector of the mode nearest lam_ref (for a complex mode, at the phase where the
    displacement is all in alpha_p's direction), or straight toward the trim `toward`.
    Returns (x0, the actual change of alpha_p, the mode's eigenvalue; for `toward`, the real
    eigenvalue nearest zero)."""
    p = cont.params(pt.mu)
    lam, V = np.linalg.eig(cont.reduced_jac(pt.z, pt.mu))

    def d_alpha(dz, e=1e-6):
        return (_alpha_of(full_state(pt.z + e * dz, h=_H0), cont.u, p)
                - _alpha_of(full_state(pt.z - e * dz, h=_H0), cont.u, p)) / (2 * e)

    if toward is not None:
        w = toward.z - pt.z
        gain = d_alpha(w)
        mode = _critical(pt, oscillatory=False)
    else:
        i = int(np.argmin(np.abs(lam - lam_ref)))
        v = V[:, i]
        mode = complex(lam[i])
        c = complex(d_alpha(v.real), d_alpha(v.imag))
        if abs(mode.imag) > 1e-6:
            w, gain = np.real(v * np.conj(c) / abs(c)), abs(c)
        else:
            w, gain = np.real(v), c.real
    if not abs(gain) > 1e-9:
        raise ModelInputError("the push direction does not move alpha_p")
    x0 = full_state(pt.z + (amount / gain) * w, h=_H0)
    return x0, _alpha_of(x0, cont.u, p) - pt.alpha_p, mode


def _duration(lam: complex, t_min: float, n_periods: float, t_max: float) -> tuple:
    """(run length, measuring window) for a run along the mode lam: at least t_min, n_periods
    of its oscillation and 4 / |Re lambda| (e^4 of linear growth or decay), at most t_max;
    the window is five periods (10 s for a real mode)."""
    period = 2.0 * math.pi / abs(lam.imag) if abs(lam.imag) > 1e-6 else float("nan")
    t = t_min
    if math.isfinite(period):
        t = max(t, n_periods * period)
    if abs(lam.real) > 0.0:
        t = max(t, 4.0 / abs(lam.real))
    return min(t, t_max), (5.0 * period if math.isfinite(period) else 10.0)


def _no_run(side: str, mu: float, start: str, outcome: str, detail: str) -> SideRun:
    nan = float("nan")
    return SideRun(side=side, mu=mu, start=start, trim_alpha_p=nan, trim_stable=None, eigenvalue=complex(nan),
                   perturbation=nan,
                   t_end=0.0, alpha_end=nan, amplitude=nan, amplitude_before=nan, period=nan,
                   outcome=outcome, detail=detail)


def _trim_run(cont: Continuation, side: str, pt: BranchPoint, push: float, h: float, t_min: float,
              n_periods: float, t_max: float, start: str, lam_ref: complex | None = None,
              toward: BranchPoint | None = None) -> SideRun:
    """Simulate from trim pt pushed (see `_push`); classify what follows."""
    x0, a0, lam = _push(cont, pt, push, lam_ref, toward)
    t_end, window = _duration(lam, t_min, n_periods, t_max)
    t, al, _, why = _run(x0, cont.params(pt.mu), cont.u, t_end, h)
    m = _measure(t, al, window)
    outcome, detail = _classify(pt.alpha_p, a0, m, float(t[-1]), why)
    return SideRun(side=side, mu=pt.mu, start=start, trim_alpha_p=pt.alpha_p, trim_stable=pt.stable,
                   eigenvalue=lam, perturbation=a0, t_end=float(t[-1]), alpha_end=m["mean"], amplitude=m["amp"],
                   amplitude_before=m["before"], period=m["period"], outcome=outcome, detail=detail)


def _side_mu(sp: SpecialPoint, side: str, dmu: float) -> float:
    mu = sp.mu - dmu if side == "mu-" else sp.mu + dmu
    return max(-0.5, min(0.5, mu))


def _confirm_crossing(sp, cont, dmu, push, h, t_min, n_periods, t_max) -> Confirmation:
    """Hopf or branch point: from the trim on each side, pushed along the critical mode."""
    runs = []
    lam_ref = complex(*sp.critical[0])
    start = "the trim, pushed along the critical mode"
    for side in ("mu-", "mu+"):
        mu = _side_mu(sp, side, dmu)
        near = min(sp.neighbours, key=lambda q: q.mu if side == "mu-" else -q.mu) if sp.neighbours else None
        try:
            pt = cont.point_at_mu(near.z if near is not None else sp.z, mu)
        except ModelInputError as exc:
            runs.append(_no_run(side, mu, start, "no trim", f"no trim on the branch here ({exc})"))
            continue
        lam = pt.eigenvalues
        ref = lam[int(np.argmin(np.abs(lam - lam_ref)))]
        try:
            runs.append(_trim_run(cont, side, pt, push, h, t_min, n_periods, t_max, start, lam_ref=complex(ref)))
        except ModelInputError as exc:     # e.g. a symmetry-breaking mode, alpha_p unmoved to first order
            runs.append(_no_run(side, mu, start, "not simulated", str(exc)))
    confirmed = None
    if sp.stable_side in ("mu-", "mu+") and all(r.outcome != "not simulated" for r in runs):
        stable = next(r for r in runs if r.side == sp.stable_side)
        other = next(r for r in runs if r.side != sp.stable_side)
        confirmed = stable.outcome == "decays" and other.outcome in ("limit cycle", "grows", "departs")
    return Confirmation(kind=sp.kind, dmu=dmu, runs=runs, confirmed=confirmed, summary=_summary(confirmed, runs))


def _fold_sheets(sp: SpecialPoint, cont: Continuation, mu_s: float) -> list:
    """The trims of the fold's two sheets at mu_s, traced from the branch point next to the fold
    through it (BranchPoint, sorted by alpha_p; fewer than two if a sheet could not be traced)."""
    a = sp.neighbours[0]
    lo, hi = sorted((mu_s, 2.0 * sp.mu - mu_s))
    lo, hi = min(lo, a.mu), max(hi, a.mu)
    pts, ends = cont.follow(a.z, a.mu, lo, hi)
    sheets = []
    for q, why in ((pts[0], ends[0]), (pts[-1], ends[1])):
        if not why.startswith("reached mu"):
            continue
        try:
            sheets.append(q if q.mu == mu_s else cont.point_at_mu(q.z, mu_s))
        except ModelInputError:
            continue
    if len(sheets) == 2 and abs(sheets[0].alpha_p - sheets[1].alpha_p) < 1e-7:
        sheets = sheets[:1]
    return sorted(sheets, key=lambda q: q.alpha_p)


def _confirm_fold(sp, rho, cont, dmu, push, h, t_min, n_periods, t_max) -> Confirmation:
    """Fold: from the fold's state where there is no trim near it (the motion must leave), and
    from the stable sheet's trim pushed toward the other sheet where the two sheets lie."""
    D = math.degrees
    sheets_side = sp.sheets_side
    empty_side = "mu+" if sheets_side == "mu-" else "mu-"
    mu_s, mu_e = _side_mu(sp, sheets_side, dmu), _side_mu(sp, empty_side, dmu)
    sheets = _fold_sheets(sp, cont, mu_s)
    sep = abs(sheets[1].alpha_p - sheets[0].alpha_p) if len(sheets) == 2 else 0.0

    # the side with no trim near the fold: start at the fold's own state
    p_e = cont.params(mu_e)
    # long enough for the slowest mode but the fold's own to settle (e^4)
    lam = sheets[0].eigenvalues if sheets else sp.neighbours[0].eigenvalues
    lam = np.delete(lam, int(np.argmin(np.abs(lam))))
    slow = float(np.min(np.abs(lam.real))) if lam.size else 0.0
    t_end = min(t_max, max(t_min, 4.0 / slow if slow > 0.0 else t_min))
    t, al, x_end, why = _run(full_state(sp.z, h=_H0), p_e, cont.u, t_end, h)
    m = _measure(t, al, 10.0)
    reach = max(sep, push, m["amp"])
    if why:
        outcome, detail = "leaves", f"leaves the fold and {why}"
    elif abs(m["mean"] - sp.alpha_p) > reach:
        outcome, detail = "leaves", f"leaves the fold: alpha_p ends at {D(m['mean']):.2f} deg"
        if m["amp"] > math.radians(0.05):
            detail += f", oscillating +-{D(m['amp']):.2f} deg"
        else:
            try:
                tr = solve_trim(0.0, sp.delta_s, p_e, rho, guess=reduced_state(x_end))
                if abs(tr.alpha_p - m["mean"]) < math.radians(0.05):
                    detail += (f", on the {'stable' if tr.stable else 'unstable'} trim there "
                               f"(gamma = {D(tr.gamma):.2f} deg)")
            except ModelInputError:
                pass
        detail += f" ({t[-1]:.0f} s)"
    else:
        outcome, detail = "stays", f"stays near the fold: alpha_p {D(m['mean']):.2f} deg after {t[-1]:.0f} s"
    run_e = SideRun(side=empty_side, mu=mu_e, start="the fold's state (no trim near it)",
                    trim_alpha_p=float("nan"), trim_stable=None, eigenvalue=complex("nan"),
                    perturbation=float("nan"), t_end=float(t[-1]),
                    alpha_end=m["mean"], amplitude=m["amp"], amplitude_before=m["before"], period=m["period"],
                    outcome=outcome, detail=detail)

    # the side of the two sheets: the stable sheet's trim, pushed toward the other sheet
    stable = [q for q in sheets if q.stable]
    start = "the stable sheet's trim, pushed toward the other sheet"
    if len(sheets) < 2:
        run_s = _no_run(sheets_side, mu_s, start, "no trim", "the two sheets could not both be traced here")
    elif not stable:
        run_s = _no_run(sheets_side, mu_s, start, "no trim", "neither sheet is stable: nothing to persist")
    else:
        q = stable[0]
        other = sheets[1] if q is sheets[0] else sheets[0]
        amount = math.copysign(min(push, 0.25 * sep), other.alpha_p - q.alpha_p)
        run_s = _trim_run(cont, sheets_side, q, amount, h, t_min, n_periods, t_max, start, toward=other)
        if run_s.outcome == "decays":
            run_s.outcome = "stays"
            run_s.detail = f"the stable sheet's trim at alpha_p = {D(q.alpha_p):.2f} deg holds: {run_s.detail}"
    runs = sorted([run_e, run_s], key=lambda r: r.side)
    confirmed = run_e.outcome == "leaves" and run_s.outcome in ("stays", "no trim")
    return Confirmation(kind=sp.kind, dmu=dmu, runs=runs, confirmed=confirmed, summary=_summary(confirmed, runs))


def _summary(confirmed: bool | None, runs: list) -> str:
    head = {True: "confirmed by simulation", False: "NOT confirmed by simulation",
            None: "simulated"}[confirmed]
    parts = []
    for r in runs:
        verdict = "" if r.trim_stable is None else (", stable trim" if r.trim_stable else ", unstable trim")
        parts.append(f"mu = {math.degrees(r.mu):.3f} deg ({r.side}{verdict}): {r.detail}")
    return f"{head}: " + "; ".join(parts)


def confirm_special_point(sp: SpecialPoint, vehicle: Vehicle, rho: float = 1.225, dmu: float = CONFIRM_DMU,
                          push: float = CONFIRM_PUSH, h: float = 0.01, t_min: float = 60.0,
                          n_periods: float = 40.0, t_max: float = 600.0) -> Confirmation:
    """Confirm a special point by simulating the nonlinear 9-DOF model at mu -+ dmu.

    Hopf and branch points: on each side, the trim there (Newton from the branch point next
    to the special point on that side) is pushed along the critical mode (the eigenvalue
    nearest the special point's critical one) by `push` of alpha_p and simulated for
    max(t_min, n_periods periods, 4 / |Re lambda|), at most t_max; alpha_p over the last five
    periods tells whether the push decays, settles on a limit cycle, is still growing, or the
    motion departs elsewhere. Confirmed: the stable side decays and the other does not.

    Folds: on the side with no trim near the fold, the run starts at the fold's state and
    must leave it (where alpha_p ends is reported, and the trim it lands on); on the side of
    the two sheets, the stable sheet's trim pushed toward the other sheet (by at most a
    quarter of their distance) must return. A stability change at a table end is not
    simulated (not a bifurcation of the smooth model).
    """
    if sp.kind == "table_end":
        return Confirmation(kind=sp.kind, dmu=dmu, runs=[], confirmed=None,
                            summary="not simulated: a stability change at the end of the aerodynamic "
                                    "tables (coefficients held beyond it), not a bifurcation of the smooth model")
    cont = Continuation(vehicle, sp.delta_s, rho)
    if sp.kind == "fold":
        return _confirm_fold(sp, rho, cont, dmu, push, h, t_min, n_periods, t_max)
    return _confirm_crossing(sp, cont, dmu, push, h, t_min, n_periods, t_max)


def confirm_diagram(diagram: Diagram, vehicle: Vehicle, dmu: float = CONFIRM_DMU, **kw) -> Diagram:
    """`confirm_special_point` for every special point of the diagram (stored in its
    `confirmation`), at mu -+ dmu or half the distance in mu to the nearest other special point
    of its branch, whichever is less."""
    for br in diagram.branches:
        for sp in br.special:
            gaps = [abs(sp.mu - o.mu) for o in br.special if o is not sp and o.kind != "table_end"]
            d = min([dmu] + [0.5 * g for g in gaps if g > 0.0])
            try:
                sp.confirmation = confirm_special_point(sp, vehicle, diagram.rho, dmu=d, **kw)
            except (ModelInputError, np.linalg.LinAlgError) as exc:
                sp.confirmation = Confirmation(kind=sp.kind, dmu=d, runs=[], confirmed=None,
                                               summary=f"not simulated: {exc}")
    return diagram


def oscillation_growth(vehicle: Vehicle, delta_s: float, mu: float, z_guess, t_end: float = 40.0,
                       h: float = 0.01, amplitude: float = 2e-3, rho: float = 1.225,
                       t_skip: float = 5.0) -> dict:
    """The measured growth rate of a trim's least-damped oscillatory mode, by simulation.

    The 9-DOF model (RK4 at step h, `models.integrators.simulate`) starts at the trim at
    mu (Newton from reduced state z_guess), perturbed by `amplitude` times the real part
    of the least-damped complex mode (eigenvector scaled to unit largest entry). The
    deviation of the reduced state is projected on that mode's left eigenvector; the
    slope of log|modal amplitude| over [t_skip, t_end] is the measured growth rate [1/s],
    to compare with the linear prediction Re(lambda) (positive: the oscillation grows).
    """
    cont = Continuation(vehicle, delta_s, rho)
    pt = cont.point_at_mu(z_guess, mu)
    p = cont.params(mu)
    J = reduced_jacobian(pt.z, cont.u, p)
    lam, V = np.linalg.eig(J)
    cand = [i for i in range(14) if lam[i].imag > 1e-6]
    i = max(cand, key=lambda k: lam[k].real)
    W = np.linalg.inv(V)                     # rows: the left eigenvectors
    v = V[:, i] / np.max(np.abs(V[:, i]))
    x0 = full_state(pt.z + amplitude * np.real(v))
    t, X = simulate(x0, p, t_end, h, tuple(cont.u))
    dz = np.array([reduced_state(x) for x in X]) - pt.z
    c = np.abs(dz @ W[i])
    keep = t >= t_skip
    slope = float(np.polyfit(t[keep], np.log(c[keep]), 1)[0])
    return {"mu": float(mu), "alpha_p": pt.alpha_p, "predicted_growth": float(lam[i].real),
            "measured_growth": slope, "frequency": float(lam[i].imag),
            "amplitude_ratio": float(c[-1] / c[keep][0])}


# ----- command line ---------------------------------------------------------------------

def _cmd_bifurcation(args) -> int:
    from ..models.vehicle import load_vehicle
    lo, hi = args.mu_from, args.mu_to
    if not lo < hi:
        raise ModelInputError(f"--mu-from {lo} must be below --mu-to {hi} (deg)")
    for name, v in (("--mu-from", lo), ("--mu-to", hi)):
        if abs(math.radians(v)) > 0.5:
            raise ModelInputError(f"{name} = {v} deg is outside the rigging range +-28.6 deg (0.5 rad)")
    vehicle = load_vehicle(args.vehicle) if args.vehicle else default_vehicle()
    brakes = args.brake or list(BRAKES)
    diagram = bifurcation_diagram(brakes, vehicle, math.radians(lo), math.radians(hi), args.rho)
    if args.confirm:
        confirm_diagram(diagram, vehicle)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_csv(diagram, out / "branches.csv")
    write_special_csv(diagram, out / "special_points.csv")
    doc = special_points_json(diagram)
    (out / "special_points.json").write_text(json.dumps(doc, indent=2))
    files = [] if args.no_plots else plot(diagram, out)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(report_text(diagram))
        print(f"results: {out / 'branches.csv'}, {out / 'special_points.csv'}, {out / 'special_points.json'}"
              + "".join(f", {f}" for f in files))
    return 0


def add_bifurcation_subcommand(subparsers) -> None:
    b = subparsers.add_parser(
        "bifurcation", help="trim branches, stability, folds and Hopf points versus rigging angle",
        description="Continue the straight-glide trims of the 9-DOF model in the rigging angle mu "
                    "(pseudo-arclength, through folds) at zero, half and full symmetric brake; "
                    "stability from the eigenvalues; folds, Hopf and branch points located and refined, "
                    "each with its critical eigenvalue(s) and stable side, and confirmed by simulating "
                    "the nonlinear model on each side of it. "
                    "Writes DIR/branches.csv (mu, alpha_p, gamma, stable per point), "
                    "DIR/special_points.csv and .json and the seed-style plots DIR/bifurcation_alpha.png and "
                    "DIR/bifurcation_gamma.png (full line stable, dashed unstable, squares at Hopf points).")
    b.add_argument("--mu-from", type=finite_float, default=-10.0, metavar="DEG", help="start of the mu range (default -10)")
    b.add_argument("--mu-to", type=finite_float, default=15.0, metavar="DEG", help="end of the mu range (default 15)")
    b.add_argument("--brake", action="append", choices=tuple(BRAKES), default=None,
                   help="symmetric brake setting (repeatable; default all three)")
    b.add_argument("--rho", type=finite_float, default=1.225, metavar="KG_M3", help="air density (default 1.225)")
    b.add_argument("--vehicle", default=None, metavar="FILE", help="vehicle file (TOML); default built-in")
    b.add_argument("--out", default="out-bifurcation", metavar="DIR",
                   help="output folder (default ./out-bifurcation)")
    b.add_argument("--confirm", action=argparse.BooleanOptionalAction, default=True,
                   help="simulate the nonlinear model on each side of every special point to confirm it "
                        "(default on; --no-confirm skips it)")
    b.add_argument("--json", action="store_true", help="print the branches and special points as JSON")
    b.add_argument("--no-plots", action="store_true", help="skip the figures")
    b.set_defaults(func=_cmd_bifurcation)
