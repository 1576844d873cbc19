"""Escape legs among moving obstacles (docs/escape.md, stage ``wait``): a leg that starts at the
run's time t0 sees every obstacle where its motion puts it at t0 (``integrate``'s
``start_time``), so a run continued from t0 is the uninterrupted run; and where an ellipse
sweeping across the route ends the paper's run, holding where the train stands and then
driving on reaches the target, collision-free by verify's own geometry, without slip."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ntrailer_sym import runner, scenario, verify
from ntrailer_sym.integrate import integrate
from ntrailer_sym.kernels import PROJECT_ROOT

DATA = PROJECT_ROOT / "tests" / "data"
# moving_small (n=1, one moving ellipse, one moving segment: a shape the suite compiles) made
# into a crossing scene (``ntrailer fields --families crossing``, n=1, level 1.0, seed 4): the
# ellipse crosses the route at v_max and sweeps across the train; the segment stands far away
CROSSING = {"workspace.eta1": 100.0, "workspace.eta2": 60.0, "start.position": [-40.0, -22.96],
            "target.position": [85.0, -7.57], "convergence.delta1": 30.0, "control.varsigma": 0.01,
            "control.varsigma_star": 0.01, "integration.t_final": 600.0,
            "ellipses[0].centre": [8.428, 8.021], "ellipses[0].semi_axes": [3.45, 3.84],
            "ellipses[0].motion": {"waypoints": [[16.118, 8.428, 8.021], [21.084, 11.463, -16.624],
                                                 [25.104, 13.919, -36.574]]},
            "lines[0].from": [90.0, 50.0], "lines[0].to": [95.0, 50.0], "lines[0].motion": {"velocity": [0.0, 0.0]}}


@pytest.fixture(scope="module")
def small():
    sc = scenario.load(DATA / "moving_small.toml")
    return sc, runner.kernels_for(sc, quiet=True)


def run(module, sc, x0, t_final, start_time=0.0):
    return integrate(module, x0, sc.params(), target=sc.target, target_radius=sc.target_radius,
                     options=replace(sc.integration, t_final=t_final), motion=sc.motion_vector(),
                     start_time=start_time)


def test_a_run_continued_at_its_time_is_the_uninterrupted_run(small):
    sc, module = small
    whole = run(module, sc, sc.initial_state(), 12.0)
    first = run(module, sc, sc.initial_state(), 5.0)
    rest = run(module, sc, first.x[-1], 12.0 - first.t_end, start_time=first.t_end)
    assert whole.outcome == first.outcome == rest.outcome == "timeout"
    assert rest.t[0] == 0.0 and np.array_equal(rest.x[0], first.x[-1]) and rest.t_end == pytest.approx(7.0)
    # the same states at the same absolute times (round-off of the summed step times apart)
    at = np.searchsorted(whole.t, first.t_end + rest.t[1:50] - 1e-9)
    assert np.allclose(whole.t[at], first.t_end + rest.t[1:50], atol=1e-9)
    assert np.allclose(whole.x[at], rest.x[1:50], rtol=0.0, atol=1e-9)
    assert np.allclose(whole.lyapunov[at], rest.lyapunov[1:50], rtol=1e-12)
    assert np.allclose(whole.x[-1], rest.x[-1], rtol=0.0, atol=1e-9)


def test_a_leg_sees_the_ellipse_where_its_velocity_puts_it_at_the_legs_start(small):
    """The ellipse starts at (0, 15) with semi-axes (2.5, 2) and moves at (0, -2): by hand its
    centre is at (0, 5) at t = 5 (lowest point y = 3) and at (0, 0) at t = 7.5. A tractor at
    (1, 0) heading along x (half width 1.7, so it spans y in [-1.7, 1.7]) is clear of it at
    t = 0 and 5 and inside it at 7.5."""
    sc, module = small
    x = sc.initial_state()
    x[0], x[1] = 1.0, 0.0
    for t0 in (0.0, 5.0):
        leg = run(module, sc, x, 0.5, start_time=t0)
        assert leg.min_barrier[0] > 0.0 and leg.outcome == "timeout"
    hit = run(module, sc, x, 0.5, start_time=7.5)
    assert hit.outcome == "left-domain" and len(hit.t) == 1 and hit.min_barrier[0] <= 0.0
    assert "t=7.5" in hit.failure and "ellipse 1" in hit.failure


def test_start_time_is_only_for_moving_obstacles(small):
    sc, module = small
    with pytest.raises(ValueError, match="start time"):
        run(module, sc, sc.initial_state(), 0.5, start_time=-1.0)
    static = scenario.load(DATA / "trains_small.toml")
    module2 = runner.kernels_for(static, quiet=True)
    trains = [static.train_scenario(k) for k in range(len(static.trains))]
    with pytest.raises(ValueError, match="moving obstacles"):
        integrate(module2, static.initial_state(), static.params(), target=[t.target for t in trains],
                  target_radius=[t.target_radius for t in trains], options=static.integration, start_time=1.0)


def lateral_slip(traj, lengths) -> np.ndarray:
    """Each wheel axle's velocity across its heading, by central differences of the records
    (eq (1): no lateral slip), at every interior record."""
    keep = np.r_[True, np.diff(traj.t) > 0]  # a leg's last record may repeat its time
    t, x = traj.t[keep], traj.x[keep]
    th = x[:, 2:2 + len(lengths)]
    u = np.stack([np.cos(th), np.sin(th)], axis=-1)
    axle = [x[:, :2] - lengths[0] / 2 * u[:, 0]]
    for i in range(1, len(lengths)):
        axle.append(axle[-1] - lengths[i] * u[:, i])
    out = []
    for i, p in enumerate(axle):
        vel = (p[2:] - p[:-2]) / (t[2:] - t[:-2])[:, None]
        normal = np.stack([np.sin(th[1:-1, i]), -np.cos(th[1:-1, i])], axis=-1)
        out.append(np.abs(np.sum(vel * normal, axis=1)))
    return np.array(out)


def test_holding_lets_a_crossing_ellipse_pass_where_the_papers_run_fails(small):
    _, module = small
    sc = scenario.load(DATA / "moving_small.toml").with_changes(CROSSING)
    pure = runner.run(replace(sc, escape=replace(sc.escape, enabled=False)), module=module)
    assert pure.trajectory.outcome == "left-domain" and "ellipse 1" in pure.trajectory.failure
    esc = runner.run(sc, module=module)
    traj = esc.trajectory
    stages = {s["name"]: s for s in esc.summary.escape["stages"]}
    assert traj.outcome == "converged" and stages["wait"]["used"] and "held" in esc.summary.escape["note"]
    assert [e.kind for e in traj.events] == ["wait", "go"]
    hold, go = traj.events
    assert hold.t < pure.trajectory.t_end and go.t > hold.t  # the hold starts before the paper's run failed
    assert abs(traj.x[go.record - 1, -2]) < 0.5  # the tractor has nearly stopped by the end of the hold
    assert np.all(np.diff(traj.t) >= 0.0) and np.all(traj.min_barrier > 0.0)
    row = verify.verify(sc, traj)  # its own geometry, the ellipse where scenario.motion puts it at each record
    assert row["collision_free_at_records"] and row["collision_free_between_records"]
    # central differences at dt = 0.01 err by up to ~0.01 where the tractor turns hardest (as on the paper's run)
    assert lateral_slip(traj, np.array(sc.robot.lengths)).max() < 4e-3 * sc.limits.v_max


def test_the_wait_stage_says_why_it_did_nothing(small):
    sc, module = small
    esc = runner.run(sc.with_changes({"integration.t_final": 150.0}), module=module)
    stages = {s["name"]: s for s in esc.summary.escape["stages"]}
    assert esc.trajectory.outcome == "converged" and not stages["wait"]["used"]
    assert stages["wait"]["reason"] == "the direct run reached every target"
    short = runner.run(sc.with_changes({"integration.t_final": 3.0}), module=module)
    reason = {s["name"]: s for s in short.summary.escape["stages"]}["wait"]["reason"]
    assert "t_final" in reason  # too short to reach the target at v_max: no hold is tried


def test_a_hold_lasts_its_whole_time_even_for_a_train_standing_on_its_spot(small):
    """At the start the train stands still exactly where a hold's target is: the hold must
    still last its time (not arrive at once), and the train not move."""
    from ntrailer_sym.escape import drive as escape_drive
    from ntrailer_sym.escape import wait

    sc, module = small
    d = escape_drive.Drive(sc.initial_state())
    where, radius = wait.hold_goals(sc, d)
    assert where == tuple(sc.start_position)
    d.leg(module, sc, sc.params(), replace(sc.integration, t_final=3.0, stall_time=6.0), where, radius, True)
    assert d.outcome == "timeout" and d.t == pytest.approx(3.0)
    assert np.allclose(d.x[:2], sc.start_position, atol=1e-6) and np.all(d.pieces[0].min_barrier > 0.0)
