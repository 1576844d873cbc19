"""Everything ``ntrailer tune`` takes from the sweep code, in one place.

Tune shares the sweeps' field paths, their one-run function and their result columns, so a
tuned trial's runs are exactly the rows a sweep would write.  Only this module imports
``ntrailer_sym.sweep``; when the sweep code moves (a package split by job), re-point these
imports and nothing else.
"""

from __future__ import annotations

import pickle
from typing import Any

from .. import sweep as _sweep
from ..sweep import (  # noqa: F401 - re-exported
    DEFAULT_RECORD_EVERY,
    INTEGER_FIELDS,
    RESULT_COLUMNS,
    SweepError,
    apply_assignments,
    format_path,
    parse_path,
)


def check_path(doc: dict, path: tuple[str | int, ...]) -> Any:
    """Value at ``path`` in a scenario document (None for an absent optional key);
    ValueError naming what is missing, as sweeps report it."""
    return _sweep._check_path(doc, path)


def scene_context(doc: dict, source: str, *, clearance: bool, generated_dir: str | None) -> dict:
    """What the one-run function needs to know about a scene (picklable, built once)."""
    return {"base": pickle.dumps(doc, protocol=pickle.HIGHEST_PROTOCOL), "source": source,
            "clearance": clearance, "generated_dir": generated_dir}


def run_scene(context: dict, run_id: str, assignment: list[tuple[str, Any]]) -> dict:
    """One run of a scene with ``assignment`` applied: the sweep's result row.

    The sweep's per-process context is switched to this scene without clearing its caches
    (kernel modules by shape, start checks keyed by the start-relevant data), so alternating
    scenes costs nothing extra."""
    _sweep._CTX.update(context)
    return _sweep.run_one(run_id, assignment)
