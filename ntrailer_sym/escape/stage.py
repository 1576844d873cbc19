"""The one interface of the escape strategy's stages (``Stage``) and what they share while a
run is escaped (``Context``).

A stage says where it applies (``applies``: None, or the plain reason it is not used on such
a scene) and tries its part (``attempt``: the run to keep, or the reason it did nothing).
The stages run in order (``strategy.STAGES``); each sees the run the ones before it kept.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..integrate import IntegrationOptions
from .drive import Drive, Point2
from .options import EscapeOptions

if TYPE_CHECKING:
    from ..route import Route
    from ..scenario import Scenario


@dataclass
class Context:
    """One escape run as the stages see it: the scene, its kernels, the options, the first
    route (None where the route planner is not used), and the run kept so far."""

    scenario: Scenario
    module: ModuleType
    options: IntegrationOptions
    esc: EscapeOptions
    params: np.ndarray
    x0: np.ndarray
    plan: Route | None = None  # the first plan (None: no plan, or no planning on this scene)
    first_route: tuple[Point2, ...] | None = None  # its sub-targets (None: the route stages do not apply)
    first_planning: float = 0.0  # wall seconds of feasibility and the first plan
    drive: Drive | None = None  # the run kept so far
    legs_outcome: str = ""  # how the route legs' run ended ("" if they did not run)
    reports: dict[str, dict] = field(default_factory=dict)  # the searches' reports by stage name
    integration: float = 0.0  # wall seconds integrating in the direct and route-legs stages (kept or not)
    planning: float = 0.0  # wall seconds of route planning outside the searches (first plan, replans)
    prepared: Any = None  # batch.PreparedRun: the direct run integrated ahead (None: integrate it here)

    def drove(self, drive: Drive, planned_before: float = 0.0) -> None:
        """Count a run's integration and its planning beyond ``planned_before`` (already counted)."""
        self.integration += sum(p.wall_time for p in drive.pieces)
        self.planning += drive.planning - planned_before

    @property
    def reachable(self) -> bool:
        """|v| <= v_max (S1 > 0) bounds the tractor's speed: with less time than the distance to
        the target radius over v_max no run can arrive."""
        trains = [self.scenario.train_scenario(k) for k in range(len(self.scenario.trains))]
        return all(self.options.t_final * t.limits.v_max >= math.dist(tuple(t.start_position), t.target)
                   - t.target_radius for t in trains)

    @property
    def converged(self) -> bool:
        return self.drive is not None and self.drive.outcome == "converged"


@dataclass(frozen=True)
class StageResult:
    """``drive``: the run to keep from now on (None: keep the one there is); ``reason``: why
    the stage did nothing (""  if it ran); ``note``: replaces the summary's note if given."""

    drive: Drive | None = None
    reason: str = ""
    note: str = ""


class Stage(ABC):
    """One stage of the escape strategy."""

    name: str = ""

    @abstractmethod
    def applies(self, scenario: Scenario) -> str | None:
        """None where the stage is sound on scenes like this one, else the plain reason it is not used."""

    @abstractmethod
    def attempt(self, context: Context) -> StageResult:
        """Try the stage's part on the run so far."""


MOVING = "obstacles move: the route planner and the searches plan on a static map"
SEVERAL_TRAINS = "several trains: the route planner and the searches plan for one train"


def goals(scenario: Scenario) -> tuple:
    """The real target and radius as ``Drive.leg`` takes them: one point and radius, or for
    several trains a tuple of each, one per train."""
    if not scenario.variant.several:
        return tuple(scenario.target), scenario.target_radius
    trains = [scenario.train_scenario(k) for k in range(len(scenario.trains))]
    return tuple(tuple(t.target) for t in trains), tuple(t.target_radius for t in trains)


def static_one_train(scenario: Scenario) -> str | None:
    """None on a scene with one train among static obstacles (where the planned stages are
    sound), else why not."""
    if scenario.is_moving:
        return MOVING
    if len(scenario.trains) > 1:
        return SEVERAL_TRAINS
    return None


def unreachable_reason(context: Context) -> str:
    return (f"t_final {context.options.t_final:g} s is under the distance to the target over v_max: "
            "no run can reach it")


def rescue_reason(context: Context, budget_key: str) -> str | None:
    """Why a rescue search does not run on this run (None: it runs). The searches are for a
    run that is stuck: they run only where the route legs' run ended ``stalled``, not where it
    ran out of time while still moving (more t_final, not a search, is what that run needs),
    left the domain (a numerical failure) or reached the target; and never where no run can
    reach the target in t_final (every search restarts from the start or an earlier leg)."""
    if getattr(context.esc, budget_key) <= 0:
        return f"off ([escape] {budget_key} = 0)"
    if context.converged:
        return "the run reached the target before this stage"
    if not context.reachable:
        return unreachable_reason(context)
    if context.legs_outcome != "stalled":
        ended = {"timeout": "ran out of time while still moving (timeout, no stall at the end): nothing is stuck",
                 "left-domain": "left the domain (a numerical failure, not a stall)"}
        return f"the route legs' run {ended.get(context.legs_outcome, f'ended {context.legs_outcome!r}')}"
    return None
