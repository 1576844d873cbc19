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
