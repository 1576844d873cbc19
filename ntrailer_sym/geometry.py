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
    # every point on its own: its own ellipse's bounds, and its root frozen once converged, so a
    # point's distance does not depend on which other points share the call (sweeps evaluate the
    # records of many runs at once and must get each run's own numbers)
    e_min, e2_max = np.min(e, axis=-1), np.max(e2, axis=-1)
    # start at a lower bound of the root (F(t) >= (e_min |y| / (t + e_max^2))^2 - 1), which
    # keeps Newton monotone and saves most iterations for far points
    t = np.maximum(e_min * np.linalg.norm(y, axis=-1) - e2_max, 0.0)
    shape = np.broadcast_shapes(y.shape, e.shape)
    ys, es = np.broadcast_to(y, shape).reshape(-1, 2), np.broadcast_to(e, shape).reshape(-1, 2)
    ts = np.broadcast_to(t, shape[:-1]).ravel().copy()
    e2s, tops = es * es, np.broadcast_to(e2_max, shape[:-1]).ravel()
    todo = np.arange(ts.size)  # the points not converged yet (the others keep their root)
    for _ in range(_NEWTON_STEPS):
        ya, ea, e2a, ta = ys[todo], es[todo], e2s[todo], ts[todo]
        r = ea * ya / (ta[:, None] + e2a)
        f = np.sum(r * r, axis=-1) - 1.0
        df = -2.0 * np.sum(r * r / (ta[:, None] + e2a), axis=-1)
        with np.errstate(over="ignore"):  # overflows only where f <= 0 (y ~ 0): np.where drops those
            step = np.where(f > 0.0, -f / np.where(df < 0.0, df, -1.0), 0.0)
        ta = ta + step
        ts[todo] = ta
        todo = todo[~(step <= 1e-16 * (ta + tops[todo]))]
        if todo.size == 0:
            break
    t = ts.reshape(shape[:-1])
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
