"""Scenario files: every kind of bad input gives one line naming file, field and reason."""

from __future__ import annotations

import copy
import math
import tomllib

import numpy as np
import pytest

from ntrailer_sym import layout, scenario
from ntrailer_sym.kernels import PROJECT_ROOT

BASE_PATH = PROJECT_ROOT / "scenarios" / "scenario1.toml"


@pytest.fixture()
def base() -> dict:
    return tomllib.loads(BASE_PATH.read_text())


def parse(doc: dict) -> scenario.Scenario:
    return scenario.parse(doc, "case.toml")


def expect_error(doc: dict, field: str, reason: str) -> str:
    with pytest.raises(scenario.ScenarioError) as info:
        parse(doc)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("case.toml: "), msg
    assert field in msg and reason in msg, msg
    return msg


def test_bundled_scenarios_load_and_pack():
    for path in sorted((PROJECT_ROOT / "scenarios").glob("*.toml")):
        sc = scenario.load(path)
        p = sc.params()
        assert p.shape == (layout.param_size(sc.shape),)
        assert np.all(np.isfinite(p))
        assert sc.initial_state().shape == (sc.shape.state_size,)


def test_table1_values_are_packed_where_the_kernels_read_them(base):
    sc = parse(base)
    p = sc.params()
    f = lambda name: p[layout.field(sc.shape, name).offset:][: layout.field(sc.shape, name).size]  # noqa: E731
    np.testing.assert_allclose(f("lengths"), [5, 4, 4, 4, 4])
    np.testing.assert_allclose(f("half_length"), [(5 + 0.6) / 2] + [(4 + 0.6) / 2] * 4)
    np.testing.assert_allclose(f("half_width"), (3 + 0.4) / 2)
    np.testing.assert_allclose(f("limits"), [5, 5 * math.tan(7 * math.pi / 18) / 5, 8 * math.pi / 18])
    np.testing.assert_allclose(f("alpha"), 0.01)
    np.testing.assert_allclose(f("chi"), 0.1)
    np.testing.assert_allclose(f("delta"), [base["convergence"]["delta1"], base["convergence"]["delta2"]])


@pytest.mark.parametrize("mutate, field, reason", [
    (lambda d: d.update(colour="red"), "colour", "unknown key"),
    (lambda d: d["robot"].update(wheels=4), "robot.wheels", "unknown key"),
    (lambda d: d.pop("target"), "target", "missing"),
    (lambda d: d["robot"].pop("width"), "robot.width", "missing key"),
    (lambda d: d["robot"].update(width="wide"), "robot.width", "must be a number"),
    (lambda d: d["robot"].update(width=0.0), "robot.width", "must be positive"),
    (lambda d: d["robot"].update(trailers=2.5), "robot.trailers", "must be an integer"),
    (lambda d: d["robot"].update(trailer_lengths=[4.0, 4.0]), "robot.trailer_lengths", "must have 4 entries"),
    (lambda d: d["start"].update(angles_deg=[0.0, 0.0]), "start.angles_deg", "must have 5 entries"),
    (lambda d: d["ellipses"][0].update(semi_axes=[3.0, -1.0]), "ellipses[0].semi_axes[1]", "must be positive"),
    (lambda d: d["lines"][1].update(to=[-10.0, -20.0]), "lines[1]", "zero length"),
    (lambda d: d["control"].update(alpha=[0.01, 0.01]), "control.alpha", "shape (6,)"),
    (lambda d: d["control"].update(xi=-1.0), "control.xi", "must be positive"),
    (lambda d: d["integration"].update(dt=0.0), "integration.dt", "must be positive"),
    (lambda d: d["integration"].update(method="rk45"), "integration.method", "must be one of"),
    (lambda d: d.update(mdt="fuzzy"), "mdt", "must be one of"),
    (lambda d: d["limits"].update(phi_max_deg=95.0), "limits.phi_max_deg", "below 90"),
])
def test_bad_fields_are_named(base, mutate, field, reason):
    doc = copy.deepcopy(base)
    mutate(doc)
    expect_error(doc, field, reason)


def test_start_overlapping_an_ellipse_is_refused(base):
    base["ellipses"][0]["centre"] = [-32.0, 50.0]  # on top of the tractor
    msg = expect_error(base, "start.position", "overlaps ellipses[0]")
    assert "tractor" in msg


def test_start_touching_a_line_is_refused(base):
    base["lines"][0]["from"] = [-60.0, 50.0]
    base["lines"][0]["to"] = [-40.0, 50.0]  # runs through the last trailers
    expect_error(base, "start.position", "touches lines[0]")


def test_start_outside_the_workspace_is_refused(base):
    base["workspace"]["eta1"] = 40.0  # the train reaches x ~ -52
    base["target"]["position"] = [30.0, -50.0]  # keep the target inside
    expect_error(base, "start.position", "outside the workspace")


def test_start_hitch_at_theta_max_is_refused(base):
    base["start"]["angles_deg"] = [0.0, 0.0, 80.0, 80.0, 80.0]
    expect_error(base, "start.angles_deg[2]", "theta_max")


def test_start_speed_at_v_max_is_refused(base):
    base["start"]["v"] = 5.0
    expect_error(base, "start.v", "below v_max")


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(scenario.ScenarioError, match="cannot read"):
        scenario.load(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\ntrailers = 1\n")
    with pytest.raises(scenario.ScenarioError, match="bad.toml: not valid TOML"):
        scenario.load(bad)


def test_files_are_data_not_code(tmp_path, monkeypatch):
    """TOML is parsed as data: a string that looks like code stays a (rejected) string."""
    doc = tomllib.loads(BASE_PATH.read_text())
    doc["robot"]["width"] = "__import__('os').system('touch pwned')"
    monkeypatch.chdir(tmp_path)  # where `touch pwned` would write, had the string been run
    expect_error(doc, "robot.width", "must be a number")
    assert not (tmp_path / "pwned").exists()


# ----------------------------------------------------------------------------- every kind of file
DATA = PROJECT_ROOT / "tests" / "data"
KIND_FILES = {"one train": BASE_PATH, "one train, moving": DATA / "moving_small.toml",
              "several trains": DATA / "trains_small.toml",
              "several trains, moving": PROJECT_ROOT / "scenarios" / "trains" / "crossing_moving.toml"}


def _doc(kind: str) -> dict:
    return tomllib.loads(KIND_FILES[kind].read_text())


def _rename(path: tuple, new: str):  # noqa: ANN202
    """A mutation renaming the key at ``path`` (a typo), keeping its value."""
    def apply(doc: dict) -> None:
        node = doc
        for step in path[:-1]:
            node = node[step]
        node[new] = node.pop(path[-1])
    return apply


TYPOS = [  # (kind, key renamed, typo, field in the error, the suggestion)
    ("one train", ("convergence",), "convergance", "convergance", "convergence"),
    ("one train", ("convergence", "delta1"), "detla1", "convergence.detla1", "delta1"),
    ("one train", ("robot", "trailers"), "trailer", "robot.trailer", "trailers"),
    ("one train", ("integration", "t_final"), "t_finale", "integration.t_finale", "t_final"),
    ("one train", ("ellipses", 0, "semi_axes"), "semiaxes", "ellipses[0].semiaxes", "semi_axes"),
    ("one train", ("lines", 1, "from"), "form", "lines[1].form", "from"),
    ("one train, moving", ("moving", "compensation"), "compensaton", "moving.compensaton", "compensation"),
    ("one train, moving", ("ellipses", 0, "motion", "velocity"), "velocty", "ellipses[0].motion.velocty", "velocity"),
    ("several trains", ("trains", 1, "convergence", "delta1"), "detla1", "trains[1].convergence.detla1", "delta1"),
    ("several trains", ("trains", 0, "robot"), "robbot", "trains[0].robbot", "robot"),
    ("several trains", ("interaction", "weight"), "wieght", "interaction.wieght", "weight"),
    ("several trains", ("interaction",), "intraction", "intraction", "interaction"),
    ("several trains, moving", ("ellipses", 0, "motion", "waypoints"), "waypoint", "ellipses[0].motion.waypoint",
     "waypoints"),
    ("several trains, moving", ("trains", 0, "limits", "theta_max_deg"), "theta_max", "trains[0].limits.theta_max",
     "theta_max_deg"),
]


@pytest.mark.parametrize("kind, path, typo, field, nearest", TYPOS, ids=[t[3] for t in TYPOS])
def test_a_mistyped_key_names_the_nearest_valid_one(kind, path, typo, field, nearest):
    doc = _doc(kind)
    _rename(path, typo)(doc)
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    assert str(info.value) == f'case.toml: {field}: unknown key (did you mean "{nearest}"?)'


@pytest.mark.parametrize("kind", KIND_FILES)
def test_a_key_like_no_valid_one_is_just_unknown(kind):
    doc = _doc(kind)
    doc["workspace"]["colour"] = "red"
    doc["escape"] = {"enabeld": False}
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(copy.deepcopy(doc), "case.toml")
    assert str(info.value) == "case.toml: workspace.colour: unknown key"
    del doc["workspace"]["colour"]
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    assert str(info.value) == 'case.toml: escape.enabeld: unknown key (did you mean "enabled"?)'


def _limits(doc: dict) -> dict:
    return doc["trains"][0]["limits"] if "trains" in doc else doc["limits"]


@pytest.mark.parametrize("kind", KIND_FILES)
@pytest.mark.parametrize("theta", [180.0, 180.5, 360.0])
def test_a_hitch_bound_of_180_deg_or_more_is_refused_with_its_reason(kind, theta):
    doc = _doc(kind)
    _limits(doc)["theta_max_deg"] = theta
    field = "trains[0].limits.theta_max_deg" if "trains" in doc else "limits.theta_max_deg"
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    assert str(info.value).startswith(f"case.toml: {field}: must be below 180 degrees, got {theta:g}: ")
    assert "folded back onto the body ahead" in str(info.value)


@pytest.mark.parametrize("kind", KIND_FILES)
@pytest.mark.parametrize("theta", [89.0, 90.0, 135.0, 179.9])
def test_a_hitch_bound_below_180_deg_is_accepted(kind, theta):
    doc = _doc(kind)
    _limits(doc)["theta_max_deg"] = theta
    sc = scenario.parse(doc, "case.toml")
    assert sc.trains[0].limits.theta_max == pytest.approx(math.radians(theta))


def test_what_a_hitch_bound_above_90_deg_allows():
    """docs/scenario_format.md: bare bodies meeting at the hitch (Table 1: l = 4, b = 3) overlap
    only within b/2 of the hitch up to a 90 deg bend; beyond, the trailer folds onto the body ahead
    (its whole length by 150 deg). Measured with shapely, the figures of the page's table."""
    from shapely.geometry import Polygon

    from ntrailer_sym import geometry

    def overlap(bend_deg: float) -> tuple[float, float]:
        x = np.array([0.0, 0.0, 0.0, math.radians(bend_deg), 0.0, 0.0])
        tractor, trailer = geometry.body_rectangles(x, [4.0, 4.0], [2.0, 2.0], 1.5)
        inter = Polygon(tractor).intersection(Polygon(trailer))
        ahead = max(p[0] for p in inter.exterior.coords) + 2.0  # the hitch is at x = -2
        return 100 * inter.area / 12.0, ahead

    table = {30: (5.0, 0.75), 60: (10.8, 1.30), 90: (18.7, 1.50), 120: (32.5, 2.60), 150: (63.4, 4.00),
             179: (98.5, 4.00)}
    for bend, (percent, ahead) in table.items():
        got = overlap(bend)
        assert got[0] == pytest.approx(percent, abs=0.05) and got[1] == pytest.approx(ahead, abs=0.005), bend
    assert all(overlap(b)[1] <= 1.5 + 1e-9 for b in range(1, 91))  # within b/2 of the hitch
    assert all(overlap(b)[1] > 1.5 for b in range(91, 180))  # onto the body ahead


def test_tables_belong_to_their_kind_of_file():
    trains = _doc("several trains")
    trains["robot"] = trains["trains"][0]["robot"]
    with pytest.raises(scenario.ScenarioError, match=r"^case\.toml: robot: unknown key at the top of a file with "
                                                     r"\[\[trains\]\]: each train has its own \[trains\.robot\]$"):
        scenario.parse(trains, "case.toml")
    one = _doc("one train")
    one["interaction"] = {"weight": 0.1}
    with pytest.raises(scenario.ScenarioError, match=r"^case\.toml: interaction: unknown key: \[interaction\] "):
        scenario.parse(one, "case.toml")


@pytest.mark.parametrize("mutate, field, reason", [
    (lambda d: d.update(trains=[d["trains"][0]] * 9), "trains", "at most 8 trains"),
    (lambda d: d.update(trains={"robot": 1}), "trains", "non-empty array of tables"),
    (lambda d: d["trains"].append(3), "trains[2]", "must be a table"),
    (lambda d: d["trains"][1].pop("convergence"), "trains[1].convergence", "missing table"),
    (lambda d: d["trains"][0].update(name=5), "trains[0].name", "must be a string"),
    (lambda d: d.pop("integration"), "integration", "missing table"),
    (lambda d: d["interaction"].update(weight=True), "interaction.weight", "must be a number"),
    (lambda d: d.update(interaction=[1]), "interaction", "must be a table"),
    (lambda d: d["trains"][1]["target"].update(position=[0.0, 15.0]), "trains[1].target.position", "unreachable"),
    (lambda d: d["trains"][0]["start"].update(v=7.0), "trains[0].start.v", "below v_max"),
])
def test_bad_fields_of_several_trains_are_named(mutate, field, reason):
    doc = _doc("several trains")
    mutate(doc)
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"case.toml: {field}: ") and reason in msg, msg


@pytest.mark.parametrize("kind", KIND_FILES)
def test_every_kind_of_file_loads_through_the_one_loader(kind):
    sc = scenario.load(KIND_FILES[kind])
    assert len(sc.trains) == (len(_doc(kind)["trains"]) if "trains" in _doc(kind) else 1)
    assert sc.is_moving == kind.endswith("moving")


def test_a_target_where_a_waypoint_obstacle_comes_to_rest_is_refused():
    doc = _doc("one train, moving")
    doc["ellipses"][0]["motion"] = {"waypoints": [[5.0, *doc["target"]["position"]]]}  # parks on the target
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    assert "target.position: unreachable" in str(info.value) and "overlaps ellipses[0]" in str(info.value)
    assert "once the obstacles moving along waypoints have stopped (t >= 25 s)" in str(info.value)  # segment: last
    doc["ellipses"][0]["motion"] = {"velocity": [0.0, 1.0]}  # passes over the target and moves on: accepted
    doc["ellipses"][0]["centre"] = [doc["target"]["position"][0], doc["target"]["position"][1] - 20.0]
    scenario.parse(doc, "case.toml", check=False)


@pytest.mark.parametrize("offset, refused", [(0.0, True), (1.0, True), (3.3, True), (3.5, False), (9.0, False)])
def test_targets_two_tractors_cannot_both_stand_on_are_refused(offset, refused):
    """Each tractor's rectangle (with clearances, 5.6 x 3.4 here) holds a disk of radius 1.7 at its
    centre at every heading, so targets closer than 3.4 can never hold both; 3.5 apart, side by
    side and parallel, they can."""
    doc = _doc("several trains")
    doc["trains"][1]["target"]["position"] = [25.0, 3.0 + offset]  # trains[0] aims at (25, 3)
    if not refused:
        scenario.parse(doc, "case.toml")
        return
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "case.toml")
    assert str(info.value).startswith("case.toml: trains[1].target.position: unreachable together with the target "
                                      "of trains[0]: ")
