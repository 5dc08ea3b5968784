"""Dryden continuous turbulence, MIL-F-8785C section 3.7 (atmospheric disturbances; also in
MIL-HDBK-1797).

Scale lengths and intensities (MIL-F-8785C 3.7, low-altitude figures 10-11), with h
the height above ground in ft and W20 the mean wind speed at 20 ft:

* low altitude, h <= 1000 ft:
  L_w = h,  L_u = L_v = h / (0.177 + 0.000823 h)^1.2,
  sigma_w = 0.1 W20,  sigma_u = sigma_v = sigma_w / (0.177 + 0.000823 h)^0.4;
* medium/high altitude, h >= 2000 ft: L_u = L_v = L_w = 1750 ft and
  sigma_u = sigma_v = sigma_w from the probability-of-exceedance curves of
  MIL-F-8785C figure 7 (light = 1e-2, moderate = 1e-3, severe = 1e-5, the
  correspondence used by MIL-HDBK-1797 and common implementations);
* 1000 ft < h < 2000 ft: each L and sigma interpolated linearly in h between its
  1000 ft and 2000 ft values.

Choices of ours, where the specification says nothing or would misbehave:

* h is floored at 10 ft (3.048 m): L_w = h goes to zero at the ground, which would
  make the vertical channel white noise. The low-altitude curves start there.
* With an explicit W20 instead of a named severity there is no exceedance curve to
  read, so above 1000 ft sigma holds its 1000 ft value, 0.1 W20 for all three axes.
* Figure 7 is read as height above ground (the model is used below ~3 km AGL).

Components are those of the low-altitude model: u along the mean wind, v across it,
w vertical. The rotation to NED is done by the caller (`wind.WindField`), which
knows the mean wind direction.

Forming filters (MIL-F-8785C table, frozen field flown through at airspeed V):
  H_u = sigma_u sqrt(2 L_u/(pi V)) / (1 + (L_u/V) s),
  H_v = sigma_v sqrt(L_v/(pi V)) (1 + sqrt(3) (L_v/V) s) / (1 + (L_v/V) s)^2,  H_w alike.
Their autocorrelations (Hoblit, "Gust loads on aircraft", ch. 4) are
  R_u(tau) = sigma_u^2 exp(-tau/T_u)                 with T_u = L_u / V,
  R_v(tau) = sigma_v^2 (1 - tau/(2 T_v)) exp(-tau/T_v)  with T_v = L_v / V,
so the integral time scale is T_u for u and T_v / 2 for v and w.

Discretisation (exact at any step size): each channel is a linear filter driven by
white noise; its state is advanced over dt by the exact transition matrix Phi and a
Gaussian increment whose covariance is Q = P - Phi P Phi^T, P the stationary
covariance (the exact discrete equivalent of a continuous Gauss-Markov process, so
the variance and autocorrelation are right whatever dt is, unlike a ZOH of
band-limited noise). The states are normalised to unit output variance and the
output is multiplied by the current sigma, so that sigma and L can change with
height every step without a variance transient.

* u: one state z, z' = -z/T + noise; Phi = e^(-r), Q = 1 - e^(-2r), r = dt/T.
* v, w: the filter (1 + sqrt(3) T s)/(1 + T s)^2 as two first-order lags in cascade,
  T z1' = -z1 + noise, T z2' = -z2 + z1, output sqrt(3) z1 + (1 - sqrt(3)) z2.
  Normalised so that P = [[1/2, 1/4], [1/4, 1/4]] (then the output has unit
  variance), Phi = e^(-r) [[1, 0], [r, 1]].

Each step draws five standard normals with one `standard_normal(5)` call on a
`numpy.random.Generator(PCG64(seed))`; the run is reproducible from its seed and the
whole state (five floats and the PCG64 state dict) can be saved and restored exactly.
"""

import math
from bisect import bisect_right
from typing import NamedTuple

import numpy as np

from .errors import ModelInputError, require_finite

FT = 0.3048  # m per ft (exact)
KNOT = 1852.0 / 3600.0  # m/s per knot (exact)

# MIL-F-8785C 3.7: W20 for light / moderate / severe low-altitude turbulence.
SEVERITY_W20 = {"light": 15.0 * KNOT, "moderate": 30.0 * KNOT, "severe": 45.0 * KNOT}

H_FLOOR = 10.0 * FT  # our floor on h for the scale lengths (see module docstring)
H_LOW = 1000.0 * FT  # top of the low-altitude model
H_HIGH = 2000.0 * FT  # bottom of the medium/high-altitude model
L_HIGH = 1750.0 * FT  # MIL-F-8785C medium/high-altitude scale length

# MIL-F-8785C figure 7, rms turbulence intensity (ft/s) versus altitude (ft) for the
# probabilities of exceedance 1e-2 (light), 1e-3 (moderate), 1e-5 (severe).
_POE_ALTITUDE_FT = (500.0, 1750.0, 3750.0, 7500.0, 15000.0, 25000.0, 35000.0, 45000.0,
                    55000.0, 65000.0, 75000.0, 80000.0)
_POE_SIGMA_FT_S = {
    "light": (4.2, 3.6, 3.3, 1.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    "moderate": (6.6, 6.9, 7.4, 6.7, 4.6, 2.7, 0.4, 0.0, 0.0, 0.0, 0.0, 0.0),
    "severe": (11.8, 13.0, 16.0, 15.1, 11.6, 9.7, 8.1, 8.2, 7.9, 4.9, 3.2, 2.1),
}
_POE_ALTITUDE_M = tuple(a * FT for a in _POE_ALTITUDE_FT)
_POE_SIGMA_M_S = {k: tuple(s * FT for s in v) for k, v in _POE_SIGMA_FT_S.items()}

_SQRT3 = math.sqrt(3.0)
_C1, _C2 = _SQRT3, 1.0 - _SQRT3  # output row of the normalised second-order filter
# Cholesky factor of the stationary covariance P = [[1/2, 1/4], [1/4, 1/4]]
_P_L11, _P_L21, _P_L22 = math.sqrt(0.5), 0.25 / math.sqrt(0.5), math.sqrt(0.125)

N_STATES = 5  # u: 1, v: 2, w: 2
ZETA_LIMIT = 1.0e3  # a unit-variance state beyond this is corrupt, not unlucky


class DrydenParameters(NamedTuple):
    """Intensities (m/s) and scale lengths (m) of the three Dryden channels."""

    sigma_u: float
    sigma_v: float
    sigma_w: float
    L_u: float
    L_v: float
    L_w: float


def high_altitude_sigma(h, severity):
    """MIL-F-8785C figure 7 intensity (m/s) for `severity` at height h (m), linear
    interpolation between the figure's altitudes, held outside them."""
    xs, ys = _POE_ALTITUDE_M, _POE_SIGMA_M_S[severity]
    if h <= xs[0]:
        return ys[0]
    if h >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, h) - 1
    f = (h - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + f * (ys[i + 1] - ys[i])


def _low_altitude(h, w20):
    """MIL-F-8785C low-altitude (sigma_u, sigma_w, L_u, L_w), h in m (>= floor)."""
    h_ft = h / FT
    k = 0.177 + 0.000823 * h_ft
    sigma_w = 0.1 * w20
    return sigma_w / k**0.4, sigma_w, h / k**1.2, h


def dryden_parameters(h, w20, severity=None):
    """Dryden intensities and scale lengths at height `h` (m above ground).

    `w20` (m/s) is the wind speed at 20 ft that sets the low-altitude intensity;
    `severity` ('light', 'moderate', 'severe' or None) selects the exceedance curve
    used at and above 2000 ft. With severity None sigma holds its 1000 ft value above
    1000 ft. See the module docstring for the formulas and the 10 ft floor.
    """
    h = max(h, H_FLOOR)
    if h <= H_LOW:
        su, sw, lu, lw = _low_altitude(h, w20)
        return DrydenParameters(su, su, sw, lu, lu, lw)
    if h >= H_HIGH:
        s = 0.1 * w20 if severity is None else high_altitude_sigma(h, severity)
        return DrydenParameters(s, s, s, L_HIGH, L_HIGH, L_HIGH)
    # 1000-2000 ft: linear in h between the two models (MIL-F-8785C 3.7)
    su0, sw0, lu0, lw0 = _low_altitude(H_LOW, w20)
    s_2000 = 0.1 * w20 if severity is None else high_altitude_sigma(H_HIGH, severity)
    f = (h - H_LOW) / (H_HIGH - H_LOW)
    su = su0 + f * (s_2000 - su0)
    sw = sw0 + f * (s_2000 - sw0)
    lu = lu0 + f * (L_HIGH - lu0)
    lw = lw0 + f * (L_HIGH - lw0)
    return DrydenParameters(su, su, sw, lu, lu, lw)


def first_order_step(r):
    """Exact transition (phi, q) of the unit-variance first-order channel over
    r = dt/T correlation times: z_next = phi z + q n, n ~ N(0, 1)."""
    return math.exp(-r), math.sqrt(-math.expm1(-2.0 * r))


def second_order_step(r):
    """Exact transition of the normalised second-order (Dryden v/w) channel over
    r = dt/T: returns (e, e r, l11, l21, l22) with
    z1_next = e z1 + l11 n1, z2_next = e r z1 + e z2 + l21 n1 + l22 n2,
    where [[l11, 0], [l21, l22]] is the Cholesky factor of Q = P - Phi P Phi^T."""
    e = math.exp(-r)
    e2 = e * e
    one_m_e2 = -math.expm1(-2.0 * r)
    q11 = 0.5 * one_m_e2
    q12 = 0.25 * one_m_e2 - 0.5 * e2 * r
    q22 = 0.25 * one_m_e2 - 0.5 * e2 * r * (r + 1.0)
    l11 = math.sqrt(q11)
    l21 = q12 / l11
    if r < 1.0e-4:
        # The Schur complement q22 - l21^2 = r^3/12 (1 - r + O(r^2)) is a difference of
        # O(r) numbers; its series is more accurate than the subtraction for tiny r.
        l22 = math.sqrt(r * r * r * (1.0 - r) / 12.0)
    else:
        l22 = math.sqrt(max(q22 - l21 * l21, 0.0))
    return e, e * r, l11, l21, l22


def _require_int(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, int):
        raise ModelInputError(f"{name} = {value!r} is not an integer")
    if not (lo <= value <= hi):
        raise ModelInputError(f"{name} = {value} is outside the allowed range [{lo}, {hi}]")
    return value


def validate_pcg64_state(state):
    """Check a `PCG64.state` dict from an untrusted source; return a clean copy.

    Only the documented structure is accepted: {'bit_generator': 'PCG64',
    'state': {'state': int, 'inc': odd int}, 'has_uint32': 0 or 1, 'uinteger': int}.
    """
    if not isinstance(state, dict):
        raise ModelInputError(f"random generator state must be a dict, got {type(state).__name__}")
    expected = {"bit_generator", "state", "has_uint32", "uinteger"}
    if set(state) != expected:
        raise ModelInputError(
            f"random generator state has keys {sorted(state)}; expected {sorted(expected)}"
        )
    if state["bit_generator"] != "PCG64":
        raise ModelInputError(
            f"random generator state bit_generator = {state['bit_generator']!r}; expected 'PCG64'"
        )
    inner = state["state"]
    if not isinstance(inner, dict) or set(inner) != {"state", "inc"}:
        raise ModelInputError(
            f"random generator state['state'] = {inner!r}; expected a dict with keys 'state', 'inc'"
        )
    s = _require_int("random generator state['state']['state']", inner["state"], 0, 2**128 - 1)
    inc = _require_int("random generator state['state']['inc']", inner["inc"], 0, 2**128 - 1)
    if inc % 2 != 1:
        raise ModelInputError(f"random generator increment inc = {inc} is even; PCG64 increments are odd")
    has = _require_int("random generator state['has_uint32']", state["has_uint32"], 0, 1)
    uint = _require_int("random generator state['uinteger']", state["uinteger"], 0, 2**32 - 1)
    return {"bit_generator": "PCG64", "state": {"state": s, "inc": inc},
            "has_uint32": has, "uinteger": uint}


def validate_zeta(zeta):
    """Check the five normalised filter states; return them as a list of floats."""
    if not isinstance(zeta, (list, tuple)) or len(zeta) != N_STATES:
        raise ModelInputError(f"turbulence filter state must be a list of {N_STATES} numbers, got {zeta!r}")
    out = []
    for i, z in enumerate(zeta):
        if isinstance(z, bool) or not isinstance(z, (int, float)):
            raise ModelInputError(f"turbulence filter state[{i}] = {z!r} is not a number")
        z = require_finite(f"turbulence filter state[{i}]", z)
        if abs(z) > ZETA_LIMIT:
            raise ModelInputError(
                f"turbulence filter state[{i}] = {z} exceeds {ZETA_LIMIT} (the states have unit variance)"
            )
        out.append(z)
    return out


def validate_seed(seed):
    """A seed for `numpy.random.PCG64`: a non-negative integer."""
    return _require_int("seed", seed, 0, 2**128 - 1)


class DrydenTurbulence:
    """Dryden turbulence in the along-wind/cross-wind/vertical frame (u, v, w).

    All state is explicit: `zeta` (five normalised filter states: u, v1, v2, w1, w2)
    and the PCG64 generator. `w20` (m/s) sets the intensity; 0 switches turbulence
    off (then no random numbers are drawn and the output is exactly zero).
    """

    def __init__(self, w20, severity=None, seed=0):
        self.w20 = require_finite("turbulence W20", w20)
        if self.w20 < 0.0:
            raise ModelInputError(f"turbulence W20 = {self.w20} m/s is negative; expected >= 0")
        if severity is not None and severity not in _POE_SIGMA_FT_S:
            raise ModelInputError(
                f"turbulence severity = {severity!r}; expected one of {sorted(_POE_SIGMA_FT_S)} or None"
            )
        self.severity = severity
        self.active = self.w20 > 0.0
        self.reset(seed)

    def reset(self, seed):
        """Restart the generator from `seed` and draw the filter states from their
        stationary distribution, so that statistics hold from the first step."""
        self._rng = np.random.Generator(np.random.PCG64(validate_seed(seed)))
        if self.active:
            n0, n1, n2, n3, n4 = self._rng.standard_normal(N_STATES).tolist()
            self.zeta = [n0, _P_L11 * n1, _P_L21 * n1 + _P_L22 * n2,
                         _P_L11 * n3, _P_L21 * n3 + _P_L22 * n4]
        else:
            self.zeta = [0.0] * N_STATES

    def parameters(self, h):
        """DrydenParameters at height h (m above ground)."""
        return dryden_parameters(h, self.w20, self.severity)

    def output(self, params):
        """(u, v, w) in m/s from the current state and the given parameters."""
        z = self.zeta
        return (params.sigma_u * z[0],
                params.sigma_v * (_C1 * z[1] + _C2 * z[2]),
                params.sigma_w * (_C1 * z[3] + _C2 * z[4]))

    def advance(self, dt, h, airspeed):
        """Advance the filters by dt (s) at height h (m AGL) and airspeed V (m/s),
        with sigma and L frozen at their values at h over the step; return (u, v, w)."""
        if not self.active:
            return 0.0, 0.0, 0.0
        params = dryden_parameters(h, self.w20, self.severity)
        n0, n1, n2, n3, n4 = self._rng.standard_normal(N_STATES).tolist()
        z = self.zeta
        phi, q = first_order_step(dt * airspeed / params.L_u)
        z0 = phi * z[0] + q * n0
        e, er, l11, l21, l22 = second_order_step(dt * airspeed / params.L_v)
        z1 = e * z[1] + l11 * n1
        z2 = er * z[1] + e * z[2] + l21 * n1 + l22 * n2
        e, er, l11, l21, l22 = second_order_step(dt * airspeed / params.L_w)
        z3 = e * z[3] + l11 * n3
        z4 = er * z[3] + e * z[4] + l21 * n3 + l22 * n4
        self.zeta = [z0, z1, z2, z3, z4]
        return self.output(params)

    def get_state(self):
        """{'zeta': [5 floats], 'rng': PCG64 state dict}: plain JSON-serialisable values."""
        return {"zeta": list(self.zeta), "rng": self._rng.bit_generator.state}

    def set_state(self, state):
        """Restore a state from `get_state`, after validating every field."""
        if not isinstance(state, dict) or set(state) != {"zeta", "rng"}:
            raise ModelInputError(
                f"turbulence state must be a dict with keys 'rng', 'zeta', got {state!r:.200}"
            )
        zeta = validate_zeta(state["zeta"])
        rng_state = validate_pcg64_state(state["rng"])
        bit_generator = np.random.PCG64()
        try:
            bit_generator.state = rng_state
        except (TypeError, ValueError) as exc:  # numpy's own check, should not trigger
            raise ModelInputError(f"random generator state rejected: {exc}") from None
        self._rng = np.random.Generator(bit_generator)
        self.zeta = zeta
