"""Route planning (route.py): clearance of planned routes checked by independent geometry,
polygon containment, and no-route detection. No kernels are needed here."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from ntrailer_sym import geometry, route
from ntrailer_sym.kernels import PROJECT_ROOT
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
    outer = route._ellipse_polygon((0.0, 0.0), (a, b), r, outer=True, sides=sides)
    inner = route._ellipse_polygon((0.0, 0.0), (a, b), r, outer=False, sides=sides)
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
