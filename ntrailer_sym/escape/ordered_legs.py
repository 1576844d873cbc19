"""Stage ``ordered-legs``: several trains among static obstacles, where the direct run did not
bring every train to its target (typically two trains meeting head-on in a gap, each held by
the other's inter-train barrier). The trains take turns: one follows its own route (planned
on the static map for that train alone, ``route.plan`` on ``Scenario.train_scenario``) while
every other train holds where it stands (a train still to go: its start, outside the shared
passage; a train that has gone: its target); then the next one goes. Each order with a
different train first is tried until one brings every train to its target.

Why it stays sound: every leg is one ordinary run of the joint controller with per-train
sub-targets in the parameter vector (``drive.with_targets``), so every barrier, the
inter-train ones included, holds throughout and L is non-increasing within each leg.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .. import route
from .drive import Drive, Point2, leg_bound
from .legs import piece_length, plan_from
from .stage import Context, Stage, StageResult, unreachable_reason

if TYPE_CHECKING:
    from ..scenario import Scenario

CHUNK = 2.5  # s simulated between checks of the moving train's distance
CHUNK_STALL = 2.0  # s stopped within one piece that count as a stall (under CHUNK: stalls are seen)
ONE_TRAIN = "one train: the route legs and the searches serve it"
TRAINS_MOVING = ("several trains among moving obstacles: a leg after the first would restart the obstacles' "
                 "clock at 0, so only the direct run is used")


def positions(scenario: Scenario, x: np.ndarray) -> list[Point2]:
    """Every train's tractor position in the joint state ``x``."""
    out, offset = [], 0
    for shape in scenario.variant.shapes:
        out.append((float(x[offset]), float(x[offset + 1])))
        offset += shape.state_size
    return out


def shortfall(scenario: Scenario, drive: Drive) -> tuple[bool, float]:
    """(every train arrived, minus the summed distance to go): larger is better."""
    ends = positions(scenario, drive.x)
    trains = [scenario.train_scenario(k) for k in range(len(ends))]
    return drive.outcome == "converged", -sum(math.dist(p, t.target) for p, t in zip(ends, trains))


def in_turn(context: Context, order: list[int]) -> Drive:
    """One run from the start with the trains going one after another in ``order``."""
    sc, esc = context.scenario, context.esc
    trains = [sc.train_scenario(k) for k in range(len(sc.trains))]
    drive = Drive(context.x0.copy())
    hold = positions(sc, drive.x)
    done: set[int] = set()
    for k in order:
        train = trains[k]
        piece = piece_length(leg_bound(train), esc.switch_radius)
        here = positions(sc, drive.x)[k]
        clock = time.perf_counter()
        found = plan_from(train, esc.margin, 0, here)
        drive.planning += time.perf_counter() - clock
        points = deque(route.subdivide(here, found.waypoints if found else (tuple(train.target),), piece))
        drive.routes.append((drive.t, here, tuple(points)))
        drive.kind = f"turn of {train.name or f'train {k + 1}'}"
        replans = 0
        while points:
            final = len(points) == 1
            target = [tuple(trains[j].target) if j in done else hold[j] for j in range(len(trains))]
            radius = [trains[j].target_radius if j in done else esc.switch_radius for j in range(len(trains))]
            target[k] = points[0]
            radius[k] = train.target_radius if final else esc.switch_radius
            last = final and k == order[-1]  # a train before the last goes on settling while the next one drives
            leg = towards(drive, context, tuple(target), tuple(radius), k, None if last else esc.switch_radius)
            if leg is None:
                return drive
            if leg.outcome == "converged" or (leg.outcome == "timeout" and not out_of_time(drive, context.options)):
                points.popleft()
                drive.kind = "reached"
                continue
            if leg.outcome != "stalled" or replans >= esc.max_replans:
                return drive
            replans += 1
            drive.replans += 1
            here = positions(sc, drive.x)[k]
            clock = time.perf_counter()
            found = plan_from(train, esc.margin, replans, here)
            drive.planning += time.perf_counter() - clock
            points = deque(route.subdivide(here, found.waypoints if found else (tuple(train.target),), piece))
            drive.routes.append((drive.t, here, tuple(points)))
            drive.kind = "replanned"
        done.add(k)
    return drive


def out_of_time(drive: Drive, options) -> bool:  # noqa: ANN001
    return drive.t >= options.t_final - 0.5 * options.dt


def towards(drive: Drive, context: Context, target: tuple, radius: tuple, k: int, arrive: float | None):
    """One leg to the per-train ``target``; ``arrive``: end it (outcome timeout) as soon as
    train k's tractor is within that distance of its sub-target, moving or not. The joint
    kernels end a leg only with every train slow at its sub-target, so the leg is driven in
    pieces of CHUNK seconds, each an ordinary run continuing from the state before (same target:
    L goes on decreasing across the pieces), and train k's distance is checked between them."""
    sc, opts = context.scenario, context.options
    first = True
    while True:
        until = opts.t_final if arrive is None else min(opts.t_final, drive.t + CHUNK)
        piece = replace(opts, t_final=until, stall_time=min(context.esc.stall_time, CHUNK_STALL))
        leg = drive.leg(context.module, sc, context.params, piece, target, radius, True, focus=k)
        if leg is not None and not first:
            drive.merge_last()  # the same leg, continued
        first = False
        if leg is None or leg.outcome != "timeout" or arrive is None or out_of_time(drive, opts):
            return leg
        if math.dist(positions(sc, drive.x)[k], target[k]) <= arrive:
            return leg


class OrderedLegs(Stage):
    name = "ordered-legs"

    def applies(self, scenario: Scenario) -> str | None:
        if len(getattr(scenario, "trains", ())) < 2:  # as ``stage.static_one_train`` reads a scene
            return ONE_TRAIN
        if getattr(scenario, "is_moving", False):
            return TRAINS_MOVING
        return None

    def attempt(self, context: Context) -> StageResult:
        if context.converged:
            return StageResult(reason="the direct run brought every train to its target")
        if not context.reachable:
            return StageResult(reason=unreachable_reason(context))
        sc = context.scenario
        n = len(sc.trains)
        for k in range(n):
            blocked = route.feasibility(sc.train_scenario(k))
            if blocked is not None:
                return StageResult(reason=f"train {k + 1}: {blocked.reason}")
        best: Drive | None = None
        best_order: list[int] = []
        for first in range(n):
            order = [(first + i) % n for i in range(n)]
            drive = in_turn(context, order)
            context.drove(drive)
            if best is None or shortfall(sc, drive) > shortfall(sc, best):
                best, best_order = drive, order
            if drive.outcome == "converged":
                break
        assert best is not None
        context.legs_outcome = best.outcome
        names = ", ".join(sc.train_scenario(k).name or f"train {k + 1}" for k in best_order)
        note = f"trains in turn ({names}), each on its own route on the static map, the others holding"
        if context.drive is not None and shortfall(sc, context.drive) >= shortfall(sc, best):
            return StageResult(reason=f"in turn ({names}) the trains ended {best.outcome}, no closer than the "
                                      "direct run: the direct run is kept")
        return StageResult(best, note=note)
