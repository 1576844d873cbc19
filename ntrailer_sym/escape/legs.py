"""Legs along a route: the escape strategy's driving loop (``follow``: sub-targets aimed
beyond the corners, carry-through legs past wall ends, replans after stalls) and its helpers.

Every leg is one ordinary LbCS run (``Drive.leg``): every barrier, L non-increasing within it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import replace
from types import ModuleType
from typing import TYPE_CHECKING

import numpy as np
import shapely

from .. import route
from ..integrate import IntegrationOptions
from .drive import Drive, Point2, leg_bound, stall_at
from .options import EscapeOptions

if TYPE_CHECKING:
    from ..route import Route
    from ..scenario import Scenario


def margins(base: float, attempt: int) -> list[float]:
    """Margins to try for plan number ``attempt`` (0: the first): grow with each stall, and
    fall back to smaller ones (down to the bare half width) when a wide margin closes the map."""
    first = base * (1.0 + 0.5 * attempt) if base > 0 else 0.5 * attempt
    return [first, *(first * f for f in (0.5, 0.25) if first * f > 0.05), 0.0] if first > 0 else [0.0]


def plan_from(scenario: Scenario, base: float, attempt: int, start: Point2, run: float | None = None) -> Route | None:
    """The first route ``route.plan`` finds from ``start`` at the margins of plan number ``attempt``."""
    for margin in margins(base, attempt):
        found = route.plan(scenario, margin, start=start, run=run)
        if found is not None:
            return found
    return None


def follow(drive: Drive, scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
           esc: EscapeOptions, waypoints: deque[Point2], *, max_replans: int,
           through: tuple[Point2, float] | None = None, run: float | None = None, weight: float = 1.0,
           carry: bool = True) -> Drive:
    """Drive leg by leg along ``waypoints`` (carry-through legs, replans after stalls, at most
    ``max_replans`` more) until the target is reached, the run fails, or time runs out;
    ``run``: the passage runs of every plan (``route.plan``); ``weight``: every leg's obstacle
    weights over the scenario's (``with_target``)."""
    bound = leg_bound(scenario)
    piece = piece_length(bound, esc.switch_radius)
    leg_options = replace(options, stall_time=esc.stall_time)
    replans_left = max_replans
    while True:
        x = drive.x
        skip_reached(waypoints, x, esc.switch_radius)
        clamped = distance(x, waypoints[0]) > bound  # the tractor strayed: a bounded leg towards it
        final = len(waypoints) == 1 and not clamped and through is None
        if through is not None:
            target, radius = through
            clamped = True  # no corner is popped when it ends
        elif final:
            target, radius = waypoints[0], scenario.target_radius
        elif drive.careful or clamped:  # after a stall: careful legs, aimed at the corners themselves
            target, radius = towards(x, waypoints[0], bound, esc.switch_radius)
        else:
            target, radius = aim(scenario, x, waypoints[0], esc, bound)
        leg = drive.leg(module, scenario, params, leg_options, target, radius, final, weight)
        if leg is None:
            break
        x = drive.x
        if leg.outcome == "stalled":
            drive.stalls.append(stall_at(scenario, module, params, x, drive.t, target))
        if leg.outcome == "converged":
            if final:
                break
            if through is not None:  # past the corner with the whole train: a fresh plan from here
                through = None
                clock = time.perf_counter()
                here = (float(x[0]), float(x[1]))
                again = plan_from(scenario, esc.margin, 0, here, run)
                drive.planning += time.perf_counter() - clock
                corners = again.waypoints if again else (tuple(scenario.target),)
                waypoints = deque(route.subdivide(here, corners, piece))
                drive.routes.append((drive.t, here, tuple(waypoints)))
                drive.kind = "through"
                continue
            if not clamped:
                corner = waypoints.popleft()
                if waypoints and carry:
                    through = carry_through(scenario, x, corner, waypoints[0], esc, bound)
            drive.kind = "reached"
            continue
        if leg.outcome != "stalled" or replans_left <= 0:
            break
        through = None
        drive.replans += 1
        drive.careful = True
        replans_left -= 1
        clock = time.perf_counter()
        ahead = straighten(scenario, x, esc.switch_radius * 3.0, drive.replans)
        origin = ahead or (float(x[0]), float(x[1]))
        again = plan_from(scenario, esc.margin, drive.replans, origin, run)
        drive.planning += time.perf_counter() - clock
        corners = ((ahead,) if ahead else ()) + (again.waypoints if again else (tuple(scenario.target),))
        waypoints = deque(route.subdivide((float(x[0]), float(x[1])), corners, piece))
        drive.routes.append((drive.t, (float(x[0]), float(x[1])), tuple(waypoints)))
        drive.kind = "replanned"
    return drive


def piece_length(bound: float, switch_radius: float) -> float:
    """Longest route segment between sub-targets: a leg ends up to ``switch_radius`` short of
    its corner, so the next sub-target is at most ``bound`` away from where it ends."""
    return max(bound - switch_radius, 0.5 * bound)


def distance(x: np.ndarray, p: Point2) -> float:
    return math.hypot(p[0] - float(x[0]), p[1] - float(x[1]))


def towards(x: np.ndarray, p: Point2, bound: float, switch_radius: float) -> tuple[Point2, float]:
    """Sub-target and switch radius of a leg aimed at ``p`` itself: ``p`` (radius
    ``switch_radius``), or, if ``p`` is farther than ``bound``, the point ``bound`` from the
    tractor on the segment to it, with a radius below ``bound`` (the leg must move to end)."""
    d = distance(x, p)
    if d <= bound:
        return p, switch_radius
    f = bound / d
    return ((float(x[0]) + f * (p[0] - float(x[0])), float(x[1]) + f * (p[1] - float(x[1]))),
            min(switch_radius, 0.5 * bound))


def aim(scenario: Scenario, x: np.ndarray, corner: Point2, esc: EscapeOptions,
         bound: float = math.inf) -> tuple[Point2, float]:
    """Sub-target and switch radius of an intermediate leg towards route corner ``corner``.

    The sub-target lies ``E`` beyond the corner on the line from the tractor through it, and
    the leg ends within ``E + switch_radius`` of it, i.e. about ``switch_radius`` before the
    corner, as a leg aimed at the corner itself would. The controller's speed scales
    with the distance to its target (about |x0 - tau| / delta1 below v_max), so aiming beyond
    the corner passes it at speed instead of slowing down towards it. E = ``lookahead``,
    shortened so that the sub-target stays inside the walls (moved in by the half width) and
    at most ``bound`` from the tractor (the leg length bound); below ``switch_radius`` the
    corner itself is the sub-target."""
    px, py = float(x[0]), float(x[1])
    d = math.hypot(corner[0] - px, corner[1] - py)
    if d <= 1e-9:
        return corner, esc.switch_radius
    ux, uy = (corner[0] - px) / d, (corner[1] - py) / d
    eta1, eta2 = scenario.workspace
    wall = scenario.robot.half_width
    reach = min(esc.lookahead, bound - d)
    for c, u, eta in ((corner[0], ux, eta1), (corner[1], uy, eta2)):
        if abs(u) > 1e-12:
            reach = min(reach, ((eta - wall) * math.copysign(1.0, u) - c) / u)
    if reach < esc.switch_radius:
        return towards(x, corner, bound, esc.switch_radius)
    return (corner[0] + reach * ux, corner[1] + reach * uy), reach + esc.switch_radius


SIGHT_STEP = 1.0  # spacing of the points tested along a ray (workspace units)


def clear_reach(scenario: Scenario, p: Point2, corner: Point2, u: Point2, reach: float) -> float:
    """How far (up to ``reach``) beyond ``corner`` along ``u`` the segment from ``p`` keeps
    the half width from every obstacle (less near ``p`` where one is closer)."""
    if reach <= 0:
        return reach
    ext = np.r_[np.arange(SIGHT_STEP, reach, SIGHT_STEP), reach]
    pts = np.asarray(corner, dtype=float) + ext[:, None] * np.asarray(u, dtype=float)
    eta1, eta2 = scenario.workspace
    wall = scenario.robot.half_width
    inside = (np.abs(pts[:, 0]) <= eta1 - wall) & (np.abs(pts[:, 1]) <= eta2 - wall)
    r = np.minimum(wall, 0.95 * route.obstacle_distances(scenario, p))
    polys = route.obstacle_polygons(scenario, r)
    ok = inside
    if polys:
        a = np.broadcast_to(np.asarray(p, dtype=float), pts.shape)
        ok = ok & route.clear_segments(a, pts, shapely.STRtree(polys))
    if ok.all():
        return reach
    first = int(np.argmin(ok))
    return float(ext[first - 1]) if first else 0.0


def straighten(scenario: Scenario, x: np.ndarray, distance: float, attempt: int) -> Point2 | None:
    """After a stall: a point ``distance`` ahead of the tractor along one of the train's own
    axes (the last trailer's heading, the first trailer's, the tractor's; stall number
    ``attempt`` starts at a different one), else half as far, if the segment to it keeps the
    tractor's disc clear of every obstacle and the walls. Driving there pulls the trailers
    out along the chain, out of the wedge they stalled in; the route is planned from it."""
    n = scenario.robot.trailers
    px, py = float(x[0]), float(x[1])
    eta1, eta2 = scenario.workspace
    wall = scenario.robot.half_width
    rho = route.robot_radius(scenario)
    headings = [float(x[2 + n]), float(x[3]), float(x[2])] if n >= 1 else [float(x[2])]
    shift = (attempt - 1) % len(headings)
    headings = headings[shift:] + headings[:shift]
    for d in (distance, 0.5 * distance):
        for th in headings:
            p = (px + d * math.cos(th), py + d * math.sin(th))
            if abs(p[0]) > eta1 - wall or abs(p[1]) > eta2 - wall:
                continue
            if route.segment_clear(scenario, (px, py), p, rho):
                return p
    return None


THROUGH_TURN_DEG = 25.0  # a sharper turn at a corner next to an obstacle gets a carry-through leg
THROUGH_ROOM = 10.0  # a carry-through leg stops this far short of the next obstacle ahead (room to turn)


def carry_through(scenario: Scenario, x: np.ndarray, corner: Point2, after: Point2,
                   esc: EscapeOptions, bound: float) -> tuple[Point2, float] | None:
    """A leg straight on along the train's axis for the train's length, when the route leaves
    ``corner`` (towards ``after``) at more than ``THROUGH_TURN_DEG`` from that axis and the
    corner lies within the half width + ``margin`` + ``route.TIGHT`` of an obstacle:
    the trailers, which cut inside a turn (most stalls on walls and corridors hold a trailer's
    long side against a wall end), then pass the obstacle before the train turns. The axis is
    sum_i l_i (cos theta_i, sin theta_i), the vector from the last trailer's axle to the
    tractor. The leg stops ``THROUGH_ROOM`` short of anything ahead (the segment from the
    tractor keeps the half width); None if no such leg is needed or it would carry the
    tractor less than half the train beyond ``switch_radius``."""
    n = scenario.robot.trailers
    lengths = np.asarray(scenario.robot.lengths, dtype=float)
    th = x[2:3 + n]
    u = np.array([lengths @ np.cos(th), lengths @ np.sin(th)])
    w = np.subtract(after, corner)
    nu, nw = float(np.hypot(*u)), float(np.hypot(*w))
    if nu < 1e-9 or nw < 1e-9:
        return None
    u, w = u / nu, w / nw
    if float(u @ w) > math.cos(math.radians(THROUGH_TURN_DEG)):
        return None
    near = route.obstacle_distances(scenario, corner)
    if not len(near) or near.min() > scenario.robot.half_width + esc.margin + route.TIGHT:
        return None
    p = (float(x[0]), float(x[1]))
    length = float(lengths.sum())
    want = length + esc.switch_radius
    reach = clear_reach(scenario, p, p, (float(u[0]), float(u[1])), min(want + THROUGH_ROOM, bound))
    reach = min(reach - THROUGH_ROOM, want)
    if reach < esc.switch_radius + 0.5 * length:
        return None
    return (p[0] + reach * float(u[0]), p[1] + reach * float(u[1])), esc.switch_radius


def skip_reached(waypoints: deque, x: np.ndarray, radius: float) -> None:
    """Drop intermediate sub-targets the tractor is already within ``radius`` of."""
    while len(waypoints) > 1 and math.hypot(x[0] - waypoints[0][0], x[1] - waypoints[0][1]) <= radius:
        waypoints.popleft()

