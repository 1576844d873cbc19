"""Everything ``ntrailer tune`` takes from the sweep package, in one place.

Tune shares the sweeps' field paths, their one-run function and their result columns, so a
tuned trial's runs are exactly the rows a sweep would write.  Only this module imports
``ntrailer_sym.sweep``.
"""

from __future__ import annotations

import pickle
from typing import Any

from ..scenario import ScenarioError
from ..sweep.errors import SweepError  # noqa: F401 - re-exported
from ..sweep.execute import Interrupts  # noqa: F401 - re-exported: Ctrl-C deferred outside interruptible blocks
from ..sweep.paths import apply_assignments, check_path, format_path, is_integer_field, is_trailers, parse_path  # noqa: F401
from ..sweep.reader import SpecReader, flatten  # noqa: F401 - re-exported: the typed reader of spec files
from ..sweep.results import RESULT_COLUMNS
from ..sweep.spec import DEFAULT_RECORD_EVERY  # noqa: F401
from ..sweep.worker import one_line, result_row, result_rows


def scene_context(doc: dict, source: str, *, clearance: bool, generated_dir: str | None) -> dict:
    """What the one-run function needs to know about a scene (picklable, built once)."""
    return {"base": pickle.dumps(doc, protocol=pickle.HIGHEST_PROTOCOL), "source": source,
            "clearance": clearance, "generated_dir": generated_dir}


def run_scene(context: dict, run_id: str, assignment: list[tuple[str, Any]]) -> dict:
    """One run of a scene with ``assignment`` applied: the sweep's result row (``run_id``,
    one column per assigned field, ``RESULT_COLUMNS``).  Kernel modules and start checks are
    cached per process by the sweep worker."""
    row: dict[str, Any] = {"run_id": run_id, **dict(assignment)}
    doc = pickle.loads(context["base"])
    try:
        apply_assignments(doc, [(parse_path(f), v) for f, v in assignment])
    except (ScenarioError, ValueError) as err:
        row.update({key: None for key in RESULT_COLUMNS})
        row.update(outcome="error", message=one_line(str(err)), wall_time=0.0)
        return row
    row.update(result_row(doc, context["source"], clearance=context["clearance"]))
    return row


def run_scenes(contexts: list[dict], run_ids: list[str], assignment: list[tuple[str, Any]], *,
               batched: bool = True) -> list[dict]:
    """``run_scene`` of every scene context, in order; with ``batched`` the direct runs of the
    scenes that share a single-train static shape go through lockstep batches (the same rows)."""
    if not batched:
        return [run_scene(ctx, run_id, assignment) for ctx, run_id in zip(contexts, run_ids)]
    rows: list[dict[str, Any]] = [{"run_id": run_id, **dict(assignment)} for run_id in run_ids]
    todo: dict[bool, list[tuple[int, dict, str]]] = {}
    for k, ctx in enumerate(contexts):
        doc = pickle.loads(ctx["base"])
        try:
            apply_assignments(doc, [(parse_path(f), v) for f, v in assignment])
        except (ScenarioError, ValueError) as err:
            rows[k].update({key: None for key in RESULT_COLUMNS})
            rows[k].update(outcome="error", message=one_line(str(err)), wall_time=0.0)
            continue
        todo.setdefault(bool(ctx["clearance"]), []).append((k, doc, ctx["source"]))
    for clearance, items in todo.items():
        for (k, _, _), row in zip(items, result_rows([(d, s) for _, d, s in items], clearance=clearance)):
            rows[k].update(row)
    return rows
