"""The plain-Python numerics of the FMUs' run-time path (models.numerics) against numpy/LAPACK
and scipy/MINPACK, and the trims they give against today's solver (scipy's least_squares
with method "lm" on the same residual and Jacobian, numpy's eigvals on the same Jacobian).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import least_squares

from parafoil_cosim.models import numerics as N
from parafoil_cosim.models import trim as T
from parafoil_cosim.models.dynamics import model_params
from parafoil_cosim.models.errors import VehicleFileError
from parafoil_cosim.models.vehicle import default_vehicle, vehicle_from_dict

MU9 = math.radians(9.0)


def _match(got, ref):
    """Largest |got_i - ref_pi(i)| over the pairing that takes each reference value's nearest."""
    got, ref = list(got), list(ref)
    assert len(got) == len(ref)
    worst = 0.0
    for g in got:
        j = min(range(len(ref)), key=lambda k: abs(ref[k] - g))
        worst = max(worst, abs(ref.pop(j) - g))
    return worst


def _conjugate_pairs_exact(lam):
    """Complex eigenvalues of a real matrix in exact conjugate pairs."""
    cplx = sorted((e for e in lam if e.imag != 0.0), key=lambda e: (e.real, abs(e.imag), e.imag))
    assert len(cplx) % 2 == 0
    for a, b in zip(cplx[::2], cplx[1::2]):
        assert a.real == b.real and a.imag == -b.imag


# ----- eigenvalues -----------------------------------------------------------------------------

@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8, 14, 20, 30])
def test_eigvals_of_random_matrices_match_lapack(n):
    rng = np.random.default_rng(n)
    for trial in range(20):
        A = rng.standard_normal((n, n))
        if trial % 2:      # badly scaled rows and columns: what balancing is for
            s = 10.0 ** rng.uniform(-4, 4, n)
            A = A * s[:, None] / s[None, :]
        lam = N.eigvals(A.tolist())
        ref = np.linalg.eigvals(A)
        # tolerance: backward error eps |A| amplified by the eigenvalue condition numbers
        w, V = np.linalg.eig(A)
        Vi = np.linalg.inv(V)
        cond = max(np.linalg.norm(V[:, i]) * np.linalg.norm(Vi[i, :]) for i in range(n))
        assert _match(lam, ref) <= 1e-13 * cond * np.linalg.norm(A, 1) + 1e-300
        _conjugate_pairs_exact(lam)
        assert sum(lam).real == pytest.approx(np.trace(A), rel=1e-10, abs=1e-10 * np.linalg.norm(A))


def _similar(diag_blocks, seed, orthogonal=True):
    """Q B Q^-1 for a block-diagonal B: known eigenvalues in a full matrix."""
    rng = np.random.default_rng(seed)
    blocks = [np.atleast_2d(np.asarray(b, dtype=float)) for b in diag_blocks]
    B = np.zeros((sum(len(b) for b in blocks),) * 2)
    i = 0
    for b in blocks:
        B[i:i + len(b), i:i + len(b)] = b
        i += len(b)
    n = len(B)
    Q = rng.standard_normal((n, n))
    if orthogonal:
        Q, _ = np.linalg.qr(Q)
        return Q @ B @ Q.T
    return Q @ B @ np.linalg.inv(Q)


@pytest.mark.parametrize("name, A, expected, tol", [
    ("zero", np.zeros((5, 5)), [0.0] * 5, 0.0),
    ("identity", np.eye(6), [1.0] * 6, 0.0),
    ("triangular", np.triu(np.arange(1.0, 50.0).reshape(7, 7)), [1.0, 9.0, 17.0, 25.0, 33.0, 41.0, 49.0], 0.0),
    ("jordan", np.array([[2.0, 1, 0, 0], [0, 2, 1, 0], [0, 0, 2, 0], [0, 0, 0, -1]]), [2.0, 2.0, 2.0, -1.0], 0.0),
    ("rotation", np.array([[0.0, -1.0], [1.0, 0.0]]), [1j, -1j], 1e-15),
    ("companion", np.array([[0.0, 0, 0, -24], [1, 0, 0, 50], [0, 1, 0, -35], [0, 0, 1, 10]]), [1.0, 2, 3, 4], 1e-12),
    ("repeated", _similar([1.0, 1.0, 1.0, 2.0, 2.0, -3.0], 1), [1.0, 1, 1, 2, 2, -3], 1e-13),
    ("repeated complex", _similar([[[1.0, -2.0], [2.0, 1.0]]] * 3, 2),
     [1 + 2j, 1 - 2j] * 3, 1e-13),
    ("near zero", _similar([1e-12, -1e-13, 0.0, 3.0, -5.0, 1e-9, 7.0], 3),
     [1e-12, -1e-13, 0.0, 3.0, -5.0, 1e-9, 7.0], 2e-14),
    ("complex near zero", _similar([[[1e-10, -1e-9], [1e-9, 1e-10]], -2.0, 4.0], 4),
     [1e-10 + 1e-9j, 1e-10 - 1e-9j, -2.0, 4.0], 2e-14),
    ("nonnormal", _similar([[[-0.5, -3.0], [3.0, -0.5]], -0.5, -40.0, 0.0], 5, orthogonal=False),
     [-0.5 + 3j, -0.5 - 3j, -0.5, -40.0, 0.0], 1e-12),
    ("defective", _similar([[[2.0, 1.0], [0.0, 2.0]], -1.0, 0.5], 6), [2.0, 2.0, -1.0, 0.5], 1e-7),
    ("graded", np.diag(10.0 ** np.arange(-8.0, 9.0)) + np.diag(np.ones(16), 1) * 1e-3,
     list(10.0 ** np.arange(-8.0, 9.0)), 1e-15),
])
def test_eigvals_of_structured_matrices(name, A, expected, tol):
    """Known eigenvalues (to tol times the largest, or exactly), and LAPACK's to about the same."""
    lam = N.eigvals(A.tolist())
    _conjugate_pairs_exact(lam)
    expected = np.asarray(expected, dtype=complex)
    scale = max(1.0, float(np.max(np.abs(expected))))
    assert _match(lam, expected) <= tol * scale
    assert _match(lam, np.linalg.eigvals(A)) <= 2 * tol * scale + 1e-15 * np.linalg.norm(A, 1)


def test_eigvals_isolates_the_eigenvalues_of_zero_columns_and_rows_exactly():
    """A column (row) zero off the diagonal carries its diagonal entry as an exact eigenvalue:
    the trim Jacobian's dpsi column is zero without joint yaw stiffness, and its zero
    eigenvalue is then defective with another; isolated, both come out at rounding level
    (as LAPACK's balancing gives them), not split by sqrt(eps)."""
    rng = np.random.default_rng(11)
    A = rng.standard_normal((7, 7))
    A[:, 3] = 0.0
    A[5, :] = 0.0
    A[5, 5] = 2.5
    lam = N.eigvals(A.tolist())
    assert 0.0 in lam and 2.5 in lam
    assert _match(lam, np.linalg.eigvals(A)) < 1e-13 * np.linalg.norm(A, 1)
    J = np.zeros((4, 4))                  # a Jordan block at zero behind a zero column
    J[0, 1], J[2, 3], J[3, 2] = 1.0, -2.0, 2.0
    assert _match(N.eigvals(J.tolist()), [0.0, 0.0, 2j, -2j]) < 1e-15


def test_eigvals_of_the_trim_jacobians_match_lapack_to_1e_12():
    """The matrices the trim's verdict is taken on: the 14x14 reduced Jacobians of the glide,
    turns and the full-brake glide (a neutral mode at zero included)."""
    P = model_params(default_vehicle().with_rigging(MU9))
    for da, ds in ((0.0, 0.0), (0.05, 0.0), (0.24, 0.0), (0.0, 1.0), (0.12, 0.5)):
        tr = T.trim(da, ds, mu=MU9)
        J = T.reduced_jacobian(tr.z, (da, ds, 0.0, 0.0, 0.0, 1.225), P)
        lam = N.eigvals(J.tolist())
        ref = np.linalg.eigvals(J)
        assert _match(lam, ref) < 1e-12 * np.linalg.norm(J, 1)
        neutral = [e for e in lam if abs(e) < T.NEUTRAL_TOL]
        assert len(neutral) == np.sum(np.abs(ref) < T.NEUTRAL_TOL) >= 1
        # a double zero splits by about sqrt(machine eps x |J|) in a turn; still far below NEUTRAL_TOL
        assert max(abs(e) for e in neutral) < 0.1 * T.NEUTRAL_TOL


def test_eigvals_refuses_bad_matrices():
    with pytest.raises(ValueError, match="square"):
        N.eigvals([[1.0, 2.0]])
    with pytest.raises(ValueError, match="non-finite"):
        N.eigvals([[1.0, float("nan")], [0.0, 1.0]])
    assert N.eigvals([]) == []


def test_eigvalsh_matches_lapack():
    rng = np.random.default_rng(7)
    for n in (1, 2, 3, 5, 9):
        for _ in range(10):
            M = rng.standard_normal((n, n))
            S = M + M.T
            got = N.eigvalsh(S.tolist())
            assert got == sorted(got)
            np.testing.assert_allclose(got, np.linalg.eigvalsh(S), rtol=0, atol=1e-14 * np.linalg.norm(S, 2) * n)
    S = np.array([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 2.0]])     # repeated
    np.testing.assert_allclose(N.eigvalsh(S.tolist()), [1.0, 2.0, 3.0], atol=1e-15)


def test_inertia_check_reports_the_principal_moments_as_before():
    """The vehicle's inertia checks (plain Python now): an indefinite inertia is refused with
    its principal moments, which are LAPACK's to rounding."""
    try:
        import tomllib
    except ImportError:  # pragma: no cover (Python 3.10)
        import tomli as tomllib
    from parafoil_cosim.models.vehicle import DEFAULT_VEHICLE_FILE
    with open(DEFAULT_VEHICLE_FILE, "rb") as fh:
        doc = tomllib.load(fh)
    bad = [[10.0, 12.0, 0.0], [12.0, 10.0, 0.0], [0.0, 0.0, 15.0]]
    doc["payload"]["inertia"]["value"] = bad
    with pytest.raises(VehicleFileError, match=r"payload\.inertia' has principal moments") as info:
        vehicle_from_dict(doc)
    moments = [float(v) for v in str(info.value).split("[")[1].split("]")[0].split(",")]
    np.testing.assert_allclose(moments, np.linalg.eigvalsh(np.array(bad)), atol=1e-13)
    doc["payload"]["inertia"]["value"] = [[10.0, 1.0, 0.0], [1.1, 10.0, 0.0], [0.0, 0.0, 15.0]]
    with pytest.raises(VehicleFileError, match="not symmetric"):
        vehicle_from_dict(doc)


# ----- linear systems --------------------------------------------------------------------------

def test_solve_and_inv_match_lapack():
    rng = np.random.default_rng(3)
    for n in (1, 2, 3, 6, 14):
        for _ in range(10):
            A = rng.standard_normal((n, n))
            b = rng.standard_normal(n)
            c = np.linalg.cond(A)
            np.testing.assert_allclose(N.solve(A.tolist(), b.tolist()), np.linalg.solve(A, b),
                                       atol=1e-14 * c * np.linalg.norm(np.linalg.solve(A, b)))
            np.testing.assert_allclose(N.inv(A.tolist()), np.linalg.inv(A), atol=1e-14 * c * np.linalg.norm(np.linalg.inv(A)))
    # pivoting: a zero and a tiny leading entry
    assert N.solve([[0.0, 1.0], [1.0, 0.0]], [2.0, 3.0]) == [3.0, 2.0]
    np.testing.assert_allclose(N.solve([[1e-20, 1.0], [1.0, 1.0]], [1.0, 2.0]), [1.0, 1.0], rtol=1e-15)
    with pytest.raises(N.LinAlgError, match="singular"):
        N.solve([[1.0, 2.0], [2.0, 4.0]], [1.0, 1.0])


def test_model_params_inverse_inertia_and_Kb_match_numpy():
    """dynamics.model_params: the payload's inverse inertia and K_b in plain Python."""
    v = default_vehicle()
    packed = model_params(v).packed
    k = packed.index(v.Cn_da) + 1               # Ibi (9) then Kb (6) follow Cn_da
    Ib = np.array(v.I_b)
    Ibi = np.linalg.inv(Ib)
    rb = v.r_cb
    S = np.array([[0.0, -rb[2], rb[1]], [rb[2], 0.0, -rb[0]], [-rb[1], rb[0], 0.0]])
    Kb = np.eye(3) - v.m_b * S @ Ibi @ S
    np.testing.assert_allclose(packed[k:k + 9], Ibi.ravel(), rtol=1e-14)
    np.testing.assert_allclose(packed[k + 9:k + 15], Kb[np.triu_indices(3)], rtol=1e-14, atol=1e-15)


# ----- Levenberg-Marquardt ---------------------------------------------------------------------

def _box(x):
    t = 0.1 * np.arange(1, 11)
    return (np.exp(-t * x[0]) - np.exp(-t * x[1]) - x[2] * (np.exp(-t) - np.exp(-10 * t))).tolist()


def _box_jac(x):
    t = 0.1 * np.arange(1, 11)
    return [(-t * np.exp(-t * x[0])).tolist(), (t * np.exp(-t * x[1])).tolist(),
            (-(np.exp(-t) - np.exp(-10 * t))).tolist()]


PROBLEMS = {   # (residuals, Jacobian columns, start): More, Garbow & Hillstrom's test set
    "rosenbrock": (lambda x: [10 * (x[1] - x[0] ** 2), 1 - x[0]],
                   lambda x: [[-20 * x[0], -1.0], [10.0, 0.0]], [-1.2, 1.0]),
    "freudenstein-roth (local minimum)": (
        lambda x: [-13 + x[0] + ((5 - x[1]) * x[1] - 2) * x[1], -29 + x[0] + ((x[1] + 1) * x[1] - 14) * x[1]],
        lambda x: [[1.0, 1.0], [10 * x[1] - 3 * x[1] ** 2 - 2, 3 * x[1] ** 2 + 2 * x[1] - 14]], [0.5, -2.0]),
    "powell badly scaled": (lambda x: [1e4 * x[0] * x[1] - 1, math.exp(-x[0]) + math.exp(-x[1]) - 1.0001],
                            lambda x: [[1e4 * x[1], -math.exp(-x[0])], [1e4 * x[0], -math.exp(-x[1])]], [0.0, 1.0]),
    "box 3-d (overdetermined)": (_box, _box_jac, [0.0, 10.0, 20.0]),
    "beale (overdetermined)": (
        lambda x: [1.5 - x[0] * (1 - x[1]), 2.25 - x[0] * (1 - x[1] ** 2), 2.625 - x[0] * (1 - x[1] ** 3)],
        lambda x: [[-(1 - x[1]), -(1 - x[1] ** 2), -(1 - x[1] ** 3)],
                   [x[0], 2 * x[0] * x[1], 3 * x[0] * x[1] ** 2]], [1.0, 1.0]),
}
TOLS = dict(ftol=1e-14, xtol=1e-14, gtol=1e-14, max_nfev=400)


@pytest.mark.parametrize("name", list(PROBLEMS))
def test_levenberg_marquardt_follows_minpack(name):
    """Same minimum as scipy's least_squares(method="lm") (MINPACK lmder), along the same
    path: the residual and Jacobian evaluations agree in number to within one."""
    f, jac, x0 = PROBLEMS[name]
    got = N.least_squares_lm(f, jac, x0, **TOLS)
    ref = least_squares(lambda x: np.array(f(x), float), np.array(x0, float),
                        jac=lambda x: np.array(jac(x), float).T, method="lm", **TOLS)
    assert 1 <= got.status <= 4, got.message
    assert np.linalg.norm(got.fun) == pytest.approx(np.linalg.norm(ref.fun), rel=1e-12, abs=1e-14)
    np.testing.assert_allclose(got.x, ref.x, rtol=1e-7 if "local" in name else 1e-12, atol=1e-12)
    assert abs(got.nfev - ref.nfev) <= 1 and abs(got.njev - ref.njev) <= 1


def test_levenberg_marquardt_refuses_what_it_cannot_start():
    with pytest.raises(ValueError, match="m >= n"):
        N.least_squares_lm(lambda x: [x[0]], lambda x: [[1.0], [1.0]], [1.0, 2.0])
    with pytest.raises(ValueError, match="not finite"):
        N.least_squares_lm(lambda x: [math.nan], lambda x: [[1.0]], [1.0])


# ----- trims against scipy's solver ----------------------------------------------------------

CONTROLS = [(da, ds) for da in (0.0, 0.05, 0.12, 0.24) for ds in (0.0, 0.5, 1.0)]


@pytest.mark.parametrize("da, ds", CONTROLS)
def test_trims_equal_scipys(da, ds):
    """The plain-Python trim is the root scipy's least_squares(method="lm") converges to from a
    start 1e-3 away, to 1e-8; its verdict and modes are numpy's eigenvalues of the same
    Jacobian."""
    tr = T.trim(da, ds, mu=MU9)
    assert tr.residual < 1e-10
    P = model_params(default_vehicle().with_rigging(MU9))
    u = (da, ds, 0.0, 0.0, 0.0, 1.225)
    z0 = np.array(tr.z) + 1e-3 * np.cos(np.arange(14.0))
    z0[T.REDUCED_NAMES.index("dpsi")] = tr.z[T.REDUCED_NAMES.index("dpsi")]
    z_ref, r_ref = _scipy_solve(u, P, z0)
    assert r_ref < 1e-10
    np.testing.assert_allclose(tr.z, z_ref, rtol=1e-8, atol=1e-10)
    J = T.reduced_jacobian(tr.z, u, P)
    ref = np.linalg.eigvals(J)
    modes = np.sort_complex(ref[np.abs(ref) >= T.NEUTRAL_TOL])
    np.testing.assert_allclose(tr.eigenvalues, modes, rtol=1e-8, atol=1e-12)
    assert tr.stable == bool(np.all(modes.real < 0.0))
    assert len(tr.neutral_eigenvalues) == np.sum(np.abs(ref) < T.NEUTRAL_TOL)


def _scipy_solve(u, params, z0):
    """The trim solver as it was: least_squares(method="lm") with dpsi held, then all 14."""
    free = list(T._FREE)
    opts = dict(method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14, max_nfev=400)
    z0 = np.asarray(z0, dtype=float)

    def place(zf):
        z = z0.copy()
        z[free] = zf
        return z

    sol = least_squares(lambda zf: T.reduced_rhs(place(zf), u, params), z0[free],
                        jac=lambda zf: T.reduced_jacobian(place(zf), u, params)[:, free], **opts)
    z, f = place(sol.x), sol.fun
    if np.max(np.abs(f)) > 1e-9:
        sol = least_squares(lambda z: T.reduced_rhs(z, u, params), z,
                            jac=lambda z: T.reduced_jacobian(z, u, params), **opts)
        z, f = sol.x, sol.fun
    return z, float(np.max(np.abs(f)))


@pytest.mark.parametrize("da, ds", [(0.0, 0.0), (0.12, 0.0), (0.0, 1.0), (-0.24, 0.5)])
def test_find_trims_finds_what_scipy_finds_from_the_same_guesses(da, ds):
    """From each of find_trims' guesses, the plain-Python solver and scipy's MINPACK end at
    the same trim (to 1e-10) or both find none: the same trims, branch by branch."""
    P = model_params(default_vehicle().with_rigging(MU9))
    u = (da, ds, 0.0, 0.0, 0.0, 1.225)
    mu = MU9
    found = []
    for a_deg in (4.0, 8.0, 12.0, 16.0, 22.0, 30.0, 40.0, 50.0, 60.0, 70.0):
        a = math.radians(a_deg)
        rate = 0.25 * da / 0.24 * math.copysign(1.0, da) if da else 0.0
        guess = T.initial_guess(a, a + mu, 12.0 / max(0.4, math.sqrt(max(math.cos(a), 0.2))), mu, rate)
        z_ref, r_ref = _scipy_solve(u, P, guess)
        ok_ref = r_ref <= 1e-10 * max(1.0, np.max(np.abs(z_ref))) * 1e3 and max(abs(z_ref[1]), abs(z_ref[3])) <= 1.5
        try:
            z, r = T._solve(u, P, guess)
        except Exception:
            assert not ok_ref, f"scipy found a trim from alpha {a_deg} deg, the plain solver none"
            continue
        assert ok_ref, f"the plain solver found a trim from alpha {a_deg} deg, scipy none"
        np.testing.assert_allclose(z, z_ref, rtol=0, atol=1e-10)
        found.append(z)
    trims = T.find_trims(da, ds, P)
    assert trims and all(any(np.max(np.abs(t.z - z)) < 1e-10 for z in found) for t in trims)
