"""Lockstep batches (ntrailer_sym.batch): every run's result equals its one-at-a-time result.

The reference is the one-run path (``integrate``, ``worker.result_row``), which does not go
through the batched kernels.  The Scenario 1 shape (n=4, q=8, m=4) is the one other tests compile.
"""

from __future__ import annotations

import copy
import csv
import textwrap
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ntrailer_sym import batch, geometry, kernels, metrics, scenario, sweep
from ntrailer_sym.escape.drive import with_target
from ntrailer_sym.integrate import IntegrationOptions, integrate
from ntrailer_sym.variant import Variant

ROOT = Path(__file__).resolve().parent.parent
S1 = tomllib.loads((ROOT / "scenarios" / "scenario1.toml").read_text())
DATA = Path(__file__).parent / "data"


def scene(changes: dict | None = None) -> scenario.Scenario:
    """Scenario 1 with (table, key) -> value changes."""
    doc = copy.deepcopy(S1)
    for (table, key), value in (changes or {}).items():
        doc[table][key] = value
    return scenario.parse(doc, "s1.toml")


def mixed_scenes() -> list[scenario.Scenario]:
    """Converged, left-domain (delta1 = 10: the tractor reaches the target at v_max), stalled (the
    7 x 4 ellipse across the route), timeout (delta1 = 300: too slow for the horizon), and a start
    that is no admissible state (left-domain at t = 0)."""
    gains = [(30.0, 10.0), (10.0, 10.0), (300.0, 10.0), (20.0, 10.0), (5.0, 10.0), (60.0, 5.0), (8.0, 20.0),
             (15.0, 30.0), (10.0, 2.0), (30.0, 2.0)]
    out = [scene({("convergence", "delta1"): d1, ("convergence", "delta2"): d2}) for d1, d2 in gains]
    doc = copy.deepcopy(S1)
    doc["ellipses"][2]["semi_axes"] = [7.0, 4.0]
    out.append(scenario.parse(doc, "trap.toml"))
    return out


def assert_same(one, lock) -> None:
    """Bit for bit: a lane does the one run's operations in the same order, in strict IEEE
    arithmetic (no fastmath), so every figure is equal, a run ending on round-off-sized L rises
    below dt_min included."""
    assert (lock.outcome, lock.steps_accepted, lock.steps_rejected, lock.failure) == \
        (one.outcome, one.steps_accepted, one.steps_rejected, one.failure)
    assert lock.t_end == one.t_end
    for name in ("t", "x", "lyapunov", "lyapunov_dot", "min_barrier", "step"):
        np.testing.assert_array_equal(getattr(lock, name), getattr(one, name), err_msg=name)


@pytest.mark.parametrize("coordinates", ["accurate", pytest.param("direct", marks=pytest.mark.slow)])
def test_batched_runs_equal_one_at_a_time_runs(coordinates, monkeypatch):
    """Mixed outcomes, more runs than lanes (lanes are refilled), small record buffers (a lane's
    buffer fills and is emptied mid-run): each run as integrate gives it alone."""
    monkeypatch.setattr(batch, "CHUNK_RECORDS", 97)
    module = kernels.load(Variant.single(4, 8, 4))
    scenes = mixed_scenes()
    options = replace(scenes[0].integration, t_final=150.0, record_every=10, coordinates=coordinates)
    runs = [batch.BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius) for sc in scenes]
    bad = scenes[0].initial_state().copy()
    bad[-2] = 2 * scenes[0].limits.v_max  # |v| > v_max: S1 < 0 at the start
    runs.append(batch.BatchRun(bad, scenes[0].params(), tuple(scenes[0].target), scenes[0].target_radius))
    assert len(runs) > module.BATCH_LANES
    lockstep = batch.integrate_batch(module, runs, options)
    singles = [integrate(module, r.x0, r.params, target=r.target, target_radius=r.target_radius, options=options)
               for r in runs]
    outcomes = {t.outcome for t in singles}
    assert outcomes == {"converged", "left-domain", "stalled", "timeout"}, outcomes
    assert singles[-1].outcome == "left-domain" and singles[-1].t_end == 0.0
    for one, lock in zip(singles, lockstep):
        assert_same(one, lock)


def test_batch_clearances_are_each_run_s_own():
    """A batch's planner clearances (smallest, mean), its runs of one geometry evaluated together
    and the trap scene (another ellipse) apart, equal each run's own summary metrics bit for bit,
    and the smallest equals geometry's full table (independent of the pruning)."""
    module = kernels.load(Variant.single(4, 8, 4))
    scenes = mixed_scenes()
    options = replace(scenes[0].integration, t_final=40.0, record_every=7)
    runs = [batch.BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius) for sc in scenes]
    trajectories = batch.integrate_batch(module, runs, options)
    together = metrics.batch_clearances(list(zip(scenes, trajectories)))
    for sc, traj, found in zip(scenes, trajectories, together):
        alone = metrics.run_metrics(sc, traj, planning_time=0.0, simulation_time=0.0)
        assert found == (alone["clearance_min"], alone["clearance_mean"])
        rb = sc.robot
        robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
        full = geometry.trajectory_clearance(traj.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace)
        assert found[0] == pytest.approx(full.minimum, abs=1e-9)


def test_arrive_without_stopping_and_step_limit_per_lane():
    """A route leg's rule (converged on reaching the radius, moving or not) and max_steps, per run."""
    module = kernels.load(Variant.single(4, 8, 4))
    sc = scene()
    options = IntegrationOptions(dt=0.01, t_final=60.0, record_every=25, max_steps=4000)
    leg = with_target(sc, sc.params(), (-25.0, 48.0))  # a route leg's sub-target, in L
    runs = [batch.BatchRun(sc.initial_state(), p, target, radius, arrive)
            for p, target, radius, arrive in [(leg, (-25.0, 48.0), 2.0, True), (leg, (-25.0, 48.0), 2.0, False),
                                              (sc.params(), tuple(sc.target), 1.0, False)]]
    lockstep = batch.integrate_batch(module, runs, options)
    singles = [integrate(module, r.x0, r.params, target=r.target, target_radius=r.target_radius, options=options,
                         arrive_without_stopping=r.arrive_without_stopping) for r in runs]
    assert singles[0].outcome == "converged" and singles[1].outcome == "timeout"
    assert singles[1].steps_accepted + singles[1].steps_rejected == 4000
    for one, lock in zip(singles, lockstep):
        assert_same(one, lock)


def test_shapes_without_batched_kernels_say_so():
    assert not batch.batchable(Variant((2, 2), 1, 0)) and not batch.batchable(Variant.single(4, 2, 0, timed=True))
    assert "one at a time" in batch.why_not_batched(Variant((2, 2), 1, 0))
    for name in ("trains_small.toml", "moving_small.toml"):  # the sweeps run these one at a time
        assert batch.batch_key(scenario.load(DATA / name)) is None
    assert batch.batch_key(scene()) == (Variant.single(4, 8, 4), scene().integration)


def test_prepared_run_is_used_only_for_its_own_inputs():
    sc = scene()
    options = sc.integration
    run = batch.BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius)
    ahead = batch.PreparedRun(run, options, trajectory=None)  # type: ignore[arg-type]
    assert ahead.matches(sc.initial_state(), sc.params(), sc.target, sc.target_radius, options)
    other = sc.params().copy()
    other[0] += 1e-12
    assert not ahead.matches(sc.initial_state(), other, sc.target, sc.target_radius, options)
    assert not ahead.matches(sc.initial_state(), sc.params(), (0.0, 0.0), sc.target_radius, options)
    assert not ahead.matches(sc.initial_state(), sc.params(), sc.target, sc.target_radius, options, True)
    assert not ahead.matches(sc.initial_state(), sc.params(), sc.target, sc.target_radius,
                             replace(options, t_final=options.t_final / 2))


def _rows(path: Path) -> dict[str, dict]:
    with open(path, newline="") as f:
        return {r["run_id"]: r for r in csv.DictReader(f)}


TIMING = {"wall_time", "integrate_time", "planning_time", "simulation_time", "total_time"}


@pytest.mark.slow  # ~40 s where the tiny shape's kernels are not compiled yet
def test_sweep_table_is_the_same_with_and_without_batches(tmp_path, monkeypatch):
    """The tiny sweep (converged, timeout and error rows; the escape strategy on every run) run
    serially with batches and one run at a time: every row identical but for timings."""
    batched: list[int] = []
    real = batch.integrate_batch

    def counted(module, runs, options, *rest):
        out = real(module, runs, options, *rest)
        batched.append(len(out))
        return out

    monkeypatch.setattr(batch, "integrate_batch", counted)
    spec = tmp_path / "spec.toml"
    spec.write_text(f'base = "{DATA / "sweep_tiny.toml"}"\n' + textwrap.dedent("""
        [overrides]
        "integration.t_final" = 30.0
        [[axes]]
        field = "convergence.delta1"
        values = [0.3, 1.0, 5.0, 10.0, 40.0]
        [[axes]]
        field = "start.position[1]"
        values = [0.0, -2.0, -8.0]
    """))
    lock = _rows(sweep.run_sweep(spec, tmp_path / "lock", executor="serial", progress=False))
    count = sum(batched)
    one = _rows(sweep.run_sweep(spec, tmp_path / "one", executor="serial", progress=False, batched=False))
    assert sum(batched) == count
    assert lock.keys() == one.keys() and len(lock) == 15
    assert {r["outcome"] for r in one.values()} >= {"converged", "error"}
    for run_id, row in one.items():
        assert {k: v for k, v in lock[run_id].items() if k not in TIMING} == \
            {k: v for k, v in row.items() if k not in TIMING}, run_id
    assert sum(n for n in batched if n > 1) == 10  # every valid run's direct run (and a one-run warm-up)
    assert '"batched": true' in (tmp_path / "lock" / "sweep.json").read_text()


def test_spec_option_turns_batches_off(tmp_path):
    spec = sweep.parse_spec({"base": "sweep_tiny.toml", "run": {"batch": False}}, DATA / "x.toml")
    assert spec.batch is False
    assert sweep.parse_spec({"base": "sweep_tiny.toml"}, DATA / "x.toml").batch is True
    with pytest.raises(sweep.SweepError, match="run.batch"):
        sweep.parse_spec({"base": "sweep_tiny.toml", "run": {"batch": "yes"}}, DATA / "x.toml")


@pytest.mark.slow  # three Scenario 1 scenes, both strategies, twice
def test_fields_rows_are_the_same_with_and_without_batches():
    from ntrailer_sym import fields

    specs = [fields.SceneSpec("s1-random", 4, 0.0, seed=s) for s in (3, 4, 5)]
    lock = fields.evaluate_many(specs, batched=True)
    one = [row for spec in specs for row in fields.evaluate(spec)]
    drop = ("compute_time", "simulation_time", "planning_time", "first_planning_time")
    assert [{k: v for k, v in r.items() if k not in drop} for r in lock] == \
        [{k: v for k, v in r.items() if k not in drop} for r in one]


@pytest.mark.parametrize("command", ["sweep", "tune", "fields"])
def test_the_switch_back_is_in_every_command_s_help(command, capsys):
    from ntrailer_sym import cli

    with pytest.raises(SystemExit):
        cli.main([command, "--help"])
    assert "--one-at-a-time" in capsys.readouterr().out
