"""How much of a campaign metric's spread each factor explains: pure numpy/scipy functions of
arrays, used by the campaign report.

What is computed, and called so in the report (`METHOD`):

* over a grid factor (a swept factor with more than one level): a main-effect analysis of
  variance, the one-way ANOVA of the metric on the factor's levels ignoring the others.
  With n_l runs and mean m_l at level l, N runs in all with grand mean m,
  ``SS_between = sum_l n_l (m_l - m)^2``, ``SS_total = sum_i (y_i - m)^2``, the explained
  share ``eta^2 = SS_between / SS_total``, degrees of freedom k - 1 (k levels present) and
  N - k, ``F = (SS_between / (k - 1)) / (SS_within / (N - k))`` and its p-value
  ``scipy.stats.f.sf(F, k - 1, N - k)`` (computed as it does, by ``scipy.special.fdtrc``);
* over a drawn numeric factor: the R^2 of the single-variable least-squares line
  ``y = a + b x`` (the squared correlation), with 1 and N - 2 degrees of freedom,
  ``F = R^2 (N - 2) / (1 - R^2)`` and its p-value. A relation that is not linear (an angle
  over the whole circle, a U shape) can explain much of the spread and still have a small R^2.

The shares are not additive: each factor is looked at alone, so shares of correlated or
interacting factors overlap, and their sum need not be 1 (it is, for the main effects of a
balanced full-factorial grid without interactions).

Values that are not finite (a metric that does not apply to a run) are left out, pairwise.
A share is None when it is not defined: no spread of the metric, a factor constant over the
runs (or a grid factor with fewer than two levels present), fewer than two runs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

METHOD = ("main-effect analysis of variance (eta squared) over the grid factors; single-factor linear regression "
          "R^2 over the drawn factors; the two are not additive")


def _p_value(F, dfn, dfd):
    if F is None or dfd <= 0:
        return None
    if math.isinf(F):
        return 0.0
    # the F distribution's survival function, as scipy.stats.f.sf computes it, without the
    # import of all of scipy.stats at the end of every campaign
    from scipy.special import fdtrc
    return float(fdtrc(dfn, dfd, F))


def anova_main_effect(y, levels: Sequence) -> dict | None:
    """The one-way analysis of variance of `y` over the factor `levels` (one label per value;
    None: not known, left out like a value of y that is not finite):
    {"share": eta^2, "dof": k - 1, "dof_within": N - k, "F", "p", "n": N, "ss_between",
    "ss_total"}; None with fewer than two levels present (among the finite values of y).
    F is inf (p 0) when the levels explain everything, None (and p) when N - k = 0 or there is
    no spread; share None when there is no spread."""
    y = np.asarray(y, dtype=float)
    if len(levels) != len(y):
        raise ValueError(f"anova_main_effect: {len(y)} values but {len(levels)} levels")
    keep = np.isfinite(y) & np.array([lv is not None for lv in levels], dtype=bool)
    y = y[keep]
    labels = [lv for lv, k in zip(levels, keep) if k]
    groups: dict = {}
    for i, lv in enumerate(labels):
        groups.setdefault(lv, []).append(i)
    k, n = len(groups), len(y)
    if k < 2:
        return None
    grand = float(np.mean(y))
    ss_total = float(np.sum((y - grand) ** 2))
    means = {lv: float(np.mean(y[ix])) for lv, ix in groups.items()}
    ss_between = float(sum(len(ix) * (means[lv] - grand) ** 2 for lv, ix in groups.items()))
    ss_within = float(sum(np.sum((y[ix] - means[lv]) ** 2) for lv, ix in groups.items()))
    out = {"share": None, "dof": k - 1, "dof_within": n - k, "F": None, "p": None, "n": n,
           "ss_between": ss_between, "ss_total": ss_total}
    if ss_total <= 0.0:
        return out
    out["share"] = min(ss_between / ss_total, 1.0)
    if n - k > 0:
        if ss_within > 0.0:
            out["F"] = (ss_between / (k - 1)) / (ss_within / (n - k))
        elif ss_between > 0.0:
            out["F"] = math.inf
        out["p"] = _p_value(out["F"], k - 1, n - k)
    return out


def regression_r2(x, y) -> dict | None:
    """The least-squares line y = intercept + slope x: {"share": R^2, "dof": 1, "dof_within":
    N - 2, "F", "p", "n": N, "slope", "intercept"} over the pairs where both are finite; None
    with fewer than two pairs or x constant; share None when y is constant."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"regression_r2: {x.size} factor values but {y.size} metric values")
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    n = len(x)
    if n < 2:
        return None
    xc, yc = x - np.mean(x), y - np.mean(y)
    sxx, syy, sxy = float(xc @ xc), float(yc @ yc), float(xc @ yc)
    if sxx <= 0.0:
        return None
    slope = sxy / sxx
    out = {"share": None, "dof": 1, "dof_within": n - 2, "F": None, "p": None, "n": n, "slope": slope,
           "intercept": float(np.mean(y)) - slope * float(np.mean(x))}
    if syy <= 0.0:
        return out
    r2 = min(max(sxy * sxy / (sxx * syy), 0.0), 1.0)
    out["share"] = r2
    if n > 2:
        out["F"] = math.inf if r2 >= 1.0 else r2 * (n - 2) / (1.0 - r2)
        out["p"] = _p_value(out["F"], 1, n - 2)
    return out


def sensitivity(y, grid: dict[str, Sequence] | None = None, drawn: dict[str, Sequence] | None = None) -> list[dict]:
    """The rows of the sensitivity table of metric values `y`: one per grid factor (name ->
    level label of each value; kind "anova") and per drawn factor (name -> number of each value;
    kind "regression") for which the analysis is defined, each {"factor", "kind", "share",
    "dof", "F", "p", "n"}, sorted by share, largest first (undefined shares last)."""
    rows = []
    for kind, factors, fn in (("anova", grid or {}, lambda v: anova_main_effect(y, v)),
                              ("regression", drawn or {}, lambda v: regression_r2(v, y))):
        for name, values in factors.items():
            r = fn(values)
            if r is not None:
                rows.append({"factor": name, "kind": kind, "share": r["share"], "dof": r["dof"], "F": r["F"],
                             "p": r["p"], "n": r["n"]})
    rows.sort(key=lambda r: (r["share"] is None, -(r["share"] or 0.0)))
    return rows
