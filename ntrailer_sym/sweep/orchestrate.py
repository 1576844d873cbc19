"""``run_sweep``: spec -> results folder, with resume, progress and a clean Ctrl-C.

The order matters for bad input and for interrupts: the spec is validated completely
before anything is written; kernels are prepared (generated, imported, compiled) in this
process before any worker starts, so forked workers inherit them; the runs are streamed
from the spec and skipped when their id is already in the table; on Ctrl-C every row that
finished is in the table, the manifest says ``interrupted`` and the same command resumes.
"""

from __future__ import annotations

import itertools
import sys
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from .. import kernels
from ..batch import batch_key, why_not_batched
from ..codegen import BATCH_LANES
from .errors import SweepError
from .execute import EXECUTORS, Interrupts, default_workers, execute
from .paths import is_trailers
from .progress import Progress
from .results import (
    RESULTS_CSV,
    RESULTS_PARQUET,
    FolderLock,
    ResultsTable,
    read_json,
    string_columns,
    write_json,
    write_parquet,
)
from .spec import MAX_WORKERS, Run, SweepSpec, load_spec
from .summary import MANIFEST
from .worker import error_row, install_context, make_context, remember_module, run_batch_task, run_task, warm_up

_PREPARE_TRIES = 20  # runs tried per variant to find one that parses, for the first compile
_MAX_VARIANTS = 64  # trailer-count combinations prepared up front (the others compile in the workers)


def prepare_kernels(spec: SweepSpec, quiet: bool, batched: bool = False) -> None:
    """Generate (if missing), import and compile the kernels of every variant of the sweep in
    this process, so forked workers inherit them and other workers load numba's cache.
    Variants come from the trailer-count axes (if any: one per train) without walking the grid."""
    sizes = [len(points) for _, points in spec.factors]
    n_factors = sorted({fi for fi, (idxs, _) in enumerate(spec.factors)
                        for i, a in enumerate(spec.axes) if is_trailers(a.path) and i in idxs})
    combos = itertools.islice(itertools.product(*(range(sizes[fi]) for fi in n_factors)), _MAX_VARIANTS)
    seen: set = set()
    for combo in combos:
        fixed = dict(zip(n_factors, combo))
        for t in range(_PREPARE_TRIES):  # compile with the first run of this variant that parses
            run = spec.run_at([fixed.get(f, t % size) for f, size in enumerate(sizes)])
            try:
                sc = spec.scenario_for(run)
            except Exception:  # noqa: BLE001
                continue
            if sc.variant in seen:
                break
            seen.add(sc.variant)
            try:
                module = kernels.load(sc.variant, quiet=quiet)
            except Exception:  # noqa: BLE001 - the runs will report it as error rows
                break
            remember_module(sc.variant, module)
            if batched and not quiet and batch_key(sc) is None:
                print(f"sweep: {why_not_batched(sc.variant)}", file=sys.stderr, flush=True)
            try:
                warm_up(sc, module, spec.clearance, batched)
            except Exception:  # noqa: BLE001
                pass
            break


TASK_BATCHES = 4  # a batched task holds at most this many batches of runs (BATCH_LANES each)


def batch_task_size(todo: int, workers: int) -> int:
    """Runs per batched task: enough to keep a batch's lanes full while it refills, few enough that
    every worker gets work and a resumed sweep loses little."""
    return max(BATCH_LANES, min(TASK_BATCHES * BATCH_LANES, -(-todo // max(1, workers))))


def chunked(items: Iterable[Run], size: int) -> Iterator[tuple[Run, ...]]:
    """``items`` in consecutive tuples of ``size`` (the last may be shorter), lazily."""
    it = iter(items)
    while chunk := tuple(itertools.islice(it, size)):
        yield chunk


def _count_done(spec: SweepSpec, table: ResultsTable) -> int:
    """Runs of ``spec`` already in the table.  Walks the runs only while some of the table's
    rows are unaccounted for (a resumed sweep's rows come first in run order)."""
    if not table.done:
        return 0
    found = 0
    for run in spec.runs():
        if run.run_id in table.done:
            found += 1
            if found == len(table.done):
                break
    return found


def _record_interval(doc: dict) -> float:
    ig = doc.get("integration", {})
    return float(ig.get("dt", 0.01)) * int(ig.get("record_every", 10))


def run_sweep(spec_path: str | Path, out_dir: str | Path, *, workers: int | None = None,
              executor: str = "process", scheduler: str | None = None, progress: bool = True,
              batched: bool | None = None) -> Path:
    """Run (or resume) the sweep of ``spec_path`` into ``out_dir``; returns results.csv.

    ``workers``: parallel runs (default: the spec's ``[run] workers``, else every core);
    ``executor``: "process" (default), "dask" (``scheduler`` address, or a local cluster on
    127.0.0.1 when None) or "serial" (in this process).  Raises SweepError for a malformed
    spec or an out_dir holding a different sweep, before writing anything; on Ctrl-C
    re-raises KeyboardInterrupt after the table and manifest are complete (rerun to resume).
    ``batched``: runs of one single-train static shape in lockstep batches (default: the spec's
    ``[run] batch``, else true); False: one run at a time. The rows are the same either way.
    """
    if executor not in EXECUTORS:
        raise SweepError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler and executor != "dask":
        raise SweepError("--scheduler: only used with --executor dask")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int)
                                or not 1 <= workers <= MAX_WORKERS):
        raise SweepError(f"--workers: must be an integer from 1 to {MAX_WORKERS}, got {workers!r}")
    spec = load_spec(spec_path)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SweepError(f"{out_dir}: cannot create the results folder: {err.strerror or err}") from None
    workers = workers or spec.workers or default_workers()
    batched = spec.batch if batched is None else batched
    with FolderLock(out_dir), Interrupts() as guard:
        manifest_path = out_dir / MANIFEST
        fingerprint = spec.fingerprint()
        with guard.interruptible():  # reading (and repairing) the table: nothing to finish yet
            if manifest_path.exists() and read_json(manifest_path).get("fingerprint") not in (None, fingerprint):
                raise SweepError(f"{out_dir}: holds results of a different sweep (base scenario, overrides, "
                                 f"[run] or axis fields differ from {spec.source}); use another --out folder")
            table = ResultsTable(out_dir / RESULTS_CSV, spec.columns)
            total = spec.size()
            initial = _count_done(spec, table)
        manifest: dict[str, Any] = {
            "spec": str(Path(spec.source).resolve()), "base": str(spec.base_path.resolve()), "name": spec.name,
            "fingerprint": fingerprint, "columns": list(spec.columns),
            "axes": [{"field": a.field, "kind": a.kind, "describe": a.describe, "log": a.log, "group": a.group}
                     for a in spec.axes],
            "overrides": dict(spec.overrides), "total_runs": total, "executor": executor,
            "workers": workers, "batched": batched, "status": "running", "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "clearance_resolution": "recorded states: every integration.record_every nominal steps "
                                    f"(dt * record_every = {_record_interval(spec.base_doc)} s of simulated time "
                                    "for the base)" if spec.clearance else "not computed",
        }
        write_json(manifest_path, manifest)
        start = time.perf_counter()
        bar: Progress | None = None
        emitted = 0
        interrupted = False

        def emit(run: Run, row: dict) -> None:
            nonlocal emitted
            table.append(row)
            emitted += 1
            if bar is not None:
                bar.update(str(row.get("outcome")))

        def failed(run: Run, message: str) -> dict:
            return error_row({"run_id": run.run_id, **dict(run.assignment)}, message)

        def emit_all(runs: tuple[Run, ...], rows: list[dict]) -> None:
            for run, row in zip(runs, rows):
                emit(run, row)

        def failed_all(runs: tuple[Run, ...], message: str) -> list[dict]:
            return [failed(run, message) for run in runs]

        try:
            if initial < total:
                with guard.interruptible():  # generate and compile before the bar: its rate is the runs'
                    if progress:
                        print(f"sweep: {total - initial} of {total} runs to do; loading the kernels first (a shape "
                              "with no cached module compiles for about 10-30 s) ...", file=sys.stderr, flush=True)
                    prepare_kernels(spec, quiet=not progress, batched=batched)
                bar = Progress(total, initial, progress)
                todo = (run for run in spec.runs() if run.run_id not in table.done)
                context = make_context(spec, kernels.generated_dir())
                nworkers = max(1, min(workers, total - initial))
                common = dict(executor=executor, workers=workers if scheduler else nworkers, scheduler=scheduler,
                              setup=install_context, setup_args=(context,), interrupts=guard)
                if batched:  # tasks of several runs: each worker's runs of one shape advance in lockstep
                    size = batch_task_size(total - initial, nworkers)
                    execute(run_batch_task, chunked(todo, size), emit_all, failed=failed_all,
                            split=lambda runs: [(run,) for run in runs], **common)
                else:
                    execute(run_task, todo, emit, failed=failed, **common)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:  # Ctrl-C cannot interrupt this (Interrupts): the record is always complete
            if bar is not None:
                bar.close()
            table.close()
            wall = time.perf_counter() - start
            done = initial + emitted
            manifest.update(status="complete" if done == total else ("interrupted" if interrupted else "incomplete"),
                            finished=time.strftime("%Y-%m-%dT%H:%M:%S"), runs_done=done,
                            runs_this_call=emitted, wall_time_this_call=wall)
            try:
                write_parquet(out_dir, strings=string_columns(spec.columns))
            except Exception as err:  # noqa: BLE001 - the CSV is the record; Parquet is a convenience
                print(f"sweep: could not write {RESULTS_PARQUET}: {err}", file=sys.stderr)
            write_json(manifest_path, manifest)
            if interrupted:
                print(f"sweep interrupted: {done} of {total} runs in {out_dir / RESULTS_CSV}; "
                      "run the same command again to resume", file=sys.stderr)
            elif progress:
                print(f"sweep: {emitted} runs in {wall:.1f} s ({done} of {total} done); results in "
                      f"{out_dir / RESULTS_CSV}", file=sys.stderr)
    return out_dir / RESULTS_CSV
