"""The one scene model: what a loaded Scenario holds, read back against the file itself.

Parametrised over the four kinds of scene (one train or several, obstacles static or moving):
the runtime vectors hold each train's values where the kernels read them (``layout``, not the
loader's packing code), a train taken alone keeps every shared part, the one-train accessors
refuse a scene with several trains, and every change through ``with_changes`` is refused or
accepted exactly as the same change written into the file and run by the CLI.
"""

from __future__ import annotations

import copy
import importlib.util
import math
import re
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ntrailer_sym import cli, layout, scenario
from ntrailer_sym.layout import Shape

PROJECT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data"
KINDS = {  # one file of each kind of scene
    "one train": PROJECT / "scenarios" / "scenario1.toml",
    "one train, moving": DATA / "moving_small.toml",
    "several trains": DATA / "trains_small.toml",
    "several trains, moving": PROJECT / "scenarios" / "trains" / "crossing_moving.toml",
}
SCENE_FILES = sorted([*(PROJECT / "scenarios").glob("*.toml"), *(PROJECT / "scenarios" / "moving").glob("*.toml"),
                      *(PROJECT / "scenarios" / "trains").glob("*.toml"), DATA / "moving_small.toml",
                      DATA / "trains_small.toml", DATA / "sweep_tiny.toml", DATA / "tune_tiny_scene.toml"])

_spec = importlib.util.spec_from_file_location("make_corpus", Path(__file__).parent / "hostile" / "make_corpus.py")
corpus = importlib.util.module_from_spec(_spec)
sys.modules.setdefault("make_corpus", corpus)
_spec.loader.exec_module(corpus)


def train_tables(doc: dict) -> list[dict]:
    """Each train's own tables, straight from the document."""
    return doc["trains"] if "trains" in doc else [doc]


def expected_param_block(doc: dict, t: dict) -> dict[str, np.ndarray]:
    """What the kernels should read for one train, computed from the TOML values alone."""
    rb, lm = t["robot"], t["limits"]
    n = rb["trailers"]
    trailers = rb["trailer_lengths"] if isinstance(rb["trailer_lengths"], list) else [rb["trailer_lengths"]] * n
    lengths = np.array([rb["tractor_length"], *trailers], dtype=float)
    ell = [(*e["centre"], *e["semi_axes"]) for e in doc.get("ellipses", [])]
    lin = [(*s["from"], *s["to"]) for s in doc.get("lines", [])]
    return {
        "lengths": lengths,
        "half_length": (lengths + 2 * rb["clearance_length"]) / 2,
        "half_width": np.full(n + 1, (rb["width"] + 2 * rb["clearance_width"]) / 2),
        "target": np.array(t["target"]["position"], dtype=float),
        "limits": np.array([lm["v_max"], lm["v_max"] * math.tan(math.radians(lm["phi_max_deg"])) / rb["tractor_length"],
                            math.radians(lm["theta_max_deg"])]),
        "workspace": np.array([doc["workspace"]["eta1"], doc["workspace"]["eta2"]], dtype=float),
        "ellipses": np.array(ell, dtype=float).reshape(-1),
        "lines": np.array(lin, dtype=float).reshape(-1),
        "delta": np.array([t["convergence"]["delta1"], t["convergence"]["delta2"]], dtype=float),
    }


@pytest.mark.parametrize("path", SCENE_FILES, ids=lambda p: p.name)
def test_params_hold_each_trains_values_where_the_kernels_read_them(path):
    doc = tomllib.loads(path.read_text())
    sc = scenario.load(path)
    p, offsets = sc.params(), sc.param_offsets()
    trains = train_tables(doc)
    assert len(sc.trains) == len(trains) and len(offsets) == len(trains) + 1
    q, m = len(doc.get("ellipses", [])), len(doc.get("lines", []))
    for k, t in enumerate(trains):
        shape = Shape(t["robot"]["trailers"], q, m)
        block = p[offsets[k]: offsets[k + 1]]
        assert block.size == layout.param_size(shape)
        for name, want in expected_param_block(doc, t).items():
            f = layout.field(shape, name)
            np.testing.assert_allclose(block[f.offset: f.offset + f.size], want, rtol=1e-15, err_msg=name)
    if len(trains) == 1:
        assert p.size == offsets[-1]
    else:  # then rho, last
        assert p.size == offsets[-1] + 1 and p[-1] == doc.get("interaction", {}).get("weight", 0.01)


@pytest.mark.parametrize("kind", KINDS)
def test_initial_state_variant_and_offsets_follow_the_file(kind):
    doc = tomllib.loads(KINDS[kind].read_text())
    sc = scenario.load(KINDS[kind])
    trains = train_tables(doc)
    want = np.concatenate([[*t["start"]["position"], *np.radians(t["start"]["angles_deg"]), t["start"].get("v", 0.0),
                            t["start"].get("omega", 0.0)] for t in trains])
    np.testing.assert_allclose(sc.initial_state(), want, rtol=1e-15)
    ns = tuple(t["robot"]["trailers"] for t in trains)
    moving = any("motion" in o for o in [*doc.get("ellipses", []), *doc.get("lines", [])])
    assert sc.variant.trains == ns and sc.is_moving == moving and sc.variant.timed == moving
    assert (sc.variant.q, sc.variant.m) == (len(doc.get("ellipses", [])), len(doc.get("lines", [])))
    assert list(np.diff(sc.state_offsets())) == [n + 5 for n in ns] and sc.state_offsets()[-1] == want.size
    assert [t.name for t in sc.trains] == ([t.get("name", f"train {k + 1}") for k, t in enumerate(trains)]
                                           if "trains" in doc else [sc.name])
    mv = sc.motion_vector()  # a header (start, count, extrapolate) per obstacle after kappa, eps
    assert mv.size >= scenario.MOTION_HEADER + 3 * (sc.variant.q + sc.variant.m)
    assert mv[0] == sc.motion_control.kappa and mv[1] == sc.motion_control.eps


@pytest.mark.parametrize("kind", KINDS)
def test_a_train_alone_keeps_every_shared_part(kind):
    sc = scenario.load(KINDS[kind])
    offsets = sc.param_offsets()
    for k, train in enumerate(sc.trains):
        alone = sc.train_scenario(k)
        assert alone.trains == (train,) or alone is sc
        assert alone.name == train.name and alone.source == sc.source and alone.mdt == sc.mdt
        assert (alone.workspace, alone.ellipses, alone.lines, alone.motions, alone.motion_control, alone.integration,
                alone.escape) == (sc.workspace, sc.ellipses, sc.lines, sc.motions, sc.motion_control, sc.integration,
                                  sc.escape)
        assert np.array_equal(alone.params(), sc.params()[offsets[k]: offsets[k + 1]])
        assert alone.shape == Shape(train.robot.trailers, len(sc.ellipses), len(sc.lines))
        # its document is a valid one-train file of the same train
        again = scenario.parse(tomllib.loads(corpus.dumps(_plain(alone.document))), "alone.toml")
        assert len(again.trains) == 1 and np.array_equal(again.params(), alone.params())


def _plain(node):  # noqa: ANN001, ANN202
    from collections.abc import Mapping

    if isinstance(node, Mapping):
        return {k: _plain(v) for k, v in node.items()}
    if isinstance(node, tuple):
        return [_plain(v) for v in node]
    return node


ONE_TRAIN_ACCESSORS = ("robot", "start_position", "start_angles", "start_velocity", "start_omega", "target",
                       "target_radius", "limits", "control", "omega_max", "shape")


@pytest.mark.parametrize("kind", KINDS)
def test_one_train_accessors_answer_for_one_train_and_refuse_several(kind):
    sc = scenario.load(KINDS[kind])
    if len(sc.trains) == 1:
        train = sc.trains[0]
        for name in ONE_TRAIN_ACCESSORS[:-2]:
            assert getattr(sc, name) is getattr(train, name), name
        assert sc.omega_max == train.omega_max and sc.shape.n == train.robot.trailers
        return
    for name in ONE_TRAIN_ACCESSORS:
        with pytest.raises(ValueError, match=re.escape(sc.name)):
            getattr(sc, name)


# ----------------------------------------------------------------------------- with_changes
def _set(doc: dict, path: tuple, value) -> None:  # noqa: ANN001
    node = doc
    for step in path[:-1]:
        node = node[step]
    node[path[-1]] = value


CHANGES = [  # (kind, with_changes key, the same place in the document, value)
    ("one train", "start.position", ("start", "position"), [0.0, 20.0]),  # the README recipe's start
    ("one train", "convergence.delta1", ("convergence", "delta1"), 0.0),
    ("one train", "limits.theta_max_deg", ("limits", "theta_max_deg"), 180.0),
    ("one train", "ellipses[0].centre", ("ellipses", 0, "centre"), [-32.0, 50.0]),
    ("one train, moving", "ellipses[0].motion.waypoints", ("ellipses", 0, "motion", "waypoints"), [[0.0, 1.0, 1.0]]),
    ("several trains", "trains[1].start.position", ("trains", 1, "start", "position"), [-19.0, 3.0]),
    ("several trains", "trains[0].robot.width", ("trains", 0, "robot", "width"), -1.0),
    ("several trains, moving", "ellipses[0].motion", ("ellipses", 0, "motion"), {"velocity": [1e308, 0.0]}),
    ("several trains, moving", "trains[1].target.position", ("trains", 1, "target", "position"), [5.0, -23.0]),
]


@pytest.mark.parametrize("kind, key, path, value", CHANGES, ids=[c[1] for c in CHANGES])
def test_a_refused_change_reads_as_the_cli_reads_the_same_file(kind, key, path, value, tmp_path, capsys):
    file = tmp_path / "scene.toml"
    file.write_bytes(KINDS[kind].read_bytes())
    sc = scenario.load(file)
    with pytest.raises(scenario.ScenarioError) as info:
        sc.with_changes({key: value})
    doc = tomllib.loads(file.read_text())
    _set(doc, path, value)
    file.write_text(corpus.dumps(doc))
    capsys.readouterr()
    assert cli.main(["run", str(file), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err.strip() == f"ntrailer: error: {info.value}"
    assert not (tmp_path / "out").exists()


def test_the_readme_recipe_start_is_refused_naming_the_ellipse():
    """Issue 22: ``replace(sc, start_position=(0, 20))`` reached the runner; with_changes refuses it."""
    sc = scenario.load(KINDS["one train"])
    with pytest.raises(scenario.ScenarioError, match=r"start\.position: tractor \(with clearances\) overlaps ellipses"):
        sc.with_changes({"start.position": (0.0, 20.0)})


@pytest.mark.parametrize("kind, changes", [
    ("one train", {"convergence.delta1": np.float64(10.0), "start.position": (-30.0, 45.0)}),
    ("one train, moving", {"ellipses[0].motion": {"velocity": [0.5, 0.0]}, "moving.eps": 0.25}),
    ("several trains", {"trains[1].target.position": np.array([-24.0, -3.0]), "interaction.weight": 0.2}),
    ("several trains, moving", {"trains[0].convergence.delta2": 5, "escape.enabled": False}),
])
def test_an_accepted_change_equals_the_file_with_that_change(kind, changes):
    sc = scenario.load(KINDS[kind])
    changed = sc.with_changes(changes)
    doc = tomllib.loads(KINDS[kind].read_text())
    for key, value in changes.items():
        path = [int(p) if p.isdigit() else p for p in re.split(r"\.|\[|\]\.?", key) if p]
        node = doc
        for step in path[:-1]:
            node = node.setdefault(step, {}) if isinstance(node, dict) else node[step]
        node[path[-1]] = np.asarray(value).tolist() if not isinstance(value, dict) else value
    direct = scenario.parse(doc, str(KINDS[kind]))
    assert np.array_equal(changed.params(), direct.params())
    assert np.array_equal(changed.initial_state(), direct.initial_state())
    assert (changed.motions, changed.motion_control, changed.escape) == (direct.motions, direct.motion_control,
                                                                         direct.escape)
    assert np.array_equal(sc.params(), scenario.load(KINDS[kind]).params())  # the original is unchanged


@pytest.mark.parametrize("kind, key, reason", [
    ("one train", "start..position", "not a field path"),
    ("one train", "ellipses[99].centre", "no entry [99]"),
    ("one train", "start.positon", 'unknown key (did you mean "position"?)'),
    ("one train", "robot.width.inner", "not a table"),
    ("several trains", "start.position", "name the train, e.g. trains[0].start.position"),
    ("several trains", "trains[2].start.position", "no entry [2]"),
])
def test_a_change_to_no_field_is_one_line(kind, key, reason):
    sc = scenario.load(KINDS[kind])
    with pytest.raises(scenario.ScenarioError) as info:
        sc.with_changes({key: [1.0, 2.0]})
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{sc.source}: ") and reason in msg, msg


def test_a_command_line_override_survives_later_changes():
    sc = scenario.load(KINDS["one train"])
    short = scenario.override_integration(sc, {"t_final": "--t-final"}, t_final=5.0)
    assert short.integration.t_final == 5.0
    assert short.with_changes({"convergence.delta1": 10.0}).integration.t_final == 5.0
    with pytest.raises(scenario.ScenarioError, match=r"--t-final \(integration\.t_final\)"):
        scenario.override_integration(sc, {"t_final": "--t-final"}, t_final=-1.0)


def test_a_scene_not_built_by_the_loader_cannot_be_changed():
    sc = scenario.load(KINDS["one train"])
    import dataclasses

    bare = dataclasses.replace(sc, document={})
    with pytest.raises(scenario.ScenarioError, match="not built by the loader"):
        bare.with_changes({"convergence.delta1": 1.0})


def test_the_document_is_immutable_and_detached_from_the_input():
    doc = tomllib.loads(KINDS["several trains"].read_text())
    sc = scenario.parse(copy.deepcopy(doc), "x.toml")
    with pytest.raises(TypeError):
        sc.document["name"] = "other"  # type: ignore[index]
    with pytest.raises(TypeError):
        sc.document["trains"][0]["robot"]["trailers"] = 3  # type: ignore[index]
    source = copy.deepcopy(doc)
    sc2 = scenario.parse(source, "x.toml")
    source["trains"][0]["start"]["position"] = [0.0, 0.0]
    assert sc2.document["trains"][0]["start"]["position"] == tuple(doc["trains"][0]["start"]["position"])


def test_the_format_page_example_runs():
    """docs/scenario_format.md's Python example, as written."""
    text = (PROJECT / "docs" / "scenario_format.md").read_text()
    (code,) = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    import os

    cwd = os.getcwd()
    try:
        os.chdir(PROJECT)
        namespace: dict = {}
        exec(compile(code, "scenario_format.md", "exec"), namespace)  # noqa: S102
    finally:
        os.chdir(cwd)
    assert namespace["moved"].control.delta1 == 10.0
    assert namespace["closer"].trains[1].target == (-40.0, -4.0)
