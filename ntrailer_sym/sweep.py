"""Parameter sweeps: a base scenario, axes over its numeric fields, one CSV row per run.

``ntrailer sweep SPEC.toml --out DIR`` runs every combination of the spec's axes in
parallel (processes by default, or a Dask cluster) and appends one row per finished run
to ``DIR/results.csv`` (flushed and fsynced row by row).  Running the same command on the
same DIR resumes: rows already there are skipped by their run id, so no run is repeated
or lost, also after Ctrl-C or a killed process (a truncated last line is dropped).
``ntrailer sweep --summary DIR`` counts outcomes and writes a success map and a histogram
of the time to converge.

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
a malformed spec raises ``SweepError`` ('spec: field: reason').
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import math
import os
import pickle
import re
import signal
import sys
import time
import tomllib
from collections import Counter, deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from . import kernels, runner, scenario
from .integrate import OUTCOMES, integrate
from .scenario import ScenarioError

OUTCOMES_ALL = (*OUTCOMES, "error")
RESULTS_CSV = "results.csv"
RESULTS_PARQUET = "results.parquet"
MANIFEST = "sweep.json"
LOCK = ".sweep.lock"
LOCK_WAIT = 15.0  # seconds to wait for a folder lock held by a dying sweep
SUCCESS_MAP = "success_map.png"
HISTOGRAM = "time_to_converge_hist.png"

#: result columns after ``run_id`` and the axis columns, in this order
RESULT_COLUMNS = ("outcome", "time_to_converge", "final_distance", "min_barrier", "min_clearance",
                  "path_length", "steps_accepted", "steps_rejected", "sim_time", "integrate_time",
                  "wall_time", "message")
MAX_RUNS = 10_000_000
FSYNC_INTERVAL = 0.5  # s: rows are flushed at once and fsynced at most this often (and at the end)
DEFAULT_RECORD_EVERY = 10  # sweeps record every 10th nominal step unless the spec says otherwise
INTEGER_FIELDS = {("robot", "trailers"), ("integration", "record_every"), ("integration", "max_steps")}
TRAILERS = ("robot", "trailers")
EXECUTORS = ("process", "dask", "serial")
_MESSAGE_LIMIT = 400


class SweepError(ValueError):
    """Malformed sweep spec or unusable results folder: '<file>: <field>: <reason>'."""


# ============================================================================ field paths
_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")


def parse_path(text: str) -> tuple[str | int, ...]:
    """'ellipses[2].semi_axes[0]' -> ('ellipses', 2, 'semi_axes', 0); ValueError if malformed."""
    if not isinstance(text, str) or not text:
        raise ValueError("must be a non-empty dotted field path such as control.xi or start.position[0]")
    parts: list[str | int] = []
    for seg in text.split("."):
        m = _SEGMENT.fullmatch(seg.strip())
        if not m:
            raise ValueError(f"malformed field path {text!r} (expected e.g. control.xi, start.position[0], "
                             f"ellipses[2].semi_axes[0])")
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tuple(parts)


def format_path(path: Sequence[str | int]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def _optional_keys(table: str) -> set[str]:
    tables = getattr(scenario, "_TABLES", {})
    required, optional = tables.get(table, (set(), set()))
    return set(required) | set(optional)


def _check_path(doc: dict, path: tuple[str | int, ...]) -> Any:
    """Value at ``path`` (None for a known optional key not in the document); ValueError if
    the path does not exist there."""
    node: Any = doc
    for depth, key in enumerate(path):
        last = depth == len(path) - 1
        where = format_path(path[:depth]) or "(top level)"
        if isinstance(key, int):
            if not isinstance(node, list):
                raise ValueError(f"{where} is not a list")
            if key >= len(node):
                raise ValueError(f"index {key} out of range ({where} has {len(node)} entries)")
            node = node[key]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{where} is not a table")
            if key not in node:
                table = path[0] if depth == 1 and isinstance(path[0], str) else (
                    path[0] if depth == 2 and isinstance(path[1], int) else None)
                if last and table is not None and key in _optional_keys(str(table)):
                    return None
                if last and depth == 0 and key in getattr(scenario, "_TOP", ()):
                    return None
                raise ValueError(f"no such field in the base scenario ({key!r} missing in {where})")
            node = node[key]
    return node


def _assign(doc: dict, path: tuple[str | int, ...], value: Any) -> None:
    node: Any = doc
    for depth, key in enumerate(path[:-1]):
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            raise ScenarioError(f"{format_path(path)}: no such field "
                                f"({format_path(path[:depth + 1])} does not exist)") from None
    last = path[-1]
    try:
        if isinstance(last, int) and not isinstance(node, list):
            raise TypeError
        node[last] = copy.deepcopy(value) if isinstance(value, (list, dict)) else value
    except (IndexError, TypeError, KeyError):
        where = format_path(path[:-1])
        size = f" ({where} has {len(node)} entries)" if isinstance(node, list) else ""
        raise ScenarioError(f"{format_path(path)}: no such field{size}") from None


def _fit(values: list, length: int, pad: Any) -> list:
    """Truncate or extend ``values`` to ``length``, padding with its last entry (or ``pad``)."""
    if len(values) >= length:
        return values[:length]
    fill = values[-1] if values else pad
    return values + [copy.deepcopy(fill) for _ in range(length - len(values))]


def resize_for_trailers(doc: dict, n: int) -> None:
    """Keep a document consistent after its trailer count became ``n``.

    ``start.angles_deg`` is fitted to n+1 entries, a list ``robot.trailer_lengths`` to n,
    ``control.alpha`` (a list) to n+2 and the per-body control weights (lists) to n+1 bodies:
    extra entries are dropped, missing ones repeat the last entry.  Scalars are left alone.
    """
    robot = doc.get("robot")
    if isinstance(robot, dict):
        robot["trailers"] = n
        tl = robot.get("trailer_lengths")
        if isinstance(tl, list):
            robot["trailer_lengths"] = _fit(tl, n, robot.get("tractor_length", 1.0))
    start = doc.get("start")
    if isinstance(start, dict) and isinstance(start.get("angles_deg"), list):
        start["angles_deg"] = _fit(start["angles_deg"], n + 1, 0.0)
    control = doc.get("control")
    if isinstance(control, dict):
        if isinstance(control.get("alpha"), list) and control["alpha"]:
            control["alpha"] = _fit(control["alpha"], n + 2, None)
        for key in ("xi", "xi_star", "varsigma", "varsigma_star", "chi", "chi_star"):
            if isinstance(control.get(key), list) and control[key]:
                control[key] = _fit(control[key], n + 1, None)


def apply_assignments(doc: dict, items: Iterable[tuple[tuple[str | int, ...], Any]]) -> dict:
    """Set each (path, value) in ``doc`` (in place); a trailer count is applied first and the
    document resized for it (``resize_for_trailers``), so explicit values still win."""
    items = list(items)
    for path, value in items:
        if tuple(path) == TRAILERS:
            resize_for_trailers(doc, int(value))
    for path, value in items:
        if tuple(path) != TRAILERS:
            _assign(doc, tuple(path), value)
    return doc


# ============================================================================ spec
@dataclass(frozen=True)
class Axis:
    field: str
    path: tuple[str | int, ...]
    kind: str  # values | range | samples
    values: tuple[Any, ...]  # for samples: filled in after (joint) sampling
    group: str | None = None
    log: bool = False
    describe: str = ""


@dataclass(frozen=True)
class Run:
    run_id: str
    assignment: tuple[tuple[str, Any], ...]  # (field, value) in axis order

    def items(self) -> list[tuple[tuple[str | int, ...], Any]]:
        return [(parse_path(f), v) for f, v in self.assignment]


@dataclass(frozen=True)
class SweepSpec:
    source: str  # spec file
    base_path: Path
    base_doc: dict  # base scenario document with overrides and [run] applied
    axes: tuple[Axis, ...]
    workers: int | None = None
    clearance: bool = True
    name: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()
    factors: tuple[tuple[tuple[int, ...], tuple[tuple[Any, ...], ...]], ...] = dc_field(default=(), repr=False)

    @property
    def columns(self) -> tuple[str, ...]:
        return ("run_id", *(a.field for a in self.axes), *RESULT_COLUMNS)

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(a.field for a in self.axes)

    def size(self) -> int:
        return math.prod(len(vals) for _, vals in self.factors) if self.factors else 1

    def runs(self) -> Iterator[Run]:
        """Every run, in a deterministic order (grid product of the factors); duplicates
        (same parameter values) are yielded once."""
        seen: set[str] = set()
        order = [a.field for a in self.axes]
        for combo in itertools.product(*(vals for _, vals in self.factors)):
            values: dict[int, Any] = {}
            for (idxs, _), point in zip(self.factors, combo):
                for i, v in zip(idxs, point):
                    values[i] = v
            assignment = tuple((order[i], values[i]) for i in range(len(order)))
            rid = run_id(assignment)
            if rid not in seen:
                seen.add(rid)
                yield Run(rid, assignment)

    def fingerprint(self) -> str:
        blob = json.dumps({"base": self.base_doc, "axes": list(self.fields), "clearance": self.clearance},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def scenario_for(self, run: Run) -> scenario.Scenario:
        doc = apply_assignments(copy.deepcopy(self.base_doc), run.items())
        return scenario.parse(doc, str(self.base_path))


def run_id(assignment: Iterable[tuple[str, Any]]) -> str:
    """Stable id of a run: a hash of its parameter values (field -> value)."""
    blob = json.dumps(sorted([f, v] for f, v in assignment), separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


_SPEC_TOP = {"base", "name", "description", "overrides", "axes", "run"}
_AXIS_KEYS = {"field", "values", "range", "samples", "group", "note"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
_SAMPLE_KEYS = {"n", "low", "high", "kind", "seed", "log"}
_RUN_KEYS = {"workers", "t_final", "record_every", "clearance"}


class _SpecReader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, reason: str) -> SweepError:
        return SweepError(f"{self.source}: {where}: {reason}")

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {type(value).__name__} {value!r}")
        if not math.isfinite(value):
            raise self.fail(where, "must be finite")
        return value

    def integer(self, value: Any, where: str, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {type(value).__name__} {value!r}")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {value}")
        return value

    def table(self, value: Any, where: str, keys: set[str]) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {type(value).__name__}")
        unknown = sorted(set(value) - keys)
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}", f"unknown key (allowed: {', '.join(sorted(keys))})")
        return value


def _flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    out: list[tuple[str, Any]] = []
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.extend(_flatten(value, name))
        else:
            out.append((name, value))
    return out


def _clean(v: float) -> float:
    return float(f"{v:.15g}")


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numeric_value(v: Any) -> bool:
    return _is_number(v) or (isinstance(v, list) and all(_numeric_value(x) for x in v))


def _as_field_value(r: _SpecReader, path: tuple, value: Any, where: str, *, rounding: bool = False) -> Any:
    """Normalise an axis value: int for integer fields, float otherwise (lists kept)."""
    if isinstance(value, list):
        if not _numeric_value(value):
            raise r.fail(where, f"must be a number or a list of numbers, got {value!r}")
        return json.loads(json.dumps(value))
    r.number(value, where)
    if path in INTEGER_FIELDS:
        if rounding:
            return int(round(value))
        if float(value) != int(value):
            raise r.fail(where, f"{format_path(path)} takes integers, got {value!r}")
        return int(value)
    return float(value)


def _range_values(r: _SpecReader, spec: Any, where: str) -> tuple[list[float], bool]:
    spec = r.table(spec, where, _RANGE_KEYS)
    for key in ("start", "stop"):
        if key not in spec:
            raise r.fail(f"{where}.{key}", "missing key")
    start, stop = r.number(spec["start"], f"{where}.start"), r.number(spec["stop"], f"{where}.stop")
    log = spec.get("log", False)
    if not isinstance(log, bool):
        raise r.fail(f"{where}.log", "must be true or false")
    if ("num" in spec) == ("step" in spec):
        raise r.fail(where, "give exactly one of num (count, end points included) or step")
    if "num" in spec:
        num = r.integer(spec["num"], f"{where}.num", 1)
        if num > MAX_RUNS:
            raise r.fail(f"{where}.num", f"too many values ({num})")
        if log:
            if start <= 0 or stop <= 0:
                raise r.fail(where, "log = true needs start and stop > 0")
            vals = np.geomspace(start, stop, num) if num > 1 else np.array([start])
        else:
            vals = np.linspace(start, stop, num) if num > 1 else np.array([start])
        return [_clean(float(v)) for v in vals], log
    if log:
        raise r.fail(f"{where}.log", "log spacing needs num, not step")
    step = r.number(spec["step"], f"{where}.step")
    if step == 0 or (stop - start) * step < 0:
        raise r.fail(f"{where}.step", f"must be non-zero and lead from start {start:g} to stop {stop:g}")
    count = int(math.floor((stop - start) / step + 1e-9)) + 1
    if count > MAX_RUNS:
        raise r.fail(f"{where}.step", f"too many values ({count})")
    if all(isinstance(x, int) for x in (spec["start"], spec["stop"], spec["step"])):
        return [spec["start"] + k * spec["step"] for k in range(count)], False
    return [_clean(start + k * step) for k in range(count)], False


def _sample_unit(kind: str, n: int, d: int, seed: int) -> np.ndarray:
    """(n, d) points in [0, 1): independent uniform, or a Latin hypercube (one point per
    stratum 1/n in every dimension, strata matched by independent random permutations)."""
    rng = np.random.Generator(np.random.PCG64(seed))
    if kind == "random":
        return rng.random((n, d))
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def load_spec(path: str | Path) -> SweepSpec:
    path = Path(path)
    return parse_spec(scenario.read_toml(path, SweepError), path)


def parse_spec(data: dict, spec_path: str | Path) -> SweepSpec:
    """Validate a parsed spec document; ``spec_path`` names it and anchors ``base``."""
    spec_path = Path(spec_path)
    r = _SpecReader(str(spec_path))
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    unknown = sorted(set(data) - _SPEC_TOP)
    if unknown:
        raise r.fail(unknown[0], f"unknown key (allowed: {', '.join(sorted(_SPEC_TOP))})")
    if "base" not in data:
        raise r.fail("base", "missing key: the base scenario file, relative to the spec")
    if not isinstance(data["base"], str) or not data["base"]:
        raise r.fail("base", "must be a file name (string)")
    base_path = Path(data["base"])
    if not base_path.is_absolute():
        base_path = spec_path.parent / base_path
    try:
        base_doc = tomllib.loads(base_path.read_text())
    except OSError as err:
        raise r.fail("base", f"cannot read {base_path}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise r.fail("base", f"{base_path} is not valid TOML: {err}") from None
    name = data.get("name", spec_path.stem)
    if not isinstance(name, str):
        raise r.fail("name", "must be a string")

    # ---- fixed overrides and [run]
    overrides_raw = data.get("overrides", {})
    if not isinstance(overrides_raw, dict):
        raise r.fail("overrides", "must be a table of field = value")
    overrides: list[tuple[str, Any]] = []
    for fname, value in _flatten(overrides_raw):
        where = f"overrides.{fname}" if "[" not in fname else f"overrides.\"{fname}\""
        try:
            fpath = parse_path(fname)
            _check_path(base_doc, fpath)
        except ValueError as err:
            raise r.fail(where, str(err)) from None
        if fpath in INTEGER_FIELDS:
            value = _as_field_value(r, fpath, value, where)
        overrides.append((format_path(fpath), value))
    run_tab = r.table(data.get("run", {}), "run", _RUN_KEYS)
    workers = None
    if "workers" in run_tab:
        workers = r.integer(run_tab["workers"], "run.workers", 1)
    if "t_final" in run_tab:
        if r.number(run_tab["t_final"], "run.t_final") <= 0:
            raise r.fail("run.t_final", "must be positive")
        overrides.append(("integration.t_final", float(run_tab["t_final"])))
    if "record_every" in run_tab:
        overrides.append(("integration.record_every", r.integer(run_tab["record_every"], "run.record_every", 1)))
    elif not any(f == "integration.record_every" for f, _ in overrides):
        # sweeps keep no trajectories: record moderately (the clearance and the smallest
        # barrier are taken over the recorded states)
        base_every = base_doc.get("integration", {}).get("record_every", DEFAULT_RECORD_EVERY)
        if isinstance(base_every, int) and not isinstance(base_every, bool) and base_every < DEFAULT_RECORD_EVERY:
            overrides.append(("integration.record_every", DEFAULT_RECORD_EVERY))
    clearance = run_tab.get("clearance", True)
    if not isinstance(clearance, bool):
        raise r.fail("run.clearance", "must be true or false")
    base_doc = apply_assignments(base_doc, [(parse_path(f), v) for f, v in overrides])
    try:
        base_scenario = scenario.parse(copy.deepcopy(base_doc), str(base_path))
    except ScenarioError as err:
        raise r.fail("base", f"the base scenario with the overrides is invalid: {err}") from None
    if base_scenario.is_moving:  # the sweep's clearance column uses static geometry
        raise r.fail("base", "scenarios with moving obstacles cannot be swept (docs/moving_obstacles.md)")

    # ---- axes
    axes_raw = data.get("axes", [])
    if not isinstance(axes_raw, list):
        raise r.fail("axes", "must be an array of tables ([[axes]])")
    n_values: list[int] = []
    pending: list[dict] = []
    seen_fields: dict[tuple, int] = {}
    for k, raw in enumerate(axes_raw):
        where = f"axes[{k}]"
        ax = r.table(raw, where, _AXIS_KEYS)
        if "field" not in ax:
            raise r.fail(f"{where}.field", "missing key")
        try:
            fpath = parse_path(ax["field"])
        except ValueError as err:
            raise r.fail(f"{where}.field", str(err)) from None
        if fpath in seen_fields:
            raise r.fail(f"{where}.field", f"{format_path(fpath)} is already axes[{seen_fields[fpath]}]")
        seen_fields[fpath] = k
        kinds = [key for key in ("values", "range", "samples") if key in ax]
        if len(kinds) != 1:
            raise r.fail(where, f"give exactly one of values, range or samples for {ax['field']}"
                         + (f" (got {', '.join(kinds)})" if kinds else ""))
        kind = kinds[0]
        group = ax.get("group")
        if group is not None and (not isinstance(group, str) or not group):
            raise r.fail(f"{where}.group", "must be a non-empty string")
        if group is not None and kind != "samples":
            raise r.fail(f"{where}.group", "only sampled axes (samples = {...}) can share a group")
        pending.append({"k": k, "where": where, "path": fpath, "kind": kind, "raw": ax, "group": group})
        if fpath == TRAILERS and kind == "values" and isinstance(ax["values"], list):
            n_values.extend(int(v) for v in ax["values"] if _is_number(v))
    # field paths are checked against the base with the largest trailer count of an n axis,
    # so that e.g. start.angles_deg[3] is accepted when some runs have 3 trailers
    probe = base_doc
    if n_values:
        probe = copy.deepcopy(base_doc)
        resize_for_trailers(probe, max(n_values))
    axes: list[dict] = []
    for item in pending:
        where, fpath = item["where"], item["path"]
        try:
            current = _check_path(probe, fpath)
        except ValueError as err:
            raise r.fail(f"{where}.field", f"{format_path(fpath)}: {err}") from None
        if current is not None and not _numeric_value(current):
            raise r.fail(f"{where}.field", f"{format_path(fpath)} is not a numeric field "
                                           f"(it holds {type(current).__name__} {current!r})")
        ax, kind = item["raw"], item["kind"]
        log = False
        if kind == "values":
            vals = ax["values"]
            if not isinstance(vals, list) or not vals:
                raise r.fail(f"{where}.values", "must be a non-empty list")
            values = [_as_field_value(r, fpath, v, f"{where}.values[{i}]") for i, v in enumerate(vals)]
            describe = f"{len(values)} values"
        elif kind == "range":
            raw_vals, log = _range_values(r, ax["range"], f"{where}.range")
            values = [_as_field_value(r, fpath, v, f"{where}.range") for v in raw_vals]
            describe = f"range of {len(values)}{' (log)' if log else ''}"
        else:
            sm = r.table(ax["samples"], f"{where}.samples", _SAMPLE_KEYS)
            for key in ("n", "low", "high"):
                if key not in sm:
                    raise r.fail(f"{where}.samples.{key}", "missing key")
            n = r.integer(sm["n"], f"{where}.samples.n", 1)
            if n > MAX_RUNS:
                raise r.fail(f"{where}.samples.n", f"too many samples ({n})")
            low, high = r.number(sm["low"], f"{where}.samples.low"), r.number(sm["high"], f"{where}.samples.high")
            if not low < high:
                raise r.fail(f"{where}.samples", f"low ({low:g}) must be below high ({high:g})")
            skind = sm.get("kind", "random")
            if skind not in ("random", "lhs"):
                raise r.fail(f"{where}.samples.kind", f"must be 'random' or 'lhs', got {skind!r}")
            seed = r.integer(sm.get("seed", 0), f"{where}.samples.seed", 0)
            log = sm.get("log", False)
            if not isinstance(log, bool):
                raise r.fail(f"{where}.samples.log", "must be true or false")
            if log and low <= 0:
                raise r.fail(f"{where}.samples", "log = true needs low > 0")
            item.update(n=n, low=low, high=high, skind=skind, seed=seed,
                        explicit_seed="seed" in sm, explicit_kind="kind" in sm)
            values = []
            describe = f"{n} {skind} samples (seed {seed}){' log' if log else ''}"
        item.update(values=values, log=log, describe=describe)
        axes.append(item)

    # ---- sampling (jointly per group) and the grid factors
    factors: list[tuple[tuple[int, ...], tuple[tuple[Any, ...], ...]]] = []
    groups: dict[str, list[int]] = {}
    for i, item in enumerate(axes):
        if item["kind"] == "samples" and item["group"] is not None:
            if item["group"] not in groups:
                groups[item["group"]] = []
                factors.append(((), ()))  # placeholder keeps the first appearance's position
                item["factor"] = len(factors) - 1
            groups[item["group"]].append(i)
        else:
            factors.append(((i,), ()))
            item["factor"] = len(factors) - 1
    for gname, members in groups.items():
        first = axes[members[0]]
        for i in members[1:]:
            other = axes[i]
            if other["n"] != first["n"]:
                raise r.fail(f"{other['where']}.samples.n", f"group {gname!r} needs the same n in every axis "
                                                             f"({first['n']} in {first['where']})")
            if other["explicit_kind"] and other["skind"] != first["skind"]:
                raise r.fail(f"{other['where']}.samples.kind", f"group {gname!r} is sampled jointly with "
                                                                f"kind {first['skind']!r}")
            if other["explicit_seed"] and other["seed"] != first["seed"]:
                raise r.fail(f"{other['where']}.samples.seed", f"group {gname!r} is sampled jointly with "
                                                                f"seed {first['seed']}")
    for item in axes:
        if item["kind"] != "samples" or item["group"] is not None:
            continue
        u = _sample_unit(item["skind"], item["n"], 1, item["seed"])[:, 0]
        item["values"] = _scale(r, item, u)
    for gname, members in groups.items():
        first = axes[members[0]]
        u = _sample_unit(first["skind"], first["n"], len(members), first["seed"])
        for j, i in enumerate(members):
            axes[i]["values"] = _scale(r, axes[i], u[:, j])
            axes[i]["describe"] = (f"{first['n']} {first['skind']} samples (seed {first['seed']}, "
                                   f"group {gname}){' log' if axes[i]['log'] else ''}")
    for fi, (idxs, _) in enumerate(factors):
        if idxs:
            i = idxs[0]
            factors[fi] = ((i,), tuple((v,) for v in axes[i]["values"]))
    for members in groups.values():
        fi = axes[members[0]]["factor"]
        points = tuple(zip(*(axes[i]["values"] for i in members)))
        factors[fi] = (tuple(members), points)
    total = math.prod(len(p) for _, p in factors) if factors else 1
    if total > MAX_RUNS:
        raise r.fail("axes", f"{total} runs is more than {MAX_RUNS}")
    axis_objs = tuple(Axis(format_path(it["path"]), it["path"], it["kind"], tuple(it["values"]), it["group"],
                           it["log"], it["describe"]) for it in axes)
    return SweepSpec(str(spec_path), base_path, base_doc, axis_objs, workers=workers, clearance=clearance,
                     name=name, overrides=tuple(overrides), factors=tuple(factors))


def _scale(r: _SpecReader, item: dict, u: np.ndarray) -> list[Any]:
    low, high = item["low"], item["high"]
    if item["log"]:
        vals = np.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    else:
        vals = low + u * (high - low)
    return [_as_field_value(r, item["path"], float(v), f"{item['where']}.samples", rounding=True) for v in vals]


# ============================================================================ one run (worker side)
_CTX: dict[str, Any] = {}  # per process: the sweep context (base document, options)
_MODULES: dict[tuple, Any] = {}  # per process: kernel modules by shape
_START_CHECKS: dict[str, str | None] = {}  # per process: start-validity results by start-relevant data
_START_KEYS = ("start", "robot", "limits", "workspace", "ellipses", "lines")
try:
    import inspect as _inspect

    _PARSE_HAS_CHECK = "check" in _inspect.signature(scenario.parse).parameters
except (TypeError, ValueError):  # pragma: no cover
    _PARSE_HAS_CHECK = False


def _make_context(spec: SweepSpec, generated: Path | None) -> dict:
    return {"base": pickle.dumps(spec.base_doc, protocol=pickle.HIGHEST_PROTOCOL),
            "source": str(spec.base_path.name), "clearance": spec.clearance,
            "generated_dir": str(generated) if generated else None, "fingerprint": spec.fingerprint(),
            "fields": spec.fields}


def _install_context(context: dict) -> None:
    if _CTX.get("fingerprint") != context["fingerprint"]:
        _CTX.clear()
        _CTX.update(context)
        _START_CHECKS.clear()


def _init_process_worker(context: dict) -> None:
    """Process-pool initializer: leave Ctrl-C to the parent, die with it, keep the context."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass
    _install_context(context)


def _module_for(sc: scenario.Scenario):  # noqa: ANN202
    shape = sc.shape
    key = (shape.n, shape.q, shape.m, sc.mdt)
    module = _MODULES.get(key)
    if module is None:
        gdir = _CTX.get("generated_dir")
        directory = Path(gdir) if gdir and Path(gdir).is_dir() else None
        module = kernels.load(*key, directory=directory, quiet=True)
        _MODULES[key] = module
    return module


def _parse_run(doc: dict, source: str) -> scenario.Scenario:
    if not _PARSE_HAS_CHECK:
        return scenario.parse(doc, source)
    key = json.dumps([doc.get(k) for k in _START_KEYS], sort_keys=True, default=str)
    sc = scenario.parse(doc, source, check=False)
    if key not in _START_CHECKS:
        try:
            scenario.check_start(sc)
            _START_CHECKS[key] = None
        except ScenarioError as err:
            _START_CHECKS[key] = str(err)
    if _START_CHECKS[key] is not None:
        raise ScenarioError(_START_CHECKS[key])
    return sc


def smallest_clearance(sc: scenario.Scenario, X: np.ndarray) -> float:
    """Smallest true clearance of the scenario's protective rectangles over the states X
    (``geometry.min_trajectory_clearance``: equal to ``trajectory_clearance(...).minimum``)."""
    from . import geometry

    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    return geometry.min_trajectory_clearance(X, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace)


def _one_line(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= _MESSAGE_LIMIT else text[: _MESSAGE_LIMIT - 3] + "..."


class _NonFinite(ArithmeticError):
    pass


def _simulate(sc: scenario.Scenario) -> tuple[dict, float | None]:
    """Integrate one scenario: (runner summary, smallest true clearance or None)."""
    result = runner.run(sc, module=_module_for(sc))
    traj = result.trajectory
    if not np.all(np.isfinite(traj.x)):
        raise _NonFinite("non-finite state in the recorded trajectory")
    clearance = smallest_clearance(sc, traj.x) if _CTX.get("clearance", True) else None
    return result.summary, clearance


def run_one(run_id_: str, assignment: Sequence[tuple[str, Any]]) -> dict:
    """Execute one run in this process (context installed) and return its result row."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": run_id_}
    for f, v in assignment:
        row[f] = v
    try:
        doc = pickle.loads(_CTX["base"])
        apply_assignments(doc, [(parse_path(f), v) for f, v in assignment])
        sc = _parse_run(doc, _CTX["source"])
        s, clearance = _simulate(sc)
        row.update(outcome=s["outcome"], time_to_converge=s["time_to_converge"],
                   final_distance=s["final_distance"], min_barrier=s["min_barrier"], min_clearance=clearance,
                   path_length=s["path_length"], steps_accepted=s["steps_accepted"],
                   steps_rejected=s["steps_rejected"], sim_time=s["time"], integrate_time=s["wall_time"],
                   message=s.get("failure") or "")
        for key in ("time_to_converge", "final_distance", "min_barrier", "min_clearance", "path_length", "sim_time"):
            value = row[key]
            if value is not None and not math.isfinite(value):
                raise _NonFinite(f"non-finite {key} ({value})")
    except Exception as err:  # noqa: BLE001 - every failure becomes an error row
        for key in RESULT_COLUMNS:
            row.setdefault(key, None)
        row.update(outcome="error", time_to_converge=None, message=_one_line(
            str(err) if isinstance(err, (ScenarioError, _NonFinite)) else f"{type(err).__name__}: {err}"))
    row["wall_time"] = time.perf_counter() - t0
    return row


def _dask_task(context: dict, run_id_: str, assignment: Sequence[tuple[str, Any]]) -> dict:
    _install_context(context)
    return run_one(run_id_, assignment)


def _error_row(run: Run, message: str) -> dict:
    row: dict[str, Any] = {"run_id": run.run_id, **dict(run.assignment)}
    row.update({k: None for k in RESULT_COLUMNS})
    row.update(outcome="error", message=_one_line(message), wall_time=0.0)
    return row


# ============================================================================ results table
def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple)):
        return json.dumps(value)
    return str(value)


class ResultsTable:
    """results.csv, appended one flushed row at a time (fsynced every ``FSYNC_INTERVAL``
    seconds and on close); reading it back drops a line cut short by a killed writer."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = tuple(columns)
        self.done: dict[str, dict[str, str]] = {}
        self.repaired = 0
        self._load()
        self._synced = -math.inf
        self._file = open(self.path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if self.path.stat().st_size == 0:
            self._write(self.columns)

    def _load(self) -> None:
        if not self.path.exists() or self.path.stat().st_size == 0:
            self.path.write_text("")
            return
        raw = self.path.read_bytes()
        text = raw.decode("utf-8", errors="replace")
        lines = text.split("\n")
        partial = not text.endswith("\n")
        if partial:
            lines = lines[:-1]  # a line cut short by a killed process
        elif lines and lines[-1] == "":
            lines = lines[:-1]
        if not lines:
            self.path.write_text("")
            return
        header = next(csv.reader([lines[0]]))
        if tuple(header) != self.columns:
            raise SweepError(f"{self.path}: header does not match this sweep's columns "
                             f"({', '.join(header[:6])}... vs {', '.join(self.columns[:6])}...); use another --out")
        keep = [lines[0]]
        bad = 0
        for line, cells in zip(lines[1:], csv.reader(lines[1:])):
            if len(cells) != len(self.columns) or not cells[0] or cells[0] in self.done:
                bad += 1
                continue
            self.done[cells[0]] = dict(zip(self.columns, cells))
            keep.append(line)
        if partial or bad:
            self.repaired = bad + int(partial)
            tmp = self.path.with_name(self.path.name + ".tmp")
            with open(tmp, "w", encoding="utf-8", newline="") as f:
                f.write("\n".join(keep) + "\n")
                f.flush()
                os.fsync(f.fileno())
            tmp.replace(self.path)

    def _write(self, cells: Sequence[Any]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow([_cell(c) for c in cells])
        self._file.write(buf.getvalue())
        self._file.flush()  # in the OS now: a killed process loses nothing
        now = time.monotonic()
        if now - self._synced >= FSYNC_INTERVAL:  # on disk: a crash of the machine loses < 0.5 s
            os.fsync(self._file.fileno())
            self._synced = now

    def append(self, row: dict) -> None:
        self._write([row.get(c) for c in self.columns])
        self.done[str(row["run_id"])] = {c: _cell(row.get(c)) for c in self.columns}

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()


def read_results(out_dir: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and rows of DIR/results.csv (complete rows only)."""
    path = Path(out_dir) / RESULTS_CSV
    if not path.exists():
        raise SweepError(f"{out_dir}: no {RESULTS_CSV} (not a sweep folder, or nothing finished yet)")
    text = path.read_text(encoding="utf-8", errors="replace")
    lines = text.split("\n")
    lines = lines[:-1]  # the last element is '' or a partial line
    if not lines:
        return [], []
    header = next(csv.reader([lines[0]]))
    rows = [dict(zip(header, cells)) for cells in csv.reader(lines[1:]) if len(cells) == len(header) and cells[0]]
    return header, rows


def write_parquet(out_dir: str | Path) -> Path | None:
    """Rewrite DIR/results.parquet from results.csv if pyarrow is installed (else None).
    Complete rows only; ``run_id``, ``outcome`` and ``message`` are strings, the other
    columns typed by pyarrow's CSV inference (empty cells are nulls)."""
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ImportError:
        return None
    out_dir = Path(out_dir)
    header, rows = read_results(out_dir)
    if not header:
        return None
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([row[c] for c in header] for row in rows)
    strings = {c: pa.string() for c in ("run_id", "outcome", "message") if c in header}
    table = pacsv.read_csv(io.BytesIO(buf.getvalue().encode()),
                           convert_options=pacsv.ConvertOptions(column_types=strings))
    dst = out_dir / RESULTS_PARQUET
    tmp = dst.with_name(dst.name + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(dst)
    return dst


# ============================================================================ progress
class _Progress:
    def __init__(self, total: int, initial: int, enabled: bool) -> None:
        self.total, self.count, self.enabled = total, initial, enabled
        self.initial = initial
        self.counts: Counter[str] = Counter()
        self.bar = None
        self.start = time.monotonic()
        self.last = 0.0
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            return

        class _Bar(tqdm):  # no monitor thread: worker processes may be forked after this
            monitor_interval = 0

        self.bar = _Bar(total=total, initial=initial, unit="run", desc="sweep", file=sys.stderr,
                        dynamic_ncols=True, smoothing=0.05)

    def update(self, outcome: str) -> None:
        self.count += 1
        self.counts[outcome] += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.set_postfix_str(" ".join(f"{k}={v}" for k, v in sorted(self.counts.items())), refresh=False)
            self.bar.update(1)
            return
        now = time.monotonic()
        if now - self.last >= 1.0 or self.count == self.total:
            self.last = now
            rate = (self.count - self.initial) / max(now - self.start, 1e-9)
            eta = (self.total - self.count) / rate if rate > 0 else float("inf")
            eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) else "?"
            print(f"\rsweep: {self.count}/{self.total} runs ({100 * self.count / max(self.total, 1):.0f}%), "
                  f"{rate:.2f} runs/s, ETA {eta_s}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled and self.count > self.initial:
            print(file=sys.stderr)


# ============================================================================ executors
def _default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _execute_serial(runs: list[Run], context: dict, emit: Callable[[dict], None], workers: int) -> None:
    _install_context(context)
    for run in runs:
        emit(run_one(run.run_id, run.assignment))


def _terminate(pool: Any) -> None:
    for proc in list(getattr(pool, "_processes", {}).values()):
        try:
            proc.terminate()
        except Exception:  # noqa: BLE001
            pass
    pool.shutdown(wait=False, cancel_futures=True)


def _execute_process(runs: list[Run], context: dict, emit: Callable[[dict], None], workers: int) -> None:
    """A process pool with a bounded window of submitted runs.  If a worker process dies
    (BrokenProcessPool), the runs then in flight are retried one at a time in a fresh pool,
    so only the run that kills its worker becomes an error row."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    method = "fork" if "fork" in mp.get_all_start_methods() and sys.platform.startswith("linux") else "spawn"
    ctx = mp.get_context(method)
    queue: deque[Run] = deque(runs)
    suspects: deque[Run] = deque()
    window = max(2, 4 * workers)
    while queue or suspects:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_process_worker,
                                   initargs=(context,))
        pending: dict[Any, Run] = {}
        broken = False
        try:
            while (queue or suspects or pending) and not broken:
                isolating = bool(suspects)
                while len(pending) < (1 if isolating else window) and (suspects if isolating else queue):
                    run = suspects.popleft() if isolating else queue.popleft()
                    pending[pool.submit(run_one, run.run_id, run.assignment)] = run
                    if isolating:
                        break
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in done:
                    run = pending.pop(fut)
                    try:
                        row = fut.result()
                    except BrokenProcessPool:
                        if isolating:
                            emit(_error_row(run, "worker process died while running this run"))
                        else:
                            suspects.append(run)
                        broken = True
                        continue
                    except Exception as err:  # noqa: BLE001 - e.g. a result that cannot be pickled
                        row = _error_row(run, f"{type(err).__name__}: {err}")
                    emit(row)
            if broken:
                suspects.extend(pending.values())
                pending.clear()
        except BaseException:
            _terminate(pool)
            raise
        if broken:
            _terminate(pool)
        else:
            pool.shutdown(wait=True)


def _execute_dask(runs: list[Run], context: dict, emit: Callable[[dict], None], workers: int,
                  scheduler: str | None) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise SweepError("--executor dask: the 'distributed' package is not installed "
                         "(pip install 'dask[distributed]')") from None
    import logging

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as err:
                raise SweepError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler: {err}") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        try:
            slots = max(1, sum(client.nthreads().values()))
            ctx_future = client.scatter(context, broadcast=True)
            queue: deque[Run] = deque(runs)
            futures: dict[str, Run] = {}
            ac = as_completed()

            def submit() -> None:
                run = queue.popleft()
                fut = client.submit(_dask_task, ctx_future, run.run_id, run.assignment, pure=False)
                futures[fut.key] = run
                ac.add(fut)

            for _ in range(min(len(queue), 4 * slots)):
                submit()
            try:
                for fut in ac:
                    run = futures.pop(fut.key)
                    try:
                        row = fut.result()
                    except Exception as err:  # noqa: BLE001 - e.g. KilledWorker
                        row = _error_row(run, f"{type(err).__name__}: {err}")
                    fut.release()
                    emit(row)
                    if queue:
                        submit()
            except BaseException:
                client.cancel(list(ac.futures) if hasattr(ac, "futures") else [])
                raise
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()


# ============================================================================ the sweep
def _prepare_kernels(spec: SweepSpec, runs: list[Run], quiet: bool) -> None:
    """Generate (if missing), import and compile the kernels of every shape in ``runs`` in
    this process, so forked workers inherit them and other workers load numba's cache."""
    from dataclasses import replace as dc_replace

    by_shape: dict[tuple, list[Run]] = {}
    for run in runs:
        n = next((v for f, v in run.assignment if f == "robot.trailers"), spec.base_doc["robot"]["trailers"])
        doc = spec.base_doc
        key = (int(n), len(doc.get("ellipses", [])), len(doc.get("lines", [])), doc.get("mdt", "exact"))
        by_shape.setdefault(key, []).append(run)
    for key, members in by_shape.items():
        try:
            module = kernels.load(*key, quiet=quiet)
        except Exception:  # noqa: BLE001 - the runs will report it as error rows
            continue
        _MODULES[key] = module
        for run in members[:20]:  # compile with the first run of this shape that parses
            try:
                sc = spec.scenario_for(run)
            except Exception:  # noqa: BLE001
                continue
            opts = dc_replace(sc.integration, t_final=2 * sc.integration.dt)
            try:
                traj = integrate(module, sc.initial_state(), sc.params(), target=sc.target,
                                 target_radius=sc.target_radius, options=opts)
                if spec.clearance:
                    smallest_clearance(sc, traj.x)
            except Exception:  # noqa: BLE001
                pass
            break


class _DirLock:
    def __init__(self, out_dir: Path) -> None:
        self.path = out_dir / LOCK
        self.file = None

    def __enter__(self) -> _DirLock:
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


def _write_manifest(out_dir: Path, data: dict) -> None:
    tmp = out_dir / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, default=str) + "\n")
    tmp.replace(out_dir / MANIFEST)


def run_sweep(spec_path: str | Path, out_dir: str | Path, *, workers: int | None = None,
              executor: str = "process", scheduler: str | None = None, progress: bool = True) -> Path:
    """Run (or resume) the sweep of ``spec_path`` into ``out_dir``; returns results.csv.

    ``workers``: parallel runs (default: the spec's ``[run] workers``, else every core);
    ``executor``: "process" (default), "dask" (``scheduler`` address, or a local cluster on
    127.0.0.1 when None) or "serial" (in this process).  Raises SweepError for a malformed
    spec or an out_dir holding a different sweep; KeyboardInterrupt is re-raised after the
    table is left consistent (rerun to resume).
    """
    if executor not in EXECUTORS:
        raise SweepError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if scheduler and executor != "dask":
        raise SweepError("--scheduler: only used with --executor dask")
    if workers is not None and (not isinstance(workers, int) or workers < 1):
        raise SweepError(f"--workers: must be a positive integer, got {workers!r}")
    spec = load_spec(spec_path)
    out_dir = Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise SweepError(f"{out_dir}: cannot create the results folder: {err.strerror or err}") from None
    workers = workers or spec.workers or _default_workers()
    with _DirLock(out_dir):
        manifest_path = out_dir / MANIFEST
        fingerprint = spec.fingerprint()
        if manifest_path.exists():
            try:
                old = json.loads(manifest_path.read_text())
            except (OSError, ValueError):
                old = {}
            if old.get("fingerprint") not in (None, fingerprint):
                raise SweepError(f"{out_dir}: holds results of a different sweep (base scenario, overrides, "
                                 f"[run] or axis fields differ from {spec.source}); use another --out folder")
        table = ResultsTable(out_dir / RESULTS_CSV, spec.columns)
        all_runs = list(spec.runs())
        todo = [run for run in all_runs if run.run_id not in table.done]
        manifest = {
            "spec": str(Path(spec.source).resolve()), "base": str(spec.base_path.resolve()), "name": spec.name,
            "fingerprint": fingerprint, "columns": list(spec.columns),
            "axes": [{"field": a.field, "kind": a.kind, "describe": a.describe, "log": a.log, "group": a.group}
                     for a in spec.axes],
            "overrides": dict(spec.overrides), "total_runs": len(all_runs), "executor": executor,
            "workers": workers, "status": "running", "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "clearance_resolution": "recorded states: every integration.record_every nominal steps "
                                    f"(dt * record_every = {_record_interval(spec.base_doc)} s of simulated time "
                                    "for the base)" if spec.clearance else "not computed",
        }
        _write_manifest(out_dir, manifest)
        start = time.perf_counter()
        bar: _Progress | None = None
        emitted = 0
        interrupted = False

        def emit(row: dict) -> None:
            nonlocal emitted
            table.append(row)
            emitted += 1
            if bar is not None:
                bar.update(str(row.get("outcome")))

        try:
            if todo:  # generate and compile before the progress bar, so its rate and ETA are the runs'
                _prepare_kernels(spec, todo, quiet=not progress)
            bar = _Progress(len(all_runs), len(all_runs) - len(todo), progress)
            if todo:
                context = _make_context(spec, kernels.generated_dir())
                nworkers = max(1, min(workers, len(todo)))
                if executor == "serial":
                    _execute_serial(todo, context, emit, nworkers)
                elif executor == "process":
                    _execute_process(todo, context, emit, nworkers)
                else:
                    _execute_dask(todo, context, emit, workers if scheduler else nworkers, scheduler)
        except KeyboardInterrupt:
            interrupted = True
            raise
        finally:
            if bar is not None:
                bar.close()
            table.close()
            wall = time.perf_counter() - start
            done = sum(1 for run in all_runs if run.run_id in table.done)
            manifest.update(status="complete" if done == len(all_runs) else
                            ("interrupted" if interrupted else "incomplete"),
                            finished=time.strftime("%Y-%m-%dT%H:%M:%S"), runs_done=done,
                            runs_this_call=emitted, wall_time_this_call=wall)
            try:
                write_parquet(out_dir)
            except Exception as err:  # noqa: BLE001 - the CSV is the record; Parquet is a convenience
                print(f"sweep: could not write {RESULTS_PARQUET}: {err}", file=sys.stderr)
            _write_manifest(out_dir, manifest)
            if interrupted:
                print(f"sweep interrupted: {done} of {len(all_runs)} runs in {out_dir / RESULTS_CSV}; "
                      "run the same command again to resume", file=sys.stderr)
            elif progress:
                print(f"sweep: {emitted} runs in {wall:.1f} s ({done} of {len(all_runs)} done)", file=sys.stderr)
    return out_dir / RESULTS_CSV


def _record_interval(doc: dict) -> float:
    ig = doc.get("integration", {})
    return float(ig.get("dt", 0.01)) * int(ig.get("record_every", 10))


# ============================================================================ summary
OUTCOME_COLOURS = {"left-domain": "#d62728", "stalled": "#ff7f0e", "timeout": "#7f7f7f", "error": "#000000"}


def _float(text: str) -> float | None:
    try:
        v = float(text)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def summarize(out_dir: str | Path, x_axis: str | None = None, y_axis: str | None = None, *,
              echo: bool = True) -> dict:
    """Counts per outcome (printed), success_map.png over two axes (outcome colour, time to
    converge as shade for converged runs) and time_to_converge_hist.png in ``out_dir``."""
    out_dir = Path(out_dir)
    header, rows = read_results(out_dir)
    manifest: dict = {}
    if (out_dir / MANIFEST).exists():
        try:
            manifest = json.loads((out_dir / MANIFEST).read_text())
        except ValueError:
            manifest = {}
    if header and "outcome" in header:
        axis_fields = header[1: header.index("outcome")]
    else:
        axis_fields = [a["field"] for a in manifest.get("axes", [])]
    log_axes = {a["field"] for a in manifest.get("axes", []) if a.get("log")}
    counts = {k: 0 for k in OUTCOMES_ALL}
    for row in rows:
        counts[row.get("outcome", "error")] = counts.get(row.get("outcome", "error"), 0) + 1
    ttc = [v for v in (_float(r.get("time_to_converge")) for r in rows if r.get("outcome") == "converged")
           if v is not None]
    numeric = [f for f in axis_fields
               if rows and all(_float(r[f]) is not None for r in rows) and len({r[f] for r in rows}) > 1]
    for name, value in (("--x-axis", x_axis), ("--y-axis", y_axis)):
        if value is not None and value not in axis_fields:
            raise SweepError(f"{out_dir}: {name}: {value!r} is not an axis of this sweep "
                             f"(axes: {', '.join(axis_fields) or 'none'})")
        if value is not None and value not in numeric:
            raise SweepError(f"{out_dir}: {name}: {value!r} does not vary numerically in the results")
    if x_axis is None:
        x_axis = next((f for f in numeric if f != y_axis), None)
    if y_axis is None:
        y_axis = next((f for f in numeric if f != x_axis), None)
    plots = _plot_summary(out_dir, rows, x_axis, y_axis, ttc, log_axes)
    total_spec = manifest.get("total_runs")
    info = {
        "out_dir": str(out_dir), "runs": len(rows), "total_runs": total_spec, "counts": counts,
        "x_axis": x_axis, "y_axis": y_axis, "axes": axis_fields,
        "time_to_converge": ({"count": len(ttc), "min": min(ttc), "median": float(np.median(ttc)), "max": max(ttc)}
                             if ttc else {"count": 0}),
        "success_map": str(plots[0]), "histogram": str(plots[1]),
    }
    if echo:
        of = f" ({len(rows)} of {total_spec} in the spec)" if total_spec is not None else ""
        print(f"sweep {out_dir}: {len(rows)} runs{of}")
        for k, v in counts.items():
            pct = 100 * v / len(rows) if rows else 0.0
            print(f"  {k:<12} {v:>7}  ({pct:5.1f}%)")
        if ttc:
            print(f"time to converge: min {min(ttc):.4g} s, median {np.median(ttc):.4g} s, max {max(ttc):.4g} s")
        print(f"plots: {plots[0]}, {plots[1]}")
    return info


def _plot_summary(out_dir: Path, rows: list[dict], x_axis: str | None, y_axis: str | None,
                  ttc: list[float], log_axes: set[str]) -> tuple[Path, Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    # ---- success map
    fig, ax = plt.subplots(figsize=(7, 5.5))
    if x_axis is None:
        ax.text(0.5, 0.5, "no numeric axis varies in this sweep", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    else:
        cells: dict[tuple[float, float], list[dict]] = {}
        for r in rows:
            key = (_float(r[x_axis]), _float(r[y_axis]) if y_axis else 0.0)
            cells.setdefault(key, []).append(r)
        aggregated = any(len(v) > 1 for v in cells.values())
        xs, ys, outs, shade = [], [], [], []
        for (x, y), members in cells.items():
            outcome = Counter(m["outcome"] for m in members).most_common(1)[0][0]
            times = [t for t in (_float(m.get("time_to_converge")) for m in members if m["outcome"] == "converged")
                     if t is not None]
            xs.append(x)
            ys.append(y)
            outs.append(outcome)
            shade.append(float(np.median(times)) if times and outcome == "converged" else np.nan)
        xs_a, ys_a, shade_a = np.array(xs), np.array(ys), np.array(shade)
        size = float(np.clip(30000.0 / max(len(xs), 1), 12, 400))
        conv = np.array([o == "converged" for o in outs])
        handles = []
        if conv.any():
            from matplotlib.colors import LinearSegmentedColormap

            greens = LinearSegmentedColormap.from_list("converged", plt.get_cmap("Greens")(np.linspace(0.3, 1.0, 64)))
            sc = ax.scatter(xs_a[conv], ys_a[conv], c=shade_a[conv], cmap=greens, s=size, marker="s",
                            edgecolors="none")
            fig.colorbar(sc, ax=ax, label="converged: time to converge (s)" + (", median" if aggregated else ""))
            handles.append(Line2D([], [], marker="s", ls="", color=greens(0.5), label="converged"))
        for outcome, colour in OUTCOME_COLOURS.items():
            sel = np.array([o == outcome for o in outs])
            if sel.any():
                ax.scatter(xs_a[sel], ys_a[sel], color=colour, s=size, marker="x" if outcome == "error" else "s",
                           edgecolors="none" if outcome != "error" else None)
                handles.append(Line2D([], [], marker="x" if outcome == "error" else "s", ls="", color=colour,
                                      label=outcome))
        ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.8)
        ax.set_xlabel(x_axis)
        if x_axis in log_axes:
            ax.set_xscale("log")
        if y_axis:
            ax.set_ylabel(y_axis)
            if y_axis in log_axes:
                ax.set_yscale("log")
        else:
            ax.set_yticks([])
        title = "success map"
        if aggregated:
            title += " (majority outcome over the other axes)"
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    map_path = out_dir / SUCCESS_MAP
    fig.savefig(map_path, dpi=110)
    plt.close(fig)

    # ---- histogram
    fig, ax = plt.subplots(figsize=(6, 4))
    if ttc:
        ax.hist(ttc, bins=int(np.clip(np.sqrt(len(ttc)), 5, 40)), color="#2a788e", edgecolor="white")
        ax.set_xlabel("time to converge (s)")
        ax.set_ylabel("runs")
        ax.set_title(f"time to converge, {len(ttc)} converged of {len(rows)} runs", fontsize=10)
    else:
        ax.text(0.5, 0.5, "no converged runs", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    fig.tight_layout()
    hist_path = out_dir / HISTOGRAM
    fig.savefig(hist_path, dpi=110)
    plt.close(fig)
    return map_path, hist_path
