"""Per-record true clearance of a long run, exact, with most (body, obstacle) pairs pruned.

``geometry.trajectory_clearance`` evaluates every body against every obstacle at every
record, about 5 us a pair: a 20,000-record run among 500 segments would take minutes. Here the
gap between axis-aligned bounding boxes (never more than the true distance) prunes the pairs:
per record and body the obstacle with the smallest gap is evaluated exactly, and then only
the obstacles whose gap is below that value (or, when it overlaps, every obstacle whose box
meets the body's). The result equals ``trajectory_clearance`` (tests/test_maps_clearance.py).
"""

from __future__ import annotations

import numpy as np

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
    for k in np.unique(kinds[~is_seg]):  # one ellipse at a time (its routine takes one ellipse)
        sel = kinds == k
        out[sel] = geometry.rectangle_ellipse_clearance_many(corners[sel], ell[k, :2], ell[k, 2:])
    return out


def _gaps(lo: np.ndarray, hi: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Distances between boxes [lo, hi] (..., 2) and ``boxes`` (K, 4) = (xmin, xmax, ymin, ymax): (..., K)."""
    gx = np.maximum(np.maximum(boxes[:, 0] - hi[..., 0:1], lo[..., 0:1] - boxes[:, 1]), 0.0)
    gy = np.maximum(np.maximum(boxes[:, 2] - hi[..., 1:2], lo[..., 1:2] - boxes[:, 3]), 0.0)
    return np.hypot(gx, gy)


def trajectory_clearance(X: np.ndarray, robot: geometry.RobotGeometry, ellipses: np.ndarray, lines: np.ndarray,
                         eta1: float, eta2: float, chunk: int = 64) -> geometry.TrajectoryClearance:
    """``geometry.trajectory_clearance``, pruned (see the module docstring). Records are taken
    ``chunk`` at a time: consecutive records lie close together, so the obstacles that can be
    nearest to any of them are first narrowed down for the chunk's joint bounding box."""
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
        chunk_gap = _gaps(lo.min(axis=0), hi.max(axis=0), boxes)
        first = int(np.argmin(chunk_gap))
        bound = np.minimum(best, _exact(flat, np.full(t * nb, first), ell, seg))
        worst_bound = float(bound.max())
        near = np.flatnonzero(chunk_gap < worst_bound if worst_bound > 0.0 else chunk_gap <= 0.0)
        near = np.union1d(near, [first])
        gap = _gaps(lo, hi, boxes[near])                                           # (t*nb, k)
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
