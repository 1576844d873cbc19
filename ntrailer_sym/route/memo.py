"""Plans and feasibility answers of recent maps, reused: a sweep over gains, limits or timing
plans the same route for every run (the planner reads only what ``map_key`` holds)."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..scenario import Scenario


MEMO_SIZE = 64
MEMO: OrderedDict[tuple, Any] = OrderedDict()


def map_key(scenario: Scenario) -> tuple:
    """Everything route planning reads from a scenario (all frozen, hashable)."""
    return (scenario.workspace, scenario.ellipses, scenario.lines, scenario.robot,
            tuple(map(float, scenario.target)))


def remember(key: tuple, compute: Callable[[], Any]) -> Any:
    try:
        hash(key)
    except TypeError:  # a scenario built by hand with lists or arrays inside: planned, not remembered
        return compute()
    if key in MEMO:
        MEMO.move_to_end(key)
        return MEMO[key]
    value = MEMO[key] = compute()
    if len(MEMO) > MEMO_SIZE:
        MEMO.popitem(last=False)
    return value
