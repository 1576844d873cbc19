"""True clearance of a long run, exact, with most (body, obstacle) pairs pruned: per record
(``trajectory_clearance``), and its smallest value alone (``min_trajectory_clearance``).

``geometry.trajectory_clearance`` evaluates every body against every obstacle at every
record, about 5 us a pair: a 20,000-record run among 500 segments would take minutes. Here the
gap between axis-aligned bounding boxes (never more than the true distance) prunes the pairs:
per record and body the obstacle with the smallest gap is evaluated exactly, and then only
the obstacles whose gap is below that value (or, when it overlaps, every obstacle whose box
meets the body's). The result equals ``trajectory_clearance`` (tests/test_maps_clearance.py).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike

from . import geometry


def _exact(corners: np.ndarray, kinds: np.ndarray, ell: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Exact clearance of rectangles ``corners`` (P, 4, 2) to obstacles ``kinds`` (P,) (ellipses
    first, then segments, numbered as in the combined list)."""
    q = ell.shape[0]
    out = np.empty(len(kinds))
    is_seg = kinds >= q
    if is_seg.any():
        s = seg[kinds[is_seg] - q]
        out[is_seg] = geometry.rectangle_segment_clearance_many(corners[is_seg], s[:, :2], s[:, 2:])
    if (~is_seg).any():
        # every ellipse in one call, each pair with its own centre and semi-axes: exact for disjoint
        # pairs; an overlap's penetration measure is per ellipse, so those pairs are redone one
        # ellipse at a time (the routine's own case)
        ke = kinds[~is_seg]
        vals = geometry.rectangle_ellipse_clearance_many(corners[~is_seg], ell[ke, None, :2], ell[ke, None, 2:])
        for k in np.unique(ke[~(vals > 0.0)]):
            sel = ~(vals > 0.0) & (ke == k)
            vals[sel] = geometry.rectangle_ellipse_clearance_many(corners[~is_seg][sel], ell[k, :2], ell[k, 2:])
        out[~is_seg] = vals
    return out


def _box_gap(lo: np.ndarray, hi: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance between axis-aligned boxes [lo, hi] (..., 2) and boxes
    (..., 4) = (xmin, xmax, ymin, ymax), broadcast; 0 when they overlap."""
    gx = np.maximum(np.maximum(boxes[..., 0] - hi[..., 0], lo[..., 0] - boxes[..., 1]), 0.0)
    gy = np.maximum(np.maximum(boxes[..., 2] - hi[..., 1], lo[..., 1] - boxes[..., 3]), 0.0)
    return np.hypot(gx, gy)


def trajectory_clearance(X: np.ndarray, robot: geometry.RobotGeometry, ellipses: np.ndarray, lines: np.ndarray,
                         eta1: float, eta2: float, chunk: int = 64, narrow: bool = True
                         ) -> geometry.TrajectoryClearance:
    """``geometry.trajectory_clearance``, pruned (see the module docstring). Records are taken
    ``chunk`` at a time: consecutive records lie close together, so the obstacles that can be
    nearest to any of them are first narrowed down for the chunk's joint bounding box (one exact
    evaluation per record and body against the chunk's nearest obstacle).  ``narrow=False`` skips
    that step, for chunks so large (the records of many runs) that every obstacle stays near."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    ell = np.asarray(ellipses, dtype=float).reshape(-1, 4)
    seg = np.asarray(lines, dtype=float).reshape(-1, 4)
    if X.shape[0] == 0 or not np.all(np.isfinite(X)) or ell.shape[0] + seg.shape[0] == 0:
        return geometry.trajectory_clearance(X, robot, ell, seg, eta1, eta2)
    boxes = np.concatenate([
        np.column_stack([ell[:, 0] - ell[:, 2], ell[:, 0] + ell[:, 2], ell[:, 1] - ell[:, 3], ell[:, 1] + ell[:, 3]]),
        np.column_stack([np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2]),
                         np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])])])
    q = ell.shape[0]
    per_record = np.empty(X.shape[0])
    for start in range(0, X.shape[0], chunk):
        corners = geometry.body_rectangles(X[start: start + chunk], robot.lengths, robot.half_length,
                                           robot.half_width)                       # (t, nb, 4, 2)
        t, nb = corners.shape[:2]
        flat = corners.reshape(t * nb, 4, 2)
        lo, hi = flat.min(axis=1), flat.max(axis=1)                                # (t*nb, 2)
        best = geometry.rectangle_workspace_clearance_many(flat, eta1, eta2)
        # the chunk's nearest obstacle bounds every record's clearance; only obstacles whose
        # box is nearer the chunk's box than the largest such bound can matter
        if narrow:
            chunk_gap = _box_gap(lo.min(axis=0)[..., None, :], hi.max(axis=0)[..., None, :], boxes)
            first = int(np.argmin(chunk_gap))
            bound = np.minimum(best, _exact(flat, np.full(t * nb, first), ell, seg))
            worst_bound = float(bound.max())
            near = np.flatnonzero(chunk_gap < worst_bound if worst_bound > 0.0 else chunk_gap <= 0.0)
            near = np.union1d(near, [first])
        else:
            near = np.arange(boxes.shape[0])
        gap = _box_gap(lo[..., None, :], hi[..., None, :], boxes[near])  # (t*nb, k)
        seg_cols = np.flatnonzero(near >= q)
        if seg_cols.size:  # tighter for slanted segments: centre-to-segment distance less the circumradius
            centre, radius = flat.mean(axis=1), np.linalg.norm(flat[:, 0] - flat[:, 2], axis=1) / 2
            s = seg[near[seg_cols] - q]
            d = geometry.point_segment_distance_many(centre[:, None, :], s[None, :, :2], s[None, :, 2:])
            gap[:, seg_cols] = np.maximum(gap[:, seg_cols], d - radius[:, None])
        nearest = np.argmin(gap, axis=1)
        best = np.minimum(best, _exact(flat, near[nearest], ell, seg))
        gap[np.arange(t * nb), nearest] = np.inf
        rows, cols = np.nonzero((gap < best[:, None]) | ((best[:, None] <= 0.0) & (gap <= 0.0)))
        if rows.size:
            np.minimum.at(best, rows, _exact(flat[rows], near[cols], ell, seg))
        per_record[start: start + t] = best.reshape(t, nb).min(axis=1)
    worst = int(np.argmin(per_record))
    body, kind, index = _where(X[worst], robot, ell, seg, eta1, eta2)
    return geometry.TrajectoryClearance(per_record, float(per_record[worst]), worst, body, kind, index)


def _where(x: np.ndarray, robot: geometry.RobotGeometry, ell: np.ndarray, seg: np.ndarray, eta1: float,
           eta2: float) -> tuple[int, str, int]:
    """(body, kind, index) of the smallest clearance at one state, in ``geometry``'s labels and
    column order (ellipses, segments, the four corners' walls), every obstacle evaluated at once."""
    corners = geometry.body_rectangles(x[None, :], robot.lengths, robot.half_length, robot.half_width)[0]
    nb, k = corners.shape[0], ell.shape[0] + seg.shape[0]
    table = np.empty((nb, k + 4))
    if k:
        body = np.repeat(np.arange(nb), k)
        table[:, :k] = _exact(corners[body], np.tile(np.arange(k), nb), ell, seg).reshape(nb, k)
    table[:, k:] = np.minimum(eta1 - np.abs(corners[..., 0]), eta2 - np.abs(corners[..., 1]))
    b, col = np.unravel_index(int(np.argmin(table)), table.shape)
    if col < ell.shape[0]:
        return int(b), geometry.KIND_ELLIPSE, int(col)
    if col < k:
        return int(b), geometry.KIND_LINE, int(col - ell.shape[0])
    return int(b), geometry.KIND_WORKSPACE, int(col - k)


# ----------------------------------------------------------------------------- the smallest value alone
def _separating_lower_bound(cx: np.ndarray, cy: np.ndarray, c: np.ndarray, s: np.ndarray, A: np.ndarray,
                            B: float, k: np.ndarray, ell: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Lower bounds (P,) of the distance between rectangles (centre, heading cos/sin, half
    length A, half width B) and obstacles k, from the gap of the projections on a few axes
    (separating-axis theorem): the rectangle's own axes, x, y, and the direction from the
    obstacle (ellipse centre, closest segment point) to the rectangle's centre."""
    q = ell.shape[0]
    out = np.zeros(cx.shape)

    def rect_extent(dx: np.ndarray, dy: np.ndarray) -> np.ndarray:
        return A * np.abs(c * dx + s * dy) + B * np.abs(s * dx - c * dy)

    axes = [(c, s), (s, -c), (np.ones_like(c), np.zeros_like(c)), (np.zeros_like(c), np.ones_like(c))]
    is_e = k < q
    if is_e.any():
        e = ell[k[is_e]]
        ox, oy, a, b = e[:, 0], e[:, 1], e[:, 2], e[:, 3]
        px, py = cx[is_e], cy[is_e]
        rx, ry = px - ox, py - oy
        dist = np.hypot(rx, ry)
        safe = np.where(dist > 0, dist, 1.0)
        dx, dy = rx / safe, ry / safe
        lb = dist - A[is_e] * np.abs(c[is_e] * dx + s[is_e] * dy) - B * np.abs(s[is_e] * dx - c[is_e] * dy) \
            - np.hypot(a * dx, b * dy)
        for ax, ay in axes:
            ax_e, ay_e = ax[is_e], ay[is_e]
            gap = np.abs(rx * ax_e + ry * ay_e) - (A[is_e] * np.abs(c[is_e] * ax_e + s[is_e] * ay_e)
                                                   + B * np.abs(s[is_e] * ax_e - c[is_e] * ay_e)) \
                - np.hypot(a * ax_e, b * ay_e)
            lb = np.maximum(lb, gap)
        out[is_e] = lb
    is_s = ~is_e
    if is_s.any():
        g = seg[k[is_s] - q]
        x1, y1, x2, y2 = g[:, 0], g[:, 1], g[:, 2], g[:, 3]
        px, py = cx[is_s], cy[is_s]
        sx, sy = x2 - x1, y2 - y1
        t = np.clip(((px - x1) * sx + (py - y1) * sy) / (sx * sx + sy * sy), 0.0, 1.0)
        rx, ry = px - (x1 + t * sx), py - (y1 + t * sy)
        dist = np.hypot(rx, ry)
        safe = np.where(dist > 0, dist, 1.0)
        dx, dy = rx / safe, ry / safe
        cs, ss, As = c[is_s], s[is_s], A[is_s]
        lb = dist - As * np.abs(cs * dx + ss * dy) - B * np.abs(ss * dx - cs * dy)
        for ax, ay in axes:
            ax_s, ay_s = ax[is_s], ay[is_s]
            centre = px * ax_s + py * ay_s
            ext = As * np.abs(cs * ax_s + ss * ay_s) + B * np.abs(ss * ax_s - cs * ay_s)
            p1, p2 = x1 * ax_s + y1 * ay_s, x2 * ax_s + y2 * ay_s
            gap = np.maximum(np.minimum(p1, p2) - (centre + ext), (centre - ext) - np.maximum(p1, p2))
            lb = np.maximum(lb, gap)
        out[is_s] = lb
    return np.maximum(out, 0.0)


def min_trajectory_clearance(X: ArrayLike, robot: geometry.RobotGeometry, ellipses: ArrayLike, lines: ArrayLike,
                             eta1: float, eta2: float, *, block: int = 8, batch: int = 16,
                             first: int = 16) -> float:
    """Smallest true clearance of the protective rectangles over the states X.

    Equal to ``geometry.trajectory_clearance(X, ...).minimum`` (up to rounding), but the exact
    rectangle-vs-obstacle distances are computed only where they can
    matter.  Lower bounds of the true distance prune the (state, body, obstacle) pairs:
    gaps between bounding boxes over blocks of ``block`` consecutive records (the closest
    ``batch`` blocks first, to get a good bound), then a separating-axis bound per pair; a
    pair is evaluated exactly only while its bound is below the best exact value found
    (when that is <= 0, every pair whose bound is 0 is evaluated, so the deepest overlap
    is found).  The walls are exact for every state: a rectangle's extreme coordinates are
    centre +- (A |cos| + B |sin|, A |sin| + B |cos|).
    """
    X = np.atleast_2d(np.asarray(X, dtype=float))
    lengths, A_all = robot.lengths, robot.half_length
    nb = lengths.shape[0]
    # the pruning bounds assume one half width for every body (the scenario schema's case)
    if not np.all(robot.half_width == robot.half_width[0]):
        return geometry.trajectory_clearance(X, robot, ellipses, lines, eta1, eta2).minimum
    B = float(robot.half_width[0])
    cxs, cys, ths = geometry.body_centres(X, lengths)                  # (T, nb)
    coss, sins = np.cos(ths), np.sin(ths)
    ac, as_ = np.abs(coss), np.abs(sins)
    ex, ey = A_all * ac + B * as_, A_all * as_ + B * ac                 # exact half extents of the boxes
    wall = np.minimum(eta1 - (np.abs(cxs) + ex), eta2 - (np.abs(cys) + ey))
    worst = int(np.argmin(wall))  # confirm the wall minimum with geometry's own routine
    tw, bw = divmod(worst, nb)
    corners_w = geometry.body_rectangles(X[tw], lengths, A_all, np.full(nb, B))[bw]
    best = float(geometry.rectangle_workspace_clearance_many(corners_w, eta1, eta2))
    ell = np.asarray(ellipses, dtype=float).reshape(-1, 4)
    seg = np.asarray(lines, dtype=float).reshape(-1, 4)
    if ell.shape[0] + seg.shape[0] == 0 or not np.isfinite(best) or not np.all(np.isfinite(wall)):
        return best if np.all(np.isfinite(wall)) else float("nan")
    boxes = np.concatenate([
        np.column_stack([ell[:, 0] - ell[:, 2], ell[:, 0] + ell[:, 2], ell[:, 1] - ell[:, 3], ell[:, 1] + ell[:, 3]]),
        np.column_stack([np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2]),
                         np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])]),
    ]).reshape(-1, 4)                                                   # (K, 4)
    T = X.shape[0]
    nblk = -(-T // block)
    pad = nblk * block - T

    def blocks(v: np.ndarray, reduce: Callable[..., np.ndarray]) -> np.ndarray:
        if pad:
            v = np.concatenate([v, np.repeat(v[-1:], pad, axis=0)])
        return reduce(v.reshape(nblk, block, nb), axis=1)

    blo = np.stack([blocks(cxs - ex, np.min), blocks(cys - ey, np.min)], axis=-1)  # (nblk, nb, 2)
    bhi = np.stack([blocks(cxs + ex, np.max), blocks(cys + ey, np.max)], axis=-1)
    flat_lb = _box_gap(blo[:, :, None, :], bhi[:, :, None, :], boxes[None, None]).ravel()  # (nblk*nb*K)
    shape = (nblk, nb, boxes.shape[0])
    steps = np.arange(block)

    def keep(lb: np.ndarray) -> np.ndarray:
        return lb < best if best > 0 else lb <= 0.0

    def exact(t: np.ndarray, body: np.ndarray, k: np.ndarray) -> float:
        rows, inv = np.unique(t, return_inverse=True)
        corners = geometry.body_rectangles(X[rows], lengths, A_all, np.full(nb, B))   # (U, nb, 4, 2)
        return float(np.min(_exact(corners[inv.ravel(), body], k, ell, seg)))

    def visit(items: np.ndarray) -> None:
        nonlocal best
        bi, body, k = np.unravel_index(items, shape)
        t = bi[:, None] * block + steps[None, :]                       # (items, block)
        valid = t < T
        t = t[valid]
        body_b = np.broadcast_to(body[:, None], valid.shape)[valid]
        k_b = np.broadcast_to(k[:, None], valid.shape)[valid]
        lb = _separating_lower_bound(cxs[t, body_b], cys[t, body_b], coss[t, body_b], sins[t, body_b],
                                     A_all[body_b], B, k_b, ell, seg)
        sel = np.nonzero(keep(lb))[0]
        if sel.size == 0:
            return
        sel = sel[np.argsort(lb[sel], kind="stable")]
        head, tail = sel[:first], sel[first:]
        best = min(best, exact(t[head], body_b[head], k_b[head]))
        tail = tail[keep(lb[tail])]
        if tail.size:
            best = min(best, exact(t[tail], body_b[tail], k_b[tail]))

    if flat_lb.size > batch:
        head_items = np.argpartition(flat_lb, batch - 1)[:batch]
    else:
        head_items = np.arange(flat_lb.size)
    head_items = head_items[keep(flat_lb[head_items])]
    if head_items.size:
        visit(head_items)  # the closest blocks first: a good bound to prune the rest with
        mask = keep(flat_lb)
        mask[head_items] = False
        rest = np.nonzero(mask)[0]
        if rest.size:
            visit(rest)
    return best


BATCH_ITEMS = 4_000_000  # (block, body, obstacle) bounds held at once by min_trajectory_clearances


def min_trajectory_clearances(Xs: list[np.ndarray], robot: geometry.RobotGeometry, ellipses: ArrayLike,
                              lines: ArrayLike, eta1: float, eta2: float, *, block: int = 8, batch: int = 16,
                              first: int = 16) -> list[float]:
    """``min_trajectory_clearance`` of each of the state arrays ``Xs`` (runs among one set of
    obstacles), the runs pruned together: the same bounds and exact distances, each run with its
    own best value, in a few calls over all records instead of a few dozen per run.  A run's
    value is the least exact distance of its records (walls included), as there: the same number.
    Runs with non-finite states (and scenes outside the pruning's assumptions) go one at a time."""
    ell = np.asarray(ellipses, dtype=float).reshape(-1, 4)
    seg = np.asarray(lines, dtype=float).reshape(-1, 4)
    Xs = [np.atleast_2d(np.asarray(X, dtype=float)) for X in Xs]
    out: list[float] = [0.0] * len(Xs)
    ok = [k for k, X in enumerate(Xs) if X.shape[0] > 0 and np.all(np.isfinite(X))]
    if ell.shape[0] + seg.shape[0] == 0 or not np.all(robot.half_width == robot.half_width[0]):
        ok = []
    # groups of runs whose block bounds (blocks x bodies x obstacles) stay within BATCH_ITEMS
    per_run = robot.lengths.shape[0] * (ell.shape[0] + seg.shape[0])
    groups: list[list[int]] = []
    size = BATCH_ITEMS
    for k in ok:
        items = -(-Xs[k].shape[0] // block) * per_run
        if size + items > BATCH_ITEMS:
            groups.append([])
            size = 0
        groups[-1].append(k)
        size += items
    alone = [k for k in range(len(Xs)) if k not in set(ok)] + [g[0] for g in groups if len(g) == 1]
    for k in alone:
        out[k] = min_trajectory_clearance(Xs[k], robot, ell, seg, eta1, eta2, block=block, batch=batch, first=first)
    for group in groups:
        if len(group) > 1:
            for k, value in zip(group, _pruned_together([Xs[k] for k in group], robot, ell, seg, eta1, eta2,
                                                        block, batch, first)):
                out[k] = value
    return out


def _pruned_together(Xs: list[np.ndarray], robot: geometry.RobotGeometry, ell: np.ndarray, seg: np.ndarray,
                     eta1: float, eta2: float, block: int, batch: int, first: int) -> list[float]:
    """``min_trajectory_clearances`` of finite, non-empty runs among at least one obstacle."""
    ok = list(range(len(Xs)))
    lengths, A_all = robot.lengths, robot.half_length
    nb, B = lengths.shape[0], float(robot.half_width[0])
    T = np.array([Xs[k].shape[0] for k in ok])
    nblk = -(-T // block)
    start = np.concatenate([[0], np.cumsum(nblk * block)[:-1]])             # first record of each run
    # each run padded to whole blocks with its last record, as min_trajectory_clearance pads
    X = np.concatenate([np.concatenate([Xs[k], np.repeat(Xs[k][-1:], n * block - len(Xs[k]), axis=0)])
                        for k, n in zip(ok, nblk)])
    cxs, cys, ths = geometry.body_centres(X, lengths)
    coss, sins = np.cos(ths), np.sin(ths)
    ac, as_ = np.abs(coss), np.abs(sins)
    ex, ey = A_all * ac + B * as_, A_all * as_ + B * ac
    wall = np.minimum(eta1 - (np.abs(cxs) + ex), eta2 - (np.abs(cys) + ey))
    worst = np.array([start[r] * nb + int(np.argmin(wall[start[r]: start[r] + T[r]])) for r in range(len(ok))])
    tw, bw = np.divmod(worst, nb)
    corners_w = geometry.body_rectangles(X[tw], lengths, A_all, np.full(nb, B))[np.arange(len(ok)), bw]
    best = np.asarray(geometry.rectangle_workspace_clearance_many(corners_w, eta1, eta2), dtype=float).reshape(-1)
    boxes = np.concatenate([
        np.column_stack([ell[:, 0] - ell[:, 2], ell[:, 0] + ell[:, 2], ell[:, 1] - ell[:, 3], ell[:, 1] + ell[:, 3]]),
        np.column_stack([np.minimum(seg[:, 0], seg[:, 2]), np.maximum(seg[:, 0], seg[:, 2]),
                         np.minimum(seg[:, 1], seg[:, 3]), np.maximum(seg[:, 1], seg[:, 3])]),
    ]).reshape(-1, 4)
    nblocks = int(nblk.sum())
    blo = np.stack([(cxs - ex).reshape(nblocks, block, nb).min(axis=1),
                    (cys - ey).reshape(nblocks, block, nb).min(axis=1)], axis=-1)
    bhi = np.stack([(cxs + ex).reshape(nblocks, block, nb).max(axis=1),
                    (cys + ey).reshape(nblocks, block, nb).max(axis=1)], axis=-1)
    flat_lb = _box_gap(blo[:, :, None, :], bhi[:, :, None, :], boxes[None, None]).ravel()
    shape = (nblocks, nb, boxes.shape[0])
    block_run = np.repeat(np.arange(len(ok)), nblk)
    item_run = np.repeat(block_run, nb * boxes.shape[0])
    steps = np.arange(block)

    def keep(lb: np.ndarray, run: np.ndarray) -> np.ndarray:
        b = best[run]
        return np.where(b > 0, lb < b, lb <= 0.0)

    def leading(values: np.ndarray, run: np.ndarray, count: int) -> np.ndarray:
        """Positions of each run's ``count`` smallest values (ordered by run, then value)."""
        order = np.lexsort((values, run))
        ranked = run[order]
        rank = np.arange(order.size) - np.searchsorted(ranked, ranked, side="left")
        return order[rank < count]

    def exact(t: np.ndarray, body: np.ndarray, k: np.ndarray, run: np.ndarray) -> None:
        rows, inv = np.unique(t, return_inverse=True)
        corners = geometry.body_rectangles(X[rows], lengths, A_all, np.full(nb, B))
        np.minimum.at(best, run, _exact(corners[inv.ravel(), body], k, ell, seg))

    def visit(items: np.ndarray) -> None:
        bi, body, k = np.unravel_index(items, shape)
        run = block_run[bi]
        t = bi[:, None] * block + steps[None, :]
        valid = t - start[run][:, None] < T[run][:, None]
        t = t[valid]
        body_b = np.broadcast_to(body[:, None], valid.shape)[valid]
        k_b = np.broadcast_to(k[:, None], valid.shape)[valid]
        run_b = np.broadcast_to(run[:, None], valid.shape)[valid]
        lb = _separating_lower_bound(cxs[t, body_b], cys[t, body_b], coss[t, body_b], sins[t, body_b],
                                     A_all[body_b], B, k_b, ell, seg)
        sel = np.nonzero(keep(lb, run_b))[0]
        if sel.size == 0:
            return
        head = sel[leading(lb[sel], run_b[sel], first)]
        exact(t[head], body_b[head], k_b[head], run_b[head])
        tail = np.setdiff1d(sel, head)
        tail = tail[keep(lb[tail], run_b[tail])]
        if tail.size:
            exact(t[tail], body_b[tail], k_b[tail], run_b[tail])

    # each run's items are contiguous (its blocks are): its `batch` smallest by a partition of its own
    bounds = np.concatenate([[0], np.cumsum(nblk)]) * nb * boxes.shape[0]
    head_items = np.concatenate([a + (np.argpartition(flat_lb[a:b], batch - 1)[:batch] if b - a > batch
                                      else np.arange(b - a)) for a, b in zip(bounds[:-1], bounds[1:])])
    head_items = head_items[keep(flat_lb[head_items], item_run[head_items])]
    if head_items.size:
        visit(head_items)  # each run's closest blocks first: a good bound to prune the rest with
        mask = keep(flat_lb, item_run)
        mask[head_items] = False
        rest = np.nonzero(mask)[0]
        if rest.size:
            visit(rest)
    return [float(v) for v in best]
