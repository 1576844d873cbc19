"""Escape from local minima: the paper's direct run first, then a global route on the static
map tracked leg by leg by the same generated Lyapunov controller, then rescue searches where
the legs stall (docs/escape.md).

Modules: ``options`` (the ``[escape]`` table; a leaf the scene loader imports), ``stage``
(the stages' interface), ``strategy`` (``run``, the one entry point), one module per stage
(``direct``, ``route_legs``, ``ordered_legs``, ``wait``, ``rollouts``, ``train_path``, ``tree``)
and what they share
(``drive``: legs and runs; ``legs``: following a route; ``progress``: the train's distance
to go; ``train_planner``: hybrid A* for the whole train; ``report``: summary.json).

The names below load lazily, so importing ``ntrailer_sym.escape.options`` loads neither the
strategy nor the route planner.
"""

from __future__ import annotations

import importlib
from typing import Any

_LAZY = {"run": "strategy", "STAGES": "strategy", "EscapeReport": "report", "DIRECT_NOTE": "report",
         "EscapeOptions": "options", "parse_options": "options", "ESCAPE_KEYS": "options",
         "Drive": "drive", "with_target": "drive", "leg_bound": "drive", "Stage": "stage"}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name not in _LAZY:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{_LAZY[name]}"), name)
