"""The escape strategy (ntrailer_sym/escape/): a map where pure LbCS stalls is solved, and every leg
keeps the paper's facts (L non-increasing, L-dot identity, every barrier positive, true
clearance by independent geometry); leg switching; the off switch; no-route up front.

All scenes have Scenario 1's shape (n=4, q=8, m=4), so one compiled module serves them all."""

from __future__ import annotations

import copy
import json
import math
import tomllib
from collections import deque
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntrailer_sym import clearance, escape, geometry, integrate, runner
from ntrailer_sym.cli import main as cli_main
from ntrailer_sym.escape import drive as escape_drive
from ntrailer_sym.escape import legs as escape_legs
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.scenario import ScenarioError, load, parse

DOC = tomllib.loads((PROJECT_ROOT / "scenarios" / "scenario1.toml").read_text())


def trap_doc() -> dict:
    """Scenario 1 with a 7 x 4 ellipse at (0, 20) across the start-target line: pure LbCS
    stalls in front of it (tests/test_integrator.py)."""
    doc = copy.deepcopy(DOC)
    doc["ellipses"][2]["semi_axes"] = [7.0, 4.0]
    doc["integration"]["t_final"] = 400.0
    return doc


@pytest.fixture(scope="module")
def trap_runs():
    sc = parse(trap_doc(), "trap.toml")
    module = runner.kernels_for(sc)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    esc = runner.run(sc, module=module)
    return sc, module, pure, esc


def test_escape_reaches_the_target_where_pure_lbcs_stalls(trap_runs):
    sc, _, pure, esc = trap_runs
    assert pure.summary["outcome"] == "stalled"
    s = esc.summary
    assert s["outcome"] == "converged", s
    assert s["final_distance"] <= sc.target_radius
    assert abs(s["final_v"]) < sc.integration.v_tol and abs(s["final_omega"]) < sc.integration.w_tol
    assert s["strategy"] == "escape" and s["escape"]["legs"] == len(s["events"]) + 1 >= 2
    # the last leg steers to the real target
    assert tuple(esc.trajectory.events[-1].target) == tuple(sc.target)


def assert_leg_facts(sc, module, esc) -> None:
    """Per leg, recomputed by the kernels with that leg's target: the recorded L is that leg's
    L, it never rises beyond round-off, L-dot = -d1 v^2 - d2 w^2, and every barrier is > 0."""
    traj = esc.trajectory
    targets = [traj.first_target] + [e.target for e in traj.events]
    weights = [traj.first_weight] + [e.weight for e in traj.events]
    starts = [*traj.leg_starts(), len(traj.t)]
    opts = sc.integration
    d1, d2 = sc.control.delta1, sc.control.delta2
    base = sc.params()
    for leg, (target, weight) in enumerate(zip(targets, weights)):
        lo, hi = starts[leg], starts[leg + 1]
        assert hi - lo >= 2
        p = escape.with_target(sc, base, target, weight)
        picks = np.unique(np.linspace(lo, hi - 1, 25).astype(int))
        for k in picks:
            L, ldot, *_ = module.evaluate(traj.x[k], p)
            assert L == pytest.approx(traj.lyapunov[k], rel=1e-12)
            assert np.all(module.barriers(traj.x[k], p) > 0.0)
        L = traj.lyapunov[lo:hi]
        assert np.all(np.diff(L) <= opts.l_rtol * np.abs(L[:-1]) + opts.l_atol)
        v, w = traj.x[lo:hi, -2], traj.x[lo:hi, -1]
        ident = -d1 * v ** 2 - d2 * w ** 2
        assert np.max(np.abs(traj.lyapunov_dot[lo:hi] - ident) / np.maximum(1.0, np.abs(ident))) < 1e-9
    assert np.all(traj.min_barrier > 0.0)
    assert esc.summary["L_max_rise"] <= opts.l_rtol * np.abs(traj.lyapunov).max() + opts.l_atol


def test_every_leg_keeps_the_lyapunov_and_guard_facts(trap_runs):
    sc, module, _, esc = trap_runs
    assert_leg_facts(sc, module, esc)


def test_escape_run_is_collision_free_by_independent_geometry(trap_runs):
    sc, _, _, esc = trap_runs
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    # the pruned exact minimum (equal to trajectory_clearance(...).minimum, tests/test_geometry.py)
    smallest = clearance.min_trajectory_clearance(esc.trajectory.x, robot, sc.ellipse_array(), sc.line_array(),
                                                 *sc.workspace)
    assert smallest > 0.0


def test_switch_events_are_continuous_and_recorded(trap_runs, tmp_path):
    sc, _, _, esc = trap_runs
    traj = esc.trajectory
    ts = [e.t for e in traj.events]
    assert ts == sorted(ts) and ts[0] > 0.0
    for e in traj.events:
        # a new leg starts from the state the previous leg ended in, at the same time
        assert traj.t[e.record] == pytest.approx(e.t) and traj.t[e.record - 1] == pytest.approx(e.t)
        # equal but for the round-off of moving the accurate frame's origin to the new sub-target
        np.testing.assert_allclose(traj.x[e.record], traj.x[e.record - 1], rtol=4e-16, atol=1e-13)
        if e.kind == "reached":  # the tractor was moving when it switched: no stop at sub-targets
            assert abs(traj.x[e.record, -2]) > sc.integration.v_tol
    # trajectory.npz and summary.json keep the events and the routes
    runner.write_outputs(esc, tmp_path)
    again = integrate.Trajectory.load(tmp_path / "trajectory.npz")
    assert again.events == traj.events and again.routes == traj.routes and again.first_target == traj.first_target
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [ev["t"] for ev in summary["events"]] == ts
    assert summary["escape"]["routes"][0]["corners"][-1] == list(sc.target)


def test_arrive_without_stopping_ends_a_leg_at_the_radius_while_moving(trap_runs):
    sc, module, *_ = trap_runs
    opts = replace(sc.integration, t_final=60.0)
    go = integrate.integrate(module, sc.initial_state(), sc.params(), target=sc.target, target_radius=100.0,
                             options=opts, arrive_without_stopping=True)
    dist = np.hypot(*(go.x[-1, :2] - np.array(sc.target)))
    assert go.outcome == "converged" and dist <= 100.0 and abs(go.x[-1, -2]) > 0.1
    # the same run without it keeps going (the paper's rule needs |v|, |omega| < tol)
    stay = integrate.integrate(module, sc.initial_state(), sc.params(), target=sc.target, target_radius=100.0,
                               options=replace(opts, t_final=go.t_end + 1.0))
    assert stay.outcome == "timeout"


def test_clear_direct_line_is_exactly_pure_lbcs():
    doc = copy.deepcopy(DOC)
    doc["target"]["position"] = [30.0, 50.0]  # along y = 50, far from every obstacle
    doc["integration"]["t_final"] = 30.0
    sc = parse(doc, "direct.toml")
    esc = runner.run(sc)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)))
    assert esc.summary["escape"]["legs"] == 1 and not esc.trajectory.events
    np.testing.assert_array_equal(esc.trajectory.x, pure.trajectory.x)
    np.testing.assert_array_equal(esc.trajectory.lyapunov, pure.trajectory.lyapunov)


def test_escape_off_switch_in_the_file_gives_pure_lbcs():
    doc = trap_doc()
    doc["escape"] = {"enabled": False}
    doc["integration"]["t_final"] = 5.0
    sc = parse(doc, "off.toml")
    assert sc.escape.enabled is False
    res = runner.run(sc)
    direct = integrate.integrate(runner.kernels_for(sc), sc.initial_state(), sc.params(), target=sc.target,
                                 target_radius=sc.target_radius, options=sc.integration)
    np.testing.assert_array_equal(res.trajectory.x, direct.x)
    assert res.summary["strategy"] == "pure LbCS" and res.summary["escape"] is None


def no_route_doc() -> dict:
    doc = copy.deepcopy(DOC)
    doc["lines"] = [{"from": [20.0, -60.0], "to": [20.0, -1.0]}, {"from": [20.0, 1.0], "to": [20.0, 60.0]},
                    {"from": [-50.0, -50.0], "to": [-40.0, -50.0]}, {"from": [-50.0, -40.0], "to": [-40.0, -40.0]}]
    return doc


def test_no_route_is_reported_up_front(tmp_path, capsys):
    sc = parse(no_route_doc(), "wall.toml")
    res = runner.run(sc)
    s = res.summary
    assert s["outcome"] == "no-route" and s["steps_accepted"] == 0 and s["time"] == 0.0
    assert "cannot fit" in s["failure"] and s["escape"]["no_route"] == s["failure"]
    # the same map as a file, through the command line: one line, written outputs, exit 0
    text = (PROJECT_ROOT / "scenarios" / "scenario1.toml").read_text()
    head, rest = text.split("[[lines]]", 1)
    walls = "".join(f"[[lines]]\nfrom = {seg['from']}\nto = {seg['to']}\n" for seg in no_route_doc()["lines"])
    path = tmp_path / "wall.toml"
    path.write_text(head + walls + "\n[control]" + rest.split("[control]", 1)[1])
    assert cli_main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    line = capsys.readouterr().out.strip().splitlines()
    assert len(line) == 1 and "no-route" in line[0] and "cannot fit" in line[0]


@pytest.mark.parametrize("table, field", [
    ({"enabled": "yes"}, "escape.enabled"), ({"margin": -1.0}, "escape.margin"),
    ({"switch_radius": 0.0}, "escape.switch_radius"), ({"max_replans": 1.5}, "escape.max_replans"),
    ({"search_rollouts": -1}, "escape.search_rollouts"), ({"search_rollouts": 10001}, "escape.search_rollouts"),
    ({"search_rollouts": True}, "escape.search_rollouts"), ({"search_rollouts": 10**30}, "escape.search_rollouts"),
    ({"path_expansions": -1}, "escape.path_expansions"), ({"path_expansions": 200001}, "escape.path_expansions"),
    ({"path_expansions": 1.5}, "escape.path_expansions"),
    ({"search_legs": -1}, "escape.search_legs"), ({"search_legs": 100001}, "escape.search_legs"),
    ({"search_legs": 2.5}, "escape.search_legs"), ({"search_legs": "many"}, "escape.search_legs"),
    ({"colour": 1}, "escape.colour"), ("on", "escape"),
])
def test_bad_escape_table_is_one_line_naming_the_field(table, field):
    doc = copy.deepcopy(DOC)
    doc["escape"] = table
    with pytest.raises(ScenarioError) as err:
        parse(doc, "bad.toml")
    msg = str(err.value)
    assert msg.startswith(f"bad.toml: {field}:") and "\n" not in msg


def test_table1_as_printed_reaches_the_target_with_escape():
    """Table 1's delta1 = 10, varsigma = 0.01 (scenarios/scenario1_table1.toml): the start is
    128 > delta1 v_max = 50 from the target, so one leg would run at v_max with S1 -> 0 (the
    paper's run ends left-domain); with the leg length bound every leg's sub-target is within
    kappa delta1 v_max of the tractor and the run converges, each leg keeping the paper's facts."""
    sc = load(PROJECT_ROOT / "scenarios" / "scenario1_table1.toml")
    assert sc.control.delta1 == 10.0 and sc.escape.enabled
    assert np.all(sc.control.varsigma == 0.01) and np.all(sc.control.varsigma_star == 0.01)
    module = runner.kernels_for(sc)
    esc = runner.run(sc, module=module)
    s = esc.summary
    assert s["outcome"] == "converged", s
    assert s["final_distance"] <= sc.target_radius
    assert tuple(esc.trajectory.events[-1].target) == tuple(sc.target)
    assert_leg_facts(sc, module, esc)
    # every leg starts within the bound of its sub-target (the tractor position at the switch)
    bound = escape.leg_bound(sc)
    traj = esc.trajectory
    targets = [traj.first_target] + [e.target for e in traj.events]
    weights = [traj.first_weight] + [e.weight for e in traj.events]
    assert weights == [1.0] * len(targets)  # the strategy's own legs: the scenario's obstacle weights
    for start, target in zip(traj.leg_starts(), targets):
        assert np.hypot(*(traj.x[start, :2] - np.asarray(target))) <= bound * (1 + 1e-12)
    # the speed stays away from v_max, so S1 stays away from 0
    assert np.max(np.abs(traj.x[:, -2])) < 0.95 * sc.limits.v_max


@settings(max_examples=200, deadline=None)
@given(x=st.tuples(st.floats(-55, 55), st.floats(-55, 55)), corner=st.tuples(st.floats(-55, 55), st.floats(-55, 55)),
       delta1=st.floats(1.0, 40.0))
def test_intermediate_sub_targets_respect_the_leg_length_bound(x, corner, delta1):
    """An intermediate leg's sub-target (lookahead beyond its corner, or a point towards a
    corner too far away) is never farther from the tractor than kappa delta1 v_max."""
    doc = copy.deepcopy(DOC)
    doc["convergence"]["delta1"] = delta1
    sc = parse(doc, "bound.toml", check=False)
    bound = escape.leg_bound(sc)
    assert bound == pytest.approx(escape_drive.LEG_SPEED_FRACTION * delta1 * sc.limits.v_max)
    state = np.array([*x, 0.0])
    for target, radius in (escape_legs.aim(sc, state, corner, sc.escape, bound),
                           escape_legs.towards(state, corner, bound, sc.escape.switch_radius)):
        assert math.dist(x, target) <= bound * (1 + 1e-12)
        # the leg cannot end before it moves, unless it aims at a corner already in reach
        assert math.dist(x, target) > radius or math.dist(x, corner) <= sc.escape.switch_radius


def test_leg_bound_has_a_floor_for_degenerate_weights():
    """delta1 v_max as small as the loader allows still gives a bounded number of legs."""
    doc = copy.deepcopy(DOC)
    doc["convergence"]["delta1"] = 1e-12
    sc = parse(doc, "tiny.toml", check=False)
    assert escape.leg_bound(sc) == pytest.approx(2 * math.hypot(60.0, 60.0) / escape_drive.MAX_LEGS_PER_DIAGONAL)
    assert len(route_subdivide_of(sc)) <= 2 * escape_drive.MAX_LEGS_PER_DIAGONAL


def route_subdivide_of(sc):
    from ntrailer_sym import route
    bound = escape.leg_bound(sc)
    piece = escape_legs.piece_length(bound, sc.escape.switch_radius)
    return route.subdivide(sc.start_position, (tuple(sc.target),), piece)


def test_a_stalled_leg_is_recorded_with_the_barrier_it_is_held_against():
    """Scenario 1 with its ellipses at random places (seed 5, a map where the first route
    stalls): with no replans the run ends at its first stall, and summary.json says where,
    towards which sub-target, and which barrier is nearest zero there."""
    from ntrailer_sym import fields, layout

    sc = fields.scene(fields.SceneSpec("s1-random", 4, 0.0, seed=5))
    module = runner.kernels_for(sc)
    no_search = replace(sc.escape, search_rollouts=0, path_expansions=0, search_legs=0)
    res = runner.run(replace(sc, escape=replace(no_search, max_replans=0)), module=module)
    s, traj = res.summary, res.trajectory
    assert s["outcome"] == "stalled" and s["escape"]["replans"] == 0
    (stall,) = s["escape"]["stalls"]
    last_target = traj.events[-1].target if traj.events else traj.first_target
    assert stall["t"] == pytest.approx(s["time"]) and stall["sub_target"] == list(last_target)
    assert stall["position"] == pytest.approx(list(traj.x[-1, :2]))
    b = module.barriers(traj.x[-1], escape.with_target(sc, sc.params(), last_target))
    assert stall["value"] == pytest.approx(b.min())
    assert stall["barrier"] == layout.barrier_name(sc.shape, int(b.argmin()))
    assert math.hypot(*(traj.x[-1, :2] - np.asarray(last_target))) > sc.escape.switch_radius
    # every replan follows a recorded stall
    again = runner.run(replace(sc, escape=replace(no_search, max_replans=1)), module=module).summary
    assert len(again["escape"]["stalls"]) == again["escape"]["replans"] + (again["outcome"] == "stalled")
    json.dumps(again.as_dict())  # summary.json stays serialisable


def gap_doc() -> dict:
    """Scenario 1's train and shape on a map with one wall across it (x = 0) and a 10-unit gap
    at y = -20, start and target both above the gap: the route turns sharply in the gap."""
    doc = copy.deepcopy(DOC)
    doc["start"]["position"] = [-30.0, 40.0]
    doc["target"]["position"] = [40.0, 40.0]
    doc["ellipses"] = [{"centre": [-52.0 + 4.0 * k, -54.0], "semi_axes": [1.0, 1.0]} for k in range(8)]
    doc["lines"] = [{"from": [0.0, -59.5], "to": [0.0, -25.0]}, {"from": [0.0, -15.0], "to": [0.0, 59.5]},
                    {"from": [-55.0, -45.0], "to": [-50.0, -45.0]}, {"from": [-45.0, -45.0], "to": [-40.0, -45.0]}]
    doc["integration"]["t_final"] = 400.0
    return doc


def test_carry_through_leg_takes_the_train_through_a_gap_where_turning_at_once_stalls(monkeypatch):
    sc = parse(gap_doc(), "gap.toml")
    module = runner.kernels_for(sc)
    res = runner.run(sc, module=module)
    s, traj = res.summary, res.trajectory
    assert s["outcome"] == "converged", s
    kinds = [e.kind for e in traj.events]
    assert "through" in kinds
    assert_leg_facts(sc, module, res)
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    assert clearance.min_trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace) > 0
    # the carry-through leg (the one before the fresh plan) aims straight ahead along the train's
    # axis, at most the train's length plus the switch radius away
    k = kinds.index("through")
    start = traj.leg_starts()[k]  # the carry-through leg is leg k (leg 0 starts at record 0)
    target = np.asarray(([traj.first_target] + [e.target for e in traj.events])[k])
    x = traj.x[start]
    th = x[2:3 + rb.trailers]
    axis = np.array([np.dot(rb.lengths, np.cos(th)), np.dot(rb.lengths, np.sin(th))])
    ahead = target - x[:2]
    assert np.dot(ahead, axis) / (np.linalg.norm(ahead) * np.linalg.norm(axis)) > 0.999
    assert np.linalg.norm(ahead) <= sum(rb.lengths) + sc.escape.switch_radius + 1e-9
    # without carry-through legs (and without the lookahead search) the same train stalls at the gap
    monkeypatch.setattr(escape_legs, "THROUGH_TURN_DEG", 181.0)
    legs_only = replace(sc, escape=replace(sc.escape, search_rollouts=0, path_expansions=0, search_legs=0))
    assert runner.run(legs_only, module=module).summary["outcome"] == "stalled"


def test_a_leg_with_less_than_one_step_left_runs_that_step_instead_of_failing(trap_runs):
    """Summed leg times drift off the step grid by round-off: a leg whose remaining time is a
    hair below dt runs one step (the integrator refuses t_final < dt); half a step or less
    left ends the run as timeout."""
    sc, module, *_ = trap_runs
    opts = sc.integration
    x0 = sc.initial_state()
    drive = escape.Drive(x0)
    first = drive.leg(module, sc, sc.params(), replace(opts, t_final=10.0), tuple(sc.target), sc.target_radius, True)
    assert first is not None and drive.t == pytest.approx(10.0)
    late = replace(opts, t_final=drive.t + opts.dt * (1.0 - 1e-9))
    leg = drive.leg(module, sc, sc.params(), late, tuple(sc.target), sc.target_radius, True)
    assert leg is not None and leg.steps_accepted >= 1
    done = replace(opts, t_final=drive.t + 0.4 * opts.dt)
    assert drive.leg(module, sc, sc.params(), done, tuple(sc.target), sc.target_radius, True) is None
    assert drive.outcome == "timeout" and len(drive.pieces) == 2


@pytest.mark.parametrize("seed", [66, 215])
def test_where_pure_lbcs_reaches_the_target_the_escape_run_is_the_papers_run(seed):
    """Scenario 1 with its ellipses at random places: the planner's route has legs (seed 66: they
    stall once and arrive after a replan, about twice pure LbCS's time; seed 215: they arrive
    1.16x later), while pure LbCS goes round the obstacles by itself. The escape run then is the
    paper's run itself, compared here with the pure run (``enabled = false``): one leg, the same
    trajectory and time to target, and the planned route is still reported."""
    from ntrailer_sym import fields

    sc = fields.scene(fields.SceneSpec("s1-random", 4, 0.0, seed=seed))
    module = runner.kernels_for(sc)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    run = runner.run(sc, module=module)
    s = run.summary
    assert pure.summary["outcome"] == "converged"
    assert s["outcome"] == "converged" and s["escape"]["legs"] == 1 and "direct run" in s["escape"]["note"]
    np.testing.assert_array_equal(run.trajectory.x, pure.trajectory.x)
    assert s["time_to_converge"] == pure.summary["time_to_converge"]
    assert len(s["escape"]["route"]) > 1  # a route with legs was planned, and not needed
    assert "[escape: 1 leg (the paper's direct run), 0 replans" in runner.one_line(s)
    legs = escape.Drive(sc.initial_state())
    waypoints = deque(tuple(p) for p in s["escape"]["route"])
    escape_legs.follow(legs, sc, module, sc.params(), sc.integration, sc.escape, waypoints,
                      max_replans=sc.escape.max_replans)
    assert legs.outcome == "converged" and legs.t > pure.summary["time_to_converge"]  # the legs are slower


def test_a_run_too_short_to_reach_the_target_skips_the_direct_run_and_the_searches():
    """Scenario 1 (target 130 units away, v_max 5) with t_final = 20 s: no run can arrive, since
    the barrier S1 > 0 keeps the tractor's speed below v_max. The legs run until t_final as
    before; neither the paper's direct run nor any search is tried (a sweep of short runs once
    paid 0.6 s per run in searches). With t_final = 200 s the same scene reaches the target."""
    sc = load(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    far = math.dist(sc.start_position, sc.target) - sc.target_radius
    short = replace(sc, integration=replace(sc.integration, t_final=20.0))
    assert 20.0 * sc.limits.v_max < far
    result = runner.run(short)
    s = result.summary
    assert s["outcome"] == "timeout" and s["escape"]["search"] is None and "no run can reach" in s["escape"]["note"]
    assert s["escape"]["legs"] > 1  # the route's legs, not the direct run
    x = result.trajectory.x
    travelled = np.sum(np.hypot(np.diff(x[:, 0]), np.diff(x[:, 1])))
    assert travelled <= sc.limits.v_max * result.trajectory.t[-1] + 1e-9  # the bound the skip relies on
    assert runner.run(sc).summary["outcome"] == "converged"


# ----------------------------------------------------------------------------- stages and their reasons
def test_every_stage_says_where_it_applies():
    """The direct run applies to every scene; the one-train planned stages only to one train
    among static obstacles, the trains in turn only to several among static obstacles, the
    hold only where obstacles move, and elsewhere they give the reason (a scene stand-in:
    ``applies`` reads only ``is_moving`` and ``trains``)."""
    from types import SimpleNamespace

    from ntrailer_sym.escape import stage, strategy

    names = [s.name for s in strategy.STAGES]
    assert names == ["direct", "route-legs", "ordered-legs", "wait", "rollouts", "train-path", "tree"]
    assert all(isinstance(s, stage.Stage) for s in strategy.STAGES)
    sc = load(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    moving = SimpleNamespace(is_moving=True, trains=())
    two = SimpleNamespace(is_moving=False, trains=("a", "b"))
    two_moving = SimpleNamespace(is_moving=True, trains=("a", "b"))
    for s in strategy.STAGES:
        if s.name == "ordered-legs":
            assert "one train" in s.applies(sc) and "one train" in s.applies(moving)
            assert s.applies(two) is None and "moving obstacles" in s.applies(two_moving)
            continue
        if s.name == "wait":
            assert s.applies(moving) is None and s.applies(two_moving) is None
            assert "nothing to wait for" in s.applies(sc) and "nothing to wait for" in s.applies(two)
            continue
        assert s.applies(sc) is None
        if s.name == "direct":
            assert s.applies(moving) is None and s.applies(two) is None
        else:
            assert "obstacles move" in s.applies(moving) and "several trains" in s.applies(two)
    with pytest.raises(TypeError):  # the interface is abstract: a stage must say both
        type("Half", (stage.Stage,), {"applies": lambda self, sc: None})()


def test_summary_lists_the_stages_not_used_and_why():
    """Scenario 1: the paper's direct run reaches the target, so no later stage runs and each
    says why; the stages' seconds and the run's time split are in the summary."""
    s = runner.run(load(PROJECT_ROOT / "scenarios" / "scenario1.toml")).summary
    esc = s["escape"]
    assert [st["name"] for st in esc["stages"] if st["used"]] == ["direct"]
    assert esc["not_used"]["route-legs"] == "the direct run reached the target"
    for name in ("rollouts", "train-path"):
        assert esc["not_used"][name] == "the run reached the target before this stage"
    assert esc["not_used"]["tree"] == "off ([escape] search_legs = 0)"
    spent = esc["time"]
    assert spent["integration"] == s["wall_time"] and spent["search"] == 0.0
    assert spent["total"] >= sum(st["seconds"] for st in esc["stages"])
    assert spent["total"] >= max(spent["integration"], spent["planning"]) and "compile_load" in spent


def test_short_horizons_at_a_small_step_get_no_search(monkeypatch):
    """A sweep of Scenario 1 over short horizons (t_final 10-40 s) at dt 0.0005: every run ends
    by timeout while still moving, so no rescue search runs (no rollouts, no path expansions, no
    tree legs); the reason is in the summary. 10 and 20 s cannot reach the target at v_max,
    30 and 40 s could but run out of time. The sweep row's wall_time holds the whole run."""
    from ntrailer_sym.sweep import worker

    runs = []
    real_run = runner.run

    def recording(*args, **kwargs):
        result = real_run(*args, **kwargs)
        runs.append(result.summary)
        return result

    monkeypatch.setattr(runner, "run", recording)
    for t_final in (10.0, 20.0, 30.0, 40.0):
        doc = copy.deepcopy(DOC)
        doc["integration"].update(t_final=t_final, dt=0.0005)
        row = worker.result_row(doc, "scenario1.toml", clearance=False)
        s = runs[-1]
        esc = s["escape"]
        assert row["outcome"] == s["outcome"] == "timeout" and s["time"] == pytest.approx(t_final)
        assert esc["search"] is None and esc["time"]["search"] == 0.0
        for name in ("rollouts", "train-path"):
            reason = esc["not_used"][name]
            if t_final * 5.0 < 128.0:  # v_max 5, the target about 128 units away
                assert "no run can reach it" in reason
            else:
                assert "ran out of time while still moving" in reason
        spent = esc["time"]
        assert row["wall_time"] >= spent["total"] >= spent["integration"] + spent["planning"]
        assert spent["integration"] >= s["wall_time"] > 0  # the kept run's, and a direct run's not kept
        assert "direct" in esc["not_used"] or spent["integration"] > s["wall_time"]
        assert row["integrate_time"] == s["wall_time"]


def test_a_stalled_run_gets_the_searches_and_a_search_that_is_off_says_so():
    """Scenario 1 with its ellipses at random places (seed 5: the first route stalls): with no
    replans and the searches off, each search gives its switch as the reason; with the rollouts
    on they run after the stall."""
    from ntrailer_sym import fields

    sc = fields.scene(fields.SceneSpec("s1-random", 4, 0.0, seed=5))
    module = runner.kernels_for(sc)
    off = replace(sc.escape, max_replans=0, search_rollouts=0, path_expansions=0, search_legs=0)
    s = runner.run(replace(sc, escape=off), module=module).summary
    assert s["outcome"] == "stalled"
    assert s["escape"]["not_used"]["rollouts"] == "off ([escape] search_rollouts = 0)"
    assert s["escape"]["not_used"]["train-path"] == "off ([escape] path_expansions = 0)"
    on = runner.run(replace(sc, escape=replace(off, search_rollouts=3)), module=module).summary
    assert "rollouts" not in on["escape"]["not_used"] and on["escape"]["search"]["rollouts"] <= 3
    assert on["escape"]["time"]["search"] > 0 and ", searches " in runner.one_line(on)


def test_escape_options_load_without_the_strategy():
    """The scene loader imports the ``[escape]`` options from a leaf module: importing it loads
    neither the loader, the strategy nor the route planner (shapely)."""
    import subprocess
    import sys

    code = ("import sys, ntrailer_sym.escape.options as o; o.EscapeOptions(); "
            "bad = [m for m in ('ntrailer_sym.scenario', 'ntrailer_sym.escape.strategy', 'ntrailer_sym.route', "
            "'shapely') if m in sys.modules]; print(bad); sys.exit(1 if bad else 0)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stdout + done.stderr


def test_escape_and_route_have_no_import_cycles():
    """No cycle through any module of ntrailer_sym.escape or ntrailer_sym.route, function-level
    and TYPE_CHECKING imports included (read from the source with ast, not by importing)."""
    import ast

    root = PROJECT_ROOT / "ntrailer_sym"
    graph: dict[str, set[str]] = {}
    for f in root.rglob("*.py"):
        parts = list(f.relative_to(root.parent).with_suffix("").parts)
        is_pkg = parts[-1] == "__init__"
        me = ".".join(parts[:-1] if is_pkg else parts)
        base = me.split(".") if is_pkg else me.split(".")[:-1]
        out = graph.setdefault(me, set())
        for node in ast.walk(ast.parse(f.read_text())):
            if isinstance(node, ast.ImportFrom):
                mod = ".".join(base[: len(base) - node.level + 1] + ([node.module] if node.module else [])) \
                    if node.level else node.module or ""
                out.update({mod, *(f"{mod}.{a.name}" for a in node.names)})
            elif isinstance(node, ast.Import):
                out.update(a.name for a in node.names)
    for deps in graph.values():
        deps.intersection_update(graph)

    def reach(start: str) -> set[str]:
        seen, todo = set(), [start]
        while todo:
            for d in graph[todo.pop()]:
                if d not in seen:
                    seen.add(d)
                    todo.append(d)
        return seen

    mine = [m for m in graph if m.startswith(("ntrailer_sym.escape", "ntrailer_sym.route"))]
    assert len(mine) >= 15
    assert [m for m in mine if m in reach(m)] == []
