"""The landing area of the NASA parawing study: a grassy triangle between three runways.

The study's task: land "as close as possible to the center of the designated landing site";
its primary landing site is "the 500-ft by 700-ft by 750-ft grassy triangle (152.4 m by
213.4 m by 228.6 m) formed by three intersecting runways" (its fig. 7). The vehicle cannot
fly a circle of its minimum turn radius inside the triangle, so "the acceptable landing area
included the three grassy plots adjacent to the triangle. The runways separating these four
grassy plots constituted obstacles to be avoided."

Only the three side lengths survive in the study's text; everything else here is a geometry
of our own, each assumed dimension marked ASSUMED with its reason:

* Triangle: sides 228.6 m (750 ft), 213.4 m (700 ft) and 152.4 m (500 ft) (the study's).
  Local frame (p, q): vertex V0 at the origin, the 750-ft side V0 -> V1 along +p, V2 on the
  +q side; |V0 V2| = 213.4 m (700 ft), |V1 V2| = 152.4 m (500 ft). Side k is the one opposite
  vertex Vk: side 0 = V1 V2 (500 ft), side 1 = V2 V0 (700 ft), side 2 = V0 V1 (750 ft).
* Orientation: ASSUMED 0 by default (fig. 7's orientation is lost): the azimuth of the 750-ft
  side's direction V0 -> V1, clockwise from north, so that (p, q) = (north, east) at
  orientation 0. The site is fixed in NED (as the study's was, its winds coming from various
  directions); `orientation` turns the whole site about its centre.
* Centre (the target): the INCENTRE, the one point equidistant from the three sides, at the
  inradius r = area / semi-perimeter from each. The seed's "center" is not defined further;
  the incentre is the point of the triangle farthest from the nearest runway (the centre of
  the largest circle that fits on the grass), so a touchdown scatter about it stays on the
  primary grass for the largest radius; the centroid would be closer to the short side's
  runway. The site is placed so that its incentre is at (centre_n, centre_e).
* Runways: one along each side, a strip of width `runway_width` on the side's outer side, its
  inner edge the triangle's side (the grass ends where the runway begins). ASSUMED width
  45.72 m (150 ft), a common width for runways of that era's airfields. The runways are
  ASSUMED to run on beyond the triangle's vertices, as intersecting runways do, by
  `runway_extension` past each vertex (default 600 m: beyond the plots' far edges, so that the
  plots are bordered by runway along their whole lateral edges).
* Alternate plots: plot k lies across runway k from the triangle, between the runway's outer
  edge and a line `plot_depth` farther out, bounded laterally by the two other runways' lines
  (the continuations of the triangle's other two sides: the runways' inner edges on that
  side), a trapezoid that widens away from the triangle. ASSUMED depth 152.4 m (500 ft):
  the plots' extent is lost; the triangle's shortest side is taken so that an alternate plot
  is a landing area of the same order as the primary.
* Everything else (beyond the plots, the opposite angles at the runway crossings) is
  "outside": not an obstacle, but not an acceptable landing area either.

Classes: "primary" (the triangle), "alternate" (a plot), "runway" (an obstacle touched),
"outside". The regions are disjoint by construction; a point on a shared edge counts as the
grass one (grass edges are closed). `AREA_CODES` maps the classes to the numbers the
campaign metric `landing_area` stores.

SI inside: metres, radians.
"""

from __future__ import annotations

import math
from typing import Optional, Sequence

from .errors import require_finite, require_range

try:
    import cython
except ImportError:          # Cython absent at run time (e.g. inside an FMU): plain Python
    from . import _cython_shim as cython

# the point queries below are typed for the compiler (C doubles, libm's sqrt: the function
# Python's math.sqrt calls, so the values are the same); uncompiled, the declarations are inert
if cython.compiled:
    from cython.cimports.libc.math import sqrt
else:
    from math import sqrt

FT = 0.3048
SIDE_750 = 750.0 * FT      # 228.6 m
SIDE_700 = 700.0 * FT      # 213.36 m
SIDE_500 = 500.0 * FT      # 152.4 m

RUNWAY_WIDTH = 150.0 * FT  # 45.72 m, ASSUMED (module docstring)
PLOT_DEPTH = 500.0 * FT    # 152.4 m, ASSUMED
RUNWAY_EXTENSION = 600.0   # m past each vertex, ASSUMED

PRIMARY, ALTERNATE, RUNWAY, OUTSIDE = "primary", "alternate", "runway", "outside"
AREA_CODES = {PRIMARY: 0.0, ALTERNATE: 1.0, RUNWAY: 2.0, OUTSIDE: 3.0}
GRASS = (PRIMARY, ALTERNATE)

Point = tuple[float, float]


# ----- plane geometry (local helpers) --------------------------------------------------------

def _sub(a: Point, b: Point) -> Point:
    return a[0] - b[0], a[1] - b[1]


def _cross(a: Point, b: Point) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _line_intersection(p1: Point, d1: Point, p2: Point, d2: Point) -> Point:
    den = _cross(d1, d2)
    t = _cross(_sub(p2, p1), d2) / den
    return p1[0] + t * d1[0], p1[1] + t * d1[1]


class ConvexPolygon:
    """A convex polygon (vertices in either order) prepared for point queries: its orientation,
    and per edge the start vertex, the edge vector and its squared length, computed once."""

    __slots__ = ("vertices", "_edges", "_centre", "_radius")

    def __init__(self, poly: Sequence[Point]):
        self.vertices = tuple(poly)
        n = len(poly)
        # a circle holding the polygon: no point of it is nearer to p than |p - centre| - radius
        cx, cy = sum(v[0] for v in poly) / n, sum(v[1] for v in poly) / n
        self._centre = (cx, cy)
        self._radius = max(math.hypot(v[0] - cx, v[1] - cy) for v in poly)
        orient = 0.0
        for i in range(n):
            orient += _cross(poly[i], poly[(i + 1) % n])
        sgn = 1.0 if orient > 0.0 else -1.0
        edges = []
        for i in range(n):
            a, b = poly[i], poly[(i + 1) % n]
            dx, dy = b[0] - a[0], b[1] - a[1]
            edges.append((a[0], a[1], dx, dy, dx * dx + dy * dy, sgn))
        self._edges = tuple(edges)

    @cython.locals(px=cython.double, py=cython.double, strict=cython.bint, ax=cython.double, ay=cython.double,
                   dx=cython.double, dy=cython.double, sgn=cython.double, c=cython.double)
    def contains(self, px: float, py: float, strict: bool = False) -> bool:
        """Whether (px, py) lies in the polygon, the boundary included unless strict."""
        for ax, ay, dx, dy, _, sgn in self._edges:
            c = sgn * (dx * (py - ay) - dy * (px - ax))
            if c < 0.0 or (strict and c == 0.0):
                return False
        return True

    @cython.locals(px=cython.double, py=cython.double, inside=cython.bint, d2min=cython.double, ax=cython.double,
                   ay=cython.double, dx=cython.double, dy=cython.double, L2=cython.double, sgn=cython.double,
                   apx=cython.double, apy=cython.double, t=cython.double, ex=cython.double, ey=cython.double,
                   d2=cython.double)
    def depth(self, px: float, py: float) -> float:
        """Signed distance of (px, py): positive inside (distance to the nearest edge), 0 on the
        boundary, negative outside (minus the distance to the polygon)."""
        inside = True
        d2min = math.inf
        for ax, ay, dx, dy, L2, sgn in self._edges:
            apx = px - ax
            apy = py - ay
            if sgn * (dx * apy - dy * apx) < 0.0:
                inside = False
            # the squared distance to the edge's segment (the root of the least one is taken)
            t = 0.0
            if L2 != 0.0:
                t = (apx * dx + apy * dy) / L2
                if t < 0.0:
                    t = 0.0
                elif t > 1.0:
                    t = 1.0
            ex = apx - t * dx
            ey = apy - t * dy
            d2 = ex * ex + ey * ey
            if d2 < d2min:
                d2min = d2
        return sqrt(d2min) if inside else -sqrt(d2min)

    @cython.locals(px=cython.double, py=cython.double, ex=cython.double, ey=cython.double)
    def distance_bound(self, px: float, py: float) -> float:
        """A lower bound of the distance of (px, py) to the polygon (0 or less near it)."""
        ex = px - self._centre[0]
        ey = py - self._centre[1]
        return sqrt(ex * ex + ey * ey) - self._radius


def convex_depth(p: Point, poly: Sequence[Point]) -> float:
    """Signed distance of p to a convex polygon (vertices counter-clockwise in the (n, e)
    plane's mathematical sense or clockwise: either): positive inside (distance to the nearest
    edge), 0 on the boundary, negative outside (minus the distance to the polygon)."""
    return ConvexPolygon(poly).depth(p[0], p[1])


def inside_convex(p: Point, poly: Sequence[Point], strict: bool = False) -> bool:
    """Whether p lies in a convex polygon (either vertex order), the boundary included unless
    strict: the sign test of `convex_depth` without its distances."""
    return ConvexPolygon(poly).contains(p[0], p[1], strict)


def triangle_local(a: float = SIDE_500, b: float = SIDE_700, c: float = SIDE_750) -> tuple[Point, Point, Point]:
    """Vertices (p, q) of the triangle with |V1 V2| = a, |V2 V0| = b, |V0 V1| = c: V0 at the
    origin, V1 on +p, V2 on the +q side (module docstring)."""
    p2 = (c * c + b * b - a * a) / (2.0 * c)
    q2 = math.sqrt(max(b * b - p2 * p2, 0.0))
    return (0.0, 0.0), (c, 0.0), (p2, q2)


def incentre(v: Sequence[Point]) -> Point:
    """The incentre: the vertices weighted by the lengths of the opposite sides."""
    la = [math.dist(v[(k + 1) % 3], v[(k + 2) % 3]) for k in range(3)]
    s = sum(la)
    return (sum(la[k] * v[k][0] for k in range(3)) / s, sum(la[k] * v[k][1] for k in range(3)) / s)


# ----- the site --------------------------------------------------------------------------------

class LandingSite:
    """The study's landing area placed in NED (module docstring for every dimension).

    centre_n, centre_e: where the triangle's incentre (the target) lies [m];
    orientation: azimuth of the 750-ft side's direction V0 -> V1, clockwise from north [rad];
    runway_width [m], plot_depth [m], runway_extension (past each vertex) [m].

    Attributes: `target` (n, e); `primary` (the triangle's vertices in NED), `plots` (three
    quadrilaterals; plot k across runway k), `runways` (three rectangles; runway k along side
    k), `sides` (the three side lengths), `inradius`, `area`.
    """

    def __init__(self, centre_n: float = 0.0, centre_e: float = 0.0, orientation: float = 0.0,
                 runway_width: float = RUNWAY_WIDTH, plot_depth: float = PLOT_DEPTH,
                 runway_extension: float = RUNWAY_EXTENSION):
        self.centre_n = require_finite("landing site centre_n", centre_n)
        self.centre_e = require_finite("landing site centre_e", centre_e)
        self.orientation = require_finite("landing site orientation", orientation)
        self.runway_width = require_range("landing site runway_width", runway_width, 1.0, 500.0, "m")
        self.plot_depth = require_range("landing site plot_depth", plot_depth, 1.0, 5000.0, "m")
        self.runway_extension = require_range("landing site runway_extension", runway_extension, 0.0, 1e4, "m")
        self._build()

    # ---- construction -------------------------------------------------------------------
    def _to_ned(self, p: Point) -> Point:
        c, s = math.cos(self.orientation), math.sin(self.orientation)
        return (self.centre_n + p[0] * c - p[1] * s, self.centre_e + p[0] * s + p[1] * c)

    def _build(self) -> None:
        v = triangle_local()
        ic = incentre(v)
        v = tuple((p[0] - ic[0], p[1] - ic[1]) for p in v)          # incentre at the local origin
        w, depth, ext = self.runway_width, self.plot_depth, self.runway_extension
        runways, plots = [], []
        for k in range(3):
            a, b = v[(k + 1) % 3], v[(k + 2) % 3]                      # side k: opposite vertex k
            d = _sub(b, a)
            L = math.hypot(*d)
            u = (d[0] / L, d[1] / L)
            nrm = (u[1], -u[0])                                        # a normal ...
            if nrm[0] * (v[k][0] - a[0]) + nrm[1] * (v[k][1] - a[1]) > 0.0:
                nrm = (-nrm[0], -nrm[1])                               # ... pointing away from vertex k
            a0 = (a[0] - ext * u[0], a[1] - ext * u[1])
            b0 = (b[0] + ext * u[0], b[1] + ext * u[1])
            runways.append((a0, b0, (b0[0] + w * nrm[0], b0[1] + w * nrm[1]),
                            (a0[0] + w * nrm[0], a0[1] + w * nrm[1])))
            # plot k: between offsets w and w + depth of side k, between the lines of the two
            # other sides (through a toward vertex k, through b toward vertex k)
            da, db = _sub(v[k], a), _sub(v[k], b)
            corners = []
            for off in (w, w + depth):
                base = (a[0] + off * nrm[0], a[1] + off * nrm[1])
                corners.append((_line_intersection(base, u, a, da), _line_intersection(base, u, b, db)))
            plots.append((corners[0][0], corners[0][1], corners[1][1], corners[1][0]))
        self._local = {"primary": v, "runways": tuple(runways), "plots": tuple(plots)}
        self.primary = tuple(self._to_ned(p) for p in v)
        self.runways = tuple(tuple(self._to_ned(p) for p in r) for r in runways)
        self.plots = tuple(tuple(self._to_ned(p) for p in q) for q in plots)
        # the queries' polygons, prepared once (the site does not change after construction)
        self._primary_poly = ConvexPolygon(self.primary)
        self._plot_polys = tuple(ConvexPolygon(q) for q in self.plots)
        self._runway_polys = tuple(ConvexPolygon(r) for r in self.runways)
        self._grass_polys = (self._primary_poly,) + self._plot_polys
        self.sides = tuple(math.dist(v[(k + 1) % 3], v[(k + 2) % 3]) for k in range(3))
        s = 0.5 * sum(self.sides)
        self.area = abs(_cross(_sub(v[1], v[0]), _sub(v[2], v[0]))) / 2.0
        self.inradius = self.area / s

    def with_orientation(self, orientation: float) -> "LandingSite":
        """The same site turned to another orientation [rad] about the same centre."""
        return LandingSite(self.centre_n, self.centre_e, orientation, self.runway_width, self.plot_depth,
                           self.runway_extension)

    @property
    def target(self) -> Point:
        """The centre of the primary site (its incentre), (n, e) [m]."""
        return self.centre_n, self.centre_e

    # ---- queries ------------------------------------------------------------------------
    def _point(self, x_n, y_e) -> Point:
        if type(x_n) is float and type(y_e) is float and x_n - x_n == 0.0 and y_e - y_e == 0.0:
            return x_n, y_e                  # finite floats (x - x is 0 only for a finite x)
        return (require_finite("landing site query x_n", x_n), require_finite("landing site query y_e", y_e))

    def region(self, x_n: float, y_e: float) -> tuple[str, Optional[int]]:
        """(class, index): the class of `classify` and the plot's or runway's index k (None for
        primary and outside)."""
        pn, pe = self._point(x_n, y_e)
        if self._primary_poly.contains(pn, pe):
            return PRIMARY, None
        for k, q in enumerate(self._plot_polys):
            if q.contains(pn, pe):
                return ALTERNATE, k
        for k, r in enumerate(self._runway_polys):
            if r.contains(pn, pe, strict=True):
                return RUNWAY, k
        return OUTSIDE, None

    def classify(self, x_n: float, y_e: float) -> str:
        """"primary" | "alternate" | "runway" | "outside" for a touchdown point (n, e) [m]."""
        return self.region(x_n, y_e)[0]

    def grass_depth(self, x_n: float, y_e: float, primary_only: bool = False) -> float:
        """Signed distance to the acceptable landing area [m]: positive on grass (how far the
        nearest edge of its plot is), negative off it (minus the distance to the nearest
        grass). primary_only: the triangle alone."""
        pn, pe = self._point(x_n, y_e)
        if primary_only:
            return self._primary_poly.depth(pn, pe)
        # on grass: the depth in the plots holding the point (>= 0; any other plot's is <= 0)
        best = -math.inf
        for q in self._grass_polys:
            if q.contains(pn, pe):
                d = q.depth(pn, pe)
                if d > best:
                    best = d
        if best >= 0.0:
            return best
        # off grass: minus the distance to the nearest plot; a plot whose distance bound is
        # beyond the nearest distance found (with a margin for rounding) cannot be nearer
        nearest = math.inf
        for bound, k in sorted((q.distance_bound(pn, pe), k) for k, q in enumerate(self._grass_polys)):
            if bound > nearest + 1e-9 * (1.0 + nearest):
                break
            d = -self._grass_polys[k].depth(pn, pe)
            if d < nearest:
                nearest = d
        return -nearest

    def distance_to_grass(self, x_n: float, y_e: float) -> float:
        """Distance to the nearest acceptable landing area (triangle or plot) [m], 0 on grass."""
        return max(0.0, -self.grass_depth(x_n, y_e))

    def as_dict(self) -> dict:
        return {"centre_n": self.centre_n, "centre_e": self.centre_e, "orientation": self.orientation,
                "runway_width": self.runway_width, "plot_depth": self.plot_depth,
                "runway_extension": self.runway_extension}

    def __repr__(self) -> str:
        return (f"LandingSite(centre=({self.centre_n:g}, {self.centre_e:g}) m, orientation "
                f"{math.degrees(self.orientation):g} deg, runway_width {self.runway_width:g} m, plot_depth "
                f"{self.plot_depth:g} m)")
