"""The paper's scenarios: convergence, collision-freedom by independent geometry, Lyapunov facts.

The default suite runs a shortened Scenario 1 (the first 40 s, which include the start turn and
the passage beside the square) with the complete per-record report, and the three full scenarios
with the pruned exact clearance; ``-m slow`` (``make test-slow``) adds the complete report of each
full scenario.
The geometric test never looks at a barrier value: it measures the true distance between the
actual rectangle of every body (with clearances eps1, eps2) and every ellipse, segment and wall
at every recorded step, and bounds the motion between records.
"""

from __future__ import annotations

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from ntrailer_sym import clearance, geometry, reproduce, runner, verify
from ntrailer_sym.scenario import load

SCENARIOS = reproduce.SCENARIO_DIR


def run_verified(name: str, **changes):
    sc = load(SCENARIOS / f"{name}.toml")
    sc = replace(sc, escape=replace(sc.escape, enabled=False))  # the paper's pure LbCS
    if changes:
        sc = replace(sc, integration=replace(sc.integration, **changes))
    result = runner.run(sc)
    v = verify.verify(sc, result.trajectory, result.summary)
    tc = geometry.trajectory_clearance(result.trajectory.x, verify.robot_geometry(sc), sc.ellipse_array(),
                                       sc.line_array(), *sc.workspace)
    return sc, result, v, tc, verify.corner_motion(sc, result.trajectory.x)


def assert_lyapunov_facts(sc, result, v, *_) -> None:
    traj = result.trajectory
    opts = sc.integration
    rises = np.diff(traj.lyapunov)
    assert np.all(rises <= opts.l_rtol * np.abs(traj.lyapunov[:-1]) + opts.l_atol), \
        f"L rose by {rises.max():.3e} between records"
    assert v["L_non_increasing"] and v["L_rises_beyond_roundoff"] == 0
    d1, d2 = sc.control.delta1, sc.control.delta2
    target = -d1 * traj.x[:, -2] ** 2 - d2 * traj.x[:, -1] ** 2
    dev = np.abs(traj.lyapunov_dot - target) / np.maximum(1.0, np.abs(target))
    assert dev.max() < 1e-9, f"L-dot deviates from -d1 v^2 - d2 w^2 by {dev.max():.3e} (relative)"
    assert v["Ldot_max_rel_deviation"] == pytest.approx(dev.max())


def assert_collision_free(sc, result, v, tc, motion) -> None:
    traj = result.trajectory
    assert tc.per_record.shape == (len(traj.t),) and motion.shape == (len(traj.t) - 1,)
    assert np.all(tc.per_record > 0.0), (
        f"collision at t={traj.t[tc.record]:.3f}: body {tc.body} vs {tc.kind} {tc.index} ({tc.minimum:.3e})")
    # records are every accepted step, so nothing is skipped in between: no rectangle point moves
    # more than a small fraction of the clearance from one record to the next
    assert v["record_interval_max"] <= sc.integration.dt * sc.integration.record_every * (1 + 1e-9)
    assert motion.max() < 0.25 * tc.minimum, (motion.max(), tc.minimum)
    assert v["collision_free_between_records"] and v["min_clearance_between_records_bound"] > 0.0
    assert v["min_clearance"] == pytest.approx(tc.minimum)


# ----------------------------------------------------------------------------- default suite
@pytest.fixture(scope="module")
def short_scenario1():
    return run_verified("scenario1", t_final=40.0)


def test_short_scenario1_stays_in_the_domain(short_scenario1):
    sc, result, v, *_ = short_scenario1
    assert result.trajectory.outcome == "timeout", result.trajectory.failure  # still driving at t = 40 s
    assert result.trajectory.t[-1] == pytest.approx(40.0)
    # it has passed the square (x0 > 10 and below its top side) and is closing in on the target
    x = result.trajectory.x[-1]
    assert x[0] > 10.0 and x[1] < 0.0
    assert v["final_distance"] < 0.5 * np.hypot(80.0, 100.0)


def test_short_scenario1_lyapunov_non_increasing_and_ldot_identity(short_scenario1):
    assert_lyapunov_facts(*short_scenario1)


def test_short_scenario1_collision_free_by_geometry(short_scenario1):
    assert_collision_free(*short_scenario1)


def test_verification_catches_a_collision(short_scenario1):
    """The geometric test is not vacuous: an ellipse placed on the path is reported."""
    sc, result, *_ = short_scenario1
    k = len(result.trajectory.t) // 2
    x0, y0 = result.trajectory.x[k, :2]
    blocked = replace(sc, ellipses=(*sc.ellipses[:-1], replace(sc.ellipses[-1], centre=(float(x0), float(y0)))))
    v = verify.verify(blocked, result.trajectory)
    assert v["min_clearance"] < 0.0 and v["min_clearance_at"]["against"] == f"ellipse {len(sc.ellipses)}"
    assert not v["collision_free_at_records"] and not v["ok"]


@pytest.mark.parametrize("name", ["scenario1", "scenario2", "scenario3"])
def test_random_obstacles_match_the_documented_recipe(name):
    """Sizes (and Scenario 3's positions) in the files are the documented random draws."""
    sc = load(SCENARIOS / f"{name}.toml")
    sizes = [e.semi_axes for e in sc.ellipses]
    if name == "scenario3":
        tri = [s.start for s in sc.lines[2:]]
        centroid = tuple(np.mean(tri, axis=0))
        drawn = reproduce.random_band_ellipses(0, 6, sc.start_position, sc.target, [*tri, centroid])
        assert [e.centre for e in sc.ellipses] == [c for c, _ in drawn]
        assert sizes == [s for _, s in drawn]
    else:
        assert sizes == reproduce.random_sizes(0, len(sc.ellipses))


def test_scenario3_marks_its_parking_bay_and_fits_the_train():
    sc = load(SCENARIOS / "scenario3.toml")
    assert verify.bay_lines(sc) == (0, 1)
    # the whole train fits in the workspace at the start (checked by the loader's geometry too)
    assert sc.workspace[0] > abs(sc.start_position[0]) + sum(sc.robot.lengths) + 2 * sc.robot.clearance_length


def test_scenario_files_document_every_change_from_table1():
    for name in ("scenario1", "scenario2", "scenario3"):
        text = (SCENARIOS / f"{name}.toml").read_text()
        data = tomllib.loads(text)
        assert "CHANGED" in text
        if data["convergence"]["delta1"] != 10.0:
            assert "delta1" in text.split("name =")[0]
        if data["control"]["varsigma"] != 0.01:
            assert "varsigma" in text.split("name =")[0]


def test_reproduce_table_and_cli(tmp_path, short_scenario1, monkeypatch, capsys):
    sc, result, v, *_ = short_scenario1
    text = reproduce.table([v])
    assert "scenario1" in text and "smallest true clearance" in text and "largest L-dot deviation" in text
    # the command line on a copy of Scenario 1 shortened to 2 s, without figures
    short = tmp_path / "short.toml"
    short.write_text((SCENARIOS / "scenario1.toml").read_text().replace("t_final = 400.0", "t_final = 2.0"))
    code = reproduce.main(["--out", str(tmp_path / "out"), "--scenarios", str(short), "--no-plots"])
    out = capsys.readouterr().out
    assert code == 1  # a 2 s run has not converged, so the check fails and says so
    assert "timeout" in out and "scenario1" in out
    assert (tmp_path / "out" / "scenario1" / "verification.json").exists()


def test_escape_rows_count_their_legs_in_words():
    assert reproduce.escape_label("scenario1", 1) == "scenario1 + escape (1 leg)"
    assert reproduce.escape_label("scenario1", 21) == "scenario1 + escape (21 legs)"


def test_figures_and_animation(tmp_path, short_scenario1, capsys):
    from PIL import Image

    from ntrailer_sym import plots

    sc, result, *_ = short_scenario1
    written = plots.write_figures(sc, result.trajectory, tmp_path / "png")
    assert [p.name for p in written] == [f"{n}.png" for n in plots.FIGURES]
    for path in written:
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = plots.write_figures(sc, result.trajectory, tmp_path / "svg", fmt="svg")
    assert all(p.suffix == ".svg" and b"<svg" in p.read_bytes()[:400] for p in svg)
    with pytest.raises(ValueError, match="png, svg, pdf"):
        plots.write_figures(sc, result.trajectory, tmp_path, fmt="bmp")
    gif = plots.write_animation(sc, result.trajectory, tmp_path / "anim.gif", max_frames=6, progress=True)
    assert gif.suffix == ".gif"
    with Image.open(gif) as im:
        assert im.n_frames == 6
    assert "animating scenario1" in capsys.readouterr().err  # the progress bar (or counter) went to stderr


# ----------------------------------------------------------------------------- full scenarios
# The full runs integrate in well under a second each; their checks use the pruned exact
# clearance (clearance.min_trajectory_clearance, equal to the per-record minimum of
# trajectory_clearance) so they fit the default suite. `make test-slow` adds the complete
# per-record verification (verify.verify) of each.
# each paper scenario both ways: the paper's pure LbCS (as reproduced) and with the escape strategy
FULL_RUNS = [(name, escape) for name in ("scenario1", "scenario2", "scenario3") for escape in (False, True)]


@pytest.fixture(scope="module", params=FULL_RUNS, ids=[f"{n}-{'escape' if e else 'pure'}" for n, e in FULL_RUNS])
def full_run(request):
    name, escape = request.param
    sc = load(SCENARIOS / f"{name}.toml")
    sc = replace(sc, escape=replace(sc.escape, enabled=escape))
    result = runner.run(sc)
    g = verify.robot_geometry(sc)
    smallest = clearance.min_trajectory_clearance(result.trajectory.x, g, sc.ellipse_array(), sc.line_array(),
                                                  *sc.workspace)
    return sc, result, smallest, verify.corner_motion(sc, result.trajectory.x)


def test_full_scenario_converges(full_run):
    sc, result, *_ = full_run
    traj = result.trajectory
    assert traj.outcome == "converged", f"{sc.name}: {traj.outcome} {traj.failure}"
    x = traj.x[-1]
    assert np.hypot(x[0] - sc.target[0], x[1] - sc.target[1]) <= sc.target_radius
    assert abs(x[-2]) < sc.integration.v_tol and abs(x[-1]) < sc.integration.w_tol
    if sc.name == "scenario3":
        bay = verify.bay_lines(sc)
        assert bay is not None and verify.inside_bay(sc, x, bay)["inside"]


def test_full_scenario_collision_free_by_geometry(full_run):
    sc, result, clearance, motion = full_run
    traj = result.trajectory
    assert clearance > 0.0, f"{sc.name}: a body meets an obstacle or wall (clearance {clearance:.3e})"
    # records are every accepted step, and no rectangle point moves more than a small fraction of
    # the clearance between records, so (c_k + c_k+1 - d_k)/2 > 0: nothing is crossed in between
    assert np.max(np.diff(traj.t)) <= sc.integration.dt * sc.integration.record_every * (1 + 1e-9)
    assert motion.shape == (len(traj.t) - 1,) and motion.max() < 0.25 * clearance, (motion.max(), clearance)
    # the pruned minimum is the true one: never above the full per-record clearance of a sample
    sample = traj.x[::100]
    tc = geometry.trajectory_clearance(sample, verify.robot_geometry(sc), sc.ellipse_array(), sc.line_array(),
                                       *sc.workspace)
    assert clearance <= tc.minimum + 1e-12


def test_full_scenario_lyapunov_facts(full_run):
    sc, result, *_ = full_run
    traj = result.trajectory
    opts = sc.integration
    rises = runner.leg_rises(traj)  # within each leg (a switch changes the target, and with it L)
    assert np.all(rises <= opts.l_rtol * np.abs(traj.lyapunov[:-1]) + opts.l_atol), \
        f"L rose by {rises.max():.3e} between records of one leg"
    last_leg = traj.leg_starts()[-1]
    assert traj.lyapunov[-1] < 1e-3 * traj.lyapunov[last_leg]
    d1, d2 = sc.control.delta1, sc.control.delta2
    target = -d1 * traj.x[:, -2] ** 2 - d2 * traj.x[:, -1] ** 2
    dev = np.abs(traj.lyapunov_dot - target) / np.maximum(1.0, np.abs(target))
    assert dev.max() < 1e-9, f"L-dot deviates from -d1 v^2 - d2 w^2 by {dev.max():.3e}"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["scenario1", "scenario2", "scenario3"])
def test_full_scenario_complete_verification(name):
    """The per-record report that `make scenarios` writes (verification.json) says ok."""
    sc, result, v, tc, motion = run_verified(name)
    assert_collision_free(sc, result, v, tc, motion)
    assert_lyapunov_facts(sc, result, v)
    assert v["ok"], v
