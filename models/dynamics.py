"""9-DOF parafoil-payload dynamics (seed: Prakash & Ananthkrishnan, section II, eq. 1-20).

Two rigid bodies, the canopy (with its enclosed air) and the payload, joined at the
confluence point C by massless rigid links; both rotate freely about C. The 18 states
are the position of C, both bodies' Euler angles and body rates and the inertial
velocity of C (``STATE_NAMES``). Each evaluation assembles the coupled 12x12 linear
system of eq. 4,

    A(x, rho) [omega_b_dot, omega_p_dot, V_c_dot, F_c] = B(x, u),

and solves it for both angular accelerations, C's acceleration and the joint force
F_c (the force the payload exerts on the canopy through the links, NED axes).

Rows of eq. 4 as derived here (payload axes for rows 0-2 and 6-8, canopy axes for
rows 3-5 and 9-11; S(r) is the cross-product matrix, Tb/Tp the NED->body DCMs):

    -m_b S(r_cb) w_b' + m_b Tb V_c' + Tb F_c = F_b^A + m_b g Tb e3 - m_b w_b x (w_b x r_cb)
    -M' S(r_cp) w_p' + M' Tp V_c' - Tp F_c  = F_p^A + m_s g Tp e3 - M' w_p x (w_p x r_cp)
                                              + M_F (w_p x v_rel) - w_p x (M_F v_rel)
     I_b w_b' - S(r_cb) Tb F_c             = M_b^A - w_b x I_b w_b + M_j,b
     I' w_p' + S(r_cp) Tp F_c              = M_p^A + r_pa x F_p^A - w_p x I' w_p + M_j,p

with M' = (m_s + m_air) 1 + M_F and I' = I_s + I_air + I_F (Lissaman-Brown apparent
mass M_F, apparent inertia I_F, both in canopy axes, acting with the air-relative
velocity v_rel of the canopy CG; the Munk moment v_rel x M_F v_rel is left out because
static aerodynamic data already contain that steady potential-flow moment). The
enclosed air adds inertia but no weight (it is buoyant); the wind is taken as uniform
and steady over one evaluation, so its acceleration does not enter the apparent-mass
force. The optional joint yaw spring/damper (Slegers & Costello 2003) acts about the
vertical through C: M_j = tau Tb e3 on the payload and -tau Tp e3 on the canopy, with
tau = -K (psi_b - psi_p) - C (psi_b_dot - psi_p_dot).

Aerodynamics per eq. 17 at the canopy aerodynamic centre, with the longitudinal brake
terms taken on |delta_a| (a left and a right brake of equal pull give equal drag, so
+delta_a and -delta_a mirror each other) and the lateral ones on delta_a.

The right-hand side is written once, in scalar Python, and built twice from the same
source (``_make_core``): with ``math`` for speed, and with complex arithmetic for
complex-step derivatives (exact Jacobians for trim, linearisation and the NDI).
"""

from __future__ import annotations

import bisect
import cmath
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from .errors import ModelInputError
from .vehicle import Vehicle

G0 = 9.80665

STATE_NAMES = (
    "x_n", "y_e", "h",
    "phi_p", "theta_p", "psi_p",
    "phi_b", "theta_b", "psi_b",
    "p_p", "q_p", "r_p",
    "p_b", "q_b", "r_b",
    "u_c", "v_c", "w_c",
)
STATE_UNITS = ("m",) * 3 + ("rad",) * 6 + ("rad/s",) * 6 + ("m/s",) * 3
STATE_DESCRIPTIONS = (
    "position of the joint C, north", "position of the joint C, east",
    "height of the joint C above the ground",
    "canopy roll angle", "canopy pitch angle", "canopy yaw angle (heading)",
    "payload roll angle", "payload pitch angle", "payload yaw angle",
    "canopy roll rate", "canopy pitch rate", "canopy yaw rate",
    "payload roll rate", "payload pitch rate", "payload yaw rate",
    "velocity of C, north", "velocity of C, east", "velocity of C, down",
)
INPUT_NAMES = ("delta_a", "delta_s", "wind_n", "wind_e", "wind_d", "rho")
INPUT_UNITS = ("1", "1", "m/s", "m/s", "m/s", "kg/m3")
IDX = {name: i for i, name in enumerate(STATE_NAMES)}
N_STATES = len(STATE_NAMES)

DELTA_A_MAX = 0.24      # seed: delta_a = d/c in [-0.24, 0.24]
RHO_RANGE = (0.05, 2.0)  # kg/m3: far beyond any parafoil flight, still catches unit slips

# Order of the unknowns of eq. 4.
Z_OMEGA_B = slice(0, 3)
Z_OMEGA_P = slice(3, 6)
Z_VC = slice(6, 9)
Z_FC = slice(9, 12)
Z_R_P_DOT = 5


@dataclass(frozen=True)
class ModelParams:
    """A vehicle prepared for fast evaluation (built once by `model_params`)."""

    vehicle: Vehicle
    packed: tuple
    template: np.ndarray          # constant entries of A, flat C order
    template_c: np.ndarray        # the same, complex
    var_index: np.ndarray         # flat indices of the state/density dependent entries


def model_params(vehicle: Vehicle) -> ModelParams:
    """Precompute everything about a vehicle that does not change during a flight."""
    v = vehicle
    am = v.apparent_mass_per_rho
    r_cp = v.r_cp
    r_ca = tuple(r_cp[i] + v.r_pa[i] for i in range(3))
    # enclosed air treated as a uniform box of the canopy's dimensions, per unit density
    j_air = (v.V_air / 12.0 * (v.b ** 2 + v.t ** 2), v.V_air / 12.0 * (v.c ** 2 + v.t ** 2),
             v.V_air / 12.0 * (v.b ** 2 + v.c ** 2))
    Ib = v.I_b
    Is = v.I_s
    tb = v.tables
    # one flat tuple of scalars: a single unpack gives the hot path all its locals
    packed = (
        v.m_b, v.m_s, v.V_air, *v.r_cb, *r_cp, *r_ca, *v.r_pa,
        am.A, am.B, am.C, am.IA + j_air[0], am.IB + j_air[1], am.IC + j_air[2],
        *(e for row in Ib for e in row), *(e for row in Is for e in row),
        v.S_b * v.CD_b, v.S_p, v.b, v.c, v.K_yaw, v.C_yaw,
        v.CL_da, v.CD_da, v.Cm_da, v.CY_beta, v.CY_r, v.CY_da,
        v.Cl_beta, v.Cl_p, v.Cl_r, v.Cl_da, v.Cm_q, v.Cn_beta, v.Cn_p, v.Cn_r, v.Cn_da,
        tb.alpha, tb.CL, tb.CD, tb.Cm,
    )
    A = np.zeros((12, 12))
    rb = v.r_cb
    S_cb = np.array([[0.0, -rb[2], rb[1]], [rb[2], 0.0, -rb[0]], [-rb[1], rb[0], 0.0]])
    A[0:3, 0:3] = -v.m_b * S_cb
    A[6:9, 0:3] = np.array(Ib)
    var = []
    for r0, c0 in ((0, 6), (0, 9), (3, 3), (3, 6), (3, 9), (6, 9), (9, 3), (9, 9)):
        for i in range(3):
            for j in range(3):
                var.append((r0 + i) * 12 + c0 + j)
    flat = A.ravel().copy()
    return ModelParams(vehicle=v, packed=packed, template=flat, template_c=flat.astype(complex),
                       var_index=np.array(var, dtype=np.intp))


def _atan2_complex(y, x):
    """atan2 for complex-step arguments: value from the real parts, derivative carried."""
    y, x = complex(y), complex(x)
    yr, xr = y.real, x.real
    return complex(math.atan2(yr, xr), (xr * y.imag - yr * x.imag) / (xr * xr + yr * yr))


def _abs_real(x):
    return x if x.real >= 0.0 else -x


def _solve_real(A, B):
    lu, piv, z, info = lapack.dgesv(A, B)
    if info != 0:
        raise ModelInputError("the 12x12 system of eq. 4 is singular at this state "
                              "(check the vehicle's masses and inertias)")
    return z.tolist()


def _solve_complex(A, B):
    lu, piv, z, info = lapack.zgesv(A, np.asarray(B, dtype=complex))
    if info != 0:
        raise ModelInputError("the 12x12 system of eq. 4 is singular at this state")
    return z.tolist()


def _canopy_aero(qS, hV, ua, wa, span, chord, xpa, ypa, zpa,
                 CL, CD, CY, Cl, Cm, Cn, CYv, Clv, Cmv, Cnv):
    """Canopy aerodynamic force (canopy axes) and moment about the canopy CG (eq. 17):

        F = q S [(-CD u + CL w)/V, CY, (-CD w - CL u)/V],  M = q S [b Cl, c Cm, b Cn] + r_pa x F,

    with (u, v, w) the air-relative velocity of the aerodynamic centre, qS = q S and
    hV = q S / V. The rate terms come separately as C*v = C_rate * V (see the caller).
    Linear in the coefficients, so the NDI gets the delta_a partials from the same map.
    """
    FAx = hV * (-CD * ua + CL * wa)
    FAy = qS * CY + hV * CYv
    FAz = hV * (-CD * wa - CL * ua)
    MAx = span * (qS * Cl + hV * Clv) + ypa * FAz - zpa * FAy
    MAy = chord * (qS * Cm + hV * Cmv) + zpa * FAx - xpa * FAz
    MAz = span * (qS * Cn + hV * Cnv) + xpa * FAy - ypa * FAx
    return FAx, FAy, FAz, MAx, MAy, MAz


def _make_core(sqrt, asin, atan2, sin, cos, tan, absval, solve, complex_step):
    """Build the assembly and right-hand side from one source for one number type."""

    def assemble(x, u, P: ModelParams):
        """A (12x12), B (list of 12) of eq. 4, kinematic rates, and auxiliary signals."""
        (m_b, m_s, V_air, x1, y1, z1, x2, y2, z2, xa, ya, za, xpa, ypa, zpa,
         mfa, mfb, mfc, ifa, ifb, ifc,
         Ib00, Ib01, Ib02, Ib10, Ib11, Ib12, Ib20, Ib21, Ib22,
         Is00, Is01, Is02, Is10, Is11, Is12, Is20, Is21, Is22,
         CDS_b, S_p, span, chord, K_yaw, C_yaw, CL_da, CD_da, Cm_da, CY_beta, CY_r, CY_da,
         Cl_beta, Cl_p, Cl_r, Cl_da, Cm_q, Cn_beta, Cn_p, Cn_r, Cn_da,
         t_alpha, t_CL, t_CD, t_Cm) = P.packed
        (_xn, _ye, _h, php, thp, psp, phb, thb, psb, pp, qp, rp, pb, qb, rb, uc, vc, wc) = x
        da, ds, wn, we, wd, rho = u

        # ---- direction cosines NED -> body (3-2-1 Euler) --------------------------------
        sf, cf, st, ct, ss, cs = sin(php), cos(php), sin(thp), cos(thp), sin(psp), cos(psp)
        p11, p12, p13 = ct * cs, ct * ss, -st
        p21, p22, p23 = sf * st * cs - cf * ss, sf * st * ss + cf * cs, sf * ct
        p31, p32, p33 = cf * st * cs + sf * ss, cf * st * ss - sf * cs, cf * ct
        # Euler angle rates (eq. 3)
        tmp = qp * sf + rp * cf
        php_dot = pp + tmp * st / ct
        thp_dot = qp * cf - rp * sf
        psp_dot = tmp / ct

        sf, cf, st, ct, ss, cs = sin(phb), cos(phb), sin(thb), cos(thb), sin(psb), cos(psb)
        b11, b12, b13 = ct * cs, ct * ss, -st
        b21, b22, b23 = sf * st * cs - cf * ss, sf * st * ss + cf * cs, sf * ct
        b31, b32, b33 = cf * st * cs + sf * ss, cf * st * ss - sf * cs, cf * ct
        # Euler angle rates (eq. 2)
        tmp = qb * sf + rb * cf
        phb_dot = pb + tmp * st / ct
        thb_dot = qb * cf - rb * sf
        psb_dot = tmp / ct

        # ---- air-relative velocities ------------------------------------------------------
        an, ae, ad_ = uc - wn, vc - we, wc - wd
        tpx = p11 * an + p12 * ae + p13 * ad_
        tpy = p21 * an + p22 * ae + p23 * ad_
        tpz = p31 * an + p32 * ae + p33 * ad_
        # at the canopy aerodynamic centre
        ua = tpx + qp * za - rp * ya
        va = tpy + rp * xa - pp * za
        wa = tpz + pp * ya - qp * xa
        # at the canopy CG (apparent mass)
        ur = tpx + qp * z2 - rp * y2
        vr = tpy + rp * x2 - pp * z2
        wr = tpz + pp * y2 - qp * x2
        # at the payload CG
        ub = b11 * an + b12 * ae + b13 * ad_ + qb * z1 - rb * y1
        vb = b21 * an + b22 * ae + b23 * ad_ + rb * x1 - pb * z1
        wb = b31 * an + b32 * ae + b33 * ad_ + pb * y1 - qb * x1

        # ---- canopy aerodynamics (eq. 17-19) ----------------------------------------------
        V = sqrt(ua * ua + va * va + wa * wa)
        alpha = atan2(wa, ua)
        beta = asin(va / V) if V.real > 0.0 else 0.0 * V
        # table lookup: alpha (clamped to the table), delta_s piecewise linear in 3 levels
        ar = alpha.real
        n = len(t_alpha)
        if ar <= t_alpha[0]:
            i, fa = 0, 0.0 * alpha
        elif ar >= t_alpha[-1]:
            i, fa = n - 2, 1.0 + 0.0 * alpha
        else:
            i = bisect.bisect_right(t_alpha, ar) - 1
            fa = (alpha - t_alpha[i]) / (t_alpha[i + 1] - t_alpha[i])
        if ds.real <= 0.5:
            k, fs = 0, 2.0 * ds
        else:
            k, fs = 1, 2.0 * ds - 1.0
        t0, t1 = t_CL[k], t_CL[k + 1]
        lo, hi = t0[i] + fa * (t0[i + 1] - t0[i]), t1[i] + fa * (t1[i + 1] - t1[i])
        CL = lo + fs * (hi - lo)
        t0, t1 = t_CD[k], t_CD[k + 1]
        lo, hi = t0[i] + fa * (t0[i + 1] - t0[i]), t1[i] + fa * (t1[i + 1] - t1[i])
        CD = lo + fs * (hi - lo)
        t0, t1 = t_Cm[k], t_Cm[k + 1]
        lo, hi = t0[i] + fa * (t0[i + 1] - t0[i]), t1[i] + fa * (t1[i + 1] - t1[i])
        Cm = lo + fs * (hi - lo)
        dabs = absval(da)
        hrs = 0.5 * rho * S_p
        qS = hrs * V * V
        hV = hrs * V
        # rate terms enter as C_Xr * r b / (2V): carried as (C_Xr * r b / 2), multiplied by
        # 0.5 rho S V instead of q S, so nothing divides by the airspeed
        FAx, FAy, FAz, MAx, MAy, MAz = _canopy_aero(
            qS, hV, ua, wa, span, chord, xpa, ypa, zpa,
            CL + CL_da * dabs, CD + CD_da * dabs, CY_beta * beta + CY_da * da,
            Cl_beta * beta + Cl_da * da, Cm + Cm_da * dabs, Cn_beta * beta + Cn_da * da,
            0.5 * span * CY_r * rp, 0.5 * span * (Cl_p * pp + Cl_r * rp),
            0.5 * chord * Cm_q * qp, 0.5 * span * (Cn_p * pp + Cn_r * rp))

        # ---- payload drag on its cross-section --------------------------------------------
        Vb = sqrt(ub * ub + vb * vb + wb * wb)
        kd = -0.5 * rho * CDS_b * Vb
        FBx, FBy, FBz = kd * ub, kd * vb, kd * wb

        # ---- mass properties at this density ----------------------------------------------
        m_p = m_s + rho * V_air
        M1, M2, M3 = rho * mfa, rho * mfb, rho * mfc          # apparent mass
        Mp1, Mp2, Mp3 = m_p + M1, m_p + M2, m_p + M3
        Ip00, Ip11, Ip22 = Is00 + rho * ifa, Is11 + rho * ifb, Is22 + rho * ifc

        # ---- joint yaw spring/damper about the vertical ------------------------------------
        if K_yaw != 0.0 or C_yaw != 0.0:
            dpsi = psb - psp
            dpsi = dpsi - 2.0 * math.pi * round(dpsi.real / (2.0 * math.pi))
            tau = -K_yaw * dpsi - C_yaw * (psb_dot - psp_dot)
        else:
            tau = 0.0

        # ---- right-hand side B ------------------------------------------------------------
        # payload translation: F_b^A + m_b g Tb e3 - m_b w x (w x r_cb)
        cx = qb * z1 - rb * y1
        cy = rb * x1 - pb * z1
        cz = pb * y1 - qb * x1
        mg = m_b * G0
        B0 = FBx + mg * b13 - m_b * (qb * cz - rb * cy)
        B1 = FBy + mg * b23 - m_b * (rb * cx - pb * cz)
        B2 = FBz + mg * b33 - m_b * (pb * cy - qb * cx)
        # canopy translation: F_p^A + m_s g Tp e3 - M' w x (w x r_cp) + M_F (w x v) - w x (M_F v)
        cx = qp * z2 - rp * y2
        cy = rp * x2 - pp * z2
        cz = pp * y2 - qp * x2
        ex, ey, ez = qp * cz - rp * cy, rp * cx - pp * cz, pp * cy - qp * cx
        wvx, wvy, wvz = qp * wr - rp * vr, rp * ur - pp * wr, pp * vr - qp * ur
        mvx, mvy, mvz = M1 * ur, M2 * vr, M3 * wr
        mg = m_s * G0
        B3 = FAx + mg * p13 - Mp1 * ex + M1 * wvx - (qp * mvz - rp * mvy)
        B4 = FAy + mg * p23 - Mp2 * ey + M2 * wvy - (rp * mvx - pp * mvz)
        B5 = FAz + mg * p33 - Mp3 * ez + M3 * wvz - (pp * mvy - qp * mvx)
        # payload rotation: -w x I_b w + M_j
        hx = Ib00 * pb + Ib01 * qb + Ib02 * rb
        hy = Ib10 * pb + Ib11 * qb + Ib12 * rb
        hz = Ib20 * pb + Ib21 * qb + Ib22 * rb
        B6 = -(qb * hz - rb * hy) + tau * b13
        B7 = -(rb * hx - pb * hz) + tau * b23
        B8 = -(pb * hy - qb * hx) + tau * b33
        # canopy rotation: M_p^A - w x I' w - M_j
        hx = Ip00 * pp + Is01 * qp + Is02 * rp
        hy = Is10 * pp + Ip11 * qp + Is12 * rp
        hz = Is20 * pp + Is21 * qp + Ip22 * rp
        B9 = MAx - (qp * hz - rp * hy) - tau * p13
        B10 = MAy - (rp * hx - pp * hz) - tau * p23
        B11 = MAz - (pp * hy - qp * hx) - tau * p33

        # ---- matrix A: the state/density dependent blocks --------------------------------
        vals = [
            # rows 0-2, cols 6-8: m_b Tb
            m_b * b11, m_b * b12, m_b * b13, m_b * b21, m_b * b22, m_b * b23,
            m_b * b31, m_b * b32, m_b * b33,
            # rows 0-2, cols 9-11: Tb
            b11, b12, b13, b21, b22, b23, b31, b32, b33,
            # rows 3-5, cols 3-5: -M' S(r_cp)
            0.0, Mp1 * z2, -Mp1 * y2, -Mp2 * z2, 0.0, Mp2 * x2, Mp3 * y2, -Mp3 * x2, 0.0,
            # rows 3-5, cols 6-8: M' Tp
            Mp1 * p11, Mp1 * p12, Mp1 * p13, Mp2 * p21, Mp2 * p22, Mp2 * p23,
            Mp3 * p31, Mp3 * p32, Mp3 * p33,
            # rows 3-5, cols 9-11: -Tp
            -p11, -p12, -p13, -p21, -p22, -p23, -p31, -p32, -p33,
            # rows 6-8, cols 9-11: -S(r_cb) Tb
            z1 * b21 - y1 * b31, z1 * b22 - y1 * b32, z1 * b23 - y1 * b33,
            x1 * b31 - z1 * b11, x1 * b32 - z1 * b12, x1 * b33 - z1 * b13,
            y1 * b11 - x1 * b21, y1 * b12 - x1 * b22, y1 * b13 - x1 * b23,
            # rows 9-11, cols 3-5: I' = I_s + I_air + I_F
            Ip00, Is01, Is02, Is10, Ip11, Is12, Is20, Is21, Ip22,
            # rows 9-11, cols 9-11: S(r_cp) Tp
            y2 * p31 - z2 * p21, y2 * p32 - z2 * p22, y2 * p33 - z2 * p23,
            z2 * p11 - x2 * p31, z2 * p12 - x2 * p32, z2 * p13 - x2 * p33,
            x2 * p21 - y2 * p11, x2 * p22 - y2 * p12, x2 * p23 - y2 * p13,
        ]
        Af = (P.template_c if complex_step else P.template).copy()
        Af[P.var_index] = np.array(vals)   # via an array: twice as fast as scattering a list
        A = Af.reshape(12, 12)
        B = [B0, B1, B2, B3, B4, B5, B6, B7, B8, B9, B10, B11]
        kin = (uc, vc, -wc, php_dot, thp_dot, psp_dot, phb_dot, thb_dot, psb_dot)
        aux = (alpha, beta, V, (FAx, FAy, FAz), (FBx, FBy, FBz), (qS, hV, ua, wa))
        return A, B, kin, aux

    def rhs(t, x, u, P: ModelParams):
        """State derivative x_dot = f(t, x, u, params) of the 18 states (see module doc)."""
        if type(x) is not list:
            x = x.tolist()
        if type(u) is not list:
            u = list(u)
        A, B, kin, _ = assemble(x, u, P)
        z = solve(A, B)
        return kin + (z[3], z[4], z[5], z[0], z[1], z[2], z[6], z[7], z[8])

    return assemble, rhs


_assemble_real, _rhs_real = _make_core(
    math.sqrt, math.asin, math.atan2, math.sin, math.cos, math.tan, abs, _solve_real, False)
_assemble_complex, _rhs_complex = _make_core(
    cmath.sqrt, cmath.asin, _atan2_complex, cmath.sin, cmath.cos, cmath.tan, _abs_real,
    _solve_complex, True)


def rhs(t: float, x, u, params: ModelParams) -> np.ndarray:
    """x_dot = f(t, x, u, params) for the 18 states; u = (delta_a, delta_s, wind_n, wind_e, wind_d, rho).

    No input checking here (it is the hot path): use `check_inputs` at the boundaries.
    """
    return np.array(_rhs_real(t, x, u, params))


def rhs_tuple(t, x, u, params: ModelParams) -> tuple:
    """Like `rhs` but returns a tuple of floats (for integrators working on lists)."""
    return _rhs_real(t, x, u, params)


class SystemSolution(NamedTuple):
    """Everything eq. 4 gives at one state: accelerations, joint force and air data."""

    omega_b_dot: np.ndarray   # payload angular acceleration, payload axes [rad/s^2]
    omega_p_dot: np.ndarray   # canopy angular acceleration, canopy axes [rad/s^2]
    V_c_dot: np.ndarray       # acceleration of C, NED [m/s^2]
    F_c: np.ndarray           # force of the payload on the canopy through the links, NED [N]
    alpha_p: float            # canopy angle of attack [rad]
    beta_p: float             # canopy sideslip [rad]
    V_a: float                # canopy airspeed at the aerodynamic centre [m/s]
    F_canopy_aero: np.ndarray  # canopy aerodynamic force, canopy axes [N]
    F_payload_aero: np.ndarray  # payload drag, payload axes [N]


def solve_system(x, u, params: ModelParams) -> SystemSolution:
    """Assemble and solve eq. 4; returns the accelerations, the joint force and air data."""
    x = x if type(x) is list else np.asarray(x, dtype=float).tolist()   # hot path: lists pass
    A, B, _kin, aux = _assemble_real(x, list(u), params)
    z = np.array(_solve_real(A, B))
    alpha, beta, V, fa, fb, _q = aux
    return SystemSolution(z[Z_OMEGA_B], z[Z_OMEGA_P], z[Z_VC], z[Z_FC], alpha, beta, V,
                          np.array(fa), np.array(fb))


def system_matrices(x, u, params: ModelParams):
    """(A, B) of eq. 4 as numpy arrays at state x and input u (for the NDI and tests)."""
    x = x if type(x) is list else np.asarray(x, dtype=float).tolist()   # hot path: lists pass
    A, B, _kin, _aux = _assemble_real(x, list(u), params)
    return A, np.array(B)


class YawAffine(NamedTuple):
    """r_p_dot = r0 + r_odd * delta_a + r_even * |delta_a| at a state (seed eq. 22).

    r0 = a12 B0, r_odd = a12 B_delta_a (lateral terms), r_even = a12 B_|delta_a|
    (longitudinal brake terms), a12 the row of A^-1 that gives r_p_dot.
    """

    r0: float
    r_odd: float
    r_even: float
    a12: np.ndarray


def yaw_acceleration_affine(x, u, params: ModelParams) -> YawAffine:
    """The canopy yaw acceleration as an affine function of delta_a (u[0] is ignored).

    B is exactly affine in delta_a for either sign of delta_a (eq. 17 is linear in
    delta_a and |delta_a|, and the force/moment map `_canopy_aero` is linear in the
    coefficients) and A does not depend on delta_a: one assembly and one transposed solve
    give the terms, with no second copy of any equation.
    """
    x = x if type(x) is list else np.asarray(x, dtype=float).tolist()   # hot path: lists pass
    u = list(u)
    u[0] = 0.0
    A, B0, _k, aux = _assemble_real(x, u, params)
    qS, hV, ua, wa = aux[5]
    v = params.vehicle
    xpa, ypa, zpa = v.r_pa
    # B_delta_a: the lateral coefficients per unit delta_a, B_|delta_a|: the longitudinal ones;
    # they enter B only through the canopy force (rows 3-5) and moment (rows 9-11)
    odd = _canopy_aero(qS, hV, ua, wa, v.b, v.c, xpa, ypa, zpa,
                       0.0, 0.0, v.CY_da, v.Cl_da, 0.0, v.Cn_da, 0.0, 0.0, 0.0, 0.0)
    even = _canopy_aero(qS, hV, ua, wa, v.b, v.c, xpa, ypa, zpa,
                        v.CL_da, v.CD_da, 0.0, 0.0, v.Cm_da, 0.0, 0.0, 0.0, 0.0, 0.0)
    e = np.zeros(12)
    e[Z_R_P_DOT] = 1.0
    lu, piv, a12, info = lapack.dgesv(A.T.copy(), e)
    if info != 0:
        raise ModelInputError("the 12x12 system of eq. 4 is singular at this state")
    a = a12.tolist()
    r0 = sum(ai * bi for ai, bi in zip(a, B0))
    r_odd = sum(a[3 + i] * odd[i] + a[9 + i] * odd[3 + i] for i in range(3))
    r_even = sum(a[3 + i] * even[i] + a[9 + i] * even[3 + i] for i in range(3))
    return YawAffine(r0, r_odd, r_even, a12)


def rhs_jacobian(t, x, u, params: ModelParams, wrt: str = "x", h: float = 1e-30) -> np.ndarray:
    """Exact Jacobian d f / d x (18x18) or d f / d u (18x6) by complex step."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    base = x if wrt == "x" else u
    n = len(base)
    J = np.empty((N_STATES, n))
    for j in range(n):
        xc = x.astype(complex)
        uc = u.astype(complex)
        if wrt == "x":
            xc[j] += 1j * h
        else:
            uc[j] += 1j * h
        J[:, j] = np.imag(np.array(_rhs_complex(t, xc.tolist(), uc.tolist(), params))) / h
    return J


def check_inputs(u, where: str = "input") -> tuple:
    """Validate u = (delta_a, delta_s, wind_n, wind_e, wind_d, rho); returns floats or raises."""
    if len(u) != len(INPUT_NAMES):
        raise ModelInputError(f"{where}: expected {len(INPUT_NAMES)} inputs {INPUT_NAMES}, got {len(u)}")
    out = []
    for name, value in zip(INPUT_NAMES, u):
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ModelInputError(f"{where}: {name} = {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ModelInputError(f"{where}: {name} = {v} is not finite")
        out.append(v)
    da, ds, _, _, _, rho = out
    if abs(da) > DELTA_A_MAX + 1e-12:
        raise ModelInputError(f"{where}: delta_a = {da} is outside [-{DELTA_A_MAX}, {DELTA_A_MAX}] "
                              f"(asymmetric brake d/c)")
    if not (0.0 <= ds <= 1.0):
        raise ModelInputError(f"{where}: delta_s = {ds} is outside [0, 1] (symmetric brake, 1 = full)")
    if not (RHO_RANGE[0] <= rho <= RHO_RANGE[1]):
        raise ModelInputError(f"{where}: rho = {rho} kg/m3 is outside [{RHO_RANGE[0]}, {RHO_RANGE[1]}] kg/m3")
    return tuple(out)


def check_state(x, where: str = "state") -> np.ndarray:
    """Validate an 18-state vector: finite, pitch angles away from +-90 deg."""
    arr = np.asarray(x, dtype=float)
    if arr.shape != (N_STATES,):
        raise ModelInputError(f"{where}: expected {N_STATES} states {STATE_NAMES}, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ModelInputError(f"{where}: {STATE_NAMES[i]} = {arr[i]} is not finite")
    for name in ("theta_p", "theta_b"):
        th = arr[IDX[name]]
        if abs(math.cos(th)) < 1e-6:
            raise ModelInputError(f"{where}: {name} = {math.degrees(th):.3f} deg: Euler angles are "
                                  f"singular at +-90 deg pitch")
    return arr
