"""Stage ``train-path``: a train-aware path (``train_planner.plan``: hybrid A* with every
trailer simulated and every body kept clear) followed from the start by ordinary LbCS legs,
replanned from the train's pose where it stalls. The path is only a path: the legs keep every
barrier, so the collision guarantee does not depend on the planner."""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import asdict, dataclass, replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np

from ..integrate import IntegrationOptions
from .drive import Drive
from .legs import follow
from .options import EscapeOptions
from .progress import progress_field
from .stage import Context, Stage, StageResult, rescue_reason, static_one_train
from .train_planner import ClearanceLookup, TrainPath, plan

if TYPE_CHECKING:
    from ..scenario import Scenario

PLANS = ((0.5, 3.0, 10.0), (0.5, 6.0, math.inf), (1.0, 3.0, 10.0))  # (margin, goal, tail) of plan()
TRACKS = ((0.75, 0.1), (1.5, 0.1), (0.75, 1.0), (0.75, 0.01))  # (switch radius, obstacle weight) of the
# legs that follow a path; weaker repulsion lets a train into a gap it is lined up for (barriers kept)
TRACK_LOOKAHEAD = 40.0  # each leg aims this far beyond its path point (keeps the speed up)
RETRACKS = 2  # a run that stalls is cut BACK_LEGS legs back and follows a path planned from there
BACK_LEGS = 8  # (about 24 units of the tractor's path), at most this many times
TOTAL_PLANS = 3  # all the stage's plans expand at most this many times ``expansions`` nodes


@dataclass(frozen=True)
class PathReport:
    """summary.json ``escape.search.path``."""

    expansions: int  # nodes expanded over all plans
    paths: int  # plans that found a path
    tracks: int  # runs that followed one
    compute_time: float  # wall seconds (plans and runs)
    reached: bool


def rescue(scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
           esc: EscapeOptions, expansions: int) -> tuple[Drive | None, PathReport]:
    """Plan a train-aware path from the start (``PLANS``, at most ``expansions`` nodes each,
    TOTAL_PLANS x ``expansions`` in all) and follow it from the start with ordinary LbCS legs,
    one per path point (``legs.follow`` without carry-through legs or replans, ``TRACKS``),
    the last leg the paper's to the real target; a run that stalls is cut back and follows a
    path planned from the train's pose there (RETRACKS). The first run that reaches the target
    is returned (else None)."""
    clock = time.perf_counter()
    field = progress_field(scenario)
    x0 = scenario.initial_state()
    used = found = runs = 0
    target = tuple(scenario.target)
    total = TOTAL_PLANS * expansions

    def budget() -> int:
        return min(expansions, total - used)

    grids: dict[float, ClearanceLookup] = {}

    def follow_path(drive: Drive, path: TrainPath, track: EscapeOptions, weight: float) -> None:
        here = (float(drive.x[0]), float(drive.x[1]))
        waypoints = (*path.points[1:], target)
        drive.routes.append((drive.t, here, waypoints))
        follow(drive, scenario, module, params, options, track, deque(waypoints), max_replans=0,
                      carry=False, weight=weight)

    failed_margin = math.inf  # the smallest margin whose plan found nothing: a larger one is not tried
    for margin, goal, tail in PLANS:
        if budget() <= 0:
            break
        if margin > failed_margin:
            continue
        path, report = plan(scenario, x0[:-2], field, margin=margin, goal=goal, tail=tail, max_expansions=budget(),
                            grids=grids)
        used += report.expansions
        if path is None:
            failed_margin = min(failed_margin, margin)
            continue
        found += 1
        for switch, weight in TRACKS:
            runs += 1
            track = replace(esc, switch_radius=switch, lookahead=TRACK_LOOKAHEAD)
            drive = Drive(x0.copy())
            follow_path(drive, path, track, weight)
            for _ in range(RETRACKS):
                if drive.outcome != "stalled" or len(drive.pieces) <= BACK_LEGS or budget() <= 0:
                    break
                # the run as it stood BACK_LEGS legs before the stall (the train still clear):
                # a fresh path from there, planned from the train's actual pose
                back = drive.prefix(len(drive.pieces) - BACK_LEGS)
                again, report = plan(scenario, back.x[:-2], field, margin=margin, goal=goal, tail=tail,
                                     max_expansions=budget(), grids=grids)
                used += report.expansions
                if again is None:
                    break  # the stalled run stays the result
                drive = back
                drive.kind = "replanned"
                follow_path(drive, again, track, weight)
            if drive.outcome == "converged" and math.dist(drive.x[:2], target) <= scenario.target_radius:
                return drive, PathReport(used, found, runs, time.perf_counter() - clock, True)
    return None, PathReport(used, found, runs, time.perf_counter() - clock, False)


RESCUED_NOTE = "the route's legs did not reach the target; a train-aware path (trainpath) was followed from the start"


class TrainAwarePath(Stage):
    name = "train-path"

    def applies(self, scenario: Scenario) -> str | None:
        return static_one_train(scenario)

    def attempt(self, context: Context) -> StageResult:
        why = rescue_reason(context, "path_expansions")
        if why is not None:
            return StageResult(reason=why)
        assert context.drive is not None
        rescued, traced = rescue(context.scenario, context.module, context.params, context.options, context.esc,
                                 context.esc.path_expansions)
        context.reports[self.name] = asdict(traced)
        if rescued is None:
            return StageResult()
        rescued.planning += context.drive.planning
        return StageResult(rescued, note=RESCUED_NOTE)
