"""The planner-comparison metrics of one run, each against an independent computation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ntrailer_sym import metrics, runner
from ntrailer_sym.integrate import Trajectory
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.layout import state_names
from ntrailer_sym.scenario import parse, read_toml
from ntrailer_sym.variant import Variant

ROBOTS = PROJECT_ROOT / "scenarios" / "maps"


def _scenario(n: int, lines: list | None = None):
    doc = read_toml(ROBOTS / f"robot_n{n}.toml")
    doc["lines"] = lines or []
    doc["target"]["position"] = [40.0, 0.0]
    return parse(doc, f"robot_n{n}")


def _trajectory(sc, t: np.ndarray, x: np.ndarray, outcome: str = "converged") -> Trajectory:
    size = len(t)
    zeros = np.zeros(size)
    variant = sc.variant if sc else Variant.single(0, 0, 0)
    return Trajectory(variant, state_names(sc.robot.trailers), t, x, zeros + 1.0, zeros,
                      zeros, zeros, zeros + 1.0, zeros + 0.01, outcome, size, 0, float(t[-1]), wall_time=0.25)


def _states(x0, y0, thetas, v, w=None) -> np.ndarray:
    thetas = np.atleast_2d(np.asarray(thetas, float).T).T if np.ndim(thetas) > 1 else np.asarray(thetas)[:, None]
    w = np.zeros_like(v) if w is None else w
    return np.column_stack([x0, y0, thetas, v, w])


def test_circle_arc_has_curvature_one_over_radius_and_length_radius_times_angle():
    sc = _scenario(0)
    R, sweep = 20.0, 1.5 * math.pi
    phi = np.linspace(0.0, sweep, 4001)
    x = _states(R * np.cos(phi), R * np.sin(phi), phi + math.pi / 2, np.full_like(phi, 2.0))
    m = metrics.run_metrics(sc, _trajectory(sc, phi * 10.0, x), planning_time=0.0, simulation_time=0.0)
    assert m["path_length"] == pytest.approx(R * sweep, rel=1e-5)
    assert m["curvature_max"] == pytest.approx(1.0 / R, rel=0.02)
    assert m["curvature_mean"] == pytest.approx(1.0 / R, rel=0.01)


def test_straight_run_reversing_has_no_curvature_and_one_cusp():
    sc = _scenario(0)
    s = np.concatenate([np.linspace(-10.0, 10.0, 201), np.linspace(10.0, 0.0, 101)[1:]])
    v = np.concatenate([np.full(201, 1.0), np.full(100, -1.0)])
    v[200] = 0.0
    m = metrics.run_metrics(sc, _trajectory(sc, np.arange(len(s)) * 0.1, _states(s, 0 * s, 0 * s, v)),
                            planning_time=0.0, simulation_time=0.0)
    assert m["curvature_max"] == pytest.approx(0.0, abs=1e-9)
    assert m["cusps"] == 1
    assert m["path_length"] == pytest.approx(30.0)


def test_cusps_count_sign_changes_outside_the_dead_band():
    v = np.array([0.0, 1.0, 2.0, -1.0, -2.0, 0.0, 0.0, 3.0, 1e-6, -1e-6, 2.0, -0.5])
    # signs outside |v| < 1e-3 v_max: + + - - + + -  -> 3 changes (the tiny +-1e-6 are a stop)
    assert metrics.cusps(v, v_max=5.0) == 3
    assert metrics.cusps(np.zeros(5), v_max=5.0) == 0


def test_clearance_against_walls_and_a_segment_by_hand():
    """Car (half length A = 2.8, half width B = 1.7) along y = 0 from x = -10 to 10 at a constant
    speed in a 60 x 60 workspace: clearance = 60 - 2.8 - |x| (the side walls are nearer than the
    top), smallest 47.2, time average 57.2 - mean |x| = 52.2; with a long segment at y = 10 the
    clearance is 10 - 1.7 = 8.3 throughout."""
    t = np.linspace(0.0, 20.0, 2001)
    xs = -10.0 + t
    states = _states(xs, 0 * xs, 0 * xs, np.full_like(xs, 1.0))
    sc = _scenario(0)
    m = metrics.run_metrics(sc, _trajectory(sc, t, states), planning_time=0.0, simulation_time=0.0)
    assert m["clearance_min"] == pytest.approx(47.2, abs=1e-9)
    assert m["clearance_mean"] == pytest.approx(52.2, abs=0.02)
    walled = _scenario(0, [{"from": [-30.0, 10.0], "to": [30.0, 10.0]}])
    m = metrics.run_metrics(walled, _trajectory(walled, t, states), planning_time=0.0, simulation_time=0.0)
    assert m["clearance_min"] == pytest.approx(8.3, abs=1e-9)
    assert m["clearance_mean"] == pytest.approx(8.3, abs=1e-9)


def test_largest_hitch_angle_success_time_and_compute_times():
    sc = _scenario(2)
    t = np.linspace(0.0, 10.0, 1001)
    th0 = 0.1 * t
    th1 = th0 - 0.3 * np.sin(t)
    th2 = th1 + 0.5 * np.sin(2 * t)  # hitch 2 bends up to 0.5 rad
    x = np.column_stack([np.cos(th0) * t, np.sin(th0) * t, th0, th1, th2, np.ones_like(t), 0.1 * np.ones_like(t)])
    m = metrics.run_metrics(sc, _trajectory(sc, t, x), planning_time=0.125, simulation_time=2.5)
    assert m["hitch_angle_max_deg"] == pytest.approx(math.degrees(0.5), rel=1e-4)
    assert m["success"] is True and m["time_to_target"] == pytest.approx(10.0)
    assert (m["planning_time"], m["simulation_time"]) == (0.125, 2.5)
    stalled = metrics.run_metrics(sc, _trajectory(sc, t, x, "stalled"), planning_time=0.0, simulation_time=0.0)
    assert stalled["success"] is False and stalled["time_to_target"] is None
    car = _scenario(0)
    assert metrics.run_metrics(car, _trajectory(car, t, x[:, [0, 1, 2, 5, 6]]), planning_time=0.0,
                               simulation_time=0.0)["hitch_angle_max_deg"] is None


def test_summary_json_carries_every_metric():
    sc = _scenario(0)
    t = np.linspace(0.0, 5.0, 51)
    x = _states(t, 0 * t, 0 * t, np.ones_like(t))
    summary = runner.summarize(sc, _trajectory(sc, t, x), {"planning_time": 0.5})
    assert set(metrics.METRIC_KEYS) <= set(summary)
    assert summary["planning_time"] == 0.5 and summary["simulation_time"] == 0.25


def test_mean_clearance_of_a_short_run_weighs_each_record_by_its_instants():
    """Three records unevenly spaced in time: the time average (trapezoidal rule over the evenly
    spaced instants) takes at each instant the record at or after it (clearance 60 - 2.8 - |x|
    by hand)."""
    t = np.array([0.0, 1.0, 10.0])
    xs = np.array([-10.0, -9.0, 0.0])
    sc = _scenario(0)
    m = metrics.run_metrics(sc, _trajectory(sc, t, _states(xs, 0 * xs, 0 * xs, np.ones(3))),
                            planning_time=0.0, simulation_time=0.0)
    instants = np.linspace(0.0, 10.0, metrics.MEAN_CLEARANCE_SAMPLES)
    by_hand = [60.0 - 2.8 - abs(xs[next(k for k in range(3) if t[k] >= s)]) for s in instants]
    assert m["clearance_mean"] == pytest.approx(float(np.trapezoid(by_hand, instants) / 10.0), abs=1e-9)
