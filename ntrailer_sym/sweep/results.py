"""The results folder: the CSV table (append, resume, repair), Parquet copy, lock, manifest.

``ResultsTable`` is generic over its columns: a sweep's are ``run_id``, the axis fields and
``RESULT_COLUMNS``; a tune study can use the same table with its own key column.  Rows are
appended one flushed line at a time, so a killed writer loses at most the line it was
writing, and reading the table back drops such a line.
"""

from __future__ import annotations

import csv
import importlib.util
import io
import json
import math
import os
import subprocess
import sys
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from ..integrate import OUTCOMES
from .errors import SweepError

OUTCOMES_ALL = (*OUTCOMES, "error")
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
LOCK = ".sweep.lock"
LOCK_WAIT = 15.0  # seconds to wait for a folder lock held by a dying sweep
FSYNC_INTERVAL = 0.5  # s: rows are flushed at once and fsynced at most this often (and at the end)
PARQUET_TIMEOUT = 120.0  # s for the Parquet conversion of a table

#: the planners' numbers of ``metrics.METRIC_KEYS`` not already among the columns (docs/maps.md)
PLANNER_COLUMNS = ("success", "curvature_max", "curvature_mean", "clearance_mean", "cusps", "hitch_angle_max_deg",
                   "planning_time")
#: result columns of one run, after the key column(s) and the parameter columns, in this order
RESULT_COLUMNS = ("outcome", "time_to_converge", "final_distance", "min_barrier", "min_clearance",
                  "path_length", "steps_accepted", "steps_rejected", "sim_time", "integrate_time",
                  *PLANNER_COLUMNS, "wall_time", "message")
STRING_COLUMNS = ("run_id", "outcome", "message")  # typed as strings in the Parquet copy
#: each train's outcome (``runner.TrainOutcome``) in a scene with several trains, as columns
TRAIN_FIELDS = ("status", "final_distance", "final_v", "final_omega", "path_length")


def train_columns(trains: int) -> tuple[str, ...]:
    """Per-train result columns after ``RESULT_COLUMNS``: ``train1_status``, ``train1_final_distance``,
    ... for trains 1..``trains`` (numbered as in the file, from 1); none for one train."""
    if trains <= 1:
        return ()
    return tuple(f"train{k + 1}_{f}" for k in range(trains) for f in TRAIN_FIELDS)


def string_columns(columns: Sequence[str]) -> tuple[str, ...]:
    """The columns typed as strings in the Parquet copy: ``STRING_COLUMNS`` and train statuses."""
    return (*STRING_COLUMNS, *(c for c in columns if c.startswith("train") and c.endswith("_status")))


def cell(value: Any) -> str:
    """One CSV cell: floats round-trip exactly (repr), lists as JSON, None empty."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return json.dumps(value)
    return str(value)


class ResultsTable:
    """A CSV table keyed by its first column, appended one flushed row at a time (fsynced
    every ``FSYNC_INTERVAL`` seconds and on close).  Opening it reads the finished keys
    (``done``) and repairs the file: a line cut short by a killed writer, a line with the
    wrong number of cells and a repeated key are dropped.  A header that differs from
    ``columns`` is refused (the folder holds another table)."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = tuple(columns)
        self.done: set[str] = set()
        self.repaired = 0
        self._load()
        self._synced = -math.inf
        self._file = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if self.path.stat().st_size == 0:
            self._write(self.columns)

    def _lines(self) -> Iterator[tuple[str, bool]]:
        """(line without its newline, complete?) for every line of the file, streamed."""
        with open(self.path, "rb") as f:
            for raw in f:
                complete = raw.endswith(b"\n")
                yield raw.rstrip(b"\n").decode("utf-8", errors="replace"), complete

    def _load(self) -> None:
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.path.write_text("")
            return
        first = True
        bad = 0
        for line, complete in self._lines():
            if first:
                first = False
                header = next(csv.reader([line]), [])
                if not complete:  # not even a whole header: nothing was ever written after it
                    bad += 1
                    break
                if tuple(header) != self.columns:
                    raise SweepError(f"{self.path}: header does not match this table's columns "
                                     f"({', '.join(header[:6])}... vs {', '.join(self.columns[:6])}...); "
                                     "use another --out")
                continue
            key = self._key(line, complete)
            if key is None or key in self.done:
                bad += 1
            else:
                self.done.add(key)
        if bad:
            self._rewrite()
            self.repaired = bad

    def _key(self, line: str, complete: bool) -> str | None:
        if not complete:
            return None
        cells = next(csv.reader([line]), [])
        if len(cells) != len(self.columns) or not cells[0]:
            return None
        return cells[0]

    def _rewrite(self) -> None:
        """Keep the header and the good rows (first occurrence of each key), atomically."""
        tmp = self.path.with_name(self.path.name + ".tmp")
        seen: set[str] = set()
        self.done = set()
        with open(tmp, "w", encoding="utf-8", newline="") as out:
            first = True
            for line, complete in self._lines():
                if first:
                    first = False
                    if complete:
                        out.write(line + "\n")
                    continue
                key = self._key(line, complete)
                if key is not None and key not in seen:
                    seen.add(key)
                    out.write(line + "\n")
            out.flush()
            os.fsync(out.fileno())
        self.done = seen
        tmp.replace(self.path)

    def _write(self, cells: Sequence[Any]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([cell(c) for c in cells])
        self._file.write(buf.getvalue())
        self._file.flush()  # in the OS now: a killed process loses nothing
        now = time.monotonic()
        if now - self._synced >= FSYNC_INTERVAL:  # on disk: a crash of the machine loses < 0.5 s
            os.fsync(self._file.fileno())
            self._synced = now

    def append(self, row: dict) -> None:
        self._write([row.get(c) for c in self.columns])
        self.done.add(str(row[self.columns[0]]))

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


def read_results(out_dir: str | Path, name: str = RESULTS_CSV) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of DIR/results.csv (or DIR/``name``; complete rows only)."""
    path = Path(out_dir) / name
    if not path.exists():
        raise SweepError(f"{out_dir}: no {name} (not a sweep folder, or nothing finished yet)")
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    lines = lines[:-1]  # the last element is '' or a partial line
    if not lines:
        return [], []
    header = next(csv.reader([lines[0]]))
    rows = [dict(zip(header, cells)) for cells in csv.reader(lines[1:]) if len(cells) == len(header) and cells[0]]
    return header, rows


def write_parquet(out_dir: str | Path, name: str = RESULTS_CSV, parquet: str = RESULTS_PARQUET, *,
                  strings: Sequence[str] = STRING_COLUMNS) -> Path | None:
    """Rewrite DIR/results.parquet from results.csv (or ``parquet`` from ``name``) if pyarrow
    is installed (else None).

    Complete rows only; the ``strings`` columns (``run_id``, ``outcome``, ``message``) are
    strings, the other columns typed by pyarrow's CSV inference (empty cells are nulls).  The conversion runs
    in a child process: pyarrow's native thread pools can abort the interpreter at exit
    ('terminate called without an active exception', apache/arrow#34314; measured here in
    about 1 exit of 60), and a sweep's own exit status must not depend on that.
    """
    if importlib.util.find_spec("pyarrow") is None:
        return None
    out_dir = Path(out_dir)
    src, dst = out_dir / name, out_dir / parquet
    if not src.exists():
        return None
    script = Path(__file__).with_name("parquet.py")
    before = _mtime(dst)
    try:
        proc = subprocess.run([sys.executable, str(script), str(src), str(dst), ",".join(strings)],
                              stdin=subprocess.DEVNULL, capture_output=True, timeout=PARQUET_TIMEOUT,
                              start_new_session=True)  # a second Ctrl-C goes to the sweep, not here
    except (OSError, subprocess.SubprocessError) as err:
        raise SweepError(f"{dst}: cannot run the Parquet conversion: {err}") from None
    if proc.returncode == 0:
        return dst
    if proc.returncode == 3:  # nothing to convert (no header yet)
        return None
    if _mtime(dst) != before:  # written (os.replace), and the converter failed only at exit
        return dst
    lines = proc.stderr.decode(errors="replace").strip().splitlines()
    raise SweepError(f"{dst}: Parquet conversion failed ({lines[-1] if lines else f'exit {proc.returncode}'})")


def _mtime(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
        return st.st_ino, st.st_mtime_ns
    except OSError:
        return None


class FolderLock:
    """Exclusive lock on a results folder (``.sweep.lock``), so two writers never share it."""

    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / LOCK
        self.file = None

    def __enter__(self) -> FolderLock:
        import fcntl

        self.file = open(self.path, "a+")  # noqa: SIM115
        # Forked workers inherit the lock; after a killed sweep they notice the dead parent
        # and exit within a second or two, so wait a little before calling the folder busy.
        deadline = time.monotonic() + LOCK_WAIT
        while True:
            try:
                fcntl.flock(self.file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                return self
            except OSError:
                if time.monotonic() >= deadline:
                    self.file.close()
                    raise SweepError(f"{self.path.parent}: another sweep is writing to this folder") from None
                time.sleep(0.1)

    def __exit__(self, *exc: object) -> None:
        if self.file is not None:
            self.file.close()


def write_json(path: Path, data: dict) -> None:
    """Write ``data`` as JSON, atomically (a reader sees the old or the new file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(path)


def read_json(path: Path) -> dict:
    """A JSON object from ``path``, or {} if it is missing or unreadable."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}
