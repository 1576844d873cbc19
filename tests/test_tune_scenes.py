"""``ntrailer tune`` on every kind of scene: several trains (a scene is reached only when every
train arrived) and moving obstacles; the study's best equals a direct run of its best.toml, and its
clearance (true clearance, between trains included) a shapely brute force.

Reuses the shapes of tests/data/trains_small.toml and moving_small.toml."""

from __future__ import annotations

import tomllib
from pathlib import Path

import pytest
from clearance_reference import smallest_clearance

from ntrailer_sym import runner, scenario
from ntrailer_sym.tune import evaluate as tune_eval
from ntrailer_sym.tune import load_spec, report, run_tune

pytest.importorskip("optuna")

DATA = Path(__file__).resolve().parent / "data"
KINDS = {"several trains": DATA / "tune_trains.toml", "moving obstacles": DATA / "tune_moving.toml"}


def test_a_scene_counts_only_when_every_train_arrived():
    spec = load_spec(KINDS["several trains"])
    row = {"outcome": "converged", "time_to_converge": 50.0, "min_clearance": 1.0,
           "train1_status": "arrived", "train2_status": "arrived"}
    assert tune_eval.reached(spec, row)
    for status in ("stopped", "moving"):
        assert not tune_eval.reached(spec, {**row, "train2_status": status})
    assert tune_eval.score(spec, [row, {**row, "train1_status": "stopped"}])[0] == 1


@pytest.mark.parametrize("kind", KINDS)
def test_study_best_is_the_direct_run_of_best_toml(kind, tmp_path):
    manifest = run_tune(KINDS[kind], tmp_path / "out", progress=False)
    best = manifest["best"]
    assert manifest["trials_done"] == 2 and best is not None
    sc = scenario.parse(tomllib.loads((tmp_path / "out" / report.BEST_TOML).read_text()), "best")
    assert len(sc.trains) == (2 if kind == "several trains" else 1) and sc.is_moving == (kind == "moving obstacles")
    sc = sc.with_changes({"integration.record_every": 10})  # as the study recorded (the sweeps' default)
    result = runner.run(sc)
    s = result.summary
    arrived = s.outcome == "converged" and all(t.status == "arrived" for t in s.trains)
    assert best["reached"] == int(arrived) == 1
    assert best["mean_time"] == pytest.approx(s.time, abs=1e-9)
    assert best["min_clearance"] == pytest.approx(smallest_clearance(sc, result.trajectory), abs=1e-3)
