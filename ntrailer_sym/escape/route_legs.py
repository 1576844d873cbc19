"""Stage ``route-legs``: the planned route tracked leg by leg (``legs.follow``: sub-targets
within the leg bound, carry-through legs, replans after stalls), where the direct run did not
reach the target."""

from __future__ import annotations

from collections import deque
from typing import TYPE_CHECKING

from .drive import Drive
from .legs import follow
from .stage import Context, Stage, StageResult, static_one_train

if TYPE_CHECKING:
    from ..scenario import Scenario


class RouteLegs(Stage):
    name = "route-legs"

    def applies(self, scenario: Scenario) -> str | None:
        return static_one_train(scenario)

    def attempt(self, context: Context) -> StageResult:
        if context.converged:
            return StageResult(reason="the direct run reached the target")
        sc = context.scenario
        assert context.first_route is not None  # planned wherever this stage applies
        drive = Drive(context.x0.copy(), routes=[(0.0, tuple(sc.start_position), context.first_route)],
                      planning=context.first_planning, prepared=context.prepared)
        follow(drive, sc, context.module, context.params, context.options, context.esc,
               deque(context.first_route), max_replans=context.esc.max_replans)
        context.legs_outcome = drive.outcome
        context.drove(drive, context.first_planning)
        return StageResult(drive)
