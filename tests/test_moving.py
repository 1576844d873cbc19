"""Moving obstacles: motion schema, kernel motion vs numpy, derivation vs SymPy, guarded runs
checked by the independent geometry with the obstacles placed at each record's time.

One small shape (n=1, q=1, m=1: an ellipse and a segment, both moving) serves the default
tests, so numba compiles one module; the bundled 4-trailer scenario and the paper-mode
derivation run under ``-m slow``.
"""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ntrailer_sym import cli, geometry, kernels, runner, scenario, verify
from ntrailer_sym.integrate import Trajectory
from ntrailer_sym.variant import Variant

DATA = Path(__file__).parent / "data"
SMALL = DATA / "moving_small.toml"
PROJECT = Path(__file__).resolve().parent.parent
BUNDLED = PROJECT / "scenarios" / "moving" / "crossing.toml"


@pytest.fixture(scope="module")
def small_doc() -> dict:
    return scenario.read_toml(SMALL)


@pytest.fixture(scope="module")
def small_module():
    return kernels.load(Variant.single(1, 1, 1, timed=True), quiet=True)


def expect_error(doc: dict, field: str, reason: str) -> str:
    with pytest.raises(scenario.ScenarioError) as info:
        scenario.parse(doc, "file.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"file.toml: {field}: "), msg
    assert reason in msg, msg
    return msg


# ----------------------------------------------------------------------------- schema
_times = st.lists(st.floats(0.01, 50.0, allow_nan=False), min_size=1, max_size=6, unique=True).map(sorted)
_coord = st.floats(-30.0, 30.0, allow_nan=False)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(times=_times, data=st.data())
def test_waypoint_motions_load_and_pass_through_their_waypoints(small_doc, times, data):
    points = [[t, data.draw(_coord), data.draw(_coord)] for t in times]
    if any(b[0] - a[0] < 1e-9 for a, b in zip(points, points[1:])):
        return
    doc = copy.deepcopy(small_doc)
    doc["ellipses"][0]["motion"] = {"waypoints": points}
    sc = scenario.parse(doc, "file.toml", check=False)
    mo = sc.motions[0]
    centre = np.array(sc.ellipses[0].centre)
    assert np.allclose(scenario.displacement(mo, 0.0), 0.0)
    for t, x, y in points:
        assert np.allclose(centre + scenario.displacement(mo, t), [x, y], atol=1e-9)
    last = np.array(points[-1][1:])
    assert np.allclose(centre + scenario.displacement(mo, points[-1][0] + 7.0), last)  # held after the last
    assert np.allclose(scenario.velocity(mo, points[-1][0] + 7.0), 0.0)
    # between two waypoints the velocity is the chord's slope
    a, b = ([0.0, *centre], points[0]) if len(points) == 1 else (points[0], points[1])
    mid = 0.5 * (a[0] + b[0])
    slope = (np.array(b[1:]) - np.array(a[1:])) / (b[0] - a[0])
    assert np.allclose(scenario.velocity(mo, mid), slope, rtol=1e-9, atol=1e-9)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(times=st.lists(st.floats(-5.0, 50.0, allow_nan=False), min_size=2, max_size=5))
def test_waypoint_times_that_do_not_increase_are_refused_by_name(small_doc, times):
    previous, bad = 0.0, None
    for k, t in enumerate(times):
        if not t > previous:
            bad = k
            break
        previous = t
    doc = copy.deepcopy(small_doc)
    start = doc["lines"][0]["from"]  # waypoints at the start pose: speed 0, only the times matter
    doc["lines"][0]["motion"] = {"waypoints": [[t, *start] for t in times]}
    if bad is None:
        scenario.parse(doc, "file.toml", check=False)
    else:
        expect_error(doc, f"lines[0].motion.waypoints[{bad}][0]", "strictly increase")


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(vx=_coord, vy=_coord, t=st.floats(0.0, 100.0, allow_nan=False))
def test_constant_velocity_moves_linearly_for_ever(small_doc, vx, vy, t):
    doc = copy.deepcopy(small_doc)
    doc["ellipses"][0]["motion"] = {"velocity": [vx, vy]}
    mo = scenario.parse(doc, "file.toml", check=False).motions[0]
    assert np.allclose(scenario.displacement(mo, t), [vx * t, vy * t], rtol=1e-12, atol=1e-9)
    assert np.allclose(scenario.velocity(mo, t), [vx, vy])


@pytest.mark.parametrize("motion, field, reason", [
    ({"speed": 1.0}, "ellipses[0].motion.speed", "unknown key"),
    ({}, "ellipses[0].motion", "exactly one of velocity or waypoints"),
    ({"velocity": [1.0, 0.0], "waypoints": [[1.0, 0.0, 0.0]]}, "ellipses[0].motion", "exactly one"),
    ({"velocity": [1.0]}, "ellipses[0].motion.velocity", "list of 2 numbers"),
    ({"velocity": [1.0, "fast"]}, "ellipses[0].motion.velocity[1]", "must be a number"),
    ({"velocity": [math.inf, 0.0]}, "ellipses[0].motion.velocity[0]", "finite"),
    ({"waypoints": []}, "ellipses[0].motion.waypoints", "non-empty"),
    ({"waypoints": [[1.0, 2.0]]}, "ellipses[0].motion.waypoints[0]", "3 numbers"),
    ({"waypoints": [[0.0, 2.0, 3.0]]}, "ellipses[0].motion.waypoints[0][0]", "strictly increase"),
    ({"waypoints": [[2.0, 0.0, 0.0], [1.0, 0.0, 0.0]]}, "ellipses[0].motion.waypoints[1][0]", "after 2"),
    ("fast", "ellipses[0].motion", "must be a table"),
    ({"waypoints": [[1e-310, 1e5, 0.0]]}, "ellipses[0].motion.waypoints[0]", "infinite speed"),
])
def test_bad_motion_fields_are_named(small_doc, motion, field, reason):
    doc = copy.deepcopy(small_doc)
    doc["ellipses"][0]["motion"] = motion
    expect_error(doc, field, reason)


@pytest.mark.parametrize("table, field, reason", [
    ({"compensation": 2.0}, "moving.compensation", "in [0, 1]"),
    ({"eps": 0.0}, "moving.eps", "positive"),
    ({"gain": 1.0}, "moving.gain", "unknown key"),
])
def test_bad_compensation_fields_are_named(small_doc, table, field, reason):
    doc = copy.deepcopy(small_doc)
    doc["moving"] = table
    expect_error(doc, field, reason)


def test_static_scenarios_are_not_moving():
    sc = scenario.load(PROJECT / "scenarios" / "scenario1.toml")
    assert not sc.is_moving and sc.motions == ()


# ----------------------------------------------------------------------------- kernels
def test_kernel_motion_matches_numpy_interp(small_module):
    rng = np.random.default_rng(3)
    motions = (scenario.Motion.constant_velocity(1.5, -0.5),
               scenario.Motion.through((10.0, -25.0), [(4.0, 12.0, -20.0), (9.0, 3.0, -1.0), (15.0, 0.0, 0.0)]))
    mo = scenario.motion_vector(motions, scenario.MotionControl())
    times = np.concatenate([rng.uniform(0, 25, 200), [0.0, 1.0, 4.0, 9.0, 15.0, 15.5, 100.0]])
    for t in times:
        got = small_module.motion(float(t), mo)
        want = np.hstack([[scenario.displacement(m, t) for m in motions], [scenario.velocity(m, t) for m in motions]])
        assert np.allclose(got, want, rtol=0, atol=1e-12), t


@pytest.mark.slow  # compiles the static n=1, q=1, m=1 module too
def test_static_obstacles_give_the_static_kernels_values(small_module):
    """With every obstacle static, the moving kernels equal the static ones (dL/dt = 0)."""
    from ntrailer_sym import kernels

    static = kernels.load(1, 1, 1, "exact", quiet=True)
    sc = scenario.load(SMALL)
    mo = scenario.motion_vector((None, None), scenario.MotionControl(kappa=1.0, eps=0.5))
    x, p = sc.initial_state(), sc.params()
    x[-2], x[-1] = 1.3, 0.2
    got = small_module.evaluate(x, 3.0, p, mo)
    want = static.evaluate(x, p)
    assert got[6] == 0.0
    assert np.allclose(got[:5], want[:5], rtol=1e-13, atol=0)
    assert np.allclose(small_module.gradient(x, 3.0, p, mo), static.gradient(x, p), rtol=1e-13, atol=1e-15)


# ----------------------------------------------------------------------------- runs
def _moving_clearance_by_loop(sc: scenario.Scenario, t: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Reference: per record, move the obstacles (scenario.obstacles_at) and ask geometry.clearance_report."""
    rb = sc.robot
    g = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    out = np.empty(len(t))
    for k in range(len(t)):
        ell, seg = scenario.obstacles_at(sc.ellipse_array(), sc.line_array(), sc.motions, float(t[k]))
        out[k] = geometry.clearance_report(X[k], g, ell, seg, *sc.workspace).minimum
    return out


def test_end_to_end_run_converges_collision_free_at_every_record_time(tmp_path):
    code = cli.main(["run", str(SMALL), "--out", str(tmp_path), "--plot", "--strict"])
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["outcome"] == "converged" and summary["moving"] is True
    for name in ("trajectory", "velocities", "controllers", "lyapunov"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    sc = scenario.load(SMALL)
    with np.load(tmp_path / "trajectory.npz") as z:
        t, X, lt, ldot = z["t"], z["x"], z["lyapunov_t"], z["lyapunov_dot"]
    assert np.max(np.diff(t)) <= sc.integration.dt * (1 + 1e-9)
    # independent geometry, obstacles where they are at each record's time, at every record
    # (vectorised, moving frame) and, as a reference, per record with the obstacles moved
    c, worst = verify.obstacle_clearance(sc, sc, t, X)
    assert np.all(c > 0.0), f"overlap at t={t[np.argmin(c)]:.3f}"
    assert np.min(c) < 20.0  # the obstacles came close: the test is not vacuous
    sample = np.unique(np.append(np.arange(0, len(t), 7), worst[1]))
    assert np.allclose(_moving_clearance_by_loop(sc, t[sample], X[sample]), c[sample], rtol=1e-9, atol=1e-12)
    # the obstacles' motion mattered (dL/dt far from 0 somewhere) and L-dot has its derived value
    assert np.max(np.abs(lt)) > 1.0
    traj = Trajectory.load(tmp_path / "trajectory.npz")
    assert traj.variant.timed and np.array_equal(traj.lyapunov_t, lt)
    assert np.allclose(traj.lyapunov_dot, ldot)
    # the vectorised verification agrees with the per-record reference
    v = verify.verify(sc, traj)
    assert v["ok"] and v["collision_free_between_records"] and v["min_clearance"] == float(np.min(c))
    # the static geometry with the obstacles frozen at t = 0 would be a different (wrong) answer
    rb = sc.robot
    frozen = geometry.trajectory_clearance(X, geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width),
                                           sc.ellipse_array(), sc.line_array(), *sc.workspace).per_record
    assert not np.allclose(frozen, c)


def test_obstacle_faster_than_the_robot_ends_the_run_before_a_collision(small_doc):
    """A guard test: the run stops (left-domain) and no recorded state overlaps anything."""
    doc = copy.deepcopy(small_doc)
    doc["ellipses"][0]["centre"] = [-20.0, 30.0]
    doc["ellipses"][0]["motion"] = {"velocity": [0.0, -12.0]}
    doc["integration"]["t_final"] = 10.0
    sc = scenario.parse(doc, "fast.toml")
    result = runner.run(sc)
    assert result.summary["outcome"] == "left-domain"
    assert "ellipse 1" in result.summary["failure"]
    traj = result.trajectory
    c = _moving_clearance_by_loop(sc, traj.t, traj.x)
    assert np.all(c > 0.0)
    assert np.all(traj.min_barrier > 0.0)


def test_plain_controllers_have_ldot_equal_to_the_paper_identity_plus_dLdt(small_doc):
    doc = copy.deepcopy(small_doc)
    doc["moving"] = {"compensation": 0.0}
    doc["integration"]["t_final"] = 6.0
    sc = scenario.parse(doc, "plain.toml")
    traj = runner.run(sc).trajectory
    d1, d2 = sc.control.delta1, sc.control.delta2
    plain = -d1 * traj.x[:, -2] ** 2 - d2 * traj.x[:, -1] ** 2 + traj.lyapunov_t
    assert np.max(np.abs(traj.lyapunov_dot - plain) / np.maximum(1.0, np.abs(plain))) < 1e-9
    assert np.max(traj.lyapunov_t) > 1.0


@pytest.mark.slow
def test_bundled_crossing_scenario_converges_collision_free():
    sc = scenario.load(BUNDLED)
    result = runner.run(sc)
    v = verify.verify(sc, result.trajectory, result.summary)
    assert v["ok"], v
    assert v["min_clearance"] > 1.0
    c = _moving_clearance_by_loop(sc, result.trajectory.t[::50], result.trajectory.x[::50])
    assert np.all(c >= v["min_clearance"] - 1e-9)


@pytest.mark.slow
def test_paper_mode_derivation_and_a_tampered_module_fails(tmp_path):
    from ntrailer_sym import check

    assert check.run_check(Variant.single(1, 1, 1, "paper", timed=True), states=4, seed=1).passed()
    good = kernels.load(Variant.single(1, 1, 1, timed=True), quiet=True)
    source = Path(good.__file__).read_text()
    assert "Pt -= work[" in source  # dL/dt: each obstacle's share, from the obstacle pass's rows
    (tmp_path / Path(good.__file__).name).write_text(source.replace("Pt -= work[", "Pt += work["))
    report = check.run_check(Variant.single(1, 1, 1, timed=True), states=3, seed=1, directory=tmp_path)
    assert not report.passed() and report.value("dL/dt        generated vs SymPy") > 1e-6


# ----------------------------------------------------------------------------- command line
def test_cli_bad_motion_is_one_line_exit_2(tmp_path, capsys, small_doc):
    bad = tmp_path / "bad.toml"
    text = SMALL.read_text().replace("motion = { velocity = [0.0, -2.0] }", "motion = { velocity = [0.0] }")
    bad.write_text(text)
    assert cli.main(["run", str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"ntrailer: error: {bad}: ellipses[0].motion.velocity: must be a list of 2 numbers [vx, vy]"
    assert not (tmp_path / "out").exists()


def test_cli_gen_moving_writes_the_named_module(tmp_path, capsys):
    assert cli.main(["gen", "--moving", "--n", "0", "--q", "1", "--m", "0", "--out", str(tmp_path)]) == 0
    path = tmp_path / "lbcs_n0_q1_m0_exact_moving.py"
    assert path.exists() and str(path) in capsys.readouterr().out
    head = path.read_text().splitlines()[:3]
    assert "ntrailer_sym.codegen" in head[0] and "--n 0 --q 1 --m 0 --mdt exact --moving" in head[1]


def test_records_that_would_not_fit_in_memory_are_refused_before_any_work(tmp_path, capsys):
    """A moving run whose records could grow past the documented 512 MiB is refused before any
    work: one line naming integration.record_every, nothing written."""
    import re

    src = (Path(__file__).resolve().parent.parent / "scenarios" / "moving" / "crossing.toml").read_text()
    src = re.sub(r"(?m)^t_final\s*=.*$", "t_final = 1e6", src)
    src = re.sub(r"(?m)^record_every\s*=.*$", "", src).replace("[integration]", "[integration]\nrecord_every = 21")
    path = tmp_path / "big.toml"
    path.write_text(src)
    out = tmp_path / "out"
    assert cli.main(["run", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "integration.record_every" in err and "MiB" in err, err
    assert not out.exists()
