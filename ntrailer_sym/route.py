"""Global routes on the static map, for the leg-by-leg escape strategy (``escape``).

The tractor's reference point (midpoint between its axles) is planned for, with every
obstacle inflated by ``r = B + margin`` (B: the bodies' half width with clearance) and the
walls moved in by r. The plan is, first, a **clearance route** (``_clearance_path``): a
shortest path on a grid of exact obstacle distances (scipy.sparse.csgraph) whose cost per unit
length grows as the clearance falls below the inflation plus ``turn_reach`` (the trailers of a
turning train run up to about that far inside the tractor's path), so it runs down the middle of
gaps and corridors and keeps away from corners where there is room; every passage (a narrow
stretch) gets an approach and an exit point on its axis, so the train enters and leaves it
straight; the path is simplified with every segment checked against the collision polygons
below, and given a point every ``ROUTE_STEP``. Where the grid has no path (a passage narrower
than its spacing resolves) the plan falls back to a shortest path in the reduced visibility
graph of the inflated obstacles (shapely for the geometry, networkx for the search):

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
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import networkx as nx
import numpy as np
import shapely
from scipy.ndimage import label as label_components
from scipy.sparse import csr_matrix, dia_matrix
from scipy.sparse.csgraph import dijkstra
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
# Plans and feasibility answers of recent maps, reused: a sweep over gains, limits or timing
# plans the same route for every run (the planner reads only what _map_key holds)
MEMO_SIZE = 64
_MEMO: OrderedDict[tuple, Any] = OrderedDict()


def _map_key(scenario: Scenario) -> tuple:
    """Everything route planning reads from a scenario (all frozen, hashable)."""
    return (scenario.workspace, scenario.ellipses, scenario.lines, scenario.robot,
            tuple(map(float, scenario.target)))


def _memo(key: tuple, compute: Callable[[], Any]) -> Any:
    try:
        hash(key)
    except TypeError:  # a scenario built by hand with lists or arrays inside: planned, not remembered
        return compute()
    if key in _MEMO:
        _MEMO.move_to_end(key)
        return _MEMO[key]
    value = _MEMO[key] = compute()
    if len(_MEMO) > MEMO_SIZE:
        _MEMO.popitem(last=False)
    return value


def feasibility(scenario: Scenario, start: Point2 | None = None) -> NoRoute | None:
    """``NoRoute`` with a one-line reason if no collision-free motion can exist, else None
    (remembered for the last MEMO_SIZE maps and starts)."""
    start = tuple(map(float, start or scenario.start_position))
    return _memo(("feasibility", _map_key(scenario), start), lambda: _feasibility(scenario, start))


def _feasibility(scenario: Scenario, start: Point2) -> NoRoute | None:
    """``NoRoute`` with a one-line reason if no collision-free motion can exist, else None.

    Necessary conditions only (each is proven, never guessed): the target must leave room
    for the tractor's disc, and start and target must lie in one connected component of the
    free space with every obstacle inflated by the disc radius (inscribed polygons).
    """
    t0 = time.perf_counter()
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


def plan(scenario: Scenario, margin: float, *, start: Point2 | None = None, run: float | None = None) -> Route | None:
    """``_plan`` remembered for the last MEMO_SIZE maps, starts, margins and runs (a Route is
    frozen; its ``planning_time`` is that of the first plan)."""
    start = tuple(map(float, start or scenario.start_position))
    return _memo(("plan", _map_key(scenario), start, float(margin), run),
                 lambda: _plan(scenario, margin, start, run))


def _plan(scenario: Scenario, margin: float, start: Point2, run: float | None) -> Route | None:
    """Shortest route from ``start`` to the target with every
    obstacle inflated by B + ``margin``; None if the visibility graph has no path.

    ``run``: the straight run before and after each passage (default ``PASSAGE_RUN``
    turn_reach + the width, shortened to the middle of the room beyond); a given run is only
    shortened where the clearance gets too small (the lookahead search tries longer ones).

    A clear direct segment gives the route (target,): that leg is pure LbCS."""
    t0 = time.perf_counter()
    target = tuple(map(float, scenario.target))
    r = scenario.robot.half_width + margin
    s, t = np.asarray(start), np.asarray(target)
    rs, rt = _endpoint_inflation(scenario, start, r), _endpoint_inflation(scenario, target, r)
    direct = obstacle_polygons(scenario, np.minimum(rs, rt))
    if not direct or _clear(s[None], t[None], shapely.STRtree(direct))[0]:
        return Route((target,), start, margin, r, _dist(s, t), time.perf_counter() - t0)

    m_tree = shapely.STRtree(obstacle_polygons(scenario, r))
    s_tree = m_tree if np.all(rs >= r) else shapely.STRtree(obstacle_polygons(scenario, rs))
    t_tree = m_tree if np.all(rt >= r) else shapely.STRtree(obstacle_polygons(scenario, rt))
    pts = _clearance_path(scenario, r, s, t, m_tree, s_tree, t_tree, run)
    if pts is not None:
        # points every ROUTE_STEP along it: each leg then aims at a point close ahead on the route,
        # so the tractor converges onto the route (onto a passage's axis) instead of cutting across
        return _route(pts, start, target, margin, r, t0, step=ROUTE_STEP)
    m = _Map(scenario, r)  # the visibility graph's nodes, only when it is needed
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
    return _route(pts, start, target, margin, r, t0)


def _route(pts: list[np.ndarray], start: Point2, target: Point2, margin: float, r: float, t0: float,
           step: float | None = None) -> Route:
    length = float(sum(_dist(a, b) for a, b in zip(pts, pts[1:])))
    waypoints = tuple((float(p[0]), float(p[1])) for p in pts[1:-1]) + (target,)
    if step is not None:
        waypoints = subdivide(start, waypoints, step)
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


# ----------------------------------------------------------------------------- clearance routes
GRID_CELLS = 20000  # cells of the clearance grid (its spacing is about sqrt(workspace area / this))
GRID_MIN_SPACING = 0.5
GRID_MAX_SIDE = 2000  # cells along a side at most for an explicit spacing
CLEARANCE_WEIGHT = 2.0  # cost per unit length is 1 + this at the hard clearance, 1 at the wanted clearance
PASSAGE = 0.5  # clearance below r + this turn_reach makes a passage
PASSAGE_RUN = 2.0  # straight run before and after a passage, in turn_reach (+ the width)
JOIN_TURN = math.radians(80.0)  # largest turn where a passage's straight run joins the path
ROUTE_STEP = 8.0  # clearance routes get a point this often (above the default switch_radius 5)
SIMPLIFY = 1.0  # a simplified route stays within this many grid spacings of the grid path


def wanted_clearance(scenario: Scenario, inflation: float) -> float:
    """Clearance a route keeps where the map has room: the inflation plus ``turn_reach`` (the
    trailers of a turning train run up to about that far inside the tractor's path)."""
    return inflation + turn_reach(scenario)


def clearance_grid(scenario: Scenario, cap: float, *, spacing: float | None = None,
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cell centres xs (nx,), ys (ny,) and the distance (ny, nx) from each centre to the nearest
    obstacle or wall, capped at ``cap`` (exact point-segment and point-ellipse distances, the
    latter only where they can be below ``cap`` and the others). ``spacing``: the cells' size
    (default: about GRID_CELLS cells, at least GRID_MIN_SPACING); one asked for is widened to
    keep at most GRID_MAX_SIDE cells a side (bounded memory)."""
    from . import geometry

    eta1, eta2 = scenario.workspace
    if spacing is None:
        h = max(GRID_MIN_SPACING, math.sqrt(4.0 * eta1 * eta2 / GRID_CELLS))
    else:
        h = max(spacing, 2.0 * max(eta1, eta2) / GRID_MAX_SIDE)
    xs = np.arange(-eta1 + 0.5 * h, eta1, h)
    ys = np.arange(-eta2 + 0.5 * h, eta2, h)
    gx, gy = np.meshgrid(xs, ys)
    dist = np.minimum(eta1 - np.abs(gx), eta2 - np.abs(gy))
    np.minimum(dist, cap, out=dist)
    pts = np.stack([gx, gy], axis=-1)
    for a1, b1, a2, b2 in scenario.line_array():
        lo_x, hi_x = min(a1, a2) - cap, max(a1, a2) + cap
        lo_y, hi_y = min(b1, b2) - cap, max(b1, b2) + cap
        ix = slice(*np.searchsorted(xs, [lo_x, hi_x]))
        iy = slice(*np.searchsorted(ys, [lo_y, hi_y]))
        d = geometry.point_segment_distance_many(pts[iy, ix], np.array([a1, b1]), np.array([a2, b2]))
        np.minimum(dist[iy, ix], d, out=dist[iy, ix])
    for o1, o2, a, b in scenario.ellipse_array():
        ix = slice(*np.searchsorted(xs, [o1 - a - cap, o1 + a + cap]))
        iy = slice(*np.searchsorted(ys, [o2 - b - cap, o2 + b + cap]))
        sub, cur = pts[iy, ix], dist[iy, ix]
        # (k - 1) min(a, b), k the point's scaled radius, is a lower bound of its distance to the
        # ellipse: only cells where that is below their current distance need the exact one
        k = np.hypot((sub[..., 0] - o1) / a, (sub[..., 1] - o2) / b)
        todo = (k - 1.0) * min(a, b) < cur
        if todo.any():
            d = geometry.point_ellipse_distance_many(sub[todo], np.array([o1, o2]), np.array([a, b]))
            cur[todo] = np.minimum(cur[todo], d)
    return xs, ys, dist


_GRID_CACHE: list = []  # [(scenario, cap, grid)]: the last scenario's grid, reused across margins


def _cached_grid(scenario: Scenario, cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``clearance_grid`` with the cell centres (n, 2), reused while the same scenario object
    asks for no larger cap (a larger cap only adds exact distances, smaller ones are clipped)."""
    if _GRID_CACHE and _GRID_CACHE[0][0] is scenario and _GRID_CACHE[0][1] >= cap:
        return _GRID_CACHE[0][2]
    xs, ys, dist = clearance_grid(scenario, cap)
    gx, gy = np.meshgrid(xs, ys)
    grid = (xs, ys, dist, np.stack([gx.ravel(), gy.ravel()], axis=1))
    _GRID_CACHE[:] = [(scenario, cap, grid)]
    return grid


def grid_steps(free: np.ndarray) -> Iterator[tuple[int, float, np.ndarray]]:
    """The steps between 8-connected neighbours of a (ny, nx) grid, each pair once: for each of
    the four directions its offset in the flattened grid, its length in cells, and ``ok[i]``:
    cells i and i + offset are both ``free`` and neighbours (no wrap round a row)."""
    ny, nx_ = free.shape
    n_cells = ny * nx_
    flat = free.ravel()
    column = np.arange(n_cells) % nx_
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        off = dy * nx_ + dx
        ok = flat[: n_cells - off] & flat[off:]
        if dx == 1:
            ok &= column[: n_cells - off] < nx_ - 1
        elif dx == -1:
            ok &= column[: n_cells - off] > 0
        yield off, math.hypot(dx, dy), ok


def _clearance_path(scenario: Scenario, r: float, s: np.ndarray, t: np.ndarray, m_tree: shapely.STRtree,
                    s_tree: shapely.STRtree, t_tree: shapely.STRtree,
                    run: float | None = None) -> list[np.ndarray] | None:
    """A route that keeps ``wanted_clearance`` where there is room, else as much as it can (at
    least r): a shortest path on the clearance grid with cost per unit length 1 + w p(c),
    p = ((c* - c) / (c* - r))^2 below the wanted clearance c*, so it runs down the middle of
    gaps and corridors and crosses them square (a slanted crossing spends longer near the
    sides). Then simplified (``_simplify``): every segment is checked against the collision
    polygons. None if the grid has no path (the caller falls back to the visibility graph)."""
    want = wanted_clearance(scenario, r)
    xs, ys, dist, centres = _cached_grid(scenario, want)
    h = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    # free cells keep r from the true obstacles with 3.6% to spare for the collision polygons'
    # excess over them (1 / cos(15 deg) - 1 for the segments' 12-sided caps); whether the steps
    # between them do is checked exactly in ``_simplify``
    free = dist >= 1.036 * r
    ny, nx_ = dist.shape
    idx = np.arange(ny * nx_).reshape(ny, nx_)
    # start and target: joined to the free cells near them by segments that are clear
    flat_free = free.ravel()
    reach = want + 3.0 * h
    ends, joins = [], []
    for point, tree in ((s, s_tree), (t, t_tree)):
        ix = slice(*np.searchsorted(xs, [point[0] - reach, point[0] + reach]))
        iy = slice(*np.searchsorted(ys, [point[1] - reach, point[1] + reach]))
        near = idx[iy, ix].ravel()
        near = near[flat_free[near] & (np.hypot(*(centres[near] - point).T) <= reach)]
        near = near[_clear(np.broadcast_to(point, (len(near), 2)), centres[near], tree)]
        if not len(near):
            return None
        joins.append(near)
    # one component of free cells must hold cells next to both ends
    parts, _ = label_components(free, structure=np.ones((3, 3), dtype=bool))
    flat_parts = parts.ravel()
    if not np.intersect1d(flat_parts[joins[0]], flat_parts[joins[1]]).size:
        return None
    pen = CLEARANCE_WEIGHT * (np.clip((want - dist) / max(want - r, 1e-9), 0.0, 1.0) ** 2)
    flat_pen = pen.ravel()
    n_cells = ny * nx_
    n_all = n_cells + 2
    # grid steps as the diagonals of one banded matrix (cell i -> i + offset, both cells free, no
    # wrap around a row): weight h |step| (1 + mean penalty of the two cells)
    bands, offsets = [], []
    for off, step, ok in grid_steps(free):
        band = np.zeros(n_all)
        band[off: n_cells] = np.where(ok, h * step * (1.0 + 0.5 * (flat_pen[: n_cells - off]
                                                                  + flat_pen[off:])), 0.0)
        bands.append(band)
        offsets.append(off)
    graph = dia_matrix((np.array(bands), np.array(offsets)), shape=(n_all, n_all)).tocsr()
    rows, cols, cost = [], [], []
    for k, (point, near) in enumerate(zip((s, t), joins)):
        node = n_cells + k
        rows.append(np.full(len(near), node))
        cols.append(near)
        cost.append(np.hypot(*(centres[near] - point).T) * (1.0 + flat_pen[near]))
        ends.append(node)
    graph = graph + csr_matrix((np.concatenate(cost), (np.concatenate(rows), np.concatenate(cols))),
                               shape=(n_all, n_all))
    graph.eliminate_zeros()  # explicit zeros would be edges of length 0
    _, pred = dijkstra(graph, directed=False, indices=ends[0], return_predecessors=True)
    if pred[ends[1]] < 0:
        return None
    chain = [ends[1]]
    while chain[-1] != ends[0]:
        chain.append(int(pred[chain[-1]]))
    chain.reverse()
    cells = np.array(chain[1:-1])
    pts = np.concatenate([s[None], centres[cells], t[None]])
    clearance = np.concatenate([[np.inf], dist.ravel()[cells], [np.inf]])
    pts = _straight_passages(scenario, pts, clearance, r, (xs, ys, dist), m_tree, run)
    return _simplify(list(pts), SIMPLIFY * h, m_tree, s_tree, t_tree)


def _straight_passages(scenario: Scenario, pts: np.ndarray, clearance: np.ndarray, r: float,
                       grid: tuple[np.ndarray, np.ndarray, np.ndarray], m_tree: shapely.STRtree,
                       run: float | None = None) -> np.ndarray:
    """Lead the route straight into and out of every passage (a stretch of the path with
    clearance below r + ``PASSAGE`` turn_reach: too narrow for the trailers to cut inside a turn
    there): an approach point before its entry and an exit point after its exit on the passage's
    axis (entry to exit; the path runs down its middle), so the train lines up before it and is
    through before it turns. Each point lies ``PASSAGE_RUN`` turn_reach + the width along the
    axis, or nearer where the clearance along it starts to fall (the middle of the room beyond),
    and joins the path at its nearest point on that side; a point whose segments are not clear
    is left out."""
    xs, ys, dist = grid
    h = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    reach = turn_reach(scenario)
    narrow = clearance < r + PASSAGE * reach
    if not narrow.any():
        return pts
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    edges = np.flatnonzero(np.diff(np.concatenate([[0], narrow.astype(int), [0]])))
    runs: list[list[int]] = []  # runs of narrow points, merged across breaks of a few grid steps
    for a, b in zip(edges[::2], edges[1::2] - 1):
        if runs and arc[a] - arc[runs[-1][1]] < 3.0 * h:
            runs[-1][1] = int(b)
        else:
            runs.append([int(a), int(b)])
    run_len = PASSAGE_RUN * reach + 2.0 * scenario.robot.half_width if run is None else run
    steps = np.arange(1, max(2, int(run_len / h) + 1)) * h

    def look(p: np.ndarray) -> np.ndarray:  # clearance at points (nearest cell)
        ix = np.clip(np.rint((p[:, 0] - xs[0]) / h).astype(int), 0, len(xs) - 1)
        iy = np.clip(np.rint((p[:, 1] - ys[0]) / h).astype(int), 0, len(ys) - 1)
        return dist[iy, ix]

    def roomiest(p: np.ndarray, u: np.ndarray) -> np.ndarray | None:
        """The point on the ray p + s u, s <= run_len, before its clearance first falls (past
        the middle of the room ahead) or gets too small."""
        ray = p + steps[:, None] * u
        c = look(ray)
        stop = c <= 1.05 * r
        if run is None:
            stop |= np.concatenate([[False], c[1:] < np.maximum.accumulate(c)[:-1] - 0.25 * h])
        last = int(np.argmax(stop)) - 1 if stop.any() else len(ray) - 1
        return ray[last] if last >= 0 else None

    out: list[np.ndarray] = []
    done = 0  # points before this index are in ``out``
    for k, (a, b) in enumerate(runs):
        entry, exit_ = pts[a], pts[b]
        axis = exit_ - entry
        if np.hypot(*axis) < 2.0 * h:  # a short run: the path's direction across it
            axis = pts[min(b + 3, len(pts) - 1)] - pts[max(a - 3, 0)]
        size = np.hypot(*axis)
        if size < 1e-9 or a <= done:
            continue
        u = axis / size
        # a passage's runs reach at most half way to the neighbouring passages
        nxt = runs[k + 1][0] if k + 1 < len(runs) else len(pts)
        nxt = int(np.searchsorted(arc, 0.5 * (arc[b] + arc[min(nxt, len(pts) - 1)]), side="right")) \
            if k + 1 < len(runs) else nxt
        first = max(done, int(np.searchsorted(arc, 0.5 * (arc[runs[k - 1][1]] + arc[a]), side="left")) if k else done)
        seg_in: list[np.ndarray] = []
        i = a
        approach = roomiest(entry, -u) if a > 0 else None
        if approach is not None and a > done:
            found = _join(pts, np.arange(first, a)[::-1], approach, u, m_tree)
            if found is not None and _clear(approach[None], entry[None], m_tree)[0]:
                i, seg_in = found, [approach]
        out.extend(pts[done: i + 1] if seg_in else pts[done: a])
        out.extend(seg_in)
        out.extend(pts[a: b + 1])
        done = b + 1
        leave = roomiest(exit_, u) if b < len(pts) - 1 else None
        if leave is not None and b + 1 < nxt and _clear(exit_[None], leave[None], m_tree)[0]:
            found = _join(pts, np.arange(b + 1, nxt), leave, -u, m_tree)
            if found is not None:
                out.append(leave)
                done = found
    out.extend(pts[done:])
    return np.array(out)


def _join(pts: np.ndarray, order: np.ndarray, at: np.ndarray, u: np.ndarray, m_tree: shapely.STRtree) -> int | None:
    """The path point (from ``order``, nearest along the path first) that ``at`` joins: the first
    whose segment from ``at`` is clear and points within ``JOIN_TURN`` of -u (no hairpin at
    ``at``); None if there is none."""
    if not len(order):
        return None
    d = pts[order] - at
    size = np.maximum(np.hypot(*d.T), 1e-12)
    cos = (d @ -u) / size
    clear = _clear(np.broadcast_to(at, (len(order), 2)), pts[order], m_tree) & (size > 1e-9)
    good = np.flatnonzero(clear & (cos >= math.cos(JOIN_TURN)))
    return int(order[good[0]]) if len(good) else None


def _simplify(pts: list[np.ndarray], tol: float, m_tree: shapely.STRtree, s_tree: shapely.STRtree,
              t_tree: shapely.STRtree) -> list[np.ndarray] | None:
    """Douglas-Peucker with a clearance check: the chord pts[i] -> pts[j] replaces the points
    between if none is farther than ``tol`` from it and it misses the collision polygons
    (at the ends, the start's or target's polygons); else split at the farthest point.
    None if a single grid step fails the check (not expected: free cells keep room for it)."""
    arr = np.asarray(pts, dtype=float)
    last = len(arr) - 1
    keep = [0]
    stack = [(0, last)]
    # process left to right so ``keep`` comes out in order
    out_pairs: list[tuple[int, int]] = []
    while stack:
        i, j = stack.pop()
        tree = s_tree if i == 0 else t_tree if j == last else m_tree
        if i == 0 and j == last and j > 1:  # the direct segment was refused already (``plan``)
            stack += [((i + j) // 2, j), (i, (i + j) // 2)]
            continue
        if j - i > 1:
            seg = arr[j] - arr[i]
            ln = np.hypot(*seg)
            mid = arr[i + 1: j] - arr[i]
            dev = np.abs(seg[0] * mid[:, 1] - seg[1] * mid[:, 0]) / ln if ln > 1e-12 else np.hypot(*mid.T)
            far = int(np.argmax(dev))
            if dev[far] > tol or not _clear(arr[i][None], arr[j][None], tree)[0]:
                k = i + 1 + far
                stack.append((k, j))
                stack.append((i, k))
                continue
        elif not _clear(arr[i][None], arr[j][None], tree)[0]:
            return None
        out_pairs.append((i, j))
    keep += [j for _, j in out_pairs]
    return [arr[k] for k in keep]
