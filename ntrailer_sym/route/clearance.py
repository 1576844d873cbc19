"""Clearance routes: a shortest path on a grid of exact obstacle distances whose cost grows as
the clearance falls below the wanted one, passages entered and left straight along their
axis, simplified with every segment checked against the collision polygons."""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

import numpy as np
import shapely
from scipy.ndimage import label as label_components
from scipy.sparse import csr_matrix, dia_matrix
from scipy.sparse.csgraph import dijkstra

from .. import geometry
from .polygons import clear_segments, turn_reach

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]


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


GRID_CACHE: list = []  # [(scenario, cap, grid)]: the last scenario's grid, reused across margins


def cached_grid(scenario: Scenario, cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``clearance_grid`` with the cell centres (n, 2), reused while the same scenario object
    asks for no larger cap (a larger cap only adds exact distances, smaller ones are clipped)."""
    if GRID_CACHE and GRID_CACHE[0][0] is scenario and GRID_CACHE[0][1] >= cap:
        return GRID_CACHE[0][2]
    xs, ys, dist = clearance_grid(scenario, cap)
    gx, gy = np.meshgrid(xs, ys)
    grid = (xs, ys, dist, np.stack([gx.ravel(), gy.ravel()], axis=1))
    GRID_CACHE[:] = [(scenario, cap, grid)]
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


def clearance_path(scenario: Scenario, r: float, s: np.ndarray, t: np.ndarray, m_tree: shapely.STRtree,
                    s_tree: shapely.STRtree, t_tree: shapely.STRtree,
                    run: float | None = None) -> list[np.ndarray] | None:
    """A route that keeps ``wanted_clearance`` where there is room, else as much as it can (at
    least r): a shortest path on the clearance grid with cost per unit length 1 + w p(c),
    p = ((c* - c) / (c* - r))^2 below the wanted clearance c*, so it runs down the middle of
    gaps and corridors and crosses them square (a slanted crossing spends longer near the
    sides). Then simplified (``simplify``): every segment is checked against the collision
    polygons. None if the grid has no path (the caller falls back to the visibility graph)."""
    want = wanted_clearance(scenario, r)
    xs, ys, dist, centres = cached_grid(scenario, want)
    h = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    # free cells keep r from the true obstacles with 3.6% to spare for the collision polygons'
    # excess over them (1 / cos(15 deg) - 1 for the segments' 12-sided caps); whether the steps
    # between them do is checked exactly in ``simplify``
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
        near = near[clear_segments(np.broadcast_to(point, (len(near), 2)), centres[near], tree)]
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
    pts = straight_passages(scenario, pts, clearance, r, (xs, ys, dist), m_tree, run)
    return simplify(list(pts), SIMPLIFY * h, m_tree, s_tree, t_tree)


def straight_passages(scenario: Scenario, pts: np.ndarray, clearance: np.ndarray, r: float,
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
            found = join_point(pts, np.arange(first, a)[::-1], approach, u, m_tree)
            if found is not None and clear_segments(approach[None], entry[None], m_tree)[0]:
                i, seg_in = found, [approach]
        out.extend(pts[done: i + 1] if seg_in else pts[done: a])
        out.extend(seg_in)
        out.extend(pts[a: b + 1])
        done = b + 1
        leave = roomiest(exit_, u) if b < len(pts) - 1 else None
        if leave is not None and b + 1 < nxt and clear_segments(exit_[None], leave[None], m_tree)[0]:
            found = join_point(pts, np.arange(b + 1, nxt), leave, -u, m_tree)
            if found is not None:
                out.append(leave)
                done = found
    out.extend(pts[done:])
    return np.array(out)


def join_point(pts: np.ndarray, order: np.ndarray, at: np.ndarray, u: np.ndarray,
               m_tree: shapely.STRtree) -> int | None:
    """The path point (from ``order``, nearest along the path first) that ``at`` joins: the first
    whose segment from ``at`` is clear and points within ``JOIN_TURN`` of -u (no hairpin at
    ``at``); None if there is none."""
    if not len(order):
        return None
    d = pts[order] - at
    size = np.maximum(np.hypot(*d.T), 1e-12)
    cos = (d @ -u) / size
    clear = clear_segments(np.broadcast_to(at, (len(order), 2)), pts[order], m_tree) & (size > 1e-9)
    good = np.flatnonzero(clear & (cos >= math.cos(JOIN_TURN)))
    return int(order[good[0]]) if len(good) else None


def simplify(pts: list[np.ndarray], tol: float, m_tree: shapely.STRtree, s_tree: shapely.STRtree,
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
            if dev[far] > tol or not clear_segments(arr[i][None], arr[j][None], tree)[0]:
                k = i + 1 + far
                stack.append((k, j))
                stack.append((i, k))
                continue
        elif not clear_segments(arr[i][None], arr[j][None], tree)[0]:
            return None
        out_pairs.append((i, j))
    keep += [j for _, j in out_pairs]
    return [arr[k] for k in keep]
