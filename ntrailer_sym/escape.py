"""Escape from local minima: a global route on the static map, tracked leg by leg by the
same generated Lyapunov controller.

Why this keeps the paper's guarantee: a leg is one ordinary LbCS run whose target (tau1,
tau2) is the leg's sub-target. The target is runtime data in the parameter vector
(``layout`` field ``target``), so the kernels, every barrier (speed, turn rate, hitch
angles, every body against every ellipse, segment and wall) and the guarded integrator
are unchanged. Within a leg L is non-increasing (L-dot = -delta1 v^2 - delta2 omega^2) and
every barrier stays positive, so each leg is as collision-free as a paper run; at a switch
the state is continuous and only the target in L changes (L jumps, which is harmless: the
barriers do not depend on the target). The last leg uses the real target and converges
under the paper's rule (within the target radius, |v|, |omega| below the tolerances).

The strategy (measured in BENCHMARKS.md, ``ntrailer fields``):

1. ``route.feasibility``: a scene where the train provably cannot fit ends at once as
   ``no-route`` with a one-line reason;
2. ``route.plan`` with obstacles inflated by the half width plus ``margin``; a clear direct
   segment to a target within the leg bound (4.) gives one leg to the real target, i.e.
   exactly the paper's pure LbCS; any other route is used only where the paper's own run (one
   leg to the target, simulated first) does not reach the target: where pure LbCS succeeds the
   escape run is that run, so it never takes longer (the planner keeps a long train's
   off-tracking clear and may go the long way round where pure LbCS slips between obstacles);
   with a t_final under the distance to the target over v_max (no run can arrive) the legs run
   alone, and the searches below are skipped;
3. intermediate legs end as soon as the tractor is within ``switch_radius`` of their
   sub-target, without stopping (``arrive_without_stopping`` of the RK loop);
4. every leg's sub-target is within ``leg_bound`` = kappa delta1 v_max of the tractor (route
   segments subdivided, lookahead shortened): the controller's free speed, about the
   distance over delta1, stays below v_max, so S1 is not driven to 0 at arrival (Table 1's
   delta1 = 10 then reaches the target);
5. a leg that stalls (stopped ``stall_time`` s away from its sub-target) triggers a replan
   from where the train stands, with a larger margin (then smaller ones if that has no
   route), at most ``max_replans`` times; each stall is recorded (``Stall``: where, towards
   which sub-target, the barrier nearest zero);
6. where the route leaves a corner next to an obstacle at more than ``THROUGH_TURN_DEG`` from
   the train's axis, the leg that reaches the corner is followed by a *carry-through* leg
   straight on along that axis for the train's length (stopping ``THROUGH_ROOM`` short of
   anything ahead), then a fresh plan from there (event kind ``through``): the trailers,
   which cut inside a turn, pass the wall end before the train turns. Measured: most stalls
   on walls with gaps and corridors held a trailer's long side against a wall end. A
   carry-through leg is an ordinary leg (all barriers, L non-increasing) like any other;
7. where all that did not reach the target, the lookahead search (``lookahead.search``) tries
   changed legs from earlier checkpoints in simulation and keeps the run that gets the train
   farthest (events of kind ``search``; its legs may weaken the obstacle weights, ``with_target``);
8. where that did not reach it and ``path_expansions`` > 0 (the default), a train-aware path
   (``trainpath.rescue``: hybrid A* with every trailer simulated and every body kept clear)
   followed from the start by ordinary legs, replanned from the train's pose where it stalls;
9. where that too did not reach it and ``search_legs`` > 0 (off by default: measured, it rescues
   few scenes for a minute or more of compute each), a tree search over short legs
   (``lookahead.tree``, weighted A* rooted at the kept run's leg starts; at most ``search_legs``
   legs) looks for a sequence of them the strategy or the final leg can finish from (events of
   kind ``search``).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from . import layout
from .integrate import OUTCOMES, Event, IntegrationOptions, Trajectory, integrate

if TYPE_CHECKING:
    from .route import Route
    from .scenario import Scenario

Point2 = tuple[float, float]


@dataclass(frozen=True)
class EscapeOptions:
    """The ``[escape]`` table of a scenario file (all keys optional)."""

    enabled: bool = True  # false: the paper's pure LbCS, one run to the target
    margin: float = 3.0  # clearance planned beyond the bodies' half width (workspace units)
    switch_radius: float = 5.0  # a route corner this close to the tractor counts as passed
    lookahead: float = 50.0  # an intermediate leg aims this far beyond its corner (keeps the speed up)
    stall_time: float = 5.0  # a leg stopped this long away from its sub-target has stalled (s)
    max_replans: int = 4  # replans after stalls before the run ends as stalled
    search_rollouts: int = 400  # lookahead rollouts after the legs alone fail (``lookahead``; 0: none)
    path_expansions: int = 60000  # nodes per train-aware plan after the rollouts fail (``trainpath``; 0: off)
    search_legs: int = 0  # short legs of the tree search after the rollouts fail (``lookahead.tree``; 0: off)


# bounds that keep route planning and the replan loop finite (README, "Bad input and limits")
MAX_DISTANCE = 1e6  # margin, switch_radius, lookahead: the workspace bound of scenario.MAX_LENGTH
MAX_STALL_TIME = 1e7  # s, integrate.MAX_T_FINAL
MAX_REPLANS = 100
MAX_ROLLOUTS = 10000
MAX_TREE_LEGS = 100000
MAX_PATH_EXPANSIONS = 200000  # memory: about 7 poses of n + 3 floats kept per expansion

# Leg length bound (README, "Leg length bound"): no leg's sub-target is farther from the tractor
# than LEG_SPEED_FRACTION delta1 v_max, so the controller's free speed (~ distance / delta1)
# stays below v_max and S1 is not driven to 0 on the way.
LEG_SPEED_FRACTION = 0.8
# ... but never below the workspace diagonal over this: bounds the number of legs (time, memory)
# for degenerate weights (delta1 v_max down to 1e-18 passes the loader)
MAX_LEGS_PER_DIAGONAL = 1000


def leg_bound(scenario: Scenario) -> float:
    """Longest distance from the tractor to a leg's sub-target: kappa delta1 v_max (at least
    the workspace diagonal / MAX_LEGS_PER_DIAGONAL)."""
    eta1, eta2 = scenario.workspace
    floor = 2.0 * math.hypot(eta1, eta2) / MAX_LEGS_PER_DIAGONAL
    return max(LEG_SPEED_FRACTION * scenario.control.delta1 * scenario.limits.v_max, floor)

ESCAPE_KEYS = {"enabled": bool, "margin": float, "switch_radius": float, "lookahead": float, "stall_time": float,
               "max_replans": int, "search_rollouts": int, "path_expansions": int, "search_legs": int}
INT_LIMITS = {"max_replans": MAX_REPLANS, "search_rollouts": MAX_ROLLOUTS, "path_expansions": MAX_PATH_EXPANSIONS,
              "search_legs": MAX_TREE_LEGS}


def parse_options(table: Any, fail: Callable[[str, str], Exception]) -> EscapeOptions:
    """Validate an ``[escape]`` table; ``fail(field, reason)`` builds the loader's one-line error."""
    if table is None:
        return EscapeOptions()
    if not isinstance(table, dict):
        raise fail("escape", f"must be a table, got {type(table).__name__}")
    unknown = sorted(set(table) - set(ESCAPE_KEYS))
    if unknown:
        raise fail(f"escape.{unknown[0]}", "unknown key")
    values: dict[str, Any] = {}
    for key, value in table.items():
        where = f"escape.{key}"
        kind = ESCAPE_KEYS[key]
        if kind is bool:
            if not isinstance(value, bool):
                raise fail(where, f"must be true or false, got {value!r}")
        elif kind is int:
            if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= INT_LIMITS[key]:
                shown = value if not isinstance(value, int) or abs(value) < 10**12 else "a huge integer"
                raise fail(where, f"must be an integer from 0 to {INT_LIMITS[key]}, got {shown!r}")
        else:
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise fail(where, f"must be a finite number, got {value!r}")
            value = float(value)
            if key == "margin" and value < 0:
                raise fail(where, f"must be non-negative, got {value:g}")
            if key != "margin" and value <= 0:
                raise fail(where, f"must be positive, got {value:g}")
            limit = MAX_STALL_TIME if key == "stall_time" else MAX_DISTANCE
            if value > limit:
                raise fail(where, f"must be at most {limit:g}, got {value:g}")
        values[key] = value
    return EscapeOptions(**values)


@dataclass(frozen=True)
class Stall:
    """A leg that ended stalled: when, where the tractor stood, its sub-target, and the
    barrier closest to zero there (the constraint the train is held against)."""

    t: float
    position: Point2
    sub_target: Point2
    barrier: str  # layout.barrier_name of the smallest barrier
    value: float

    def as_dict(self) -> dict:
        return {"t": self.t, "position": list(self.position), "sub_target": list(self.sub_target),
                "barrier": self.barrier, "value": self.value}


def _stall(scenario: Scenario, module: ModuleType, params: np.ndarray, x: np.ndarray, t: float,
           target: Point2) -> Stall:
    b = module.barriers(x, with_target(scenario, params, target))
    k = int(np.argmin(b))
    return Stall(t, (float(x[0]), float(x[1])), (float(target[0]), float(target[1])),
                 layout.barrier_name(scenario.shape, k), float(b[k]))


@dataclass(frozen=True)
class EscapeReport:
    """What the strategy did, for summary.json."""

    route: tuple[Point2, ...]  # the first plan's corners (last: the target)
    routes: tuple[tuple[float, Point2, tuple[Point2, ...]], ...]  # every plan: (time, from, corners)
    margin: float | None  # margin of the first plan (None: no plan was possible)
    planning_time: float  # wall seconds in route.feasibility and route.plan, all replans
    first_planning_time: float  # wall seconds of route.feasibility and the first plan (before the first step)
    legs: int
    replans: int
    no_route: str = ""  # the reason, for outcome no-route
    note: str = ""
    stalls: tuple[Stall, ...] = ()  # every leg that ended stalled, where and against what
    search: dict | None = None  # the lookahead search, if the legs alone did not reach the target

    def as_dict(self) -> dict:
        return {"route": [list(p) for p in self.route],
                "routes": [{"t": t, "from": list(a), "corners": [list(p) for p in c]} for t, a, c in self.routes],
                "margin": self.margin, "planning_time": self.planning_time,
                "first_planning_time": self.first_planning_time,
                "legs": self.legs, "replans": self.replans, "no_route": self.no_route, "note": self.note,
                "stalls": [st.as_dict() for st in self.stalls], "search": self.search}


OBSTACLE_WEIGHTS = ("xi", "xi_star", "varsigma", "varsigma_star")  # what a leg's ``weight`` scales


def with_target(scenario: Scenario, params: np.ndarray, target: Point2, weight: float = 1.0) -> np.ndarray:
    """A copy of ``params`` steering to ``target``, with the obstacle weights (xi, xi*,
    varsigma, varsigma*) times ``weight`` (the lookahead search's legs may weaken them: any
    positive weight keeps every barrier, a weaker one lets the train into narrower passages)."""
    out = params.copy()
    f = layout.field(scenario.shape, "target")
    out[f.offset: f.offset + 2] = target
    if weight != 1.0:
        for name in OBSTACLE_WEIGHTS:
            g = layout.field(scenario.shape, name)
            out[g.offset: g.offset + g.size] *= weight
    return out


def _margins(base: float, attempt: int) -> list[float]:
    """Margins to try for plan number ``attempt`` (0: the first): grow with each stall, and
    fall back to smaller ones (down to the bare half width) when a wide margin closes the map."""
    first = base * (1.0 + 0.5 * attempt) if base > 0 else 0.5 * attempt
    return [first, *(first * f for f in (0.5, 0.25) if first * f > 0.05), 0.0] if first > 0 else [0.0]


def _plan(scenario: Scenario, base: float, attempt: int, start: Point2, run: float | None = None) -> Route | None:
    from . import route  # shapely and networkx load only when a route is planned

    for margin in _margins(base, attempt):
        found = route.plan(scenario, margin, start=start, run=run)
        if found is not None:
            return found
    return None


@dataclass
class Drive:
    """The legs driven so far, while driving (joined into one Trajectory at the end): the
    search (``lookahead``) restarts copies of it from the start of an earlier leg."""

    x: np.ndarray  # the state at the end of the last leg
    pieces: list[Trajectory] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)  # one per leg after the first
    routes: list[tuple[float, Point2, tuple[Point2, ...]]] = field(default_factory=list)
    stalls: list[Stall] = field(default_factory=list)
    t: float = 0.0
    records: int = 0
    accepted: int = 0
    rejected: int = 0
    outcome: str = "timeout"
    failure: str = ""
    first_target: Point2 | None = None
    first_weight: float = 1.0
    replans: int = 0
    careful: bool = False  # after a stall: legs aimed at the route's corners themselves
    planning: float = 0.0  # wall seconds of route planning
    kind: str = ""  # the kind of the next leg's event
    x0: np.ndarray | None = None  # the state the first leg starts from (default: x)

    def __post_init__(self) -> None:
        if self.x0 is None:
            self.x0 = self.x.copy()

    def leg_starts(self) -> list[tuple[float, np.ndarray]]:
        """(time, state) at the start of every leg: each leg starts where the one before ended
        (the time summed as ``leg`` sums it, so equal to the last digit)."""
        out, t = [], 0.0
        for k, piece in enumerate(self.pieces):
            out.append((t, self.x0 if k == 0 else self.pieces[k - 1].x[-1]))
            t += piece.t_end
        return out

    def prefix(self, leg: int) -> Drive:
        """A copy as it stood at the start of leg ``leg`` (the legs before it kept; ``leg`` =
        the number of legs: a copy of the whole run)."""
        if leg >= len(self.pieces):
            return replace(self, x=self.x.copy(), pieces=list(self.pieces), events=list(self.events),
                           routes=list(self.routes), stalls=list(self.stalls))
        t, x = self.leg_starts()[leg]
        before = self.pieces[:leg]
        stalls = [st for st in self.stalls if st.t <= t]
        return replace(self, x=x.copy(), pieces=before, events=self.events[:max(leg - 1, 0)],
                       routes=[r for r in self.routes if r[0] <= t], stalls=stalls, t=t,
                       records=sum(len(p.t) for p in before), accepted=sum(p.steps_accepted for p in before),
                       rejected=sum(p.steps_rejected for p in before),
                       outcome=before[-1].outcome if before else "timeout",
                       failure=before[-1].failure if before else "",
                       first_target=self.first_target if leg else None, first_weight=self.first_weight if leg else 1.0,
                       replans=len(stalls), careful=bool(stalls))

    def leg(self, module: ModuleType, scenario: Scenario, params: np.ndarray, options: IntegrationOptions,
            target: Point2, radius: float, final: bool, weight: float = 1.0) -> Trajectory | None:
        """Drive one leg towards ``target`` (None: no time or steps left, outcome timeout)."""
        remaining = options.t_final - self.t
        budget = options.max_steps - self.accepted - self.rejected
        if self.pieces and (remaining <= 0.5 * options.dt or budget <= 0):
            self.outcome = "timeout"
            return None
        # the summed leg times drift from the step grid by round-off: a remainder a hair below
        # dt is one more step (the integrator refuses t_final < dt)
        remaining = max(remaining, options.dt)
        if self.first_target is None:
            self.first_target, self.first_weight = target, weight
        else:
            self.events.append(Event(self.t, self.records, target, self.kind, weight))
        leg = integrate(module, self.x, with_target(scenario, params, target, weight), target=target,
                        target_radius=radius, options=replace(options, t_final=remaining, max_steps=budget),
                        arrive_without_stopping=not final)
        self.pieces.append(replace(leg, t=leg.t + self.t))
        self.records += len(leg.t)
        self.t += leg.t_end
        self.accepted += leg.steps_accepted
        self.rejected += leg.steps_rejected
        self.x = leg.x[-1].copy()
        self.outcome, self.failure = leg.outcome, leg.failure
        return leg

    def trajectory(self) -> Trajectory:
        traj = _join(self.pieces, self.events, self.outcome, self.failure, [self.accepted, self.rejected],
                     self.t, self.first_target)
        return replace(traj, routes=tuple(self.routes), first_weight=self.first_weight)


DIRECT_NOTE = "the paper's direct run reached the target: no route leg was needed"  # summary.json escape.note


def run(scenario: Scenario, module: ModuleType, options: IntegrationOptions,
        escape: EscapeOptions | None = None) -> tuple[Trajectory, EscapeReport]:
    """Route, then one guarded integration per leg; the legs joined into one Trajectory."""
    from . import route

    esc = escape or scenario.escape
    params = scenario.params()
    x0 = scenario.initial_state()
    clock = time.perf_counter()
    blocked = route.feasibility(scenario)
    if blocked is not None:
        planning = time.perf_counter() - clock
        return _no_route(scenario, module, x0, params, blocked.reason), EscapeReport(
            (), (), None, planning, planning, 0, 0, no_route=blocked.reason)
    plan = _plan(scenario, esc.margin, 0, scenario.start_position)
    first_planning = time.perf_counter() - clock
    note = "" if plan is not None else "no route found by the planner at any margin: one direct leg"
    bound = leg_bound(scenario)
    origin0 = tuple(scenario.start_position)
    waypoints: deque[Point2] = deque(route.subdivide(origin0, plan.waypoints if plan else (tuple(scenario.target),),
                                                     _piece(bound, esc.switch_radius)))
    first_route = tuple(waypoints)
    # |v| <= v_max (S1 > 0) bounds the tractor's speed: with less time than the distance to the
    # target radius over v_max no run can arrive, so neither the direct run nor the rescues run
    reachable = options.t_final * scenario.limits.v_max >= (math.dist(origin0, scenario.target)
                                                            - scenario.target_radius)
    direct = None
    if reachable and first_route != (tuple(scenario.target),):
        # the route has legs: the paper's own run (one leg to the target) goes first and is the
        # run wherever it reaches the target, so escape never costs time where pure LbCS works
        # (the planner keeps a long train's off-tracking clear and may go the long way round)
        direct = Drive(x0, planning=first_planning)
        direct.leg(module, scenario, params, options, tuple(scenario.target), scenario.target_radius, True)
    if direct is not None and direct.outcome == "converged":
        drive = direct
        note = DIRECT_NOTE
    else:
        drive = Drive(x0, routes=[(0.0, tuple(scenario.start_position), first_route)], planning=first_planning)
        follow(drive, scenario, module, params, options, esc, waypoints, max_replans=esc.max_replans)
    from . import lookahead, trainpath

    found = grown = traced = None
    if not reachable:
        short = (f"t_final {options.t_final:g} s is under the distance to the target over v_max: no run can "
                 "reach it, so no direct run or search was tried")
        note = f"{note}; {short}" if note else short
    if reachable and drive.outcome != "converged" and esc.search_rollouts > 0:
        drive, found = lookahead.search(drive, scenario, module, params, options, esc, esc.search_rollouts)
    if reachable and drive.outcome != "converged" and esc.path_expansions > 0:
        rescued, traced = trainpath.rescue(scenario, module, params, options, esc, esc.path_expansions)
        if rescued is not None:
            rescued.planning += drive.planning
            drive = rescued
            note = ("the route's legs did not reach the target; a train-aware path (trainpath) was followed "
                    "from the start")
    if reachable and drive.outcome != "converged" and esc.search_legs > 0:
        drive, grown = lookahead.tree(drive, scenario, module, params, options, esc, esc.search_legs)
    search = None
    if found or grown or traced:  # summary.json: the rollouts' report, with the path's and the tree's inside it
        search = {**asdict(found or lookahead.SearchReport(0, 0, 0.0, False)), "path": traced and asdict(traced),
                  "tree": grown and asdict(grown)}
        search["reached"] = drive.outcome == "converged"
    report = EscapeReport(first_route, tuple(drive.routes), plan.margin if plan else None, drive.planning,
                          first_planning, len(drive.pieces), drive.replans, note=note, stalls=tuple(drive.stalls),
                          search=search)
    return drive.trajectory(), report


def follow(drive: Drive, scenario: Scenario, module: ModuleType, params: np.ndarray, options: IntegrationOptions,
           esc: EscapeOptions, waypoints: deque[Point2], *, max_replans: int,
           through: tuple[Point2, float] | None = None, run: float | None = None, weight: float = 1.0,
           carry: bool = True) -> Drive:
    """Drive leg by leg along ``waypoints`` (carry-through legs, replans after stalls, at most
    ``max_replans`` more) until the target is reached, the run fails, or time runs out;
    ``run``: the passage runs of every plan (``route.plan``); ``weight``: every leg's obstacle
    weights over the scenario's (``with_target``)."""
    from . import route

    bound = leg_bound(scenario)
    piece = _piece(bound, esc.switch_radius)
    leg_options = replace(options, stall_time=esc.stall_time)
    replans_left = max_replans
    while True:
        x = drive.x
        _skip_reached(waypoints, x, esc.switch_radius)
        clamped = _distance(x, waypoints[0]) > bound  # the tractor strayed: a bounded leg towards it
        final = len(waypoints) == 1 and not clamped and through is None
        if through is not None:
            target, radius = through
            clamped = True  # no corner is popped when it ends
        elif final:
            target, radius = waypoints[0], scenario.target_radius
        elif drive.careful or clamped:  # after a stall: careful legs, aimed at the corners themselves
            target, radius = _towards(x, waypoints[0], bound, esc.switch_radius)
        else:
            target, radius = _aim(scenario, x, waypoints[0], esc, bound)
        leg = drive.leg(module, scenario, params, leg_options, target, radius, final, weight)
        if leg is None:
            break
        x = drive.x
        if leg.outcome == "stalled":
            drive.stalls.append(_stall(scenario, module, params, x, drive.t, target))
        if leg.outcome == "converged":
            if final:
                break
            if through is not None:  # past the corner with the whole train: a fresh plan from here
                through = None
                clock = time.perf_counter()
                here = (float(x[0]), float(x[1]))
                again = _plan(scenario, esc.margin, 0, here, run)
                drive.planning += time.perf_counter() - clock
                corners = again.waypoints if again else (tuple(scenario.target),)
                waypoints = deque(route.subdivide(here, corners, piece))
                drive.routes.append((drive.t, here, tuple(waypoints)))
                drive.kind = "through"
                continue
            if not clamped:
                corner = waypoints.popleft()
                if waypoints and carry:
                    through = _carry_through(scenario, x, corner, waypoints[0], esc, bound)
            drive.kind = "reached"
            continue
        if leg.outcome != "stalled" or replans_left <= 0:
            break
        through = None
        drive.replans += 1
        drive.careful = True
        replans_left -= 1
        clock = time.perf_counter()
        ahead = _straighten(scenario, x, esc.switch_radius * 3.0, drive.replans)
        origin = ahead or (float(x[0]), float(x[1]))
        again = _plan(scenario, esc.margin, drive.replans, origin, run)
        drive.planning += time.perf_counter() - clock
        corners = ((ahead,) if ahead else ()) + (again.waypoints if again else (tuple(scenario.target),))
        waypoints = deque(route.subdivide((float(x[0]), float(x[1])), corners, piece))
        drive.routes.append((drive.t, (float(x[0]), float(x[1])), tuple(waypoints)))
        drive.kind = "replanned"
    return drive


def _piece(bound: float, switch_radius: float) -> float:
    """Longest route segment between sub-targets: a leg ends up to ``switch_radius`` short of
    its corner, so the next sub-target is at most ``bound`` away from where it ends."""
    return max(bound - switch_radius, 0.5 * bound)


def _distance(x: np.ndarray, p: Point2) -> float:
    return math.hypot(p[0] - float(x[0]), p[1] - float(x[1]))


def _towards(x: np.ndarray, p: Point2, bound: float, switch_radius: float) -> tuple[Point2, float]:
    """Sub-target and switch radius of a leg aimed at ``p`` itself: ``p`` (radius
    ``switch_radius``), or, if ``p`` is farther than ``bound``, the point ``bound`` from the
    tractor on the segment to it, with a radius below ``bound`` (the leg must move to end)."""
    d = _distance(x, p)
    if d <= bound:
        return p, switch_radius
    f = bound / d
    return ((float(x[0]) + f * (p[0] - float(x[0])), float(x[1]) + f * (p[1] - float(x[1]))),
            min(switch_radius, 0.5 * bound))


def _aim(scenario: Scenario, x: np.ndarray, corner: Point2, esc: EscapeOptions,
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
        return _towards(x, corner, bound, esc.switch_radius)
    return (corner[0] + reach * ux, corner[1] + reach * uy), reach + esc.switch_radius


SIGHT_STEP = 1.0  # spacing of the points tested along a ray (workspace units)


def _clear_reach(scenario: Scenario, p: Point2, corner: Point2, u: Point2, reach: float) -> float:
    """How far (up to ``reach``) beyond ``corner`` along ``u`` the segment from ``p`` keeps
    the half width from every obstacle (less near ``p`` where one is closer)."""
    from . import route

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
        ok = ok & route._clear(a, pts, route.shapely.STRtree(polys))
    if ok.all():
        return reach
    first = int(np.argmin(ok))
    return float(ext[first - 1]) if first else 0.0


def _straighten(scenario: Scenario, x: np.ndarray, distance: float, attempt: int) -> Point2 | None:
    """After a stall: a point ``distance`` ahead of the tractor along one of the train's own
    axes (the last trailer's heading, the first trailer's, the tractor's; stall number
    ``attempt`` starts at a different one), else half as far, if the segment to it keeps the
    tractor's disc clear of every obstacle and the walls. Driving there pulls the trailers
    out along the chain, out of the wedge they stalled in; the route is planned from it."""
    from . import route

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


def _carry_through(scenario: Scenario, x: np.ndarray, corner: Point2, after: Point2,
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
    from . import route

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
    reach = _clear_reach(scenario, p, p, (float(u[0]), float(u[1])), min(want + THROUGH_ROOM, bound))
    reach = min(reach - THROUGH_ROOM, want)
    if reach < esc.switch_radius + 0.5 * length:
        return None
    return (p[0] + reach * float(u[0]), p[1] + reach * float(u[1])), esc.switch_radius


def _skip_reached(waypoints: deque, x: np.ndarray, radius: float) -> None:
    """Drop intermediate sub-targets the tractor is already within ``radius`` of."""
    while len(waypoints) > 1 and math.hypot(x[0] - waypoints[0][0], x[1] - waypoints[0][1]) <= radius:
        waypoints.popleft()


def _join(pieces: list[Trajectory], events: list[Event], outcome: str, failure: str, steps: list[int],
          t_end: float, first_target: Point2 | None) -> Trajectory:
    return Trajectory.join(pieces, outcome=outcome, failure=failure, steps_accepted=steps[0],
                           steps_rejected=steps[1], t_end=t_end, events=tuple(events), first_target=first_target)


def _no_route(scenario: Scenario, module: ModuleType, x0: np.ndarray, params: np.ndarray, reason: str) -> Trajectory:
    """A one-record trajectory at the start (nothing was integrated)."""
    L, ldot, s1, s2, minb, _ = module.evaluate(x0, params)
    one = lambda v: np.array([float(v)])  # noqa: E731
    return Trajectory(scenario.variant, tuple(module.STATE), one(0.0), x0[None].copy(), one(L), one(ldot), one(s1),
                      one(s2), one(minb), one(scenario.integration.dt), OUTCOMES[4], 0, 0, 0.0, reason)
