"""The route from a start to the target: a clear direct segment, else a clearance route, else
the visibility graph's; remembered for recent maps."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np
import shapely

from .clearance import ROUTE_STEP, clearance_path
from .memo import map_key, remember
from .polygons import clear_segments, connected, distance, endpoint_inflation, obstacle_polygons
from .results import Route, subdivide
from .visibility import visibility_path

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]


def plan(scenario: Scenario, margin: float, *, start: Point2 | None = None, run: float | None = None) -> Route | None:
    """``plan_uncached`` remembered for the last MEMO_SIZE maps, starts, margins and runs (a
    Route is frozen; its ``planning_time`` is that of the first plan)."""
    start = tuple(map(float, start or scenario.start_position))
    return remember(("plan", map_key(scenario), start, float(margin), run),
                    lambda: plan_uncached(scenario, margin, start, run))


def plan_uncached(scenario: Scenario, margin: float, start: Point2, run: float | None) -> Route | None:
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
    rs, rt = endpoint_inflation(scenario, start, r), endpoint_inflation(scenario, target, r)
    direct = obstacle_polygons(scenario, np.minimum(rs, rt))
    if not direct or clear_segments(s[None], t[None], shapely.STRtree(direct))[0]:
        return Route((target,), start, margin, r, distance(s, t), time.perf_counter() - t0)

    m_tree = shapely.STRtree(obstacle_polygons(scenario, r))
    s_tree = m_tree if np.all(rs >= r) else shapely.STRtree(obstacle_polygons(scenario, rs))
    t_tree = m_tree if np.all(rt >= r) else shapely.STRtree(obstacle_polygons(scenario, rt))
    pts = clearance_path(scenario, r, s, t, m_tree, s_tree, t_tree, run)
    if pts is not None:
        # points every ROUTE_STEP along it: each leg then aims at a point close ahead on the route,
        # so the tractor converges onto the route (onto a passage's axis) instead of cutting across
        return make_route(pts, start, target, margin, r, t0, step=ROUTE_STEP)
    # the visibility graph costs (sides of the map)^2: first make sure a route can exist at all
    # (the graph's edges keep r from the obstacles, min(r, rs, rt) near the ends: a superset)
    if not connected(scenario, np.minimum(r, np.minimum(rs, rt)), start, target):
        return None
    pts = visibility_path(scenario, r, s, t, rs, rt)
    return None if pts is None else make_route(pts, start, target, margin, r, t0)

def make_route(pts: list[np.ndarray], start: Point2, target: Point2, margin: float, r: float, t0: float,
           step: float | None = None) -> Route:
    length = float(sum(distance(a, b) for a, b in zip(pts, pts[1:])))
    waypoints = tuple((float(p[0]), float(p[1])) for p in pts[1:-1]) + (target,)
    if step is not None:
        waypoints = subdivide(start, waypoints, step)
    return Route(waypoints, start, margin, r, length, time.perf_counter() - t0)

