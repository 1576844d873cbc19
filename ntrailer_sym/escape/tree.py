"""The tree search over short legs (weighted A*), after the rollouts and the train-aware path
found no way: a sequence of short LbCS legs the strategy or the final leg can finish from."""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import asdict, dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from .. import geometry, route
from ..integrate import IntegrationOptions, integrate
from .drive import Drive, Point2, leg_bound, with_target
from .options import EscapeOptions
from .progress import progress_field
from .rollouts import Variant, rollout
from .stage import Context, Stage, StageResult, rescue_reason, static_one_train

if TYPE_CHECKING:
    from ..scenario import Scenario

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
    clock = time.perf_counter()
    field = progress_field(scenario)
    bodies = len(drive.x[2:-2])
    bound = leg_bound(scenario)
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
                run = rollout(replay(k), Variant(), scenario, module, params, options, esc, options.t_final)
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
                leg = integrate(module, node.x, with_target(scenario, params, p, w), target=p,
                                target_radius=radius, options=replace(quiet, t_final=remaining),
                                arrive_without_stopping=True)
                if leg.outcome != "converged":
                    continue
                x = leg.x[-1].copy()
                add(_Node(k, -1, p, w, node.t + leg.t_end, x, node.travelled + math.dist((px, py), (x[0], x[1])),
                          field.train_cost(scenario, x) / bodies))
    return done(None)


class Tree(Stage):
    """Stage ``tree``: the tree search over short legs (``tree``), off by default."""

    name = "tree"

    def applies(self, scenario: Scenario) -> str | None:
        return static_one_train(scenario)

    def attempt(self, context: Context) -> StageResult:
        why = rescue_reason(context, "search_legs")
        if why is not None:
            return StageResult(reason=why)
        assert context.drive is not None
        drive, grown = tree(context.drive, context.scenario, context.module, context.params, context.options,
                            context.esc, context.esc.search_legs)
        context.reports[self.name] = asdict(grown)
        return StageResult(drive)
