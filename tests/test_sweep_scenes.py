"""``ntrailer sweep`` on every kind of scene: several trains (per-train field paths and outcome
columns) and moving obstacles (fields of the motion as axes), each row equal to a direct run of the
same scene and its clearance equal to a shapely brute force; resume as for one train.

Reuses the shapes of tests/data/trains_small.toml and moving_small.toml (compiled for
tests/test_runs.py too)."""

from __future__ import annotations

import math
import textwrap
import tomllib
from pathlib import Path

import pytest
from clearance_reference import smallest_clearance

from ntrailer_sym import runner, sweep

DATA = Path(__file__).resolve().parent / "data"
KINDS = {"several trains": (DATA / "sweep_trains_spec.toml", 2),
         "moving obstacles": (DATA / "sweep_moving_spec.toml", 1)}


def parse(base: str, body: str) -> sweep.SweepSpec:
    return sweep.parse_spec(tomllib.loads(f'base = "{base}"\n' + textwrap.dedent(body)), DATA / "x.toml")


@pytest.mark.parametrize("kind", KINDS)
def test_columns_are_fixed_by_the_base_scene(kind):
    path, trains = KINDS[kind]
    spec = sweep.load_spec(path)
    fixed = ("run_id", *spec.fields, *sweep.RESULT_COLUMNS)
    assert spec.columns[: len(fixed)] == fixed
    extra = spec.columns[len(fixed):]
    if trains == 1:
        assert extra == ()
    else:
        assert extra == tuple(f"train{k}_{f}" for k in range(1, trains + 1)
                              for f in ("status", "final_distance", "final_v", "final_omega", "path_length"))


def test_per_train_trailer_axis_resizes_that_train_only():
    spec = parse("trains_small.toml", """
        [[axes]]
        field = "trains[0].robot.trailers"
        values = [0, 2]
        [[axes]]
        field = "trains[0].start.angles_deg[2]"
        values = [5.0]
    """)  # angles_deg[2] exists only with 2 trailers: checked against the largest count of the axis
    runs = {dict(r.assignment)["trains[0].robot.trailers"]: r for r in spec.runs()}
    two = spec.scenario_for(runs[2])
    assert [t.robot.trailers for t in two.trains] == [2, 1]
    assert len(two.trains[0].start_angles) == 3 and math.degrees(two.trains[0].start_angles[2]) == pytest.approx(5.0)
    assert len(two.trains[1].start_angles) == 2
    with pytest.raises(sweep.SweepError, match="axes.0..field.*out of range"):
        parse("trains_small.toml", '[[axes]]\nfield = "trains[0].start.angles_deg[2]"\nvalues = [5.0]\n')


@pytest.mark.parametrize("base, field, reason", [
    ("trains_small.toml", "control.xi", "no such field"),             # several trains: name the train
    ("trains_small.toml", "trains[2].control.xi", "out of range"),
    ("moving_small.toml", "ellipses[0].motion.velocity[2]", "out of range"),
    ("moving_small.toml", "lines[0].motion.waypoints[0][3]", "out of range"),
])
def test_bad_paths_into_trains_and_motions_are_one_line(base, field, reason):
    with pytest.raises(sweep.SweepError) as err:
        parse(base, f'[[axes]]\nfield = "{field}"\nvalues = [1.0]\n')
    text = str(err.value)
    assert "\n" not in text and "axes[0].field" in text and reason in text


@pytest.fixture(scope="module", params=list(KINDS))
def swept(request, tmp_path_factory):
    path, trains = KINDS[request.param]
    out = tmp_path_factory.mktemp("sweep") / "out"
    sweep.run_sweep(path, out, workers=1, progress=False)
    return path, trains, out


def test_rows_are_the_runs_of_the_scene(swept):
    path, trains, out = swept
    spec = sweep.load_spec(path)
    header, rows = sweep.read_results(out)
    assert tuple(header) == spec.columns and len(rows) == spec.size() == 2
    by_id = {r.run_id: r for r in spec.runs()}
    outcomes = set()
    for row in rows:
        sc = spec.scenario_for(by_id[row["run_id"]])
        result = runner.run(sc)
        s = result.summary
        outcomes.add(s.outcome)
        assert row["outcome"] == s.outcome
        assert float(row["final_distance"]) == pytest.approx(max(t.final_distance for t in s.trains), rel=1e-12)
        assert row["message"] == (s["failure"] or "")
        assert s.strategy == "escape"  # the strategy runs on every kind of scene (escape.stages says what it used)
        for k, t in enumerate(s.trains if trains > 1 else ()):
            assert row[f"train{k + 1}_status"] == t.status
            assert float(row[f"train{k + 1}_final_distance"]) == pytest.approx(t.final_distance, rel=1e-12)
        reference = smallest_clearance(sc, result.trajectory)
        assert float(row["min_clearance"]) == pytest.approx(reference, abs=1e-3)
    assert "converged" in outcomes


def test_rerun_resumes_without_repeating(swept, tmp_path):
    path, _, out = swept
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    work = tmp_path / "out"
    work.mkdir()
    (work / "results.csv").write_text("".join(lines[:2]) + lines[2][: len(lines[2]) // 2])  # the last cut short
    sweep.run_sweep(path, work, workers=1, progress=False)
    again = (work / "results.csv").read_text().splitlines(keepends=True)
    assert again[:2] == lines[:2] and len(again) == 3
    assert {ln.split(",")[0] for ln in again[1:]} == {ln.split(",")[0] for ln in lines[1:]}
    before = (work / "results.csv").read_bytes()
    sweep.run_sweep(path, work, workers=1, progress=False)
    assert (work / "results.csv").read_bytes() == before and math.isfinite(len(before))
