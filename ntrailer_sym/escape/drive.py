"""A run driven leg by leg (``Drive``): every leg one guarded integration of the generated
LbCS controller towards a sub-target, the legs joined into one Trajectory at the end.

Why a leg keeps the paper's guarantee: its target (tau1, tau2) is runtime data in the
parameter vector (``layout`` field ``target``), so the kernels, every barrier and the guarded
integrator are unchanged; within a leg L is non-increasing and every barrier stays positive;
at a switch the state is continuous and only the target in L changes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import layout
from ..integrate import OUTCOMES, Event, IntegrationOptions, Trajectory, integrate

if TYPE_CHECKING:
    from ..scenario import Scenario

Point2 = tuple[float, float]

# Leg length bound (README, "Leg length bound"): no leg's sub-target is farther from the tractor
# than LEG_SPEED_FRACTION delta1 v_max, so the controller's free speed (~ distance / delta1)
# stays below v_max and S1 is not driven to 0 on the way.
LEG_SPEED_FRACTION = 0.8
# ... but never below the workspace diagonal over this: bounds the number of legs (time, memory)
# for degenerate weights (delta1 v_max down to 1e-18 passes the loader)
MAX_LEGS_PER_DIAGONAL = 1000

OBSTACLE_WEIGHTS = ("xi", "xi_star", "varsigma", "varsigma_star")  # what a leg's ``weight`` scales


def leg_bound(scenario: Scenario) -> float:
    """Longest distance from the tractor to a leg's sub-target: kappa delta1 v_max (at least
    the workspace diagonal / MAX_LEGS_PER_DIAGONAL)."""
    eta1, eta2 = scenario.workspace
    floor = 2.0 * math.hypot(eta1, eta2) / MAX_LEGS_PER_DIAGONAL
    return max(LEG_SPEED_FRACTION * scenario.control.delta1 * scenario.limits.v_max, floor)


def with_target(scenario: Scenario, params: np.ndarray, target: Point2, weight: float = 1.0) -> np.ndarray:
    """A copy of ``params`` steering to ``target``, with the obstacle weights (xi, xi*,
    varsigma, varsigma*) times ``weight`` (the searches' legs may weaken them: any positive
    weight keeps every barrier, a weaker one lets the train into narrower passages)."""
    out = params.copy()
    f = layout.field(scenario.shape, "target")
    out[f.offset: f.offset + 2] = target
    if weight != 1.0:
        for name in OBSTACLE_WEIGHTS:
            g = layout.field(scenario.shape, name)
            out[g.offset: g.offset + g.size] *= weight
    return out


def with_targets(scenario: Scenario, params: np.ndarray, targets: tuple[Point2, ...]) -> np.ndarray:
    """A copy of the joint ``params`` of a several-train scene with train k steering to
    ``targets[k]`` (each train's target sits in its own block, ``Scenario.params``)."""
    out = params.copy()
    offset = 0
    for shape, target in zip(scenario.variant.shapes, targets):
        f = layout.field(shape, "target")
        out[offset + f.offset: offset + f.offset + 2] = target
        offset += layout.param_size(shape)
    return out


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


def stall_at(scenario: Scenario, module: ModuleType, params: np.ndarray, x: np.ndarray, t: float,
             target: Point2) -> Stall:
    """The ``Stall`` of a leg towards ``target`` that stopped in state ``x`` at time ``t``."""
    b = module.barriers(x, with_target(scenario, params, target))
    k = int(np.argmin(b))
    return Stall(t, (float(x[0]), float(x[1])), (float(target[0]), float(target[1])),
                 layout.barrier_name(scenario.shape, k), float(b[k]))


@dataclass
class Drive:
    """The legs driven so far, while driving (joined into one Trajectory at the end): the
    searches restart copies of it from the start of an earlier leg (``prefix``)."""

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
    prepared: Any = None  # batch.PreparedRun: the first leg, integrated ahead, taken if its inputs match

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
            target: Any, radius: Any, final: bool, weight: float = 1.0, focus: int = 0) -> Trajectory | None:
        """Drive one leg towards ``target`` (None: no time or steps left, outcome timeout).
        Several trains: ``target`` and ``radius`` hold one per train, the events record train
        ``focus``'s; moving obstacles: the leg starts at the run's time ``t`` (``integrate``'s
        ``start_time``), so it sees every obstacle where it is then."""
        remaining = options.t_final - self.t
        budget = options.max_steps - self.accepted - self.rejected
        if self.pieces and (remaining <= 0.5 * options.dt or budget <= 0):
            self.outcome = "timeout"
            return None
        # the summed leg times drift from the step grid by round-off: a remainder a hair below
        # dt is one more step (the integrator refuses t_final < dt)
        remaining = max(remaining, options.dt)
        named = tuple(target[focus]) if scenario.variant.several else target
        if self.first_target is None:
            self.first_target, self.first_weight = named, weight
        else:
            self.events.append(Event(self.t, self.records, named, self.kind, weight))
        variant = scenario.variant
        if variant.several:  # target, radius: one per train; ``focus``: the train the event names
            p = with_targets(scenario, params, target)
            goal = dict(target=list(target), target_radius=list(radius))
        else:
            p = with_target(scenario, params, target, weight)
            goal = dict(target=target, target_radius=radius)
        if not (variant.several or variant.timed):
            goal["arrive_without_stopping"] = not final
        if variant.timed:  # the obstacles where they are at the leg's own time (the run's clock, not 0)
            goal.update(motion=scenario.motion_vector(), start_time=self.t)
        leg_options = replace(options, t_final=remaining, max_steps=budget)
        ahead, self.prepared = self.prepared, None  # only ever the first leg
        if ahead is not None and not self.pieces and not (variant.several or variant.timed) \
                and ahead.matches(self.x, p, target, radius, leg_options, goal["arrive_without_stopping"]):
            leg = ahead.trajectory
        else:
            leg = integrate(module, self.x, p, options=leg_options, **goal)
        self.pieces.append(replace(leg, t=leg.t + self.t))
        self.records += len(leg.t)
        self.t += leg.t_end
        self.accepted += leg.steps_accepted
        self.rejected += leg.steps_rejected
        self.x = leg.x[-1].copy()
        self.outcome, self.failure = leg.outcome, leg.failure
        return leg

    def merge_last(self) -> None:
        """The last two legs as one leg (a leg driven in pieces towards the same target: the
        second piece continues the first from its end state, so no switch lies between them)."""
        a, b = self.pieces[-2], self.pieces[-1]
        self.pieces[-2:] = [Trajectory.join([a, b], outcome=b.outcome, failure=b.failure,
                                            steps_accepted=a.steps_accepted + b.steps_accepted,
                                            steps_rejected=a.steps_rejected + b.steps_rejected,
                                            t_end=a.t_end + b.t_end)]
        self.events.pop()

    def trajectory(self) -> Trajectory:
        traj = join_pieces(self.pieces, self.events, self.outcome, self.failure, [self.accepted, self.rejected],
                           self.t, self.first_target)
        return replace(traj, routes=tuple(self.routes), first_weight=self.first_weight)


def join_pieces(pieces: list[Trajectory], events: list[Event], outcome: str, failure: str, steps: list[int],
                t_end: float, first_target: Point2 | None) -> Trajectory:
    """The legs' trajectories as one (records, wall and compile times summed)."""
    return Trajectory.join(pieces, outcome=outcome, failure=failure, steps_accepted=steps[0],
                           steps_rejected=steps[1], t_end=t_end, events=tuple(events), first_target=first_target)


def no_route_trajectory(scenario: Scenario, module: ModuleType, x0: np.ndarray, params: np.ndarray,
                        reason: str) -> Trajectory:
    """A one-record trajectory at the start, outcome no-route (nothing was integrated)."""
    L, ldot, s1, s2, minb, _ = module.evaluate(x0, params)
    one = lambda v: np.array([float(v)])  # noqa: E731
    return Trajectory(scenario.variant, tuple(module.STATE), one(0.0), x0[None].copy(), one(L), one(ldot), one(s1),
                      one(s2), one(minb), one(scenario.integration.dt), OUTCOMES[4], 0, 0, 0.0, reason)
