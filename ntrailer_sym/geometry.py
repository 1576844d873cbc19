"""Plain-numpy geometry of the n-trailer robot, independent of the barrier functions.

Used to check collision-freedom of trajectories and to validate start poses, so it
deliberately shares no code with ``symbolic/`` or the generated kernels: body centres
are recomputed from eq (2) (as corrected in the errata) and every clearance is a true
Euclidean distance between filled shapes, not a barrier value.

Conventions (errata notation): u = (cos th, sin th) is a body's axis, m = (sin th, -cos th)
its lateral direction, A_i the half length and B the half width of its protective
rectangle.  Corners are returned counter-clockwise:
front-left C + A u - B m, rear-left C - A u - B m, rear-right C - A u + B m,
front-right C + A u + B m; side k joins corner k and corner k+1 (mod 4).

Clearance sign convention: positive = Euclidean distance between the filled shapes
(disjoint); <= 0 = the shapes intersect (the magnitude is a penetration measure, see each
function).  The vectorised ``*_many`` helpers take corners of shape (..., 4, 2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

KIND_ELLIPSE = "ellipse"
KIND_LINE = "line"
KIND_WORKSPACE = "workspace"

_NEWTON_STEPS = 60  # point-to-ellipse root: monotone Newton, converged far earlier


# ----------------------------------------------------------------------------- bodies
def body_centres(x: ArrayLike, lengths: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Centres (x_i, y_i) and headings th_i of bodies 0..n; x has shape (..., n+5).

    Corrected eq (2): x_i = x0 - (l0/2) cos th0 - sum_{k=1}^{i-1} l_k cos th_k - (l_i/2) cos th_i,
    i.e. walk back from the tractor centre through the hitches (zero hitch offset).
    """
    x = np.asarray(x, dtype=float)
    lengths = np.asarray(lengths, dtype=float)
    nb = lengths.shape[0]
    if x.shape[-1] != nb + 4:
        raise ValueError(f"state has {x.shape[-1]} entries, expected {nb + 4} for {nb} bodies")
    th = x[..., 2: 2 + nb]
    c, s = np.cos(th), np.sin(th)
    # cum[..., i] = sum_{k=1}^{i} l_k (cos, sin) th_k, so sum_{k=1}^{i-1} + l_i/2 = cum_i - l_i/2
    zero = np.zeros(x.shape[:-1] + (1,))
    cum_c = np.concatenate([zero, np.cumsum(lengths[1:] * c[..., 1:], axis=-1)], axis=-1)
    cum_s = np.concatenate([zero, np.cumsum(lengths[1:] * s[..., 1:], axis=-1)], axis=-1)
    cx = x[..., :1] - 0.5 * lengths[0] * c[..., :1] - cum_c + 0.5 * lengths * c
    cy = x[..., 1:2] - 0.5 * lengths[0] * s[..., :1] - cum_s + 0.5 * lengths * s
    cx[..., 0] = x[..., 0]  # the formula gives x0 for i = 0 too, up to rounding: use it exactly
    cy[..., 0] = x[..., 1]
    return cx, cy, th


def body_rectangles(x: ArrayLike, lengths: ArrayLike, half_length: ArrayLike,
                    half_width: ArrayLike | float) -> FloatArray:
    """Corners (..., n+1, 4, 2) of each body's protective rectangle at state x (..., n+5).

    half_length A_i = (l_i + 2 eps1)/2 per body; half_width B = (b + 2 eps2)/2, scalar or per body.
    """
    cx, cy, th = body_centres(x, lengths)
    nb = cx.shape[-1]
    A = np.broadcast_to(np.asarray(half_length, dtype=float), (nb,))
    B = np.broadcast_to(np.asarray(half_width, dtype=float), (nb,))
    c, s = np.cos(th), np.sin(th)
    ux, uy = A * c, A * s          # A u
    mx, my = B * s, -B * c         # B m
    sl = np.array([1.0, -1.0, -1.0, 1.0])   # longitudinal sign per corner (+ = front)
    sm = np.array([-1.0, -1.0, 1.0, 1.0])   # lateral sign per corner (+ = along m)
    px = cx[..., None] + sl * ux[..., None] + sm * mx[..., None]
    py = cy[..., None] + sl * uy[..., None] + sm * my[..., None]
    return np.stack([px, py], axis=-1)


# ----------------------------------------------------------------------------- primitives
def _cross(ax: FloatArray, ay: FloatArray, bx: FloatArray, by: FloatArray) -> FloatArray:
    return ax * by - ay * bx


def point_segment_distance_many(p: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Distance from points p to segments ab, all (..., 2), broadcast; zero-length segments allowed."""
    p, a, b = (np.asarray(v, dtype=float) for v in (p, a, b))
    d = b - a
    dd = np.sum(d * d, axis=-1)
    t = np.sum((p - a) * d, axis=-1) / np.where(dd > 0.0, dd, 1.0)
    t = np.clip(np.where(dd > 0.0, t, 0.0), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * d), axis=-1)


def segment_distance_many(p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> FloatArray:
    """Exact distance between segments p1p2 and q1q2, all (..., 2), broadcast.

    In 2-D two segments that do not cross are closest at an endpoint of one of them, so the
    distance is 0 for a proper crossing and otherwise the least of the four endpoint-to-
    segment distances. Touching, collinear-overlapping and degenerate segments land in the
    second case with an endpoint at distance 0 (up to rounding), so no special cases are needed.
    """
    p1, p2, q1, q2 = (np.asarray(v, dtype=float) for v in (p1, p2, q1, q2))
    dp, dq = p2 - p1, q2 - q1
    o1 = _cross(dq[..., 0], dq[..., 1], p1[..., 0] - q1[..., 0], p1[..., 1] - q1[..., 1])
    o2 = _cross(dq[..., 0], dq[..., 1], p2[..., 0] - q1[..., 0], p2[..., 1] - q1[..., 1])
    o3 = _cross(dp[..., 0], dp[..., 1], q1[..., 0] - p1[..., 0], q1[..., 1] - p1[..., 1])
    o4 = _cross(dp[..., 0], dp[..., 1], q2[..., 0] - p1[..., 0], q2[..., 1] - p1[..., 1])
    crossing = (np.sign(o1) * np.sign(o2) < 0) & (np.sign(o3) * np.sign(o4) < 0)
    ends = np.minimum(np.minimum(point_segment_distance_many(p1, q1, q2), point_segment_distance_many(p2, q1, q2)),
                      np.minimum(point_segment_distance_many(q1, p1, p2), point_segment_distance_many(q2, p1, p2)))
    return np.where(crossing, 0.0, ends)


def segment_distance(p1: ArrayLike, p2: ArrayLike, q1: ArrayLike, q2: ArrayLike) -> float:
    """Exact Euclidean distance between 2-D segments p1p2 and q1q2 (0 if they intersect)."""
    return float(segment_distance_many(p1, p2, q1, q2))


def _sides(corners: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Start and end points (..., 4, 2) of the 4 sides."""
    return corners, np.roll(corners, -1, axis=-2)


def _halfplanes(corners: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Unit outward normals (..., 4, 2) and offsets (..., 4): inside iff n.p - h <= 0 for all sides.

    Works for either orientation of the corner list (the sign is fixed by the centroid).
    """
    start, end = _sides(corners)
    d = end - start
    nrm = np.stack([d[..., 1], -d[..., 0]], axis=-1)
    nrm = nrm / np.linalg.norm(nrm, axis=-1, keepdims=True)
    h = np.sum(nrm * start, axis=-1)
    centroid = corners.mean(axis=-2)
    flip = np.where(np.sum(nrm * centroid[..., None, :], axis=-1) - h > 0.0, -1.0, 1.0)
    return nrm * flip[..., None], h * flip


def point_rectangle_distance_many(p: ArrayLike, corners: ArrayLike) -> FloatArray:
    """Distance from points p (..., 2) to the filled rectangles (..., 4, 2); 0 inside."""
    p = np.asarray(p, dtype=float)
    corners = np.asarray(corners, dtype=float)
    nrm, h = _halfplanes(corners)
    inside = np.all(np.sum(nrm * p[..., None, :], axis=-1) - h <= 0.0, axis=-1)
    start, end = _sides(corners)
    d = point_segment_distance_many(p[..., None, :], start, end).min(axis=-1)
    return np.where(inside, 0.0, d)


# ----------------------------------------------------------------------------- rectangle vs segment
def rectangle_segment_clearance_many(corners: ArrayLike, a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Vectorised ``rectangle_segment_clearance``: corners (..., 4, 2), a and b (..., 2)."""
    corners = np.asarray(corners, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    nrm, h = _halfplanes(corners)
    # g_k(t) = n_k . (a + t (b-a)) - h_k; depth(t) = max_k g_k(t) is convex and piecewise
    # linear, so its minimum over [0, 1] is at t = 0, 1 or where two g_k are equal.
    g0 = np.sum(nrm * a[..., None, :], axis=-1) - h                     # (..., 4)
    g1 = np.sum(nrm * (b - a)[..., None, :], axis=-1)                   # slopes
    cand = [np.zeros(g0.shape[:-1]), np.ones(g0.shape[:-1])]
    for i in range(4):
        for j in range(i + 1, 4):
            ds = g1[..., i] - g1[..., j]
            # a segment almost parallel to two sides has a tiny ds, and the crossing parameter may
            # overflow to +-inf: it is then far outside [0, 1] and the clip makes it an endpoint,
            # already a candidate (ds != 0, so never 0/0 = nan)
            with np.errstate(over="ignore"):
                t = np.where(ds != 0.0, (g0[..., j] - g0[..., i]) / np.where(ds != 0.0, ds, 1.0), 0.0)
            cand.append(np.clip(t, 0.0, 1.0))
    ts = np.stack(cand, axis=-1)                                          # (..., 14)
    depth = np.max(g0[..., None, :] + ts[..., :, None] * g1[..., None, :], axis=-1).min(axis=-1)
    start, end = _sides(corners)
    dist = segment_distance_many(start, end, a[..., None, :], b[..., None, :]).min(axis=-1)
    return np.where(depth <= 0.0, np.minimum(depth, 0.0), dist)


def rectangle_segment_clearance(corners: ArrayLike, a: ArrayLike, b: ArrayLike) -> float:
    """Distance between the filled rectangle ``corners`` (4, 2) and the segment ab.

    Disjoint: the exact Euclidean distance (> 0). Intersecting (including a segment
    lying inside): minus the largest depth of a segment point inside the rectangle,
    i.e. min over the segment of the signed distance to the rectangle boundary (<= 0).
    """
    return float(rectangle_segment_clearance_many(corners, a, b))


# ----------------------------------------------------------------------------- rectangle vs ellipse
def point_ellipse_distance_many(p: ArrayLike, centre: ArrayLike, semi_axes: ArrayLike) -> FloatArray:
    """Distance from points p (..., 2) OUTSIDE the axis-aligned ellipse to its boundary.

    The closest boundary point is x_i = e_i^2 y_i / (t + e_i^2) with t >= 0 the root of the
    strictly decreasing, convex F(t) = sum (e_i y_i / (t + e_i^2))^2 - 1 (Eberly); Newton from
    below the root (F > 0 there) approaches the root monotonically from below, so it cannot overshoot.
    For points inside (F(0) <= 0) the returned value is 0; callers test intersection first.
    """
    p = np.asarray(p, dtype=float)
    centre = np.asarray(centre, dtype=float)
    e = np.asarray(semi_axes, dtype=float)
    y = np.abs(p - centre)
    e2 = e * e
    # start at a lower bound of the root (F(t) >= (e_min |y| / (t + e_max^2))^2 - 1), which
    # keeps Newton monotone and saves most iterations for far points
    t = np.maximum(e.min() * np.linalg.norm(y, axis=-1) - e2.max(), 0.0)
    for _ in range(_NEWTON_STEPS):
        r = e * y / (t[..., None] + e2)
        f = np.sum(r * r, axis=-1) - 1.0
        df = -2.0 * np.sum(r * r / (t[..., None] + e2), axis=-1)
        step = np.where(f > 0.0, -f / np.where(df < 0.0, df, -1.0), 0.0)
        t = t + step
        if np.all(step <= 1e-16 * (t + e2.max())):
            break
    xb = e2 * y / (t[..., None] + e2)
    outside = np.sum((y / e) ** 2, axis=-1) > 1.0
    return np.where(outside, np.linalg.norm(y - xb, axis=-1), 0.0)


def rectangle_ellipse_clearance_many(corners: ArrayLike, centre: ArrayLike, semi_axes: ArrayLike) -> FloatArray:
    """Vectorised ``rectangle_ellipse_clearance``: corners (..., 4, 2), one ellipse."""
    corners = np.asarray(corners, dtype=float)
    centre = np.asarray(centre, dtype=float)
    e = np.asarray(semi_axes, dtype=float)
    # exact intersection test in the frame where the ellipse is the unit disk
    sc = (corners - centre) / e                                       # a parallelogram
    start, end = _sides(sc)
    side_d = point_segment_distance_many(np.zeros(2), start, end).min(axis=-1)
    d = end - start
    orient = _cross(d[..., 0], d[..., 1], -start[..., 0], -start[..., 1])
    origin_inside = np.all(orient >= 0.0, axis=-1) | np.all(orient <= 0.0, axis=-1)
    scaled = np.where(origin_inside, 0.0, side_d)                    # distance origin -> parallelogram
    hit = scaled <= 1.0
    # disjoint: the closest pair has a corner as its rectangle point (point-to-ellipse
    # distance) or a side-interior point, whose partner is an ellipse point with normal
    # parallel to that side's normal, i.e. a support point of the ellipse in +-normal.
    corner_d = point_ellipse_distance_many(corners, centre, e).min(axis=-1)
    nrm, _ = _halfplanes(corners)
    best = corner_d
    sides_a, sides_b = _sides(corners)
    for sign in (1.0, -1.0):
        w = sign * nrm * e                                            # e * direction
        sup = centre + e * w / np.linalg.norm(w, axis=-1, keepdims=True)
        best = np.minimum(best, point_segment_distance_many(sup, sides_a, sides_b).min(axis=-1))
    # penetration indicator when intersecting: (scaled distance - 1) * min semi-axis, which is
    # exactly minus the penetration depth for a circle whose centre is outside the rectangle
    return np.where(hit, (scaled - 1.0) * e.min(), best)


def rectangle_ellipse_clearance(corners: ArrayLike, centre: ArrayLike, semi_axes: ArrayLike) -> float:
    """Clearance between the filled rectangle ``corners`` (4, 2) and a filled axis-aligned ellipse.

    Intersection is decided exactly (up to rounding in the affine map): scaled to the unit
    disk, the rectangle becomes a parallelogram, and they meet iff the origin is inside it
    or one of its sides comes within distance 1 of the origin; then the result is <= 0.
    Disjoint: the true Euclidean distance, computed without sampling from a finite candidate
    set that contains the closest pair (corner-to-ellipse distances by a converged root
    solve, and ellipse support points to sides), accurate to ~1e-12 relative.
    """
    return float(rectangle_ellipse_clearance_many(corners, centre, semi_axes))


# ----------------------------------------------------------------------------- workspace
def rectangle_workspace_clearance_many(corners: ArrayLike, eta1: float, eta2: float) -> FloatArray:
    """Per rectangle (...,): min over corners of (eta1 - |x|, eta2 - |y|)."""
    corners = np.asarray(corners, dtype=float)
    return np.minimum(eta1 - np.abs(corners[..., 0]), eta2 - np.abs(corners[..., 1])).min(axis=-1)


def rectangle_workspace_clearance(corners: ArrayLike, eta1: float, eta2: float) -> float:
    """Distance from the rectangle to the walls x = +-eta1, y = +-eta2 (a box is convex,
    so the corners decide); negative when a corner is outside the workspace."""
    return float(rectangle_workspace_clearance_many(corners, eta1, eta2))


# ----------------------------------------------------------------------------- rectangle-rectangle
def _side_normals(corners: FloatArray) -> FloatArray:
    """Unit normals (..., 2, 2) of two adjacent sides of each rectangle (..., 4, 2)."""
    d = corners[..., 1:3, :] - corners[..., 0:2, :]
    n = np.stack([-d[..., 1], d[..., 0]], axis=-1)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def rectangle_rectangle_clearance_many(c1: ArrayLike, c2: ArrayLike) -> FloatArray:
    """Clearance between filled rectangles c1 and c2, corners (..., 4, 2), broadcast (bodies of
    different trains). Disjointness by the separating-axis theorem over the four side normals;
    disjoint rectangles are as far apart as their closest pair of sides (16 exact segment
    distances); overlapping ones get minus the smallest overlap of their projections."""
    c1, c2 = np.broadcast_arrays(np.asarray(c1, dtype=float), np.asarray(c2, dtype=float))
    axes = np.concatenate([_side_normals(c1), _side_normals(c2)], axis=-2)       # (..., 4, 2)
    p1 = np.einsum("...kd,...jd->...kj", axes, c1)                                # (..., 4 axes, 4 corners)
    p2 = np.einsum("...kd,...jd->...kj", axes, c2)
    separation = np.maximum(p2.min(-1) - p1.max(-1), p1.min(-1) - p2.max(-1)).max(-1)
    dist = segment_distance_many(c1[..., :, None, :], np.roll(c1, -1, axis=-2)[..., :, None, :],
                                 c2[..., None, :, :], np.roll(c2, -1, axis=-2)[..., None, :, :])
    dist = dist.reshape(dist.shape[:-2] + (16,)).min(-1)
    return np.where(separation > 0.0, dist, np.minimum(separation, 0.0))


# ----------------------------------------------------------------------------- reports
@dataclass(frozen=True)
class RobotGeometry:
    """Body lengths l_i (kinematics), rectangle half lengths A_i and half widths B."""

    lengths: FloatArray
    half_length: FloatArray
    half_width: FloatArray

    @classmethod
    def of(cls, lengths: ArrayLike, half_length: ArrayLike, half_width: ArrayLike | float) -> RobotGeometry:
        lengths = np.asarray(lengths, dtype=float)
        nb = lengths.shape[0]
        return cls(lengths, np.broadcast_to(np.asarray(half_length, float), (nb,)).copy(),
                   np.broadcast_to(np.asarray(half_width, float), (nb,)).copy())


@dataclass(frozen=True)
class ClearanceReport:
    """Smallest clearance at one state. ``index`` is the obstacle row for ellipses and
    lines, the corner (0..3) for the workspace; ``body`` is 0 for the tractor."""

    minimum: float
    ellipse: float
    line: float
    workspace: float
    body: int
    kind: str
    index: int

    @property
    def clear(self) -> bool:
        return self.minimum > 0.0


@dataclass(frozen=True)
class TrajectoryClearance:
    """Per-record minimum clearance (T,) and where the overall minimum occurs."""

    per_record: FloatArray
    minimum: float
    record: int
    body: int
    kind: str
    index: int

    @property
    def clear(self) -> bool:
        return self.minimum > 0.0


def _obstacle_table(corners: FloatArray, ellipses: ArrayLike, lines: ArrayLike,
                    eta1: float, eta2: float) -> tuple[FloatArray, list[tuple[str, int]]]:
    """Clearances (..., nb, K) for every (body, obstacle) pair, K = q + m + 4 corners."""
    ellipses = np.asarray(ellipses, dtype=float).reshape(-1, 4)
    lines = np.asarray(lines, dtype=float).reshape(-1, 4)
    cols: list[FloatArray] = []
    labels: list[tuple[str, int]] = []
    for l, (o1, o2, a, b) in enumerate(ellipses):
        cols.append(rectangle_ellipse_clearance_many(corners, (o1, o2), (a, b)))
        labels.append((KIND_ELLIPSE, l))
    for k, (a1, b1, a2, b2) in enumerate(lines):
        cols.append(rectangle_segment_clearance_many(corners, np.array([a1, b1]), np.array([a2, b2])))
        labels.append((KIND_LINE, k))
    wall = np.minimum(eta1 - np.abs(corners[..., 0]), eta2 - np.abs(corners[..., 1]))  # (..., nb, 4)
    for j in range(4):
        cols.append(wall[..., j])
        labels.append((KIND_WORKSPACE, j))
    return np.stack(cols, axis=-1), labels


def _kind_min(table: FloatArray, labels: list[tuple[str, int]], kind: str) -> FloatArray:
    idx = [c for c, (k, _) in enumerate(labels) if k == kind]
    if not idx:
        return np.full(table.shape[:-2], np.inf)
    return table[..., idx].min(axis=(-1, -2))


def clearance_report(x: ArrayLike, geometry: RobotGeometry, ellipses: ArrayLike, lines: ArrayLike,
                     eta1: float, eta2: float) -> ClearanceReport:
    """Smallest clearance of every body against ellipses (q, 4) rows (o1, o2, a, b), segments
    (m, 4) rows (a1, b1, a2, b2) and the workspace |x| < eta1, |y| < eta2, at state x."""
    corners = body_rectangles(x, geometry.lengths, geometry.half_length, geometry.half_width)
    table, labels = _obstacle_table(corners, ellipses, lines, eta1, eta2)      # (nb, K)
    body, col = np.unravel_index(int(np.argmin(table)), table.shape)
    kind, index = labels[col]
    return ClearanceReport(float(table[body, col]), float(_kind_min(table, labels, KIND_ELLIPSE)),
                           float(_kind_min(table, labels, KIND_LINE)),
                           float(_kind_min(table, labels, KIND_WORKSPACE)), int(body), kind, int(index))


def trajectory_clearance(X: ArrayLike, geometry: RobotGeometry, ellipses: ArrayLike, lines: ArrayLike,
                         eta1: float, eta2: float, chunk: int = 2048) -> TrajectoryClearance:
    """``clearance_report`` over records X (T, n+5), vectorised over records in chunks
    (bounded memory); returns the per-record minimum and the overall worst location."""
    X = np.atleast_2d(np.asarray(X, dtype=float))
    if X.shape[0] == 0:
        raise ValueError("empty trajectory")
    per_record = np.empty(X.shape[0])
    worst = (np.inf, 0, 0, KIND_WORKSPACE, 0)
    for start in range(0, X.shape[0], chunk):
        corners = body_rectangles(X[start: start + chunk], geometry.lengths, geometry.half_length,
                                  geometry.half_width)
        table, labels = _obstacle_table(corners, ellipses, lines, eta1, eta2)  # (t, nb, K)
        flat = table.reshape(table.shape[0], -1)
        per_record[start: start + table.shape[0]] = flat.min(axis=1)
        r, cell = np.unravel_index(int(np.argmin(flat)), flat.shape)
        if flat[r, cell] < worst[0] or np.isnan(flat[r, cell]):  # a NaN record is reported, not hidden
            body, col = divmod(int(cell), table.shape[-1])
            worst = (float(flat[r, cell]), start + int(r), body, *labels[col])
            if np.isnan(worst[0]):
                break
    minimum, record, body, kind, index = worst
    return TrajectoryClearance(per_record, minimum, record, body, kind, int(index))


# ----------------------------------------------------------------------------- fast minimum
def _box_gap(lo: np.ndarray, hi: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance between axis-aligned boxes [lo, hi] (..., 2) and boxes
    (..., 4) = (xmin, xmax, ymin, ymax), broadcast; 0 when they overlap."""
    gx = np.maximum(np.maximum(boxes[..., 0] - hi[..., 0], lo[..., 0] - boxes[..., 1]), 0.0)
    gy = np.maximum(np.maximum(boxes[..., 2] - hi[..., 1], lo[..., 1] - boxes[..., 3]), 0.0)
    return np.hypot(gx, gy)


def _exact_pairs(rects: np.ndarray, k: np.ndarray, ell: np.ndarray, seg: np.ndarray) -> float:
    """Smallest geometry clearance between rectangles (P, 4, 2) and obstacles k (P,):
    indices < q are ellipses (rows o1, o2, a, b), the others segments (a1, b1, a2, b2).

    One call per obstacle kind: segment endpoints broadcast per pair (documented); the
    ellipse routine broadcasts per-pair centres and semi-axes exactly for disjoint pairs,
    so only an overlap (value <= 0, whose penetration measure is per ellipse) or a failure
    of the batched call falls back to one call per ellipse.
    """
    best = math.inf
    q = ell.shape[0]
    is_e = k < q
    if is_e.any():
        r, ke = rects[is_e], k[is_e]
        try:
            vals = np.asarray(rectangle_ellipse_clearance_many(r, ell[ke, None, :2], ell[ke, None, 2:]))
            if vals.shape != ke.shape:
                raise ValueError("shape")
            bad = ~(vals > 0.0)
        except Exception:  # noqa: BLE001 - fall back to one call per ellipse
            vals, bad = np.full(ke.shape, np.inf), np.ones(ke.shape, dtype=bool)
        if bad.any():
            vals = vals.copy()
            for kk in np.unique(ke[bad]):
                sel = bad & (ke == kk)
                vals[sel] = rectangle_ellipse_clearance_many(r[sel], ell[kk, :2], ell[kk, 2:])
        best = min(best, float(np.min(vals)))
    if (~is_e).any():
        r, ks = rects[~is_e], k[~is_e] - q
        vals = rectangle_segment_clearance_many(r, seg[ks, :2], seg[ks, 2:])
        best = min(best, float(np.min(vals)))
    return best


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


def min_trajectory_clearance(X: ArrayLike, geometry: RobotGeometry, ellipses: ArrayLike, lines: ArrayLike,
                             eta1: float, eta2: float, *, block: int = 8, batch: int = 16,
                             first: int = 16) -> float:
    """Smallest true clearance of the protective rectangles over the states X.

    Equal to ``trajectory_clearance(X, ...).minimum`` (up to rounding), but the exact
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
    lengths, A_all = geometry.lengths, geometry.half_length
    nb = lengths.shape[0]
    # the pruning bounds assume one half width for every body (the scenario schema's case)
    if not np.all(geometry.half_width == geometry.half_width[0]):
        return trajectory_clearance(X, geometry, ellipses, lines, eta1, eta2).minimum
    B = float(geometry.half_width[0])
    cxs, cys, ths = body_centres(X, lengths)                  # (T, nb)
    coss, sins = np.cos(ths), np.sin(ths)
    ac, as_ = np.abs(coss), np.abs(sins)
    ex, ey = A_all * ac + B * as_, A_all * as_ + B * ac                 # exact half extents of the boxes
    wall = np.minimum(eta1 - (np.abs(cxs) + ex), eta2 - (np.abs(cys) + ey))
    worst = int(np.argmin(wall))  # confirm the wall minimum with geometry's own routine
    tw, bw = divmod(worst, nb)
    corners_w = body_rectangles(X[tw], lengths, A_all, np.full(nb, B))[bw]
    best = float(rectangle_workspace_clearance_many(corners_w, eta1, eta2))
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
        corners = body_rectangles(X[rows], lengths, A_all, np.full(nb, B))   # (U, nb, 4, 2)
        return _exact_pairs(corners[inv.ravel(), body], k, ell, seg)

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
