"""Route planning (route.py): clearance of planned routes checked by independent geometry,
polygon containment, and no-route detection. No kernels are needed here."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from ntrailer_sym import geometry, route
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.route import memo as route_memo
from ntrailer_sym.scenario import ScenarioError, parse

BASE = tomllib.loads((PROJECT_ROOT / "scenarios" / "scenario1.toml").read_text())


def scene(ellipses=(), lines=(), start=(-30.0, 50.0), target=(50.0, -50.0), check=True):
    doc = copy.deepcopy(BASE)
    doc["ellipses"] = [{"centre": list(c), "semi_axes": list(s)} for c, s in ellipses]
    doc["lines"] = [{"from": list(a), "to": list(b)} for a, b in lines]
    doc["start"]["position"] = list(start)
    doc["target"]["position"] = list(target)
    for key in ("xi", "xi_star", "varsigma", "varsigma_star"):
        doc["control"][key] = 0.01
    return parse(doc, "test_route", check=check)


def polyline_clearance(sc, points, samples_per_unit: float = 20.0) -> float:
    """Smallest distance from the polyline to any obstacle, by geometry.py (not shapely):
    exact for segments, dense samples for ellipses (error below half the sample spacing)."""
    best = math.inf
    for a, b in zip(points[:-1], points[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        for s in sc.lines:
            best = min(best, geometry.segment_distance(a, b, np.array(s.start), np.array(s.end)))
        if sc.ellipses:
            k = max(2, int(np.hypot(*(b - a)) * samples_per_unit))
            pts = a + np.linspace(0.0, 1.0, k)[:, None] * (b - a)
            for e in sc.ellipses:
                best = min(best, float(np.min(geometry.point_ellipse_distance_many(pts, e.centre, e.semi_axes))))
    return best


ellipse_st = st.tuples(st.tuples(st.floats(-40, 40), st.floats(-40, 40)),
                       st.tuples(st.floats(1.0, 6.0), st.floats(1.0, 6.0)))
segment_st = st.tuples(st.tuples(st.floats(-40, 40), st.floats(-40, 40)), st.floats(0, math.pi), st.floats(4, 30))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(st.lists(ellipse_st, min_size=1, max_size=8), st.lists(segment_st, max_size=4), st.floats(0.0, 3.0))
def test_planned_route_keeps_the_inflated_clearance(ellipses, segs, margin):
    lines = [((c[0] - 0.5 * L * math.cos(a), c[1] - 0.5 * L * math.sin(a)),
              (c[0] + 0.5 * L * math.cos(a), c[1] + 0.5 * L * math.sin(a))) for c, a, L in segs]
    try:
        sc = scene(ellipses, lines)
    except ValueError:  # the start pose overlaps an obstacle: not a scene
        assume(False)
    r = sc.robot.half_width + margin
    # start and target with room around them, so the whole route must keep r
    for p in (sc.start_position, sc.target):
        assume(route.obstacle_distances(sc, p).min() > r + 0.5)
    plan = route.plan(sc, margin)
    if plan is None:
        return
    pts = [sc.start_position, *plan.waypoints]
    assert plan.waypoints[-1] == tuple(sc.target)
    assert polyline_clearance(sc, pts) >= r - 1e-3 - 0.5 / 20.0
    # corners keep r from the walls; the length is the polyline's and at least the straight line
    eta1, eta2 = sc.workspace
    for p in plan.waypoints[:-1]:
        assert abs(p[0]) <= eta1 - r + 1e-9 and abs(p[1]) <= eta2 - r + 1e-9
    length = sum(math.dist(a, b) for a, b in zip(pts[:-1], pts[1:]))
    assert plan.length == pytest.approx(length)
    assert plan.length >= math.dist(sc.start_position, sc.target) - 1e-9


@settings(max_examples=60, deadline=None)
@given(st.floats(0.5, 8.0), st.floats(0.5, 8.0), st.floats(0.0, 5.0), st.integers(8, 32))
def test_outer_polygon_contains_and_inner_lies_inside_the_inflated_ellipse(a, b, r, sides):
    outer = route.ellipse_polygon((0.0, 0.0), (a, b), r, outer=True, sides=sides)
    inner = route.ellipse_polygon((0.0, 0.0), (a, b), r, outer=False, sides=sides)
    # points of the true inflated boundary: ellipse point + r * unit normal
    t = np.linspace(0, 2 * np.pi, 400, endpoint=False)
    p = np.stack([a * np.cos(t), b * np.sin(t)], axis=1)
    nrm = np.stack([np.cos(t) / a, np.sin(t) / b], axis=1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    boundary = p + r * nrm
    import shapely
    assert np.all(shapely.covers(outer.buffer(1e-9), shapely.points(boundary)))
    # the inner polygon's vertices are within r of the ellipse (geometry.py's distance)
    verts = np.asarray(inner.exterior.coords)[:-1]
    d = geometry.point_ellipse_distance_many(verts, (0.0, 0.0), (a, b))
    assert np.all(d <= r + 1e-7 * max(1.0, r))


def test_clear_direct_segment_gives_the_target_alone():
    sc = scene([((0.0, 30.0), (3.0, 2.0))], start=(-30.0, 50.0), target=(30.0, -40.0))
    plan = route.plan(sc, 3.0)
    assert plan.direct and plan.waypoints == (tuple(sc.target),)


def test_route_goes_around_an_ellipse_on_the_line():
    sc = scene([((10.0, 0.0), (6.0, 4.0))], start=(-30.0, 0.0), target=(50.0, 0.0))
    plan = route.plan(sc, 2.0)
    assert not plan.direct and len(plan.waypoints) >= 2
    assert polyline_clearance(sc, [sc.start_position, *plan.waypoints]) >= sc.robot.half_width + 2.0 - 0.03


def wall_with_gap(gap: float, x: float = 10.0, y: float = 5.0):
    return [((x, -60.0), (x, y - gap / 2)), ((x, y + gap / 2), (x, 60.0))]


def test_no_route_when_the_gap_is_narrower_than_the_train():
    sc = scene(lines=wall_with_gap(2.5))  # half width with clearance is 1.7: 3.4 needed
    blocked = route.feasibility(sc)
    assert blocked is not None and "cannot fit" in blocked.reason


def test_a_gap_wide_enough_is_routed_through():
    sc = scene(lines=wall_with_gap(4.0))
    assert route.feasibility(sc) is None
    plan = _plan_any(sc)
    assert plan is not None
    # the route crosses the wall line x = 10 inside the gap
    pts = np.array([sc.start_position, *plan.waypoints])
    k = int(np.flatnonzero(np.diff(np.sign(pts[:, 0] - 10.0)) != 0)[0])
    (x1, y1), (x2, y2) = pts[k], pts[k + 1]
    y_cross = y1 + (10.0 - x1) * (y2 - y1) / (x2 - x1)
    assert abs(y_cross - 5.0) < 2.0 - sc.robot.half_width + 1e-6


def _plan_any(sc):
    for margin in (3.0, 1.0, 0.0):
        plan = route.plan(sc, margin)
        if plan is not None:
            return plan
    return None


def test_no_route_when_the_target_is_in_an_obstacle():
    # the loader refuses such a target up front; the planner, given one anyway, says why
    with pytest.raises(ScenarioError, match="target"):
        scene([((50.0, -49.0), (3.0, 3.0))])
    sc = scene([((50.0, -49.0), (3.0, 3.0))], check=False)
    blocked = route.feasibility(sc)
    assert blocked is not None and "ellipses[0]" in blocked.reason


def test_no_route_when_the_target_is_walled_in():
    box = [((40.0, -56.0), (58.0, -56.0)), ((58.0, -56.0), (58.0, -44.0)), ((58.0, -44.0), (40.0, -44.0)),
           ((40.0, -44.0), (40.0, -56.0))]
    blocked = route.feasibility(scene(lines=box))
    assert blocked is not None and "separate the start from the target" in blocked.reason


points = st.tuples(st.floats(-100, 100), st.floats(-100, 100))


@settings(max_examples=200, deadline=None)
@given(start=points, corners=st.lists(points, min_size=1, max_size=6), max_leg=st.floats(0.5, 80.0))
def test_subdivided_route_respects_the_leg_length_bound(start, corners, max_leg):
    """Every step of the subdivided route is at most max_leg long, the route's corners are kept
    in order, each inserted point lies on its corner-to-corner segment, and no segment is cut
    into more pieces than needed (ceil(length / max_leg))."""
    out = route.subdivide(start, tuple(corners), max_leg)
    chain = [start, *out]
    steps = [math.dist(a, b) for a, b in zip(chain, chain[1:])]
    assert max(steps) <= max_leg * (1 + 1e-9) + 1e-12
    assert out[-1] == corners[-1]
    k, prev = 0, start
    for c in corners:  # walk the output: inserted points, then the corner itself
        seg = math.dist(prev, c)
        pieces = 0
        while out[k] != c or pieces + 1 < max(1, math.ceil(seg / max_leg - 1e-9)):
            p = out[k]
            # on the segment prev -> c: distances add up
            assert math.dist(prev, p) + math.dist(p, c) == pytest.approx(seg, abs=1e-9)
            k, pieces = k + 1, pieces + 1
        assert pieces + 1 == max(1, math.ceil(seg / max_leg - 1e-9))
        k, prev = k + 1, c
    assert k == len(out)


def test_subdivide_refuses_a_non_positive_bound():
    with pytest.raises(ValueError, match="max_leg"):
        route.subdivide((0.0, 0.0), ((10.0, 0.0),), 0.0)


# ----------------------------------------------------------------------------- clearance routes
def _crossing(pts: np.ndarray, x: float) -> tuple[int, float]:
    """Index of the route segment crossing the vertical line x and the y where it does."""
    k = int(np.flatnonzero(np.diff(np.sign(pts[:, 0] - x)) != 0)[0])
    (x1, y1), (x2, y2) = pts[k], pts[k + 1]
    return k, y1 + (x - x1) * (y2 - y1) / (x2 - x1)


@settings(max_examples=12, deadline=None)
@given(gap_y=st.floats(-35.0, 35.0), gap=st.floats(7.0, 14.0), start_y=st.floats(-45.0, 45.0),
       target_y=st.floats(-45.0, 45.0))
@example(gap_y=8.875, gap=8.5, start_y=-16.0, target_y=-35.0)
def test_clearance_route_crosses_a_gap_square_through_its_middle(gap_y, gap, start_y, target_y):
    """A wall across the workspace with one gap: the plan goes through the gap's middle (within
    1.5 grid spacings: the grid path's cells lie within half a spacing of it, the simplified
    route within route.SIMPLIFY spacings of the grid path) and runs straight along the gap's axis
    (horizontal) for several units on both sides, wherever start and target are; it keeps the
    inflation (independent distance check)."""
    sc = scene(lines=wall_with_gap(gap, x=10.0, y=gap_y), start=(-30.0, start_y), target=(50.0, target_y))
    margin = 0.5
    plan = route.plan(sc, margin)
    assert plan is not None
    assume(not plan.direct)  # a clear straight line to the target is left to pure LbCS
    pts = np.array([sc.start_position, *plan.waypoints])
    assert polyline_clearance(sc, pts) >= sc.robot.half_width + margin - 1e-6
    k, y_cross = _crossing(pts, 10.0)
    eta = sc.workspace
    spacing = math.sqrt(4.0 * eta[0] * eta[1] / route.GRID_CELLS)
    # (hypothesis once found 1.12 spacings: gap_y=8.875, gap=8.5, start_y=-16, target_y=-35)
    assert abs(y_cross - gap_y) <= (0.5 + route.SIMPLIFY) * spacing
    # straight through: the crossing segment's direction is within 10 degrees of the axis and the
    # route stays on the axis line (+- a grid spacing) from 3 units before the wall to 3 after
    a, b = pts[k], pts[k + 1]
    assert abs(math.atan2(b[1] - a[1], b[0] - a[0])) < math.radians(10.0)
    for x in (7.0, 13.0):
        assert abs(_crossing(pts, x)[1] - gap_y) <= 1.5 * spacing


def test_clearance_route_runs_down_a_corridor_and_lines_up_before_it():
    """A corridor 6 wide and 12 long through a wall: the route keeps to its centre line inside it
    and is on that line from well before its mouth (the approach point) to after its end."""
    y0, half, x0, depth = 8.0, 3.0, 0.0, 12.0
    lines = [((x0, -60.0), (x0, y0 - half)), ((x0, y0 + half), (x0, 60.0)),
             ((x0, y0 - half), (x0 + depth, y0 - half)), ((x0, y0 + half), (x0 + depth, y0 + half))]
    sc = scene(lines=lines, start=(-35.0, -40.0), target=(45.0, -40.0))
    margin = 0.5
    plan = route.plan(sc, margin)
    assert plan is not None
    pts = np.array([sc.start_position, *plan.waypoints])
    assert polyline_clearance(sc, pts) >= sc.robot.half_width + margin - 1e-6
    spacing = math.sqrt(4.0 * sc.workspace[0] * sc.workspace[1] / route.GRID_CELLS)
    for x in np.linspace(x0 - 5.0, x0 + depth + 2.0, 9):
        assert abs(_crossing(pts, float(x))[1] - y0) <= spacing


def test_clearance_grid_distances_match_geometry():
    """The grid's distances are the exact distances (geometry.py) to segments, ellipses and walls,
    capped: checked at random cells."""
    sc = scene([((10.0, -20.0), (6.0, 3.0)), ((-25.0, 15.0), (2.0, 5.0))],
               lines=[((-10.0, -40.0), (20.0, 35.0))], start=(-20.0, -50.0), target=(45.0, 45.0))
    cap = 9.0
    xs, ys, dist = route.clearance_grid(sc, cap)
    rng = np.random.default_rng(3)
    for _ in range(300):
        i, j = rng.integers(len(ys)), rng.integers(len(xs))
        p = np.array([xs[j], ys[i]])
        d = [float(geometry.point_segment_distance_many(p, np.array(s.start), np.array(s.end))) for s in sc.lines]
        for e in sc.ellipses:
            inside = ((p - e.centre) / e.semi_axes) @ ((p - e.centre) / e.semi_axes) <= 1.0
            d.append(0.0 if inside else float(geometry.point_ellipse_distance_many(p[None], e.centre, e.semi_axes)[0]))
        d.append(route.wall_distance(sc, tuple(p)))
        expect = min(min(d), cap)
        # ellipse distances are to an inscribed 32-gon (normals pi/16 apart): at most its sagitta,
        # R (1 - cos(pi/32)) with R the largest radius of curvature max(a^2/b, b^2/a) = 12.5, more
        assert expect - 1e-9 <= dist[i, j] <= expect + 12.5 * (1 - math.cos(math.pi / 32)) + 1e-9


def test_plans_are_remembered_per_map_and_a_changed_map_is_planned_afresh():
    """route.plan and route.feasibility remember recent maps (a sweep over gains plans one
    route). A scenario that differs only in its gains gets the same Route; one with an ellipse
    moved gets the route planned for that map with the memory empty; the memory stays bounded."""
    from dataclasses import replace

    sc = scene(ellipses=[((0.0, 0.0), (12.0, 8.0))])
    route_memo.MEMO.clear()
    first = route.plan(sc, 3.0)
    assert len(first.waypoints) > 1  # the ellipse is in the way
    gains = sc.with_changes({"convergence.delta1": 2.0 * sc.control.delta1})
    assert route.plan(gains, 3.0) is first and route.feasibility(gains) is route.feasibility(sc)
    moved = scene(ellipses=[((20.0, -20.0), (12.0, 8.0))])
    remembered = route.plan(moved, 3.0)
    route_memo.MEMO.clear()
    fresh = route.plan(moved, 3.0)
    assert remembered.waypoints == fresh.waypoints and remembered.waypoints != first.waypoints
    assert route.plan(moved, 4.0).inflation == pytest.approx(moved.robot.half_width + 4.0)  # margin in the key
    for k in range(route_memo.MEMO_SIZE + 5):
        route.feasibility(sc, start=(-30.0 + 0.01 * k, 50.0))
    assert len(route_memo.MEMO) == route_memo.MEMO_SIZE
    by_hand = replace(moved, ellipses=[moved.ellipses[0]])  # a list inside: not hashable, planned anyway
    assert route.plan(by_hand, 3.0).waypoints == fresh.waypoints


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.filter_too_much, HealthCheck.too_slow])
@given(st.lists(segment_st, min_size=1, max_size=10), st.floats(0.5, 6.0))
def test_connectivity_test_agrees_with_the_visibility_graph(segs, r):
    """The planner skips the visibility graph (quadratic in the map's sides) when the cheap
    free-space test says start and target are apart: whenever it says so, the graph itself,
    built in full, must find no path either."""
    from ntrailer_sym.route import polygons, visibility

    lines = [((c[0] - 0.5 * L * math.cos(a), c[1] - 0.5 * L * math.sin(a)),
              (c[0] + 0.5 * L * math.cos(a), c[1] + 0.5 * L * math.sin(a))) for c, a, L in segs]
    try:
        sc = scene(lines=lines)
    except ScenarioError:
        assume(False)
    s, t = np.asarray(sc.start_position), np.asarray(sc.target)
    rs = polygons.endpoint_inflation(sc, sc.start_position, r)
    rt = polygons.endpoint_inflation(sc, sc.target, r)
    if not polygons.connected(sc, np.minimum(r, np.minimum(rs, rt)), sc.start_position, sc.target):
        assert visibility.visibility_path(sc, r, s, t, rs, rt) is None


def test_a_map_with_no_route_is_refused_before_the_visibility_graph(monkeypatch):
    """A wall whose gap the train fits at the tractor's disc but not at the planner's margin:
    no route, and the quadratic graph is never built."""
    from ntrailer_sym.route import planner

    sc = scene(lines=wall_with_gap(4.0))
    assert route.feasibility(sc) is None  # the disc (radius 1.7) fits through 4.0
    built = []
    monkeypatch.setattr(planner, "visibility_path", lambda *a: built.append(a))
    assert planner.plan_uncached(sc, 3.0, sc.start_position, None) is None
    assert built == []
