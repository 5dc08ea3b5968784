"""Tests of the landing site (models/landing_site.py), its campaign metrics and the
obstacle-aware landing guidance.

The NASA parawing study's primary landing site is the 500 ft by 700 ft by 750 ft (152.4 m by
213.4 m by 228.6 m) grassy triangle formed by three intersecting runways; the three grassy
plots adjacent to it are the acceptable alternate landing area and the runways between the
four plots are obstacles. Its Table I gives the pilot's percent of runs that avoided the
obstacles and that ended in an emergency landing in an alternate site.

Geometry is checked against independent facts (the distance formula, Heron's formula, the
incentre's equal distances to the three sides, hand-placed points); the guidance on closed
loops of the parafoil (tests/closed_loop.py) started low, downwind of the site, so that the
straight glide ends short of the target.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from parafoil_cosim.models.controller import NDIConfig, NDIController
from parafoil_cosim.models.errors import ModelInputError
from parafoil_cosim.models.guidance import LandingConfig, LandingGuidance
from parafoil_cosim.models.landing_site import AREA_CODES, LandingSite
from parafoil_cosim.orchestration import metrics as M
from parafoil_cosim.orchestration.campaign import load_campaign
from parafoil_cosim.orchestration.campaign_report import format_report, summarize
from parafoil_cosim.orchestration.master import Result

from closed_loop import fly

DEG = math.pi / 180.0
FT = 0.3048
TOUCHDOWN = 9.1


def line_distance(p, a, b):
    """Distance of p from the infinite line through a and b (cross product / length)."""
    return abs((b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])) / math.dist(a, b)


def inward_point(site, k, offset, along=0.5):
    """A point at `offset` metres outward (negative: inward) from side k of the triangle,
    at fraction `along` of the side; side k is the one opposite vertex k."""
    v = site.primary
    a, b = v[(k + 1) % 3], v[(k + 2) % 3]
    m = (a[0] + along * (b[0] - a[0]), a[1] + along * (b[1] - a[1]))
    L = math.dist(a, b)
    nrm = ((b[1] - a[1]) / L, -(b[0] - a[0]) / L)
    if nrm[0] * (v[k][0] - m[0]) + nrm[1] * (v[k][1] - m[1]) > 0.0:
        nrm = (-nrm[0], -nrm[1])                                # away from the opposite vertex
    return m[0] + offset * nrm[0], m[1] + offset * nrm[1]


# ----- geometry ------------------------------------------------------------------------------

@pytest.mark.parametrize("orientation_deg", [0.0, 37.0, -120.0])
def test_the_triangle_has_the_studys_sides_and_herons_area(orientation_deg):
    site = LandingSite(100.0, -50.0, orientation=orientation_deg * DEG)
    v = site.primary
    sides = sorted(math.dist(v[i], v[(i + 1) % 3]) for i in range(3))
    assert sides == pytest.approx([500 * FT, 700 * FT, 750 * FT], abs=1e-9)
    a, b, c = sides
    s = 0.5 * (a + b + c)
    heron = math.sqrt(s * (s - a) * (s - b) * (s - c))
    assert site.area == pytest.approx(heron, rel=1e-12)
    shoelace = 0.5 * abs(sum(v[i][0] * v[(i + 1) % 3][1] - v[(i + 1) % 3][0] * v[i][1] for i in range(3)))
    assert shoelace == pytest.approx(heron, rel=1e-12)
    # the target is the incentre: equidistant from the three sides, at area / semi-perimeter
    t = site.target
    assert t == (100.0, -50.0)
    d = [line_distance(t, v[i], v[(i + 1) % 3]) for i in range(3)]
    assert d == pytest.approx([heron / s] * 3, rel=1e-9)
    assert site.inradius == pytest.approx(heron / s)
    # the study: a circle of the minimum turn radius 68.6 m does not fit inside the triangle
    assert site.inradius < 68.6


def test_hand_placed_points_in_each_region():
    site = LandingSite()
    w, depth = site.runway_width, site.plot_depth
    assert site.classify(*site.target) == "primary"
    for k in range(3):
        assert site.classify(*inward_point(site, k, -5.0)) == "primary"
        assert site.region(*inward_point(site, k, 0.5 * w)) == ("runway", k)
        assert site.region(*inward_point(site, k, w + 0.5 * depth)) == ("alternate", k)
        assert site.classify(*inward_point(site, k, w + depth + 20.0)) == "outside"
        # the runways run on past the vertices: beyond a vertex along side k's line, on the runway
        assert site.classify(*inward_point(site, k, 0.5 * w, along=1.3)) == "runway"
    # beyond a vertex, in the opposite angle of two runways' crossing: outside
    v0 = site.primary[0]
    far = (v0[0] + 3.0 * (v0[0] - site.target[0]), v0[1] + 3.0 * (v0[1] - site.target[1]))
    assert site.classify(*far) == "outside"
    assert site.distance_to_grass(*site.target) == 0.0
    assert site.distance_to_grass(*inward_point(site, 1, 10.0)) == pytest.approx(10.0)
    assert site.distance_to_grass(*inward_point(site, 1, w - 10.0)) == pytest.approx(10.0)
    assert site.grass_depth(*inward_point(site, 2, -20.0)) == pytest.approx(20.0)


def test_classification_turns_with_the_site():
    """Rotation invariance: a point turned with the site about its centre keeps its class."""
    rng = np.random.default_rng(7)
    base = LandingSite(30.0, 40.0)
    for ang in (25.0, 90.0, -150.0):
        turned = base.with_orientation(ang * DEG)
        c, s = math.cos(ang * DEG), math.sin(ang * DEG)
        counts = {}
        for dn, de in rng.uniform(-450.0, 450.0, size=(400, 2)):
            cls = base.classify(30.0 + dn, 40.0 + de)
            counts[cls] = counts.get(cls, 0) + 1
            assert turned.classify(30.0 + dn * c - de * s, 40.0 + dn * s + de * c) == cls
            assert turned.distance_to_grass(30.0 + dn * c - de * s, 40.0 + dn * s + de * c) == pytest.approx(
                base.distance_to_grass(30.0 + dn, 40.0 + de), abs=1e-9)
        assert set(counts) == {"primary", "alternate", "runway", "outside"}


def segment_distance(p, a, b):
    """Distance of p from the segment a-b: the nearest of its end points and the foot of the
    perpendicular, where that foot lies on the segment."""
    ab, ap = np.subtract(b, a), np.subtract(p, a)
    t = float(np.dot(ap, ab) / np.dot(ab, ab))
    ends = min(math.dist(p, a), math.dist(p, b))
    return min(ends, math.dist(p, np.add(a, t * ab))) if 0.0 <= t <= 1.0 else ends


def test_grass_depth_is_the_distance_to_the_nearest_grass_edge():
    """Random points: on grass the depth is the distance to the nearest edge of the plot that
    holds the point; off it, minus the distance to the nearest edge of any of the four plots
    (the segment distances computed here)."""
    site = LandingSite(30.0, 40.0, orientation=0.4)
    polys = [site.primary] + list(site.plots)
    rng = np.random.default_rng(11)
    for p in rng.uniform(-500.0, 500.0, size=(300, 2)):
        p = (30.0 + p[0], 40.0 + p[1])
        edges = [[segment_distance(p, q[i], q[(i + 1) % len(q)]) for i in range(len(q))] for q in polys]
        if site.classify(*p) in ("primary", "alternate"):
            k = site.region(*p)[1]                  # plot k, or None on the triangle
            assert site.grass_depth(*p) == pytest.approx(min(edges[0 if k is None else k + 1]), abs=1e-9)
        else:
            assert site.grass_depth(*p) == pytest.approx(-min(min(d) for d in edges), abs=1e-9)
        assert site.grass_depth(*p, primary_only=True) == pytest.approx(
            min(edges[0]) if site.classify(*p) == "primary" else -min(edges[0]), abs=1e-9)


@pytest.mark.parametrize("kwargs, name", [
    (dict(runway_width=0.0), "runway_width"), (dict(plot_depth=-5.0), "plot_depth"),
    (dict(orientation=float("nan")), "orientation"), (dict(centre_n=float("inf")), "centre_n"),
    (dict(runway_extension=-1.0), "runway_extension"),
])
def test_bad_site_parameters_are_rejected_by_name(kwargs, name):
    with pytest.raises(ModelInputError, match=name):
        LandingSite(**kwargs)
    with pytest.raises(ModelInputError, match="x_n"):
        LandingSite().classify(float("nan"), 0.0)


# ----- metrics ------------------------------------------------------------------------------

def touchdown_result(n, e, landed=True):
    cols = ["parafoil.x_n", "parafoil.y_e", "parafoil.h"]
    td = {"time": 1.0, "parafoil.x_n": n, "parafoil.y_e": e, "parafoil.h": TOUCHDOWN} if landed else None
    return Result(cols, np.array([0.0, 1.0]), np.zeros((2, 3)), stop_reason="", touchdown=td)


def test_landing_area_metrics_on_synthetic_touchdowns():
    params = {"controller.target_n": 200.0, "controller.target_e": -100.0, "site_orientation": 30.0 * DEG}
    site = LandingSite(200.0, -100.0, orientation=30.0 * DEG)
    cases = {"primary": site.target, "runway": inward_point(site, 0, 20.0),
             "alternate": inward_point(site, 2, site.runway_width + 30.0),
             "outside": inward_point(site, 1, site.runway_width + site.plot_depth + 50.0)}
    expect = {"primary": (1.0, 0.0), "runway": (0.0, 0.0), "alternate": (1.0, 1.0), "outside": (1.0, 0.0)}
    for cls, p in cases.items():
        m = M.compute(touchdown_result(*p), params, ["obstacle_avoided", "alternate_landing", "landing_area"], [])
        assert (m["obstacle_avoided"], m["alternate_landing"]) == expect[cls], cls
        assert m["landing_area"] == AREA_CODES[cls]
    # the site follows the run's auxiliary factors: the same point on a 10 m runway is grass
    p = inward_point(site, 0, 20.0)
    assert M.obstacle_avoided(touchdown_result(*p), params | {"site_runway_width": 10.0}) == 1.0
    # without a touchdown the metrics do not apply
    m = M.compute(touchdown_result(0.0, 0.0, landed=False), params, ["obstacle_avoided", "landing_area"], [])
    assert all(math.isnan(v) for v in m.values())
    assert M.UNITS["obstacle_avoided"] == "1" and M.display("alternate_landing", 1.0) == (1.0, "")


def test_the_report_prints_the_obstacle_columns_beside_the_pilots():
    c = load_campaign("landing-accuracy")
    ref = c.reference["groups"]
    assert [ref[g]["percent_avoided_obstacles"] for g in ("A", "B", "C", "D", "all")] == [94.7, 94.8, 100.0, 96.5,
                                                                                           95.5]
    assert [ref[g]["percent_alternate"] for g in ("A", "B", "C", "D", "all")] == [8.9, 13.8, 6.4, 16.1, 11.4]
    rows = []
    for i, (g, avoided, alt) in enumerate([("A", 1, 0), ("A", 0, 0), ("A", 1, 1), ("A", 1, 0), ("B", 1, 1)]):
        rows.append({"index": i, "group": g, "status": "ok", "error": None, "wall_time_s": 1.0, "params": {},
                     "metrics": {"landed": 1.0, "miss_distance": 10.0, "miss_north": 1.0, "miss_east": 1.0,
                                 "heading_error": 0.0, "obstacle_avoided": float(avoided),
                                 "alternate_landing": float(alt)}})
    s = summarize(c, rows, runs_planned=5)
    assert s["table"]["A"]["percent_avoided_obstacles"] == pytest.approx(75.0)
    assert s["table"]["A"]["percent_alternate"] == pytest.approx(25.0)
    assert s["table"]["all"]["percent_avoided_obstacles"] == pytest.approx(80.0)
    text = format_report(s)
    assert "% avoided obst." in text and "% avoid. obst." in text and "% alternate" in text
    assert "75.0 / 94.7" in text and "25.0 / 8.9" in text and "80.0 / 95.5" in text
    # without the metrics the table keeps its former columns
    for r in rows:
        del r["metrics"]["obstacle_avoided"], r["metrics"]["alternate_landing"]
    assert "% alternate" not in format_report(summarize(c, rows, runs_planned=5))


# ----- guidance -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def landing_config(vehicle):
    return LandingConfig.calibrated(vehicle, NDIConfig(), wind_shear_z0=0.0)


def low_downwind_landing(vehicle, glide, config, site, wind_from_deg, wind_speed, use_site):
    """A start 250 m downwind of the target, heading into the wind, so low that the straight
    glide ends 70 m short of the target. Returns (class of the touchdown, the classes the
    guidance planned on the way)."""
    wf = wind_from_deg * DEG
    wind = (-wind_speed * math.cos(wf), -wind_speed * math.sin(wf), 0.0)
    d = 250.0
    h = TOUCHDOWN + (d - 70.0) * config.sink_rate / (config.airspeed - wind_speed)
    x0 = glide.state(-d * math.cos(wf), -d * math.sin(wf), h, wf)
    x0[15] += wind[0]
    x0[16] += wind[1]
    g = LandingGuidance(config, site=site if use_site else None)
    c = NDIController(NDIConfig(), vehicle, guidance=g)
    planned = set()

    def commands(t, x):
        if g.planned_area is not None:
            planned.add(g.planned_area)
        return dict(mode=3)

    f = fly(vehicle, c, x0, 300.0, wind=wind, commands=commands, stop=lambda t, x: x[2] <= TOUCHDOWN)
    assert f.x[-1][2] <= TOUCHDOWN
    return site.classify(f.x[-1][0], f.x[-1][1]), planned


def rule_course(g, n, e, h, chi_ref, va, ws, wn, we, nearest_target):
    """The guidance's course rule (models/guidance.py, module docstring) evaluated by brute
    force: every course searched, classified and rated, then chosen. (course or None,
    planned touchdown, planned area)."""
    from parafoil_cosim.models.controller import wrap_angle
    from parafoil_cosim.models.guidance import ground_speed_along
    site, cfg = g.site, g.config
    hh = max(h - cfg.touchdown_height, 0.0)

    def touchdown(chi):
        s = hh * ground_speed_along(chi, va, wn, we) / ws
        return n + s * math.cos(chi), e + s * math.sin(chi)

    p = touchdown(chi_ref)
    if site.classify(*p) in ("primary", "alternate") and site.grass_depth(*p) >= 0.5 * g.site_margin:
        return None, p, site.classify(*p)
    step = math.radians(2.0)
    rated = []
    for i in range(-int(g.site_search_angle / step), int(g.site_search_angle / step) + 1):
        q = touchdown(chi_ref + i * step)
        c = site.classify(*q)
        if c == "runway":
            continue
        dep = site.grass_depth(*q) if c in ("primary", "alternate") else 0.0
        rank = math.dist(q, (cfg.target_n, cfg.target_e)) if nearest_target else abs(i)
        rated.append((c, dep, rank, i, q))
    for cls in ("primary", "alternate", "outside"):
        pts = [r for r in rated if r[0] == cls]
        if pts:
            deep = [r for r in pts if r[1] >= g.site_margin or cls == "outside"]
            best = min(deep, key=lambda r: r[2]) if deep else max(pts, key=lambda r: r[1])
            return wrap_angle(chi_ref + best[3] * step), best[4], cls
    return None, p, site.classify(*p)


def test_the_course_search_chooses_what_its_rule_chooses(landing_config):
    """Straight-glide touchdowns around the site from random states and winds: the course the
    guidance flies (or keeps) and the touchdown it plans are those of its rule evaluated by
    brute force, in the final approach (least course change) and in the direct phase (nearest
    the target)."""
    site = LandingSite()
    g = LandingGuidance(landing_config, site=site)
    rng = np.random.default_rng(7)
    outcomes = {}
    for _ in range(600):
        n, e = rng.uniform(-500.0, 500.0, 2) * rng.choice([0.3, 1.0])
        h = rng.uniform(10.0, 80.0)
        chi = rng.uniform(-math.pi, math.pi)
        wn, we = rng.uniform(-6.0, 6.0, 2)
        for nearest in (False, True):
            expected = rule_course(g, n, e, h, chi, 10.3, 3.0, wn, we, nearest)
            course = g._site_course(n, e, h, chi, 10.3, 3.0, wn, we, nearest_target=nearest)
            assert (course, g.planned_touchdown, g.planned_area) == expected
            key = ("kept" if course is None else "shifted", expected[2])
            outcomes[key] = outcomes.get(key, 0) + 1
    print(f"\noutcomes: {outcomes}")
    for key in (("kept", "primary"), ("kept", "alternate"), ("shifted", "primary"), ("shifted", "alternate"),
                ("shifted", "outside")):
        assert outcomes.get(key, 0) >= 10, key


def test_guidance_without_a_site_plans_nothing_about_it(glide):
    g = LandingGuidance()
    g.update(glide.state(500.0, 0.0, 600.0, 0.0), (-5.0, 0.0, 0.0), 0.01)
    assert g.site is None and g.planned_area is None
    with pytest.raises(ModelInputError, match="site"):
        LandingGuidance(site="triangle")
    with pytest.raises(ModelInputError, match="site_margin"):
        LandingGuidance(site=LandingSite(), site_margin=-1.0)


def test_a_short_glide_onto_a_runway_lands_on_grass_with_the_site(vehicle, glide, landing_config):
    """Wind 3 m/s from the east: without the site the glide ends on the triangle's runway;
    with it the guidance plans (and makes) a touchdown on grass, never on a runway."""
    site = LandingSite()
    base, _ = low_downwind_landing(vehicle, glide, landing_config, site, 90.0, 3.0, False)
    cls, planned = low_downwind_landing(vehicle, glide, landing_config, site, 90.0, 3.0, True)
    print(f"\nshort glide, 3 m/s from the east: without the site {base}, with it {cls} (planned {sorted(planned)})")
    assert base == "runway"
    assert cls in ("primary", "alternate") and "runway" not in planned


@pytest.mark.slow
def test_short_glides_in_a_set_of_winds_land_on_grass_only_with_the_site(vehicle, glide, landing_config):
    site = LandingSite()
    cases = [(wf, w) for w in (0.0, 6.0) for wf in (0.0, 90.0, 180.0, 270.0, 315.0)]
    base, with_site, planned_all = [], [], set()
    for wf, w in cases:
        base.append(low_downwind_landing(vehicle, glide, landing_config, site, wf, w, False)[0])
        cls, planned = low_downwind_landing(vehicle, glide, landing_config, site, wf, w, True)
        with_site.append(cls)
        planned_all |= planned
    grass = ("primary", "alternate")
    print(f"\nshort glides in {len(cases)} winds: on grass {sum(c in grass for c in base)} without the site "
          f"({base}), {sum(c in grass for c in with_site)} with it ({with_site})")
    assert sum(c == "runway" for c in base) >= 3
    assert all(c in grass for c in with_site)
    assert "runway" not in planned_all


def test_the_controller_component_flies_to_the_site_the_metrics_score():
    """landing_site = "study" gives the guidance the site centred on the controller's target
    with its orientation and sizes; the metrics classify the touchdown on that same site."""
    from parafoil_cosim.models.components import ControllerComponent
    c = ControllerComponent()
    for k, v in (("landing_site", "study"), ("target_n", 100.0), ("target_e", -50.0),
                 ("site_orientation", 0.3), ("site_runway_width", 30.0)):
        c.set(k, v)
    c.initialize(0.0)
    site = c.ctrl.guidance.site
    assert site.target == (100.0, -50.0) and site.orientation == 0.3 and site.runway_width == 30.0
    params = {"controller.target_n": 100.0, "controller.target_e": -50.0, "controller.site_orientation": 0.3,
              "controller.site_runway_width": 30.0}
    scored = M.landing_site(params)
    assert scored.primary == site.primary and scored.runways == site.runways
    off = ControllerComponent()
    off.initialize(0.0)
    assert off.ctrl.guidance.site is None
