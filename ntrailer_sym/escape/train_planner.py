"""A train-aware path for the tractor: hybrid A* over short arcs of the tractor's hitch
point, with every trailer carried along by the kinematics (1) and every body kept clear of
the obstacles, so that a path through staggered gaps is one the trailers can follow too.

Why: ``route.plan`` knows the train only through its width and its off-tracking; a long
train pulled along such a route behaves like a rope and wraps a wall end (most stalls of 8-
and 12-trailer trains between walls with gaps). Here the search simulates the whole train:
a node is a pose of all bodies, a child the train after an arc of ``ARC`` units of the
tractor's hitch point at one of ``CURVATURES`` (kinematics in arc length: the hitch point
moves at unit speed, so theta_0' = kappa and theta_i' = sin(theta_(i-1) - theta_i)
prod_(k<i) cos(theta_(k-1) - theta_k) / l_i), dropped where a body comes within ``margin``
of an obstacle (each protective rectangle covered by three discs, distances from a fine
clearance grid) or a hitch bends beyond ``BEND_FRACTION`` theta_max. The result is only a
path: the escape strategy (``train_path``) tracks it with ordinary LbCS legs (every barrier kept), so the
collision guarantee does not depend on this module.
"""


from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import geometry, route
from .progress import ProgressField

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]

ARC = 3.0  # length of one arc of the tractor's hitch point (workspace units)
SUBSTEP = 0.5  # RK4 step along the arc; bodies are checked after each
CURVATURES = (0.0, 0.03, -0.03, 0.07, -0.07, 0.15, -0.15)  # 1/units, capped at tan(phi_max)/l0
BEND_FRACTION = 0.75  # hitch angles kept below this fraction of theta_max
GRID_SPACING = 0.5  # clearance grid for the bodies' discs
TURN_COST = 2.0  # g: arc length x (1 + this x |kappa|) + CHANGE_COST x |change of kappa|
CHANGE_COST = 4.0
HEURISTIC_WEIGHT = 2.0  # f = g + this x the tractor's geodesic distance to the target
KEY_CELL = 1.5  # node identity: the tractor's cell, its heading sector and the last body's cell
KEY_SECTOR = math.radians(15.0)
KEY_BODY_CELL = 5.0
BATCH = 16  # nodes expanded together (one vectorised step for all their arcs)


@dataclass(frozen=True)
class TrainPath:
    """The poses (k, n + 3) of x0, y0, theta_0..theta_n every ``ARC`` units of the tractor's
    hitch point's path (the first: the start)."""

    poses: np.ndarray

    @property
    def points(self) -> tuple[Point2, ...]:
        """The tractor's centre at each pose."""
        return tuple((float(x), float(y)) for x, y in self.poses[:, :2])


@dataclass(frozen=True)
class TrainSearchReport:
    expansions: int
    nodes: int
    compute_time: float
    found: bool


def _derivative(q: np.ndarray, kappa: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """d q / d s for poses q (P, n + 3) driven with curvatures kappa (P,), s the hitch point's
    arc length; kinematics (1) with v = 1 and omega = kappa."""
    th = q[:, 2:]
    c0, s0 = np.cos(th[:, 0]), np.sin(th[:, 0])
    half = 0.5 * lengths[0]
    d = np.empty_like(q)
    d[:, 0] = c0 - half * kappa * s0
    d[:, 1] = s0 + half * kappa * c0
    d[:, 2] = kappa
    if th.shape[1] > 1:
        diff = th[:, :-1] - th[:, 1:]
        chain = np.cumprod(np.concatenate([np.ones((len(q), 1)), np.cos(diff[:, :-1])], axis=1), axis=1)
        d[:, 3:] = np.sin(diff) * chain / lengths[1:]
    return d


def rk4_arc(q: np.ndarray, kappa: np.ndarray, lengths: np.ndarray, ds: float) -> np.ndarray:
    k1 = _derivative(q, kappa, lengths)
    k2 = _derivative(q + 0.5 * ds * k1, kappa, lengths)
    k3 = _derivative(q + 0.5 * ds * k2, kappa, lengths)
    k4 = _derivative(q + ds * k3, kappa, lengths)
    return q + ds / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class ClearanceLookup:
    """Bilinear lookup in a clearance grid (distance to the nearest obstacle or wall)."""

    def __init__(self, scenario: Scenario, cap: float) -> None:
        self.xs, self.ys, self.dist = route.clearance_grid(scenario, cap, spacing=GRID_SPACING)
        self.usable = min(len(self.xs), len(self.ys)) >= 2  # a workspace under a cell or two: no plan
        self.h = float(self.xs[1] - self.xs[0]) if self.usable else GRID_SPACING

    def __call__(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        fx = np.clip((px - self.xs[0]) / self.h, 0.0, len(self.xs) - 1.000001)
        fy = np.clip((py - self.ys[0]) / self.h, 0.0, len(self.ys) - 1.000001)
        ix, iy = fx.astype(int), fy.astype(int)
        ax, ay = fx - ix, fy - iy
        d = self.dist
        return ((1 - ay) * ((1 - ax) * d[iy, ix] + ax * d[iy, ix + 1])
                + ay * ((1 - ax) * d[iy + 1, ix] + ax * d[iy + 1, ix + 1]))


def _discs(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Offsets along each body's axis (bodies, 3) of three discs covering its protective
    rectangle, and their radius per body."""
    a = np.asarray(scenario.robot.half_lengths, dtype=float)
    b = scenario.robot.half_width
    offsets = a[:, None] * np.array([-2.0 / 3.0, 0.0, 2.0 / 3.0])
    return offsets, np.hypot(a / 3.0, b)


def _disc_centres(q: np.ndarray, lengths: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, ...]:
    """Disc centres (P, bodies, 3) in x and y, and the body centres (P, bodies)."""
    x = np.concatenate([q, np.zeros((len(q), 2))], axis=1)
    cx, cy, th = geometry.body_centres(x, lengths)
    return (cx[..., None] + offsets * np.cos(th)[..., None], cy[..., None] + offsets * np.sin(th)[..., None], cx, cy)


def plan(scenario: Scenario, pose: np.ndarray, field: ProgressField, *, margin: float, goal: float,
         tail: float = math.inf, max_expansions: int,
         grids: dict[float, ClearanceLookup] | None = None) -> tuple[TrainPath | None, TrainSearchReport]:
    """Weighted A* from ``pose`` (x0, y0, theta_0..theta_n) until the tractor is within
    ``goal`` (geodesic distance) of the target and the last body within the train's length +
    ``tail`` (the train strung out behind the tractor, not still wrapped round an obstacle);
    every body keeps ``margin`` beyond its discs; at most ``max_expansions`` nodes expanded.
    ``grids``: clearance grids by cap, kept across the plans of one scenario (each costs up to
    a few tenths of a second on ellipse maps)."""
    clock = time.perf_counter()
    lengths = np.asarray(scenario.robot.lengths, dtype=float)
    n = len(lengths) - 1
    offsets, radius = _discs(scenario)
    need = radius[:, None] + margin  # (bodies, 1)
    cap = float(need.max()) + 1.0
    grids = {} if grids is None else grids
    if cap not in grids:
        grids[cap] = ClearanceLookup(scenario, cap)
    clearance = grids[cap]
    if not clearance.usable:
        return None, TrainSearchReport(0, 0, time.perf_counter() - clock, False)
    bend = BEND_FRACTION * scenario.limits.theta_max
    kmax = math.tan(scenario.limits.phi_max) / lengths[0]
    kappas = np.array([k for k in CURVATURES if abs(k) <= kmax])
    steps = max(1, int(round(ARC / SUBSTEP)))
    ds = ARC / steps
    sectors = int(round(2.0 * math.pi / KEY_SECTOR))
    train = float(lengths.sum())

    def keys(q: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> list[tuple[int, ...]]:
        cols = [np.floor(q[:, 0] / KEY_CELL), np.floor(q[:, 1] / KEY_CELL), np.rint(q[:, 2] / KEY_SECTOR) % sectors,
                np.floor(cx[:, -1] / KEY_BODY_CELL), np.floor(cy[:, -1] / KEY_BODY_CELL)]
        return [tuple(r) for r in np.stack(cols, axis=1).astype(np.int64).tolist()]

    def scores(q: np.ndarray, cx: np.ndarray, cy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(heuristic, at the goal?) per pose."""
        tractor = field.at(q[:, 0], q[:, 1])
        return tractor, (tractor <= goal) & (field.at(cx[:, -1], cy[:, -1]) <= train + tail)

    start = np.asarray(pose, dtype=float)[None]
    cx0, cy0, _ = geometry.body_centres(np.concatenate([start, np.zeros((1, 2))], axis=1), lengths)
    h0, goal0 = scores(start, cx0, cy0)
    poses = [start[0]]
    parent = [-1]
    kappa_of = [0.0]
    g = [0.0]
    heap = [(HEURISTIC_WEIGHT * float(h0[0]), 0)]
    seen = set(keys(start, cx0, cy0))
    expansions = 0
    found = 0 if goal0[0] else -1
    nk = len(kappas)
    while heap and found < 0 and expansions < max_expansions:
        batch = [heapq.heappop(heap)[1] for _ in range(min(BATCH, len(heap), max_expansions - expansions))]
        expansions += len(batch)
        q = np.repeat(np.array([poses[k] for k in batch]), nk, axis=0)
        kap = np.tile(kappas, len(batch))
        ok = np.ones(len(q), dtype=bool)
        for _ in range(steps):
            q = rk4_arc(q, kap, lengths, ds)
            if n:
                ok &= np.all(np.abs(q[:, 2:-1] - q[:, 3:]) < bend, axis=1)
            px, py, cx, cy = _disc_centres(q, lengths, offsets)
            ok &= np.all(clearance(px, py) >= need, axis=(1, 2))
            if not ok.any():
                break
        if not ok.any():
            continue
        live = np.flatnonzero(ok)
        q, cx, cy = q[live], cx[live], cy[live]
        h_all, goal_all = scores(q, cx, cy)
        for j, kk in enumerate(keys(q, cx, cy)):
            if kk in seen:
                continue
            seen.add(kk)
            k = batch[live[j] // nk]
            kj = float(kap[live[j]])
            cost = g[k] + ARC * (1.0 + TURN_COST * abs(kj)) + CHANGE_COST * abs(kj - kappa_of[k])
            poses.append(q[j].copy())
            parent.append(k)
            kappa_of.append(kj)
            g.append(cost)
            if goal_all[j]:
                found = len(poses) - 1
                break
            heapq.heappush(heap, (cost + HEURISTIC_WEIGHT * float(h_all[j]), len(poses) - 1))
    report = TrainSearchReport(expansions, len(poses), time.perf_counter() - clock, found >= 0)
    if found < 0:
        return None, report
    chain = []
    k = found
    while k >= 0:
        chain.append(poses[k])
        k = parent[k]
    chain.reverse()
    return TrainPath(np.array(chain)), report
