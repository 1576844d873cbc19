"""How far the whole train is from the target: the geodesic distance of every body's centre
on the free grid (``ProgressField``), the measure the searches compare runs by."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .. import geometry, route

if TYPE_CHECKING:
    from ..scenario import Scenario


@dataclass(frozen=True)
class ProgressField:
    """Geodesic distance to the target over the grid cells a body's centre can occupy
    (clearance >= the half width), 8-connected steps; other cells take the value of their
    nearest free cell."""

    xs: np.ndarray
    ys: np.ndarray
    distance: np.ndarray  # (ny, nx); inf where the target cannot be reached

    def at(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        h = float(self.xs[1] - self.xs[0])
        ix = np.clip(np.rint((np.asarray(px) - self.xs[0]) / h).astype(int), 0, len(self.xs) - 1)
        iy = np.clip(np.rint((np.asarray(py) - self.ys[0]) / h).astype(int), 0, len(self.ys) - 1)
        return self.distance[iy, ix]

    def train_cost(self, scenario: Scenario, x: np.ndarray) -> float:
        """Sum over the tractor and the trailers of their centres' geodesic distance to the target."""
        cx, cy, _ = geometry.body_centres(x, scenario.robot.lengths)
        return float(np.sum(self.at(cx, cy)))


def progress_field(scenario: Scenario) -> ProgressField:
    half = scenario.robot.half_width
    xs, ys, dist = route.clearance_grid(scenario, 2.0 * half + 1.0)
    h = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    free = dist >= half
    ny, nx_ = dist.shape
    n_cells = ny * nx_
    idx = np.arange(n_cells).reshape(ny, nx_)
    rows, cols, cost = [], [], []
    for off, step, ok in route.grid_steps(free):
        a = np.flatnonzero(ok)
        rows.append(a)
        cols.append(a + off)
        cost.append(np.full(len(a), h * step))
    graph = csr_matrix((np.concatenate(cost), (np.concatenate(rows), np.concatenate(cols))), shape=(n_cells, n_cells))
    tx, ty = scenario.target
    # the target's cell, or the free cell nearest to it
    _, near = distance_transform_edt(~free, return_indices=True)
    jx = int(np.clip(round((tx - xs[0]) / h), 0, nx_ - 1))
    jy = int(np.clip(round((ty - ys[0]) / h), 0, ny - 1))
    source = int(idx[near[0][jy, jx], near[1][jy, jx]])
    d = dijkstra(graph, directed=False, indices=source).reshape(ny, nx_)
    # cells no body centre can occupy: the value of the nearest free cell
    d = d[near[0], near[1]]
    return ProgressField(xs, ys, d)


def train_length(scenario: Scenario) -> float:
    """The train's length: the sum of its hitch lengths."""
    return float(sum(scenario.robot.lengths))
