"""Linear analysis of the NDI closed loop: bandwidths, margins, zero dynamics,
sampled-data (co-simulation) effects and robustness to an onboard-model mismatch.

The closed loop is built from python-control nonlinear systems on the product's own
model code, then linearised. This module is the parafoil's analysis (`Analysis`); the
parawing's (`linear_parawing.ParawingAnalysis`) is the same analysis on the 6-DOF plant,
chosen by the vehicle (`analysis_for`), with the plant's states, its measurement and its
operating points its own:

* plant (`plant_system`): the 9-DOF model, its update function calling
  `models.dynamics.rhs`. States in the heading frame, a one-to-one change of the 18
  `STATE_NAMES`: (x_n, y_e, h, psi_p) and the 14 reduced states of `models.trim`
  (attitudes, dpsi = psi_b - psi_p, body rates, velocity of C rotated by psi_p). The
  dynamics do not depend on the heading in still air, so a steady turn is an
  equilibrium of every state except positions and heading: one linearisation serves
  the straight glide and the steady turn alike.
* controller (`controller_system`): a static system calling
  `models.controller.NDIController.command` (the laws of eq. 23-24 and 28-29 with the
  onboard model's yaw-acceleration inversion), in mode 1 (input r_cmd), mode 2 (input
  psi_cmd) or mode 2 broken at the heading error (input e_psi, fed to the law as
  psi_cmd = e_psi + psi_p, so the law sees wrap(psi_cmd - psi_p) = e_psi).
* loops (`control.interconnect`, signals connected by name):
  inner: r_cmd -> r_p with the inner loop closed (mode 1);
  outer open: e_psi -> psi_p, inner loop closed, heading loop broken at the heading
  error; outer closed: psi_cmd -> psi_p (mode 2).

Operating points come from `control.find_operating_point` started at the plant's trim
(`models.trim`): positions and heading held, the reduced derivatives constrained to zero.
On a free joint (no yaw stiffness) dpsi is neutral and held too, and the redundant
equation, r_b_dot, identically zero for an axisymmetric payload, is left out (chosen from
the left null vector in general); with a yaw spring at the joint dpsi is solved for like
every other state and every equation is kept. `control.linearize`
takes forward differences; it is called with +eps and -eps and the two averaged (a
central difference). That also gives the describing-function linearisation of the
|delta_a| terms of the brake model at the symmetric glide, where delta_a = 0 sits on
the kink of |delta_a|.

Transfer functions are reduced to their minimal (controllable and observable) part by
an orthogonal Krylov (staircase) reduction before analysis: the exact NDI makes the
zero dynamics unobservable from r_p, and the structural zero modes (position of C,
heading, the payload's free spin about its link) are unobservable or uncontrollable.

The checks (tolerance 10 %) and the number each one uses:

* inner: `control.bandwidth` (-3 dB exactly) of the minimal r_cmd -> r_p, compared with
  the same bandwidth of the ideal loop omega_r/(s + omega_r) (4.988 rad/s for
  omega_r = 5: the -3 dB point of a first-order lag sits 0.24 % below its pole).
* outer: the gain-crossover frequency of the broken loop e_psi -> psi_p, compared with
  the crossover of the ideal cascade omega_r omega_psi / (s (s + omega_r)) (1.873 rad/s
  for 5 and 2, phase margin 69.5 deg). Not omega_psi itself: with a finite inner loop
  even the ideal cascade crosses 6.4 % below omega_psi, a design property that would
  otherwise eat most of the tolerance. The closed loop psi_cmd -> psi_p (poles, -3 dB
  bandwidth) is reported beside it against the ideal 10/(s^2 + 5 s + 10) (poles
  -2.5 +- 1.94j, 2.79 rad/s).
* zero dynamics: every closed-loop mode other than the loop's own poles and the
  structural neutral modes has a negative real part.

Sampled data (`sampled_loops`): the plant is discretised exactly with a zero-order
hold at the communication step h (`control.c2d`, 'zoh'); the controller's linearised
gain acts on the sampled state. Gauss-Seidel (the default system: controller before
plant) applies the command computed from x(t_k) over [t_k, t_k+1]; Jacobi applies the
command computed at the previous step (one step of delay, an extra state). The same
bandwidth (discrete frequency response on the unit circle; python-control 0.10.2's
`bandwidth` evaluates discrete systems at z = j omega and fails, so `dt_bandwidth`
does the same -3 dB search on z = exp(j omega h)) and crossover (`stability_margins`)
are reported per h. The largest h is the end of the first passing interval: scanning up
from 1 ms in steps of 5 %, the first step at which either figure leaves the 10 % band (or
a loop goes unstable) is bisected against the step before it. The figures need not be
monotonic in h (with a mismatched onboard model the inner bandwidth falls, rises and falls
again), so a larger step that passes again does not count.

Phase margins are reported in (-180, 180] deg: 180 deg plus the open loop's phase at the
gain crossover, wrapped (negative: the loop lags -1 there).

The exit status of `parafoil-cosim linear` is set by the four design checks of the loop
analysed (inner, inner in the turn, outer, zero dynamics); the robustness runs are
reported beside them, not checked: they state what a model error does (the seed's law is
expected to fail them), and `--mismatch FACTOR` makes a mismatched loop the one checked.
A zero-dynamics set with no mode (every mode a pole of the loop, as with a mismatched
onboard model in the turn) is neither a pass nor a failure: the report says there is no
such mode and the check is `null` in the JSON when neither set has one.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .argtypes import finite_float, positive_float
from .plots import save_figure, wrap_deg
from ..models.controller import NDIConfig, NDIController
from ..models.dynamics import model_params, rhs
from ..models.errors import ModelInputError
from ..models.trim import REDUCED_NAMES, TrimResult, full_state, reduced_jacobian, reduced_state, trim
from ..models.vehicle import Vehicle, default_vehicle

HF_STATES = ("x_n", "y_e", "h", "psi_p") + REDUCED_NAMES
HF = {n: i for i, n in enumerate(HF_STATES)}
TOLERANCE = 0.10
DB3 = 10.0 ** (-3.0 / 20.0)          # control.bandwidth's "-3 dB exactly"
DEFAULT_H = (0.002, 0.005, 0.01, 0.02, 0.03, 0.05, 0.1)
STRUCTURAL_TOL = 1e-6                # |lambda| [1/s] of a structural neutral mode


# ----- coordinates ----------------------------------------------------------------------

def hf_to_ned(xh) -> list:
    """The 18 `STATE_NAMES` values of a heading-frame state."""
    xh = list(xh)
    return full_state(xh[4:], xh[0], xh[1], xh[2], xh[3])


def ned_to_hf(x) -> np.ndarray:
    """The heading-frame state of 18 `STATE_NAMES` values (inverse of `hf_to_ned`)."""
    x = list(x)
    return np.concatenate([[x[0], x[1], x[2], x[5]], reduced_state(x)])


def _hf_rates(xh, d) -> list:
    """Heading-frame rates from the NED state derivative d at the heading-frame state xh.

    V_h = R(-psi) V_ned, so V_h' = R(-psi) V_ned' + psi' (v_h, -u_h): the same rotating-
    frame terms as `models.trim.reduced_rhs`.
    """
    psi = xh[3]
    c, s = math.cos(psi), math.sin(psi)
    psi_dot = d[5]
    uh, vh = xh[4 + 11], xh[4 + 12]
    return [d[0], d[1], d[2], psi_dot,
            d[3], d[4], d[6], d[7], d[8] - psi_dot, d[9], d[10], d[11], d[12], d[13], d[14],
            c * d[15] + s * d[16] + psi_dot * vh, -s * d[15] + c * d[16] - psi_dot * uh, d[17]]


# ----- python-control systems --------------------------------------------------------------

def plant_system(vehicle: Vehicle, delta_s: float = 0.0, rho: float = 1.225, name: str = "parafoil"):
    """The 9-DOF plant as a `control.nlsys`: input delta_a, states and outputs `HF_STATES`."""
    import control
    P = model_params(vehicle)
    ds, rho = float(delta_s), float(rho)

    def update(t, x, u, params):
        return _hf_rates(x, rhs(t, hf_to_ned(x), (u[0], ds, 0.0, 0.0, 0.0, rho), P))

    return control.nlsys(update, lambda t, x, u, params: x, inputs=["delta_a"], outputs=list(HF_STATES),
                         states=list(HF_STATES), name=name)


COMMANDS = {"yaw_rate": "r_cmd", "heading": "psi_cmd", "heading_error": "e_psi"}


OBSERVER_STATE = "z_obs"


_I_PSI_MEAS = 5                      # psi_p among the 18 measured `STATE_NAMES`


def _mode_kwargs(mode: str, c: float, y) -> dict:
    """The law's mode and command for the measurement y (18 `STATE_NAMES` values)."""
    if mode == "yaw_rate":
        return dict(mode=1, r_cmd=c)
    if mode == "heading":
        return dict(mode=2, psi_cmd=c)
    return dict(mode=2, psi_cmd=c + float(y[_I_PSI_MEAS]))


def controller_system(ctrl: NDIController, mode: str, delta_s: float = 0.0, rho: float = 1.225,
                      name: str = "controller", states=HF_STATES, measure=hf_to_ned):
    """The NDI controller as a `control.nlsys`: inputs the plant's states (`HF_STATES` for the
    parafoil) and the command (r_cmd, psi_cmd or e_psi for mode 'yaw_rate', 'heading',
    'heading_error'), output delta_a. `measure` maps the plant's states to the 18 measured
    `STATE_NAMES` the controller reads. Static for omega_d = 0 (the seed's law); with the
    disturbance observer it has one state, `z_obs` (`NDIController.evaluate_continuous`)."""
    import control
    if mode not in COMMANDS:
        raise ModelInputError(f"controller mode {mode!r}; expected one of {', '.join(COMMANDS)}")
    ds, rho = float(delta_s), float(rho)
    wind = (0.0, 0.0, 0.0)
    n = len(states)
    inputs = list(states) + [COMMANDS[mode]]

    if ctrl.config.omega_d == 0.0:
        def output(t, x, u, params):
            y = measure(u[:n])
            o, _ = ctrl.evaluate(y, ds, wind, rho, None, **_mode_kwargs(mode, float(u[n]), y))
            return [o.delta_a]

        return control.nlsys(None, output, inputs=inputs, outputs=["delta_a"], name=name)

    def both(z, u):
        y = measure(u[:n])
        return ctrl.evaluate_continuous(y, ds, wind, rho, float(z[0]), **_mode_kwargs(mode, float(u[n]), y))

    return control.nlsys(lambda t, z, u, params: [both(z, u)[1]],
                         lambda t, z, u, params: [both(z, u)[0].delta_a],
                         inputs=inputs, outputs=["delta_a"], states=[OBSERVER_STATE], name=name)


def observer_guess(ctrl: NDIController, x_ned, delta_a: float, delta_s: float, rho: float) -> list:
    """The continuous observer state at a closed-loop equilibrium ([] without an observer)."""
    if ctrl.config.omega_d == 0.0:
        return []
    return [ctrl.observer_at_rest(x_ned, delta_s, (0.0, 0.0, 0.0), rho, delta_a)[0]]


def closed_loop(plant, controller, name: str):
    """plant + controller, connected by signal name; input the command, outputs the
    states and delta_a."""
    import control
    cmd = controller.input_labels[-1]
    states = list(plant.state_labels)
    return control.interconnect([plant, controller], inplist=[cmd], outlist=states + ["delta_a"],
                                inputs=[cmd], outputs=states + ["delta_a"],
                                states=states + list(controller.state_labels), name=name)


def linearize_central(sys, x, u, eps: float = 1e-6, clean: float = 0.0):
    """`control.linearize` at +eps and -eps, averaged: a central-difference linearisation.
    clean > 0: entries of each matrix below clean times its largest are set to zero (the
    differences' round-off, where the model's arithmetic leaves it above the noise floor)."""
    import control
    a = control.linearize(sys, x, u, eps=eps)
    b = control.linearize(sys, x, u, eps=-eps)
    mats = [0.5 * (np.asarray(m1) + np.asarray(m2)) for m1, m2 in ((a.A, b.A), (a.B, b.B), (a.C, b.C), (a.D, b.D))]
    if clean > 0.0:
        for m in mats:
            if m.size:
                m[np.abs(m) < clean * np.max(np.abs(m))] = 0.0
    return control.ss(*mats, inputs=sys.input_labels, outputs=sys.output_labels,
                      states=sys.state_labels if sys.nstates else 0)


# ----- operating points ---------------------------------------------------------------------

def redundant_reduced_equation(tr: TrimResult, vehicle: Vehicle, rel: float = 1e-12) -> int | None:
    """Index (in REDUCED_NAMES) of the reduced equation implied by the others when dg/dz is
    singular (no yaw stiffness at the joint: the payload's spin about its link is neutral):
    the largest entry of the left null vector of dg/dz with the dpsi column removed. None
    when dg/dz is regular (a yaw spring at the joint): then no equation is redundant."""
    J = reduced_jacobian(tr.z, (tr.delta_a, tr.delta_s, 0.0, 0.0, 0.0, tr.rho), model_params(vehicle))
    sv = np.linalg.svd(J, compute_uv=False)
    if sv[-1] > rel * sv[0]:
        return None
    i_dpsi = REDUCED_NAMES.index("dpsi")
    U, s, _ = np.linalg.svd(np.delete(J, i_dpsi, axis=1))
    return int(np.argmax(np.abs(U[:, -1])))


def operating_point(loop, x_guess, command: float, drop: int | None, n: int = 18):
    """Closed-loop operating point by `control.find_operating_point`: positions and heading
    (the plant's first four states) held at the guess, the command input fixed, the
    derivatives of the plant's other n - 4 states (and the controller's) zero. With `drop`
    (the parafoil's redundant equation of a free joint, `redundant_reduced_equation`) dpsi
    is held at the guess as well and that equation left out; with None dpsi is solved for
    and every equation kept. Returns (x, u)."""
    import control
    ix = [HF["x_n"], HF["y_e"], HF["h"], HF["psi_p"]] + ([] if drop is None else [HF["dpsi"]])
    idx = [4 + j for j in range(n - 4) if j != drop] + list(range(n, loop.nstates))   # + the observer
    with warnings.catch_warnings():
        # python-control 0.10.2 counts every output as a constraint in its degrees-of-freedom
        # warning even when no output values are given (y0 None): as many unknowns as equations
        warnings.filterwarnings("ignore", message="number of constraints")
        op = control.find_operating_point(loop, np.asarray(x_guess, dtype=float), [command], iu=[0], ix=ix,
                                          idx=idx, return_result=True)
    x = np.asarray(op.states, dtype=float)
    d = np.asarray(loop._rhs(0.0, x, np.array([command])))
    res = float(np.max(np.abs(d[4:])))
    if not op.result.success or res > 1e-8:
        raise ModelInputError(f"no closed-loop operating point found (residual {res:.3g}): "
                              f"{op.result.message}")
    return x, np.array([command])


def turn_guess(ctrl: NDIController, vehicle: Vehicle, r_cmd: float, delta_s: float = 0.0, rho: float = 1.225,
               step: float = 0.005) -> TrimResult:
    """The plant trim at which the controller, commanded r_cmd in mode 1, asks for the
    brake that holds the trim: the root of delta_a_ctrl(trim(delta_a)) - delta_a along the
    turn branch through the straight glide (followed quasi-statically in delta_a, as a
    slowly applied brake). Raises ModelInputError if the branch folds first."""
    from ..models.dynamics import DELTA_A_MAX
    from ..models.trim import solve_trim
    P = model_params(vehicle)
    sign = 1.0 if r_cmd >= 0 else -1.0

    def mismatch(tr):
        out, _ = ctrl.evaluate(tr.state().tolist(), delta_s, (0.0, 0.0, 0.0), rho, None, mode=1, r_cmd=r_cmd)
        return out.delta_a - tr.delta_a

    prev_tr = trim(0.0, delta_s, vehicle=vehicle, rho=rho)
    f_prev = mismatch(prev_tr)
    z_prev2 = None
    da = 0.0
    while abs(da) < DELTA_A_MAX - 1e-12:
        da = sign * min(abs(da) + step, DELTA_A_MAX)
        guess = prev_tr.z if z_prev2 is None else 2 * prev_tr.z - z_prev2
        try:
            tr = solve_trim(da, delta_s, P, rho, guess)
        except ModelInputError:
            break
        if abs(tr.alpha_p - prev_tr.alpha_p) > math.radians(3.0):
            break                                   # jumped to another branch: a fold
        f = mismatch(tr)
        if (f > 0) != (f_prev > 0):
            a_tr, fa, b_tr, fb = prev_tr, f_prev, tr, f
            for _ in range(30):                     # regula falsi on delta_a, trims re-solved
                d = b_tr.delta_a - fb * (b_tr.delta_a - a_tr.delta_a) / (fb - fa)
                m = solve_trim(d, delta_s, P, rho, a_tr.z + (d - a_tr.delta_a) / (b_tr.delta_a - a_tr.delta_a)
                               * (b_tr.z - a_tr.z))
                fm = mismatch(m)
                if abs(fm) < 1e-12:
                    return m
                if (fm > 0) == (fa > 0):
                    a_tr, fa = m, fm
                else:
                    b_tr, fb = m, fm
            return m
        z_prev2, prev_tr, f_prev = prev_tr.z, tr, f
    raise ModelInputError(
        f"no closed-loop steady turn at r_cmd = {math.degrees(r_cmd):.3f} deg/s on the turn branch through the "
        f"glide: the controller asks for more brake than the trim needs up to the branch's end at delta_a = "
        f"{prev_tr.delta_a:.3f} (r_p {math.degrees(prev_tr.r_p):.2f} deg/s); the loop leaves the branch")


# ----- linear-system utilities ---------------------------------------------------------------

def _krylov_basis(A, B, tol):
    """Orthonormal basis of the reachable subspace of (A, B) (block Arnoldi, staircase)."""
    n = A.shape[0]
    Q = np.zeros((n, 0))
    V = np.array(B, dtype=float)
    ref = max(np.linalg.norm(B), 1e-300)
    for _ in range(n):
        for _ in range(2):
            V = V - Q @ (Q.T @ V)
        if V.size == 0:
            break
        U, s, _ = np.linalg.svd(V, full_matrices=False)
        r = int(np.sum(s > tol * ref))
        if r == 0:
            break
        Qn = U[:, :r]
        Q = np.hstack([Q, Qn])
        if Q.shape[1] >= n:
            break
        V = A @ Qn
        ref = max(np.linalg.norm(A, 2), 1e-300)
    return Q


def minimal(sys, tol: float = 1e-7):
    """The controllable and observable part of a state-space system (same dt).

    For a discrete system the subspaces are those of (A - I)/dt (the same Krylov spaces
    as A's), so that the tolerance means the same at any sampling step.
    """
    import control
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    dt = sys.isdtime(strict=True)
    F = (A - np.eye(n)) / float(sys.dt) if dt else A
    Q = _krylov_basis(F, B, tol)
    F1, B1, C1 = Q.T @ F @ Q, Q.T @ B, C @ Q
    P = _krylov_basis(F1.T, C1.T, tol)
    T = Q @ P
    return _drop_negligible_modes(control.ss(T.T @ A @ T, P.T @ B1, C1 @ P, D, dt=sys.dt))


def _drop_negligible_modes(sys, rel: float = 1e-9):
    """Remove the modes of a SISO system whose residue c_i b_i is below rel times the
    largest (a sampled loop keeps the payload-spin mode at z = 1 with a residue of order
    1e-13: not a dynamics of the loop, but it would make the DC gain singular)."""
    import control
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0 or B.shape[1] != 1 or C.shape[0] != 1:
        return sys
    lam, V = np.linalg.eig(A)
    if np.linalg.cond(V) > 1e10:
        return sys
    W = np.linalg.inv(V)
    res = np.abs((C @ V).ravel() * (W @ B).ravel())
    # a structural neutral mode (zero eigenvalue, z = 1 sampled) that the finite-difference
    # linearisation of the sampled observer leaves weakly coupled (residue ~1e-6 of the
    # largest, |lambda| ~1e-5 1/s, a time constant of days): no dynamics of the loop, but an
    # integrator in its DC gain
    dist = np.abs(lam - 1.0) / float(sys.dt) if sys.isdtime(strict=True) else np.abs(lam)
    drop = (res < rel * np.max(res)) | ((dist < 1e-4) & (res < 1e-4 * np.max(res)))
    if not np.any(drop):
        return sys
    keep = ~drop

    def real_basis(M):
        cols = np.hstack([M.real, M.imag])
        q, r, piv = __import__("scipy.linalg", fromlist=["qr"]).qr(cols, pivoting=True, mode="economic")
        k = int(np.sum(keep))
        return q[:, :k]

    R = real_basis(V[:, keep])
    L = real_basis(W[keep, :].conj().T)
    M = np.linalg.inv(L.T @ R)
    return control.ss(M @ L.T @ A @ R, M @ L.T @ B, C @ R, D, dt=sys.dt)


def modal_weights(sys) -> list:
    """[(pole, weight)] of a minimal SISO system: each mode's share of the DC gain
    (|c_i b_i / p_i| for continuous, |c_i b_i / (1 - z_i)| for discrete), normalised."""
    A, B, C = (np.asarray(m) for m in (sys.A, sys.B, sys.C))
    if A.shape[0] == 0:
        return []
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    r = (C @ V).ravel() * (W @ B).ravel()
    den = (1.0 - lam) if sys.isdtime(strict=True) else -lam
    w = np.abs(r / np.where(np.abs(den) > 1e-300, den, 1e-300))
    w = w / max(np.sum(w), 1e-300)
    return sorted(zip(lam, w), key=lambda p: -p[1])


DOMINANT_SHARE = 0.01      # a mode is a dominant pole of a loop when it carries this share of its DC gain


def sampled_poles(sys) -> list:
    """[(s, weight)] of a minimal discrete SISO loop: each mode's continuous equivalent
    s = ln(z)/dt with its share of the DC gain (`modal_weights`), largest share first."""
    h = float(sys.dt)
    return [(complex(np.log(complex(z))) / h, float(w)) for z, w in modal_weights(sys)]


def dominant_poles(poles, share: float = DOMINANT_SHARE) -> list:
    """The poles [(s, weight)] whose modes carry at least `share` of the DC gain, sorted by
    real part (slowest first) and imaginary part."""
    return sorted((p for p, w in poles if w >= share), key=lambda z: (-z.real, z.imag))


def dt_bandwidth(sys, dbdrop: float = -3.0) -> float:
    """First frequency [rad/s] where |G(e^{j w h})| falls dbdrop below the DC gain G(1)
    (inf if not below the Nyquist frequency, nan if the DC gain is infinite)."""
    from scipy.optimize import brentq
    h = float(sys.dt)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]

    def G(w):
        return freq_response(sys, [w])[0]

    try:
        dc = abs((C @ np.linalg.solve(np.eye(n) - A, B) + D)[0, 0]) if n else abs(D[0, 0])
    except np.linalg.LinAlgError:
        return math.nan
    target = dc * 10.0 ** (dbdrop / 20.0)
    w_nyq = math.pi / h
    grid = np.geomspace(1e-3, w_nyq, 2000)
    mags = np.abs(freq_response(sys, grid))
    below = np.nonzero(mags < target)[0]
    if below.size == 0:
        return math.inf
    j = below[0]
    if j == 0:
        return float(grid[0])
    return float(brentq(lambda w: abs(G(w)) - target, grid[j - 1], grid[j], xtol=1e-12))


def bandwidth(sys) -> float:
    import control
    if sys.isdtime(strict=True):
        return dt_bandwidth(sys)
    return float(control.bandwidth(sys))


def dcgain(sys) -> float:
    return float(np.real(np.asarray(sys.dcgain())).ravel()[0])


def is_stable(sys) -> bool:
    p = np.linalg.eigvals(np.asarray(sys.A)) if np.asarray(sys.A).size else np.array([])
    return bool(np.all(np.abs(p) < 1.0)) if sys.isdtime(strict=True) else bool(np.all(p.real < 0.0))


def freq_response(sys, w) -> np.ndarray:
    """G(j w) (continuous) or G(exp(j w dt)) (discrete) of a SISO state-space system."""
    A, B, C, D = (np.asarray(m, dtype=float) for m in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    w = np.atleast_1d(np.asarray(w, dtype=float))
    if n == 0:
        return np.full(len(w), D[0, 0], dtype=complex)
    s = np.exp(1j * w * float(sys.dt)) if sys.isdtime(strict=True) else 1j * w
    M = s[:, None, None] * np.eye(n)[None] - A[None]
    X = np.linalg.solve(M, np.broadcast_to(B[:, :1].astype(complex), (len(w), n, 1)))
    return (np.einsum("j,kj->k", C[0], X[:, :, 0]) + D[0, 0])


def dt_margins(L) -> dict:
    """Gain crossover [rad/s] and phase margin [deg] of a discrete open loop, from its
    frequency response on the unit circle (the first crossing of |L| = 1 from above below
    the Nyquist frequency). python-control's stability_margins is unreliable here: with
    the poles clustered at z = 1 for small steps its crossover comes out wrong."""
    from scipy.optimize import brentq
    w = np.geomspace(1e-3, math.pi / float(L.dt), 3000)
    mag = np.abs(freq_response(L, w))
    idx = np.nonzero((mag[:-1] >= 1.0) & (mag[1:] < 1.0))[0]
    if idx.size == 0:
        return {"crossover": math.nan, "phase_margin_deg": math.nan, "gain_margin": math.nan,
                "phase_crossover": math.nan}
    j = int(idx[0])
    wc = brentq(lambda x: abs(freq_response(L, [x])[0]) - 1.0, w[j], w[j + 1], xtol=1e-13)
    pm = phase_margin_deg(freq_response(L, [wc])[0])
    return {"crossover": float(wc), "phase_margin_deg": pm, "gain_margin": math.nan, "phase_crossover": math.nan}


def phase_margin_deg(L_at_crossover) -> float:
    """Phase margin [deg] in (-180, 180] from the open loop's value at a gain crossover:
    180 deg plus its phase, wrapped (the angle between L and -1, positive when L lies
    counter-clockwise of -1, i.e. has less lag than -180 deg)."""
    return wrap_deg(180.0 + math.degrees(float(np.angle(L_at_crossover))))


def margins(L) -> dict:
    """Gain crossover [rad/s], phase margin [deg], gain margin of an open loop
    (`control.stability_margins` for continuous systems, `dt_margins` for discrete ones)."""
    import warnings

    import control
    if L.isdtime(strict=True):
        return dt_margins(L)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        gm, pm, sm, wpc, wgc, wms = control.stability_margins(L)
    # python-control returns the margin in [-180, 180); the convention here is (-180, 180]
    return {"crossover": float(wgc), "phase_margin_deg": wrap_deg(float(pm)) if math.isfinite(pm) else float(pm),
            "gain_margin": float(gm), "phase_crossover": float(wpc)}


def _siso(sys, out: str, inp: int = 0):
    import control
    i = sys.output_labels.index(out)
    return control.ss(sys.A, sys.B[:, [inp]], sys.C[[i], :], sys.D[[i], :][:, [inp]], dt=sys.dt)


def _c(z) -> list:
    return [float(np.real(z)), float(np.imag(z))]


H_SCAN_MIN = 1e-3          # [s] the smallest communication step of the largest-h scan
H_SCAN_RATIO = 1.05        # successive steps of the scan
H_SCAN_RTOL = 1e-4         # relative width of the final bracket


def first_failure(passes, h_min: float = H_SCAN_MIN, h_max: float = 0.5, ratio: float = H_SCAN_RATIO,
                  rtol: float = H_SCAN_RTOL) -> tuple:
    """(lo, hi): the end of the first passing interval of `passes(h)` scanning up from h_min.

    Steps h_min, h_min ratio, h_min ratio^2, ... up to h_max are tried in order until
    one fails; the bracket between it and the step before is narrowed by bisection to
    rtol. lo passes, hi fails, and every scanned step below lo passes; a step beyond hi
    that passes again does not matter. (None, h_min) when h_min fails already, (h_max,
    None) when nothing fails. A failing stretch shorter than one scan step (5 % of h)
    can be missed: that is the scan's resolution."""
    if not passes(float(h_min)):
        return None, float(h_min)
    n = int(math.ceil(math.log(h_max / h_min) / math.log(ratio)))
    grid = np.geomspace(h_min, h_max, n + 1)
    lo = float(grid[0])
    for h in grid[1:]:
        if passes(float(h)):
            lo = float(h)
            continue
        hi = float(h)
        while hi - lo > rtol * hi:
            mid = 0.5 * (lo + hi)
            if passes(mid):
                lo = mid
            else:
                hi = mid
        return lo, hi
    return float(h_max), None


# ----- design references (the ideal cascade) -------------------------------------------------

def ideal_loops(omega_r: float, omega_psi: float) -> dict:
    """The ideal cascade (exact inversion): inner omega_r/(s+omega_r), outer open loop
    omega_r omega_psi/(s (s+omega_r)), closed loop omega_r omega_psi/(s^2+omega_r s+omega_r omega_psi)."""
    import control
    inner = control.tf([omega_r], [1.0, omega_r])
    L = control.tf([omega_r * omega_psi], [1.0, omega_r, 0.0])
    T = control.tf([omega_r * omega_psi], [1.0, omega_r, omega_r * omega_psi])
    m = margins(L)
    return {"inner": inner, "L": L, "T": T, "inner_bandwidth": float(control.bandwidth(inner)),
            "crossover": m["crossover"], "phase_margin_deg": m["phase_margin_deg"],
            "closed_bandwidth": float(control.bandwidth(T)),
            "closed_poles": sorted(np.roots([1.0, omega_r, omega_r * omega_psi]), key=lambda z: z.imag)}


# ----- the analysis ----------------------------------------------------------------------------

@dataclass(frozen=True)
class LinearConfig:
    """What to analyse: the vehicle (a parafoil `Vehicle` or a `parawing.ParawingVehicle`),
    the controller gains (None: the onboard vehicle's design, `design_config`: the seed's 5
    and 2 rad/s for a parafoil, the reel-limited design for a parawing), its onboard model and
    the conditions (still air at density rho, symmetric brake delta_s: parafoil only)."""

    vehicle: object = None
    ndi: NDIConfig | None = None
    mismatch: float | None = None        # onboard lateral control derivatives scaled by this factor
    rho: float = 1.225
    delta_s: float = 0.0
    turn_delta_a: float | None = None    # the steady turn of the inner-loop turn check (None: the kind's)
    h_list: tuple = DEFAULT_H
    tolerance: float = TOLERANCE
    robustness_factors: tuple = (0.8, 1.2)

    def plant_vehicle(self):
        return self.vehicle if self.vehicle is not None else default_vehicle()

    def kind(self) -> str:
        """'parafoil' or 'parawing': which plant the analysis linearises."""
        from ..models.parawing import ParawingVehicle
        return "parawing" if isinstance(self.plant_vehicle(), ParawingVehicle) else "parafoil"

    def onboard_vehicle(self, factor: float | None = None):
        """The controller's onboard vehicle: the plant's, with its lateral control derivatives
        (Cn_da, Cl_da of a parafoil; Cn_dL, Cl_dL of a parawing) scaled by the factor."""
        f = self.mismatch if factor is None else factor
        v = self.plant_vehicle()
        if f is None or f == 1.0:
            return v
        if self.kind() == "parawing":
            from ..models.parawing_control import scaled
            return scaled(v, Cn_dL=f, Cl_dL=f)
        return v.scaled(Cn_da=f, Cl_da=f)


@dataclass
class LoopModels:
    """Linearised loops at one operating point."""

    x_op: np.ndarray          # closed-loop state: the plant's heading-frame states (+ z_obs)
    u_op: np.ndarray
    delta_a: float
    closed: object            # linearised closed loop (all states; outputs states + delta_a)
    plant: object             # linearised plant (input delta_a)
    gain: np.ndarray          # static part of the controller: delta_a = gain @ [x; command]
    controller: object        # the linearised controller (A, B, C, D: observer state z_obs)


def _linearise(plant_nl, ctrl_nl, loop_nl, x_op, u_op, clean: float = 0.0) -> LoopModels:
    closed = linearize_central(loop_nl, x_op, u_op, clean=clean)
    n = plant_nl.nstates
    xp, xc = x_op[:n], x_op[n:]
    da = float(ctrl_nl._out(0.0, xc, np.concatenate([xp, u_op]))[0])
    plant = linearize_central(plant_nl, xp, [da], clean=clean)
    K = linearize_central(ctrl_nl, xc, np.concatenate([xp, u_op]), clean=clean)
    return LoopModels(x_op, u_op, da, closed, plant, np.asarray(K.D)[0], K)


def discrete_controller(ctrl: NDIController, mode: str, x_hf, command: float, delta_a: float, h: float,
                        delta_s: float, rho: float, eps: float = 1e-6, measure=hf_to_ned):
    """The controller as the sampled system it is (`NDIController.evaluate` at step h),
    linearised at a steady operating point by central differences:

        delta_a_k = Kx x_k + Ks s_(k-1) + Kc c_k,   s_k = Sx x_k + Ss s_(k-1) + Sc c_k.

    s is the observer's memory in minimal form (empty for omega_d = 0): what the next step
    needs of (z, a, d_hat, delta_a), w = z + h (a/2 + d_hat) and delta_a. Returns
    (Kx, Ks, Kc, Sx, Ss, Sc) as 2-D arrays. x_hf: the plant's heading-frame state, `measure`
    its map to the 18 measured `STATE_NAMES`.

    A controller with a reel (the parawing's) is evaluated without the reel's memory: the
    command is not rate-limited and the observer takes it as the line's position, which is
    the loop in the reel's linear range (the reel reaches each command within the step)."""
    wind = (0.0, 0.0, 0.0)
    x_hf = np.asarray(x_hf, dtype=float)
    nx = x_hf.size
    n_s = 2 if ctrl.config.omega_d > 0.0 else 0
    if n_s:
        # the sampled observer's fixed point at this equilibrium (d_hat = -a)
        z, a = ctrl.observer_at_rest(measure(x_hf), delta_s, wind, rho, delta_a, dt=h)
        s_op = np.array([z - 0.5 * h * a, delta_a])
    else:
        s_op = np.zeros(0)

    def F(v):
        xh, sv, c = v[:nx], v[nx:nx + n_s], v[-1]
        obs = (sv[0], 0.0, 0.0, sv[1]) if n_s else None      # the same w = z + h (a/2 + d_hat)
        y = measure(xh)
        out, new = ctrl.evaluate(y, delta_s, wind, rho, obs, dt=h, **_mode_kwargs(mode, float(c), y))
        if not n_s:
            return np.array([out.delta_a])
        if new is None:
            raise ModelInputError("the observer restarted at the operating point (singular inversion)")
        z1, a1, d1, da1 = new
        return np.array([out.delta_a, z1 + h * (0.5 * a1 + d1), da1])

    v0 = np.concatenate([x_hf, s_op, [command]])
    f0 = F(v0)
    if n_s and np.max(np.abs(f0[1:] - s_op)) > 1e-9 * max(1.0, float(np.max(np.abs(s_op)))):
        raise ModelInputError(f"the sampled observer is not at rest at the operating point "
                              f"(residual {np.max(np.abs(f0[1:] - s_op)):.3g})")
    J = np.empty((1 + n_s, v0.size))
    for j in range(v0.size):
        dv = np.zeros(v0.size)
        dv[j] = eps
        J[:, j] = (F(v0 + dv) - F(v0 - dv)) / (2.0 * eps)
    J[np.abs(J) < 1e-12 * np.max(np.abs(J))] = 0.0        # round-off of the differences
    Kx, Ks, Kc = J[:1, :nx], J[:1, nx:nx + n_s], J[:1, -1:]
    Sx, Ss, Sc = J[1:, :nx], J[1:, nx:nx + n_s], J[1:, -1:]
    return Kx, Ks, Kc, Sx, Ss, Sc


class Analysis:
    """Builds the loops for one vehicle / controller / onboard model and analyses them.

    This class is the parafoil's; `linear_parawing.ParawingAnalysis` is the parawing's, the
    same analysis on another plant (`analysis_for` picks by the vehicle). What differs by
    plant is kept in the class attributes, `measure`, `_plant_system` and `_operating_points`."""

    kind = "parafoil"
    states = HF_STATES                    # the plant's heading-frame states
    idx = HF
    plant_label = "linearised 9-DOF + NDI"
    control_name = "delta_a"
    mismatch_label = "Cn_da and Cl_da"
    default_turn = 0.05                   # delta_a of the turn check
    h_max = 0.5                           # [s] the end of the largest-h scan
    minimal_tol = 1e-7                    # `minimal`'s relative tolerance

    def __init__(self, config: LinearConfig | None = None, factor: float | None = None):
        self.config = cfg = config if config is not None else LinearConfig()
        self.vehicle = cfg.plant_vehicle()
        self.factor = cfg.mismatch if factor is None else factor
        onboard = cfg.onboard_vehicle(self.factor)
        self.ctrl = NDIController(cfg.ndi, onboard)
        self.ndi = self.ctrl.config
        self.turn_delta_a = self.default_turn if cfg.turn_delta_a is None else float(cfg.turn_delta_a)
        self.ideal = ideal_loops(self.ndi.omega_r, self.ndi.omega_psi)
        self.plant_nl = self._plant_system()
        self.ctrl_nl = {m: controller_system(self.ctrl, m, cfg.delta_s, cfg.rho, name="controller",
                                             states=self.states, measure=self.measure)
                        for m in COMMANDS}
        self.loop_nl = {m: self._closed_loop(self.plant_nl, self.ctrl_nl[m], name=f"loop_{m}") for m in COMMANDS}
        self.ops = {}
        self.turn_error = None
        self._operating_points()

    def measure(self, xh) -> list:
        """The 18 measured `STATE_NAMES` of a heading-frame state."""
        return hf_to_ned(xh)

    def _plant_system(self):
        return plant_system(self.vehicle, self.config.delta_s, self.config.rho)

    def _closed_loop(self, plant, controller, name: str):
        return closed_loop(plant, controller, name)

    def _operating_points(self) -> None:
        cfg = self.config
        self.glide = trim(0.0, cfg.delta_s, vehicle=self.vehicle, rho=cfg.rho)
        self.drop = redundant_reduced_equation(self.glide, self.vehicle)
        xg = np.concatenate([ned_to_hf(self.glide.state()),
                             observer_guess(self.ctrl, self.glide.state(), 0.0, cfg.delta_s, cfg.rho)])
        # straight glide: r_cmd = 0, psi_cmd = 0 (heading 0), e_psi = 0
        for m in COMMANDS:
            x, u = operating_point(self.loop_nl[m], xg, 0.0, self.drop)
            self.ops[m] = _linearise(self.plant_nl, self.ctrl_nl[m], self.loop_nl[m], x, u)
        # steady turn: r_cmd = the yaw rate of the plant's trimmed turn at turn_delta_a; the
        # closed loop's own equilibrium (the same trim when the onboard model is exact)
        self.turn = trim(self.turn_delta_a, cfg.delta_s, vehicle=self.vehicle, rho=cfg.rho)
        try:
            if self.ctrl.config.omega_d > 0.0:
                # the observer integrates the model error away: in a steady turn r_p = r_cmd
                # exactly, so the closed loop rests at the plant's own trim
                guess = self.turn
            else:
                guess = turn_guess(self.ctrl, self.vehicle, self.turn.r_p, cfg.delta_s, cfg.rho)
            xt = np.concatenate([ned_to_hf(guess.state()), observer_guess(self.ctrl, guess.state(), guess.delta_a,
                                                                          cfg.delta_s, cfg.rho)])
            x, u = operating_point(self.loop_nl["yaw_rate"], xt, self.turn.r_p, self.drop)
            self.ops["turn"] = _linearise(self.plant_nl, self.ctrl_nl["yaw_rate"], self.loop_nl["yaw_rate"], x, u)
        except ModelInputError as exc:
            self.turn_error = str(exc)

    def _turn_r(self) -> float:
        """The yaw rate r_p of the plant's trimmed turn (the turn check's r_cmd)."""
        return float(self.turn.r_p)

    def _alpha_deg(self, tr) -> float:
        return math.degrees(tr.alpha_p)

    def _operating_points_doc(self) -> dict:
        g = self.glide
        return {
            "glide": {"alpha_p_deg": math.degrees(g.alpha_p), "gamma_deg": math.degrees(g.gamma),
                      "airspeed": g.airspeed, "delta_a": self.ops["yaw_rate"].delta_a},
            "turn": ({"delta_a_trim": self.turn.delta_a, "r_cmd_deg_s": math.degrees(self.turn.r_p),
                      "delta_a": self.ops["turn"].delta_a,
                      "r_p_deg_s": math.degrees(float(self.ops["turn"].x_op[HF["r_p"]])),
                      "alpha_p_deg": math.degrees(self.turn.alpha_p)} if not self.turn_error else
                     {"delta_a_trim": self.turn.delta_a, "r_cmd_deg_s": math.degrees(self.turn.r_p),
                      "error": self.turn_error})}

    # -- continuous loops
    def inner_tf(self, which: str = "yaw_rate"):
        return minimal(_siso(self.ops[which].closed, "r_p"), self.minimal_tol)

    def outer_open_tf(self):
        return minimal(_siso(self.ops["heading_error"].closed, "psi_p"), self.minimal_tol)

    def outer_closed_tf(self):
        return minimal(_siso(self.ops["heading"].closed, "psi_p"), self.minimal_tol)

    def inner_report(self, which: str = "yaw_rate") -> dict:
        if which == "turn" and self.turn_error:
            return {"design": self.ideal["inner_bandwidth"], "omega_r": self.ndi.omega_r,
                    "bandwidth": math.nan, "relative_error": math.nan, "dc_gain": math.nan, "poles": [],
                    "dominant_pole": [math.nan, 0.0], "time_constant": math.nan, "order": 0, "stable": False,
                    "ok": False, "error": self.turn_error, "r_cmd": self._turn_r()}
        G = self.inner_tf(which)
        bw = bandwidth(G)
        design = self.ideal["inner_bandwidth"]
        w = modal_weights(G)
        dom = w[0][0] if w else complex("nan")
        op = self.ops[which]
        err = bw / design - 1.0
        out = {"design": design, "omega_r": self.ndi.omega_r,
               "design_definition": "control.bandwidth (-3 dB) of the ideal omega_r/(s+omega_r)",
               "bandwidth": bw, "relative_error": err, "dc_gain": dcgain(G),
               "poles": [_c(p) for p, _ in sorted(w, key=lambda q: -q[0].real)],
               "pole_weights": [float(x) for _, x in sorted(w, key=lambda q: -q[0].real)],
               "dominant_pole": _c(dom), "time_constant": float(-1.0 / dom.real) if dom.real < 0 else math.inf,
               "order": int(G.nstates), "stable": is_stable(G),
               "ok": bool(is_stable(G) and abs(err) <= self.config.tolerance),
               "delta_a": op.delta_a}
        if which == "turn":
            x = op.x_op
            out["r_cmd"] = float(op.u_op[0])
            out["r_p"] = float(x[self.idx["r_p"]])
            out["alpha_p_deg"] = self._alpha_deg(self.turn)
        return out

    def outer_report(self) -> dict:
        L = self.outer_open_tf()
        T = self.outer_closed_tf()
        m = margins(L)
        design = self.ideal["crossover"]
        err = m["crossover"] / design - 1.0
        w = modal_weights(T)
        poles = sorted((p for p, _ in w), key=lambda z: (-z.real, z.imag))
        ok = bool(is_stable(T) and abs(err) <= self.config.tolerance)
        return {"design": design, "omega_psi": self.ndi.omega_psi,
                "design_definition": "gain crossover of the ideal cascade omega_r omega_psi/(s (s+omega_r))",
                "bandwidth": m["crossover"], "crossover": m["crossover"], "relative_error": err,
                "crossover_over_omega_psi": m["crossover"] / self.ndi.omega_psi,
                "phase_margin_deg": m["phase_margin_deg"], "gain_margin": m["gain_margin"],
                "design_phase_margin_deg": self.ideal["phase_margin_deg"],
                "poles": [_c(p) for p in poles],
                "design_poles": [_c(p) for p in self.ideal["closed_poles"]],
                "closed_loop_bandwidth": bandwidth(T), "design_closed_loop_bandwidth": self.ideal["closed_bandwidth"],
                "closed_loop_dc_gain": dcgain(T), "order": int(T.nstates), "stable": is_stable(T), "ok": ok}

    def zero_dynamics(self, which: str = "yaw_rate") -> dict:
        """All closed-loop modes, split into the loop's own pole(s), the structural neutral
        modes and the rest (the zero dynamics of r_p under NDI)."""
        if which == "turn" and self.turn_error:
            return {"modes": [], "stable": False, "max_real": math.nan, "loop_poles": [],
                    "structural": {"count": 0, "states": [], "eigenvalues": []}, "error": self.turn_error}
        A = np.asarray(self.ops[which].closed.A)
        lam = np.linalg.eigvals(A)
        neutral = np.abs(lam) < STRUCTURAL_TOL
        rest = list(lam[~neutral])
        loop_poles = [p for p, _ in modal_weights(self.inner_tf(which))]
        own = []
        for p in loop_poles:
            if rest:
                j = int(np.argmin([abs(q - p) for q in rest]))
                own.append(rest.pop(j))
        # names of the neutral modes: the state directions spanning the null space
        names = _neutral_names(A, names=tuple(self.states) + (OBSERVER_STATE,))
        rest = sorted(rest, key=lambda z: (-z.real, abs(z.imag)))
        # no mode outside the loop's own poles (all of them observable from r_p): nothing to
        # check, neither a pass nor a failure (the loop's poles are the inner check's)
        return {"modes": [_c(z) for z in rest], "stable": bool(all(z.real < 0 for z in rest)) if rest else None,
                "max_real": float(max(z.real for z in rest)) if rest else None,
                "loop_poles": [_c(z) for z in own],
                "structural": {"count": int(np.sum(neutral)), "states": names,
                               "eigenvalues": [_c(z) for z in lam[neutral]]}}

    # -- sampled data
    def sampled(self, h: float, coupling: str = "gauss-seidel") -> dict:
        """Bandwidth of r_cmd -> r_p and crossover of e_psi -> psi_p with the controller
        sampled at h (ZOH; Jacobi: one step of delay)."""
        Gi = minimal(self.sampled_loop("yaw_rate", h, coupling, "r_p"), self.minimal_tol)
        L = minimal(self.sampled_loop("heading_error", h, coupling, "psi_p"), self.minimal_tol)
        stable_i = is_stable(Gi)
        bw = bandwidth(Gi) if stable_i else math.nan
        dc = dcgain(Gi) if stable_i else math.nan
        m = margins(L)
        T = minimal(self.sampled_closed_outer(h, coupling), self.minimal_tol)
        stable_o = is_stable(T)
        ok = bool(stable_i and stable_o
                  and abs(bw / self.ideal["inner_bandwidth"] - 1.0) <= self.config.tolerance
                  and abs(m["crossover"] / self.ideal["crossover"] - 1.0) <= self.config.tolerance)
        return {"h": h, "coupling": coupling, "inner_bandwidth": bw, "inner_dc_gain": dc,
                "outer_crossover": m["crossover"],
                "outer_phase_margin_deg": m["phase_margin_deg"], "inner_stable": stable_i,
                "outer_stable": stable_o, "ok": ok}

    def sampled_dominant_poles(self, h: float, coupling: str = "gauss-seidel") -> dict:
        """The dominant poles (continuous equivalents, `dominant_poles`) of the sampled inner
        loop r_cmd -> r_p and the sampled closed outer loop psi_cmd -> psi_p."""
        gi = minimal(self.sampled_loop("yaw_rate", h, coupling, "r_p"), self.minimal_tol)
        go = minimal(self.sampled_closed_outer(h, coupling), self.minimal_tol)
        out = {"inner": dominant_poles(sampled_poles(gi)), "outer": dominant_poles(sampled_poles(go))}
        if "turn" in self.ops:
            gt = minimal(self.sampled_loop("yaw_rate", h, coupling, "r_p", op="turn"), self.minimal_tol)
            out["inner_turn"] = dominant_poles(sampled_poles(gt))
        return out

    def sampled_turn_bandwidth(self, h: float, coupling: str = "gauss-seidel") -> float:
        """The -3 dB bandwidth of the sampled inner loop at the steady turn."""
        return bandwidth(minimal(self.sampled_loop("yaw_rate", h, coupling, "r_p", op="turn"), self.minimal_tol))

    def sampled_loop(self, mode: str, h: float, coupling: str, output: str, op: str | None = None):
        """The discretised loop: command -> output, as a discrete state-space system. The
        plant is discretised exactly (ZOH); the controller is its own sampled form
        (`discrete_controller`), observer state included. op: the operating point (default
        the mode's own; "turn": the steady turn, with mode 'yaw_rate')."""
        import control
        op = self.ops[op or mode]
        cfg = self.config
        A, B = np.asarray(op.plant.A), np.asarray(op.plant.B)
        nx = len(self.states)
        Kx, Ks, Kc, Sx, Ss, Sc = discrete_controller(self.ctrl, mode, op.x_op[:nx], float(op.u_op[0]),
                                                     op.delta_a, h, cfg.delta_s, cfg.rho, measure=self.measure)
        keep = _structural_keep(A, B, np.vstack([Kx, Sx]), self.idx[output])
        A, B, Kx, Sx = A[np.ix_(keep, keep)], B[keep], Kx[:, keep], Sx[:, keep]
        n, m = len(keep), Ss.shape[0]
        d = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, 1))), h, method="zoh")
        Ad, Bd = np.asarray(d.A), np.asarray(d.B)
        c = np.zeros((1, n))
        c[0, keep.index(self.idx[output])] = 1.0
        if coupling == "gauss-seidel":
            # state [x_k; s_(k-1)]: the command computed from x_k acts over [t_k, t_k+1]
            Acl = np.block([[Ad + Bd @ Kx, Bd @ Ks], [Sx, Ss]])
            Bcl = np.vstack([Bd @ Kc, Sc])
            return control.ss(Acl, Bcl, np.hstack([c, np.zeros((1, m))]), np.zeros((1, 1)), dt=h)
        if coupling == "jacobi":
            # state [x_k; s_(k-1); u_k]: the plant flies the previous step's command
            Acl = np.block([[Ad, np.zeros((n, m)), Bd], [Sx, Ss, np.zeros((m, 1))],
                            [Kx, Ks, np.zeros((1, 1))]])
            Bcl = np.vstack([np.zeros((n, 1)), Sc, Kc])
            return control.ss(Acl, Bcl, np.hstack([c, np.zeros((1, m + 1))]), np.zeros((1, 1)), dt=h)
        raise ModelInputError(f"coupling = {coupling!r}; expected 'gauss-seidel' or 'jacobi'")

    def sampled_closed_outer(self, h: float, coupling: str):
        """psi_cmd -> psi_p with the heading loop closed, sampled."""
        return self.sampled_loop("heading", h, coupling, "psi_p")

    def largest_h(self, coupling: str, h_max: float | None = None) -> dict:
        """Largest communication step up to which the sampled loop passes, every smaller step
        included: the inner bandwidth and the outer crossover within the tolerance of
        design and both loops stable (`first_failure`: scan up from 1 ms, bisect the first
        failing step). Where a curve is not monotonic in h, a later step may pass again;
        it does not count. h_max: the end of the scan (default the class's `h_max`)."""
        h_max = self.h_max if h_max is None else float(h_max)
        lo, hi = first_failure(lambda h: self.sampled(h, coupling)["ok"], H_SCAN_MIN, h_max)
        if hi is None:
            return {"h": float(h_max), "first_failure": None, "limited_by": f"no failure up to {h_max:g} s",
                    "at_limit": self.sampled(float(h_max), coupling)}
        if lo is None:
            return {"h": 0.0, "first_failure": hi, "limited_by": f"fails at {1e3 * H_SCAN_MIN:g} ms already"}
        r = self.sampled(hi, coupling)
        why = []
        if not (r["inner_stable"] and r["outer_stable"]):
            why.append("stability")
        if not abs(r["inner_bandwidth"] / self.ideal["inner_bandwidth"] - 1.0) <= self.config.tolerance:
            why.append("inner bandwidth")
        if not abs(r["outer_crossover"] / self.ideal["crossover"] - 1.0) <= self.config.tolerance:
            why.append("outer crossover")
        return {"h": lo, "first_failure": hi, "limited_by": " and ".join(why) or "?",
                "at_limit": self.sampled(lo, coupling)}

    # -- the whole report
    def report(self, sampled: bool = True) -> dict:
        inner = self.inner_report("yaw_rate")
        turn = self.inner_report("turn")
        outer = self.outer_report()
        zd = self.zero_dynamics("yaw_rate")
        zd_turn = self.zero_dynamics("turn")
        doc = {
            "vehicle": self.vehicle.name, "kind": self.kind, "omega_r": self.ndi.omega_r,
            "omega_psi": self.ndi.omega_psi, "omega_d": self.ndi.omega_d,
            "tolerance": self.config.tolerance, "mismatch": self.factor,
            "control_name": self.control_name, "mismatch_label": self.mismatch_label,
            "operating_points": self._operating_points_doc(),
            "inner": inner, "inner_turn": turn, "outer": outer,
            "zero_dynamics": zd, "zero_dynamics_turn": zd_turn,
        }
        if sampled:
            rows = []
            for h in self.config.h_list:
                gs = self.sampled(float(h), "gauss-seidel")
                jc = self.sampled(float(h), "jacobi")
                keys = ("inner_bandwidth", "inner_dc_gain", "outer_crossover", "outer_phase_margin_deg", "ok")
                rows.append({"h": gs["h"], "coupling": "gauss-seidel", **{k: gs[k] for k in keys},
                             "jacobi": {k: jc[k] for k in keys}})
            doc["sampled"] = rows
            doc["sampled_largest_h"] = {c: self.largest_h(c) for c in ("gauss-seidel", "jacobi")}
        doc["checks"] = {"inner": inner["ok"], "inner_turn": turn["ok"], "outer": outer["ok"],
                         "zero_dynamics": combine_checks(zd["stable"], zd_turn["stable"])}
        doc["ok"] = not any(v is False for v in doc["checks"].values())
        return doc


def combine_checks(*results):
    """One verdict of several: False if any fails, True if at least one passes and none
    fails, None if none applies (None: nothing to check)."""
    if any(r is False for r in results):
        return False
    return True if any(r is True for r in results) else None


def _structural_keep(A, B, K, out: int, rel: float = 1e-10) -> list:
    """Indices of the plant states that matter for a loop: states nothing depends on (zero
    column in A and in the controller gain K: the position of C, and the heading when only
    the yaw rate is fed back) and states nothing drives (zero row in A and B: the payload's
    spin rate r_b about its link) are dropped, repeatedly, except the output. Their
    eigenvalues are exactly zero and would sit at z = 1 after sampling."""
    keep = list(range(A.shape[0]))
    tol = rel * max(1.0, float(np.max(np.abs(A))))
    changed = True
    while changed:
        changed = False
        for i in list(keep):
            if i == out:
                continue
            others = [j for j in keep if j != i]
            col = np.max(np.abs(A[others, i])) if others else 0.0
            row = max(np.max(np.abs(A[i, others])) if others else 0.0, float(np.max(np.abs(B[i]))))
            if (col <= tol and float(np.max(np.abs(K[:, i]))) <= tol) or row <= tol:
                keep.remove(i)
                changed = True
    return keep


def _neutral_names(A, tol=STRUCTURAL_TOL, names=HF_STATES + (OBSERVER_STATE,)) -> list:
    """The states spanning the generalised null space of A (null(A^2): the payload spin is
    a Jordan pair), k = the number of eigenvalues below tol, named by a column-pivoted QR
    of its basis."""
    from scipy.linalg import qr
    n = A.shape[0]
    k = int(np.sum(np.abs(np.linalg.eigvals(A)) < tol))
    if k == 0:
        return []
    _, _, Vt = np.linalg.svd(A @ A)
    basis = Vt[n - k:].T
    _, _, piv = qr(basis.T, pivoting=True)
    return [names[i] for i in sorted(piv[:k])]


def analysis_for(config: LinearConfig | None = None, factor: float | None = None) -> Analysis:
    """The analysis of the configured plant: `Analysis` for a parafoil,
    `linear_parawing.ParawingAnalysis` for a parawing."""
    cfg = config if config is not None else LinearConfig()
    if cfg.kind() == "parawing":
        from .linear_parawing import ParawingAnalysis
        return ParawingAnalysis(cfg, factor=factor)
    return Analysis(cfg, factor=factor)


def analyse(config: LinearConfig | None = None, robustness: bool = True) -> dict:
    """The full report: the configured loop, plus (when no mismatch is configured) the
    robustness runs with the onboard Cn_da and Cl_da scaled by each factor."""
    cfg = config if config is not None else LinearConfig()
    a = analysis_for(cfg)
    doc = a.report()
    if robustness and cfg.mismatch is None:
        rob = []
        for f in cfg.robustness_factors:
            b = analysis_for(cfg, factor=f)
            r = b.report(sampled=False)
            # the sampled loop cannot meet a tolerance the continuous one already misses
            lh = ({c: b.largest_h(c)["h"] for c in ("gauss-seidel", "jacobi")}
                  if r["inner"]["ok"] and r["outer"]["ok"] else {"gauss-seidel": None, "jacobi": None})
            rob.append({"factor": f, "inner": r["inner"], "inner_turn": r["inner_turn"], "outer": r["outer"],
                        "zero_dynamics_stable": r["checks"]["zero_dynamics"], "sampled_largest_h": lh,
                        "ok": r["ok"]})
        doc["robustness"] = rob
    doc["_analysis"] = a
    return doc


# ----- step responses (for comparison with simulations) ------------------------------------

def predicted_step(analysis: Analysis, loop: str, t, h: float | None = None, coupling: str = "gauss-seidel"):
    """Linear response of r_p (loop 'inner') or psi_p (loop 'outer') to a unit step of the
    command at t = 0, at times t (continuous, or the sampled loop at step h)."""
    import control
    if h is None:
        G = analysis.inner_tf() if loop == "inner" else analysis.outer_closed_tf()
        _, y = control.step_response(G, T=np.asarray(t))
        return np.asarray(y).ravel()
    mode, out = ("yaw_rate", "r_p") if loop == "inner" else ("heading", "psi_p")
    G = analysis.sampled_loop(mode, h, coupling, out)
    n = int(round(float(np.max(t)) / h)) + 1
    _, y = control.step_response(G, T=np.arange(n) * h)
    return np.asarray(y).ravel()


def time_to_fraction(t, y, fraction: float = 1.0 - math.exp(-1.0), final: float | None = None) -> float:
    """First time y reaches `fraction` of its final value (linear interpolation between
    samples): for a first-order lag with fraction 1 - 1/e, its time constant."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    yf = y[-1] if final is None else final
    target = fraction * yf
    s = np.sign(yf) if yf != 0 else 1.0
    idx = np.nonzero(s * y >= s * target)[0]
    if idx.size == 0:
        return math.inf
    j = int(idx[0])
    if j == 0:
        return float(t[0])
    return float(t[j - 1] + (target - y[j - 1]) * (t[j] - t[j - 1]) / (y[j] - y[j - 1]))


# ----- report text and plots -----------------------------------------------------------------

def _fmt_poles(poles, n=6) -> str:
    s = ", ".join(f"{re:.3f}{im:+.3f}j" if abs(im) > 1e-9 else f"{re:.3f}" for re, im in poles[:n])
    return s + (f", ... ({len(poles)} in all)" if len(poles) > n else "")


def report_text(doc: dict) -> str:
    tol = 100 * doc["tolerance"]
    i, t, o, z = doc["inner"], doc["inner_turn"], doc["outer"], doc["zero_dynamics"]
    op = doc["operating_points"]
    yes = lambda ok: "PASS" if ok else "FAIL"   # noqa: E731
    label = doc.get("mismatch_label", "Cn_da and Cl_da")
    cname = doc.get("control_name", "delta_a")
    mm = (f"onboard model mismatched: {label} x {doc['mismatch']:g}" if doc["mismatch"] not in (None, 1.0)
          else "onboard model = plant")
    L = [f"Linear analysis of the NDI loop, {doc['vehicle']}, omega_r = {doc['omega_r']:g}, "
         f"omega_psi = {doc['omega_psi']:g} rad/s, "
         + (f"disturbance observer omega_d = {doc['omega_d']:g} rad/s" if doc["omega_d"] > 0
            else "no disturbance observer (the seed's law)") + f" ({mm})",
         f"  operating points: straight glide alpha_p {op['glide']['alpha_p_deg']:.2f} deg, "
         f"{op['glide']['airspeed']:.2f} m/s; steady turn r_cmd {op['turn']['r_cmd_deg_s']:.3f} deg/s "
         + (f"({cname} {op['turn']['delta_a']:.4f}, r_p {op['turn']['r_p_deg_s']:.3f} deg/s)"
            if "error" not in op["turn"] else "(none: see below)"),
         "",
         f"  inner loop r_cmd -> r_p (glide)   [{yes(i['ok'])}]" + ("" if i["stable"] else "  UNSTABLE"),
         f"    -3 dB bandwidth {i['bandwidth']:.3f} rad/s vs design {i['design']:.3f} "
         f"(ideal omega_r/(s+omega_r)): {100 * i['relative_error']:+.1f} % (tolerance {tol:g} %)",
         f"    DC gain {i['dc_gain']:.4f}; dominant pole {i['dominant_pole'][0]:.3f} (time constant "
         f"{i['time_constant']:.4f} s); minimal order {i['order']}; poles {_fmt_poles(i['poles'])}",
         f"  inner loop in the steady turn     [{yes(t['ok'])}]",
         (f"    bandwidth {t['bandwidth']:.3f} rad/s ({100 * t['relative_error']:+.1f} %), DC gain {t['dc_gain']:.4f}, "
          f"dominant pole {t['dominant_pole'][0]:.3f}, order {t['order']}" if not t.get("error")
          else f"    {t['error']}"),
         f"  outer loop, broken at the heading error (inner closed)   [{yes(o['ok'])}]",
         f"    gain crossover {o['crossover']:.3f} rad/s vs design {o['design']:.3f} (ideal cascade; "
         f"omega_psi = {o['omega_psi']:g}): {100 * o['relative_error']:+.1f} %",
         f"    phase margin {o['phase_margin_deg']:.1f} deg (ideal {o['design_phase_margin_deg']:.1f}); "
         f"crossover / omega_psi = {o['crossover_over_omega_psi']:.3f}",
         f"    closed loop psi_cmd -> psi_p: poles {_fmt_poles(o['poles'])} (ideal "
         f"{_fmt_poles(o['design_poles'])}), -3 dB bandwidth {o['closed_loop_bandwidth']:.3f} rad/s "
         f"(ideal {o['design_closed_loop_bandwidth']:.3f}), DC gain {o['closed_loop_dc_gain']:.4f}",
         _zero_dynamics_text(z),
         f"    structural neutral modes: {z['structural']['count']} zero eigenvalues "
         f"({', '.join(z['structural']['states'])}: {_neutral_meaning(z['structural']['states'])})",
         _zero_dynamics_text(doc["zero_dynamics_turn"], turn=True)]
    if "reel" in doc:
        from .linear_parawing import reel_text
        L += reel_text(doc)
    if "sampled" in doc:
        L += ["", "  sampled-data loop (controller at the communication step h, zero-order hold)",
              "       h [s] | Gauss-Seidel: inner bw  crossover   PM   ok | Jacobi: inner bw  crossover   PM   ok"]
        for r in doc["sampled"]:
            j = r["jacobi"]
            L.append(f"    {r['h']:8.4f} | {r['inner_bandwidth']:16.3f} {r['outer_crossover']:10.3f} "
                     f"{r['outer_phase_margin_deg']:5.1f}  {'y' if r['ok'] else 'n'}  | {j['inner_bandwidth']:10.3f} "
                     f"{j['outer_crossover']:10.3f} {j['outer_phase_margin_deg']:5.1f}  {'y' if j['ok'] else 'n'}")
        for c, v in doc["sampled_largest_h"].items():
            L.append(f"    largest h within {tol:g} % of design, {c}: " + (
                f"{v['h']:.4f} s (every smaller h passes, scanning up from {1e3 * H_SCAN_MIN:g} ms; "
                f"just above it fails: {v['limited_by']})"
                if v.get("first_failure") is not None and v["h"] > 0 else f"{v['h']:.4f} s ({v['limited_by']})"))
    for r in doc.get("robustness", []):
        ri, ro, rt = r["inner"], r["outer"], r["inner_turn"]
        unst = [p for p in ri["poles"] if p[0] >= 0]
        lh = r["sampled_largest_h"]
        L += [f"  robustness, onboard {label} x {r['factor']:g}   [{yes(r['ok'])}]",
              f"    inner (glide): {'UNSTABLE, poles ' + _fmt_poles(unst) + ', ' if unst else ''}-3 dB bandwidth "
              f"{ri['bandwidth']:.3f} rad/s ({100 * ri['relative_error']:+.1f} %), DC gain {ri['dc_gain']:.4f}, "
              f"poles {_fmt_poles(ri['poles'])}",
              "    inner (turn): " + (f"DC gain {rt['dc_gain']:.4f}, bandwidth {rt['bandwidth']:.3f} rad/s"
                                     if not rt.get("error") else rt["error"]),
              f"    outer: crossover {ro['crossover']:.3f} rad/s ({100 * ro['relative_error']:+.1f} %), phase margin "
              f"{ro['phase_margin_deg']:.1f} deg, closed-loop poles {_fmt_poles(ro['poles'], 4)}",
              "    largest h: " + (f"Gauss-Seidel {lh['gauss-seidel']:.4f} s, Jacobi {lh['jacobi']:.4f} s"
                                  if lh["gauss-seidel"] is not None else "none (the continuous loop already fails)")]
    L.append("")
    L.append("  checks: " + ", ".join(f"{k} {yes(v) if v is not None else 'n/a (no such mode)'}"
                                      for k, v in doc["checks"].items()))
    rob = doc.get("robustness", [])
    failed = sum(1 for r in rob if not r["ok"])
    L.append(f"  exit status {0 if doc['ok'] else 1}: set by these {len(doc['checks'])} design checks alone"
             + (f"; the robustness runs are reported, not checked ({failed} of {len(rob)} fail; "
                f"--mismatch FACTOR checks a mismatched loop)" if rob else ""))
    return "\n".join(L)


def _neutral_meaning(states) -> str:
    """What the named neutral states are: the position of C, the heading, the payload's spin."""
    parts = [text for names, text in ((("x_n", "y_e", "h"), "position of C"), (("psi_p",), "heading"),
                                      (("dpsi", "r_b"), "payload spin about its link (free joint)"))
             if any(n in states for n in names)]
    return ", ".join(parts) or "none"


def _zero_dynamics_text(z: dict, turn: bool = False) -> str:
    """The zero-dynamics lines of the report; an empty set of modes is no check at all."""
    n_loop = len(z.get("loop_poles", []))
    if turn:
        if z.get("error"):
            return "    in the steady turn: no operating point"
        if not z["modes"]:
            return (f"    in the steady turn: no zero-dynamics mode (every mode but the structural ones is one "
                    f"of the {n_loop} poles of r_cmd -> r_p, checked with the inner loop)")
        return (f"    in the steady turn: {len(z['modes'])} modes, max real part {z['max_real']:.4f} 1/s "
                f"[{'PASS' if z['stable'] else 'FAIL'}]")
    if not z["modes"]:
        return (f"  zero dynamics under NDI (glide): no such mode (every mode but the structural ones is one "
                f"of the {n_loop} poles of r_cmd -> r_p, checked with the inner loop)")
    return (f"  zero dynamics under NDI (glide)   [{'PASS' if z['stable'] else 'FAIL'}]: {len(z['modes'])} modes, "
            f"max real part {z['max_real']:.4f} 1/s\n    {_fmt_poles(z['modes'], 20)}")


def bode_figure(path: Path, title: str, systems, w, wc: float | None = None) -> Path:
    """A Bode plot of [(system, line style, label)] (continuous or discrete, the latter up to its
    Nyquist frequency) over the frequencies w [rad/s]; a grey line at -3 dB, or at 0 dB and the
    crossover wc with -180 deg for an open loop."""
    import control
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), sharex=True)
    for sys, style, lab in systems:
        if not isinstance(sys, control.StateSpace):
            sys = control.ss(sys)
        ww = w[w < math.pi / sys.dt] if sys.isdtime(strict=True) else w
        g = freq_response(sys, ww)
        a1.semilogx(ww, 20 * np.log10(np.abs(g)), style, label=lab)
        a2.semilogx(ww, np.degrees(np.unwrap(np.angle(g))), style, label=lab)
    a1.axhline(-3.0 if wc is None else 0.0, color="grey", lw=0.8)
    if wc is not None and math.isfinite(wc):
        a1.axvline(wc, color="grey", lw=0.8)
        a2.axhline(-180.0, color="grey", lw=0.8)
    a1.set_ylabel("magnitude [dB]")
    a2.set_ylabel("phase [deg]")
    a2.set_xlabel("frequency [rad/s]")
    a1.set_title(title)
    a1.grid(True, which="both", alpha=0.3)
    a2.grid(True, which="both", alpha=0.3)
    a1.legend(fontsize=8)
    return save_figure(fig, path)


def plot(analysis: Analysis, doc: dict, out_dir: Path, h: float = 0.01) -> list:
    """Bode plots (inner closed loop, outer open and closed loop) and step responses, each
    with the ideal cascade dashed and the sampled loop at step h."""
    import control
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    ideal = analysis.ideal
    w_r = analysis.ndi.omega_r
    w = np.geomspace(0.01 * w_r, 20.0 * w_r, 600)        # 0.05 to 100 rad/s for omega_r = 5

    files = []
    cases = [("inner_bode.png", "inner loop r_cmd -> r_p", analysis.inner_tf(), ideal["inner"],
              analysis.sampled_loop("yaw_rate", h, "gauss-seidel", "r_p"),
              analysis.sampled_loop("yaw_rate", h, "jacobi", "r_p"), None),
             ("outer_open_bode.png", "outer loop broken at the heading error, e_psi -> psi_p",
              analysis.outer_open_tf(), ideal["L"],
              analysis.sampled_loop("heading_error", h, "gauss-seidel", "psi_p"),
              analysis.sampled_loop("heading_error", h, "jacobi", "psi_p"), doc["outer"]["crossover"]),
             ("outer_closed_bode.png", "outer loop closed, psi_cmd -> psi_p", analysis.outer_closed_tf(), ideal["T"],
              analysis.sampled_loop("heading", h, "gauss-seidel", "psi_p"),
              analysis.sampled_loop("heading", h, "jacobi", "psi_p"), None)]
    for fname, title, G, Gi, Gs, Gj, wc in cases:
        files.append(bode_figure(out_dir / fname, title, ((G, "-", analysis.plant_label), (Gi, "k--", "ideal cascade"),
                                                          (Gs, ":", f"sampled, Gauss-Seidel, h = {h:g} s"),
                                                          (Gj, "-.", f"sampled, Jacobi, h = {h:g} s")), w, wc))
    # step responses
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for ax, loop, Gi, tmax, lab in ((axes[0], "inner", ideal["inner"], 10.0 / w_r, "r_p / r_cmd"),
                                    (axes[1], "outer", ideal["T"], 25.0 / w_r, "psi_p / psi_cmd")):
        T = np.linspace(0.0, tmax, 1001)
        ax.plot(T, predicted_step(analysis, loop, T), label=analysis.plant_label)
        _, yi = control.step_response(Gi, T=T)
        ax.plot(T, np.asarray(yi).ravel(), "k--", label="ideal cascade")
        for coupling, st in (("gauss-seidel", "o"), ("jacobi", "x")):
            y = predicted_step(analysis, loop, T, h=h, coupling=coupling)
            ax.step(np.arange(len(y)) * h, y, where="post", lw=0.8, label=f"sampled, {coupling}, h = {h:g} s")
        ax.set_xlabel("time [s]")
        ax.set_ylabel(lab)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title("inner loop step")
    axes[1].set_title("outer loop step")
    files.append(save_figure(fig, out_dir / "steps.png"))
    return files


# ----- command line ------------------------------------------------------------------------

def _jsonable(o):
    if isinstance(o, dict):
        return {k: _jsonable(v) for k, v in o.items() if not k.startswith("_")}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, (np.floating, float)):
        v = float(o)
        return v if math.isfinite(v) else None      # JSON has no inf/nan: an infinite margin is null
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, np.bool_):
        return bool(o)
    return o


def _cmd_linear(args) -> int:
    if args.fmus is not None:
        from .fmu_linear import cmd_fmu_linear
        return cmd_fmu_linear(args)
    for opt, val in (("--system", args.system), ("--method", args.method if args.method != "auto" else None),
                     ("--turn-rate", args.turn_rate)):
        if val is not None:
            raise ModelInputError(f"{opt} = {val}: only with --fmus DIR (the analysis of the FMUs)")
    from ..models.controller import onboard_model
    from .cli import _trim_vehicle
    kind, vehicle = _trim_vehicle(args.vehicle) if args.vehicle else ("parafoil", default_vehicle())
    if args.mismatch is not None and not (0.05 <= args.mismatch <= 20.0):
        raise ModelInputError(f"--mismatch = {args.mismatch}: expected a factor in [0.05, 20]")
    if kind == "parawing" and args.delta_s != 0.0:
        raise ModelInputError(f"--delta-s = {args.delta_s:g}: the parawing has no symmetric brake")
    if args.delta_a is not None:
        from ..models.dynamics import DELTA_A_MAX
        top = vehicle.delta_L_max if kind == "parawing" else DELTA_A_MAX
        name = "Delta_L/l_k" if kind == "parawing" else "delta_a"
        if not (0.0 < abs(args.delta_a) <= top):
            raise ModelInputError(f"--delta-a = {args.delta_a:g}: the steady turn's {name} must be non-zero and "
                                  f"within the travel [-{top:g}, {top:g}]")
    # gains not given: the onboard vehicle's design (the seed's 5 and 2 rad/s for a parafoil)
    gains = {k: v for k, v in (("omega_r", args.omega_r), ("omega_psi", args.omega_psi)) if v is not None}
    ndi = onboard_model(vehicle).design_config(omega_d=args.omega_d, **gains)
    cfg = LinearConfig(vehicle=vehicle, ndi=ndi, mismatch=args.mismatch, rho=args.rho, delta_s=args.delta_s,
                       turn_delta_a=args.delta_a, h_list=tuple(args.h) if args.h else DEFAULT_H)
    doc = analyse(cfg, robustness=not args.no_robustness)
    h = args.h[0] if args.h and len(args.h) == 1 else 0.01
    return write_results(doc, args, report_text, lambda out: plot(doc["_analysis"], doc, out, h=h))


def write_results(doc: dict, args, text, plots) -> int:
    """An analysis' output: OUT/linear.json, the plots (`plots(out)` -> their files) unless
    --no-plots, the report (`text(doc)`) or the JSON on stdout; the exit status of its checks."""
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    files = [] if args.no_plots else plots(out)
    clean = _jsonable(doc)
    (out / "linear.json").write_text(json.dumps(clean, indent=2))
    if args.json:
        print(json.dumps(clean, indent=2))
    else:
        print(text(doc))
        print(f"results: {out / 'linear.json'}" + "".join(f", {f}" for f in files))
    return 0 if doc["ok"] else 1


def add_linear_subcommand(subparsers) -> None:
    p = subparsers.add_parser(
        "linear", help="linear analysis of the NDI loops: bandwidths, margins, zero dynamics, sampling",
        description="Linearise the 9-DOF parafoil plant (or the 6-DOF parawing, --vehicle parawing) with "
                    "the NDI controller (python-control) at the trimmed straight glide and a steady turn; report the inner-loop bandwidth, the outer-loop "
                    "crossover and phase margin, the closed-loop poles and the zero dynamics, the same "
                    "figures with the controller sampled at communication steps h (Gauss-Seidel and "
                    "Jacobi coupling) with the largest h within 10 % of design, and the effect of an "
                    "onboard-model mismatch. Writes DIR/linear.json and Bode and step plots. Exit "
                    "status 1 when a design check (inner, inner in the turn, outer, zero dynamics) of "
                    "the loop analysed fails (a parawing adds a fifth: the line rate its inner loop "
                    "demands within the reel's); the robustness runs are reported, not checked (use "
                    "--mismatch to check a mismatched loop).")
    p.add_argument("--h", type=positive_float, nargs="+", default=None, metavar="H",
                   help="communication steps to tabulate in s (default "
                        + " ".join(f"{h:g}" for h in DEFAULT_H) + ")")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the report")
    p.add_argument("--out", default="out-linear", metavar="DIR", help="output folder (default ./out-linear)")
    p.add_argument("--mismatch", type=positive_float, default=None, metavar="FACTOR",
                   help="analyse with the controller's onboard Cn_da and Cl_da (a parawing's Cn_dL and Cl_dL) "
                        "scaled by FACTOR (e.g. 0.8); the checks then apply to the mismatched loop")
    p.add_argument("--omega-r", type=positive_float, default=None, metavar="RAD_S",
                   help="inner-loop gain (default: the vehicle's design: 5 for a parafoil, reel rate / "
                        "delta_L_max for a parawing)")
    p.add_argument("--omega-psi", type=positive_float, default=None, metavar="RAD_S",
                   help="outer-loop gain (default: the vehicle's design: 2 for a parafoil, 0.4 omega_r of the "
                        "design for a parawing)")
    p.add_argument("--delta-a", type=finite_float, default=None, metavar="X",
                   help="control of the steady turn analysed: delta_a of a parafoil (default 0.05), "
                        "Delta_L/l_k of a parawing (default half its travel)")
    p.add_argument("--omega-d", type=float, default=NDIConfig.omega_d, metavar="RAD_S",
                   help=f"disturbance-observer bandwidth (default {NDIConfig.omega_d:g}; 0: the seed's law)")
    p.add_argument("--delta-s", type=float, default=0.0, metavar="X", help="symmetric brake (default 0)")
    p.add_argument("--rho", type=positive_float, default=1.225, metavar="KG_M3", help="air density (default 1.225)")
    p.add_argument("--vehicle", default=None, metavar="FILE",
                   help="vehicle file (TOML), a parafoil's or a parawing's, or parawing (= parawing40) / "
                        "parawing7; default the built-in parafoil")
    p.add_argument("--no-robustness", action="store_true",
                   help="skip the robustness runs (onboard lateral control derivatives x 0.8 and x 1.2)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--fmus", default=None, metavar="DIR",
                   help="analyse the co-simulated FMUs of DIR instead of the Python models: identified through FMI "
                        "(snapshots and pulses, or step responses where an FMU cannot save its state) as the "
                        "sampled-data system at the communication step --h (default 0.01 s), around the trimmed "
                        "glide and a steady turn; --omega-r/--omega-psi are then the design checked against "
                        "(default 5 and 2)")
    p.add_argument("--system", default=None, metavar="FILE",
                   help="with --fmus: the system file wiring them (default the built-in default system), e.g. a "
                        "user's controller FMU as DIR/NDIController.fmu in the controller's place")
    p.add_argument("--method", default="auto", choices=("auto", "snapshot", "steps"),
                   help="with --fmus: identification from FMU-state snapshots (auto: where every FMU can save and "
                        "restore its state) or from step responses in one run")
    p.add_argument("--turn-rate", type=finite_float, default=None, metavar="DEG_S",
                   help="with --fmus: the steady turn's r_cmd (default: the yaw rate the plant settles to with "
                        "delta_a = --delta-a, default 0.05, held in the controller's open-loop mode)")
    p.set_defaults(func=_cmd_linear)
