"""The lookahead search after a stalled escape run (escape/rollouts.py, escape/tree.py): it
reaches the target where the legs alone stall, the run it keeps has every leg's Lyapunov and guard facts and true
clearance by independent geometry, its budget holds, and its progress measure (geodesic
distance on the free grid) agrees with distances worked out by hand."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_escape import DOC, assert_leg_facts, gap_doc  # the same scenes and leg checks

from ntrailer_sym import clearance, escape, geometry, runner
from ntrailer_sym.escape import legs as escape_legs
from ntrailer_sym.escape import progress
from ntrailer_sym.escape import tree as tree_search
from ntrailer_sym.scenario import parse


def gap_runs_without_carry_through(*changes: dict) -> tuple:
    """The one-gap map of test_escape with carry-through legs switched off: the route's sharp
    turn in the gap then stalls the train (asserted below), a failure for the searches to
    repair. One run per ``changes`` (fields of its [escape] options)."""
    sc = parse(gap_doc(), "gap.toml")
    module = runner.kernels_for(sc)
    saved = escape_legs.THROUGH_TURN_DEG
    escape_legs.THROUGH_TURN_DEG = 181.0
    try:
        runs = [runner.run(replace(sc, escape=replace(sc.escape, **change)), module=module) for change in changes]
    finally:
        escape_legs.THROUGH_TURN_DEG = saved
    return sc, module, *runs


@pytest.fixture(scope="module")
def gap_without_carry_through():
    return gap_runs_without_carry_through({"search_rollouts": 0, "path_expansions": 0, "search_legs": 0}, {},
                                          {"search_rollouts": 3, "path_expansions": 0, "search_legs": 0})


def test_search_reaches_the_target_where_the_legs_alone_stall(gap_without_carry_through):
    sc, _, legs_only, searched, _ = gap_without_carry_through
    assert legs_only.summary["outcome"] == "stalled"
    assert legs_only.summary["escape"]["search"] is None
    s = searched.summary
    assert s["outcome"] == "converged", s
    assert s["final_distance"] <= sc.target_radius
    found = s["escape"]["search"]
    assert found["reached"] and 1 <= found["rollouts"] <= sc.escape.search_rollouts
    assert "search" in [e.kind for e in searched.trajectory.events]
    assert tuple(searched.trajectory.events[-1].target) == tuple(sc.target)


def test_kept_run_keeps_every_leg_fact_and_is_collision_free(gap_without_carry_through):
    sc, module, _, searched, _ = gap_without_carry_through
    assert_leg_facts(sc, module, searched)
    traj = searched.trajectory
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    assert clearance.min_trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace) > 0
    # one continuous run: time increases, each leg starts where and when the one before ended
    assert np.all(np.diff(traj.t) >= 0.0)
    for e in traj.events:
        assert traj.t[e.record] == pytest.approx(e.t) and traj.t[e.record - 1] == pytest.approx(e.t)
        np.testing.assert_allclose(traj.x[e.record], traj.x[e.record - 1], rtol=4e-16, atol=1e-13)


def test_search_budget_is_a_bound(gap_without_carry_through):
    _, _, legs_only, _, small = gap_without_carry_through
    found = small.summary["escape"]["search"]
    assert 1 <= found["rollouts"] <= 3
    if not found["reached"]:  # nothing better found: the legs' own run is kept as it was
        assert small.summary["outcome"] in ("stalled", "timeout")
        assert small.summary["time"] >= 0.0


# ----------------------------------------------------------------------------- progress measure
def _open_scene(lines: list[dict]):
    doc = dict(DOC)
    doc["start"] = {"position": [-30.0, 0.0], "angles_deg": [0.0] * 5}
    doc["target"] = {"position": [50.0, 0.0], "radius": 1.0}
    doc["ellipses"] = [{"centre": [-55.0 + 3.0 * k, -55.0], "semi_axes": [0.5, 0.5]} for k in range(8)]
    doc["lines"] = lines
    return parse(doc, "field.toml")


@pytest.fixture(scope="module")
def open_field():
    far = [{"from": [-58.0 + 2.0 * k, 58.0], "to": [-57.5 + 2.0 * k, 58.0]} for k in range(4)]
    sc = _open_scene(far)
    return sc, progress.progress_field(sc)


@settings(max_examples=60, deadline=None)
@given(st.floats(-40.0, 40.0), st.floats(-40.0, 40.0))
def test_field_in_open_space_is_the_straight_distance_within_the_grid_error(open_field, x, y):
    """With nothing between a point and the target the 8-connected grid distance lies between
    the straight distance and the octile bound (1.0824 x), up to a cell at each end."""
    sc, field = open_field
    h = float(field.xs[1] - field.xs[0])
    d = math.hypot(x - sc.target[0], y - sc.target[1])
    got = float(field.at(np.array([x]), np.array([y]))[0])
    assert d - 2.0 * h <= got <= 1.0824 * d + 2.0 * h


def test_field_goes_round_a_wall_by_its_end():
    """A wall x = 0 from y = -60 to y = 20: from (-20, 0) the shortest way to (50, 0) for a body
    centre passes the wall's end (0, 20) at the half width: |p - e| + |e - t| by hand."""
    sc = _open_scene([{"from": [0.0, -59.5], "to": [0.0, 20.0]}])
    field = progress.progress_field(sc)
    h = float(field.xs[1] - field.xs[0])
    end = np.array([0.0, 20.0 + sc.robot.half_width])
    p, t = np.array([-20.0, 0.0]), np.array(sc.target)
    by_hand = np.linalg.norm(p - end) + np.linalg.norm(end - t)
    got = float(field.at(np.array([p[0]]), np.array([p[1]]))[0])
    assert by_hand - 2.0 * h <= got <= 1.0824 * by_hand + 2.0 * h
    # and much more than the straight line through the wall
    assert got > np.linalg.norm(p - t) + 10.0


def test_train_cost_sums_the_bodies():
    sc = _open_scene([])
    field = progress.progress_field(sc)
    x = sc.initial_state()
    cx, cy, _ = geometry.body_centres(x, sc.robot.lengths)
    assert field.train_cost(sc, x) == pytest.approx(float(np.sum(field.at(cx, cy))))
    # the train points at the target: every body farther back is farther away
    assert np.all(np.diff(field.at(cx, cy)) > 0)


def test_leg_weight_scales_exactly_the_obstacle_weights():
    """escape.with_target(weight=w) is the parameter vector of the same scenario written with
    xi, xi*, varsigma, varsigma* times w (read by the loader, not by the escape package)."""
    doc = dict(DOC)
    sc = parse(doc, "a.toml")
    w = 0.1
    scaled = dict(doc)
    scaled["control"] = {**doc["control"], **{k: doc["control"][k] * w if not isinstance(doc["control"][k], list)
                                                else [v * w for v in doc["control"][k]]
                                               for k in ("xi", "xi_star", "varsigma", "varsigma_star")}}
    want = parse(scaled, "b.toml").params()
    got = escape.with_target(sc, sc.params(), tuple(sc.target), w)
    np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)
    assert not np.allclose(got, sc.params())  # the scenario has obstacle weights to scale


def corridor_doc(width: float = 6.0) -> dict:
    """Scenario 1's train and shape before a wall x = 0 pierced by a straight corridor of
    ``width`` (10 long) on the start-target line: the sides' repulsion holds the tractor at the
    mouth, with the route's legs and with pure LbCS alike."""
    import copy

    doc = copy.deepcopy(DOC)
    doc["start"] = {"position": [-35.0, 0.0], "angles_deg": [0.0] * 5}
    doc["target"] = {"position": [40.0, 0.0], "radius": 1.0}
    h = width / 2
    doc["ellipses"] = [{"centre": [-52.0 + 4.0 * k, -54.0], "semi_axes": [1.0, 1.0]} for k in range(8)]
    doc["lines"] = [{"from": [0.0, -59.5], "to": [0.0, -h]}, {"from": [0.0, h], "to": [0.0, 59.5]},
                    {"from": [0.0, -h], "to": [10.0, -h]}, {"from": [0.0, h], "to": [10.0, h]}]
    doc["integration"]["t_final"] = 400.0
    return doc


def test_weaker_obstacle_weights_take_the_train_through_a_corridor_and_are_recorded_per_leg():
    sc = parse(corridor_doc(), "corridor.toml")
    module = runner.kernels_for(sc)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    no_search = replace(sc.escape, search_rollouts=0, path_expansions=0, search_legs=0)
    legs_only = runner.run(replace(sc, escape=no_search), module=module)
    searched = runner.run(sc, module=module)
    assert pure.summary["outcome"] == "stalled" and legs_only.summary["outcome"] == "stalled"
    assert searched.summary["outcome"] == "converged", searched.summary
    traj = searched.trajectory
    weights = [traj.first_weight] + [e.weight for e in traj.events]
    assert min(weights) < 1.0  # the run kept has legs with weakened obstacle weights ...
    # ... and each leg's recorded L is that of its own weights (a wrong weight fails this)
    assert_leg_facts(sc, module, searched)
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    assert clearance.min_trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace) > 0
    # the weights survive trajectory.npz
    import tempfile
    from pathlib import Path

    from ntrailer_sym import integrate
    with tempfile.TemporaryDirectory() as tmp:
        traj.save(Path(tmp) / "t.npz")
        again = integrate.Trajectory.load(Path(tmp) / "t.npz")
    assert again.first_weight == traj.first_weight and [e.weight for e in again.events] == weights[1:]


# ----------------------------------------------------------------------------- tree of short legs
@pytest.fixture(scope="module")
def gap_tree_runs():
    """The one-gap map without carry-through legs (its legs stall; here without replans,
    which only cost time), searched by the tree of short legs alone (no rollouts), with a
    full and with a tiny budget."""
    tree_only = {"search_rollouts": 0, "path_expansions": 0, "max_replans": 0}
    return gap_runs_without_carry_through({**tree_only, "search_legs": 2000}, {**tree_only, "search_legs": 3})


def test_tree_of_short_legs_reaches_the_target_where_the_legs_alone_stall(gap_tree_runs):
    sc, module, grown, _ = gap_tree_runs
    s = grown.summary
    assert s["outcome"] == "converged" and s["final_distance"] <= sc.target_radius, s
    tree = s["escape"]["search"]["tree"]
    assert tree["reached"] and s["escape"]["search"]["reached"] and 1 <= tree["legs"] <= 2000
    assert s["escape"]["search"]["rollouts"] == 0
    traj = grown.trajectory
    assert "search" in [e.kind for e in traj.events]
    assert tuple(traj.events[-1].target) == tuple(sc.target)  # the last leg is the paper's, to the real target
    assert {e.weight for e in traj.events} <= set(tree_search.STEP_WEIGHTS)
    # every leg (its own target and weight) keeps L non-increasing and the L-dot identity,
    # and the independent geometry finds no collision
    assert_leg_facts(sc, module, grown)
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    assert clearance.min_trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace) > 0
    for e in traj.events:  # one continuous run
        np.testing.assert_allclose(traj.x[e.record], traj.x[e.record - 1], rtol=4e-16, atol=1e-13)


def test_tree_budget_is_a_bound_and_a_failed_tree_keeps_the_legs_run(gap_tree_runs):
    _, _, _, tiny = gap_tree_runs
    tree = tiny.summary["escape"]["search"]["tree"]
    assert 1 <= tree["legs"] <= 3 and not tree["reached"]
    assert tiny.summary["outcome"] == "stalled"


def test_a_leg_ends_in_the_same_state_whatever_it_records():
    """The tree simulates its short legs without recording and replays the chosen ones with
    the scenario's recording: that is exact only if recording does not change the steps."""
    sc = parse(gap_doc(), "gap.toml")
    module = runner.kernels_for(sc)
    from ntrailer_sym.integrate import integrate

    x0 = sc.initial_state()
    for target, radius, free in (((5.0, 20.0), 34.0, True), (tuple(sc.target), sc.target_radius, False)):
        params = escape.with_target(sc, sc.params(), target, 0.1 if free else 1.0)
        ends = []
        for every in (1, 7, 10**9):
            leg = integrate(module, x0, params, target=target, target_radius=radius,
                            options=replace(sc.integration, t_final=12.0, record_every=every),
                            arrive_without_stopping=free)
            ends.append((leg.x[-1], leg.t_end, leg.outcome, leg.steps_accepted))
        assert len(ends[0][0]) == len(x0) and ends[0][3] >= 300  # a leg of some length, not a step or two
        for x, t_end, outcome, steps in ends[1:]:
            np.testing.assert_array_equal(x, ends[0][0])
            assert (t_end, outcome, steps) == ends[0][1:]
