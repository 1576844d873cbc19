"""Parameter sweeps: a base scenario, axes over its numeric fields, one CSV row per run.

``ntrailer sweep SPEC.toml --out DIR`` runs every combination of the spec's axes in
parallel (processes by default, or a Dask cluster) and appends one row per finished run
to ``DIR/results.csv`` (flushed row by row, fsynced every half second).  Running the same
command on the same DIR resumes: rows already there are skipped by their run id, so no run
is repeated or lost, also after Ctrl-C or a killed process (a truncated last line is
dropped).  ``ntrailer sweep --summary DIR`` counts outcomes and writes a success map and a
histogram of the time to converge.

Spec format (TOML, parsed with tomllib, never evaluated)::

    base = "../scenario1.toml"           # scenario file, relative to the spec file
    [overrides]                          # optional: fixed changes, dotted field paths
    "integration.t_final" = 200.0
    [[axes]]
    field = "convergence.delta1"         # dotted path into the scenario TOML document
    values = [1.0, 5.0, 10.0]            # or: range = {start=, stop=, num=|step=, log=}
    [[axes]]                             # or: samples = {n=, low=, high=, kind=, seed=, log=}
    field = "control.xi"
    samples = {n = 8, low = 0.001, high = 0.1, kind = "lhs", seed = 1, log = true}
    group = "gains"                      # sampled axes of one group are sampled jointly
    [run]                                # optional
    workers = 2
    t_final = 200.0                      # same as overriding integration.t_final

Each run's scenario is the base TOML document with the overrides and the run's axis
values applied, re-validated by ``scenario.parse``: a value that makes the scenario
invalid (e.g. a start overlapping an obstacle) gives an ``error`` row naming the field,
a malformed spec raises ``SweepError`` ('spec: field: reason') before anything is written.

Modules (one job each; tune and the fields benchmark reuse them):

- ``paths``: field paths into a scenario document, assignment, resizing for n;
- ``spec``: spec reading and validation, axes, lazily generated runs and their ids;
- ``worker``: one run in a worker process (through ``runner.run``) -> result row;
- ``execute``: serial / process-pool / Dask executors, generic over the task function,
  with worker-death isolation and a clean Ctrl-C (``Interrupts``);
- ``results``: the CSV table (append, resume, repair), Parquet copy, folder lock, JSON;
- ``progress``: the progress bar; ``plots``: success map and time histogram;
- ``summary``: ``--summary``; ``orchestrate``: ``run_sweep``.
"""

from __future__ import annotations

from ..integrate import OUTCOMES
from .errors import SweepError
from .execute import EXECUTORS, Interrupts, default_workers, execute
from .orchestrate import prepare_kernels, run_sweep
from .paths import INTEGER_FIELDS, TRAILERS, apply_assignments, format_path, parse_path, resize_for_trailers
from .results import (
                      OUTCOMES_ALL,
                      RESULT_COLUMNS,
                      RESULTS_CSV,
                      RESULTS_PARQUET,
                      FolderLock,
                      ResultsTable,
                      read_results,
                      write_parquet,
)
from .spec import MAX_AXIS_VALUES, MAX_RUNS, MAX_WORKERS, Axis, Run, SweepSpec, load_spec, parse_spec, run_id
from .summary import HISTOGRAM, MANIFEST, SUCCESS_MAP, summarize
from .worker import result_row, run_one, smallest_clearance

__all__ = [
    "EXECUTORS", "HISTOGRAM", "INTEGER_FIELDS", "MANIFEST", "MAX_AXIS_VALUES", "MAX_RUNS", "MAX_WORKERS",
    "OUTCOMES", "OUTCOMES_ALL", "RESULTS_CSV", "RESULTS_PARQUET", "RESULT_COLUMNS", "SUCCESS_MAP", "TRAILERS",
    "Axis", "FolderLock", "Interrupts", "ResultsTable", "Run", "SweepError", "SweepSpec", "apply_assignments",
    "default_workers", "execute", "format_path", "load_spec", "parse_path", "parse_spec", "prepare_kernels",
    "read_results", "resize_for_trailers", "result_row", "run_id", "run_one", "run_sweep", "smallest_clearance",
    "summarize", "write_parquet",
]
