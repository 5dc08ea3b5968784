"""Small dense numerics in plain Python, for the FMUs' run-time path (no numpy, no scipy).

The plant and controller FMUs run inside a host's embedded Python, and whatever they
import the user must install. What their initialization needs beyond the scalar model
(`eq4`) is here, written with the standard library alone for the small matrices at hand
(n up to a few tens: O(n^3) Python loops, a few milliseconds at n = 14):

* `lu_factor`, `lu_solve`, `solve`, `inv`: Gaussian elimination with partial pivoting
  (the vehicle's 3x3 inverse inertia in `dynamics.model_params`);
* `eigvals`: the eigenvalues of a real nonsymmetric matrix (the trim's stability verdict
  and branch selection): balancing (permutations that isolate eigenvalues exactly, then
  scaling by powers of two, Parlett & Reinsch), Householder
  reduction to upper Hessenberg form, Francis double-shift QR with deflation and
  exceptional shifts (the algorithm of EISPACK's hqr);
* `eigvalsh`: the eigenvalues of a real symmetric matrix by cyclic Jacobi rotations (the
  principal moments of an inertia in `vehicle`);
* `least_squares_lm`: Levenberg-Marquardt with a trust region, column scaling from the
  Jacobian's column norms and a pivoted QR: the algorithm of MINPACK's lmder (More 1978),
  which scipy's ``least_squares(method="lm")`` calls; the trim solver (`trim`).

Matrices are sequences of rows (lists or tuples of floats), except the Jacobian given to
`least_squares_lm`, which is a sequence of columns (what a complex-step derivative yields
one at a time). Results are lists. The analyses keep using numpy/scipy; the tests hold
these routines to numpy.linalg and scipy.optimize.
"""

from __future__ import annotations

import math
import sys
from operator import mul as _mul
from typing import Callable, NamedTuple, Sequence

EPS = sys.float_info.epsilon
_TINY = sys.float_info.min


class LinAlgError(ArithmeticError):
    """A matrix is singular, or an iteration did not converge."""


def _square(a, who: str) -> list:
    """A copy of the matrix a as a list of lists of floats; checks that it is square."""
    m = [[float(v) for v in row] for row in a]
    n = len(m)
    if any(len(row) != n for row in m):
        raise ValueError(f"{who}: expected a square matrix, got rows of lengths {[len(r) for r in m]}")
    return m


def _sign(a: float, b: float) -> float:
    """|a| with the sign of b (Fortran SIGN: +|a| for b = 0)."""
    return abs(a) if b >= 0.0 else -abs(a)


def _norm(v) -> float:
    """Euclidean norm, without overflow or underflow."""
    return math.hypot(*v)


# ----- linear systems --------------------------------------------------------------------------

def lu_factor(a) -> tuple[list, list]:
    """LU factorization with partial pivoting: (lu, perm) with P A = L U.

    lu holds U on and above the diagonal and the multipliers of the unit lower L below
    it; row i of P A is row perm[i] of A. Raises LinAlgError on an exactly zero pivot.
    """
    lu = _square(a, "lu_factor")
    n = len(lu)
    perm = list(range(n))
    for k in range(n):
        p = k
        big = abs(lu[k][k])
        for i in range(k + 1, n):
            if abs(lu[i][k]) > big:
                p, big = i, abs(lu[i][k])
        if big == 0.0:
            raise LinAlgError(f"singular matrix (no pivot in column {k})")
        if p != k:
            lu[k], lu[p] = lu[p], lu[k]
            perm[k], perm[p] = perm[p], perm[k]
        rk = lu[k]
        pivot = rk[k]
        for i in range(k + 1, n):
            ri = lu[i]
            f = ri[k] / pivot
            ri[k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    ri[j] -= f * rk[j]
    return lu, perm


def lu_solve(factors: tuple[list, list], b) -> list:
    """The solution x of A x = b from `lu_factor`(A)."""
    lu, perm = factors
    n = len(lu)
    if len(b) != n:
        raise ValueError(f"lu_solve: right-hand side of length {len(b)} for a {n}x{n} matrix")
    y = [float(b[p]) for p in perm]
    for i in range(n):
        row = lu[i]
        s = y[i]
        for j in range(i):
            s -= row[j] * y[j]
        y[i] = s
    for i in range(n - 1, -1, -1):
        row = lu[i]
        s = y[i]
        for j in range(i + 1, n):
            s -= row[j] * y[j]
        y[i] = s / row[i]
    return y


def solve(a, b) -> list:
    """x with A x = b (Gaussian elimination with partial pivoting)."""
    return lu_solve(lu_factor(a), b)


def inv(a) -> list:
    """The inverse of A as a list of rows."""
    factors = lu_factor(a)
    n = len(factors[0])
    cols = [lu_solve(factors, [1.0 if i == j else 0.0 for i in range(n)]) for j in range(n)]
    return [[cols[j][i] for j in range(n)] for i in range(n)]


def matmul(a, b) -> list:
    """The matrix product A B (lists of rows)."""
    bt = list(zip(*b))
    return [[math.fsum(x * y for x, y in zip(row, col)) for col in bt] for row in a]


# ----- eigenvalues -----------------------------------------------------------------------------

def eigvals(a, balance: bool = True, max_iterations: int = 60) -> list:
    """The eigenvalues of a real square matrix, as a list of complex numbers.

    Complex eigenvalues come in conjugate pairs with bit-identical real parts (negative
    imaginary part first); the order is otherwise the deflation order of the QR iteration
    (unsorted, like numpy.linalg.eigvals). Raises LinAlgError if an eigenvalue needs more
    than `max_iterations` QR steps, ValueError for non-finite entries.
    """
    h = _square(a, "eigvals")
    if any(not math.isfinite(v) for row in h for v in row):
        raise ValueError("eigvals: the matrix has non-finite entries")
    if not balance:
        _hessenberg(h)
        return _hqr(h, max_iterations)
    lo, hi = _isolate(h)
    core = [row[lo:hi + 1] for row in h[lo:hi + 1]]
    _balance(core)
    _hessenberg(core)
    return ([complex(h[i][i]) for i in range(lo)] + _hqr(core, max_iterations)
            + [complex(h[i][i]) for i in range(hi + 1, len(h))])


def _isolate(a: list) -> tuple[int, int]:
    """Permute a (symmetrically, in place) to block upper triangular form with upper
    triangular leading and trailing blocks, rows 0..lo-1 and hi+1..n-1, whose diagonal
    entries are eigenvalues, exactly (a zero row or column off the diagonal isolates one;
    EISPACK's balanc, first part). Returns (lo, hi) of the block left to reduce."""
    n = len(a)

    def swap(i, j):
        if i != j:
            a[i], a[j] = a[j], a[i]
            for row in a:
                row[i], row[j] = row[j], row[i]

    lo, hi = 0, n - 1
    found = True
    while found and hi > 0:          # rows zero off the diagonal within columns lo..hi: to the bottom
        found = False
        for j in range(hi, -1, -1):
            row = a[j]
            if all(row[i] == 0.0 for i in range(lo, hi + 1) if i != j):
                swap(j, hi)
                hi -= 1
                found = True
                break
    found = True
    while found and lo < hi:         # columns zero off the diagonal within rows lo..hi: to the left
        found = False
        for j in range(lo, hi + 1):
            if all(a[i][j] == 0.0 for i in range(lo, hi + 1) if i != j):
                swap(j, lo)
                lo += 1
                found = True
                break
    return lo, hi


def _balance(a: list) -> None:
    """Scale rows and columns by powers of 2 (exact: the eigenvalues do not change) until
    each row and its column have about the same norm (Parlett & Reinsch 1969)."""
    n = len(a)
    radix, radix2 = 2.0, 4.0
    for _sweep in range(200):
        done = True
        for i in range(n):
            c = r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(a[j][i])
                    r += abs(a[i][j])
            if c == 0.0 or r == 0.0:
                continue
            g = r / radix
            f = 1.0
            s = c + r
            while c < g:
                f *= radix
                c *= radix2
            g = r * radix
            while c > g:
                f /= radix
                c /= radix2
            if (c + r) / f < 0.95 * s:
                done = False
                g = 1.0 / f
                row = a[i]
                for j in range(n):
                    row[j] *= g
                for j in range(n):
                    a[j][i] *= f
        if done:
            return


def _hessenberg(a: list) -> None:
    """Reduce a to upper Hessenberg form in place by Householder similarity transformations."""
    n = len(a)
    for m in range(1, n - 1):
        scale = 0.0
        for i in range(m, n):
            scale += abs(a[i][m - 1])
        if scale == 0.0:
            continue
        u = [0.0] * n                 # the Householder vector, entries m..n-1
        hh = 0.0
        for i in range(m, n):
            u[i] = a[i][m - 1] / scale
            hh += u[i] * u[i]
        g = -_sign(math.sqrt(hh), u[m])
        hh -= u[m] * g                # P = 1 - u u^T / hh maps column m-1 to g e_m (scaled)
        u[m] -= g
        for j in range(m, n):         # P A: rows m.., columns m.. (column m-1 is set below)
            f = 0.0
            for i in range(m, n):
                f += u[i] * a[i][j]
            f /= hh
            for i in range(m, n):
                a[i][j] -= f * u[i]
        for i in range(n):            # (P A) P: every row, columns m..
            row = a[i]
            f = 0.0
            for j in range(m, n):
                f += u[j] * row[j]
            f /= hh
            for j in range(m, n):
                row[j] -= f * u[j]
        a[m][m - 1] = scale * g
        for i in range(m + 1, n):
            a[i][m - 1] = 0.0


def _hqr(a: list, max_iterations: int) -> list:
    """Eigenvalues of an upper Hessenberg matrix (destroyed) by the Francis double-shift QR
    iteration; a negligible subdiagonal element splits the matrix, the trailing 1x1 or 2x2
    block then gives one or two eigenvalues."""
    n = len(a)
    wr = [0.0] * n
    wi = [0.0] * n
    anorm = 0.0
    for i in range(n):
        for j in range(max(i - 1, 0), n):
            anorm += abs(a[i][j])
    nn = n - 1
    t = 0.0                           # the accumulated exceptional shifts
    its = 0
    while nn >= 0:
        l = nn                        # look for a single small subdiagonal element
        while l > 0:
            s = abs(a[l - 1][l - 1]) + abs(a[l][l])
            if s == 0.0:
                s = anorm
            if abs(a[l][l - 1]) + s == s:
                a[l][l - 1] = 0.0
                break
            l -= 1
        x = a[nn][nn]
        if l == nn:                   # one real root
            wr[nn] = x + t
            wi[nn] = 0.0
            nn -= 1
            its = 0
            continue
        y = a[nn - 1][nn - 1]
        w = a[nn][nn - 1] * a[nn - 1][nn]
        if l == nn - 1:               # a 2x2 block: two roots
            p = 0.5 * (y - x)
            q = p * p + w
            z = math.sqrt(abs(q))
            x += t
            if q >= 0.0:              # a real pair
                z = p + _sign(z, p)
                wr[nn - 1] = wr[nn] = x + z
                if z != 0.0:
                    wr[nn] = x - w / z
                wi[nn - 1] = wi[nn] = 0.0
            else:                     # a complex pair
                wr[nn - 1] = wr[nn] = x + p
                wi[nn - 1] = -z
                wi[nn] = z
            nn -= 2
            its = 0
            continue
        if its >= max_iterations:
            raise LinAlgError(f"eigvals: no convergence after {its} QR iterations "
                              f"({nn + 1} eigenvalues left)")
        if its and its % 10 == 0:     # exceptional shift (a stalled iteration)
            t += x
            for i in range(nn + 1):
                a[i][i] -= x
            s = abs(a[nn][nn - 1]) + abs(a[nn - 1][nn - 2])
            x = y = 0.75 * s
            w = -0.4375 * s * s
        its += 1
        # the double shift, and two consecutive small subdiagonal elements to start from
        m = nn - 2
        while True:
            z = a[m][m]
            r = x - z
            s = y - z
            p = (r * s - w) / a[m + 1][m] + a[m][m + 1]
            q = a[m + 1][m + 1] - z - r - s
            r = a[m + 2][m + 1]
            s = abs(p) + abs(q) + abs(r)
            p /= s
            q /= s
            r /= s
            if m == l:
                break
            uu = abs(a[m][m - 1]) * (abs(q) + abs(r))
            vv = abs(p) * (abs(a[m - 1][m - 1]) + abs(z) + abs(a[m + 1][m + 1]))
            if uu + vv == vv:
                break
            m -= 1
        for i in range(m + 2, nn + 1):
            a[i][i - 2] = 0.0
            if i != m + 2:
                a[i][i - 3] = 0.0
        # the double QR step on rows l..nn, columns m..nn (chasing the bulge)
        for k in range(m, nn):
            last = k == nn - 1
            if k != m:
                p = a[k][k - 1]
                q = a[k + 1][k - 1]
                r = 0.0 if last else a[k + 2][k - 1]
                x = abs(p) + abs(q) + abs(r)
                if x != 0.0:
                    p /= x
                    q /= x
                    r /= x
            s = _sign(math.sqrt(p * p + q * q + r * r), p)
            if s == 0.0:
                continue
            if k == m:
                if l != m:
                    a[k][k - 1] = -a[k][k - 1]
            else:
                a[k][k - 1] = -s * x
            p += s
            x = p / s
            y = q / s
            z = r / s
            q /= p
            r /= p
            rk, rk1 = a[k], a[k + 1]
            if last:
                for j in range(k, nn + 1):
                    p = rk[j] + q * rk1[j]
                    rk1[j] -= p * y
                    rk[j] -= p * x
            else:
                rk2 = a[k + 2]
                for j in range(k, nn + 1):
                    p = rk[j] + q * rk1[j] + r * rk2[j]
                    rk2[j] -= p * z
                    rk1[j] -= p * y
                    rk[j] -= p * x
            for i in range(l, min(nn, k + 3) + 1):
                row = a[i]
                if last:
                    p = x * row[k] + y * row[k + 1]
                else:
                    p = x * row[k] + y * row[k + 1] + z * row[k + 2]
                    row[k + 2] -= p * r
                row[k + 1] -= p * q
                row[k] -= p
    return [complex(wr[i], wi[i]) for i in range(n)]


def eigvalsh(a, max_sweeps: int = 50) -> list:
    """The eigenvalues of a real symmetric matrix (from its lower triangle), ascending.

    Cyclic Jacobi rotations: accurate to a few units of eps times the matrix norm.
    """
    s = _square(a, "eigvalsh")
    n = len(s)
    if any(not math.isfinite(v) for row in s for v in row):
        raise ValueError("eigvalsh: the matrix has non-finite entries")
    for i in range(n):
        for j in range(i + 1, n):
            s[i][j] = s[j][i]
    for _sweep in range(max_sweeps):
        off = math.fsum(s[i][j] ** 2 for i in range(n) for j in range(i + 1, n))
        diag = math.fsum(s[i][i] ** 2 for i in range(n))
        if off <= (EPS * EPS) * 1e-4 * diag or off == 0.0:
            break
        for p in range(n - 1):
            for q in range(p + 1, n):
                apq = s[p][q]
                if apq == 0.0:
                    continue
                theta = (s[q][q] - s[p][p]) / (2.0 * apq)
                if abs(theta) > 1e150:
                    t = 0.5 / theta
                else:
                    t = _sign(1.0, theta) / (abs(theta) + math.sqrt(theta * theta + 1.0))
                c = 1.0 / math.sqrt(t * t + 1.0)
                sn = t * c
                for k in range(n):            # columns p, q: A J
                    row = s[k]
                    akp, akq = row[p], row[q]
                    row[p] = c * akp - sn * akq
                    row[q] = sn * akp + c * akq
                rp, rq = s[p], s[q]           # rows p, q: J^T (A J)
                for k in range(n):
                    apk, aqk = rp[k], rq[k]
                    rp[k] = c * apk - sn * aqk
                    rq[k] = sn * apk + c * aqk
                rp[q] = rq[p] = 0.0
    else:
        raise LinAlgError(f"eigvalsh: no convergence in {max_sweeps} Jacobi sweeps")
    return sorted(s[i][i] for i in range(n))


# ----- nonlinear least squares -----------------------------------------------------------------

class LMResult(NamedTuple):
    """What `least_squares_lm` returns."""

    x: list            # the solution
    fun: list          # the residuals at x
    nfev: int          # residual evaluations
    njev: int          # Jacobian evaluations
    status: int        # MINPACK's info: 1-4 converged (see LM_MESSAGES), 5-8 stopped
    message: str


LM_MESSAGES = {
    1: "both actual and predicted relative reductions in the sum of squares are at most ftol",
    2: "relative error between two consecutive iterates is at most xtol",
    3: "both ftol and xtol conditions hold",
    4: "the cosine of the angle between the residuals and any Jacobian column is at most gtol",
    5: "the number of residual evaluations reached max_nfev",
    6: "ftol is too small: no further reduction in the sum of squares is possible",
    7: "xtol is too small: no further improvement in the approximate solution is possible",
    8: "gtol is too small: the residuals are orthogonal to the Jacobian columns to machine precision",
}


def least_squares_lm(fun: Callable[[list], Sequence[float]], jac: Callable[[list], Sequence[Sequence[float]]],
                     x0: Sequence[float], *, ftol: float = 1e-8, xtol: float = 1e-8, gtol: float = 1e-8,
                     max_nfev: int | None = None, factor: float = 100.0) -> LMResult:
    """Minimise sum(fun(x)**2) by Levenberg-Marquardt (the algorithm of MINPACK's lmder).

    fun(x) returns the m residuals, jac(x) the m x n Jacobian as a sequence of its n
    COLUMNS (m >= n). Each iteration factors the Jacobian by QR with column pivoting and
    takes the step that minimises the linearised residual within a trust region of radius
    delta in the variables scaled by the Jacobian's column norms (the Levenberg-Marquardt
    parameter found by More's safeguarded Newton iteration, `_lmpar`); the region grows or
    shrinks with the ratio of actual to predicted reduction. Stops by ftol, xtol, gtol as
    MINPACK does (`LM_MESSAGES`), or after max_nfev residual evaluations (default 100 n).
    """
    x = [float(v) for v in x0]
    n = len(x)
    fvec = [float(v) for v in fun(x)]
    m = len(fvec)
    if n == 0 or m < n:
        raise ValueError(f"least_squares_lm: {m} residuals for {n} unknowns; need m >= n >= 1")
    if not all(math.isfinite(v) for v in fvec):
        raise ValueError("least_squares_lm: the residuals are not finite at the initial point")
    if max_nfev is None:
        max_nfev = 100 * n
    nfev, njev = 1, 0
    fnorm = _norm(fvec)
    par = 0.0
    iteration = 1
    diag = [1.0] * n
    xnorm = delta = 0.0
    status = 0
    while not status:
        cols = [[float(v) for v in c] for c in jac(x)]
        njev += 1
        if len(cols) != n or any(len(c) != m for c in cols):
            raise ValueError(f"least_squares_lm: the Jacobian must be {n} columns of {m} values")
        ipvt, rdiag, acnorm = _qrfac(cols, m, n)
        if iteration == 1:
            diag = [c if c != 0.0 else 1.0 for c in acnorm]
            xnorm = _norm([d * v for d, v in zip(diag, x)])
            delta = factor * xnorm
            if delta == 0.0:
                delta = factor
        # Q^T fvec (its first n components), leaving R in the columns' upper triangles
        wa4 = fvec[:]
        qtf = [0.0] * n
        for j in range(n):
            cj = cols[j]
            if cj[j] != 0.0:
                temp = -sum(map(_mul, cj[j:], wa4[j:])) / cj[j]
                for i in range(j, m):
                    wa4[i] += cj[i] * temp
            cj[j] = rdiag[j]
            qtf[j] = wa4[j]
        fac = _Factor(cols, n, ipvt)
        # the scaled gradient's norm
        gnorm = 0.0
        if fnorm != 0.0:
            qs = [q / fnorm for q in qtf]
            for j in range(n):
                l = ipvt[j]
                if acnorm[l] != 0.0:
                    gnorm = max(gnorm, abs(sum(map(_mul, fac.cols[j], qs)) / acnorm[l]))
        if gnorm <= gtol:
            status = 4
            break
        for j in range(n):
            diag[j] = max(diag[j], acnorm[j])
        while True:                   # until a step is accepted (or the run ends)
            par, step = _lmpar(fac, diag, qtf, delta, par)
            wa1 = [-v for v in step]
            wa2 = [a + b for a, b in zip(x, wa1)]
            pnorm = _norm([d * v for d, v in zip(diag, wa1)])
            if iteration == 1:
                delta = min(delta, pnorm)
            wa4 = [float(v) for v in fun(wa2)]
            nfev += 1
            fnorm1 = _norm(wa4)
            actred = -1.0
            if 0.1 * fnorm1 < fnorm:
                actred = 1.0 - (fnorm1 / fnorm) ** 2
            q = [wa1[l] for l in ipvt]    # |R P^T step|
            temp1 = _norm([sum(map(_mul, row, q[i:])) for i, row in enumerate(fac.rows)]) / fnorm
            temp2 = math.sqrt(par) * pnorm / fnorm
            prered = temp1 * temp1 + temp2 * temp2 / 0.5
            dirder = -(temp1 * temp1 + temp2 * temp2)
            ratio = actred / prered if prered != 0.0 else 0.0
            if ratio <= 0.25:
                temp = 0.5 if actred >= 0.0 else 0.5 * dirder / (dirder + 0.5 * actred)
                if 0.1 * fnorm1 >= fnorm or temp < 0.1:
                    temp = 0.1
                delta = temp * min(delta, pnorm / 0.1)
                par /= temp
            elif par == 0.0 or ratio >= 0.75:
                delta = pnorm / 0.5
                par *= 0.5
            if ratio >= 1e-4:         # accepted
                x = wa2
                xnorm = _norm([d * v for d, v in zip(diag, x)])
                fvec = wa4
                fnorm = fnorm1
                iteration += 1
            if abs(actred) <= ftol and prered <= ftol and 0.5 * ratio <= 1.0:
                status = 1
            if delta <= xtol * xnorm:
                status = 3 if status == 1 else 2
            if not status:
                if nfev >= max_nfev:
                    status = 5
                if abs(actred) <= EPS and prered <= EPS and 0.5 * ratio <= 1.0:
                    status = 6
                if delta <= EPS * xnorm:
                    status = 7
                if gnorm <= EPS:
                    status = 8
            if status or ratio >= 1e-4:
                break
    return LMResult(x, fvec, nfev, njev, status, LM_MESSAGES[status])


def _qrfac(cols: list, m: int, n: int):
    """Householder QR with column pivoting of the m x n matrix given by its columns (in place:
    the columns are permuted, R's strict upper triangle and the Householder vectors are left
    in them). Returns (ipvt, rdiag, acnorm): the permutation, R's diagonal, the norms of the
    original columns."""
    acnorm = [_norm(c) for c in cols]
    rdiag = acnorm[:]
    wa = acnorm[:]
    ipvt = list(range(n))
    for j in range(min(m, n)):
        kmax = j
        for k in range(j + 1, n):
            if rdiag[k] > rdiag[kmax]:
                kmax = k
        if kmax != j:
            cols[j], cols[kmax] = cols[kmax], cols[j]
            rdiag[kmax] = rdiag[j]
            wa[kmax] = wa[j]
            ipvt[j], ipvt[kmax] = ipvt[kmax], ipvt[j]
        cj = cols[j]
        ajnorm = _norm(cj[j:])
        if ajnorm != 0.0:
            if cj[j] < 0.0:
                ajnorm = -ajnorm
            for i in range(j, m):
                cj[i] /= ajnorm
            cj[j] += 1.0
            cjj = cj[j]
            vj = cj[j:]
            rows = range(j, m)
            for k in range(j + 1, n):
                ck = cols[k]
                temp = sum(map(_mul, vj, ck[j:])) / cjj
                for i in rows:
                    ck[i] -= temp * cj[i]
                if rdiag[k] != 0.0:
                    temp = ck[j] / rdiag[k]
                    rdiag[k] *= math.sqrt(max(0.0, 1.0 - temp * temp))
                    if 0.05 * (rdiag[k] / wa[k]) ** 2 <= EPS:
                        rdiag[k] = _norm(ck[j + 1:])
                        wa[k] = rdiag[k]
        rdiag[j] = -ajnorm
    return ipvt, rdiag, acnorm


class _Factor:
    """The pivoted QR factor R (n x n, upper triangular) of one Jacobian, in the layouts the
    step computations read: ``cols[j]`` = R[0..j, j], ``rows[i]`` = R[i, i..n-1], the
    permutation ``ipvt``, and R^T R (``gram``, lower triangle by rows) when first needed."""

    __slots__ = ("n", "ipvt", "cols", "rows", "_gram")

    def __init__(self, cols: list, n: int, ipvt: list):
        self.n = n
        self.ipvt = ipvt
        self.cols = [c[:j + 1] for j, c in enumerate(cols[:n])]
        self.rows = [list(row[i:]) for i, row in enumerate(zip(*[c[:n] for c in cols[:n]]))]
        self._gram = None

    @property
    def gram(self) -> list:
        if self._gram is None:
            c = self.cols
            self._gram = [[sum(map(_mul, c[i], c[j])) for j in range(i + 1)] for i in range(self.n)]
        return self._gram


def _lmpar(fac: _Factor, diag: list, qtb: list, delta: float, par: float):
    """The Levenberg-Marquardt parameter par and the step x = (J^T J + par D^2)^-1 J^T f with
    |D x| within 10 % of delta (or par = 0 if the Gauss-Newton step is inside), from the
    pivoted QR factor R and qtb = Q^T f (MINPACK's lmpar)."""
    n, ipvt, rcols, rrows = fac.n, fac.ipvt, fac.cols, fac.rows
    # the Gauss-Newton direction (a least-squares one if R is singular)
    nsing = n
    for j in range(n):
        if rrows[j][0] == 0.0:
            nsing = j
            break
    w = list(qtb[:nsing]) + [0.0] * (n - nsing)
    for j in range(nsing - 1, -1, -1):
        row = rrows[j]
        w[j] = (w[j] - sum(map(_mul, row[1:], w[j + 1:]))) / row[0]
    x = [0.0] * n
    for j in range(n):
        x[ipvt[j]] = w[j]
    wa2 = [d * v for d, v in zip(diag, x)]
    dxnorm = _norm(wa2)
    fp = dxnorm - delta
    if fp <= 0.1 * delta:
        return 0.0, x
    # lower bound parl from the Newton step (zero if R is singular), upper bound paru
    parl = 0.0
    if nsing >= n:
        v = [diag[l] * (wa2[l] / dxnorm) for l in ipvt]
        w = []                        # R^T w = v
        for j in range(n):
            c = rcols[j]
            w.append((v[j] - sum(map(_mul, c, w))) / c[j])
        temp = _norm(w)
        parl = ((fp / delta) / temp) / temp
    gnorm = _norm([sum(map(_mul, rcols[j], qtb)) / diag[ipvt[j]] for j in range(n)])
    paru = gnorm / delta
    if paru == 0.0:
        paru = _TINY / min(delta, 0.1)
    par = min(max(par, parl), paru)
    if par == 0.0:
        par = gnorm / dxnorm
    iteration = 0
    while True:
        iteration += 1
        if par == 0.0:
            par = max(_TINY, 0.001 * paru)
        temp = math.sqrt(par)
        x, low = _qrsolv(fac, [temp * d for d in diag], qtb)
        wa2 = [d * v for d, v in zip(diag, x)]
        dxnorm = _norm(wa2)
        temp = fp
        fp = dxnorm - delta
        if abs(fp) <= 0.1 * delta or (parl == 0.0 and fp <= temp < 0.0) or iteration == 10:
            return par, x
        # Newton correction of par: |S^-T v|, S^T S = R^T R + par P^T D^2 P (low: S^T by rows)
        v = [diag[l] * (wa2[l] / dxnorm) for l in ipvt]
        w = []
        for i in range(n):
            li = low[i]
            w.append((v[i] - sum(map(_mul, li, w))) / li[i])
        temp = _norm(w)
        parc = ((fp / delta) / temp) / temp
        if fp > 0.0:
            parl = max(parl, par)
        if fp < 0.0:
            paru = min(paru, par)
        par = max(parl, par + parc)


def _qrsolv(fac: _Factor, diag: list, qtb: list):
    """Solve [R; P^T D P] z = [Q^T b; 0] in the least-squares sense; returns (x = P z, S^T by
    rows), S the upper triangle with S^T S = R^T R + P^T D^2 P.

    MINPACK eliminates D by Givens rotations (`_qrsolv_givens`); here S^T is the Cholesky
    factor of R^T R + P^T D^2 P, several times faster in Python. Where that matrix is too
    ill-conditioned for it (a pivot below 1e-8 of its diagonal entry: R's condition number
    beyond about 1e4) the rotations are used. Only the solution and |S^-T v| are used
    (`_lmpar`), so S's row signs, which differ between the two, do not matter.
    """
    n, ipvt = fac.n, fac.ipvt
    a = fac.gram
    low = []
    for i in range(n):
        ai = a[i]
        li = []
        for j in range(i):
            lj = low[j]
            li.append((ai[j] - sum(map(_mul, li, lj))) / lj[j])
        dii = ai[i] + diag[ipvt[i]] ** 2
        piv = dii - sum(map(_mul, li, li))
        if not piv > 1e-8 * dii:
            return _qrsolv_givens(fac, diag, qtb)
        li.append(math.sqrt(piv))
        low.append(li)
    y = []                            # L y = R^T qtb
    for i in range(n):
        li = low[i]
        y.append((sum(map(_mul, fac.cols[i], qtb)) - sum(map(_mul, li, y))) / li[i])
    lcols = list(zip(*[li + [0.0] * (n - 1 - i) for i, li in enumerate(low)]))
    z = y                             # L^T z = y, in place
    for i in range(n - 1, -1, -1):
        z[i] = (z[i] - sum(map(_mul, lcols[i][i + 1:], z[i + 1:]))) / low[i][i]
    x = [0.0] * n
    for j in range(n):
        x[ipvt[j]] = z[j]
    return x, low


def _qrsolv_givens(fac: _Factor, diag: list, qtb: list):
    """`_qrsolv` by Givens rotations that eliminate D (MINPACK's qrsolv)."""
    n, ipvt = fac.n, fac.ipvt
    # r[j][i] = R[i, j] for i <= j; S's strict upper triangle goes, transposed, below
    r = [c + [0.0] * (n - 1 - j) for j, c in enumerate(fac.cols)]
    x = [0.0] * n
    sdiag = [0.0] * n
    wa = [0.0] * n
    for j in range(n):
        rj = r[j]
        for i in range(j, n):
            rj[i] = r[i][j]
        x[j] = rj[j]
        wa[j] = qtb[j]
    for j in range(n):
        dl = diag[ipvt[j]]
        if dl != 0.0:
            for k in range(j, n):
                sdiag[k] = 0.0
            sdiag[j] = dl
            qtbpj = 0.0
            for k in range(j, n):
                if sdiag[k] == 0.0:
                    continue
                rk = r[k]
                rkk = rk[k]
                if abs(rkk) < abs(sdiag[k]):
                    cotan = rkk / sdiag[k]
                    sin = 0.5 / math.sqrt(0.25 + 0.25 * cotan * cotan)
                    cos = sin * cotan
                else:
                    tan = sdiag[k] / rkk
                    cos = 0.5 / math.sqrt(0.25 + 0.25 * tan * tan)
                    sin = cos * tan
                rk[k] = cos * rkk + sin * sdiag[k]
                temp = cos * wa[k] + sin * qtbpj
                qtbpj = -sin * wa[k] + cos * qtbpj
                wa[k] = temp
                for i in range(k + 1, n):
                    temp = cos * rk[i] + sin * sdiag[i]
                    sdiag[i] = -sin * rk[i] + cos * sdiag[i]
                    rk[i] = temp
        rj = r[j]
        sdiag[j] = rj[j]
        rj[j] = x[j]
    nsing = n
    for j in range(n):
        if sdiag[j] == 0.0 and nsing == n:
            nsing = j
        if nsing < n:
            wa[j] = 0.0
    for j in range(nsing - 1, -1, -1):
        rj = r[j]
        s = 0.0
        for i in range(j + 1, nsing):
            s += rj[i] * wa[i]
        wa[j] = (wa[j] - s) / sdiag[j]
    for j in range(n):
        x[ipvt[j]] = wa[j]
    low = [[r[j][i] for j in range(i)] + [sdiag[i]] for i in range(n)]
    return x, low


def natural_cubic_spline(x: Sequence[float], y: Sequence[float]) -> list:
    """Coefficients of the natural cubic spline through (x_i, y_i), x strictly increasing.

    Returns one flat list [a_0, b_0, c_0, d_0, a_1, ...] with, on [x_i, x_{i+1}],
    s(x) = a_i + b_i t + c_i t^2 + d_i t^3, t = x - x_i. The spline is C2 (value, slope and
    curvature continuous at every knot) with zero curvature at both ends; the tridiagonal
    system for the knot curvatures is solved by the Thomas algorithm (diagonally dominant,
    so no pivoting is needed).
    """
    n = len(x)
    if n != len(y) or n < 2:
        raise ValueError(f"a spline needs at least 2 points and as many y as x, got {n} x and {len(y)} y")
    h = [x[i + 1] - x[i] for i in range(n - 1)]
    if min(h) <= 0.0:
        raise ValueError("spline knots must be strictly increasing")
    # curvatures M_i (M_0 = M_{n-1} = 0): h_{i-1} M_{i-1} + 2 (h_{i-1} + h_i) M_i + h_i M_{i+1} = r_i
    m = [0.0] * n
    if n > 2:
        diag = [2.0 * (h[i - 1] + h[i]) for i in range(1, n - 1)]
        rhs = [6.0 * ((y[i + 1] - y[i]) / h[i] - (y[i] - y[i - 1]) / h[i - 1]) for i in range(1, n - 1)]
        for k in range(1, n - 2):                  # forward elimination; sub = h[k], super = h[k]
            w = h[k] / diag[k - 1]
            diag[k] -= w * h[k]
            rhs[k] -= w * rhs[k - 1]
        m[n - 2] = rhs[-1] / diag[-1]
        for k in range(n - 4, -1, -1):
            m[k + 1] = (rhs[k] - h[k + 1] * m[k + 2]) / diag[k]
    out = []
    for i in range(n - 1):
        hi = h[i]
        out += [float(y[i]), (y[i + 1] - y[i]) / hi - hi * (2.0 * m[i] + m[i + 1]) / 6.0,
                0.5 * m[i], (m[i + 1] - m[i]) / (6.0 * hi)]
    return out
