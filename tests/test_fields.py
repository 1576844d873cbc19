"""The random scene generators and the benchmark rows of ``ntrailer fields``."""

from __future__ import annotations

import pytest

from ntrailer_sym import fields, route


@pytest.mark.parametrize("family", [f for f in fields.FAMILIES if f != "s1-random"])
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
