"""The escape strategy on every scene (docs/escape.md): it runs on several trains and among
moving obstacles, each stage that does not apply says why, and on two trains meeting in a gap
where pure LbCS stalls the trains taking turns both arrive, collision-free by verify's own
geometry, every leg a run of the joint controller with only the targets changed."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ntrailer_sym import layout, runner, scenario, verify
from ntrailer_sym.escape import drive as escape_drive
from ntrailer_sym.escape import ordered_legs
from ntrailer_sym.kernels import PROJECT_ROOT

DATA = PROJECT_ROOT / "tests" / "data"
FILES = {"moving": DATA / "moving_small.toml", "trains": DATA / "trains_small.toml",
         "trains_moving": DATA / "trains_moving_small.toml"}
# trains_small with its passage narrowed to a 9-wide gap: the two trains meet head-on in it
GAP = {"lines[0].to": [0.0, -4.0], "ellipses[0].centre": [0.0, 17.0], "ellipses[0].semi_axes": [3.0, 12.0]}


def stages(result) -> dict:
    return {s["name"]: s for s in result.summary.escape["stages"]}


@pytest.mark.parametrize("kind, not_planned", [("moving", "obstacles move"), ("trains", "several trains"),
                                               ("trains_moving", "obstacles move")])
def test_escape_runs_on_every_scene_and_says_why_a_stage_is_not_used(kind, not_planned):
    sc = scenario.load(FILES[kind]).with_changes({"integration.t_final": 0.5, "escape.enabled": True})
    result = runner.run(sc)
    st = stages(result)
    assert result.summary.strategy == "escape" and st["direct"]["used"]
    assert not_planned in st["route-legs"]["reason"] and not st["rollouts"]["used"]
    if kind == "moving":
        assert "one train" in st["ordered-legs"]["reason"]
    elif kind == "trains_moving":
        assert "moving obstacles" in st["ordered-legs"]["reason"] and not st["ordered-legs"]["used"]
    else:  # 0.5 s is too short to reach any target: the stage says so rather than driving
        assert "t_final" in st["ordered-legs"]["reason"]


def test_with_targets_changes_only_each_trains_target_field():
    sc = scenario.load(FILES["trains"])
    p = sc.params()
    targets = ((1.5, -2.5), (3.0, 4.0))
    q = escape_drive.with_targets(sc, p, targets)
    offset, changed = 0, np.zeros(p.size, dtype=bool)
    for shape, target in zip(sc.variant.shapes, targets):
        f = layout.field(shape, "target")
        assert tuple(q[offset + f.offset: offset + f.offset + 2]) == target
        changed[offset + f.offset: offset + f.offset + 2] = True
        offset += layout.param_size(shape)
    assert np.array_equal(q[~changed], p[~changed])


@pytest.fixture(scope="module")
def gap_runs():
    sc = scenario.load(FILES["trains"]).with_changes(GAP)
    module = runner.kernels_for(sc, quiet=True)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    return sc, module, pure, runner.run(sc, module=module)


def test_two_trains_meeting_in_a_gap_arrive_in_turn_where_pure_lbcs_stalls(gap_runs):
    sc, module, pure, esc = gap_runs
    assert pure.trajectory.outcome == "stalled"  # held against each other in the gap
    assert esc.trajectory.outcome == "converged" and all(t.status == "arrived" for t in esc.summary.trains)
    assert stages(esc)["ordered-legs"]["used"] and "in turn" in esc.summary.escape["note"]
    row = verify.verify(sc, esc.trajectory)  # shapely-free rectangle geometry of its own, inter-train pairs too
    assert row["collision_free_at_records"] and row["collision_free_between_records"]
    assert row["min_train_train_clearance"] > 0.0


def test_every_ordered_leg_keeps_every_barrier_and_L_falls_within_it(gap_runs):
    sc, module, _, esc = gap_runs
    traj = esc.trajectory
    starts = list(traj.leg_starts()) + [len(traj.t)]
    assert len(starts) > 3  # several legs
    for a, b in zip(starts[:-1], starts[1:]):
        L = traj.lyapunov[a:b]
        assert np.all(np.diff(L) <= sc.integration.l_rtol * np.abs(L[:-1]) + sc.integration.l_atol)
    assert np.all(traj.min_barrier > 0.0)


@pytest.mark.parametrize("kind", ["moving", "trains"])
def test_where_the_direct_run_arrives_escape_is_pure_lbcs(kind):
    sc = scenario.load(FILES[kind])
    module = runner.kernels_for(sc, quiet=True)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    esc = runner.run(replace(sc, escape=replace(sc.escape, enabled=True)), module=module)
    assert pure.trajectory.outcome == "converged"  # the bundled small scenes arrive on the paper's run
    assert esc.summary.strategy == "escape" and esc.trajectory.outcome == "converged"
    assert np.array_equal(esc.trajectory.x, pure.trajectory.x) and np.array_equal(esc.trajectory.t, pure.trajectory.t)
    assert not stages(esc)["ordered-legs"]["used"] and not stages(esc)["route-legs"]["used"]


# ----------------------------------------------------------------------------- ordered legs' parts
def rectangle_polygons(train, x) -> list:
    import shapely

    return [shapely.Polygon(c) for c in train.robot.rectangles(x)]


def test_the_other_trains_outlines_are_their_protective_rectangles():
    import shapely

    sc = scenario.load(FILES["trains"])
    x = sc.initial_state()
    off = sc.state_offsets()
    segs = ordered_legs.others_outlines(sc, x, 0)
    other = sc.trains[1]
    assert len(segs) == 4 * (other.robot.trailers + 1)
    outline = shapely.union_all([shapely.LineString([s.start, s.end]) for s in segs])
    for body, length in zip(rectangle_polygons(other, x[off[1]:off[2]]), other.robot.lengths):
        assert body.area == pytest.approx((length + 2 * other.robot.clearance_length)
                                          * (other.robot.width + 2 * other.robot.clearance_width))
        assert body.boundary.difference(outline.buffer(1e-9)).length < 1e-9  # every side is there
    own = shapely.Point(sc.trains[0].start_position)
    assert outline.distance(own) > sc.trains[0].robot.half_width  # train 0's own bodies are not


def test_a_turn_is_planned_round_the_waiting_train():
    """swap.toml's train A plans its route past train B where B waits (its start): the route
    keeps at least A's half width from every body of B (shapely on B's rectangles)."""
    import shapely

    from ntrailer_sym.escape import stage

    sc = scenario.load(PROJECT_ROOT / "scenarios" / "trains" / "swap.toml")
    x = sc.initial_state()
    off = sc.state_offsets()
    ctx = stage.Context(sc, None, sc.integration, sc.escape, sc.params(), x)
    drive = escape_drive.Drive(x.copy())
    points, scene = ordered_legs.route_points(ctx, drive, 0, 0)
    assert len(scene.lines) == len(sc.lines) + 4 * (sc.trains[1].robot.trailers + 1)
    path = shapely.LineString([sc.trains[0].start_position, *points])
    assert points[-1] == tuple(sc.trains[0].target)
    b = shapely.union_all(rectangle_polygons(sc.trains[1], x[off[1]:off[2]]))
    assert path.distance(b) >= sc.trains[0].robot.half_width


@pytest.mark.parametrize("to_go", [0.0, 0.3, 1.0, 4.0, 12.5, 40.0])
def test_a_piece_cannot_carry_the_train_past_its_switch_distance(to_go):
    v_max = 5.0
    piece = ordered_legs.chunk_length(to_go, v_max)
    assert ordered_legs.MIN_CHUNK <= piece <= ordered_legs.CHUNK
    assert piece * v_max <= max(to_go, ordered_legs.MIN_CHUNK * v_max) + 1e-12  # |v| < v_max (S1)


def test_standing_still_across_pieces_is_the_kernels_stall(gap_runs):
    """The pure run's own stall verdict (the kernel's rule: every train slow for stall_time)
    against ``still_for`` over its records."""
    sc, _, pure, _ = gap_runs
    traj = pure.trajectory
    assert traj.outcome == "stalled"
    still = ordered_legs.still_for(sc, traj, sc.integration)
    assert still >= sc.integration.stall_time - 2 * sc.integration.dt
    assert ordered_legs.still_for(sc, replace(traj, t=traj.t[:50], x=traj.x[:50]), sc.integration) == 0.0  # moving


@pytest.mark.slow  # two 4-trailer trains, a few hundred seconds simulated (about 40 s of compute)
def test_two_long_trains_swap_sides_through_a_narrow_gap_in_turn():
    """swap.toml with its gap narrowed to 16 (one train at a time), the gap off-centre and the
    trains' heights swapped: both arrive well within t_final, collision-free by verify."""
    sc = scenario.load(PROJECT_ROOT / "scenarios" / "trains" / "swap.toml").with_changes(
        {"lines[0].to": [0.0, 2.0], "lines[1].from": [0.0, 18.0], "trains[0].start.position": [-25.0, -6.0],
         "trains[0].target.position": [45.0, -6.0], "trains[1].start.position": [25.0, 6.0],
         "trains[1].target.position": [-45.0, 6.0], "trains[0].start.angles_deg": [20.0] * 5})
    result = runner.run(sc)
    assert result.trajectory.outcome == "converged" and stages(result)["ordered-legs"]["used"]
    assert result.trajectory.t_end < 0.75 * sc.integration.t_final
    row = verify.verify(sc, result.trajectory)
    assert row["collision_free_at_records"] and row["collision_free_between_records"]
