"""Lookahead search after the escape strategy fails: try changed legs from earlier
checkpoints in simulation, keep the run that gets the whole train farthest, repeat.

The escape strategy (``escape.follow``) tracks a route whose shape knows the train only
through its width and its off-tracking, with the scenario's obstacle weights; where its
forward legs cannot bring the trailers through (a long train in a gap or a corridor mouth
reached at an angle, a corridor whose sides' repulsion holds the tractor at the mouth) it
stalls. The model is deterministic, so the run can look ahead:

- *checkpoints*: the starts of legs about 0.5, 1 and 2 train lengths back along the
  tractor's path from where the run ended (the first search starts from the run cut at its
  first stall), then 3, 4.5 and 6 if those give nothing better;
- from each, *rollouts* (``Variant``): the strategy again with one or two things changed,
  without replans, up to a time horizon: obstacle weights times 0.1 or 0.01, passage runs of
  1-2 train lengths, tighter tracking, a detour leg first to a point on a ring around the
  tractor (with the scenario's weights or 0.1 of them);
- a rollout that reaches the target ends the search. Otherwise the one whose train ends
  closest to the target (the sum over all bodies of their geodesic distance to it on the
  free grid, ``ProgressField``) replaces the run from its checkpoint on, if that is closer
  than the run's end, and the search goes on from there. A detour that brings the train half
  a train length closer (per body) is taken at once.

Every rollout is an ordinary sequence of LbCS legs (every barrier, L non-increasing within
each leg; a weaker obstacle weight is still a positive one), so the run that is kept is as
collision-free as any escape run; rollouts that are not kept are discarded simulations
(their count and compute time are reported). The search only starts where the escape
strategy failed, so runs that reach the target without it are unchanged. It is bounded by
``[escape] search_rollouts`` rollouts (0: off).
"""

from __future__ import annotations

import heapq
import math
import time
from collections import deque
from dataclasses import dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from . import geometry

if TYPE_CHECKING:
    from .escape import Drive, EscapeOptions
    from .integrate import IntegrationOptions
    from .scenario import Scenario

Point2 = tuple[float, float]

DIRECTIONS = 12  # detour points per ring around the tractor
RINGS = (1.0, 2.0)  # ring radii, in units of max(turn_reach, 2 switch_radius), capped at the leg bound
CHECKPOINT_BACK = ((0.5, 1.0, 2.0), (3.0, 4.5, 6.0))  # checkpoints this many train lengths back along the
# tractor's path from where the run ended; the second set when the first gave nothing better
CHECKPOINT_UNIT = 15.0  # ... but a length of at least this (room for a short train to line up)
HORIZON_FACTOR = 2.0  # a rollout runs at most this many times the free-speed time of its checkpoint's
HORIZON_MIN = 60.0  # geodesic distance (distance / v_max), and at least this many seconds
RUN_FACTORS = (1.0, 1.5, 2.0)  # passage runs tried, in train lengths (+ the width): a train lined up
# over its length before a gap or corridor enters it without a trailer cutting the corner
TRACKINGS = ("ahead", "close", "corners")
CLOSE_SWITCH = 2.0  # "close" tracking: switch radius and lookahead (workspace units)
CLOSE_AHEAD = 8.0
WEAKER = (0.1, 0.01)  # obstacle weights tried, over the scenario's: weaker repulsion lets the
# train into a passage whose sides would otherwise hold it at the mouth (every barrier is kept)
ENOUGH = 0.5  # a rollout ending this many train lengths closer (every body, on average) is taken at once
MAX_ROUNDS = 12
PROGRESS_TOL = 0.5  # a kept rollout must end at least this much closer (sum of geodesic distances)


@dataclass(frozen=True)
class ProgressField:
    """Geodesic distance to the target over the grid cells a body's centre can occupy
    (clearance >= the half width), 8-connected steps; other cells take the value of their
    nearest free cell."""

    xs: np.ndarray
    ys: np.ndarray
    distance: np.ndarray  # (ny, nx); inf where the target cannot be reached

    def at(self, px: np.ndarray, py: np.ndarray) -> np.ndarray:
        h = float(self.xs[1] - self.xs[0])
        ix = np.clip(np.rint((np.asarray(px) - self.xs[0]) / h).astype(int), 0, len(self.xs) - 1)
        iy = np.clip(np.rint((np.asarray(py) - self.ys[0]) / h).astype(int), 0, len(self.ys) - 1)
        return self.distance[iy, ix]

    def train_cost(self, scenario: Scenario, x: np.ndarray) -> float:
        """Sum over the tractor and the trailers of their centres' geodesic distance to the target."""
        cx, cy, _ = geometry.body_centres(x, scenario.robot.lengths)
        return float(np.sum(self.at(cx, cy)))


def progress_field(scenario: Scenario) -> ProgressField:
    from . import route

    half = scenario.robot.half_width
    xs, ys, dist = route.clearance_grid(scenario, 2.0 * half + 1.0)
    h = float(xs[1] - xs[0]) if len(xs) > 1 else 1.0
    free = dist >= half
    ny, nx_ = dist.shape
    n_cells = ny * nx_
    idx = np.arange(n_cells).reshape(ny, nx_)
    rows, cols, cost = [], [], []
    for off, step, ok in route.grid_steps(free):
        a = np.flatnonzero(ok)
        rows.append(a)
        cols.append(a + off)
        cost.append(np.full(len(a), h * step))
    graph = csr_matrix((np.concatenate(cost), (np.concatenate(rows), np.concatenate(cols))), shape=(n_cells, n_cells))
    tx, ty = scenario.target
    # the target's cell, or the free cell nearest to it
    _, near = distance_transform_edt(~free, return_indices=True)
    jx = int(np.clip(round((tx - xs[0]) / h), 0, nx_ - 1))
    jy = int(np.clip(round((ty - ys[0]) / h), 0, ny - 1))
    source = int(idx[near[0][jy, jx], near[1][jy, jx]])
    d = dijkstra(graph, directed=False, indices=source).reshape(ny, nx_)
    # cells no body centre can occupy: the value of the nearest free cell
    d = d[near[0], near[1]]
    return ProgressField(xs, ys, d)


@dataclass(frozen=True)
class SearchReport:
    rollouts: int  # rollouts simulated
    kept: int  # rounds whose best rollout replaced the run
    compute_time: float  # wall seconds of the search (rollouts and the field)
    reached: bool


def _train_length(scenario: Scenario) -> float:
    return float(sum(scenario.robot.lengths))


def _failed_legs(drive: Drive) -> int:
    """Legs up to and including the one that first stalled (all legs if none stalled): the
    replans after a stall only wedge the train further, so the search starts from there."""
    if not drive.stalls:
        return len(drive.pieces)
    t = drive.stalls[0].t
    ends = [p.t[-1] for p in drive.pieces]
    return next((k + 1 for k, e in enumerate(ends) if e >= t - 1e-9), len(drive.pieces))


def _checkpoints(scenario: Scenario, drive: Drive, backs: tuple[float, ...]) -> list[int]:
    """Legs whose start lies about ``backs`` train lengths (at least CHECKPOINT_UNIT) back
    along the tractor's path from where the run ended: the latest first."""
    starts = np.array([[float(x[0]), float(x[1])] for _, x in drive.leg_starts()])
    if not len(starts):
        return []
    end = np.array([float(drive.x[0]), float(drive.x[1])])
    path = np.concatenate([starts, end[None]])
    back = np.concatenate([np.cumsum(np.hypot(*np.diff(path, axis=0).T)[::-1])[::-1], [0.0]])[:-1]
    unit = max(_train_length(scenario), CHECKPOINT_UNIT)
    chosen: list[int] = []
    for k in backs:
        leg = int(np.argmin(np.abs(back - k * unit)))
        if leg not in chosen:
            chosen.append(leg)
    return chosen


def _detours(scenario: Scenario, x: np.ndarray, bound: float, switch_radius: float) -> list[Point2]:
    """Points on rings around the tractor (headings relative to the tractor's), inside the
    walls with the half width + 1 to spare and at least that far from every obstacle."""
    from . import route

    unit = max(route.turn_reach(scenario), 2.0 * switch_radius)
    px, py, th = float(x[0]), float(x[1]), float(x[2])
    eta1, eta2 = scenario.workspace
    room = scenario.robot.half_width + 1.0
    out: list[Point2] = []
    for ring in RINGS:
        r = min(ring * unit, bound)
        for k in range(DIRECTIONS):
            a = th + 2.0 * math.pi * k / DIRECTIONS
            p = (px + r * math.cos(a), py + r * math.sin(a))
            if abs(p[0]) > eta1 - room or abs(p[1]) > eta2 - room:
                continue
            near = route.obstacle_distances(scenario, p)
            if len(near) and near.min() < room:
                continue
            if not route.segment_clear(scenario, (px, py), p, scenario.robot.half_width):
                continue  # behind an obstacle: the leg would only stall against it
            out.append(p)
    return out


@dataclass(frozen=True)
class Variant:
    """One rollout's choice: a detour leg first, the passage runs of its plans, how it tracks."""

    detour: Point2 | None = None
    run: float | None = None  # route.plan's passage runs (None: the default)
    tracking: str = "ahead"  # "ahead": legs aimed beyond the corners (the default strategy);
    # "close": small switch radius and lookahead; "corners": legs aimed at the corners themselves
    weight: float = 1.0  # the legs' obstacle weights over the scenario's (escape.with_target)


def _variants(scenario: Scenario, x: np.ndarray, bound: float, esc: EscapeOptions) -> list[Variant]:
    """The tries at one checkpoint, the cheap strategy changes first, then the detours."""
    length = _train_length(scenario) + 2.0 * scenario.robot.half_width
    runs = [None, *(length * f for f in RUN_FACTORS)]
    weaker = [Variant(None, run, "ahead", w) for w in WEAKER for run in (None, runs[2])]
    out = [Variant(None, run, tracking) for tracking in TRACKINGS for run in runs][1:]
    both = [Variant(None, run, tracking, WEAKER[0]) for tracking in TRACKINGS[1:] for run in runs]
    detours = _detours(scenario, x, bound, esc.switch_radius)
    return weaker + out + both + [Variant(p) for p in detours] + [Variant(p, weight=WEAKER[0]) for p in detours]


def _tracking(esc: EscapeOptions, tracking: str) -> EscapeOptions:
    if tracking == "close":
        return replace(esc, switch_radius=min(esc.switch_radius, CLOSE_SWITCH),
                       lookahead=min(esc.lookahead, CLOSE_AHEAD))
    return esc


def _rollout(drive: Drive, variant: Variant, scenario: Scenario, module: ModuleType, params: np.ndarray,
             options: IntegrationOptions, esc: EscapeOptions, horizon_end: float) -> Drive:
    """From ``drive`` (a prefix): a leg to the variant's detour (if any), then the escape
    strategy from there as the variant says, without replans, until ``horizon_end``
    (simulated seconds) at most."""
    from . import escape, route

    limited = replace(options, t_final=min(options.t_final, horizon_end))
    bound = escape.leg_bound(scenario)
    detour, run = variant.detour, variant.run
    esc = _tracking(esc, variant.tracking)
    drive.kind = "search"
    drive.careful = variant.tracking == "corners"
    if detour is not None:
        leg = drive.leg(module, scenario, params, replace(limited, stall_time=esc.stall_time), detour,
                        esc.switch_radius, False, variant.weight)
        if leg is None or leg.outcome != "converged":
            return drive
        drive.kind = "reached"
    here = (float(drive.x[0]), float(drive.x[1]))
    clock = time.perf_counter()
    plan = escape._plan(scenario, esc.margin, 0, here, run)
    drive.planning += time.perf_counter() - clock
    corners = plan.waypoints if plan else (tuple(scenario.target),)
    waypoints = deque(route.subdivide(here, corners, escape._piece(bound, esc.switch_radius)))
    drive.routes.append((drive.t, here, tuple(waypoints)))
    return escape.follow(drive, scenario, module, params, limited, esc, waypoints, max_replans=0, run=run,
                         weight=variant.weight)


def search(drive: Drive, scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
           esc: EscapeOptions, rollouts: int) -> tuple[Drive, SearchReport]:
    """Greedy lookahead from ``drive`` (a run that did not reach the target); at most
    ``rollouts`` rollouts. Returns the run to keep (``drive`` itself if nothing beat it)."""
    from . import escape

    clock = time.perf_counter()
    field = progress_field(scenario)
    v_max = scenario.limits.v_max
    bound = escape.leg_bound(scenario)
    # the search starts from the run cut at its first stall, and keeps the whole run (with its
    # replans) if it finds nothing that ends closer
    best = drive.prefix(_failed_legs(drive))
    best_cost = field.train_cost(scenario, best.x)
    used = kept = 0
    # first improvement: a rollout whose bodies end on average ENOUGH train lengths closer
    enough = ENOUGH * len(drive.x[2:-2]) * max(_train_length(scenario), 10.0)
    widen = 0
    tried: set = set()  # (checkpoint time, variant): the same try from the same state gives the same run
    for _ in range(MAX_ROUNDS):
        round_best: tuple[float, Drive, int, Variant] | None = None
        starts = best.leg_starts()
        for leg in _checkpoints(scenario, best, CHECKPOINT_BACK[widen]):
            t0, x = starts[leg]
            horizon = t0 + max(HORIZON_MIN, HORIZON_FACTOR * field.train_cost(scenario, x) / len(x[2:-2]) / v_max)
            for variant in _variants(scenario, x, bound, esc):
                if used >= rollouts:
                    break
                key = (round(t0, 9), variant)
                if key in tried:
                    continue
                tried.add(key)
                used += 1
                trial = _rollout(best.prefix(leg), variant, scenario, module, params, options, esc, horizon)
                if trial.outcome == "converged":
                    return trial, SearchReport(used, kept + 1, time.perf_counter() - clock, True)
                cost = field.train_cost(scenario, trial.x)
                if round_best is None or cost < round_best[0]:
                    round_best = (cost, trial, leg, variant)
                # the strategy changes are all tried; among the detours the first that takes the
                # whole train well past where it stood is taken
                if variant.detour is not None and cost < best_cost - enough:
                    break
            if round_best is not None and round_best[0] < best_cost - enough:
                break  # no need to look farther back
        if round_best is None or round_best[0] > best_cost - PROGRESS_TOL:
            if widen + 1 < len(CHECKPOINT_BACK) and used < rollouts:
                widen += 1  # nothing better near the stall: look farther back
                continue
            break
        best_cost, best, leg, variant = round_best
        widen = 0
        kept += 1
        if best.outcome == "timeout" and best.t < options.t_final:  # stopped by the horizon, still moving
            best = _rollout(best, replace(variant, detour=None), scenario, module, params, options, esc,
                            options.t_final)
            if best.outcome == "converged":
                return best, SearchReport(used, kept, time.perf_counter() - clock, True)
            best_cost = field.train_cost(scenario, best.x)
    if best_cost >= field.train_cost(scenario, drive.x):
        best = drive
    return best, SearchReport(used, kept, time.perf_counter() - clock, False)


# ----------------------------------------------------------------------------- tree of short legs
STEP_ANGLES_DEG = (-90.0, -60.0, -30.0, -15.0, 0.0, 15.0, 30.0, 60.0, 90.0)  # short legs' directions off
# the tractor's heading
STEP_WEIGHTS = (1.0, 0.1)  # ... and obstacle weights (over the scenario's)
STEP_LENGTH = 8.0  # a short leg ends when the tractor has come this much closer to its sub-target ...
STEP_AIM = 50.0  # ... which lies this far away (at most half the leg bound): the controller's speed
# scales with the distance to its target (about distance / delta1), so a far aim keeps it moving
STEP_TIME = 4.0  # a short leg runs at most this many times its free-speed time
STEP_STALL = 2.0  # s: a short leg stopped this long is given up (at most the scenario's stall time)
HEURISTIC_WEIGHT = 2.0  # weighted A*: f = tractor path length + this x the bodies' mean geodesic distance
FINISH_GAIN = 2.0  # the strategy is rolled out from a node whose bodies are on average this much closer
# to the target than at any node it was rolled out from before


@dataclass(frozen=True)
class _Node:
    parent: int  # index into the tree's node list (-1: a root, a leg start of the run searched from)
    leg: int  # a root: that leg
    target: Point2 | None  # the short leg that led here: its sub-target and obstacle weight
    weight: float
    t: float
    x: np.ndarray
    travelled: float  # the tractor's path length from the run's start (straight between nodes)
    mean_distance: float  # the bodies' mean geodesic distance to the target


def _node_key(scenario: Scenario, x: np.ndarray) -> tuple[int, ...]:
    """Coarse cells of the tractor (2 units, 30 deg heading sectors), the middle body and the
    last (3 units): two legs ending in the same cells are one node of the tree (the first)."""
    cx, cy, _ = geometry.body_centres(x, scenario.robot.lengths)
    mid = len(cx) // 2
    sector = int(round(float(x[2]) / (math.pi / 6.0))) % 12
    return (int(round(float(x[0]) / 2.0)), int(round(float(x[1]) / 2.0)), sector,
            int(round(float(cx[mid]) / 3.0)), int(round(float(cy[mid]) / 3.0)),
            int(round(float(cx[-1]) / 3.0)), int(round(float(cy[-1]) / 3.0)))


@dataclass(frozen=True)
class TreeReport:
    legs: int  # short legs simulated (and strategy rollouts and final legs tried from nodes)
    nodes: int
    compute_time: float
    reached: bool


def tree(drive: Drive, scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
         esc: EscapeOptions, budget: int) -> tuple[Drive, TreeReport]:
    """Where the rollouts found no way, a weighted A* search over short LbCS legs, rooted at
    every leg start of ``drive``: a node's children are legs towards points STEP_AIM away in
    STEP_ANGLES_DEG off the tractor's heading (obstacle weights STEP_WEIGHTS), each ended once
    the tractor has come STEP_LENGTH closer; legs that stall or time out are dropped. Nodes
    are ordered by the tractor's path length + HEURISTIC_WEIGHT x the bodies' mean geodesic
    distance. From a node with a clear straight view of the target within the leg bound, the
    final leg (the paper's, to the real target) is tried; from a node that brings the train
    FINISH_GAIN closer than before, the escape strategy is rolled out. At most ``budget`` legs
    and tries; returns the run that reaches the target, else ``drive``.

    Each short leg is an ordinary LbCS leg (every barrier, L non-increasing); the run returned
    replays the chosen legs through ``Drive.leg``, so it is one continuous run like any other."""
    from . import escape, route
    from .integrate import integrate

    clock = time.perf_counter()
    field = progress_field(scenario)
    bodies = len(drive.x[2:-2])
    bound = escape.leg_bound(scenario)
    aim = min(STEP_AIM, 0.5 * bound)
    radius = aim - min(STEP_LENGTH, 0.5 * aim)
    step_time = STEP_TIME * (aim - radius) / min(scenario.limits.v_max, aim / scenario.control.delta1)
    stall = min(esc.stall_time, STEP_STALL)
    # the search's legs record nothing (only their ends are kept); the run returned replays them
    quiet = replace(options, record_every=max(options.record_every, options.max_steps), stall_time=stall)
    target = tuple(scenario.target)
    nodes: list[_Node] = []
    heap: list[tuple[float, int]] = []
    seen: set = set()

    def add(node: _Node) -> None:
        key = _node_key(scenario, node.x)
        if key in seen:
            return
        seen.add(key)
        nodes.append(node)
        heapq.heappush(heap, (node.travelled + HEURISTIC_WEIGHT * node.mean_distance, len(nodes) - 1))

    travelled, before = 0.0, None
    for leg, (t0, x) in enumerate([*drive.leg_starts(), (drive.t, drive.x)]):
        here = (float(x[0]), float(x[1]))
        travelled += math.dist(here, before) if before else 0.0
        before = here
        add(_Node(-1, leg, None, 1.0, t0, x, travelled, field.train_cost(scenario, x) / bodies))
    finish_below = min(n.mean_distance for n in nodes) - FINISH_GAIN
    used = 0

    def replay(k: int) -> Drive:
        chain = []
        while nodes[k].parent >= 0:
            chain.append(nodes[k])
            k = nodes[k].parent
        run = drive.prefix(nodes[k].leg)
        for node in reversed(chain):
            run.kind = "search"
            run.leg(module, scenario, params, replace(options, stall_time=stall, t_final=min(options.t_final,
                    run.t + step_time)), node.target, radius, False, node.weight)
        return run

    def done(run: Drive | None) -> tuple[Drive, TreeReport]:
        reached = run is not None
        return (run if reached else drive), TreeReport(used, len(nodes), time.perf_counter() - clock, reached)

    while heap and used < budget:
        _, k = heapq.heappop(heap)
        node = nodes[k]
        px, py, th = float(node.x[0]), float(node.x[1]), float(node.x[2])
        if node.parent >= 0:
            if math.dist((px, py), target) <= bound and route.segment_clear(scenario, (px, py), target,
                                                                             scenario.robot.half_width):
                used += 1
                run = replay(k)
                run.kind = "search"
                run.leg(module, scenario, params, options, target, scenario.target_radius, True)
                if run.outcome == "converged":
                    return done(run)
            if node.mean_distance < finish_below and used < budget:
                finish_below = node.mean_distance - FINISH_GAIN
                used += 1
                run = _rollout(replay(k), Variant(), scenario, module, params, options, esc, options.t_final)
                if run.outcome == "converged":
                    return done(run)
        remaining = min(options.t_final - node.t, step_time)
        if remaining <= options.dt:
            continue
        for a in STEP_ANGLES_DEG:
            p = (px + aim * math.cos(th + math.radians(a)), py + aim * math.sin(th + math.radians(a)))
            for w in STEP_WEIGHTS:
                if used >= budget:
                    break
                used += 1
                leg = integrate(module, node.x, escape.with_target(scenario, params, p, w), target=p,
                                target_radius=radius, options=replace(quiet, t_final=remaining),
                                arrive_without_stopping=True)
                if leg.outcome != "converged":
                    continue
                x = leg.x[-1].copy()
                add(_Node(k, -1, p, w, node.t + leg.t_end, x, node.travelled + math.dist((px, py), (x[0], x[1])),
                          field.train_cost(scenario, x) / bodies))
    return done(None)
