"""Lookahead search after the escape strategy fails: try changed legs from earlier
checkpoints in simulation, keep the run that gets the whole train farthest, repeat.

The escape strategy (``legs.follow``) tracks a route whose shape knows the train only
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
(their count and compute time are reported). The search only starts where the route legs'
run stalled (``stage.rescue_reason``), so runs that reach the target without it, and runs that
simply run out of time, are unchanged. It is bounded by ``[escape] search_rollouts`` rollouts
(0: off).
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from .. import route
from ..integrate import IntegrationOptions
from .drive import Drive, Point2, leg_bound
from .legs import follow, piece_length, plan_from
from .options import EscapeOptions
from .progress import progress_field, train_length
from .stage import Context, Stage, StageResult, rescue_reason, static_one_train

if TYPE_CHECKING:
    from ..scenario import Scenario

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
class SearchReport:
    rollouts: int  # rollouts simulated
    kept: int  # rounds whose best rollout replaced the run
    compute_time: float  # wall seconds of the search (rollouts and the field)
    reached: bool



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
    unit = max(train_length(scenario), CHECKPOINT_UNIT)
    chosen: list[int] = []
    for k in backs:
        leg = int(np.argmin(np.abs(back - k * unit)))
        if leg not in chosen:
            chosen.append(leg)
    return chosen


def _detours(scenario: Scenario, x: np.ndarray, bound: float, switch_radius: float) -> list[Point2]:
    """Points on rings around the tractor (headings relative to the tractor's), inside the
    walls with the half width + 1 to spare and at least that far from every obstacle."""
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
    weight: float = 1.0  # the legs' obstacle weights over the scenario's (with_target)


def _variants(scenario: Scenario, x: np.ndarray, bound: float, esc: EscapeOptions) -> list[Variant]:
    """The tries at one checkpoint, the cheap strategy changes first, then the detours."""
    length = train_length(scenario) + 2.0 * scenario.robot.half_width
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


def rollout(drive: Drive, variant: Variant, scenario: Scenario, module: ModuleType, params: np.ndarray,
             options: IntegrationOptions, esc: EscapeOptions, horizon_end: float) -> Drive:
    """From ``drive`` (a prefix): a leg to the variant's detour (if any), then the escape
    strategy from there as the variant says, without replans, until ``horizon_end``
    (simulated seconds) at most."""
    limited = replace(options, t_final=min(options.t_final, horizon_end))
    bound = leg_bound(scenario)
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
    plan = plan_from(scenario, esc.margin, 0, here, run)
    drive.planning += time.perf_counter() - clock
    corners = plan.waypoints if plan else (tuple(scenario.target),)
    waypoints = deque(route.subdivide(here, corners, piece_length(bound, esc.switch_radius)))
    drive.routes.append((drive.t, here, tuple(waypoints)))
    return follow(drive, scenario, module, params, limited, esc, waypoints, max_replans=0, run=run,
                         weight=variant.weight)


def search(drive: Drive, scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
           esc: EscapeOptions, rollouts: int) -> tuple[Drive, SearchReport]:
    """Greedy lookahead from ``drive`` (a run that did not reach the target); at most
    ``rollouts`` rollouts. Returns the run to keep (``drive`` itself if nothing beat it)."""
    clock = time.perf_counter()
    field = progress_field(scenario)
    v_max = scenario.limits.v_max
    bound = leg_bound(scenario)
    # the search starts from the run cut at its first stall, and keeps the whole run (with its
    # replans) if it finds nothing that ends closer
    best = drive.prefix(_failed_legs(drive))
    best_cost = field.train_cost(scenario, best.x)
    used = kept = 0
    # first improvement: a rollout whose bodies end on average ENOUGH train lengths closer
    enough = ENOUGH * len(drive.x[2:-2]) * max(train_length(scenario), 10.0)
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
                trial = rollout(best.prefix(leg), variant, scenario, module, params, options, esc, horizon)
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
            best = rollout(best, replace(variant, detour=None), scenario, module, params, options, esc,
                            options.t_final)
            if best.outcome == "converged":
                return best, SearchReport(used, kept, time.perf_counter() - clock, True)
            best_cost = field.train_cost(scenario, best.x)
    if best_cost >= field.train_cost(scenario, drive.x):
        best = drive
    return best, SearchReport(used, kept, time.perf_counter() - clock, False)



class Rollouts(Stage):
    """Stage ``rollouts``: the greedy lookahead search (``search``) from the stalled run."""

    name = "rollouts"

    def applies(self, scenario: Scenario) -> str | None:
        return static_one_train(scenario)

    def attempt(self, context: Context) -> StageResult:
        why = rescue_reason(context, "search_rollouts")
        if why is not None:
            return StageResult(reason=why)
        assert context.drive is not None
        drive, found = search(context.drive, context.scenario, context.module, context.params, context.options,
                              context.esc, context.esc.search_rollouts)
        context.reports[self.name] = asdict(found)
        return StageResult(drive)
