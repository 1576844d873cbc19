"""The ``[escape]`` table of a scenario file: its options, their bounds and their validation.

A leaf module (the standard library only): the scene loader imports it without loading the
strategy, the route planner or shapely.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class EscapeOptions:
    """The ``[escape]`` table of a scenario file (all keys optional)."""

    enabled: bool = True  # false: the paper's pure LbCS, one run to the target
    margin: float = 3.0  # clearance planned beyond the bodies' half width (workspace units)
    switch_radius: float = 5.0  # a route corner this close to the tractor counts as passed
    lookahead: float = 50.0  # an intermediate leg aims this far beyond its corner (keeps the speed up)
    stall_time: float = 5.0  # a leg stopped this long away from its sub-target has stalled (s)
    max_replans: int = 4  # replans after stalls before the run ends as stalled
    search_rollouts: int = 400  # lookahead rollouts after the legs stall (stage ``rollouts``; 0: none)
    path_expansions: int = 60000  # nodes per train-aware plan after the rollouts fail (``train-path``; 0: off)
    search_legs: int = 0  # short legs of the tree search after those fail (stage ``tree``; 0: off)


# bounds that keep route planning and the replan loop finite (README, "Bad input and limits")
MAX_DISTANCE = 1e6  # margin, switch_radius, lookahead: the workspace bound of scenario.MAX_LENGTH
MAX_STALL_TIME = 1e7  # s, integrate.MAX_T_FINAL
MAX_REPLANS = 100
MAX_ROLLOUTS = 10000
MAX_TREE_LEGS = 100000
MAX_PATH_EXPANSIONS = 200000  # memory: about 7 poses of n + 3 floats kept per expansion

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
