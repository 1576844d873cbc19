"""Stage ``wait``: among moving obstacles, where the direct run did not arrive (the guard
ended it as an obstacle swept across the train, or every train stood still with an obstacle
in the way), the trains stop and let the obstacles pass: from a point of the direct run
shortly before it failed, every train holds where its tractor stands for a while, then drives
to its real target.

Why it stays sound: both legs are ordinary runs of the timed kernels that start at the run's
own time (``integrate``'s ``start_time``), so every barrier sees every obstacle where its
motion puts it at that moment: no obstacle is treated as static, nothing is planned on a map.
Holding is a leg whose target is where the tractor stands (L's target term pulls it to a
stop there); every barrier holds through it as through any LbCS run.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from .drive import Drive
from .ordered_legs import positions
from .stage import Context, Stage, StageResult, goals, unreachable_reason

if TYPE_CHECKING:
    from ..scenario import Scenario

BACK = (2.0, 5.0, 10.0, 20.0)  # s before the direct run ended: where a hold may start
HOLD = (5.0, 10.0, 20.0, 40.0)  # s held before driving on (shortest first)
STATIC = "no obstacle moves: there is nothing to wait for (the route legs and the searches serve static scenes)"
WAITED_FOR = ("left-domain", "stalled")  # how a direct run ends when an obstacle sweeps across or stands in the way


NEVER_ARRIVED = -1.0  # an arrival radius no distance is within: a hold lasts its whole time


def hold_goals(scenario: Scenario, drive: Drive) -> tuple:
    """Every train's target where its tractor stands now, with the radius NEVER_ARRIVED (a
    train standing still on its own target, as at the start, would otherwise have arrived at
    once), as ``Drive.leg`` takes them."""
    here = positions(scenario, drive.x)
    if not scenario.variant.several:
        return here[0], NEVER_ARRIVED
    return tuple(here), (NEVER_ARRIVED,) * len(here)


def starts(t_end: float) -> list[float]:
    """Times of the direct run a hold may start at: BACK before its end, at least 0, each once."""
    return sorted({max(t_end - back, 0.0) for back in BACK}, reverse=True)


class WaitLegs(Stage):
    name = "wait"

    def applies(self, scenario: Scenario) -> str | None:
        return None if scenario.is_moving else STATIC

    def attempt(self, context: Context) -> StageResult:
        if context.converged:
            return StageResult(reason="the direct run reached every target")
        if not context.reachable:
            return StageResult(reason=unreachable_reason(context))
        direct = context.drive
        if direct is None or direct.outcome not in WAITED_FOR:
            ended = direct.outcome if direct is not None else "nowhere"
            return StageResult(reason=f"the direct run ended {ended}: nothing held it up to wait out")
        sc, opts = context.scenario, context.options
        target, radius = goals(sc)
        tried = 0
        for hold in HOLD:
            for t0 in starts(direct.t):
                base = Drive(context.x0.copy())
                if t0 > 0.0:  # the direct run again up to t0 (deterministic: the same records)
                    base.leg(context.module, sc, context.params, replace(opts, t_final=t0), target, radius, True)
                    if base.outcome == "left-domain":
                        continue
                drive = base.prefix(len(base.pieces))
                drive.kind = "wait"
                where, none = hold_goals(sc, drive)
                until = min(opts.t_final, drive.t + hold)
                drive.leg(context.module, sc, context.params, replace(opts, t_final=until, stall_time=2.0 * hold),
                          where, none, True)
                tried += 1
                if drive.outcome == "left-domain" or drive.t >= opts.t_final - 0.5 * opts.dt:
                    context.drove(drive)
                    continue
                drive.kind = "go"
                drive.leg(context.module, sc, context.params, opts, target, radius, True)
                context.drove(drive)
                if drive.outcome == "converged":
                    note = (f"held {hold:g} s from t = {t0:.2f} s (where the train{'s' if sc.variant.several else ''} "
                            "stood), letting the moving obstacles pass, then drove to the target")
                    return StageResult(drive, note=note)
        held = ", ".join(f"{h:g}" for h in HOLD)
        return StageResult(reason=f"no hold of {held} s from {len(starts(direct.t))} points of the direct run "
                                  f"({tried} tried) reached the target: the direct run is kept")
