"""Global routes on the static map, for the leg-by-leg escape strategy (``escape``).

The tractor's reference point (midpoint between its axles) is planned for, with every
obstacle inflated by ``r = B + margin`` (B: the bodies' half width with clearance) and the
walls moved in by r. The plan is a shortest path in the reduced visibility graph of the
inflated obstacles (shapely for the geometry, networkx for the search):

* inflated obstacles are convex polygons that **contain** the true inflated sets (an
  ellipse's offset curve enclosed by tangent lines, a segment's stadium by shapely's
  buffer with the chord error added back), so a planned segment that misses the polygons
  keeps at least r from the true obstacle;
* nodes are the polygons' vertices pushed out by a small ``node_gap`` (so edges touching
  them do not touch the collision polygons), kept only where they are free;
* an edge is kept only if it is tangent to the polygon at both ends (the classic reduced
  visibility graph: a shortest path bends only around convex corners) and misses every
  collision polygon (shapely STRtree, one vectorised query) and stays inside the walls.

Infeasibility is decided separately and conservatively (``feasibility``): the tractor's
rectangle contains the disc of radius ``min(A_0, B)`` about its reference point, so if the
free space of the obstacles inflated by that radius (polygons *inscribed* in the true
inflated sets, so the free space is over-estimated) does not connect start and target, no
collision-free motion exists and the scene is reported as ``no-route`` up front.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np
import shapely
from shapely.geometry import Point, Polygon, box

if TYPE_CHECKING:
    from .scenario import Scenario

Point2 = tuple[float, float]
ELLIPSE_SIDES = 12  # polygon sides per inflated ellipse
SEGMENT_QUAD = 3  # shapely quad_segs for a segment's round caps
NODE_GAP = 0.05  # nodes lie this far outside the collision polygons
TIGHT = 2.0  # an edge closer than the half width plus this to an obstacle is a narrow passage


# ----------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Route:
    """Sub-targets after the start; the last one is the real target."""

    waypoints: tuple[Point2, ...]
    start: Point2
    margin: float  # clearance planned beyond the half width
    inflation: float  # B + margin
    length: float
    planning_time: float  # seconds of wall time

    @property
    def direct(self) -> bool:
        return len(self.waypoints) == 1


@dataclass(frozen=True)
class NoRoute:
    """No collision-free motion exists (a proven necessary condition fails)."""

    reason: str
    planning_time: float


# ----------------------------------------------------------------------------- polygons
def _ellipse_rings(ell: np.ndarray, r: np.ndarray, *, outer: bool, sides: int = ELLIPSE_SIDES) -> np.ndarray:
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


def _ellipse_polygon(centre: Point2, semi: Point2, r: float, *, outer: bool, sides: int = ELLIPSE_SIDES) -> Polygon:
    """One inflated ellipse as a shapely Polygon (see ``_ellipse_rings``)."""
    ring = _ellipse_rings(np.array([[*centre, *semi]], dtype=float), np.array([r], dtype=float), outer=outer,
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
        out += list(shapely.polygons(_ellipse_rings(ell, r[:q], outer=outer)))
    if m:
        step = math.pi / 2 / SEGMENT_QUAD
        radius = np.maximum(r[q:] / math.cos(step / 2) if outer else r[q:], 1e-9)
        lines = shapely.linestrings(seg.reshape(m, 2, 2))
        out += list(shapely.buffer(lines, radius, quad_segs=SEGMENT_QUAD))
    return out


def obstacle_distances(scenario: Scenario, point: Point2) -> np.ndarray:
    """Distance from ``point`` to every obstacle (ellipses first, then segments); 0 inside an ellipse."""
    from . import geometry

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
def feasibility(scenario: Scenario, start: Point2 | None = None) -> NoRoute | None:
    """``NoRoute`` with a one-line reason if no collision-free motion can exist, else None.

    Necessary conditions only (each is proven, never guessed): the target must leave room
    for the tractor's disc, and start and target must lie in one connected component of the
    free space with every obstacle inflated by the disc radius (inscribed polygons).
    """
    t0 = time.perf_counter()
    start = start or scenario.start_position
    rho = robot_radius(scenario) * (1 - 1e-6)
    target = scenario.target
    dist = obstacle_distances(scenario, target)
    q = len(scenario.ellipses)
    if len(dist) and dist.min() < rho:
        k = int(np.argmin(dist))
        what = f"ellipses[{k}]" if k < q else f"lines[{k - q}]"
        return NoRoute(f"the target is {dist[k]:.3g} from {what}: the tractor (half width {rho:.3g} "
                       "with clearances) cannot stand there", time.perf_counter() - t0)
    if wall_distance(scenario, target) < rho:
        return NoRoute(f"the target is {wall_distance(scenario, target):.3g} from the workspace boundary: "
                       f"the tractor (half width {rho:.3g}) cannot stand there", time.perf_counter() - t0)
    eta1, eta2 = scenario.workspace
    polys = obstacle_polygons(scenario, rho, outer=False)
    free = box(-eta1 + rho, -eta2 + rho, eta1 - rho, eta2 - rho)
    if polys:
        free = free.difference(shapely.union_all(polys))
    s_pt, t_pt = Point(start), Point(target)
    parts = list(getattr(free, "geoms", [free]))
    for part in parts:
        if part.distance(s_pt) < 1e-6:
            if part.distance(t_pt) < 1e-6:
                return None
    return NoRoute(f"the obstacles, each widened by the tractor's half width {rho:.3g} (with clearances), "
                   "separate the start from the target: the train cannot fit through", time.perf_counter() - t0)


# ----------------------------------------------------------------------------- planning
class _Map:
    """Collision polygons and visibility nodes at one inflation."""

    def __init__(self, scenario: Scenario, inflation: float) -> None:
        self.scenario = scenario
        self.r = inflation
        eta1, eta2 = scenario.workspace
        self.box = (-eta1 + inflation, -eta2 + inflation, eta1 - inflation, eta2 - inflation)
        self.polys = obstacle_polygons(scenario, inflation)
        self.tree = shapely.STRtree(self.polys)
        nodes, prev, nxt = [], [], []
        for poly in obstacle_polygons(scenario, inflation + NODE_GAP):
            ring = np.asarray(poly.exterior.coords)[:-1]
            if shapely.is_ccw(poly.exterior) is False:
                ring = ring[::-1]
            nodes.append(ring)
            prev.append(np.roll(ring, 1, axis=0))
            nxt.append(np.roll(ring, -1, axis=0))
        if nodes:
            pts, pv, nx_ = np.concatenate(nodes), np.concatenate(prev), np.concatenate(nxt)
            keep = self.inside_box(pts) & ~self.blocked_points(pts)
            self.nodes, self.prev, self.next = pts[keep], pv[keep], nx_[keep]
        else:
            self.nodes = self.prev = self.next = np.zeros((0, 2))

    def inside_box(self, pts: np.ndarray) -> np.ndarray:
        x0, y0, x1, y1 = self.box
        return (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)

    def blocked_points(self, pts: np.ndarray) -> np.ndarray:
        out = np.zeros(len(pts), dtype=bool)
        if len(pts) and self.polys:
            hit = self.tree.query(shapely.points(pts), predicate="intersects")
            out[hit[0]] = True
        return out


def _tangent(at: np.ndarray, prev: np.ndarray, nxt: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Is the line from polygon vertex ``at`` towards ``other`` a supporting line there
    (both neighbouring vertices on one side)?"""
    d = other - at
    c1 = d[..., 0] * (prev[..., 1] - at[..., 1]) - d[..., 1] * (prev[..., 0] - at[..., 0])
    c2 = d[..., 0] * (nxt[..., 1] - at[..., 1]) - d[..., 1] * (nxt[..., 0] - at[..., 0])
    return c1 * c2 >= -1e-12


def _endpoint_inflation(scenario: Scenario, point: Point2, inflation: float) -> np.ndarray:
    """Per-obstacle inflation for edges at ``point``: an obstacle closer than the inflation
    is inflated only by 95% of its distance, so a point inside the margin can still leave.
    (Walls need no such care: an edge from a point near a wall to a node inside the shrunk
    walls stays in their convex hull.)"""
    return np.minimum(inflation, 0.95 * obstacle_distances(scenario, point))


def plan(scenario: Scenario, margin: float, *, start: Point2 | None = None) -> Route | None:
    """Shortest route from ``start`` (default: the scenario's) to the target with every
    obstacle inflated by B + ``margin``; None if the visibility graph has no path.

    A clear direct segment gives the route (target,): that leg is pure LbCS."""
    t0 = time.perf_counter()
    start = tuple(map(float, start or scenario.start_position))
    target = tuple(map(float, scenario.target))
    r = scenario.robot.half_width + margin
    s, t = np.asarray(start), np.asarray(target)
    rs, rt = _endpoint_inflation(scenario, start, r), _endpoint_inflation(scenario, target, r)
    direct = obstacle_polygons(scenario, np.minimum(rs, rt))
    if not direct or _clear(s[None], t[None], shapely.STRtree(direct))[0]:
        return Route((target,), start, margin, r, _dist(s, t), time.perf_counter() - t0)

    m = _Map(scenario, r)
    nodes, prev, nxt = m.nodes, m.prev, m.next
    k = len(nodes)
    if not k:
        return None
    graph = nx.Graph()
    i, j = np.triu_indices(k, 1)
    ok = _tangent(nodes[i], prev[i], nxt[i], nodes[j]) & _tangent(nodes[j], prev[j], nxt[j], nodes[i])
    i, j = i[ok], j[ok]
    ok = _clear(nodes[i], nodes[j], m.tree)
    i, j = i[ok], j[ok]
    graph.add_weighted_edges_from(zip(i.tolist(), j.tolist(), np.hypot(*(nodes[i] - nodes[j]).T).tolist()))
    trees = {}
    for label, point, rr in (("s", s, rs), ("t", t, rt)):
        tree = trees[label] = m.tree if np.all(rr >= r) else shapely.STRtree(obstacle_polygons(scenario, rr))
        others = np.broadcast_to(point, nodes.shape)
        idx = np.flatnonzero(_tangent(nodes, prev, nxt, others) & _clear(others, nodes, tree))
        graph.add_weighted_edges_from((label, int(a), float(w))
                                      for a, w in zip(idx, np.hypot(*(nodes[idx] - point).T)))
    if "s" not in graph or "t" not in graph:
        return None

    def where(label) -> np.ndarray:  # noqa: ANN001
        return s if label == "s" else t if label == "t" else nodes[label]

    try:
        path = nx.astar_path(graph, "s", "t", heuristic=lambda a, b: _dist(where(a), where(b)), weight="weight")
    except nx.NetworkXNoPath:
        return None
    pts = _widen_corners(scenario, [where(p) for p in path], m, trees["s"], trees["t"])
    pts = _align_entries(scenario, pts, m)
    length = float(sum(_dist(a, b) for a, b in zip(pts, pts[1:])))
    waypoints = tuple((float(p[0]), float(p[1])) for p in pts[1:-1]) + (target,)
    return Route(waypoints, start, margin, r, length, time.perf_counter() - t0)


def subdivide(start: Point2, waypoints: tuple[Point2, ...], max_leg: float) -> tuple[Point2, ...]:
    """``waypoints`` with evenly spaced points inserted on every segment (from ``start``) that
    is longer than ``max_leg``, so no two consecutive points are farther apart than it.

    Why (README, "Leg length bound"): the controller's free speed is about the distance to
    its target over delta1; a leg longer than ~delta1 v_max would run at v_max and drive S1 to
    0. The inserted points lie on the route's own segments, so they are as clear as the route."""
    if not max_leg > 0:
        raise ValueError(f"max_leg must be positive, got {max_leg!r}")
    out: list[Point2] = []
    prev = (float(start[0]), float(start[1]))
    for w in waypoints:
        length = math.hypot(w[0] - prev[0], w[1] - prev[1])
        pieces = max(1, math.ceil(length / max_leg - 1e-9))
        for k in range(1, pieces):
            f = k / pieces
            out.append((prev[0] + f * (w[0] - prev[0]), prev[1] + f * (w[1] - prev[1])))
        out.append((float(w[0]), float(w[1])))
        prev = out[-1]
    return tuple(out)


def segment_clear(scenario: Scenario, a: Point2, b: Point2, inflation: float) -> bool:
    """Does the segment a -> b keep ``inflation`` from every obstacle (less near its ends
    where they are closer, see ``_endpoint_inflation``)?"""
    r = np.minimum(_endpoint_inflation(scenario, a, inflation), _endpoint_inflation(scenario, b, inflation))
    polys = obstacle_polygons(scenario, r)
    return not polys or bool(_clear(np.asarray(a, float)[None], np.asarray(b, float)[None], shapely.STRtree(polys))[0])


def turn_reach(scenario: Scenario) -> float:
    """sqrt(sum l_i^2) over the trailers: how far inside a tight turn the last trailer's axle
    runs from the tractor's path (the steady off-tracking of a trailer chain), at least l_0."""
    return float(max(math.sqrt(sum(li * li for li in scenario.robot.trailer_lengths)), scenario.robot.tractor_length))


def _widen_corners(scenario: Scenario, pts: list[np.ndarray], m: _Map, start_tree: shapely.STRtree,
                   target_tree: shapely.STRtree) -> list[np.ndarray]:
    """Move each corner of the shortest path out along its outer bisector, by up to
    ``turn_reach`` sin(turn / 2) (halved until the two new edges are clear and the corner
    stays inside the walls): the shortest path hugs obstacle corners, around which the
    trailers would cut inside the turn; a wider corner lets the train pass straight first."""
    reach = turn_reach(scenario)
    out = [p.copy() for p in pts]
    for i in range(1, len(out) - 1):
        a, w, b = out[i - 1], out[i], out[i + 1]
        u_in, u_out = w - a, b - w
        n_in, n_out = np.hypot(*u_in), np.hypot(*u_out)
        if n_in < 1e-9 or n_out < 1e-9:
            continue
        u_in, u_out = u_in / n_in, u_out / n_out
        bis = u_in - u_out
        size = np.hypot(*bis)  # = 2 sin(turn / 2)
        if size < 2 * math.sin(math.radians(10.0)):
            continue
        push = reach * 0.5 * size
        for _ in range(4):
            cand = w + push * bis / size
            if m.inside_box(cand[None])[0] and not m.blocked_points(cand[None])[0]:
                in_tree = start_tree if i == 1 else m.tree
                out_tree = target_tree if i == len(out) - 2 else m.tree
                if _clear(a[None], cand[None], in_tree)[0] and _clear(cand[None], b[None], out_tree)[0]:
                    out[i] = cand
                    break
            push *= 0.5
    return out


def _align_entries(scenario: Scenario, pts: list[np.ndarray], m: _Map) -> list[np.ndarray]:
    """Before a corner whose outgoing edge is tight (passes within B + ``TIGHT`` of an
    obstacle: a narrow passage), add a point ``turn_reach`` back along that edge, if both new
    edges are clear: the train then enters the passage straight, not at an angle (a car-like
    train cannot turn in the mouth of a corridor)."""
    reach = turn_reach(scenario)
    raw = _raw_obstacles(scenario)
    if not raw:
        return pts
    tight = scenario.robot.half_width + TIGHT
    out = [pts[0]]
    for i in range(1, len(pts) - 1):
        a, w, b = out[-1], pts[i], pts[i + 1]
        d = b - w
        length = np.hypot(*d)
        if length > 1e-9:
            edge = shapely.linestrings([w, b])
            if min(edge.distance(g) for g in raw) < tight:
                pre = w - min(reach, 0.5 * np.hypot(*(w - a))) * d / length
                if (m.inside_box(pre[None])[0] and not m.blocked_points(pre[None])[0]
                        and _clear(a[None], pre[None], m.tree)[0] and _clear(pre[None], w[None], m.tree)[0]):
                    out.append(pre)
        out.append(w)
    out.append(pts[-1])
    return out


def _raw_obstacles(scenario: Scenario) -> list:
    """The true obstacles for distances: ellipses as inscribed 64-gons, segments as lines."""
    q = len(scenario.ellipses)
    lines = [shapely.linestrings(seg.reshape(2, 2)) for seg in scenario.line_array()]
    if q:
        ell = scenario.ellipse_array()
        polys = list(shapely.polygons(_ellipse_rings(ell, np.zeros(q), outer=False, sides=64)))
    else:
        polys = []
    return polys + lines


def _clear(a: np.ndarray, b: np.ndarray, tree: shapely.STRtree) -> np.ndarray:
    """Which segments a[k] -> b[k] miss every polygon of ``tree``."""
    ok = np.ones(len(a), dtype=bool)
    if len(a) and len(tree.geometries):
        hit = tree.query(shapely.linestrings(np.stack([a, b], axis=1)), predicate="intersects")
        ok[hit[0]] = False
    return ok


def _dist(a: np.ndarray, b: np.ndarray) -> float:
    return float(math.hypot(a[0] - b[0], a[1] - b[1]))
