"""A start the integrator cannot leave is refused naming the real cause; the record buffer
grows with the run (no t_final / dt preallocation; bit-identical records in chunks: test_runs.py)."""

from __future__ import annotations

import copy
import tomllib
import tracemalloc

import pytest

from ntrailer_sym import cli, runner, scenario
from ntrailer_sym.kernels import PROJECT_ROOT

SCENARIO1 = PROJECT_ROOT / "scenarios" / "scenario1.toml"
BASE = tomllib.loads(SCENARIO1.read_text())
# Scenario 1's tractor: centre (-30, 50), heading 0, half length (5 + 0.6) / 2, half width (3 + 0.4) / 2
FRONT, SIDE = -30.0 + 2.8, 50.0 + 1.7


def near(kind: str, gap: float) -> dict:
    doc = copy.deepcopy(BASE)
    if kind == "ellipse":
        doc["ellipses"][0]["centre"] = [FRONT + gap + 3.1, 50.0]  # semi-axes (3.1, 2.1)
    elif kind == "line":
        doc["lines"][0]["from"], doc["lines"][0]["to"] = [FRONT + gap, 40.0], [FRONT + gap, 60.0]
    else:
        doc["workspace"]["eta2"] = SIDE + gap
    return doc


@pytest.fixture(scope="module")
def mod():
    return runner.kernels_for(scenario.load(SCENARIO1), quiet=True)


@pytest.mark.parametrize("kind, cause", [("ellipse", "ellipses[0]"), ("line", "lines[0]"),
                                         ("wall", "workspace walls")])
def test_a_start_1e_6_from_an_obstacle_is_refused_naming_it(mod, kind, cause):
    sc = scenario.parse(near(kind, 1e-6), "near.toml")  # geometrically clear: the loader accepts it
    # without the check the run ends at t = 0 blaming a speed or turn-rate limit (S1 / S2)
    traj = runner.run(sc, module=mod).trajectory
    assert traj.outcome == "left-domain" and traj.steps_accepted == 0
    assert "S1" in traj.failure or "S2" in traj.failure
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.check_first_step(sc, mod)
    msg = str(info.value)
    assert msg.startswith("near.toml: start.position: the run cannot leave the start") and cause in msg, msg
    assert "tractor" in msg and "\n" not in msg


def test_a_start_well_clear_passes_the_first_step_check(mod):
    scenario.check_first_step(scenario.load(SCENARIO1), mod)
    scenario.check_first_step(scenario.parse(near("ellipse", 0.5), "ok.toml"), mod)


def test_the_cli_refuses_such_a_start_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "near.toml"
    path.write_text(SCENARIO1.read_text().replace("centre = [0.0, -50.0]", f"centre = [{FRONT + 1e-6 + 3.1!r}, 50.0]"))
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"ntrailer: error: {path}: start.position: ") and \
        "ellipses[0]" in lines[0], lines
    assert not out.exists()


def _short(doc: dict, **integration) -> scenario.Scenario:
    doc = copy.deepcopy(doc)
    doc["integration"].update(integration)
    doc["escape"] = {"enabled": False}  # one integration: its chunks, not a route's legs
    return scenario.parse(doc, "short.toml")


def test_a_long_t_final_does_not_preallocate(mod):
    """t_final = 1e7 s at dt = 0.01 (1e9 nominal steps) with a 1,000-step budget: memory is
    what the run writes, not t_final / dt rows (the old buffer would be 745 GiB at 1e9 s)."""
    sc = _short(BASE, t_final=1e7, record_every=1000, max_steps=1000)
    tracemalloc.start()
    traj = runner.run(sc, module=mod).trajectory
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert traj.outcome == "timeout" and traj.steps_accepted + traj.steps_rejected == 1000
    assert peak < 64 << 20, peak  # 64 MiB; the chunk is at most FIRST_CHUNK_RECORDS rows
    with pytest.raises(scenario.ScenarioError, match="integration.t_final: must be at most 1e"):
        _short(BASE, t_final=1e9)
