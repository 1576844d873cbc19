"""One runtime for every kind of scene: a run's records, its verification, its summary and its
figures, with the same property checked for a one-train static scene, a scene with moving
obstacles and a scene with several trains (the shapes the other tests compile already)."""

from __future__ import annotations

import copy
import json
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from shapely.geometry import Polygon

from ntrailer_sym import cli, geometry, integrate, plots, runner, scenario, verify
from ntrailer_sym.integrate import Trajectory
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.scenario.motion import displacement, obstacles_at

DATA = Path(__file__).parent / "data"
FILES = {"static": PROJECT_ROOT / "scenarios" / "scenario1.toml", "moving": DATA / "moving_small.toml",
         "trains": DATA / "trains_small.toml",
         "trains_moving": DATA / "trains_moving_small.toml"}
KINDS = tuple(FILES)
SEVERAL = ("trains", "trains_moving")
TIMED = ("moving", "trains_moving")
SHORT = 12.0  # seconds of simulated time


def scene(kind: str, **integration: float):
    doc = tomllib.loads(FILES[kind].read_text())
    doc = copy.deepcopy(doc)
    doc.setdefault("integration", {}).update({"t_final": SHORT, **integration})
    doc["escape"] = {"enabled": False}  # one integration, not escape's legs (tests/test_escape_scenes.py)
    return scenario.parse(doc, f"{kind}.toml")


@pytest.fixture(scope="module", params=KINDS)
def kind_run(request):
    sc = scene(request.param)
    module = runner.kernels_for(sc, quiet=True)
    return request.param, sc, module, runner.run(sc, module=module)


# ----------------------------------------------------------------------------- records
def test_record_columns_follow_the_variant_and_survive_save_and_load(kind_run, tmp_path):
    kind, sc, _, result = kind_run
    traj = result.trajectory
    assert traj.variant == sc.variant
    assert (traj.sigma1 is not None) == (kind not in SEVERAL)  # several trains: no per-train sigma columns
    assert (traj.lyapunov_t is not None) == (kind in TIMED)
    assert traj.x.shape == (len(traj.t), sum(s.state_size for s in sc.variant.shapes))
    runner.write_outputs(result, tmp_path)
    back = Trajectory.load(tmp_path / "trajectory.npz")
    assert back.variant == traj.variant and back.state_names == traj.state_names
    for name in ("t", "x", "lyapunov", "lyapunov_dot", "sigma1", "sigma2", "min_barrier", "step", "lyapunov_t"):
        a, b = getattr(traj, name), getattr(back, name)
        assert (a is None and b is None) or np.array_equal(a, b), name
    assert (back.outcome, back.steps_accepted, back.t_end) == (traj.outcome, traj.steps_accepted, traj.t_end)


def test_a_one_train_file_of_the_old_format_loads(tmp_path):
    """npz keys of a one-train static run as written before the variant was saved with them."""
    T = 3
    old = {"t": np.arange(T, dtype=float), "x": np.zeros((T, 6)), "lyapunov": np.ones(T), "lyapunov_dot": -np.ones(T),
           "sigma1": np.zeros(T), "sigma2": np.zeros(T), "min_barrier": np.ones(T), "step": np.full(T, 0.01),
           "state_names": np.array(["x0", "y0", "theta0", "theta1", "v", "omega"]), "shape": np.array([1, 2, 3]),
           "outcome": np.array("timeout"), "failure": np.array(""), "counts": np.array([5, 1]),
           "t_end": np.array(2.0)}
    np.savez(tmp_path / "old.npz", **old)
    traj = Trajectory.load(tmp_path / "old.npz")
    assert traj.variant.trains == (1,) and (traj.variant.q, traj.variant.m) == (2, 3) and not traj.variant.timed
    assert traj.shape.n == 1 and traj.lyapunov_t is None and traj.steps_rejected == 1
    assert np.array_equal(traj.sigma1, old["sigma1"])


@pytest.mark.parametrize("kind", KINDS)
def test_a_run_in_many_small_record_chunks_is_bit_identical(kind, monkeypatch):
    """The record buffer grows with the run (stop when a chunk is full, resume with the carried
    time, step, next record time and slow-since): chunks change nothing, not even the last bit."""
    sc = scene(kind, t_final=6.0, record_every=1)
    module = runner.kernels_for(sc, quiet=True)
    whole = runner.run(sc, module=module).trajectory
    monkeypatch.setattr(integrate, "FIRST_CHUNK_RECORDS", 5)
    monkeypatch.setattr(integrate, "MAX_CHUNK_RECORDS", 37)
    chunked = runner.run(sc, module=module).trajectory
    assert len(chunked.t) > 10 * 37  # many resumptions
    for name in ("t", "x", "lyapunov", "lyapunov_dot", "sigma1", "sigma2", "min_barrier", "step", "lyapunov_t"):
        a, b = getattr(whole, name), getattr(chunked, name)
        assert (a is None and b is None) or np.array_equal(a, b), name
    for name in ("outcome", "steps_accepted", "steps_rejected", "t_end", "failure"):
        assert getattr(whole, name) == getattr(chunked, name), name
    assert np.all(np.diff(chunked.t) > 0)  # no record lost or repeated at a chunk boundary


# ----------------------------------------------------------------------------- verification
def _shapely_clearance(sc, traj: Trajectory, k: int) -> float:
    """Reference at record k, by shapely: every body against every obstacle where it is at t_k, the
    walls, and every body of every other train."""
    t = float(traj.t[k])
    ell, seg = obstacles_at(sc.ellipse_array(), sc.line_array(),
                                   tuple(sc.motions) or (None,) * (len(sc.ellipses) + len(sc.lines)), t)
    eta1, eta2 = sc.workspace
    best = np.inf
    bodies = []
    for a in range(len(sc.trains)):
        train = sc.train_scenario(a)
        rb = train.robot
        g = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
        xa = traj.train_states(a)[k]
        best = min(best, geometry.clearance_report(xa, g, ell, seg, eta1, eta2).minimum)
        bodies.append([Polygon(c) for c in geometry.body_rectangles(xa, g.lengths, g.half_length, g.half_width)])
    for a in range(len(bodies)):
        for b in range(a + 1, len(bodies)):
            best = min(best, min(p.distance(r) if not p.intersects(r) else -p.intersection(r).area
                                 for p in bodies[a] for r in bodies[b]))
    return best


def test_verification_agrees_with_a_per_record_reference(kind_run):
    kind, sc, _, result = kind_run
    traj = result.trajectory
    row = verify.verify(sc, traj, result.summary)
    sample = np.unique(np.append(np.linspace(0, len(traj.t) - 1, 25).astype(int), row["min_clearance_at"]["record"]))
    ref = np.array([_shapely_clearance(sc, traj, int(k)) for k in sample])
    assert np.all(ref > 0.0)
    assert row["min_clearance"] == pytest.approx(float(ref.min()), rel=1e-7, abs=1e-9)  # the worst record is sampled
    assert row["collision_free_at_records"] and row["collision_free_between_records"]
    assert row["min_clearance_between_records_bound"] <= row["min_clearance"]
    if kind in SEVERAL:
        assert 0.0 < row["min_train_train_clearance"] < 40.0


def test_the_ldot_identity_holds_at_every_record(kind_run):
    """L-dot against the expression derived in the docs, computed here from the records."""
    kind, sc, _, result = kind_run
    traj = result.trajectory
    expected = np.zeros(len(traj.t))
    for a in range(len(sc.trains)):
        c = sc.train_scenario(a).control
        v, w = traj.train_states(a)[:, -2], traj.train_states(a)[:, -1]
        expected += -c.delta1 * v ** 2 - c.delta2 * w ** 2
    if kind in TIMED:  # each train's own dL_a/dt and compensation (docs/trains.md)
        per_train = verify.train_time_derivatives(sc, traj)
        assert np.allclose(per_train.sum(axis=0), traj.lyapunov_t, rtol=1e-9, atol=1e-9)  # they add up to dL/dt
        assert np.max(np.abs(traj.lyapunov_t)) > 0.0  # the obstacles' motion enters L
        mc = sc.motion_control
        expected = np.zeros(len(traj.t))
        for a in range(len(sc.trains)):
            c = sc.train_scenario(a).control
            v, w = traj.train_states(a)[:, -2], traj.train_states(a)[:, -1]
            s_a, lt = v ** 2 + w ** 2, per_train[a]
            expected += -c.delta1 * v ** 2 - c.delta2 * w ** 2 + lt - mc.kappa * np.maximum(lt, 0) * s_a / (
                s_a + mc.eps ** 2)
    scale = np.maximum(1.0, np.abs(expected))
    if traj.lyapunov_t is not None:
        scale = np.maximum(scale, np.abs(traj.lyapunov_t))
    assert np.max(np.abs(traj.lyapunov_dot - expected) / scale) < 1e-9
    assert result.summary.Ldot_max_rel_deviation < 1e-9


def test_a_collision_is_reported_not_hidden(kind_run):
    """verify on a record moved into an obstacle or another train says so (the check can fail)."""
    kind, sc, _, result = kind_run
    traj = result.trajectory
    x = traj.x.copy()
    if kind in SEVERAL:
        off = traj.state_offsets()
        x[-1, off[1]: off[1] + 2] = x[-1, 0:2]  # train 2's tractor onto train 1's
    else:
        x[-1, :2] = sc.ellipse_array()[0, :2] + (displacement(sc.motions[0], traj.t[-1])
                                                 if sc.motions else 0.0)
    row = verify.verify(sc, replace(traj, x=x))
    assert not row["collision_free_at_records"] and row["min_clearance"] < 0 and not row["ok"]


# ----------------------------------------------------------------------------- summary
ONE_TRAIN_KEYS = {"scenario", "source", "shape", "outcome", "failure", "time", "time_to_converge", "final_distance",
                  "final_v", "final_omega", "min_barrier", "L_start", "L_end", "L_max_rise",
                  "Ldot_max_rel_deviation", "path_length", "max_implied_steering_deg",
                  "time_of_max_implied_steering", "time_beyond_phi_max", "phi_max_deg", "steps_accepted",
                  "steps_rejected", "records", "wall_time", "compile_time", "total_time", "strategy", "escape",
                  "events"}


def test_summary_keys_and_per_train_outcomes(kind_run):
    kind, sc, _, result = kind_run
    s = result.summary.as_dict()
    json.dumps(s)  # what summary.json holds
    if kind in SEVERAL:
        assert s["shape"]["trains"] == list(sc.variant.trains) and len(s["trains"]) == len(sc.trains)
        for row, a in zip(s["trains"], range(len(sc.trains))):
            final = result.trajectory.train_states(a)[-1]
            target = sc.train_scenario(a).target
            assert row["final_distance"] == pytest.approx(np.hypot(final[0] - target[0], final[1] - target[1]))
    else:
        assert ONE_TRAIN_KEYS <= set(s) and s["shape"]["n"] == sc.robot.trailers
    assert (s.get("moving") is True) == (kind in TIMED)
    assert s["total_time"] >= s["wall_time"] >= 0.0 and s["compile_time"] >= 0.0
    assert result.summary["outcome"] == s["outcome"] == result.trajectory.outcome


def test_the_one_line_result_names_a_compile_over_a_second(kind_run):
    *_, result = kind_run
    slow = replace(result.summary, compile_time=21.4)
    assert "(+21 s compile)" in runner.one_line(slow)
    assert "compile" not in runner.one_line(replace(result.summary, compile_time=0.4))


# ----------------------------------------------------------------------------- compile line
def test_the_compile_line_shows_only_when_numba_has_no_cached_code(tmp_path, monkeypatch, capsys):
    """A fresh njit(cache=True) module has no index file in __pycache__: one line on stderr, the
    time measured and handed to the next summary once; a second process-local call says nothing."""
    source = tmp_path / "tiny_kernels_mod.py"
    source.write_text("from numba import njit\n\n\n@njit(cache=True)\ndef integrate(x):\n    return x + 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    import importlib
    mod = importlib.import_module("tiny_kernels_mod")
    assert integrate._cached_on_disk(mod.integrate) is False
    variant = scene("static").variant
    seconds = integrate.first_call(mod, "integrate", variant, lambda: mod.integrate(1.0))
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("compiling kernels for n=4 q=8 m=4 exact")
    assert "first use of this shape on this machine" in err
    assert seconds > 0 and integrate.compile_seconds_unreported(mod) == pytest.approx(seconds)
    assert integrate.compile_seconds_unreported(mod) == 0.0  # reported once
    assert integrate.first_call(mod, "integrate", variant, lambda: mod.integrate(1.0)) == 0.0
    assert capsys.readouterr().err == ""
    assert integrate._cached_on_disk(mod.integrate) is True  # numba wrote its index next to the module
    sys.modules.pop("tiny_kernels_mod", None)


# ----------------------------------------------------------------------------- figures and the CLI
def test_figures_draw_every_train_and_snapshots_cover_the_run(kind_run, tmp_path):
    kind, sc, _, result = kind_run
    traj = result.trajectory
    written = plots.write_figures(sc, traj, tmp_path)
    assert [p.stem for p in written] == list(plots.figure_names(traj))
    assert ("controllers" in plots.figure_names(traj)) == (kind not in SEVERAL)
    fig = plots.trajectory_figure(sc, traj)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    if kind in SEVERAL:
        for name in runner.train_names(sc):
            assert f"{name}: start (tractor)" in labels and f"{name}: target" in labels
    idx = plots.snapshot_indices(sc, traj)
    assert idx[0] == 0 and idx[-1] == len(traj.t) - 1
    if kind != "static":  # equal time steps: the last outline before the end is in the last ninth of the run
        assert traj.t[idx[-2]] >= traj.t[-1] * (1 - 1 / 7)


@pytest.mark.parametrize("kind", KINDS)
def test_ntrailer_run_takes_every_kind_of_scene(kind, tmp_path, capsys):
    out = tmp_path / "out"
    assert cli.main(["run", str(FILES[kind]), "--out", str(out), "--t-final", "2"]) == 0
    line = capsys.readouterr().out.strip()
    summary = json.loads((out / "summary.json").read_text())
    assert line.startswith(f"{summary['scenario']}: timeout at t=2.00 s") and "\n" not in line
    with np.load(out / "trajectory.npz") as z:
        assert z["x"].shape[1] == scene(kind).variant.state_size and len(z["t"]) == summary["records"]
    if kind in SEVERAL:
        assert [r["status"] for r in summary["trains"]] == ["moving"] * 2


def test_the_bundled_runs_print_a_header_rounded_rows_progress_and_where_outputs_went(tmp_path, capsys):
    import re

    from ntrailer_sym import bundled

    short = tmp_path / "short_moving.toml"
    short.write_text(re.sub(r"(?m)^t_final\s*=.*$", "t_final = 3.0", FILES["moving"].read_text()))
    code = bundled.main(["--scenarios", str(short), "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 1  # a 3 s run has not converged: the check fails and says so
    lines = out.strip().splitlines()
    assert lines[0].startswith("| scenario ") and "smallest clearance" in lines[0] and set(lines[1]) <= {"|", "-"}
    assert "CHECK FAILED" in lines[2] and not re.search(r"\d\.\d{5,}", lines[2])  # rounded numbers
    name = scene("moving").name
    assert lines[-1].startswith(f"outputs: {tmp_path / 'out' / name}/")
    assert f"[1/1] {name}" in err
    assert (tmp_path / "out" / name / "verification.json").exists()
