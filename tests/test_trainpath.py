"""The train-aware path stage (escape/train_path.py, escape/train_planner.py): its arc kinematics
obey the trailers' rolling constraint (checked by finite differences of the hitch points, not by the formula), a path it
plans keeps every body's protective rectangle clear by the independent geometry and within the
bending limit, and the stage, after the legs alone stall, gives a run that reaches the target
with every leg's Lyapunov facts and true clearance."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_escape import assert_leg_facts, gap_doc
from test_lookahead import gap_runs_without_carry_through

from ntrailer_sym import clearance, geometry
from ntrailer_sym.escape import progress, train_path, train_planner
from ntrailer_sym.scenario import parse


def _hitches(q: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Rear hitch point of every body (bodies, 2), walked back from the tractor's centre."""
    u = np.stack([np.cos(q[2:]), np.sin(q[2:])], axis=1)
    p = q[:2] - 0.5 * lengths[0] * u[0]
    out = [p]
    for i in range(1, len(lengths)):
        p = p - lengths[i] * u[i]
        out.append(p)
    return np.array(out)


@settings(max_examples=20, deadline=None)
@given(n=st.integers(0, 6), seed=st.integers(0, 10**6))
def test_arcs_keep_every_axle_rolling_along_its_own_heading(n, seed):
    """Along any curvature sequence: the tractor's hitch point moves at unit speed along
    theta_0 (s is its arc length) and every trailer's axle moves along its own heading (no
    side slip), by central differences of positions rebuilt from the poses."""
    rng = np.random.default_rng(seed)
    lengths = rng.uniform(2.0, 6.0, n + 1)
    q = np.r_[rng.uniform(-5, 5, 2), np.cumsum(rng.uniform(-0.4, 0.4, n + 1))]
    ds = 0.01
    qs = [q]
    for kappa in np.repeat(rng.uniform(-0.3, 0.3, 8), 50):
        qs.append(train_planner.rk4_arc(qs[-1][None], np.array([kappa]), lengths, ds)[0])
    hitch = np.array([_hitches(p, lengths) for p in qs])  # (steps, bodies, 2)
    vel = (hitch[2:] - hitch[:-2]) / (2.0 * ds)
    th = np.array(qs)[1:-1, 2:]
    # (central differences err by about ds x the jump of kappa where the curvature switches)
    tol = 2e-3
    # the tractor's hitch point: unit speed along theta_0
    np.testing.assert_allclose(vel[:, 0, 0], np.cos(th[:, 0]), atol=tol)
    np.testing.assert_allclose(vel[:, 0, 1], np.sin(th[:, 0]), atol=tol)
    # every trailer's axle (its rear hitch point) moves along its heading, at a speed below 1
    side = vel[:, 1:, 0] * np.sin(th[:, 1:]) - vel[:, 1:, 1] * np.cos(th[:, 1:])
    assert n == 0 or np.abs(side).max() < tol
    assert np.hypot(vel[..., 0], vel[..., 1]).max() < 1.0 + tol


def _wall_scene():
    """Scenario 1's train before a wall x = 0 with a 10-unit gap at y = -20, start and target
    both above it (the route turns sharply in the gap)."""
    return parse(gap_doc(), "gap.toml")


def test_planned_path_keeps_every_body_clear_and_within_the_bending_limit():
    sc = _wall_scene()
    field = progress.progress_field(sc)
    margin, goal = 0.5, 3.0
    path, report = train_planner.plan(sc, sc.initial_state()[:-2], field, margin=margin, goal=goal, tail=10.0,
                                  max_expansions=30000)
    assert path is not None and report.found and report.expansions <= 30000
    poses = path.poses
    np.testing.assert_array_equal(poses[0], sc.initial_state()[:-2])
    assert math.dist(path.points[-1], sc.target) <= goal + 1e-9
    # consecutive poses one arc apart (the tractor's centre moves about ARC)
    steps = np.hypot(*np.diff(poses[:, :2], axis=0).T)
    assert np.all(steps <= train_planner.ARC * 1.5) and np.all(steps >= train_planner.ARC * 0.5)
    # the path goes through the gap (the wall x = 0 has its gap between y = -25 and -15)
    k = int(np.argmax(poses[:, 0] > 0.0))
    assert k > 0 and -25.0 < poses[k, 1] < -15.0
    # every body's protective rectangle keeps the margin, by the independent geometry (the
    # planner used discs on a grid): bilinear lookup of a distance function errs little
    rb = sc.robot
    x = np.concatenate([poses, np.zeros((len(poses), 2))], axis=1)
    corners = geometry.body_rectangles(x, rb.lengths, rb.half_lengths, rb.half_width)
    lines = sc.line_array()
    clear = np.min([geometry.rectangle_segment_clearance_many(corners.reshape(-1, 4, 2), a[:2], a[2:])
                    for a in lines], axis=0)
    walls = geometry.rectangle_workspace_clearance_many(corners.reshape(-1, 4, 2), *sc.workspace)
    for o in sc.ellipse_array():
        clear = np.minimum(clear, geometry.rectangle_ellipse_clearance_many(corners.reshape(-1, 4, 2), o[:2], o[2:]))
    assert min(clear.min(), walls.min()) >= margin - 0.05
    bends = np.abs(np.diff(poses[:, 2:], axis=1))
    assert bends.max() < train_planner.BEND_FRACTION * sc.limits.theta_max


def test_a_tiny_budget_is_a_bound_and_finds_nothing():
    sc = _wall_scene()
    field = progress.progress_field(sc)
    path, report = train_planner.plan(sc, sc.initial_state()[:-2], field, margin=0.5, goal=3.0, max_expansions=5)
    assert path is None and not report.found and report.expansions <= 5


@pytest.fixture(scope="module")
def gap_path_runs():
    """The one-gap map without carry-through legs, rollouts, replans or tree: the legs stall;
    once without and once with the train-aware path stage (the default)."""
    legs = {"search_rollouts": 0, "search_legs": 0, "max_replans": 0}
    return gap_runs_without_carry_through({**legs, "path_expansions": 0}, legs)


def test_path_stage_reaches_the_target_where_the_legs_stall(gap_path_runs):
    sc, module, legs_only, traced = gap_path_runs
    assert legs_only.summary["outcome"] == "stalled"
    s = traced.summary
    assert s["outcome"] == "converged", s
    assert s["final_distance"] <= sc.target_radius
    found = s["escape"]["search"]["path"]
    assert found["reached"] and found["paths"] >= 1 and 1 <= found["tracks"] <= found["paths"] * len(train_path.TRACKS)
    assert s["escape"]["search"]["reached"] and "trainpath" in s["escape"]["note"]
    assert tuple(traced.trajectory.events[-1].target) == tuple(sc.target)  # the last leg: the real target
    # every leg (its own target and obstacle weight) keeps the Lyapunov and guard facts, and the
    # train stays clear by the independent geometry
    assert_leg_facts(sc, module, traced)
    traj = traced.trajectory
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    assert clearance.min_trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace) > 0


def test_the_stage_budget_bounds_every_plan_together(gap_path_runs):
    """rescue() with a budget of 5 nodes a plan: no plan can reach the goal, every plan's
    nodes count, and all of them together stay within TOTAL_PLANS x 5."""
    sc, module, *_ = gap_path_runs
    drive, report = train_path.rescue(sc, module, sc.params(), sc.integration, sc.escape, 5)
    assert drive is None and not report.reached and report.paths == 0 and report.tracks == 0
    assert 0 < report.expansions <= train_path.TOTAL_PLANS * 5
