"""Sweep specs: read and validate a spec, build its axes, stream its runs with stable ids.

A spec names a base scenario, fixed overrides and axes over numeric scenario fields
(``paths``).  Its runs are the grid product of its factors (one per independent axis, one
per jointly sampled group); they are generated lazily, so a grid of millions of runs costs
no memory before its first row.  The pieces a tune spec needs too (``read_base``,
``parse_overrides``, ``field_value``, ``check_field``) are public here; the typed reader is
``sweep.reader``.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from dataclasses import field as dc_field
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenario
from ..layout import MAX_TRAILERS
from .errors import SweepError
from .paths import (
    apply_assignments,
    check_path,
    format_path,
    is_integer_field,
    is_trailers,
    parse_path,
    resize_for_trailers,
    trailer_table,
    train_prefix,
)
from .reader import MAX_FILE_BYTES, ReadFailure, SpecReader, flatten, read_document, short
from .results import RESULT_COLUMNS, train_columns

MAX_RUNS = 10_000_000  # runs of one sweep (the grid is streamed; this bounds its id space and run time)
MAX_AXIS_VALUES = 1_000_000  # values of one axis (each axis's values are held in memory)
MAX_WORKERS = 512  # parallel workers of one sweep
DEFAULT_RECORD_EVERY = 10  # sweeps record every 10th nominal step unless the spec says otherwise

_SPEC_TOP = {"base", "name", "description", "overrides", "axes", "run"}
_AXIS_KEYS = {"field", "values", "range", "samples", "group", "note"}
_RANGE_KEYS = {"start", "stop", "num", "step", "log"}
_SAMPLE_KEYS = {"n", "low", "high", "kind", "seed", "log"}
_RUN_KEYS = {"workers", "t_final", "record_every", "clearance", "batch"}


# ============================================================================ values
def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _numeric_value(v: Any, depth: int = 0) -> bool:
    """A number or a (nested, up to 3 deep) list of numbers: what a scenario field can hold."""
    if _is_number(v):
        return True
    return isinstance(v, list) and depth < 3 and all(_numeric_value(x, depth + 1) for x in v)


def _finite_value(v: Any) -> bool:
    if _is_number(v):
        try:
            return math.isfinite(v)
        except OverflowError:
            return False
    return all(_finite_value(x) for x in v)


def _clean(v: float) -> float:
    return float(f"{v:.15g}")


def field_value(r: SpecReader, path: tuple, value: Any, where: str, *, rounding: bool = False) -> Any:
    """Normalise a value for field ``path``: int for integer fields, float otherwise (lists
    kept, as numbers); the trailer count is bounded by ``layout.MAX_TRAILERS``."""
    if isinstance(value, list):
        if not _numeric_value(value) or not _finite_value(value):
            raise r.fail(where, f"must be a finite number or a list of finite numbers, got {short(value)}")
        return json.loads(json.dumps(value))
    r.number(value, where)
    if is_integer_field(path):
        if rounding:
            value = int(round(value))
        elif float(value) != int(value):
            raise r.fail(where, f"{format_path(path)} takes integers, got {value!r}")
        value = int(value)
        if is_trailers(path):
            check_trailers(r, value, where)
        return value
    return float(value)


def check_trailers(r: SpecReader, n: Any, where: str) -> None:
    if _is_number(n) and not 0 <= n <= MAX_TRAILERS:
        raise r.fail(where, f"robot.trailers must be between 0 and {MAX_TRAILERS} (the largest n this project "
                            f"builds kernels for), got {short(n)}")


def check_field(r: SpecReader, doc: dict, path: tuple, where: str) -> None:
    """``path`` must exist in ``doc`` (or be a known optional key) and hold a number or numbers."""
    try:
        current = check_path(doc, path)
    except ValueError as err:
        raise r.fail(where, f"{format_path(path)}: {err}") from None
    if current is not None and not _numeric_value(current):
        raise r.fail(where, f"{format_path(path)} is not a numeric field "
                            f"(it holds {type(current).__name__} {short(current)})")


def _range_values(r: SpecReader, spec: Any, where: str) -> tuple[list[Any], bool]:
    spec = r.table(spec, where, _RANGE_KEYS)
    for key in ("start", "stop"):
        if key not in spec:
            raise r.fail(f"{where}.{key}", "missing key")
    start, stop = r.number(spec["start"], f"{where}.start"), r.number(spec["stop"], f"{where}.stop")
    log = r.boolean(spec.get("log", False), f"{where}.log")
    if ("num" in spec) == ("step" in spec):
        raise r.fail(where, "give exactly one of num (count, end points included) or step")
    if "num" in spec:
        num = r.integer(spec["num"], f"{where}.num", 1, MAX_AXIS_VALUES)
        if log:
            if start <= 0 or stop <= 0:
                raise r.fail(where, "log = true needs start and stop > 0")
            vals = np.geomspace(float(start), float(stop), num) if num > 1 else np.array([float(start)])
        else:
            if not math.isfinite(float(stop) - float(start)):
                raise r.fail(where, f"stop - start overflows the float range ({start:g} to {stop:g})")
            vals = np.linspace(float(start), float(stop), num) if num > 1 else np.array([float(start)])
        out = [_clean(float(v)) for v in vals]
        if not all(math.isfinite(v) for v in out):
            raise r.fail(where, "the range has values beyond the float range")
        return out, log
    if log:
        raise r.fail(f"{where}.log", "log spacing needs num, not step")
    step = r.number(spec["step"], f"{where}.step")
    span = float(stop) - float(start)
    if step == 0 or span * step < 0:
        raise r.fail(f"{where}.step", f"must be non-zero and lead from start {start:g} to stop {stop:g}")
    count_f = span / float(step) if span else 0.0
    if not math.isfinite(span) or not math.isfinite(count_f) or count_f + 1 > MAX_AXIS_VALUES:
        raise r.fail(f"{where}.step", f"gives too many values (about {count_f:.3g}; at most {MAX_AXIS_VALUES})")
    count = int(math.floor(count_f + 1e-9)) + 1
    if all(isinstance(x, int) and not isinstance(x, bool) for x in (spec["start"], spec["stop"], spec["step"])):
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


def _scale(r: SpecReader, item: dict, u: np.ndarray) -> list[Any]:
    low, high = float(item["low"]), float(item["high"])
    if item["log"]:
        vals = np.exp(math.log(low) + u * (math.log(high) - math.log(low)))
    else:
        vals = low + u * (high - low)
    return [field_value(r, item["path"], float(v), f"{item['where']}.samples", rounding=True) for v in vals]


# ============================================================================ spec objects
@dataclass(frozen=True)
class Axis:
    field: str
    path: tuple[str | int, ...]
    kind: str  # values | range | samples
    values: tuple[Any, ...]  # as the spec gives them (samples: after (joint) sampling)
    group: str | None = None
    log: bool = False
    describe: str = ""


@dataclass(frozen=True)
class Run:
    run_id: str
    assignment: tuple[tuple[str, Any], ...]  # (field, value) in axis order

    def items(self) -> list[tuple[tuple[str | int, ...], Any]]:
        return [(parse_path(f), v) for f, v in self.assignment]


def run_id(assignment: Sequence[tuple[str, Any]]) -> str:
    """Stable id of a run: a hash of its parameter values (field -> value)."""
    blob = json.dumps(sorted([f, v] for f, v in assignment), separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


#: one grid dimension: the indices of its axes and its distinct points (one value per axis)
Factor = tuple[tuple[int, ...], tuple[tuple[Any, ...], ...]]


@dataclass(frozen=True)
class SweepSpec:
    source: str  # spec file
    base_path: Path
    base_doc: dict  # base scenario document with overrides and [run] applied
    axes: tuple[Axis, ...]
    workers: int | None = None
    clearance: bool = True
    batch: bool = True  # [run] batch: runs of one shape in lockstep batches (false: one at a time)
    name: str = ""
    overrides: tuple[tuple[str, Any], ...] = ()
    factors: tuple[Factor, ...] = dc_field(default=(), repr=False)
    trains: int = 1  # trains of the base scene (no axis changes it): several get per-train columns

    @property
    def columns(self) -> tuple[str, ...]:
        return ("run_id", *(a.field for a in self.axes), *RESULT_COLUMNS, *train_columns(self.trains))

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(a.field for a in self.axes)

    def size(self) -> int:
        """Number of distinct runs (the factors' points are distinct, so is their product)."""
        return math.prod(len(points) for _, points in self.factors)

    def run_at(self, index: Sequence[int]) -> Run:
        """The run at one point index per factor."""
        values: dict[int, Any] = {}
        for (idxs, points), k in zip(self.factors, index):
            for i, v in zip(idxs, points[k]):
                values[i] = v
        assignment = tuple((a.field, values[i]) for i, a in enumerate(self.axes))
        return Run(run_id(assignment), assignment)

    def runs(self) -> Iterator[Run]:
        """Every run, lazily, in a deterministic order (the grid product of the factors, the
        first factor varying slowest); each distinct set of values once."""
        for index in itertools.product(*(range(len(points)) for _, points in self.factors)):
            yield self.run_at(index)

    def fingerprint(self) -> str:
        blob = json.dumps({"base": self.base_doc, "axes": list(self.fields), "clearance": self.clearance},
                          sort_keys=True, default=str)
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def scenario_for(self, run: Run) -> scenario.Scenario:
        doc = apply_assignments(copy.deepcopy(self.base_doc), run.items())
        return scenario.parse(doc, str(self.base_path))


# ============================================================================ parsing
def load_spec(path: str | Path) -> SweepSpec:
    path = Path(path)
    try:
        data = read_document(path)
    except ReadFailure as err:
        raise SweepError(str(err)) from None
    return parse_spec(data, path)


def parse_spec(data: Any, spec_path: str | Path) -> SweepSpec:
    """Validate a parsed spec document; ``spec_path`` names it and anchors ``base``.
    Raises only ``SweepError``."""
    spec_path = Path(spec_path)
    r = SpecReader(str(spec_path))
    try:
        return _parse_spec(r, data, spec_path)
    except RecursionError:
        raise r.fail("(document)", "nested too deeply") from None


def read_base(r: SpecReader, spec_path: Path, value: Any, where: str = "base") -> tuple[Path, dict]:
    """The base scenario named by ``value`` (relative to the spec): its path and document."""
    if not isinstance(value, str) or not value:
        raise r.fail(where, "must be a file name (string)")
    if "\0" in value or len(value) > 4096:
        raise r.fail(where, "not a usable file name")
    base_path = Path(value)
    if not base_path.is_absolute():
        base_path = spec_path.parent / base_path
    try:
        size = base_path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise r.fail(where, f"{base_path} is too large ({size} bytes; at most {MAX_FILE_BYTES})")
        text = base_path.read_bytes().decode("utf-8")
    except OSError as err:
        raise r.fail(where, f"cannot read {base_path}: {err.strerror or err}") from None
    except UnicodeDecodeError as err:
        raise r.fail(where, f"{base_path} is not UTF-8 text ({err.reason} at byte {err.start})") from None
    try:
        doc = tomllib.loads(text)
    except RecursionError:
        raise r.fail(where, f"{base_path} is not valid TOML: nested too deeply") from None
    except (ValueError, MemoryError) as err:  # TOMLDecodeError, or an integer of over 4,300 digits
        raise r.fail(where, f"{base_path} is not valid TOML: {' '.join(str(err).split())[:200]}") from None
    robot = doc.get("robot")
    if isinstance(robot, dict):  # before anything of size n is built from the base
        check_trailers(r, robot.get("trailers"), f"{where} ({base_path.name}: robot.trailers)")
    trains = doc.get("trains")
    for k, train in enumerate(trains if isinstance(trains, list) else []):
        robot = train.get("robot") if isinstance(train, dict) else None
        if isinstance(robot, dict):
            check_trailers(r, robot.get("trailers"), f"{where} ({base_path.name}: trains[{k}].robot.trailers)")
    return base_path, doc


def parse_overrides(r: SpecReader, raw: Any, base_doc: dict, where: str = "overrides") -> list[tuple[str, Any]]:
    """``[overrides]`` (field = value, dotted paths, nested tables flattened) checked against
    the base document; returns (field, value) pairs."""
    if not isinstance(raw, dict):
        raise r.fail(where, "must be a table of field = value")
    out: list[tuple[str, Any]] = []
    for fname, value in flatten(raw):
        here = f"{where}.{fname}" if "[" not in fname else f"{where}.\"{fname}\""
        try:
            fpath = parse_path(fname)
            check_path(base_doc, fpath)
        except ValueError as err:
            raise r.fail(short(here, 120), str(err)) from None
        if is_integer_field(fpath):
            value = field_value(r, fpath, value, here)
        out.append((format_path(fpath), value))
    return out


def _parse_spec(r: SpecReader, data: Any, spec_path: Path) -> SweepSpec:
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    unknown = sorted(set(data) - _SPEC_TOP)
    if unknown:
        raise r.fail(short(unknown[0], 60), f"unknown key (allowed: {', '.join(sorted(_SPEC_TOP))})")
    if "base" not in data:
        raise r.fail("base", "missing key: the base scenario file, relative to the spec")
    base_path, base_doc = read_base(r, spec_path, data["base"])
    name = r.string(data.get("name", spec_path.stem), "name")
    if "description" in data:
        r.string(data["description"], "description")

    # ---- fixed overrides and [run]
    overrides = parse_overrides(r, data.get("overrides", {}), base_doc)
    run_tab = r.table(data.get("run", {}), "run", _RUN_KEYS)
    workers = None
    if "workers" in run_tab:
        workers = r.integer(run_tab["workers"], "run.workers", 1, MAX_WORKERS)
    if "t_final" in run_tab:
        if r.number(run_tab["t_final"], "run.t_final") <= 0:
            raise r.fail("run.t_final", "must be positive")
        overrides.append(("integration.t_final", float(run_tab["t_final"])))
    if "record_every" in run_tab:
        overrides.append(("integration.record_every", r.integer(run_tab["record_every"], "run.record_every", 1)))
    elif not any(f == "integration.record_every" for f, _ in overrides):
        # sweeps keep no trajectories: record moderately (the clearance and the smallest
        # barrier are taken over the recorded states)
        integ = base_doc.get("integration")
        base_every = integ.get("record_every", DEFAULT_RECORD_EVERY) if isinstance(integ, dict) else None
        if _is_number(base_every) and isinstance(base_every, int) and base_every < DEFAULT_RECORD_EVERY:
            overrides.append(("integration.record_every", DEFAULT_RECORD_EVERY))
    clearance = r.boolean(run_tab.get("clearance", True), "run.clearance")
    batched = r.boolean(run_tab.get("batch", True), "run.batch")
    try:
        base_doc = apply_assignments(base_doc, [(parse_path(f), v) for f, v in overrides])
    except scenario.ScenarioError as err:
        raise r.fail("overrides", str(err)) from None
    try:
        base_scenario = scenario.parse(copy.deepcopy(base_doc), str(base_path))
    except scenario.ScenarioError as err:
        raise r.fail("base", f"the base scenario with the overrides is invalid: {err}") from None
    except Exception as err:  # noqa: BLE001 - a loader that trips over a hostile base: still one line
        raise r.fail("base", f"the base scenario with the overrides is invalid: {type(err).__name__}: "
                             f"{short(str(err), 200)}") from None
    axes, factors = _parse_axes(r, data.get("axes", []), base_doc)
    return SweepSpec(str(spec_path), base_path, base_doc, axes, workers=workers, clearance=clearance,
                     batch=batched, name=name, overrides=tuple(overrides), factors=factors,
                     trains=len(base_scenario.trains))


def _trailer_bounds(r: SpecReader, ax: dict, kind: str, where: str) -> list[Any]:
    """The extreme trailer counts an n axis can take, checked before anything is sized by them."""
    raw = ax[kind]
    if kind == "values":
        candidates = [v for v in raw if _is_number(v)] if isinstance(raw, list) else []
        here = [f"{where}.values[{i}]" for i, v in enumerate(raw) if _is_number(v)] if candidates else []
    elif isinstance(raw, dict):
        keys = ("start", "stop") if kind == "range" else ("low", "high")
        candidates = [raw[k] for k in keys if _is_number(raw.get(k))]
        here = [f"{where}.{kind}.{k}" for k in keys if _is_number(raw.get(k))]
    else:
        candidates, here = [], []
    for v, w in zip(candidates, here):
        check_trailers(r, v, w)
    return candidates


def _parse_axes(r: SpecReader, axes_raw: Any, base_doc: dict) -> tuple[tuple[Axis, ...], tuple[Factor, ...]]:
    if not isinstance(axes_raw, list):
        raise r.fail("axes", "must be an array of tables ([[axes]])")
    n_values: dict[tuple, tuple] = {}  # trailer-count axes by train: (path, extreme values)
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
            raise r.fail(where, f"give exactly one of values, range or samples for {short(ax['field'])}"
                         + (f" (got {', '.join(kinds)})" if kinds else ""))
        kind = kinds[0]
        group = ax.get("group")
        if group is not None and (not isinstance(group, str) or not group):
            raise r.fail(f"{where}.group", "must be a non-empty string")
        if group is not None and kind != "samples":
            raise r.fail(f"{where}.group", "only sampled axes (samples = {...}) can share a group")
        if "note" in ax:
            r.string(ax["note"], f"{where}.note")
        pending.append({"k": k, "where": where, "path": fpath, "kind": kind, "raw": ax, "group": group})
        if is_trailers(fpath):
            n_values.setdefault(train_prefix(fpath), (fpath, []))[1].extend(_trailer_bounds(r, ax, kind, where))
    # field paths are checked against the base with the largest trailer count of an n axis,
    # so that e.g. start.angles_deg[3] is accepted when some runs have 3 trailers
    probe = base_doc
    if n_values:
        probe = copy.deepcopy(base_doc)
        for (path, values) in n_values.values():
            table = trailer_table(probe, path)
            if values and table is not None:
                resize_for_trailers(table, int(max(values)))
    axes: list[dict] = []
    for item in pending:
        where, fpath = item["where"], item["path"]
        check_field(r, probe, fpath, f"{where}.field")
        ax, kind = item["raw"], item["kind"]
        log = False
        if kind == "values":
            vals = ax["values"]
            if not isinstance(vals, list) or not vals:
                raise r.fail(f"{where}.values", "must be a non-empty list")
            if len(vals) > MAX_AXIS_VALUES:
                raise r.fail(f"{where}.values", f"{len(vals)} values is more than {MAX_AXIS_VALUES}")
            values = [field_value(r, fpath, v, f"{where}.values[{i}]") for i, v in enumerate(vals)]
            describe = f"{len(values)} values"
        elif kind == "range":
            raw_vals, log = _range_values(r, ax["range"], f"{where}.range")
            values = [field_value(r, fpath, v, f"{where}.range") for v in raw_vals]
            describe = f"range of {len(values)}{' (log)' if log else ''}"
        else:
            sm = r.table(ax["samples"], f"{where}.samples", _SAMPLE_KEYS)
            for key in ("n", "low", "high"):
                if key not in sm:
                    raise r.fail(f"{where}.samples.{key}", "missing key")
            n = r.integer(sm["n"], f"{where}.samples.n", 1, MAX_AXIS_VALUES)
            low, high = r.number(sm["low"], f"{where}.samples.low"), r.number(sm["high"], f"{where}.samples.high")
            if not low < high:
                raise r.fail(f"{where}.samples", f"low ({low:g}) must be below high ({high:g})")
            if not math.isfinite(float(high) - float(low)):
                raise r.fail(f"{where}.samples", f"high - low overflows the float range ({low:g} to {high:g})")
            skind = sm.get("kind", "random")
            if skind not in ("random", "lhs"):
                raise r.fail(f"{where}.samples.kind", f"must be 'random' or 'lhs', got {short(skind)}")
            seed = r.integer(sm.get("seed", 0), f"{where}.samples.seed", 0, 2**128)
            log = r.boolean(sm.get("log", False), f"{where}.samples.log")
            if log and low <= 0:
                raise r.fail(f"{where}.samples", "log = true needs low > 0")
            item.update(n=n, low=low, high=high, skind=skind, seed=seed,
                        explicit_seed="seed" in sm, explicit_kind="kind" in sm)
            values = []
            describe = f"{n} {skind} samples (seed {seed}){' log' if log else ''}"
        item.update(values=values, log=log, describe=describe)
        axes.append(item)
    factors = _factors(r, axes)
    total = math.prod(len(points) for _, points in factors)
    if total > MAX_RUNS:
        raise r.fail("axes", f"{total} runs is more than {MAX_RUNS}")
    axis_objs = tuple(Axis(format_path(it["path"]), it["path"], it["kind"], tuple(it["values"]), it["group"],
                           it["log"], it["describe"]) for it in axes)
    return axis_objs, factors


def _factors(r: SpecReader, axes: list[dict]) -> tuple[Factor, ...]:
    """Sample the sampled axes (jointly per group) and build the grid's factors, in order
    of first appearance, each with its distinct points only."""
    slots: list[list[int]] = []
    groups: dict[str, list[int]] = {}
    for i, item in enumerate(axes):
        if item["kind"] == "samples" and item["group"] is not None:
            if item["group"] not in groups:
                groups[item["group"]] = []
                slots.append(groups[item["group"]])
            groups[item["group"]].append(i)
        else:
            slots.append([i])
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
        if item["kind"] == "samples" and item["group"] is None:
            item["values"] = _scale(r, item, _sample_unit(item["skind"], item["n"], 1, item["seed"])[:, 0])
    for gname, members in groups.items():
        first = axes[members[0]]
        u = _sample_unit(first["skind"], first["n"], len(members), first["seed"])
        for j, i in enumerate(members):
            axes[i]["values"] = _scale(r, axes[i], u[:, j])
            axes[i]["describe"] = (f"{first['n']} {first['skind']} samples (seed {first['seed']}, "
                                   f"group {gname}){' log' if axes[i]['log'] else ''}")
    factors: list[Factor] = []
    for members in slots:
        points = list(zip(*(axes[i]["values"] for i in members)))
        seen: set[str] = set()
        distinct = []
        for point in points:  # the same values twice would be the same run (same run id)
            key = json.dumps(point)
            if key not in seen:
                seen.add(key)
                distinct.append(point)
        factors.append((tuple(members), tuple(distinct)))
    return tuple(factors)
