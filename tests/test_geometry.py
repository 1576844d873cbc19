"""Property tests of ntrailer_sym.geometry, and of the generated barriers against it.

The generated modules are compiled once per test module, in a temporary directory, for
n = 1 (two bodies, so the trailer position formula is exercised too), q = 1, m = 1.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import sympy as sp
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ntrailer_sym import geometry, kernels, layout, symbolic

N, Q, M = 1, 1, 1
SHAPE = layout.Shape(N, Q, M)
ETA = (60.0, 55.0)
SETTINGS = settings(deadline=None, max_examples=150, suppress_health_check=[HealthCheck.too_slow])

# ----------------------------------------------------------------------------- helpers


def make_params(shape: layout.Shape, lengths, half_length, half_width, ellipses=None, lines=None,
                workspace=ETA) -> np.ndarray:
    """Flat parameter vector (layout.param_fields) with positive weights everywhere."""
    p = np.zeros(layout.param_size(shape))

    def put(name: str, values) -> None:
        f = layout.field(shape, name)
        p[f.offset: f.offset + f.size] = np.ravel(values)

    put("lengths", lengths)
    put("half_length", half_length)
    put("half_width", np.broadcast_to(half_width, (shape.bodies,)))
    put("target", [30.0, -30.0])
    put("limits", [5.0, 2.75, 1.4])
    put("workspace", workspace)
    put("ellipses", np.zeros((shape.q, 4)) + [0.0, 0.0, 1.0, 1.0] if ellipses is None else ellipses)
    put("lines", np.zeros((shape.m, 4)) + [50.0, 50.0, 51.0, 50.0] if lines is None else lines)
    for name in ("alpha", "xi", "xi_star", "varsigma", "varsigma_star", "chi", "chi_star"):
        put(name, np.full(layout.field(shape, name).size, 0.01))
    put("delta", [10.0, 10.0])
    return p


def barrier_index(shape: layout.Shape, body: int, kind: str, side: int, j: int, obstacle: int = 0) -> int:
    """Index into mod.barriers for kind 'W' (ellipse) / 'R' (line), side 'short'/'long', j = 1, 2;
    kind 'U' / 'U*' uses j = 1..4 (corner). Checked against layout.barrier_name below."""
    base = 2 + shape.n + body * layout.barriers_per_body(shape)
    if kind == "W":
        return base + 4 * obstacle + (0 if side == "short" else 2) + j - 1
    if kind == "R":
        return base + 4 * shape.q + 4 * obstacle + (0 if side == "short" else 2) + j - 1
    return base + 4 * shape.q + 4 * shape.m + 2 * (j - 1) + (0 if kind == "U" else 1)


def side_segment(centre: np.ndarray, th: float, A: float, B: float, side: str, j: int) -> tuple[np.ndarray, np.ndarray]:
    """Short side j: centre C - (-1)^j A u spanning 2B along m; long side j: C + (-1)^j B m, 2A along u."""
    u = np.array([math.cos(th), math.sin(th)])
    m = np.array([math.sin(th), -math.cos(th)])
    sg = (-1.0) ** j
    mid, half = (centre - sg * A * u, B * m) if side == "short" else (centre + sg * B * m, A * u)
    return mid - half, mid + half


def point_seg(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Test-local point-to-segment distance, points p (k, 2)."""
    d = b - a
    dd = d @ d
    t = np.zeros(len(p)) if dd == 0 else np.clip((p - a) @ d / dd, 0.0, 1.0)
    return np.hypot(*(p - a - t[:, None] * d).T)


def qp_segment_distance(p1, p2, q1, q2) -> float:
    """Exact alternative: |p1 + s dp - q1 - t dq|^2 is a convex quadratic on [0,1]^2, so its
    minimum is the interior stationary point (if any) or the minimum along one of the 4 edges;
    every candidate is a feasible pair, so the least candidate is the distance."""
    p1, p2, q1, q2 = (np.asarray(v, float) for v in (p1, p2, q1, q2))
    dp, dq, r = p2 - p1, q2 - q1, p1 - q1
    a, b, c, d, e = dp @ dp, dp @ dq, dq @ dq, dp @ r, dq @ r
    cands = []
    det = a * c - b * b
    if det > 1e-14 * max(a * c, 1e-300):
        s, t = (b * e - c * d) / det, (a * e - b * d) / det
        if 0 <= s <= 1 and 0 <= t <= 1:
            cands.append((s, t))
    for s in (0.0, 1.0):  # edge s fixed: minimise over t
        t = np.clip((b * s + e) / c, 0, 1) if c > 0 else 0.0
        cands.append((s, t))
    for t in (0.0, 1.0):
        s = np.clip((b * t - d) / a, 0, 1) if a > 0 else 0.0
        cands.append((s, t))
    return min(float(np.linalg.norm(r + s * dp - t * dq)) for s, t in cands)


def brute_segment_distance(p1, p2, q1, q2, k: int = 4001) -> float:
    """Dense sampling of both segments, each sample against the other segment."""
    p1, p2, q1, q2 = (np.asarray(v, float) for v in (p1, p2, q1, q2))
    s = np.linspace(0.0, 1.0, k)[:, None]
    return float(min(point_seg(p1 + s * (p2 - p1), q1, q2).min(), point_seg(q1 + s * (q2 - q1), p1, p2).min()))


def rect_frame(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Centre, unit axis u, unit lateral, half length and half width of a rectangle from its corners."""
    c = corners.mean(axis=0)
    e1, e2 = corners[0] - corners[1], corners[2] - corners[1]
    return c, e1 / np.linalg.norm(e1), e2 / np.linalg.norm(e2), np.linalg.norm(e1) / 2, np.linalg.norm(e2) / 2


def signed_rect_distance(pts: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Signed distance of points (k, 2) to the filled rectangle: distance outside, -depth inside."""
    c, u, w, A, B = rect_frame(corners)
    du, dw = np.abs((pts - c) @ u) - A, np.abs((pts - c) @ w) - B
    outside = np.hypot(np.maximum(du, 0), np.maximum(dw, 0))
    return np.where((du <= 0) & (dw <= 0), np.maximum(du, dw), outside)


# ----------------------------------------------------------------------------- strategies
coord = st.floats(-30, 30, allow_nan=False)
small_int = st.integers(-12, 12).map(float)
point = st.tuples(coord, coord).map(np.array)
grid_point = st.tuples(small_int, small_int).map(np.array)
axis_angle = st.sampled_from([0.0, math.pi / 2, math.pi, -math.pi / 2, math.pi / 4, -3 * math.pi / 4])
angle = st.one_of(axis_angle, st.floats(-math.pi, math.pi))


@st.composite
def segment_pairs(draw) -> tuple[np.ndarray, ...]:
    """Generic, parallel, axis-aligned, collinear-overlapping, touching, crossing and degenerate pairs.

    Special cases live on an integer grid (with dyadic fractions), so parallelism, collinearity
    and touching hold exactly in floating point."""
    kind = draw(st.sampled_from(["generic", "parallel", "axis", "collinear", "touching", "crossing", "degenerate"]))
    p1, p2 = draw(grid_point), draw(grid_point)
    if kind == "generic":
        return draw(point), draw(point), draw(point), draw(point)
    if kind == "parallel":
        k1, k2 = draw(st.integers(-4, 4)) / 2, draw(st.integers(-4, 4)) / 2
        off = draw(grid_point)
        return p1, p2, p1 + off + k1 * (p2 - p1), p1 + off + k2 * (p2 - p1)
    if kind == "axis":
        horiz = draw(st.booleans())
        a, b, c, d, y1, y2 = (draw(small_int) for _ in range(6))
        mk = (lambda x, y: np.array([x, y])) if horiz else (lambda x, y: np.array([y, x]))
        return mk(a, y1), mk(b, y1), mk(c, y2 if draw(st.booleans()) else y1), mk(d, y2)
    if kind == "collinear":
        s1, s2 = draw(st.integers(-8, 8)) / 4, draw(st.integers(-8, 8)) / 4
        return p1, p2, p1 + s1 * (p2 - p1), p1 + s2 * (p2 - p1)
    if kind == "touching":  # an endpoint of q lies on p (T junction or shared endpoint)
        s = draw(st.integers(0, 4)) / 4
        return p1, p2, p1 + s * (p2 - p1), draw(grid_point)
    if kind == "crossing":
        mid = draw(grid_point)
        d1, d2 = draw(grid_point), draw(grid_point)
        return mid - d1, mid + d1 / 2, mid - d2 / 4, mid + d2
    return p1, p1.copy(), draw(grid_point), draw(st.sampled_from([p1, p2]))


# ----------------------------------------------------------------------------- segment distance
@SETTINGS
@given(segment_pairs())
def test_segment_distance_matches_exact_and_sampled(seg) -> None:
    p1, p2, q1, q2 = seg
    d = geometry.segment_distance(p1, p2, q1, q2)
    scale = 1.0 + max(np.abs(np.concatenate(seg)).max(), 1.0)
    assert d >= 0.0
    assert d == pytest.approx(qp_segment_distance(p1, p2, q1, q2), abs=1e-12 * scale)
    brute = brute_segment_distance(p1, p2, q1, q2)
    # sampling overestimates by at most half a sample spacing of the longer segment
    slack = max(np.linalg.norm(p2 - p1), np.linalg.norm(q2 - q1)) / 4000
    assert d <= brute + 1e-12 * scale
    assert d >= brute - slack - 1e-12 * scale
    # symmetric in the two segments and in their endpoint order
    assert geometry.segment_distance(q2, q1, p1, p2) == pytest.approx(d, abs=1e-12 * scale)


@pytest.mark.parametrize("p1, p2, q1, q2, expected", [
    ((0, 0), (4, 0), (1, 2), (3, 2), 2.0),             # parallel, overlapping projections
    ((0, 0), (4, 0), (6, 3), (9, 3), math.hypot(2, 3)),  # parallel, disjoint projections
    ((0, 0), (4, 0), (2, 0), (7, 0), 0.0),             # collinear overlapping
    ((0, 0), (4, 0), (5, 0), (7, 0), 1.0),             # collinear disjoint
    ((0, 0), (4, 0), (2, 0), (2, 5), 0.0),             # T junction
    ((0, 0), (4, 4), (0, 4), (4, 0), 0.0),             # proper crossing
    ((0, 0), (0, 4), (1, 1), (1, 1), 1.0),             # one degenerate (a point)
    ((2, 2), (2, 2), (5, 6), (5, 6), 5.0),             # both degenerate
])
def test_segment_distance_explicit(p1, p2, q1, q2, expected) -> None:
    assert geometry.segment_distance(p1, p2, q1, q2) == pytest.approx(expected, abs=1e-14)
    assert geometry.segment_distance(p1, p2, q1, q2) == pytest.approx(qp_segment_distance(p1, p2, q1, q2), abs=1e-14)


# ----------------------------------------------------------------------------- bodies
@settings(deadline=None, max_examples=50)
@given(st.lists(st.floats(-math.pi, math.pi), min_size=6, max_size=6), coord, coord,
       st.lists(st.floats(0.5, 6.0), min_size=6, max_size=6))
def test_body_rectangles_shape_and_hitches(thetas, x0, y0, lengths) -> None:
    n = 5
    x = np.array([x0, y0, *thetas, 0.3, -0.2])
    L = np.array(lengths)
    A, B = L / 2 + 0.3, 1.1
    R = geometry.body_rectangles(x, L, A, B)
    assert R.shape == (n + 1, 4, 2)
    cx, cy, th = geometry.body_centres(x, L)
    for i in range(n + 1):
        c, u, w, a, b = rect_frame(R[i])
        assert np.allclose(c, [cx[i], cy[i]], atol=1e-12)
        assert a == pytest.approx(A[i]) and b == pytest.approx(B)
        assert np.allclose(u, [math.cos(th[i]), math.sin(th[i])], atol=1e-12)  # corner 0 is in front
        assert abs(u @ w) < 1e-12 and np.allclose(R[i][0] - R[i][1], R[i][3] - R[i][2], atol=1e-12)
        e1, e2 = R[i][1] - R[i][0], R[i][2] - R[i][1]
        assert e1[0] * e2[1] - e1[1] * e2[0] > 0  # counter-clockwise
    # zero hitch offset: front of body i = rear axle point of body i-1
    for i in range(1, n + 1):
        front = np.array([cx[i], cy[i]]) + L[i] / 2 * np.array([math.cos(th[i]), math.sin(th[i])])
        rear = np.array([cx[i - 1], cy[i - 1]]) - L[i - 1] / 2 * np.array([math.cos(th[i - 1]), math.sin(th[i - 1])])
        assert np.allclose(front, rear, atol=1e-12)
    # batch form equals per-state form
    assert np.array_equal(geometry.body_rectangles(np.stack([x, x]), L, A, B)[1], R)


def test_body_centres_match_symbolic_model() -> None:
    n = 4
    xs = sp.symbols("x0 y0")
    ths = list(sp.symbols(f"t0:{n + 1}"))
    ls = list(sp.symbols(f"l0:{n + 1}"))
    poses = symbolic.body_poses(n, xs[0], xs[1], ths, ls)
    f = sp.lambdify((xs, ths, ls), [[px, py] for px, py, _ in poses])
    rng = np.random.default_rng(3)
    for _ in range(20):
        x = np.concatenate([rng.uniform(-20, 20, 2), rng.uniform(-3, 3, n + 1), [0.0, 0.0]])
        L = rng.uniform(1, 6, n + 1)
        cx, cy, _ = geometry.body_centres(x, L)
        assert np.allclose(np.column_stack([cx, cy]), np.array(f(x[:2], x[2:2 + n + 1], L)), atol=1e-12)


# ----------------------------------------------------------------------------- clearances vs brute force
@st.composite
def rectangles(draw) -> np.ndarray:
    x = np.array([draw(st.floats(-10, 10)), draw(st.floats(-10, 10)), draw(angle), 0.0, 0.0])
    return geometry.body_rectangles(x, [4.0], [draw(st.floats(0.2, 4.0))], draw(st.floats(0.2, 3.0)))[0]


@SETTINGS
@given(rectangles(), point, st.one_of(point, st.tuples(st.floats(-8, 8), st.floats(-8, 8)).map(np.array)))
def test_rectangle_segment_clearance_vs_sampling(corners, a, b) -> None:
    clear = geometry.rectangle_segment_clearance(corners, a, b)
    s = np.linspace(0.0, 1.0, 6001)[:, None]
    brute = signed_rect_distance(a + s * (b - a), corners).min()
    pts = a + s[::600] * (b - a)
    assert np.allclose(geometry.point_rectangle_distance_many(pts, corners),
                       np.maximum(signed_rect_distance(pts, corners), 0.0), atol=1e-12)
    slack = np.linalg.norm(b - a) / 6000 / 2  # the signed distance is 1-Lipschitz
    assert clear <= brute + 1e-9
    assert clear >= brute - slack - 1e-9
    # sign: <= 0 exactly when some point of the segment is in the filled rectangle
    if brute < -slack:
        assert clear < 0.0
    if brute > slack:
        assert clear > 0.0
        sides = [(corners[k], corners[(k + 1) % 4]) for k in range(4)]
        assert clear == pytest.approx(min(qp_segment_distance(p, q, a, b) for p, q in sides), abs=1e-9)


def test_rectangle_segment_inside_is_negative() -> None:
    corners = geometry.body_rectangles(np.array([1.0, 2.0, 0.3, 0.0, 0.0]), [4.0], [3.0], 1.5)[0]
    c, u, w, A, B = rect_frame(corners)
    a, b = c - 0.5 * u, c + 0.5 * u + 0.2 * w
    expected = signed_rect_distance(np.linspace(a, b, 10001), corners).min()
    assert geometry.rectangle_segment_clearance(corners, a, b) == pytest.approx(expected, abs=1e-4)
    assert geometry.rectangle_segment_clearance(corners, a, b) < 0.0


@pytest.mark.parametrize("tiny", [1e-310, -1e-310, 5e-324, 1e-300])
@pytest.mark.parametrize("a, expected", [((3.0, 0.0), 2.0), ((0.0, -4.0), 3.0), ((0.5, 0.25), -0.5),
                                         ((2.0, 2.0), math.sqrt(2.0))])
def test_a_segment_of_subnormal_length_gives_its_point_clearance(tiny, a, expected) -> None:
    """The depths of two parallel sides then have slopes differing by ~tiny and their crossing
    parameter overflows (once a RuntimeWarning): the clearance is still that of the point a."""
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    a = np.array(a)
    for b in (a + [0.0, tiny], a + [tiny, 0.0]):
        with np.errstate(over="raise", divide="raise", invalid="raise"):
            clear = geometry.rectangle_segment_clearance(corners, a, b)
        assert clear == pytest.approx(expected, rel=1e-15)
        assert clear == geometry.rectangle_segment_clearance(corners, a, a)


ellipse_axes = st.tuples(st.floats(0.3, 6.0), st.floats(0.3, 6.0)).map(np.array)


@settings(deadline=None, max_examples=120, suppress_health_check=[HealthCheck.too_slow])
@given(rectangles(), st.tuples(st.floats(-15, 15), st.floats(-15, 15)).map(np.array), ellipse_axes)
def test_rectangle_ellipse_clearance_vs_sampling(corners, centre, axes) -> None:
    clear = geometry.rectangle_ellipse_clearance(corners, centre, axes)
    k = 40000
    phi = np.linspace(0.0, 2 * np.pi, k, endpoint=False)
    rim = centre + axes * np.column_stack([np.cos(phi), np.sin(phi)])
    rim_d = signed_rect_distance(rim, corners)
    spacing = axes.max() * 2 * np.pi / k  # bound on the arc length between samples
    # brute-force intersection of the filled shapes: boundaries cross, or one contains the other
    t = np.linspace(0.0, 1.0, 4001)[:, None]
    edge = np.concatenate([corners[j] + t * (corners[(j + 1) % 4] - corners[j]) for j in range(4)])
    in_ellipse = np.sum(((edge - centre) / axes) ** 2, axis=1) <= 1.0
    hit = in_ellipse.any() or (rim_d <= 0).any() or signed_rect_distance(centre[None], corners)[0] <= 0
    if hit:
        assert clear <= 0.0
    else:
        brute = rim_d.min()
        assert clear <= brute + 1e-9
        assert clear >= brute - spacing - 1e-9
        if brute > 2 * spacing:
            assert clear > 0.0


@SETTINGS
@given(rectangles(), st.tuples(st.floats(-15, 15), st.floats(-15, 15)).map(np.array), ellipse_axes,
       st.floats(0.0, 0.999), st.floats(0.0, 2 * np.pi), st.integers(0, 3))
def test_ellipse_hit_when_a_corner_is_inside(corners, centre, axes, r, phi, j) -> None:
    inside = centre + r * axes * np.array([math.cos(phi), math.sin(phi)])
    moved = corners + (inside - corners[j])  # translate the rectangle: corner j inside the ellipse
    assert geometry.rectangle_ellipse_clearance(moved, centre, axes) <= 0.0


@SETTINGS
@given(rectangles(), st.tuples(st.floats(-15, 15), st.floats(-15, 15)).map(np.array), st.floats(0.3, 6.0))
def test_circle_clearance_is_signed_distance(corners, centre, r) -> None:
    d = signed_rect_distance(centre[None], corners)[0]
    assume(d > 0)  # the negative branch is exact for circles whose centre is outside
    assert geometry.rectangle_ellipse_clearance(corners, centre, (r, r)) == pytest.approx(d - r, abs=1e-9)


@SETTINGS
@given(rectangles(), st.floats(5.0, 20.0), st.floats(5.0, 20.0))
def test_workspace_clearance_vs_sampling(corners, eta1, eta2) -> None:
    t = np.linspace(0.0, 1.0, 1001)[:, None]
    edge = np.concatenate([corners[j] + t * (corners[(j + 1) % 4] - corners[j]) for j in range(4)])
    brute = np.minimum(eta1 - np.abs(edge[:, 0]), eta2 - np.abs(edge[:, 1])).min()
    assert geometry.rectangle_workspace_clearance(corners, eta1, eta2) == pytest.approx(brute, abs=1e-12)


def _scene(rng: np.random.Generator, n: int, q: int, m: int):
    geo = geometry.RobotGeometry.of(np.r_[5.0, np.full(n, 4.0)], np.r_[2.8, np.full(n, 2.3)], 1.7)
    ell = np.column_stack([rng.uniform(-40, 40, (q, 2)), rng.uniform(1, 4, (q, 2))])
    lines = rng.uniform(-40, 40, (m, 4))
    return geo, ell, lines


def test_trajectory_clearance_matches_reports() -> None:
    rng = np.random.default_rng(7)
    n, q, m = 3, 3, 4
    geo, ell, lines = _scene(rng, n, q, m)
    T = 300
    X = np.column_stack([rng.uniform(-50, 50, (T, 2)), rng.uniform(-1, 1, (T, n + 1)), np.zeros((T, 2))])
    tc = geometry.trajectory_clearance(X, geo, ell, lines, *ETA, chunk=64)  # several chunks
    reports = [geometry.clearance_report(x, geo, ell, lines, *ETA) for x in X]
    assert np.allclose(tc.per_record, [r.minimum for r in reports], rtol=0, atol=1e-12)
    worst = int(np.argmin(tc.per_record))
    assert tc.record == worst and tc.minimum == tc.per_record[worst]
    r = reports[worst]
    assert (tc.body, tc.kind, tc.index) == (r.body, r.kind, r.index)
    for rep, x in zip(reports[:40], X[:40]):
        corners = geometry.body_rectangles(x, geo.lengths, geo.half_length, geo.half_width)
        e = min(geometry.rectangle_ellipse_clearance(c, o[:2], o[2:]) for c in corners for o in ell)
        s = min(geometry.rectangle_segment_clearance(c, o[:2], o[2:]) for c in corners for o in lines)
        w = min(geometry.rectangle_workspace_clearance(c, *ETA) for c in corners)
        assert (rep.ellipse, rep.line, rep.workspace) == pytest.approx((e, s, w), abs=1e-12)
        assert rep.minimum == min(e, s, w)
        # the reported location attains the minimum
        c = corners[rep.body]
        if rep.kind == geometry.KIND_ELLIPSE:
            value = geometry.rectangle_ellipse_clearance(c, ell[rep.index, :2], ell[rep.index, 2:])
        elif rep.kind == geometry.KIND_LINE:
            value = geometry.rectangle_segment_clearance(c, lines[rep.index, :2], lines[rep.index, 2:])
        else:
            value = min(ETA[0] - abs(c[rep.index, 0]), ETA[1] - abs(c[rep.index, 1]))
        assert value == pytest.approx(rep.minimum, abs=1e-12)


def test_report_without_obstacles() -> None:
    geo = geometry.RobotGeometry.of([5.0], [2.8], 1.7)
    rep = geometry.clearance_report(np.array([0.0, 0.0, 0.0, 0.0, 0.0]), geo, np.zeros((0, 4)), np.zeros((0, 4)), *ETA)
    assert rep.ellipse == math.inf and rep.line == math.inf
    assert rep.kind == geometry.KIND_WORKSPACE and rep.minimum == pytest.approx(ETA[1] - 1.7)


# ----------------------------------------------------------------------------- generated barriers
@pytest.fixture(scope="module")
def mods(kernel_dir) -> dict[str, object]:
    return {mdt: kernels.load(N, Q, M, mdt, directory=kernel_dir, quiet=True) for mdt in ("exact", "paper")}


def test_barrier_index_matches_layout_names() -> None:
    for body in range(SHAPE.bodies):
        for j in (1, 2):
            assert f"body {body} " in layout.barrier_name(SHAPE, barrier_index(SHAPE, body, "W", "short", j))
            assert f"W (short side j={j})" in layout.barrier_name(SHAPE, barrier_index(SHAPE, body, "W", "short", j))
            assert f"W* (long side j={j})" in layout.barrier_name(SHAPE, barrier_index(SHAPE, body, "W", "long", j))
            assert f"R (short side j={j})" in layout.barrier_name(SHAPE, barrier_index(SHAPE, body, "R", "short", j))
            assert f"R* (long side j={j})" in layout.barrier_name(SHAPE, barrier_index(SHAPE, body, "R", "long", j))
        for j in range(1, 5):
            for kind in ("U", "U*"):
                name = layout.barrier_name(SHAPE, barrier_index(SHAPE, body, kind, "", j))
                assert f"body {body} " in name and f"corner {j} vs workspace: {kind} (" in name


@st.composite
def robots(draw) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """State x of a 1-trailer robot (both bodies often axis-aligned), lengths, half lengths, B."""
    th0 = draw(angle)
    th1 = th0 + draw(st.one_of(st.just(0.0), st.floats(-1.2, 1.2)))
    x = np.array([draw(st.floats(-15, 15)), draw(st.floats(-15, 15)), th0, th1, 0.5, 0.1])
    L = np.array([draw(st.floats(1.0, 6.0)), draw(st.floats(1.0, 6.0))])
    return x, L, L / 2 + draw(st.floats(0.0, 0.5)), draw(st.floats(0.2, 2.0))


def _pose(x, L, i):
    cx, cy, th = geometry.body_centres(x, L)
    return np.array([cx[i], cy[i]]), float(th[i])


@st.composite
def line_near_body(draw, x, L) -> np.ndarray:
    """A segment near body i: random, parallel to its axis or lateral direction, or axis-aligned."""
    centre, th = _pose(x, L, draw(st.integers(0, 1)))
    start = centre + np.array([draw(st.floats(-8, 8)), draw(st.floats(-8, 8))])
    length = draw(st.floats(0.3, 12.0))
    kind = draw(st.sampled_from(["random", "along_u", "along_m", "horizontal", "vertical"]))
    direction = {"random": np.array([math.cos(a := draw(st.floats(-math.pi, math.pi))), math.sin(a)]),
                 "along_u": np.array([math.cos(th), math.sin(th)]),
                 "along_m": np.array([math.sin(th), -math.cos(th)]),
                 "horizontal": np.array([1.0, 0.0]), "vertical": np.array([0.0, 1.0])}[kind]
    return np.concatenate([start, start + length * direction])


@settings(deadline=None, max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_line_barriers_are_half_squared_side_distance(mods, data) -> None:
    x, L, A, B = data.draw(robots())
    seg = data.draw(line_near_body(x, L))
    p = make_params(SHAPE, L, A, B, lines=seg[None])
    bars = mods["exact"].barriers(x, p)
    for i in range(SHAPE.bodies):
        centre, th = _pose(x, L, i)
        for side in ("short", "long"):
            for j in (1, 2):
                s1, s2 = side_segment(centre, th, A[i], B, side, j)
                d = geometry.segment_distance(s1, s2, seg[:2], seg[2:])
                R = bars[barrier_index(SHAPE, i, "R", side, j)]
                assert R == pytest.approx(0.5 * d * d, rel=1e-9, abs=1e-10), (i, side, j)


@pytest.mark.parametrize("offset", [-9.0, -6.0, -4.0, -3.0, -1.0, 0.0, 1.0, 2.5, 4.0, 7.0])
@pytest.mark.parametrize("gap", [0.05, 0.5, 2.0])
def test_line_barriers_scenario1_axis_aligned(mods, gap, offset) -> None:
    """Scenario-1-like: axis-aligned bodies next to axis-aligned segments, slid past the
    sides (the paper's independent clamps jump here; the barrier must stay exact)."""
    L = np.array([5.0, 4.0])
    A, B = L / 2 + 0.3, 1.7
    x = np.array([3.0, -2.0, 0.0, 0.0, 0.0, 0.0])
    rects = geometry.body_rectangles(x, L, A, B)
    top = rects[:, :, 1].max()       # horizontal segment above the robot, length 3
    front = rects[:, :, 0].max()     # vertical segment in front of the tractor, length 2
    cases = [np.array([x[0] + offset, top + gap, x[0] + offset + 3.0, top + gap]),
             np.array([front + gap, x[1] + offset / 2, front + gap, x[1] + offset / 2 + 2.0])]
    for seg in cases:
        bars = mods["exact"].barriers(x, make_params(SHAPE, L, A, B, lines=seg[None]))
        for i in range(SHAPE.bodies):
            centre, th = _pose(x, L, i)
            for side in ("short", "long"):
                for j in (1, 2):
                    s1, s2 = side_segment(centre, th, A[i], B, side, j)
                    d = qp_segment_distance(s1, s2, seg[:2], seg[2:])
                    R = bars[barrier_index(SHAPE, i, "R", side, j)]
                    assert R == pytest.approx(0.5 * d * d, rel=1e-12, abs=1e-14), (i, side, j)
        # and the closest side attains the rectangle clearance given by geometry
        clear = min(geometry.rectangle_segment_clearance(r, seg[:2], seg[2:]) for r in rects)
        rmin = min(bars[barrier_index(SHAPE, i, "R", sd, j)]
                   for i in range(SHAPE.bodies) for sd in ("short", "long") for j in (1, 2))
        assert math.sqrt(2 * rmin) == pytest.approx(clear, abs=1e-12)


def _ellipse_side_min(s1: np.ndarray, s2: np.ndarray, ell: np.ndarray, k: int = 20001) -> tuple[float, float]:
    """Dense minimum over the side of 0.5((px-o1)^2/a^2 + (py-o2)^2/b^2 - 1) and its sampling error bound."""
    t = np.linspace(0.0, 1.0, k)[:, None]
    pts = s1 + t * (s2 - s1)
    vals = 0.5 * (((pts - ell[:2]) / ell[2:]) ** 2).sum(axis=1) - 0.5
    curvature = 0.5 * (((s2 - s1) / ell[2:]) ** 2).sum()  # leading coefficient of the quadratic
    return float(vals.min()), curvature * (0.5 / (k - 1)) ** 2


@st.composite
def ellipse_near(draw, x, L, circle: bool = False) -> np.ndarray:
    centre, _ = _pose(x, L, draw(st.integers(0, 1)))
    a = draw(st.floats(0.3, 6.0))
    b = a if circle else draw(st.floats(0.3, 6.0))
    return np.array([centre[0] + draw(st.floats(-10, 10)), centre[1] + draw(st.floats(-10, 10)), a, b])


@settings(deadline=None, max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_exact_ellipse_barrier_is_side_minimum(mods, data) -> None:
    x, L, A, B = data.draw(robots())
    ell = data.draw(ellipse_near(x, L, circle=data.draw(st.booleans())))
    p = make_params(SHAPE, L, A, B, ellipses=ell[None])
    exact, paper = mods["exact"].barriers(x, p), mods["paper"].barriers(x, p)
    rects = geometry.body_rectangles(x, L, A, B)
    for i in range(SHAPE.bodies):
        centre, th = _pose(x, L, i)
        ws = []
        for side in ("short", "long"):
            for j in (1, 2):
                k = barrier_index(SHAPE, i, "W", side, j)
                s1, s2 = side_segment(centre, th, A[i], B, side, j)
                brute, err = _ellipse_side_min(s1, s2, ell)
                tol = 1e-9 * (1 + abs(brute))
                assert brute - err - tol <= exact[k] <= brute + tol, (i, side, j)
                # the paper's lambda is some point of the side: never below the minimum
                assert paper[k] >= exact[k] - tol
                if ell[2] == ell[3]:  # circle: Euclidean projection = minimiser of W
                    assert paper[k] == pytest.approx(exact[k], rel=1e-9, abs=1e-9)
                ws.append(exact[k])
        # exact mode: a side point in the ellipse makes W <= 0; all W > 0 and the ellipse
        # centre outside the rectangle (so the ellipse is not inside it) means clearance
        clear = geometry.rectangle_ellipse_clearance(rects[i], ell[:2], ell[2:])
        if min(ws) <= -1e-9:
            assert clear <= 0.0
        centre_out = signed_rect_distance(ell[None, :2], rects[i])[0] > 0
        if min(ws) > 1e-9 and centre_out:
            assert clear > 0.0


def test_paper_ellipse_barrier_misses_a_collision(mods) -> None:
    """Constructed case (errata check [2]): an oblique tractor and a thin ellipse. The paper's
    Euclidean projection keeps every W, W* > 0 although the rectangle enters the ellipse;
    the exact-mode minimiser reports it and differs from the paper value."""
    L = np.array([5.0, 4.0])
    A, B = L / 2 + 0.3, 1.7
    x = np.array([0.0, 0.0, -0.48, -0.48, 0.0, 0.0])
    ell = np.array([5.24, -1.45, 3.43, 0.457])
    p = make_params(SHAPE, L, A, B, ellipses=ell[None])
    idx = [barrier_index(SHAPE, 0, "W", side, j) for side in ("short", "long") for j in (1, 2)]
    paper, exact = mods["paper"].barriers(x, p)[idx], mods["exact"].barriers(x, p)[idx]
    corners = geometry.body_rectangles(x, L, A, B)[0]
    assert geometry.rectangle_ellipse_clearance(corners, ell[:2], ell[2:]) < 0.0
    assert np.all(paper > 0.0)
    assert exact.min() < 0.0
    assert np.max(paper - exact) > 1.0
    # with a circle of the same centre the two modes agree
    circle = np.array([5.24, -1.45, 1.2, 1.2])
    p = make_params(SHAPE, L, A, B, ellipses=circle[None])
    assert np.allclose(mods["paper"].barriers(x, p)[idx], mods["exact"].barriers(x, p)[idx], rtol=1e-12, atol=1e-12)


@SETTINGS
@given(robots())
def test_corner_barriers_use_the_four_vertices(mods, robot) -> None:
    x, L, A, B = robot
    p = make_params(SHAPE, L, A, B)
    eta1, eta2 = ETA
    bars = mods["exact"].barriers(x, p)
    rects = geometry.body_rectangles(x, L, A, B)
    for i in range(SHAPE.bodies):
        U = np.array([bars[barrier_index(SHAPE, i, "U", "", j)] for j in range(1, 5)])
        Us = np.array([bars[barrier_index(SHAPE, i, "U*", "", j)] for j in range(1, 5)])
        from_kernel = np.column_stack([eta1**2 - 2 * U, eta2**2 - 2 * Us])   # (cx^2, cy^2) per corner j
        from_geometry = rects[i] ** 2
        # the same 4 vertices, with U_ij and U*_ij paired on one vertex (compare as sets of
        # pairs: some ordering of the kernel's corners matches; ties make sorting unreliable)
        assert any(np.allclose(from_kernel[list(perm)], from_geometry, rtol=1e-12, atol=1e-9)
                   for perm in itertools.permutations(range(4)))
        assert np.unique(np.round(rects[i], 9), axis=0).shape[0] == 4  # 4 distinct vertices
        # and each U_ij is 0.5 (eta1^2 - cx^2) for a vertex: min over the four equals the workspace clearance form
        assert U.min() == pytest.approx(0.5 * (eta1**2 - (rects[i][:, 0] ** 2).max()), rel=1e-12, abs=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_point_ellipse_distance_of_a_point_does_not_depend_on_the_others(seed, count) -> None:
    """Each point's root is solved on its own (its ellipse's bounds, frozen once converged): the
    same distance bit for bit alone or among other points and ellipses, as the clearance of a
    batch's runs evaluated together needs; and a true distance (no boundary point nearer)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-40, 40, (count, 2))
    centre = rng.uniform(-10, 10, (count, 2))
    axes = rng.uniform(0.2, 8, (count, 2))
    together = geometry.point_ellipse_distance_many(p, centre, axes)
    alone = np.array([geometry.point_ellipse_distance_many(p[k], centre[k], axes[k]) for k in range(count)])
    np.testing.assert_array_equal(together, alone)
    phi = np.linspace(0.0, 2 * np.pi, 2000)
    for k in range(count):
        boundary = centre[k] + axes[k] * np.column_stack([np.cos(phi), np.sin(phi)])
        sampled = np.min(np.hypot(*(boundary - p[k]).T))
        outside = np.sum(((p[k] - centre[k]) / axes[k]) ** 2) > 1.0
        if outside:
            assert together[k] <= sampled + 1e-9 and together[k] >= sampled - 0.05 * axes[k].max()
        else:
            assert together[k] == 0.0
