"""Stage ``direct``: the paper's own run, one leg to the real target with the scenario's
options. Where it reaches the target it is the run, so the escape strategy never takes longer
than pure LbCS where pure LbCS works (the planner keeps a long train's off-tracking clear and
may go the long way round where pure LbCS slips between obstacles)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .drive import Drive
from .report import DIRECT_NOTE
from .stage import Context, Stage, StageResult, goals, unreachable_reason

if TYPE_CHECKING:
    from ..scenario import Scenario


class DirectRun(Stage):
    name = "direct"

    def applies(self, scenario: Scenario) -> str | None:
        return None  # every scene (several trains, moving obstacles): it is the paper's run

    def attempt(self, context: Context) -> StageResult:
        sc = context.scenario
        target, radius = goals(sc)
        if context.first_route is not None:  # the route legs follow, where the planner was used
            if not context.reachable:
                return StageResult(reason=f"{unreachable_reason(context)}: the route legs run alone")
            if context.first_route == (target,):
                return StageResult(reason="the route is the straight segment to the target: the route legs' "
                                          "first leg is the direct run")
        drive = Drive(context.x0.copy(), planning=context.first_planning, prepared=context.prepared)
        drive.leg(context.module, sc, context.params, context.options, target, radius, True)
        context.drove(drive, context.first_planning)
        if drive.outcome == "converged":
            return StageResult(drive, note=DIRECT_NOTE)
        # not reached: kept where no one-train route legs follow (the only run so far); on
        # several trains the ordered legs replace it only where they reach every target
        return StageResult(drive if context.first_route is None else None)
