"""Stage ``ordered-legs``: several trains among static obstacles, where the direct run did not
bring every train to its target (typically two trains meeting head-on in a gap, each held by
the other's inter-train barrier). The trains take turns: one follows its own route (planned
for that train around the other trains where they stand, ``planning_scene``) while every other
train holds (a train still to go where it stands, a train that has gone at its target); then
the next one goes. Each order with a different train first is tried until one brings every
train to its target. The moving train's legs aim beyond their corners (``sub_target``), so it
passes them at speed.

Why it stays sound: every leg is one ordinary run of the joint controller with per-train
sub-targets in the parameter vector (``drive.with_targets``), so every barrier, the
inter-train ones included, holds throughout and L is non-increasing within each leg; the
other trains' outlines only choose sub-targets.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from .. import route
from ..scenario.model import Segment
from .drive import Drive, Point2, leg_bound
from .legs import aim, piece_length, plan_from, skip_reached
from .legs import towards as towards_point
from .stage import Context, Stage, StageResult, unreachable_reason

if TYPE_CHECKING:
    from ..scenario import Scenario

CHUNK = 2.5  # s simulated at most between checks of the moving train's distance
MIN_CHUNK = 0.25  # s simulated at least between them (a leg ends at most about v_max MIN_CHUNK late)
CHUNK_STALL = 2.0  # s stopped within one piece that count as a stall (under CHUNK: stalls are seen)
ONE_TRAIN = "one train: the route legs and the searches serve it"
TRAINS_MOVING = ("several trains among moving obstacles: the trains' routes would be planned on a static map "
                 "(the stage 'wait' serves these scenes)")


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


def others_outlines(scenario: Scenario, x: np.ndarray, k: int) -> tuple:
    """The sides of every body's protective rectangle of every train but k in the joint state
    ``x``, as segments (four per body): where the other trains stand, for planning train k's
    route around them."""
    offsets = scenario.state_offsets()
    out = []
    for j, train in enumerate(scenario.trains):
        if j == k:
            continue
        corners = train.robot.rectangles(x[offsets[j]:offsets[j + 1]])  # (n+1, 4, 2)
        for body in corners:
            for a in range(4):
                p, q = body[a], body[(a + 1) % 4]
                out.append(Segment((float(p[0]), float(p[1])), (float(q[0]), float(q[1]))))
    return tuple(out)


def planning_scene(scenario: Scenario, x: np.ndarray, k: int) -> Scenario:
    """Train k's one-train scene with every other train's bodies where they stand in ``x``
    added as static segments: for the route planner and the sight checks only (the legs run
    the joint kernels, whose inter-train barriers keep the trains apart wherever they move)."""
    alone = scenario.train_scenario(k)
    return replace(alone, lines=tuple(alone.lines) + others_outlines(scenario, x, k))


def route_points(context: Context, drive: Drive, k: int, attempt: int) -> tuple[deque, Scenario]:
    """Train k's sub-targets from where it stands: a route planned around the other trains
    where they stand (``planning_scene``), else on the static map alone (the other trains may
    block every route while they hold: the joint barriers then steer round them); and the
    scene it was planned on (for the sight checks of the legs)."""
    sc, esc = context.scenario, context.esc
    train = sc.train_scenario(k)
    here = positions(sc, drive.x)[k]
    clock = time.perf_counter()
    scene = planning_scene(sc, drive.x, k)
    found = plan_from(scene, esc.margin, attempt, here)
    if found is None:
        scene = train
        found = plan_from(train, esc.margin, attempt, here)
    drive.planning += time.perf_counter() - clock
    piece = piece_length(leg_bound(train), esc.switch_radius)
    points = deque(route.subdivide(here, found.waypoints if found else (tuple(train.target),), piece))
    drive.routes.append((drive.t, here, tuple(points)))
    return points, scene


def route_length(points: deque) -> float:
    """Length of the route from its first point to its last."""
    return sum(math.dist(a, b) for a, b in zip(list(points)[:-1], list(points)[1:]))


def sub_target(scene: Scenario, x: np.ndarray, points: deque, esc, bound: float) -> tuple[Point2, float]:  # noqa: ANN001
    """Where a moving train's intermediate leg towards ``points[0]`` aims and the distance at
    which it ends: as the one-train legs do (``legs.aim``: ``lookahead`` beyond the corner, so
    the train passes it at speed instead of slowing down to it, as it would if the corner
    itself were its target: the controller's speed is about the distance to its target over
    delta1), the reach shortened to the route still ahead of the corner (no aim past the
    train's own target) and halved until the segment from the tractor keeps the half width +
    ``margin`` from the obstacles and the other trains where they stand (in a tight passage
    an aim past the corner would pull the train off the route's middle: there the corner
    itself is the sub-target)."""
    corner = points[0]
    p = (float(x[0]), float(x[1]))
    target, radius = aim(scene, x, corner, replace(esc, lookahead=min(esc.lookahead, route_length(points))), bound)
    reach = radius - esc.switch_radius
    if target == corner or reach <= 0:
        return target, radius
    u = ((target[0] - corner[0]) / reach, (target[1] - corner[1]) / reach)
    room = scene.robot.half_width + esc.margin
    while reach >= esc.switch_radius:
        aimed = (corner[0] + reach * u[0], corner[1] + reach * u[1])
        if route.segment_clear(scene, p, aimed, room):
            return aimed, reach + esc.switch_radius
        reach *= 0.5
    return towards_point(x, corner, bound, esc.switch_radius)


def in_turn(context: Context, order: list[int]) -> Drive:
    """One run from the start with the trains going one after another in ``order``."""
    sc, esc = context.scenario, context.esc
    trains = [sc.train_scenario(k) for k in range(len(sc.trains))]
    offsets = sc.state_offsets()
    drive = Drive(context.x0.copy())
    hold = positions(sc, drive.x)
    done: set[int] = set()
    for k in order:
        train = trains[k]
        bound = leg_bound(train)
        points, scene = route_points(context, drive, k, 0)
        drive.kind = f"turn of {train.name or f'train {k + 1}'}"
        replans = 0
        while points:
            xk = drive.x[offsets[k]:offsets[k + 1]]
            skip_reached(points, xk, esc.switch_radius)
            final = len(points) == 1
            target = [tuple(trains[j].target) if j in done else hold[j] for j in range(len(trains))]
            radius = [trains[j].target_radius if j in done else esc.switch_radius for j in range(len(trains))]
            last = final and k == order[-1]  # a train before the last goes on settling while the next one drives
            if final:
                target[k], radius[k], arrive = points[0], train.target_radius, None if last else esc.switch_radius
            elif replans:  # after a stall, as the one-train legs do: careful legs aimed at the corners themselves
                target[k], arrive = towards_point(xk, points[0], bound, esc.switch_radius)
                radius[k] = esc.switch_radius
            else:
                target[k], arrive = sub_target(scene, xk, points, esc, bound)
                radius[k] = esc.switch_radius
            leg = towards(drive, context, tuple(target), tuple(radius), k, arrive)
            if leg is None:
                return drive
            if drive.outcome == "converged" or (drive.outcome == "timeout" and not out_of_time(drive, context.options)):
                points.popleft()
                drive.kind = "reached"
                continue
            if drive.outcome != "stalled" or replans >= esc.max_replans:
                return drive
            replans += 1
            drive.replans += 1
            points, scene = route_points(context, drive, k, replans)
            drive.kind = "replanned"
        done.add(k)
    return drive


def out_of_time(drive: Drive, options) -> bool:  # noqa: ANN001
    return drive.t >= options.t_final - 0.5 * options.dt


def chunk_length(distance_to_go: float, v_max: float) -> float:
    """Seconds to simulate before train k's distance is checked again: the time it needs at
    least to come within ``arrive`` of its sub-target (|v| < v_max, the barrier S1), so a leg
    ends at most about MIN_CHUNK v_max past that distance, between MIN_CHUNK and CHUNK."""
    return min(CHUNK, max(MIN_CHUNK, distance_to_go / v_max))


def still_for(scenario: Scenario, leg, options) -> float:  # noqa: ANN001
    """Seconds at the end of ``leg`` (a Trajectory) during which every train was slow (|v|
    and |omega| under the tolerances, as the kernels' stall rule has it)."""
    ends = scenario.state_offsets()[1:]
    slow = np.ones(len(leg.t), dtype=bool)
    for e in ends:
        slow &= (np.abs(leg.x[:, e - 2]) < options.v_tol) & (np.abs(leg.x[:, e - 1]) < options.w_tol)
    if not slow[-1]:
        return 0.0
    moving = np.flatnonzero(~slow)
    return float(leg.t[-1] - (leg.t[moving[-1] + 1] if len(moving) else leg.t[0]))


def towards(drive: Drive, context: Context, target: tuple, radius: tuple, k: int, arrive: float | None):
    """One leg to the per-train ``target``; ``arrive``: end it (outcome timeout) as soon as
    train k's tractor is within that distance of its sub-target, moving or not. The joint
    kernels end a leg only with every train slow at its sub-target, so the leg is driven in
    pieces (``chunk_length``), each an ordinary run continuing from the state before (same
    target: L goes on decreasing across the pieces), and train k's distance is checked between
    them."""
    sc, opts = context.scenario, context.options
    v_max = sc.trains[k].limits.v_max
    stall = min(context.esc.stall_time, CHUNK_STALL)
    first = True
    while True:
        if arrive is None:
            until = opts.t_final
        else:
            to_go = math.dist(positions(sc, drive.x)[k], target[k]) - arrive
            until = min(opts.t_final, drive.t + chunk_length(to_go, v_max))
        piece = replace(opts, t_final=until, stall_time=stall)
        leg = drive.leg(context.module, sc, context.params, piece, target, radius, True, focus=k)
        if leg is not None and not first:
            drive.merge_last()  # the same leg, continued
        first = False
        if leg is None or leg.outcome != "timeout" or arrive is None or out_of_time(drive, opts):
            return leg
        if still_for(sc, drive.pieces[-1], opts) >= stall:  # stopped across pieces shorter than ``stall``
            drive.outcome = "stalled"
            return leg
        if math.dist(positions(sc, drive.x)[k], target[k]) <= arrive:
            return leg


class OrderedLegs(Stage):
    name = "ordered-legs"

    def applies(self, scenario: Scenario) -> str | None:
        if len(scenario.trains) < 2:
            return ONE_TRAIN
        if scenario.is_moving:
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
