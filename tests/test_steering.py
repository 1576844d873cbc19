"""The implied steering angle (issue 8, section 5): convention, and along a recorded run.

The reference along a run is geometric and does not use the recorded v and omega: with rolling
wheels the front axle point f = (x0, y0) + (l0/2)(cos theta0, sin theta0) moves in the direction of
the front wheels, so phi is the angle between f' (central finite differences of the recorded
positions and headings) and the heading, folded into [-90, 90] degrees for reversing.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from ntrailer_sym import runner, scenario, steering
from ntrailer_sym.kernels import PROJECT_ROOT


def test_convention_at_rest_forwards_and_reversing():
    phi = np.degrees(steering.implied_steering_angle(
        np.array([0.0, 0.0, 0.0, -0.0, 1.0, -1.0, 1.0, -1.0]),
        np.array([0.0, 2.0, -2.0, 0.0, 1.0, 1.0, -1.0, -1.0]), 1.0))
    # rest, pure turn left/right, -0 speed, forwards left, reversing left, forwards right, reversing right
    np.testing.assert_allclose(phi, [0.0, 90.0, -90.0, 0.0, 45.0, -45.0, -45.0, 45.0], atol=1e-12)


@given(st.floats(-10, 10).filter(lambda v: abs(v) > 1e-6), st.floats(-10, 10), st.floats(0.1, 5))
def test_bicycle_circle_radius(v, omega, l0):
    """A car steering phi drives its rear axle on a circle of radius l0 / tan(phi) (signed by the
    direction of travel), which must equal the radius v / omega of the motion."""
    phi = float(steering.implied_steering_angle(np.array([v]), np.array([omega]), l0)[0])
    assert -math.pi / 2 <= phi <= math.pi / 2
    # curvature of the rear-axle path: omega / v = tan(phi) / l0
    assert math.tan(phi) / l0 == pytest.approx(omega / v, rel=1e-9, abs=1e-12)


@pytest.fixture(scope="module")
def short_run():
    sc = scenario.load(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    sc = replace(sc, integration=replace(sc.integration, t_final=2.0, record_every=1))
    return sc, runner.run(sc)


def front_axle_steering(sc, traj) -> tuple[np.ndarray, np.ndarray]:
    l0 = sc.robot.tractor_length
    x0, y0, th = traj.x[:, 0], traj.x[:, 1], traj.x[:, 2]
    fx, fy = x0 + l0 / 2 * np.cos(th), y0 + l0 / 2 * np.sin(th)
    dfx, dfy = np.gradient(fx, traj.t), np.gradient(fy, traj.t)
    along = dfx * np.cos(th) + dfy * np.sin(th)
    across = -dfx * np.sin(th) + dfy * np.cos(th)
    phi = np.arctan2(across, along)
    phi = np.where(phi > math.pi / 2, phi - math.pi, np.where(phi < -math.pi / 2, phi + math.pi, phi))
    return np.degrees(phi), np.hypot(dfx, dfy)


def test_summary_steering_matches_the_front_axle_motion(short_run):
    sc, result = short_run
    traj, summary = result.trajectory, result.summary
    reference, speed = front_axle_steering(sc, traj)
    recorded = np.degrees(steering.implied_steering_angle(traj.x[:, -2], traj.x[:, -1], sc.robot.tractor_length))
    usable = speed > 0.05
    usable[[0, -1]] = False  # one-sided differences at the ends
    assert usable.sum() > 0.9 * len(usable)
    # measured 0.42 deg at dt = 0.01 (finite-difference error near the start); a wrong l0 or sign is degrees off
    assert np.max(np.abs(recorded[usable] - reference[usable])) < 1.0  # degrees
    # the peak the summary reports is where the front axle really moves at that angle
    assert summary["max_implied_steering_deg"] == pytest.approx(np.max(np.abs(reference[usable])), abs=1.0)
    assert summary["max_implied_steering_deg"] > math.degrees(sc.limits.phi_max)  # the known low-speed excess
    dt = float(np.median(np.diff(traj.t)))
    beyond = np.abs(reference) > math.degrees(sc.limits.phi_max)
    assert summary["time_beyond_phi_max"] == pytest.approx(beyond[usable].sum() * dt, abs=3 * dt)
    assert summary["time_of_max_implied_steering"] < 0.5
    line = runner.one_line(summary)
    assert f"implied steering up to {summary['max_implied_steering_deg']:.1f} deg" in line
    assert "beyond phi_max 70 deg" in line


def test_steering_report_of_a_run_that_stays_within_phi_max():
    t = np.linspace(0.0, 1.0, 11)
    report = steering.steering_report(t, np.full(11, 2.0), np.full(11, 0.5), 1.0, math.radians(30.0))
    assert report["max_implied_steering_deg"] == pytest.approx(math.degrees(math.atan(0.25)))
    assert report["time_beyond_phi_max"] == 0.0
    report = steering.steering_report(t, np.where(t < 0.45, 0.1, 2.0), np.full(11, 0.5), 1.0, math.radians(30.0))
    assert report["time_beyond_phi_max"] == pytest.approx(0.45)  # 5 records beyond, trapezoid edges
