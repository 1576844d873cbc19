"""The random scene generators and the benchmark rows of ``ntrailer fields``."""

from __future__ import annotations

import numpy as np
import pytest

from ntrailer_sym import fields, route

STATIC_FAMILIES = [f for f in fields.STATIC_FAMILIES if f not in fields.FIXED_TRAILERS]


@pytest.mark.parametrize("family", STATIC_FAMILIES)
def test_generated_scenes_are_valid_deterministic_and_of_the_family_shape(family):
    q, m = fields.SHAPES[family]
    for n in fields.TRAILERS:
        for level in fields.LEVELS[family]:
            spec = fields.SceneSpec(family, n, level, seed=7)
            sc = fields.scene(spec)  # the loader's checks, start pose by independent geometry
            assert (sc.shape.n, sc.shape.q, sc.shape.m) == (n, q, m)
            assert fields.scene_document(spec) == fields.scene_document(spec)
            other = fields.scene_document(fields.SceneSpec(family, n, level, seed=8))
            assert other != fields.scene_document(spec)
            assert 0.0 < fields.occupied_fraction(sc) < 1.0


def test_narrow_corridor_narrower_than_the_train_is_no_route():
    for n in fields.TRAILERS:
        sc = fields.scene(fields.SceneSpec("narrow", n, 3.0, seed=1))
        assert route.feasibility(sc) is not None
        wide = fields.scene(fields.SceneSpec("narrow", n, 8.0, seed=1))
        assert route.feasibility(wide) is None


def test_scenario1_random_moves_only_the_ellipse_centres():
    base = fields.scene_document(fields.SceneSpec("s1-random", 4, 0.0, seed=3))
    from ntrailer_sym.kernels import PROJECT_ROOT
    from ntrailer_sym.scenario import read_toml
    orig = read_toml(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    assert [e["semi_axes"] for e in base["ellipses"]] == [e["semi_axes"] for e in orig["ellipses"]]
    assert base["lines"] == orig["lines"] and base["control"] == orig["control"]
    assert all(-45 <= c <= 45 for e in base["ellipses"] for c in e["centre"])


def test_evaluate_gives_one_row_per_strategy_with_independent_collision_check():
    rows = fields.evaluate(fields.SceneSpec("s1-random", 4, 0.0, seed=3))
    assert [r["strategy"] for r in rows] == ["pure", "escape"]
    for r in rows:
        assert set(fields.ROW_FIELDS) <= set(r)
        assert r["collision"] is False and r["min_clearance"] > 0.0
        assert r["reached"] == (r["outcome"] == "converged")
        assert (r["time_to_target"] is not None) == r["reached"]
    summary = fields.aggregate(rows)
    assert {s["strategy"] for s in summary} == {"pure", "escape"}
    assert "| family |" in fields.markdown(summary)


def _signed_distance(p, a, b):
    """Signed distance of p from the line through a and b (left positive)."""
    d = np.subtract(b, a) / np.linalg.norm(np.subtract(b, a))
    return float(d[0] * (p[1] - a[1]) - d[1] * (p[0] - a[0]))


@pytest.mark.parametrize("n", fields.TRAILERS)
@pytest.mark.parametrize("level", fields.LEVELS["crossing"])
def test_crossing_ellipse_waits_beside_the_route_crosses_it_at_the_level_speed_and_stops_across(n, level):
    for seed in range(3):
        spec = fields.SceneSpec("crossing", n, level, seed)
        doc = fields.scene_document(spec)
        assert doc == fields.scene_document(spec) != fields.scene_document(fields.SceneSpec("crossing", n, level, 9))
        sc = fields.scene(spec)  # the loader: start and target admissible
        assert (sc.variant.trains, sc.variant.q, sc.variant.m, sc.variant.timed) == ((n,), 1, 0, True)
        v_max = sc.limits.v_max
        assert sc.motions[0].max_speed == pytest.approx(level * v_max, rel=1e-3)
        e = doc["ellipses"][0]
        a, b = doc["start"]["position"], doc["target"]["position"]
        path = [[0.0, *e["centre"]], *e["motion"]["waypoints"]]
        first, meet, last = path[0][1:], path[-2][1:], path[-1][1:]
        assert abs(_signed_distance(meet, a, b)) < 0.01  # on the route when it crosses
        reach = max(e["semi_axes"]) + sc.robot.half_width
        assert _signed_distance(first, a, b) * _signed_distance(last, a, b) < 0  # from one side to the other
        assert abs(_signed_distance(last, a, b)) > reach  # and stops off the route
        assert a[0] < meet[0] < b[0]


def test_passing_is_swap_with_a_gap_of_the_level_and_trains_on_either_side():
    for gap in fields.LEVELS["passing"]:
        docs = [fields.scene_document(fields.SceneSpec("passing", 4, gap, seed)) for seed in range(4)]
        assert docs[0] == fields.scene_document(fields.SceneSpec("passing", 4, gap, 0))
        assert len({str(d["lines"]) for d in docs}) == 4  # the gap moves
        for doc in docs:
            lower, upper = doc["lines"]
            assert lower["from"][0] == lower["to"][0] == upper["from"][0] == 0.0
            assert upper["from"][1] - lower["to"][1] == pytest.approx(gap)
            a, b = doc["trains"]
            assert a["start"]["position"][0] < 0 < a["target"]["position"][0]
            assert b["target"]["position"][0] < 0 < b["start"]["position"][0]
            sc = fields.scene(fields.SceneSpec("passing", 4, gap, 0))
            assert sc.variant.trains == (4, 4) and fields.occupied_fraction(sc) is None
    with pytest.raises(ValueError, match="4-trailer"):
        fields.scene_document(fields.SceneSpec("passing", 1, 30.0, 0))


@pytest.mark.slow  # compiles the crossing and passing shapes
@pytest.mark.parametrize("family, n", [("crossing", 1), ("passing", 4)])
def test_new_families_rows_use_verify_clearance_and_every_train(family, n):
    from clearance_reference import smallest_clearance

    from ntrailer_sym import runner

    spec = fields.SceneSpec(family, n, fields.LEVELS[family][0], seed=0)
    rows = fields.evaluate(spec)
    assert [r["strategy"] for r in rows] == ["pure", "escape"]
    sc = fields.scene(spec)
    for r, enabled in zip(rows, (False, True)):  # each row against its own strategy's run, done here
        result = runner.run(sc.with_changes({"escape.enabled": enabled}))
        reference = smallest_clearance(sc, result.trajectory, every=5)
        s = result.summary
        assert r["outcome"] == s.outcome
        assert r["reached"] == (s.outcome == "converged" and all(t.status == "arrived" for t in s.trains))
        assert r["min_clearance"] <= reference + 1e-3 and r["collision"] == (not r["min_clearance"] > 0)
