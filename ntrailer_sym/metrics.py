"""The numbers motion planners are compared on, for one recorded run (docs/maps.md).

A pure function of the scenario, the trajectory and the compute times, so that summary.json,
sweep rows and the fields tables report the same definitions. Clearances come from
``geometry`` (true distances of the protective rectangles, independent of the barrier
functions; ``clearance`` prunes the pairs that cannot be nearest); the rest from the recorded states alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import clearance, geometry
from .integrate import Trajectory
from .scenario import Scenario

CURVATURE_SPACING = 0.1  # curvature is measured over path pieces of this many tractor lengths l0
CUSP_DEADBAND = 1e-3  # |v| below this share of v_max has no sign (a stop is not a cusp)
MEAN_CLEARANCE_SAMPLES = 250  # the mean clearance is taken at this many instants evenly spaced in time

METRIC_KEYS = ("success", "time_to_target", "path_length", "curvature_max", "curvature_mean", "clearance_min",
               "clearance_mean", "cusps", "hitch_angle_max_deg", "planning_time", "simulation_time")


def path_curvature(xy: np.ndarray, spacing: float) -> tuple[float | None, float | None]:
    """(largest, mean) curvature of the polyline ``xy`` (T, 2): the path resampled every
    ``spacing`` of arc length, each turn between consecutive chords divided by ``spacing``.
    A turn is folded into [-90, 90] deg: a reversal (cusp) turns the tangent line by 0, not
    180 deg, so cusps are counted separately and do not count as curvature. None when the
    path is shorter than two pieces."""
    step = np.hypot(*np.diff(xy, axis=0).T)
    keep = np.concatenate([[True], step > 0.0])
    xy, s = xy[keep], np.concatenate([[0.0], np.cumsum(step[step > 0.0])])
    if len(s) < 2 or s[-1] < 2.0 * spacing:
        return None, None
    at = np.arange(0.0, s[-1] + 1e-12 * s[-1], spacing)
    pts = np.column_stack([np.interp(at, s, xy[:, 0]), np.interp(at, s, xy[:, 1])])
    chord = np.diff(pts, axis=0)
    angle = np.arctan2(chord[:, 1], chord[:, 0])
    turn = (np.diff(angle) + math.pi) % (2.0 * math.pi) - math.pi
    turn = np.where(turn > math.pi / 2, turn - math.pi, np.where(turn < -math.pi / 2, turn + math.pi, turn))
    kappa = np.abs(turn) / spacing
    return float(kappa.max()), float(kappa.mean())


def cusps(v: np.ndarray, v_max: float) -> int:
    """Sign changes of v, ignoring |v| < CUSP_DEADBAND v_max (a stop, or noise around one)."""
    signs = np.sign(v[np.abs(v) >= CUSP_DEADBAND * v_max])
    return int(np.count_nonzero(signs[1:] != signs[:-1]))


def _samples(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(distinct record rows, their trapezoidal weights) of the mean clearance: MEAN_CLEARANCE_SAMPLES
    evenly spaced instants (the record at or after each), so its cost is bounded whatever the run's length."""
    t = traj.t
    if len(t) == 1 or t[-1] <= t[0]:
        idx, share = np.zeros(1, dtype=int), np.ones(1)
    else:
        idx = np.minimum(np.searchsorted(t, np.linspace(t[0], t[-1], MEAN_CLEARANCE_SAMPLES)), len(t) - 1)
        share = np.ones(len(idx))
        share[[0, -1]] = 0.5
    rows, where = np.unique(idx, return_inverse=True)  # a short run's records are sampled many times
    return rows, np.bincount(where, weights=share)


def _robot(scenario: Scenario) -> geometry.RobotGeometry:
    rb = scenario.robot
    return geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)


def _mean_clearance(scenario: Scenario, traj: Trajectory, robot: geometry.RobotGeometry) -> float:
    """Time average of the per-instant clearance by the trapezoidal rule over the ``_samples``."""
    rows, weight = _samples(traj)
    per = clearance.trajectory_clearance(traj.x[rows], robot, scenario.ellipse_array(), scenario.line_array(),
                                         *scenario.workspace).per_record
    return float(np.dot(per, weight) / weight.sum())


BATCH_PAIRS = 1_000_000  # (record, body, obstacle) pairs per chunk of ``mean_clearances``' one evaluation


def batch_clearances(runs: Sequence[tuple[Scenario, Trajectory]]) -> list[tuple[float, float] | None]:
    """(``clearance_min``, ``clearance_mean``) of many runs (None for moving obstacles or several
    trains), those of one geometry (robot, obstacles, walls) evaluated together: the smallest
    clearances pruned together (``clearance.min_trajectory_clearances``), the mean clearances' samples
    in one pruned evaluation.  Each value equals its run's own (the per-record clearance does not
    depend on which records share the evaluation), for a fraction of the calls.  Lockstep batches
    use it for their runs."""
    out: list[tuple[float, float] | None] = [None] * len(runs)
    groups: dict[tuple, list[int]] = {}
    for k, (sc, traj) in enumerate(runs):
        if sc.is_moving or len(sc.trains) != 1 or not np.all(np.isfinite(traj.x)):
            continue
        rb = sc.robot
        key = tuple(np.asarray(v, dtype=float).tobytes() for v in
                    (rb.lengths, rb.half_lengths, rb.half_width, sc.ellipse_array(), sc.line_array(), sc.workspace))
        groups.setdefault(key, []).append(k)
    for members in groups.values():
        sc = runs[members[0]][0]
        robot = _robot(sc)
        ell, seg = sc.ellipse_array(), sc.line_array()
        smallest = clearance.min_trajectory_clearances([runs[k][1].x for k in members], robot, ell, seg,
                                                       *sc.workspace)
        samples = [_samples(runs[k][1]) for k in members]
        X = np.concatenate([runs[k][1].x[rows] for k, (rows, _) in zip(members, samples)])
        pairs = robot.lengths.shape[0] * max(1, ell.reshape(-1, 4).shape[0] + seg.reshape(-1, 4).shape[0])
        per = clearance.trajectory_clearance(X, robot, ell, seg, *sc.workspace,
                                             chunk=max(64, BATCH_PAIRS // pairs), narrow=False).per_record
        ends = np.cumsum([0] + [len(rows) for rows, _ in samples])
        for k, low, (_, weight), a, b in zip(members, smallest, samples, ends[:-1], ends[1:]):
            out[k] = (float(low), float(np.dot(per[a:b], weight) / weight.sum()))
    return out


def run_metrics(scenario: Scenario, traj: Trajectory, *, planning_time: float, simulation_time: float,
                clearances: tuple[float, float] | None = None) -> dict:
    """METRIC_KEYS of one run (lengths in scenario units, curvature in 1/unit, times in s).
    Clearances are None for moving obstacles (their positions are not in the static arrays).
    ``clearances``: this run's (smallest, mean), computed already (``batch_clearances``)."""
    x = traj.x
    n = scenario.robot.trailers
    success = traj.outcome == "converged"
    xy = x[:, :2]
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    kmax, kmean = path_curvature(xy, CURVATURE_SPACING * scenario.robot.tractor_length)
    if scenario.is_moving:
        cmin = cmean = None
    elif clearances is not None:
        cmin, cmean = clearances
    else:
        robot = _robot(scenario)
        cmin = float(clearance.min_trajectory_clearance(x, robot, scenario.ellipse_array(), scenario.line_array(),
                                                       *scenario.workspace))
        cmean = _mean_clearance(scenario, traj, robot)
    thetas = x[:, 2: 3 + n]
    hitch = float(np.degrees(np.max(np.abs(np.diff(thetas, axis=1))))) if n > 0 else None
    return {"success": success, "time_to_target": float(traj.t_end) if success else None, "path_length": length,
            "curvature_max": kmax, "curvature_mean": kmean, "clearance_min": cmin, "clearance_mean": cmean,
            "cusps": cusps(x[:, -2], scenario.limits.v_max), "hitch_angle_max_deg": hitch,
            "planning_time": float(planning_time), "simulation_time": float(simulation_time)}
