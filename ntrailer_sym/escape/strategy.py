"""The escape strategy's one entry point (``run``): the stages of ``STAGES`` in order, each
where it applies, on one run; their results joined into one Trajectory and an EscapeReport."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from types import ModuleType
from typing import TYPE_CHECKING

from .. import route
from ..batch import PreparedRun
from ..integrate import IntegrationOptions, Trajectory
from .direct import DirectRun
from .drive import leg_bound, no_route_trajectory
from .legs import piece_length, plan_from
from .options import EscapeOptions
from .ordered_legs import OrderedLegs
from .report import EscapeReport, StageRecord, TimeSpent
from .rollouts import Rollouts, SearchReport
from .route_legs import RouteLegs
from .stage import Context, Stage, static_one_train, unreachable_reason
from .train_path import TrainAwarePath
from .tree import Tree
from .wait import WaitLegs

if TYPE_CHECKING:
    from ..scenario import Scenario

# in order: the paper's run (every scene); the route's legs where it did not arrive (one train
# among static obstacles) or the trains in turn (several among static obstacles); a hold that
# lets moving obstacles pass (where obstacles move); the rescue searches where the legs stalled
# (one train among static obstacles) (docs/escape.md)
STAGES: tuple[Stage, ...] = (DirectRun(), RouteLegs(), OrderedLegs(), WaitLegs(), Rollouts(), TrainAwarePath(), Tree())
SEARCHES = ("rollouts", "train-path", "tree")
NO_PLAN_NOTE = "no route found by the planner at any margin: one direct leg"


@dataclass(frozen=True)
class _Planned:
    blocked: route.NoRoute | None
    plan: route.Route | None
    first_route: tuple | None
    seconds: float


def _first_plan(scenario: Scenario, esc: EscapeOptions) -> _Planned:
    """Feasibility and the first route where the planner applies (a static one-train scene)."""
    if static_one_train(scenario) is not None:
        return _Planned(None, None, None, 0.0)
    clock = time.perf_counter()
    blocked = route.feasibility(scenario)
    if blocked is not None:
        return _Planned(blocked, None, None, time.perf_counter() - clock)
    plan = plan_from(scenario, esc.margin, 0, scenario.start_position)
    seconds = time.perf_counter() - clock
    corners = plan.waypoints if plan else (tuple(scenario.target),)
    piece = piece_length(leg_bound(scenario), esc.switch_radius)
    return _Planned(None, plan, route.subdivide(tuple(scenario.start_position), corners, piece), seconds)


def run(scenario: Scenario, module: ModuleType, options: IntegrationOptions,
        escape: EscapeOptions | None = None, prepared: PreparedRun | None = None) -> tuple[Trajectory, EscapeReport]:
    """The escape run of ``scenario``: no-route up front where the train provably cannot fit,
    else the stages in order; the run kept by the last stage that found one.  ``prepared``: the
    direct run integrated ahead in a batch, taken by the first leg whose inputs it matches."""
    clock = time.perf_counter()
    esc = escape or scenario.escape
    ctx = Context(scenario, module, options, esc, scenario.params(), scenario.initial_state(), prepared=prepared)
    planned = _first_plan(scenario, esc)
    if planned.blocked is not None:
        reason = planned.blocked.reason
        seconds = planned.seconds
        traj = no_route_trajectory(scenario, module, ctx.x0, ctx.params, reason)
        return traj, EscapeReport((), (), None, seconds, seconds, 0, 0, no_route=reason,
                                  time=TimeSpent(0.0, seconds, 0.0, 0.0, time.perf_counter() - clock))
    ctx.plan, ctx.first_route, ctx.first_planning = planned.plan, planned.first_route, planned.seconds
    ctx.planning = planned.seconds
    note = NO_PLAN_NOTE if ctx.first_route is not None and planned.plan is None else ""
    records: list[StageRecord] = []
    for stage in STAGES:
        started = time.perf_counter()
        why = stage.applies(scenario)
        result = stage.attempt(ctx) if why is None else None
        reason = why if result is None else result.reason
        if result is not None and result.drive is not None:
            ctx.drive = result.drive
        if result is not None and result.note:
            note = result.note
        records.append(StageRecord(stage.name, not reason, reason or "", time.perf_counter() - started))
        if stage.name == "route-legs" and not ctx.reachable and ctx.first_route is not None:
            short = f"{unreachable_reason(ctx)}, so no direct run or search was tried"
            note = f"{note}; {short}" if note else short
    drive = ctx.drive
    assert drive is not None  # the direct run, or the route legs where it was not kept
    traj = drive.trajectory()
    search = None
    found, traced, grown = (ctx.reports.get(name) for name in SEARCHES)
    if found or traced or grown:  # summary.json: the rollouts' report, with the path's and the tree's inside it
        search = {**(found or asdict(SearchReport(0, 0, 0.0, False))), "path": traced, "tree": grown}
        search["reached"] = drive.outcome == "converged"
    searching = sum((r.seconds for r in records if r.name in SEARCHES and r.used), 0.0)
    spent = TimeSpent(ctx.integration, ctx.planning, searching, traj.compile_time, time.perf_counter() - clock)
    report = EscapeReport(ctx.first_route or (), tuple(drive.routes), planned.plan.margin if planned.plan else None,
                          drive.planning, ctx.first_planning, len(drive.pieces), drive.replans, note=note,
                          stalls=tuple(drive.stalls), search=search, stages=tuple(records), time=spent)
    return traj, report
