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

Continuation. Variables y = (w, mu), w the 13 free reduced states, with the scaling
`_SCALE` (velocities /10) so that an arclength step weighs angles, rates and speeds
alike. Tangent predictor, then Newton on [F(y) = 0, t.(y - y_pred) = 0] (pseudo-
arclength, Keller); the step adapts to Newton's convergence. dF/dw is the exact
complex-step Jacobian (`models.trim.reduced_jacobian`); dF/dmu is a central difference
(mu enters through the vehicle's geometry, rebuilt by `model_params`). A branch is
followed both ways from its start until it leaves [mu_from, mu_to] (landing exactly on
the end), closes on itself, or leaves the aerodynamic tables / physical domain.

Special points are refined by bisection in the arclength on the test function's
sign (the tangent's mu component for folds; for Hopf and real crossings, the count of
unstable eigenvalues), to 1e-9 in scaled arclength. The aerodynamic tables are
piecewise linear in alpha (1 deg breakpoints), so the Jacobian jumps at each breakpoint:
a crossing found at a breakpoint is flagged `at_table_breakpoint` (the eigenvalues jump
across the axis rather than cross it smoothly).

Starting trims: `models.trim.find_trims` at mu_from, mu_to and the vehicle's own mu;
a start already on a traced branch is skipped, so every separate branch through those
three sections is traced once (an isola not crossing them would be missed).
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .argtypes import finite_float
from .plots import save_figure
from ..models.dynamics import model_params, solve_system
from ..models.errors import ModelInputError
from ..models.trim import (NEUTRAL_TOL, REDUCED_NAMES, TrimResult, find_trims, full_state,
                           reduced_jacobian, reduced_rhs)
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
    kind: str                     # "fold", "hopf" or "branch"
    brake: str
    delta_s: float
    branch: int
    mu: float
    alpha_p: float
    gamma: float
    airspeed: float
    frequency: float              # Hopf: |Im lambda| [rad/s]; else 0
    critical: list                # eigenvalue(s) nearest the imaginary axis at the point [[re, im]]
    at_table_breakpoint: bool
    stable_side: str              # Hopf/branch: "mu-" or "mu+", the side of mu where the branch is
                                  # stable ("" if neither); fold: which sheet is stable
    z: np.ndarray = field(repr=False, default=None)

    def as_dict(self) -> dict:
        return {"kind": self.kind, "brake": self.brake, "delta_s": self.delta_s, "branch": self.branch,
                "mu_deg": math.degrees(self.mu), "alpha_p_deg": math.degrees(self.alpha_p),
                "gamma_deg": math.degrees(self.gamma), "airspeed": self.airspeed,
                "frequency_rad_s": self.frequency, "critical_eigenvalues": self.critical,
                "at_table_breakpoint": self.at_table_breakpoint, "stable_side": self.stable_side}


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
                 dpsi: float = 0.0, drop_row: int | None = None, mu_step: float = 1e-6):
        self.vehicle = vehicle
        self.u = [float(delta_a), float(delta_s), 0.0, 0.0, 0.0, float(rho)]
        self.dpsi = float(dpsi)
        self.mu_step = mu_step
        self._params = {}
        self._jz = None
        self._J_last = None           # (y, scaled dF/dy) of the last tangent: the chord Jacobian
        self.drop_row = drop_row
        t = vehicle.tables
        self.alpha_range = (t.alpha[0], t.alpha[-1])
        self.breakpoints = np.array(t.alpha)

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
        neutral = np.abs(lam) < NEUTRAL_TOL
        un, ve, wd = x[15], x[16], x[17]
        return BranchPoint(mu=mu, z=z, alpha_p=float(sol.alpha_p), gamma=math.atan2(wd, math.hypot(un, ve)),
                           airspeed=float(sol.V_a), eigenvalues=np.sort_complex(lam[~neutral]),
                           n_neutral=int(np.sum(neutral)), tangent_mu=tangent_mu,
                           residual=float(np.max(np.abs(g))), s=s)

    def in_table(self, alpha: float) -> bool:
        lo, hi = self.alpha_range
        return lo <= alpha <= hi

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
                # at most a quarter degree of alpha per step: at most one table breakpoint
                # per interval, so no pair of stability changes can cancel unseen
                h = max(ds_min, h * 0.8 * max_dalpha / d_alpha)
                continue
            if pt.residual > RESIDUAL_TOL:
                reason = f"residual of the dropped equation {pt.residual:.3g}: not a trim"
                break
            why = self.in_domain(pt)
            if why:
                reason = why
                break
            # a table breakpoint inside the step: put points just before and after it, so no
            # interval mixes the smooth variation inside a cell with the jump at its edge
            lo_a, hi_a = sorted((pts[-1].alpha_p, pt.alpha_p))
            inside = [bp for bp in self.breakpoints if lo_a < bp < hi_a]
            if inside:
                if pt.alpha_p < pts[-1].alpha_p:
                    inside = inside[::-1]
                a = pts[-1]
                for bp in inside:
                    try:
                        p0, p1 = self.locate_level(a, pt, bp)
                    except ModelInputError:
                        continue
                    pts += [p0, p1]
                    a = p1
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

    def locate_level(self, a: BranchPoint, b: BranchPoint, alpha: float, gap: float = 1e-9) -> tuple:
        """The points just before and after alpha_p = alpha between neighbours a and b
        (regula falsi, Illinois, on the distance along the chord; alpha_p is smooth inside a
        table cell), `gap` apart in scaled arclength."""
        ya = np.append(a.z[list(FREE)], a.mu)
        yb = np.append(b.z[list(FREE)], b.mu)
        chord = (yb - ya) / _SCALE
        L = float(np.linalg.norm(chord))
        t = chord / L
        lo, flo, hi, fhi = 0.0, a.alpha_p - alpha, L, b.alpha_p - alpha
        side = 0
        m = 0.5 * L
        for _ in range(40):
            m = (lo * fhi - hi * flo) / (fhi - flo)
            pm = self._point_along(a, t, m)
            fm = pm.alpha_p - alpha
            if abs(fm) < 1e-13 or hi - lo < gap:
                break
            if (fm > 0) == (flo > 0):
                lo, flo = m, fm
                if side == -1:
                    fhi *= 0.5
                side = -1
            else:
                hi, fhi = m, fm
                if side == 1:
                    flo *= 0.5
                side = 1
        return self._point_along(a, t, max(0.0, m - gap)), self._point_along(a, t, min(L, m + gap))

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

    def at_breakpoint(self, alpha: float, tol=math.radians(1e-3)) -> bool:
        return bool(np.min(np.abs(self.breakpoints - alpha)) < tol)


def _crossing_eigs(p: BranchPoint, k=2):
    lam = p.eigenvalues
    idx = np.argsort(np.abs(lam.real))[:k]
    return [[float(lam[i].real), float(lam[i].imag)] for i in idx]


def find_special_points(cont: Continuation, pts: list, brake: str, delta_s: float, branch: int) -> list:
    """Folds, Hopf and branch points between consecutive points of a branch, refined.

    An interval holds a fold when the tangent's mu component changes sign (located by
    bisection on that sign). Where the number of unstable eigenvalues changes, the change
    is located by bisection on the count and classified by the eigenvalue nearest the
    imaginary axis there: complex, a Hopf point; real, the fold's own crossing (already
    reported) or, with no fold in the interval, a branch point. A complex pair that meets
    on the real axis changes no count and is no event.
    """
    out = []
    for a, b in zip(pts[:-1], pts[1:]):
        fold = (np.isfinite(a.tangent_mu) and np.isfinite(b.tangent_mu)
                and (a.tangent_mu > 0) != (b.tangent_mu > 0))
        events = []
        if fold:
            p0, p1 = cont.locate(a, b, lambda q: q.tangent_mu > 0)
            events.append(("fold", p0, p1, 0.0))
        if a.n_unstable != b.n_unstable:
            p0, p1 = cont.locate(a, b, lambda q: q.n_unstable)
            # what crossed: compare the real and the complex unstable counts either side
            d_cplx = _n_unstable(p1, complex_=True) - _n_unstable(p0, complex_=True)
            if d_cplx != 0:
                lam = np.concatenate([p0.eigenvalues, p1.eigenvalues])
                cands = lam[np.abs(lam.imag) > 1e-6]
                i = int(np.argmin(np.abs(cands.real)))
                events.append(("hopf", p0, p1, float(abs(cands[i].imag))))
            elif not fold:
                events.append(("branch", p0, p1, 0.0))
        for kind, p0, p1, w in events:
            side = ""
            if kind == "fold":
                # the two sheets meeting at the fold: the points just before and after it
                lo_a, hi_a = (p0, p1) if p0.alpha_p < p1.alpha_p else (p1, p0)
                side = {(True, True): "both sheets", (False, False): "neither sheet",
                        (True, False): "lower-alpha sheet", (False, True): "higher-alpha sheet"}[
                    (lo_a.stable, hi_a.stable)]
            elif p0.stable != p1.stable:
                stable_pt, other = (p0, p1) if p0.stable else (p1, p0)
                side = "mu-" if stable_pt.mu < other.mu else "mu+"
            p = p1
            out.append(SpecialPoint(kind=kind, brake=brake, delta_s=delta_s, branch=branch, mu=p.mu,
                                    alpha_p=p.alpha_p, gamma=p.gamma, airspeed=p.airspeed, frequency=w,
                                    critical=_crossing_eigs(p0) + _crossing_eigs(p1),
                                    at_table_breakpoint=cont.at_breakpoint(p.alpha_p),
                                    stable_side=side, z=p.z.copy()))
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
    """One row per special point."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["kind", "brake", "branch", "mu_deg", "alpha_p_deg", "gamma_deg", "frequency_rad_s",
                    "stable_side", "at_table_breakpoint"])
        for sp in diagram.special:
            w.writerow([sp.kind, sp.brake, sp.branch, f"{math.degrees(sp.mu):.6f}", f"{math.degrees(sp.alpha_p):.6f}",
                        f"{math.degrees(sp.gamma):.6f}", f"{sp.frequency:.6f}", sp.stable_side,
                        int(sp.at_table_breakpoint)])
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


def plot(diagram: Diagram, out_dir: Path) -> list:
    """Seed-style figures: alpha_p and gamma versus mu, full line stable, dashed unstable,
    squares at Hopf points (open circles at folds)."""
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
            c = _COLORS.get(s.brake, "k")
            if s.kind == "hopf" and not s.at_table_breakpoint:
                ax.plot(math.degrees(s.mu), val, "s", color="k", ms=7, zorder=5)
            elif s.kind == "hopf":
                ax.plot(math.degrees(s.mu), val, "s", mfc="none", mec="k", ms=7, zorder=5)
            elif s.kind == "fold":
                ax.plot(math.degrees(s.mu), val, "o", mfc="none", mec=c, ms=7, zorder=5)
            else:
                ax.plot(math.degrees(s.mu), val, "^", mfc="none", mec=c, ms=7, zorder=5)
        handles = [Line2D([], [], color=_COLORS[b], label=f"{b} brake") for b in _COLORS
                   if any(br.brake == b for br in diagram.branches)]
        handles += [Line2D([], [], color="k", ls="-", label="stable trim"),
                    Line2D([], [], color="k", ls="--", label="unstable trim"),
                    Line2D([], [], color="k", marker="s", ls="none", label="Hopf point"),
                    Line2D([], [], color="k", marker="s", mfc="none", ls="none",
                           label="oscillatory stability change at a table breakpoint"),
                    Line2D([], [], color="k", marker="o", mfc="none", ls="none", label="fold")]
        ax.legend(handles=handles, loc="best", fontsize=9)
        ax.set_xlabel(r"rigging angle $\mu$ [deg]")
        ax.set_ylabel(label)
        ax.set_xlim(math.degrees(diagram.mu_from), math.degrees(diagram.mu_to))
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{diagram.vehicle}: straight-glide trims versus rigging angle")
        files.append(save_figure(fig, out_dir / fname, dpi=120))
    return files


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
        extra = f", omega = {s.frequency:.4f} rad/s" if s.kind == "hopf" else ""
        bp = " (at an aero-table breakpoint: the eigenvalues jump across the axis)" if s.at_table_breakpoint else ""
        side = {"mu-": ", stable below it", "mu+": ", stable above it", "": ""}.get(
            s.stable_side, f", stable: {s.stable_side}")
        lines.append(f"  {s.kind:6s} {s.brake:4s} brake, branch {s.branch}: mu = {math.degrees(s.mu):8.4f} deg, "
                     f"alpha_p = {math.degrees(s.alpha_p):7.3f} deg, gamma = {math.degrees(s.gamma):7.3f} deg"
                     f"{extra}{side}{bp}")
    return "\n".join(lines)


# ----- Hopf confirmation by simulation ----------------------------------------------------

def oscillation_growth(vehicle: Vehicle, delta_s: float, mu: float, z_guess, t_end: float = 40.0,
                       h: float = 0.01, amplitude: float = 2e-3, rho: float = 1.225,
                       t_skip: float = 5.0) -> dict:
    """Confirm a trim's oscillatory (in)stability by simulation.

    The 9-DOF model (RK4 at step h, `models.integrators.simulate`) starts at the trim at
    mu (Newton from reduced state z_guess), perturbed by `amplitude` times the real part
    of the least-damped complex mode (eigenvector scaled to unit largest entry). The
    deviation of the reduced state is projected on that mode's left eigenvector; the
    slope of log|modal amplitude| over [t_skip, t_end] is the measured growth rate [1/s],
    to compare with the linear prediction Re(lambda) (positive: the oscillation grows).
    """
    from ..models.integrators import simulate
    from ..models.trim import reduced_state

    cont = Continuation(vehicle, delta_s, rho)
    pt = cont.point_at_mu(z_guess, mu)
    p = cont.params(mu)
    J = reduced_jacobian(pt.z, cont.u, p)
    lam, V = np.linalg.eig(J)
    cand = [i for i in range(14) if lam[i].imag > 1e-6]
    i = max(cand, key=lambda k: lam[k].real)
    W = np.linalg.inv(V)                     # rows: left eigenvectors (all 14 modes distinct?)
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
                    "stability from the eigenvalues; folds and Hopf points located and refined. "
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
    b.add_argument("--json", action="store_true", help="print the branches and special points as JSON")
    b.add_argument("--no-plots", action="store_true", help="skip the figures")
    b.set_defaults(func=_cmd_bifurcation)
