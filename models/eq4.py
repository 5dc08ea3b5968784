# cython: language_level=3, cdivision=True
"""The scalar source of the 9-DOF equations (eq. 1-20 and the 12x12 system of eq. 4).

This file is the one place where the equations of motion are written. It is plain
Python and runs as such, and it is built three ways from this same text:

* compiled by Cython when the package is installed (``COMPILED`` is then true): the
  fast path for simulation, with C doubles and libm;
* as plain Python with ``math``, when no compiler was available at install time;
* as plain Python with ``cmath`` (a second module object loaded from this file with
  ``NUMBER_TYPE = "complex"``, see `dynamics`): complex-step derivatives, i.e. exact
  Jacobians for trim, linearisation and the analyses.

`dynamics` is the public interface; see its docstring for the rows of eq. 4. The
annotations (``cython.double``) only tell the compiler the types; plain Python ignores
them, which is what lets complex numbers through the same code.

Solving eq. 4. The unknowns are z = [w_b', w_p', V_c', F_c]. The system is solved by
closed-form block elimination: the rotational rows give w_b' and w_p' in terms of F_c,
and the two translational rows then leave one 3x3 system for F_c in canopy axes (about
400 flops, no allocation: faster than LAPACK on the assembled 12x12 even in plain Python,
where numpy's per-call overhead dominates). `MATRICES` returns the assembled A and B of
eq. 4, against which the tests check the elimination.

`rk4_staged` is the classical Runge-Kutta step's arithmetic (`integrators` calls it for every
model), here so that it is compiled with the equations: with `rhs` it calls the equations
without a Python call between them.
"""


import bisect

try:
    import cython
except ImportError:          # Cython absent at run time (e.g. inside an FMU): plain Python
    from . import _cython_shim as cython

from .errors import ModelInputError

if cython.compiled:
    from cython.cimports.libc.math import asin, atan2, cos, fabs, floor, sin, sqrt
    NUMBER_TYPE = "float"
else:
    NUMBER_TYPE = globals().get("NUMBER_TYPE", "float")
    if NUMBER_TYPE == "complex":
        import math as _math
        from cmath import asin, cos, sin, sqrt

        def atan2(y, x):
            """atan2 for complex-step arguments: value from the real parts, derivative carried."""
            y, x = complex(y), complex(x)
            yr, xr = y.real, x.real
            return complex(_math.atan2(yr, xr), (xr * y.imag - yr * x.imag) / (xr * xr + yr * yr))

        def fabs(x):
            return x if x.real >= 0.0 else -x

        floor = _math.floor
    else:
        from math import asin, atan2, cos, fabs, floor, sin, sqrt

if cython.compiled:
    @cython.cfunc
    @cython.inline
    def _re(x: cython.double) -> cython.double:
        return x
else:
    def _re(x):
        """The real part (branch decisions follow the real value under complex step)."""
        return x.real

COMPILED = bool(cython.compiled)

G0 = 9.80665
TWO_PI = 6.283185307179586

# What `evaluate` returns (the hot path and the analyses share one function).
RHS = 0          # the 18 state derivatives
SOLUTION = 1     # (z of eq. 4, auxiliary signals)
MATRICES = 2     # (A as a flat list of 144, B, kinematic rates, auxiliary signals)
YAW_AFFINE = 3   # (r0, r_odd, r_even): r_p_dot = r0 + r_odd delta_a + r_even |delta_a|
JOINT = 4        # (alpha_p, beta_p, V_a, F_c north, east, down): the plant's derived outputs

@cython.cfunc
@cython.inline
def canopy_aero(qS: cython.double, hV: cython.double, ua: cython.double, wa: cython.double,
                span: cython.double, chord: cython.double, xpa: cython.double,
                ypa: cython.double, zpa: cython.double, CL: cython.double, CD: cython.double,
                CY: cython.double, Cl: cython.double, Cm: cython.double, Cn: cython.double,
                CYv: cython.double, Clv: cython.double, Cmv: cython.double,
                Cnv: cython.double) -> tuple[cython.double, cython.double, cython.double,
                                              cython.double, cython.double, cython.double]:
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


@cython.cfunc
@cython.inline
def _piece(c: tuple, j: cython.Py_ssize_t, t: cython.double) -> cython.double:
    """One cubic spline piece a + b t + c t^2 + d t^3 from offset j of a level's coefficients."""
    a0: cython.double = c[j]
    a1: cython.double = c[j + 1]
    a2: cython.double = c[j + 2]
    a3: cython.double = c[j + 3]
    return a0 + t * (a1 + t * (a2 + t * a3))


@cython.cfunc
@cython.inline
def _table(tc: tuple, j: cython.Py_ssize_t, t: cython.double, ds: cython.double, w0: cython.double,
           w1: cython.double, w2: cython.double) -> cython.double:
    """A coefficient table at (alpha, delta_s): a cubic spline piece in alpha on each of the
    three brake levels (coefficients from offset j of each level, t = alpha - knot),
    blended by the quadratic Lagrange weights w of delta_s through the levels 0, 0.5, 1.
    On a level itself (no brake, full brake: most of a flight) only that level's piece is
    evaluated; a complex-step delta_s is never equal to a level, so its derivative is kept."""
    if ds == 0.0:
        return _piece(tc[0], j, t)
    if ds == 1.0:
        return _piece(tc[2], j, t)
    return w0 * _piece(tc[0], j, t) + w1 * _piece(tc[1], j, t) + w2 * _piece(tc[2], j, t)


def evaluate(x, u, packed, what):
    """Evaluate the model at state x (18) and input u (6); `what` selects the result.

    x, u: sequences of numbers (floats, or complex for complex step); packed: the
    tuple from `dynamics.model_params`. See RHS, SOLUTION, MATRICES, YAW_AFFINE, JOINT.
    """
    # typed locals for the compiler (plain Python ignores these annotations)
    php: cython.double; thp: cython.double; psp: cython.double
    phb: cython.double; thb: cython.double; psb: cython.double
    pp: cython.double; qp: cython.double; rp: cython.double
    pb: cython.double; qb: cython.double; rb: cython.double
    uc: cython.double; vc: cython.double; wc: cython.double
    da: cython.double; ds: cython.double; wn: cython.double; we: cython.double
    wd: cython.double; rho: cython.double
    m_b: cython.double; m_s: cython.double; V_air: cython.double
    x1: cython.double; y1: cython.double; z1: cython.double
    x2: cython.double; y2: cython.double; z2: cython.double
    xa: cython.double; ya: cython.double; za: cython.double
    xpa: cython.double; ypa: cython.double; zpa: cython.double
    mfa: cython.double; mfb: cython.double; mfc: cython.double
    ifa: cython.double; ifb: cython.double; ifc: cython.double
    Ib00: cython.double; Ib01: cython.double; Ib02: cython.double
    Ib10: cython.double; Ib11: cython.double; Ib12: cython.double
    Ib20: cython.double; Ib21: cython.double; Ib22: cython.double
    Is00: cython.double; Is01: cython.double; Is02: cython.double
    Is10: cython.double; Is11: cython.double; Is12: cython.double
    Is20: cython.double; Is21: cython.double; Is22: cython.double
    CDS_b: cython.double; S_p: cython.double; span: cython.double; chord: cython.double
    K_yaw: cython.double; C_yaw: cython.double
    CL_da: cython.double; CD_da: cython.double; Cm_da: cython.double
    CY_beta: cython.double; CY_r: cython.double; CY_da: cython.double
    Cl_beta: cython.double; Cl_p: cython.double; Cl_r: cython.double; Cl_da: cython.double
    Cm_q: cython.double; Cn_beta: cython.double; Cn_p: cython.double; Cn_r: cython.double
    Cn_da: cython.double
    Ibi00: cython.double; Ibi01: cython.double; Ibi02: cython.double
    Ibi10: cython.double; Ibi11: cython.double; Ibi12: cython.double
    Ibi20: cython.double; Ibi21: cython.double; Ibi22: cython.double
    Kb00: cython.double; Kb01: cython.double; Kb02: cython.double
    Kb11: cython.double; Kb12: cython.double; Kb22: cython.double; K_munk: cython.double
    alpha_t: cython.double; ds_w0: cython.double; ds_w1: cython.double; ds_w2: cython.double
    ar: cython.double; j: cython.Py_ssize_t
    i: cython.Py_ssize_t; k: cython.Py_ssize_t; n: cython.Py_ssize_t

    (m_b, m_s, V_air, x1, y1, z1, x2, y2, z2, xa, ya, za, xpa, ypa, zpa,
     mfa, mfb, mfc, ifa, ifb, ifc,
     Ib00, Ib01, Ib02, Ib10, Ib11, Ib12, Ib20, Ib21, Ib22,
     Is00, Is01, Is02, Is10, Is11, Is12, Is20, Is21, Is22,
     CDS_b, S_p, span, chord, K_yaw, C_yaw, CL_da, CD_da, Cm_da, CY_beta, CY_r, CY_da,
     Cl_beta, Cl_p, Cl_r, Cl_da, Cm_q, Cn_beta, Cn_p, Cn_r, Cn_da,
     Ibi00, Ibi01, Ibi02, Ibi10, Ibi11, Ibi12, Ibi20, Ibi21, Ibi22,
     Kb00, Kb01, Kb02, Kb11, Kb12, Kb22, K_munk,
     t_alpha, t_CL, t_CD, t_Cm) = packed
    g0: cython.double = G0
    two_pi: cython.double = TWO_PI
    (_xn, _ye, _h, php, thp, psp, phb, thb, psb, pp, qp, rp, pb, qb, rb, uc, vc, wc) = x
    da, ds, wn, we, wd, rho = u

    # ---- direction cosines NED -> body (3-2-1 Euler) ------------------------------------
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

    # ---- air-relative velocities ----------------------------------------------------------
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

    # ---- canopy aerodynamics (eq. 17-19) --------------------------------------------------
    V = sqrt(ua * ua + va * va + wa * wa)
    alpha = atan2(wa, ua)
    beta = asin(va / V) if _re(V) > 0.0 else 0.0 * V
    # table lookup: natural cubic splines in alpha (clamped to the table's ends), quadratic
    # in delta_s through the three brake levels: C2 in alpha and smooth in delta_s, so trims,
    # eigenvalues and their crossings do not depend on where the knots lie
    ar = _re(alpha)
    n = len(t_alpha)
    ta_lo: cython.double = t_alpha[0]
    ta_hi: cython.double = t_alpha[n - 1]
    if ar <= ta_lo:
        i = 0
        alpha_t = 0.0 * alpha
    elif ar >= ta_hi:
        i = n - 2
        ta0: cython.double = t_alpha[i]
        alpha_t = (ta_hi - ta0) + 0.0 * alpha
    else:
        # (a NaN alpha lands here too: keep the index inside the table, the NaN propagates
        # to the derivatives and the integrator reports a non-finite state)
        i = min(max(bisect.bisect_right(t_alpha, ar) - 1, 0), n - 2)
        ta0 = t_alpha[i]
        alpha_t = alpha - ta0
    j = 4 * i
    ds_w0 = 2.0 * (ds - 0.5) * (ds - 1.0)
    ds_w1 = -4.0 * ds * (ds - 1.0)
    ds_w2 = 2.0 * ds * (ds - 0.5)
    CL = _table(t_CL, j, alpha_t, ds, ds_w0, ds_w1, ds_w2)
    CD = _table(t_CD, j, alpha_t, ds, ds_w0, ds_w1, ds_w2)
    Cm = _table(t_Cm, j, alpha_t, ds, ds_w0, ds_w1, ds_w2)
    dabs = fabs(da)
    hrs = 0.5 * rho * S_p
    qS = hrs * V * V
    hV = hrs * V
    # rate terms enter as C_Xr * r b / (2V): carried as (C_Xr * r b / 2), multiplied by
    # 0.5 rho S V instead of q S, so nothing divides by the airspeed
    FAx, FAy, FAz, MAx, MAy, MAz = canopy_aero(
        qS, hV, ua, wa, span, chord, xpa, ypa, zpa,
        CL + CL_da * dabs, CD + CD_da * dabs, CY_beta * beta + CY_da * da,
        Cl_beta * beta + Cl_da * da, Cm + Cm_da * dabs, Cn_beta * beta + Cn_da * da,
        0.5 * span * CY_r * rp, 0.5 * span * (Cl_p * pp + Cl_r * rp),
        0.5 * chord * Cm_q * qp, 0.5 * span * (Cn_p * pp + Cn_r * rp))

    # ---- payload drag on its cross-section ----------------------------------------------
    Vb = sqrt(ub * ub + vb * vb + wb * wb)
    kd = -0.5 * rho * CDS_b * Vb
    FBx, FBy, FBz = kd * ub, kd * vb, kd * wb

    # ---- mass properties at this density ------------------------------------------------
    m_p = m_s + rho * V_air
    M1, M2, M3 = rho * mfa, rho * mfb, rho * mfc          # apparent mass
    Mp1, Mp2, Mp3 = m_p + M1, m_p + M2, m_p + M3
    Ip00, Ip11, Ip22 = Is00 + rho * ifa, Is11 + rho * ifb, Is22 + rho * ifc

    # ---- joint yaw spring/damper about the vertical --------------------------------------
    if K_yaw != 0.0 or C_yaw != 0.0:
        dpsi = psb - psp
        dpsi = dpsi - two_pi * floor(_re(dpsi) / two_pi + 0.5)
        tau = -K_yaw * dpsi - C_yaw * (psb_dot - psp_dot)
    else:
        tau = 0.0 * rho

    # ---- right-hand side B ----------------------------------------------------------------
    # payload translation: F_b^A + m_b g Tb e3 - m_b w x (w x r_cb)
    cx = qb * z1 - rb * y1
    cy = rb * x1 - pb * z1
    cz = pb * y1 - qb * x1
    mg = m_b * g0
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
    mg = m_s * g0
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
    if K_munk != 0.0:
        # Munk moment of the apparent mass, -v x (M_F v) (Kirchhoff's equations): the
        # pitch part (M_C - M_A) u w turns the nose up, away from the wind
        B9 = B9 + K_munk * (M2 - M3) * vr * wr
        B10 = B10 + K_munk * (M3 - M1) * ur * wr
        B11 = B11 + K_munk * (M1 - M2) * ur * vr

    if what != MATRICES:
        # ---- eq. 4 by block elimination (see the module docstring) -------------------------
        # inverse of I' (canopy inertia with included air and apparent inertia)
        c00 = Ip11 * Ip22 - Is12 * Is21
        c01 = Is02 * Is21 - Is01 * Ip22
        c02 = Is01 * Is12 - Is02 * Ip11
        c10 = Is12 * Is20 - Is10 * Ip22
        c11 = Ip00 * Ip22 - Is02 * Is20
        c12 = Is02 * Is10 - Ip00 * Is12
        c20 = Is10 * Is21 - Ip11 * Is20
        c21 = Is01 * Is20 - Ip00 * Is21
        c22 = Ip00 * Ip11 - Is01 * Is10
        det = Ip00 * c00 + Is01 * c10 + Is02 * c20
        if det == 0.0:
            raise ModelInputError("the canopy inertia I' of eq. 4 is singular at this density")
        Pi00, Pi01, Pi02 = c00 / det, c01 / det, c02 / det
        Pi10, Pi11, Pi12 = c10 / det, c11 / det, c12 / det
        Pi20, Pi21, Pi22 = c20 / det, c21 / det, c22 / det
        # H_p = I'^-1 S(r_cp), S(r) = [[0, -z, y], [z, 0, -x], [-y, x, 0]]
        Hp00, Hp01, Hp02 = Pi01 * z2 - Pi02 * y2, Pi02 * x2 - Pi00 * z2, Pi00 * y2 - Pi01 * x2
        Hp10, Hp11, Hp12 = Pi11 * z2 - Pi12 * y2, Pi12 * x2 - Pi10 * z2, Pi10 * y2 - Pi11 * x2
        Hp20, Hp21, Hp22 = Pi21 * z2 - Pi22 * y2, Pi22 * x2 - Pi20 * z2, Pi20 * y2 - Pi21 * x2
        # H_b = I_b^-1 S(r_cb)
        Hb00, Hb01, Hb02 = Ibi01 * z1 - Ibi02 * y1, Ibi02 * x1 - Ibi00 * z1, Ibi00 * y1 - Ibi01 * x1
        Hb10, Hb11, Hb12 = Ibi11 * z1 - Ibi12 * y1, Ibi12 * x1 - Ibi10 * z1, Ibi10 * y1 - Ibi11 * x1
        Hb20, Hb21, Hb22 = Ibi21 * z1 - Ibi22 * y1, Ibi22 * x1 - Ibi20 * z1, Ibi20 * y1 - Ibi21 * x1
        # K_p = 1 - D S(r_cp) H_p, D = diag(M'); rows of S(r_cp) H_p
        SH00 = -z2 * Hp10 + y2 * Hp20
        SH01 = -z2 * Hp11 + y2 * Hp21
        SH02 = -z2 * Hp12 + y2 * Hp22
        SH10 = z2 * Hp00 - x2 * Hp20
        SH11 = z2 * Hp01 - x2 * Hp21
        SH12 = z2 * Hp02 - x2 * Hp22
        SH20 = -y2 * Hp00 + x2 * Hp10
        SH21 = -y2 * Hp01 + x2 * Hp11
        SH22 = -y2 * Hp02 + x2 * Hp12
        # R = Tp Tb^T (payload axes -> canopy axes)
        R00 = p11 * b11 + p12 * b12 + p13 * b13
        R01 = p11 * b21 + p12 * b22 + p13 * b23
        R02 = p11 * b31 + p12 * b32 + p13 * b33
        R10 = p21 * b11 + p22 * b12 + p23 * b13
        R11 = p21 * b21 + p22 * b22 + p23 * b23
        R12 = p21 * b31 + p22 * b32 + p23 * b33
        R20 = p31 * b11 + p32 * b12 + p33 * b13
        R21 = p31 * b21 + p32 * b22 + p33 * b23
        R22 = p31 * b31 + p32 * b32 + p33 * b33
        # Q = R K_b R^T (K_b symmetric)
        RK00 = R00 * Kb00 + R01 * Kb01 + R02 * Kb02
        RK01 = R00 * Kb01 + R01 * Kb11 + R02 * Kb12
        RK02 = R00 * Kb02 + R01 * Kb12 + R02 * Kb22
        RK10 = R10 * Kb00 + R11 * Kb01 + R12 * Kb02
        RK11 = R10 * Kb01 + R11 * Kb11 + R12 * Kb12
        RK12 = R10 * Kb02 + R11 * Kb12 + R12 * Kb22
        RK20 = R20 * Kb00 + R21 * Kb01 + R22 * Kb02
        RK21 = R20 * Kb01 + R21 * Kb11 + R22 * Kb12
        RK22 = R20 * Kb02 + R21 * Kb12 + R22 * Kb22
        Q00 = RK00 * R00 + RK01 * R01 + RK02 * R02
        Q01 = RK00 * R10 + RK01 * R11 + RK02 * R12
        Q02 = RK00 * R20 + RK01 * R21 + RK02 * R22
        Q11 = RK10 * R10 + RK11 * R11 + RK12 * R12
        Q12 = RK10 * R20 + RK11 * R21 + RK12 * R22
        Q22 = RK20 * R20 + RK21 * R21 + RK22 * R22
        # N = D Q / m_b + K_p, K_p = 1 - D S H_p
        g1, g2, g3 = Mp1 / m_b, Mp2 / m_b, Mp3 / m_b
        N00 = g1 * Q00 + 1.0 - Mp1 * SH00
        N01 = g1 * Q01 - Mp1 * SH01
        N02 = g1 * Q02 - Mp1 * SH02
        N10 = g2 * Q01 - Mp2 * SH10
        N11 = g2 * Q11 + 1.0 - Mp2 * SH11
        N12 = g2 * Q12 - Mp2 * SH12
        N20 = g3 * Q02 - Mp3 * SH20
        N21 = g3 * Q12 - Mp3 * SH21
        N22 = g3 * Q22 + 1.0 - Mp3 * SH22
        n00 = N11 * N22 - N12 * N21
        n01 = N02 * N21 - N01 * N22
        n02 = N01 * N12 - N02 * N11
        n10 = N12 * N20 - N10 * N22
        n11 = N00 * N22 - N02 * N20
        n12 = N02 * N10 - N00 * N12
        n20 = N10 * N21 - N11 * N20
        n21 = N01 * N20 - N00 * N21
        n22 = N00 * N11 - N01 * N10
        detN = N00 * n00 + N01 * n10 + N02 * n20
        if detN == 0.0:
            raise ModelInputError("the 12x12 system of eq. 4 is singular at this state "
                                  "(check the vehicle's masses and inertias)")

        # r_p_dot is linear in B: for the NDI, solve for B(delta_a = 0) and for the two
        # delta_a partials, which enter only the canopy force and moment rows
        nrhs = 3 if what == YAW_AFFINE else 1
        if nrhs == 3:
            o0, o1, o2, o3, o4, o5 = canopy_aero(qS, hV, ua, wa, span, chord, xpa, ypa, zpa,
                                                 0.0, 0.0, CY_da, Cl_da, 0.0, Cn_da,
                                                 0.0, 0.0, 0.0, 0.0)
            e0, e1, e2, e3, e4, e5 = canopy_aero(qS, hV, ua, wa, span, chord, xpa, ypa, zpa,
                                                 CL_da, CD_da, 0.0, 0.0, Cm_da, 0.0,
                                                 0.0, 0.0, 0.0, 0.0)
        r0 = r_odd = 0.0
        for j in range(nrhs):
            if j == 0:
                v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10, v11 = \
                    B0, B1, B2, B3, B4, B5, B6, B7, B8, B9, B10, B11
            elif j == 1:
                v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10, v11 = \
                    0.0, 0.0, 0.0, o0, o1, o2, 0.0, 0.0, 0.0, o3, o4, o5
            else:
                v0, v1, v2, v3, v4, v5, v6, v7, v8, v9, v10, v11 = \
                    0.0, 0.0, 0.0, e0, e1, e2, 0.0, 0.0, 0.0, e3, e4, e5
            # g_b = B_t,b + m_b S(r_cb) I_b^-1 B_r,b ; g_p = B_t,p + D S(r_cp) I'^-1 B_r,p
            jb0 = Ibi00 * v6 + Ibi01 * v7 + Ibi02 * v8
            jb1 = Ibi10 * v6 + Ibi11 * v7 + Ibi12 * v8
            jb2 = Ibi20 * v6 + Ibi21 * v7 + Ibi22 * v8
            gb0 = v0 + m_b * (-z1 * jb1 + y1 * jb2)
            gb1 = v1 + m_b * (z1 * jb0 - x1 * jb2)
            gb2 = v2 + m_b * (-y1 * jb0 + x1 * jb1)
            jp0 = Pi00 * v9 + Pi01 * v10 + Pi02 * v11
            jp1 = Pi10 * v9 + Pi11 * v10 + Pi12 * v11
            jp2 = Pi20 * v9 + Pi21 * v10 + Pi22 * v11
            gp0 = v3 + Mp1 * (-z2 * jp1 + y2 * jp2)
            gp1 = v4 + Mp2 * (z2 * jp0 - x2 * jp2)
            gp2 = v5 + Mp3 * (-y2 * jp0 + x2 * jp1)
            # N f_p = D R g_b / m_b - g_p
            s0 = g1 * (R00 * gb0 + R01 * gb1 + R02 * gb2) - gp0
            s1 = g2 * (R10 * gb0 + R11 * gb1 + R12 * gb2) - gp1
            s2 = g3 * (R20 * gb0 + R21 * gb1 + R22 * gb2) - gp2
            fp0 = (n00 * s0 + n01 * s1 + n02 * s2) / detN
            fp1 = (n10 * s0 + n11 * s1 + n12 * s2) / detN
            fp2 = (n20 * s0 + n21 * s1 + n22 * s2) / detN
            z5 = jp2 - (Hp20 * fp0 + Hp21 * fp1 + Hp22 * fp2)
            if nrhs == 3:
                if j == 0:
                    r0 = z5
                elif j == 1:
                    r_odd = z5
                else:
                    return r0, r_odd, z5
                continue
            z3 = jp0 - (Hp00 * fp0 + Hp01 * fp1 + Hp02 * fp2)
            z4 = jp1 - (Hp10 * fp0 + Hp11 * fp1 + Hp12 * fp2)
            # back substitution: f_b = R^T f_p, a_b = (g_b - K_b f_b) / m_b
            fb0 = R00 * fp0 + R10 * fp1 + R20 * fp2
            fb1 = R01 * fp0 + R11 * fp1 + R21 * fp2
            fb2 = R02 * fp0 + R12 * fp1 + R22 * fp2
            ab0 = (gb0 - (Kb00 * fb0 + Kb01 * fb1 + Kb02 * fb2)) / m_b
            ab1 = (gb1 - (Kb01 * fb0 + Kb11 * fb1 + Kb12 * fb2)) / m_b
            ab2 = (gb2 - (Kb02 * fb0 + Kb12 * fb1 + Kb22 * fb2)) / m_b
            z0 = jb0 + Hb00 * fb0 + Hb01 * fb1 + Hb02 * fb2
            z1_ = jb1 + Hb10 * fb0 + Hb11 * fb1 + Hb12 * fb2
            z2_ = jb2 + Hb20 * fb0 + Hb21 * fb1 + Hb22 * fb2
            # V_c' = Tb^T a_b, F_c = Tp^T f_p (NED)
            z6 = b11 * ab0 + b21 * ab1 + b31 * ab2
            z7 = b12 * ab0 + b22 * ab1 + b32 * ab2
            z8 = b13 * ab0 + b23 * ab1 + b33 * ab2
            if what == RHS:
                return (uc, vc, -wc, php_dot, thp_dot, psp_dot, phb_dot, thb_dot, psb_dot,
                        z3, z4, z5, z0, z1_, z2_, z6, z7, z8)
            z9 = p11 * fp0 + p21 * fp1 + p31 * fp2
            z10 = p12 * fp0 + p22 * fp1 + p32 * fp2
            z11 = p13 * fp0 + p23 * fp1 + p33 * fp2
            if what == JOINT:
                return (alpha, beta, V, z9, z10, z11)
            return ((z0, z1_, z2_, z3, z4, z5, z6, z7, z8, z9, z10, z11),
                    (alpha, beta, V, (FAx, FAy, FAz), (FBx, FBy, FBz)))

    # ---- matrix A of eq. 4, row-major, unknowns [w_b', w_p', V_c', F_c] ----------------------
    o = 0.0 * rho
    A = [
        # rows 0-2: -m_b S(r_cb) | 0 | m_b Tb | Tb
        o, m_b * z1, -m_b * y1, o, o, o, m_b * b11, m_b * b12, m_b * b13, b11, b12, b13,
        -m_b * z1, o, m_b * x1, o, o, o, m_b * b21, m_b * b22, m_b * b23, b21, b22, b23,
        m_b * y1, -m_b * x1, o, o, o, o, m_b * b31, m_b * b32, m_b * b33, b31, b32, b33,
        # rows 3-5: 0 | -M' S(r_cp) | M' Tp | -Tp
        o, o, o, o, Mp1 * z2, -Mp1 * y2, Mp1 * p11, Mp1 * p12, Mp1 * p13, -p11, -p12, -p13,
        o, o, o, -Mp2 * z2, o, Mp2 * x2, Mp2 * p21, Mp2 * p22, Mp2 * p23, -p21, -p22, -p23,
        o, o, o, Mp3 * y2, -Mp3 * x2, o, Mp3 * p31, Mp3 * p32, Mp3 * p33, -p31, -p32, -p33,
        # rows 6-8: I_b | 0 | 0 | -S(r_cb) Tb
        Ib00, Ib01, Ib02, o, o, o, o, o, o,
        z1 * b21 - y1 * b31, z1 * b22 - y1 * b32, z1 * b23 - y1 * b33,
        Ib10, Ib11, Ib12, o, o, o, o, o, o,
        x1 * b31 - z1 * b11, x1 * b32 - z1 * b12, x1 * b33 - z1 * b13,
        Ib20, Ib21, Ib22, o, o, o, o, o, o,
        y1 * b11 - x1 * b21, y1 * b12 - x1 * b22, y1 * b13 - x1 * b23,
        # rows 9-11: 0 | I' | 0 | S(r_cp) Tp
        o, o, o, Ip00, Is01, Is02, o, o, o,
        y2 * p31 - z2 * p21, y2 * p32 - z2 * p22, y2 * p33 - z2 * p23,
        o, o, o, Is10, Ip11, Is12, o, o, o,
        z2 * p11 - x2 * p31, z2 * p12 - x2 * p32, z2 * p13 - x2 * p33,
        o, o, o, Is20, Is21, Ip22, o, o, o,
        x2 * p21 - y2 * p11, x2 * p22 - y2 * p12, x2 * p23 - y2 * p13,
    ]
    return (A, [B0, B1, B2, B3, B4, B5, B6, B7, B8, B9, B10, B11],
            (uc, vc, -wc, php_dot, thp_dot, psp_dot, phb_dot, thb_dot, psb_dot),
            (alpha, beta, V, (FAx, FAy, FAz), (FBx, FBy, FBz)))

def rhs(t, x, u, P):
    """x_dot = f(t, x, u) of the 18 states; P: a `dynamics.ModelParams`."""
    return evaluate(x, u, P.packed, RHS)


def _stage(f, t, x, u, P):
    if f is rhs:
        return evaluate(x, u, P.packed, RHS)
    return f(t, x, u, P)


@cython.cfunc
def _shifted(x, k, c: cython.double, n: cython.Py_ssize_t) -> list:
    """[x[i] + c k[i] for i < n], in C doubles when compiled."""
    i: cython.Py_ssize_t
    a: cython.double
    b: cython.double
    out = [0.0] * n
    for i in range(n):
        a = x[i]
        b = k[i]
        out[i] = a + c * b
    return out


def rk4_staged(f, t: cython.double, x, u0, um, u1, P, dt: cython.double) -> list:
    """One classical RK4 step of size dt from the real state x (a sequence of floats) of
    x' = f(t, x, u, P), with the inputs u0 at t, um at t + dt/2 (the second and third stages)
    and u1 at t + dt; returns the new state as a list. Element by element:
    x2 = x + dt/2 k1, x3 = x + dt/2 k2, x4 = x + dt k3, x + dt/6 (k1 + 2 (k2 + k3) + k4)."""
    i: cython.Py_ssize_t
    n: cython.Py_ssize_t = len(x)
    a: cython.double
    b1: cython.double
    b2: cython.double
    b3: cython.double
    b4: cython.double
    hdt: cython.double = 0.5 * dt
    s: cython.double = dt / 6.0
    k1 = _stage(f, t, x, u0, P)
    k2 = _stage(f, t + hdt, _shifted(x, k1, hdt, n), um, P)
    k3 = _stage(f, t + hdt, _shifted(x, k2, hdt, n), um, P)
    k4 = _stage(f, t + dt, _shifted(x, k3, dt, n), u1, P)
    out = [0.0] * n
    for i in range(n):
        a = x[i]
        b1 = k1[i]
        b2 = k2[i]
        b3 = k3[i]
        b4 = k4[i]
        out[i] = a + s * (b1 + 2.0 * (b2 + b3) + b4)
    return out
