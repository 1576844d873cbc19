"""The fallback route: a shortest path in the reduced visibility graph of the inflated
obstacles (nodes: polygon vertices pushed out by NODE_GAP; edges tangent at both ends and
clear of every collision polygon), its corners widened for the trailers and passages entered
straight."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import networkx as nx
import numpy as np
import shapely

from .polygons import clear_segments, distance, obstacle_polygons, raw_obstacles, turn_reach

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]

NODE_GAP = 0.05  # nodes lie this far outside the collision polygons
TIGHT = 2.0  # an edge closer than the half width plus this to an obstacle is a narrow passage


class VisibilityMap:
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


def tangent(at: np.ndarray, prev: np.ndarray, nxt: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Is the line from polygon vertex ``at`` towards ``other`` a supporting line there
    (both neighbouring vertices on one side)?"""
    d = other - at
    c1 = d[..., 0] * (prev[..., 1] - at[..., 1]) - d[..., 1] * (prev[..., 0] - at[..., 0])
    c2 = d[..., 0] * (nxt[..., 1] - at[..., 1]) - d[..., 1] * (nxt[..., 0] - at[..., 0])
    return c1 * c2 >= -1e-12



def visibility_path(scenario: Scenario, r: float, s: np.ndarray, t: np.ndarray, rs: np.ndarray,
                    rt: np.ndarray) -> list[np.ndarray] | None:
    """The shortest path from ``s`` to ``t`` in the reduced visibility graph of the obstacles
    inflated by ``r`` (at the ends by ``rs`` and ``rt``, one per obstacle), its corners
    widened and its passages entered straight; None if the graph has no path."""
    m = VisibilityMap(scenario, r)  # the visibility graph's nodes, only when it is needed
    nodes, prev, nxt = m.nodes, m.prev, m.next
    k = len(nodes)
    if not k:
        return None
    graph = nx.Graph()
    i, j = np.triu_indices(k, 1)
    ok = tangent(nodes[i], prev[i], nxt[i], nodes[j]) & tangent(nodes[j], prev[j], nxt[j], nodes[i])
    i, j = i[ok], j[ok]
    ok = clear_segments(nodes[i], nodes[j], m.tree)
    i, j = i[ok], j[ok]
    graph.add_weighted_edges_from(zip(i.tolist(), j.tolist(), np.hypot(*(nodes[i] - nodes[j]).T).tolist()))
    trees = {}
    for label, point, rr in (("s", s, rs), ("t", t, rt)):
        tree = trees[label] = m.tree if np.all(rr >= r) else shapely.STRtree(obstacle_polygons(scenario, rr))
        others = np.broadcast_to(point, nodes.shape)
        idx = np.flatnonzero(tangent(nodes, prev, nxt, others) & clear_segments(others, nodes, tree))
        graph.add_weighted_edges_from((label, int(a), float(w))
                                      for a, w in zip(idx, np.hypot(*(nodes[idx] - point).T)))
    if "s" not in graph or "t" not in graph:
        return None

    def where(label) -> np.ndarray:  # noqa: ANN001
        return s if label == "s" else t if label == "t" else nodes[label]

    try:
        path = nx.astar_path(graph, "s", "t", heuristic=lambda a, b: distance(where(a), where(b)), weight="weight")
    except nx.NetworkXNoPath:
        return None
    pts = widen_corners(scenario, [where(p) for p in path], m, trees["s"], trees["t"])
    return align_entries(scenario, pts, m)

def widen_corners(scenario: Scenario, pts: list[np.ndarray], m: VisibilityMap, start_tree: shapely.STRtree,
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
                if clear_segments(a[None], cand[None], in_tree)[0] and clear_segments(cand[None], b[None], out_tree)[0]:
                    out[i] = cand
                    break
            push *= 0.5
    return out


def align_entries(scenario: Scenario, pts: list[np.ndarray], m: VisibilityMap) -> list[np.ndarray]:
    """Before a corner whose outgoing edge is tight (passes within B + ``TIGHT`` of an
    obstacle: a narrow passage), add a point ``turn_reach`` back along that edge, if both new
    edges are clear: the train then enters the passage straight, not at an angle (a car-like
    train cannot turn in the mouth of a corridor)."""
    reach = turn_reach(scenario)
    raw = raw_obstacles(scenario)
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
                        and clear_segments(a[None], pre[None], m.tree)[0]
                        and clear_segments(pre[None], w[None], m.tree)[0]):
                    out.append(pre)
        out.append(w)
    out.append(pts[-1])
    return out
