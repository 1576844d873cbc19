"""Several trains: rectangle distance geometry (vs shapely), schema, an end-to-end run checked by
independent train-train and train-obstacle geometry. One small shape (trains n = 0 and 1, q = 1,
m = 1) serves the default tests; the bundled several-train scenes (with a moving obstacle in
crossing_moving) run under ``-m slow``."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon

from ntrailer_sym import cli, geometry, runner, scenario, verify
from ntrailer_sym.scenario import ScenarioError

DATA = Path(__file__).parent / "data"
SMALL = DATA / "trains_small.toml"
PROJECT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def small_doc() -> dict:
    return scenario.read_toml(SMALL)


_pose = st.tuples(st.floats(-8, 8), st.floats(-8, 8), st.floats(-4, 4))
_size = st.tuples(st.floats(0.3, 4.0), st.floats(0.3, 3.0))


@settings(max_examples=300, deadline=None)
@given(p1=_pose, p2=_pose, s1=_size, s2=_size)
def test_rectangle_distance_matches_shapely(p1, p2, s1, s2):
    c1 = geometry.body_rectangles(np.array([*p1, 0.0, 0.0]), [1.0], [s1[0]], s1[1])[0]
    c2 = geometry.body_rectangles(np.array([*p2, 0.0, 0.0]), [1.0], [s2[0]], s2[1])[0]
    d = float(geometry.rectangle_rectangle_clearance_many(c1, c2))
    a, b = Polygon(c1), Polygon(c2)
    if a.distance(b) > 1e-9:
        assert d == pytest.approx(a.distance(b), rel=1e-9, abs=1e-12)
    elif a.intersection(b).area > 1e-9:
        assert d < 0.0


def expect_error(doc: dict, field: str, reason: str) -> None:
    with pytest.raises(ScenarioError) as info:
        scenario.parse(doc, "file.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"file.toml: {field}: "), msg
    assert reason in msg, msg


@pytest.mark.parametrize("mutate, field, reason", [
    (lambda d: d.update(colour=1), "colour", "unknown key"),
    (lambda d: d.update(trains=[]), "trains", "non-empty"),
    (lambda d: d["trains"][1].update(wheels=4), "trains[1].wheels", "unknown key"),
    (lambda d: d["trains"][1]["robot"].update(width=-1.0), "trains[1].robot.width", "must be positive"),
    (lambda d: d["trains"][0]["start"].update(angles_deg=[0.0, 0.0]), "trains[0].start.angles_deg", "1 entries"),
    (lambda d: d["workspace"].update(eta1="wide"), "workspace.eta1", "must be a number"),
    (lambda d: d["interaction"].update(weight=0.0), "interaction.weight", "positive"),
    (lambda d: d["trains"][1]["start"].update(position=[-19.0, 3.0]), "trains[1].start.position", "overlaps"),
])
def test_bad_fields_are_named(small_doc, mutate, field, reason):
    doc = copy.deepcopy(small_doc)
    mutate(doc)
    expect_error(doc, field, reason)


def test_end_to_end_run_collision_free_by_independent_geometry(tmp_path):
    assert cli.main(["run", str(SMALL), "--out", str(tmp_path), "--plot", "--strict"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "converged"
    assert [t["status"] for t in summary["trains"]] == ["arrived", "arrived"]
    assert (tmp_path / "trajectory.png").stat().st_size > 10_000
    ms = scenario.load(SMALL)
    with np.load(tmp_path / "trajectory.npz") as z:
        t, X, L = z["t"], z["x"], z["lyapunov"]
    off = ms.state_offsets()
    # train vs train at every record: true rectangle distances, every body pair
    ra = ms.trains[0].robot.rectangles(X[:, off[0]: off[1]])
    rb = ms.trains[1].robot.rectangles(X[:, off[1]: off[2]])
    d = geometry.rectangle_rectangle_clearance_many(ra[:, :, None], rb[:, None, :]).reshape(len(t), -1).min(1)
    assert np.all(d > 0.0) and d.min() < 8.0  # apart, and they did pass close to each other
    # and each train vs the obstacles and walls
    for a in range(len(ms.trains)):
        train = ms.train_scenario(a)
        rbt = train.robot
        g = geometry.RobotGeometry.of(rbt.lengths, rbt.half_lengths, rbt.half_width)
        tc = geometry.trajectory_clearance(X[:, off[a]: off[a + 1]], g, train.ellipse_array(), train.line_array(),
                                           *train.workspace)
        assert tc.minimum > 0.0
    # the joint L never rises beyond round-off over the whole run (its L-dot identity at every record:
    # tests/test_runs.py; along trajectories against differences of L: tests/test_model_physics.py)
    opts = ms.integration
    assert np.all(np.diff(L) <= opts.l_rtol * np.abs(L[:-1]) + opts.l_atol)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["swap", "bays", "crossing_moving"])
def test_bundled_scenarios_converge_collision_free(name):
    ms = scenario.load(PROJECT / "scenarios" / "trains" / f"{name}.toml")
    result = runner.run(ms)
    row = verify.verify(ms, result.trajectory, result.summary)
    assert row["ok"], row
    assert row["min_train_train_clearance"] > 1.0
