"""Trim continuation in the rigging angle, stability, folds and Hopf points (seed Fig. 3-4).

Verifies: the continuation against independent direct trims (models.trim.find_trims /
solve_trim, a different solver: Levenberg-Marquardt from spread guesses) at sampled mu,
that it passes folds, that the special points are refined to the crossing, and that a
Hopf point is confirmed by simulating the nonlinear 9-DOF model on each side of it.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from parafoil_cosim.models.dynamics import model_params
from parafoil_cosim.models.trim import REDUCED_NAMES, find_trims, reduced_rhs, solve_trim
from parafoil_cosim.models.vehicle import default_vehicle
from parafoil_cosim.orchestration.bifurcation import (BRAKES, add_bifurcation_subcommand,
                                                      oscillation_growth, trace_brake)

D = math.radians
MU_FROM, MU_TO = D(-10.0), D(15.0)


@pytest.fixture(scope="module")
def branches():
    """All three brake settings over -10..15 deg (about 15 s)."""
    return {b: trace_brake(b) for b in BRAKES}


def _solutions(brs, mu):
    return [p for br in brs for p in br.solutions_at(mu)]


@pytest.mark.parametrize("brake", list(BRAKES))
@pytest.mark.parametrize("mu_deg", [-10.0, -8.0, 0.0, 6.5, 8.0, 9.0, 14.7, 15.0])
def test_continuation_agrees_with_direct_trims(branches, brake, mu_deg):
    """Every trim find_trims finds at mu (Levenberg-Marquardt from guesses every 4 deg of
    alpha) lies on a traced branch with the same alpha, gamma and stability verdict; every
    branch crossing of mu that find_trims' guesses miss is confirmed as a trim by solve_trim
    started 2 % away from it."""
    mu = D(mu_deg)
    params = model_params(default_vehicle().with_rigging(mu))
    direct = find_trims(0.0, BRAKES[brake], params, alphas_deg=tuple(float(a) for a in np.arange(2.0, 82.0, 4.0)))
    cont = _solutions(branches[brake], mu)
    assert len(cont) >= len(direct) >= 1
    for t in direct:
        p = min(cont, key=lambda q: abs(q.alpha_p - t.alpha_p))
        assert abs(p.alpha_p - t.alpha_p) < 1e-7
        assert abs(p.gamma - t.gamma) < 1e-7
        assert p.stable == t.stable
    for p in cont:
        if all(abs(p.alpha_p - t.alpha_p) > 1e-7 for t in direct):
            t = solve_trim(0.0, BRAKES[brake], params, guess=p.z * 1.02)
            assert abs(t.alpha_p - p.alpha_p) < 1e-7 and t.stable == p.stable


@pytest.mark.parametrize("brake, mu_deg, n", [("zero", 7.0, 3), ("zero", 9.0, 1), ("zero", -8.0, 1),
                                              ("half", 15.0, 3), ("half", 14.0, 1), ("full", 0.0, 1)])
def test_number_of_trims_matches_a_dense_direct_search(branches, brake, mu_deg, n):
    """Where the S-curves fold, a dense direct search (guesses every 2 deg) and the
    continuation agree on how many straight glides exist."""
    params = model_params(default_vehicle().with_rigging(D(mu_deg)))
    direct = find_trims(0.0, BRAKES[brake], params, alphas_deg=tuple(float(a) for a in np.arange(2.0, 82.0, 2.0)))
    assert len(direct) == n
    assert len(_solutions(branches[brake], D(mu_deg))) == n


def test_default_vehicle_facts_on_the_branches(branches):
    """Brief facts at mu = 9 deg: glide alpha 8.8, gamma 20.4 deg, stable, the single zero-brake
    trim; full brake post-stall alpha 31.4, gamma 47.2 deg, stable."""
    z = _solutions(branches["zero"], D(9.0))
    assert len(z) == 1 and z[0].stable
    assert math.degrees(z[0].alpha_p) == pytest.approx(8.8, abs=0.05)
    assert math.degrees(z[0].gamma) == pytest.approx(20.4, abs=0.05)
    f = _solutions(branches["full"], D(9.0))
    assert len(f) == 1 and f[0].stable
    assert math.degrees(f[0].alpha_p) == pytest.approx(31.4, abs=0.05)
    assert math.degrees(f[0].gamma) == pytest.approx(47.2, abs=0.05)


def test_continuation_passes_both_folds_of_the_zero_brake_s_curve(branches):
    """The zero-brake trims form one S-shaped branch from -10 to 15 deg: the continuation
    turns at two folds (tangent mu component changes sign) and keeps going."""
    brs = branches["zero"]
    assert len(brs) == 1
    br = brs[0]
    mu = br.mu()
    assert mu.min() == pytest.approx(MU_FROM, abs=1e-9) and mu.max() == pytest.approx(MU_TO, abs=1e-9)
    folds = sorted(s.mu for s in br.special if s.kind == "fold")
    assert len(folds) == 2
    assert 5.5 < math.degrees(folds[0]) < 6.5 and 7.7 < math.degrees(folds[1]) < 8.7
    # the middle sheet between the folds is unstable, the outer sheets stable there
    for p in _solutions(brs, D(7.0)):
        assert p.stable == (not (D(13.0) < p.alpha_p < D(20.0)))


def test_every_point_solves_all_reduced_equations(branches):
    """The dropped redundant equation (r_b_dot, identically zero for the axisymmetric payload)
    and dpsi held fixed lose nothing: all 14 reduced equations vanish on every point, and
    exactly the two structural neutral modes are removed."""
    v = default_vehicle()
    for brs in branches.values():
        for br in brs:
            assert br.cont.drop_row == REDUCED_NAMES.index("r_b")
            for p in br.points[::10]:
                g = reduced_rhs(p.z, br.cont.u, model_params(v.with_rigging(p.mu)))
                assert np.max(np.abs(g)) < 1e-9
                assert p.n_neutral == 2


def test_half_brake_has_a_separate_branch_traced_from_mu_15(branches):
    """At mu = 15 deg, half brake has three trims; the low pair belongs to a branch that folds
    back near 14.4 deg without reaching the others: it is traced from its own start."""
    brs = branches["half"]
    assert len(brs) == 2
    short = min(brs, key=lambda b: len(b.points))
    assert [s.kind for s in short.special] == ["fold"]
    assert 14.0 < math.degrees(short.special[0].mu) < 14.7
    assert short.ends == ("reached mu = 15 deg", "reached mu = 15 deg")


def test_hopf_points_are_refined_to_the_axis_crossing(branches):
    """Every brake setting loses oscillatory stability at the low-mu, high-alpha end: a complex
    pair (about 1.7 rad/s, the longitudinal pitch-speed oscillation) crosses the axis. The
    crossings inside a table cell are refined to |Re lambda| < 1e-6; crossings at a table
    breakpoint are flagged as such (the eigenvalues jump there)."""
    for brake, lo, hi in (("zero", -8.0, -7.0), ("half", -8.5, -7.5), ("full", -10.0, -8.3)):
        hopf = [s for br in branches[brake] for s in br.special if s.kind == "hopf"]
        assert hopf, brake
        for s in hopf:
            assert lo < math.degrees(s.mu) < hi
            assert 1.5 < s.frequency < 1.9
            if s.at_table_breakpoint:
                assert abs(math.degrees(s.alpha_p) - round(math.degrees(s.alpha_p))) < 1e-3
            else:
                assert min(abs(re) for re, im in s.critical if abs(im) > 1e-6) < 1e-6
        smooth = [s for s in hopf if not s.at_table_breakpoint]
        assert smooth, brake
    # zero brake: the two smooth crossings, each with the stable side below it
    smooth = sorted((s for br in branches["zero"] for s in br.special if s.kind == "hopf"
                     and not s.at_table_breakpoint), key=lambda s: s.mu)
    assert [round(math.degrees(s.mu), 2) for s in smooth] == [-7.74, -7.37]
    assert all(s.stable_side == "mu-" for s in smooth)


def test_hopf_confirmed_by_simulation_on_each_side(branches):
    """Simulations of the nonlinear model started near the trim, perturbed along the critical
    mode: the oscillation grows on the unstable side and decays on the stable side, at the
    rate Re(lambda) predicts: across the zero-brake Hopf region (-9 vs -6.5 deg) and across
    the smooth Hopf point at -7.74 deg (-7.78 vs -7.70 deg, inside one table cell)."""
    v = default_vehicle()
    br = branches["zero"][0]
    for mu_deg, t_end, grows in ((-9.0, 30.0, True), (-6.5, 30.0, False), (-7.78, 150.0, False),
                                 (-7.70, 150.0, True)):
        p = br.solutions_at(D(mu_deg))[0]
        r = oscillation_growth(v, 0.0, p.mu, p.z, t_end=t_end, amplitude=2e-3 if t_end < 100 else 5e-4)
        assert (r["measured_growth"] > 0) == grows, (mu_deg, r)
        assert (r["amplitude_ratio"] > 1) == grows
        assert r["measured_growth"] == pytest.approx(r["predicted_growth"], rel=0.05), (mu_deg, r)


def test_cli_writes_branches_special_points_and_plots(tmp_path, capsys):
    import argparse
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    add_bifurcation_subcommand(sub)
    args = p.parse_args(["bifurcation", "--mu-from", "5", "--mu-to", "10", "--brake", "zero",
                         "--out", str(tmp_path)])
    assert args.func(args) == 0
    out = capsys.readouterr().out
    assert "fold" in out
    with open(tmp_path / "branches.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"mu_deg", "alpha_p_deg", "gamma_deg", "stable"} <= set(rows[0])
    mus = [float(r["mu_deg"]) for r in rows]
    assert min(mus) == pytest.approx(5.0) and max(mus) == pytest.approx(10.0)
    assert {r["stable"] for r in rows} == {"0", "1"}
    doc = json.loads((tmp_path / "special_points.json").read_text())
    assert sorted(s["kind"] for s in doc["special_points"]) == ["fold", "fold"]
    assert (tmp_path / "bifurcation_alpha.png").stat().st_size > 10000
    assert (tmp_path / "bifurcation_gamma.png").stat().st_size > 10000


def test_cli_rejects_a_range_beyond_the_rigging_limit():
    import argparse

    from parafoil_cosim.models.errors import ModelInputError
    p = argparse.ArgumentParser()
    sub = p.add_subparsers(dest="command")
    add_bifurcation_subcommand(sub)
    args = p.parse_args(["bifurcation", "--mu-from", "-40", "--mu-to", "15"])
    with pytest.raises(ModelInputError, match="mu-from"):
        args.func(args)
