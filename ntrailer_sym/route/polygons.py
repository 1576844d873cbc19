"""The map as the planner sees it: obstacles as convex polygons inflated by a radius
(containing or inscribed in the true inflated sets), distances to obstacles and walls, and
which segments miss a set of polygons."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

from .. import geometry

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]

ELLIPSE_SIDES = 12  # polygon sides per inflated ellipse
SEGMENT_QUAD = 3  # shapely quad_segs for a segment's round caps


# ----------------------------------------------------------------------------- polygons
def ellipse_rings(ell: np.ndarray, r: np.ndarray, *, outer: bool, sides: int = ELLIPSE_SIDES) -> np.ndarray:
    """(q, sides, 2) vertices of the axis-aligned ellipses rows (o1, o2, a, b) inflated by r (q,)
    (Minkowski sum with a disc), counter-clockwise.

    outer: intersection of the tangent half-planes x.u <= h(u), h(u) = sqrt(a^2 u1^2 + b^2 u2^2) + r
    (the support function of the inflated set) at ``sides`` normal directions: contains the set.
    inner: points of the offset curve (their convex hull lies inside the convex set)."""
    a, b = ell[:, 2:3], ell[:, 3:4]
    phi = 2 * np.pi * (np.arange(sides) + 0.5) / sides
    ux, uy = np.cos(phi)[None], np.sin(phi)[None]
    hE = np.sqrt((a * ux) ** 2 + (b * uy) ** 2)
    if outer:
        h = hE + r[:, None]
        u2x, u2y, h2 = np.roll(ux, -1, axis=1), np.roll(uy, -1, axis=1), np.roll(h, -1, axis=1)
        det = ux * u2y - uy * u2x
        px, py = (h * u2y - h2 * uy) / det, (ux * h2 - u2x * h) / det
    else:
        # the offset curve's point with outward normal u: e(u) + r u, e(u) = (a^2 u1, b^2 u2) / h_E(u)
        px, py = a * a * ux / hE + r[:, None] * ux, b * b * uy / hE + r[:, None] * uy
    return np.stack([px + ell[:, 0:1], py + ell[:, 1:2]], axis=-1)


def ellipse_polygon(centre: Point2, semi: Point2, r: float, *, outer: bool, sides: int = ELLIPSE_SIDES) -> Polygon:
    """One inflated ellipse as a shapely Polygon (see ``ellipse_rings``)."""
    ring = ellipse_rings(np.array([[*centre, *semi]], dtype=float), np.array([r], dtype=float), outer=outer,
                          sides=sides)[0]
    return Polygon(ring)


def obstacle_polygons(scenario: Scenario, inflation: float | np.ndarray, *, outer: bool = True) -> list[Polygon]:
    """One convex polygon per obstacle (ellipses first, then segments), inflated by ``inflation``
    (a number, or one per obstacle).

    Segments: shapely's buffer puts its vertices on the arcs (inside the stadium); with
    ``outer`` the radius is divided by cos(half the arc step), which makes the chords tangent."""
    ell, seg = scenario.ellipse_array(), scenario.line_array()
    q, m = len(ell), len(seg)
    r = np.broadcast_to(np.asarray(inflation, dtype=float), (q + m,))
    out: list[Polygon] = []
    if q:
        out += list(shapely.polygons(ellipse_rings(ell, r[:q], outer=outer)))
    if m:
        step = math.pi / 2 / SEGMENT_QUAD
        radius = np.maximum(r[q:] / math.cos(step / 2) if outer else r[q:], 1e-9)
        lines = shapely.linestrings(seg.reshape(m, 2, 2))
        out += list(shapely.buffer(lines, radius, quad_segs=SEGMENT_QUAD))
    return out


def connected(scenario: Scenario, inflation: float | np.ndarray, a: Point2, b: Point2, *,
              wall_inflation: float = 0.0, outer: bool = True) -> bool:
    """Are ``a`` and ``b`` in one connected part of the workspace (shrunk by ``wall_inflation``)
    less the obstacles inflated by ``inflation`` (a number, or one per obstacle)?  One union of
    the polygons, so it costs about m log m where a graph search costs m^2."""
    eta1, eta2 = scenario.workspace
    free = box(-eta1 + wall_inflation, -eta2 + wall_inflation, eta1 - wall_inflation, eta2 - wall_inflation)
    polys = obstacle_polygons(scenario, inflation, outer=outer)
    if polys:
        free = free.difference(shapely.union_all(polys))
    pa, pb = Point(a), Point(b)
    return any(part.distance(pa) < 1e-6 and part.distance(pb) < 1e-6
               for part in getattr(free, "geoms", [free]))


def obstacle_distances(scenario: Scenario, point: Point2) -> np.ndarray:
    """Distance from ``point`` to every obstacle (ellipses first, then segments); 0 inside an ellipse."""
    ell, seg = scenario.ellipse_array(), scenario.line_array()
    p = np.asarray(point, dtype=float)
    d_ell = geometry.point_ellipse_distance_many(np.broadcast_to(p, (len(ell), 2)), ell[:, :2], ell[:, 2:]) \
        if len(ell) else np.zeros(0)
    d_seg = geometry.point_segment_distance_many(p[None], seg[:, :2], seg[:, 2:]) if len(seg) else np.zeros(0)
    return np.concatenate([d_ell, d_seg])


def wall_distance(scenario: Scenario, point: Point2) -> float:
    eta1, eta2 = scenario.workspace
    return float(min(eta1 - abs(point[0]), eta2 - abs(point[1])))


def robot_radius(scenario: Scenario) -> float:
    """Radius of the disc about the tractor's reference point that its rectangle contains."""
    return float(min(scenario.robot.half_lengths[0], scenario.robot.half_width))


# ----------------------------------------------------------------------------- feasibility


def endpoint_inflation(scenario: Scenario, point: Point2, inflation: float) -> np.ndarray:
    """Per-obstacle inflation for edges at ``point``: an obstacle closer than the inflation
    is inflated only by 95% of its distance, so a point inside the margin can still leave.
    (Walls need no such care: an edge from a point near a wall to a node inside the shrunk
    walls stays in their convex hull.)"""
    return np.minimum(inflation, 0.95 * obstacle_distances(scenario, point))



def segment_clear(scenario: Scenario, a: Point2, b: Point2, inflation: float) -> bool:
    """Does the segment a -> b keep ``inflation`` from every obstacle (less near its ends
    where they are closer, see ``endpoint_inflation``)?"""
    r = np.minimum(endpoint_inflation(scenario, a, inflation), endpoint_inflation(scenario, b, inflation))
    polys = obstacle_polygons(scenario, r)
    a_, b_ = np.asarray(a, float)[None], np.asarray(b, float)[None]
    return not polys or bool(clear_segments(a_, b_, shapely.STRtree(polys))[0])


def turn_reach(scenario: Scenario) -> float:
    """sqrt(sum l_i^2) over the trailers: how far inside a tight turn the last trailer's axle
    runs from the tractor's path (the steady off-tracking of a trailer chain), at least l_0."""
    return float(max(math.sqrt(sum(li * li for li in scenario.robot.trailer_lengths)), scenario.robot.tractor_length))



def raw_obstacles(scenario: Scenario) -> list:
    """The true obstacles for distances: ellipses as inscribed 64-gons, segments as lines."""
    q = len(scenario.ellipses)
    lines = [shapely.linestrings(seg.reshape(2, 2)) for seg in scenario.line_array()]
    if q:
        ell = scenario.ellipse_array()
        polys = list(shapely.polygons(ellipse_rings(ell, np.zeros(q), outer=False, sides=64)))
    else:
        polys = []
    return polys + lines


def clear_segments(a: np.ndarray, b: np.ndarray, tree: shapely.STRtree) -> np.ndarray:
    """Which segments a[k] -> b[k] miss every polygon of ``tree``."""
    ok = np.ones(len(a), dtype=bool)
    if len(a) and len(tree.geometries):
        hit = tree.query(shapely.linestrings(np.stack([a, b], axis=1)), predicate="intersects")
        ok[hit[0]] = False
    return ok


def distance(a: np.ndarray, b: np.ndarray) -> float:
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))


