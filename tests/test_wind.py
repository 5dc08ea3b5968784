"""Wind and turbulence (models/wind.py, models/turbulence.py).

Sources of the facts asserted: MIL-F-8785C 3.7 (log shear, Dryden scale lengths,
intensities, forming filters, 1-cosine gust, figure 7 exceedance intensities), the NASA
parawing study (seed 001: profile A reaches 7.9 m/s at 609.6 m, D nearly calm near the
ground), reference-data.md ("7.9 m/s at 609.6 m corresponds to W20 of about 4.1 m/s"), and
the package's documented conventions (wind_from, NED, h above ground).
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from parafoil_cosim.models import turbulence as turb
from parafoil_cosim.models.atmosphere import atmosphere
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.wind import (
    PROFILE_NAMES,
    DiscreteGust,
    WindConfig,
    WindField,
    load_wind_table,
    log_wind_speed,
    one_minus_cosine,
    shortest_arc_deg,
)

DATA = Path(__file__).parent / "data"
FT = 0.3048
KT = 1852.0 / 3600.0


def field(**kw):
    return WindField(WindConfig(**kw))


def horizontal_speed(w):
    return math.hypot(w[0], w[1])


# ----------------------------------------------------------------------- conventions
def test_wind_from_north_blows_toward_south():
    w = field(profile="constant", wind_speed=5.0, wind_from=0.0).mean_wind(100.0)
    assert w[0] == pytest.approx(-5.0) and w[1] == pytest.approx(0.0, abs=1e-12) and w[2] == 0.0


def test_wind_from_east_blows_toward_west():
    w = field(profile="constant", wind_speed=5.0, wind_from=math.pi / 2).mean_wind(100.0)
    assert w[1] == pytest.approx(-5.0) and w[0] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("profile, kw", [
    ("calm", {}), ("constant", {"wind_speed": 3.0, "wind_from": 1.0}),
    ("log", {"wind_speed": 4.0, "wind_from": 2.0}), ("A", {"wind_from": 0.3}),
    ("B", {}), ("C", {}), ("D", {"wind_from": 5.0}),
    ("table", {"table_file": DATA / "wind_table_ok.csv"}),
])
def test_mean_profiles_are_horizontal(profile, kw):
    f = field(profile=profile, **kw)
    for h in (0.0, 1.0, 10.0, 100.0, 609.6, 2000.0):
        assert f.mean_wind(h)[2] == 0.0


def test_calm_is_zero_everywhere():
    f = field(profile="calm")
    for h in (0.0, 50.0, 3000.0):
        assert max(map(abs, f.mean_wind(h))) == 0.0


# ----------------------------------------------------------------------- log shear
def test_log_profile_gives_w20_at_20_ft():
    """MIL-F-8785C: u(20 ft) = W20 by construction of ln(h/z0)/ln(20/z0)."""
    assert log_wind_speed(20 * FT, 6.0) == pytest.approx(6.0, rel=1e-12)
    assert log_wind_speed(20 * FT, 6.0, z0=2.0 * FT) == pytest.approx(6.0, rel=1e-12)


def test_log_profile_follows_the_mil_form_above_3_ft():
    z0 = 0.15  # ft, MIL-F-8785C terminal phases
    for h_ft in (3.0, 10.0, 100.0, 1000.0):
        expect = 5.0 * math.log(h_ft / z0) / math.log(20.0 / z0)
        assert log_wind_speed(h_ft * FT, 5.0) == pytest.approx(expect, rel=1e-12)


def test_log_profile_below_3_ft_is_finite_continuous_and_zero_at_the_ground():
    """Documented floor: linear from u(3 ft) to zero at h = 0; never the log of h <= z0."""
    u3 = log_wind_speed(3 * FT, 5.0)
    assert log_wind_speed(0.0, 5.0) == 0.0
    for h in (1e-12, 0.01, 0.15 * FT, 1.0 * FT, 2.999 * FT):
        u = log_wind_speed(h, 5.0)
        assert math.isfinite(u) and 0.0 <= u <= u3
    assert log_wind_speed(3 * FT - 1e-9, 5.0) == pytest.approx(u3, rel=1e-8)
    assert log_wind_speed(1.5 * FT, 5.0) == pytest.approx(u3 / 2, rel=1e-12)


def test_log_profile_in_wind_field_is_monotonic_in_height():
    f = field(profile="log", wind_speed=4.0, wind_from=0.0)
    speeds = [horizontal_speed(f.mean_wind(h)) for h in np.linspace(0.0, 1000.0, 501)]
    assert all(b >= a for a, b in zip(speeds, speeds[1:]))


@pytest.mark.parametrize("z0", [0.0, -0.1, 3 * FT, float("nan")])
def test_log_profile_rejects_bad_roughness(z0):
    with pytest.raises(ModelInputError, match="z0"):
        WindConfig(profile="log", wind_speed=4.0, z0=z0)


# ----------------------------------------------------------------------- NASA A-D
def _speed(profile, h):
    return horizontal_speed(field(profile=profile).mean_wind(h))


def test_profile_a_reaches_7_9_m_s_at_the_609_6_m_start_altitude():
    """Seed 001: winds up to 26 ft/s (7.9 m/s) at 2000 ft (609.6 m)."""
    assert _speed("A", 609.6) == pytest.approx(7.9, abs=1e-9)


def test_profile_a_is_the_log_shear_with_w20_about_4_1_m_s():
    """reference-data.md: 7.9 m/s at 609.6 m corresponds to W20 of about 4.1 m/s
    (MIL-F-8785C log form, z0 = 0.15 ft), which is how profile A is documented."""
    w20 = 7.9 / (math.log(2000 / 0.15) / math.log(20 / 0.15))
    assert w20 == pytest.approx(4.1, abs=0.05)
    assert _speed("A", 20 * FT) == pytest.approx(w20, abs=2e-3)
    for h_ft in (10, 30, 50, 100, 200, 300, 500, 750, 1000, 1500):
        expect = w20 * math.log(h_ft / 0.15) / math.log(20 / 0.15)
        assert _speed("A", h_ft * FT) == pytest.approx(expect, abs=2e-3)  # table rounded to mm/s


def test_profiles_b_and_c_are_a_scaled_down():
    for h in np.linspace(0.0, 700.0, 141):
        a = _speed("A", h)
        assert _speed("B", h) == pytest.approx(0.75 * a, abs=2e-3)
        assert _speed("C", h) == pytest.approx(0.50 * a, abs=2e-3)


def test_profile_d_is_nearly_calm_near_the_ground():
    """Seed 001: wind D 'very nearly zero' at low altitude; here: under 1 m/s below 10 m."""
    for h in np.linspace(0.0, 10.0, 101):
        assert _speed("D", h) < 1.0
    assert _speed("D", 9.144) < 0.1  # 30 ft, where the study's runs end


def test_profiles_decrease_in_magnitude_from_a_to_d():
    """Seed 001: 'scaled in decreasing magnitude from A to D'."""
    for h in np.linspace(0.5, 700.0, 200):
        a, b, c, d = (_speed(p, h) for p in "ABCD")
        assert a > b > c > d >= 0.0


def test_profiles_hold_the_top_value_above_the_table():
    for p in "ABCD":
        assert _speed(p, 1000.0) == _speed(p, 609.6) == _speed(p, 5000.0)


def test_profiles_interpolate_linearly_between_table_rows():
    mid = _speed("A", (152.4 + 228.6) / 2)
    assert mid == pytest.approx((_speed("A", 152.4) + _speed("A", 228.6)) / 2, rel=1e-12)


def test_profile_direction_is_wind_from_at_all_heights():
    f = field(profile="B", wind_from=math.radians(225.0))  # from south-west: blows NE
    for h in (5.0, 100.0, 600.0):
        n, e, _ = f.mean_wind(h)
        assert n > 0 and e > 0 and n == pytest.approx(e, rel=1e-12)


def test_profile_names_are_case_insensitive_for_a_to_d():
    assert WindConfig(profile="a").profile == "A"


# ----------------------------------------------------------------------- user table
def test_table_values_at_its_rows():
    f = field(profile="table", table_file=DATA / "wind_table_ok.csv")
    for h, speed, frm in ((10.0, 2.0, 350.0), (100.0, 6.0, 10.0), (300.0, 8.0, 90.0)):
        n, e, d = f.mean_wind(h)
        assert horizontal_speed((n, e)) == pytest.approx(speed, rel=1e-12)
        assert n == pytest.approx(-speed * math.cos(math.radians(frm)), abs=1e-12)
        assert e == pytest.approx(-speed * math.sin(math.radians(frm)), abs=1e-12)


def test_table_direction_interpolates_along_the_shortest_arc_through_north():
    """350 deg to 10 deg passes through 0 deg (north), not through 180 deg."""
    f = field(profile="table", table_file=DATA / "wind_table_ok.csv")
    n, e, _ = f.mean_wind(55.0)  # half-way between the 10 m and 100 m rows
    assert horizontal_speed((n, e)) == pytest.approx(4.0, rel=1e-12)
    assert n == pytest.approx(-4.0, rel=1e-12) and e == pytest.approx(0.0, abs=1e-12)
    assert shortest_arc_deg(350.0, 10.0, 0.25) == pytest.approx(355.0)
    assert shortest_arc_deg(10.0, 350.0, 0.5) == pytest.approx(0.0, abs=1e-12)
    assert shortest_arc_deg(90.0, 270.0, 0.5) == pytest.approx(0.0, abs=1e-12)  # documented tie rule


def test_table_holds_end_rows_outside_its_heights():
    f = field(profile="table", table_file=DATA / "wind_table_ok.csv")
    assert f.mean_wind(0.0) == pytest.approx(f.mean_wind(10.0))
    assert f.mean_wind(2000.0) == pytest.approx(f.mean_wind(300.0))


def test_table_accepts_columns_in_any_order_blank_lines_and_spaces():
    t = load_wind_table(DATA / "wind_table_reordered.csv")
    assert t.heights == (0.0, 50.0) and t.speeds == (1.0, 3.0) and t.from_deg == (270.0, 270.0)


@pytest.mark.parametrize("name, fragments", [
    ("wind_table_nonmonotonic.csv", ["wind_table_nonmonotonic.csv", "line 4", "height_m = 80.0"]),
    ("wind_table_nan.csv", ["wind_table_nan.csv", "line 3", "speed_m_s", "'nan'"]),
    ("wind_table_negative_speed.csv", ["wind_table_negative_speed.csv", "line 3", "-2.5"]),
    ("wind_table_missing_column.csv", ["wind_table_missing_column.csv", "missing ['from_deg']"]),
    ("wind_table_one_row.csv", ["wind_table_one_row.csv", "1 data row", "at least 2"]),
    ("wind_table_no_header.csv", ["wind_table_no_header.csv", "line 1", "header"]),
    ("wind_table_not_a_number.csv", ["wind_table_not_a_number.csv", "line 2", "from_deg", "'north'"]),
    ("no_such_file.csv", ["no_such_file.csv", "cannot be read"]),
])
def test_broken_table_is_an_error_naming_file_row_and_value(name, fragments):
    with pytest.raises(ModelInputError) as err:
        WindField(WindConfig(profile="table", table_file=DATA / name))
    for frag in fragments:
        assert frag in str(err.value)


# ----------------------------------------------------------------------- gust
def test_one_minus_cosine_gust_shape_mil_f_8785c():
    """v = (Vm/2)(1 - cos(pi x/dm)) on 0 <= x <= 2 dm: 0 at the ends, Vm at x = dm."""
    dm = 30.0
    assert one_minus_cosine(-1e-9, dm) == 0.0
    assert one_minus_cosine(0.0, dm) == 0.0
    assert one_minus_cosine(dm / 2, dm) == pytest.approx(0.5)
    assert one_minus_cosine(dm, dm) == pytest.approx(1.0)
    assert one_minus_cosine(1.5 * dm, dm) == pytest.approx(0.5)
    assert one_minus_cosine(2 * dm, dm) == pytest.approx(0.0, abs=1e-15)
    assert one_minus_cosine(2 * dm + 1e-9, dm) == 0.0


def test_gust_in_time_uses_the_distance_flown_at_airspeed():
    """x = V (t - t_start): with V = 10 m/s and dm = 50 m the peak is 5 s after the start."""
    g = DiscreteGust((0.0, 3.0, -1.0), length_m=50.0, t_start=20.0)
    f = field(profile="calm", gust=g, airspeed=10.0)
    assert f.gust(19.99) == (0.0, 0.0, 0.0)
    assert f.gust(25.0) == pytest.approx((0.0, 3.0, -1.0))
    assert f.gust(22.5) == pytest.approx((0.0, 1.5, -0.5))
    assert f.gust(30.0) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    assert f.gust(31.0) == (0.0, 0.0, 0.0)
    assert f.sample(25.0, 100.0) == pytest.approx((0.0, 3.0, -1.0))


def test_gust_from_speed_and_direction_follows_the_wind_from_convention():
    g = DiscreteGust.from_speed_direction(4.0, wind_from=0.0, length_m=20.0, vertical=-2.0)
    assert g.amplitude_ned == pytest.approx((-4.0, 0.0, -2.0))
    gm = DiscreteGust.from_mapping({"speed": 4.0, "wind_from": math.pi / 2, "length_m": 20.0})
    assert gm.amplitude_ned == pytest.approx((0.0, -4.0, 0.0))


def test_gust_adds_to_the_mean_wind_in_step():
    g = DiscreteGust((1.0, 0.0, 0.0), length_m=13.0, t_start=0.0)
    f = field(profile="constant", wind_speed=2.0, wind_from=0.0, gust=g, airspeed=13.0)
    # one second at 13 m/s = one gust length: the peak
    w = f.step(0.0, 1.0, 0.0, 0.0, 50.0)
    assert w == pytest.approx((-2.0 + 1.0, 0.0, 0.0), abs=1e-12)


@pytest.mark.parametrize("kw, match", [
    ({"amplitude_ned": (1.0, 2.0), "length_m": 10.0}, "three numbers"),
    ({"amplitude_ned": (1.0, float("nan"), 0.0), "length_m": 10.0}, r"amplitude_ned\[1\]"),
    ({"amplitude_ned": (1.0, 0.0, 0.0), "length_m": 0.0}, "length_m = 0.0"),
    ({"amplitude_ned": (1.0, 0.0, 0.0), "length_m": 10.0, "t_start": float("inf")}, "t_start"),
])
def test_bad_gust_is_an_error(kw, match):
    with pytest.raises(ModelInputError, match=match):
        DiscreteGust(**kw)


# ----------------------------------------------------------------------- Dryden parameters
def test_dryden_low_altitude_scale_lengths_and_intensities_mil_f_8785c():
    w20 = 30 * KT
    for h_ft in (10.0, 100.0, 500.0, 1000.0):
        k = 0.177 + 0.000823 * h_ft
        p = turb.dryden_parameters(h_ft * FT, w20)
        assert p.L_w == pytest.approx(h_ft * FT, rel=1e-12)
        assert p.L_u == p.L_v == pytest.approx(h_ft / k**1.2 * FT, rel=1e-12)
        assert p.sigma_w == pytest.approx(0.1 * w20, rel=1e-12)
        assert p.sigma_u == p.sigma_v == pytest.approx(0.1 * w20 / k**0.4, rel=1e-12)


def test_dryden_models_meet_at_1000_ft_and_2000_ft():
    """At 1000 ft L_u = L_w = 1000 ft and sigma_u = sigma_w; at 2000 ft L = 1750 ft."""
    p = turb.dryden_parameters(1000 * FT, 10.0, "moderate")
    assert p.L_u == pytest.approx(1000 * FT, rel=1e-3) and p.L_w == pytest.approx(1000 * FT)
    assert p.sigma_u == pytest.approx(p.sigma_w, rel=1e-3)
    q = turb.dryden_parameters(2000 * FT, 10.0, "moderate")
    assert q.L_u == q.L_v == q.L_w == pytest.approx(1750 * FT)
    mid = turb.dryden_parameters(1500 * FT, 10.0, "moderate")
    assert mid.L_w == pytest.approx((1000 + 1750) / 2 * FT)
    assert mid.sigma_w == pytest.approx((p.sigma_w + q.sigma_w) / 2)


def test_severity_levels_set_w20_to_15_30_45_knots():
    """MIL-F-8785C: light/moderate/severe low-altitude turbulence has W20 = 15/30/45 kt."""
    for level, kt in (("light", 15), ("moderate", 30), ("severe", 45)):
        cfg = WindConfig(turbulence=level)
        assert cfg.turbulence_parameters == (pytest.approx(kt * KT), level)
        p = WindField(cfg).turbulence_parameters(50.0)
        assert p.sigma_w == pytest.approx(0.1 * kt * KT)


def test_medium_altitude_intensity_from_exceedance_curves_figure_7():
    """MIL-F-8785C fig. 7 at 1750 / 3750 ft: light 3.6 / 3.3, moderate 6.9 / 7.4,
    severe 13.0 / 16.0 ft/s (probability of exceedance 1e-2, 1e-3, 1e-5)."""
    for level, (s1, s2) in {"light": (3.6, 3.3), "moderate": (6.9, 7.4), "severe": (13.0, 16.0)}.items():
        p = turb.dryden_parameters(2750 * FT, 10.0, level)
        expect = (s1 + s2) / 2 * FT
        assert p.sigma_u == p.sigma_v == p.sigma_w == pytest.approx(expect, rel=1e-12)


def test_explicit_w20_holds_the_1000_ft_intensity_above_1000_ft():
    for h in (400.0, 609.6, 3000.0):
        p = turb.dryden_parameters(h, 8.0)
        assert p.sigma_u == p.sigma_w == pytest.approx(0.8)


def test_scale_lengths_are_floored_at_10_ft():
    assert turb.dryden_parameters(0.0, 5.0) == turb.dryden_parameters(10 * FT, 5.0)


# ----------------------------------------------------------------------- exact discretisation
@pytest.mark.parametrize("r", [1e-7, 1e-5, 1e-3, 0.05, 0.25, 1.0, 7.0])
def test_discrete_filters_preserve_the_stationary_variance_at_any_step(r):
    """Exact discretisation: Phi P Phi^T + Q = P for both channel types."""
    phi, q = turb.first_order_step(r)
    assert phi * phi + q * q == pytest.approx(1.0, abs=1e-14)
    e, er, l11, l21, l22 = turb.second_order_step(r)
    Phi = np.array([[e, 0.0], [er, e]])
    L = np.array([[l11, 0.0], [l21, l22]])
    P = np.array([[0.5, 0.25], [0.25, 0.25]])
    np.testing.assert_allclose(Phi @ P @ Phi.T + L @ L.T, P, rtol=0, atol=1e-14)
    c = np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
    assert c @ P @ c == pytest.approx(1.0, abs=1e-14)  # unit output variance


@pytest.mark.parametrize("r", [0.1, 0.5, 1.0, 2.0, 4.0])
def test_discrete_transition_reproduces_the_dryden_autocorrelation(r):
    """Hoblit / MIL-F-8785C: R_u = exp(-r), R_v = R_w = (1 - r/2) exp(-r), r = V tau / L."""
    phi, _ = turb.first_order_step(r)
    assert phi == pytest.approx(math.exp(-r), rel=1e-14)
    e, er, *_ = turb.second_order_step(r)
    Phi = np.array([[e, 0.0], [er, e]])
    P = np.array([[0.5, 0.25], [0.25, 0.25]])
    c = np.array([math.sqrt(3.0), 1.0 - math.sqrt(3.0)])
    assert c @ Phi @ P @ c == pytest.approx((1 - r / 2) * math.exp(-r), abs=1e-14)


# ----------------------------------------------------------------------- turbulence statistics
def _run(f, h, dt, n):
    out = np.empty((n, 3))
    t, step = 0.0, f.step
    for k in range(n):
        out[k] = step(t, dt, 0.0, 0.0, h)
        t += dt
    return out


def _acf(x, max_lag):
    x = x - x.mean()
    n = len(x)
    v = x @ x / n
    return np.array([x[: n - k] @ x[k:] / (n - k) / v for k in range(max_lag + 1)])


def test_dryden_statistics_at_medium_altitude_match_the_specification():
    """h = 1000 m (above 2000 ft), moderate: sigma from MIL-F-8785C fig. 7 (6.9 ft/s at
    1750 ft, 7.4 ft/s at 3750 ft, linear), L = 1750 ft for all axes; airspeed 13 m/s.
    The integral time scale is L/V for u and L/(2V) for v, w (Dryden autocorrelations); it is
    estimated over the lag window 0..6T with the trapezoidal rule, and compared with the
    specified autocorrelation integrated over the same window by the same rule (that
    reference is L/V within 1 % for u and L/(2V) within 3.5 % for v, w: the window cuts off
    the negative lobe of the lateral correlation, and the rule's step is T/4).
    600 000 steps of T/4 = 150 000 correlation times; seed fixed, so deterministic."""
    V, h = 13.0, 1000.0
    T = 1750 * FT / V
    dt = T / 4
    sigma = (6.9 + (7.4 - 6.9) * (h / FT - 1750) / 2000) * FT
    out = _run(field(profile="calm", turbulence="moderate", seed=2024, airspeed=V), h, dt, 600_000)
    lags = np.arange(25) * dt  # to 6 T
    trap = np.full(25, dt)
    trap[[0, -1]] = dt / 2
    spec = {0: np.exp(-lags / T), 1: (1 - lags / (2 * T)) * np.exp(-lags / T)}
    spec[2] = spec[1]
    for j, scale in ((0, T), (1, T / 2), (2, T / 2)):  # calm: u north, v east, w down
        x = out[:, j]
        assert abs(x.mean()) < 0.02 * sigma
        assert x.var() == pytest.approx(sigma**2, rel=0.03)
        rho = _acf(x, 24)
        assert trap @ spec[j] == pytest.approx(scale, rel=0.01 if j == 0 else 0.035)
        assert trap @ rho == pytest.approx(trap @ spec[j], rel=0.04)
        np.testing.assert_allclose(rho[[2, 4, 8]], spec[j][[2, 4, 8]], atol=0.01)


def test_dryden_statistics_at_low_altitude_along_wind_axes():
    """h = 150 m, W20 = 10 m/s, mean wind 5 m/s from the east (u axis toward the west,
    v toward the north, w down). MIL-F-8785C low altitude: sigma_w = 0.1 W20,
    sigma_u = sigma_v = sigma_w/(0.177 + 0.000823 h)^0.4, L_u = h/(0.177 + 0.000823 h)^1.2,
    L_w = h (h in ft). Correlation time of u from the lag-one autocorrelation exp(-dt V/L_u)."""
    V, h, w20 = 13.0, 150.0, 10.0
    h_ft = h / FT
    k = 0.177 + 0.000823 * h_ft
    sigma_w, sigma_u = 0.1 * w20, 0.1 * w20 / k**0.4
    T_u, T_w = h_ft / k**1.2 * FT / V, h / V
    dt = T_w / 2
    f = field(profile="constant", wind_speed=5.0, wind_from=math.pi / 2, turbulence_w20=w20,
              seed=7, airspeed=V)
    out = _run(f, h, dt, 300_000)
    u = -(out[:, 1] - (-5.0))  # along-wind = toward the west = -east
    v = out[:, 0]
    w = out[:, 2]
    assert u.var() == pytest.approx(sigma_u**2, rel=0.03)
    assert v.var() == pytest.approx(sigma_u**2, rel=0.03)
    assert w.var() == pytest.approx(sigma_w**2, rel=0.03)
    rho_u = _acf(u, 1)[1]
    assert -dt / math.log(rho_u) == pytest.approx(T_u, rel=0.03)
    assert _acf(w, 1)[1] == pytest.approx((1 - 0.5 / 2) * math.exp(-0.5), abs=0.01)
    assert abs(np.corrcoef(u, w)[0, 1]) < 0.01  # independent channels


# ----------------------------------------------------------------------- reproducibility
def test_same_seed_gives_the_same_sequence_and_different_seeds_differ():
    a = _run(field(profile="A", turbulence="light", seed=11), 300.0, 0.01, 500)
    b = _run(field(profile="A", turbulence="light", seed=11), 300.0, 0.01, 500)
    c = _run(field(profile="A", turbulence="light", seed=12), 300.0, 0.01, 500)
    assert np.array_equal(a, b)
    assert not np.any(a == c)


def test_reset_restarts_the_sequence():
    f = field(profile="calm", turbulence="severe", seed=3)
    a = _run(f, 50.0, 0.01, 200)
    f.reset()
    assert f.time == 0.0
    assert np.array_equal(_run(f, 50.0, 0.01, 200), a)
    f.reset(seed=4)
    assert not np.array_equal(_run(f, 50.0, 0.01, 200), a)


def test_zero_turbulence_gives_exactly_the_mean_wind_plus_gust():
    g = DiscreteGust((0.5, -0.5, 0.2), length_m=20.0, t_start=0.3)
    for kw in ({"turbulence": "none"}, {"turbulence_w20": 0.0}):
        f = field(profile="log", wind_speed=4.0, wind_from=1.0, gust=g, **kw)
        t = 0.0
        for k in range(400):  # the gust is over at 0.3 + 2 * 20/13 = 3.38 s
            h = 200.0 - 0.4 * k
            w = f.step(t, 0.01, 1.0, 2.0, h)
            t += 0.01
            assert w == f.sample(t, h)
        assert f.step(t, 0.01, 0.0, 0.0, 5.0) == f.mean_wind(5.0)


def test_current_wind_reads_without_advancing():
    f = field(profile="constant", wind_speed=3.0, wind_from=0.5, turbulence="moderate", seed=5)
    w = f.step(0.0, 0.01, 0.0, 0.0, 80.0)
    assert f.current_wind(0.0, 0.0, 80.0) == w
    assert f.current_wind(0.0, 0.0, 80.0) == w


# ----------------------------------------------------------------------- state capture
def test_save_step_restore_step_gives_identical_outputs_bit_for_bit():
    f = field(profile="table", table_file=DATA / "wind_table_ok.csv", turbulence="moderate", seed=99,
              gust=DiscreteGust((1.0, 1.0, 0.0), 40.0, 1.5))
    _run(f, 120.0, 0.01, 137)
    saved = json.dumps(f.get_state())  # plain JSON, no pickling
    t0 = f.time

    def continue_run(g):
        t, out = t0, []
        for k in range(400):
            out.append(g.step(t, 0.01, 0.0, 0.0, 120.0 - 0.1 * k))
            t += 0.01
        return out

    first = continue_run(f)
    f.set_state(json.loads(saved))
    assert f.time == t0
    assert continue_run(f) == first
    other = WindField(f.config)  # a fresh instance restored from the same bytes
    other.set_state(json.loads(saved))
    assert continue_run(other) == first


def _good_state():
    f = field(profile="calm", turbulence="light", seed=1)
    f.step(0.0, 0.01, 0.0, 0.0, 10.0)
    return json.loads(json.dumps(f.get_state()))


def _mutations():
    def put(path, value):
        def m(s):
            d = s
            for key in path[:-1]:
                d = d[key]
            d[path[-1]] = value
            return s
        return m

    def drop(key):
        def m(s):
            del s[key]
            return s
        return m

    return [
        ("not a dict", lambda s: [1, 2], "must be a dict"),
        ("missing key", drop("time"), "keys"),
        ("extra key", put(("extra",), 1), "keys"),
        ("wrong model", put(("model",), "Dynamics"), "model"),
        ("wrong version", put(("version",), 2), "version"),
        ("time NaN", put(("time",), float("nan")), "time"),
        ("time string", put(("time",), "0.5"), "time"),
        ("zeta short", put(("turbulence", "zeta"), [0.0, 0.0]), "5 numbers"),
        ("zeta NaN", put(("turbulence", "zeta"), [0.0, float("nan"), 0.0, 0.0, 0.0]), r"state\[1\]"),
        ("zeta string", put(("turbulence", "zeta"), [0.0, 0.0, "x", 0.0, 0.0]), r"state\[2\]"),
        ("zeta huge", put(("turbulence", "zeta"), [1e300, 0.0, 0.0, 0.0, 0.0]), "exceeds"),
        ("rng other", put(("turbulence", "rng", "bit_generator"), "MT19937"), "PCG64"),
        ("rng negative", put(("turbulence", "rng", "state", "state"), -1), "outside"),
        ("rng even inc", put(("turbulence", "rng", "state", "inc"), 2), "even"),
        ("rng float", put(("turbulence", "rng", "state", "state"), 1.5), "not an integer"),
        ("rng has_uint32", put(("turbulence", "rng", "has_uint32"), 2), "has_uint32"),
        ("rng not dict", put(("turbulence", "rng"), "seed=1"), "must be a dict"),
        ("turbulence not dict", put(("turbulence",), None), "turbulence state"),
    ]


@pytest.mark.parametrize("label, mutate, match", _mutations(), ids=[m[0] for m in _mutations()])
def test_malformed_state_is_a_clear_error_and_changes_nothing(label, mutate, match):
    f = field(profile="calm", turbulence="light", seed=1)
    before = f.get_state()
    with pytest.raises(ModelInputError, match=match):
        f.set_state(mutate(_good_state()))
    assert f.get_state() == before


# ----------------------------------------------------------------------- air data
def test_air_data_uses_field_elevation_and_dT():
    f = field(profile="calm", field_elevation=1200.0, dT=-5.0)
    assert f.air_data(300.0) == atmosphere(1500.0, dT=-5.0)


# ----------------------------------------------------------------------- bad input
def test_unknown_profile_name_lists_the_allowed_names():
    with pytest.raises(ModelInputError) as err:
        WindConfig(profile="E")
    msg = str(err.value)
    assert "'E'" in msg and all(name in msg for name in PROFILE_NAMES)


@pytest.mark.parametrize("h", [-0.1, float("nan"), float("-inf")])
def test_bad_height_is_an_error_naming_it(h):
    f = field(profile="A", turbulence="light")
    with pytest.raises(ModelInputError, match="height above ground h"):
        f.step(0.0, 0.01, 0.0, 0.0, h)
    with pytest.raises(ModelInputError, match="height above ground h"):
        f.mean_wind(h)


@pytest.mark.parametrize("args, match", [
    ((0.0, 0.01, float("nan"), 0.0, 10.0), "position x_n = nan"),
    ((0.0, 0.01, 0.0, float("inf"), 10.0), "position y_e = inf"),
    ((0.0, 0.0, 0.0, 0.0, 10.0), "dt = 0.0"),
    ((0.0, float("nan"), 0.0, 0.0, 10.0), "dt"),
    ((5.0, 0.01, 0.0, 0.0, 10.0), "t = 5.0 s but the wind field is at t = 0.0"),
])
def test_bad_step_arguments_are_errors(args, match):
    f = field(profile="calm", turbulence="light")
    with pytest.raises(ModelInputError, match=match):
        f.step(*args)
    assert f.time == 0.0


def test_step_with_bad_airspeed_is_an_error():
    f = field(profile="calm", turbulence="light")
    with pytest.raises(ModelInputError, match="airspeed = -3.0"):
        f.step(0.0, 0.01, 0.0, 0.0, 10.0, airspeed=-3.0)


@pytest.mark.parametrize("kw, match", [
    ({"profile": "constant"}, "needs wind_speed"),
    ({"profile": "constant", "wind_speed": -1.0}, "wind_speed = -1.0"),
    ({"profile": "log", "wind_speed": float("nan")}, "wind_speed"),
    ({"profile": "A", "wind_speed": 3.0}, "not used by wind profile 'A'"),
    ({"profile": "calm", "wind_from": 1.0}, "not used by wind profile 'calm'"),
    ({"profile": "constant", "wind_speed": 1.0, "wind_from": float("nan")}, "wind_from"),
    ({"profile": "table"}, "needs table_file"),
    ({"profile": "A", "z0": 0.1}, "only used by the 'log' profile"),
    ({"turbulence": "strong"}, "turbulence = 'strong' is unknown"),
    ({"turbulence": "light", "turbulence_w20": 5.0}, "not both"),
    ({"turbulence_w20": -2.0}, "turbulence_w20 = -2.0"),
    ({"seed": -1}, "seed = -1"),
    ({"seed": 1.5}, "seed = 1.5"),
    ({"airspeed": 0.0}, "airspeed = 0.0"),
    ({"field_elevation": -10.0}, "field_elevation = -10.0"),
    ({"dT": float("nan")}, "dT"),
    ({"gust": {"speed": 3.0}}, "DiscreteGust"),
])
def test_bad_configuration_is_an_error_naming_the_value(kw, match):
    with pytest.raises(ModelInputError, match=match):
        WindConfig(**kw)


def test_config_from_mapping_rejects_unknown_keys_and_builds_gusts():
    with pytest.raises(ModelInputError, match="unknown wind setting"):
        WindConfig.from_mapping({"profile": "A", "wind_sped": 3.0})
    cfg = WindConfig.from_mapping({"profile": "A", "wind_from": 0.0,
                                   "gust": {"amplitude_ned": [0.0, 0.0, -2.0], "length_m": 30.0}})
    assert cfg.gust == DiscreteGust((0.0, 0.0, -2.0), 30.0, 0.0)


def test_the_checked_air_data_is_the_standard_atmosphere_and_refuses_air_above_it():
    """`WindField.air_data_checked` (the wind component's per-step air, its height checked
    already) gives the very AirState of `atmosphere(field_elevation + h, dT)` through the
    troposphere, the tropopause and the stratosphere, and where field_elevation + h is above
    the model it refuses by name, as `air_data` does."""
    f = WindField(WindConfig(profile="calm", field_elevation=1500.0, dT=-12.5))
    for h in (0.0, 0.3, 900.0, 9519.0, 9520.0, 12000.0, 18000.0, 30500.0):
        assert f.air_data_checked(h) == atmosphere(1500.0 + h, -12.5)
    with pytest.raises(ModelInputError, match="above the top of the atmosphere model"):
        f.air_data_checked(30500.5)
