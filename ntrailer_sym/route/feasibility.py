"""Infeasibility, decided up front and conservatively: the tractor's rectangle contains the disc
of radius min(A_0, B) about its reference point, so if the free space of the obstacles
inflated by that radius (inscribed polygons: the free space over-estimated) does not connect
start and target, no collision-free motion exists."""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from .memo import map_key, remember
from .polygons import connected, obstacle_distances, robot_radius, wall_distance
from .results import NoRoute

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]


def feasibility(scenario: Scenario, start: Point2 | None = None) -> NoRoute | None:
    """``NoRoute`` with a one-line reason if no collision-free motion can exist, else None
    (remembered for the last MEMO_SIZE maps and starts)."""
    start = tuple(map(float, start or scenario.start_position))
    return remember(("feasibility", map_key(scenario), start), lambda: prove_feasibility(scenario, start))


def prove_feasibility(scenario: Scenario, start: Point2) -> NoRoute | None:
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
    if connected(scenario, rho, start, target, wall_inflation=rho, outer=False):
        return None
    return NoRoute(f"the obstacles, each widened by the tractor's half width {rho:.3g} (with clearances), "
                   "separate the start from the target: the train cannot fit through", time.perf_counter() - t0)

