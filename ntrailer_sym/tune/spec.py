"""Tune specs: the scenes, the search space, the objective and the study options.

Parsed as data with tomllib, never evaluated; anything wrong is a ``TuneError``
'SPEC: FIELD: REASON' (the sweeps' one-line form).  Format (docs/tuning.md)::

    name = "scenario1"                   # study name (default: the spec file's stem)
    [scenes]
    files = ["../scenario1.toml"]        # one or several scenario files, relative to the spec
    # or a random-scene family: the base scenario with seeded random ellipse placements
    # [scenes.family]
    # base = "../scenario1.toml"; train = 8; holdout = 16; seed = 0; ellipses = 8
    # semi_axes = {low = 1.0, high = 4.0}; region = [[-50, 50], [-50, 50]]; keep_clear = 8.0
    [overrides]                          # fixed changes applied to every scene (field paths)
    "convergence.delta1" = 10.0
    [[params]]                           # the search space (same field paths as sweeps)
    field = "convergence.delta1"
    low = 5.0
    high = 80.0
    log = true                           # or: int = true (step = k); or: choices = [...]
    [[params]]
    name = "varsigma"
    fields = ["control.varsigma", "control.varsigma_star"]   # one value for several fields
    low = 0.005
    high = 0.5
    log = true
    [objective]
    clearance = "constraint"             # or "maximize" (a second objective) or "ignore"
    min_clearance = 0.0                  # success = converged with this much true clearance
    [study]
    sampler = "tpe"                      # tpe (default), cmaes, nsga2, random
    seed = 0
    trials = 60                          # --trials wins
    [[enqueue]]                          # trials evaluated first (e.g. Table 1's values)
    "convergence.delta1" = 10.0
    varsigma = 0.01
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenario
from ..scenario import ScenarioError
from ._sweep import (
    DEFAULT_RECORD_EVERY,
    SpecReader,
    SweepError,
    apply_assignments,
    check_path,
    flatten,
    format_path,
    is_integer_field,
    is_trailers,
    parse_path,
)

SAMPLERS = ("tpe", "cmaes", "nsga2", "random")
CLEARANCE_MODES = ("constraint", "maximize", "ignore")
MAX_SCENES = 10_000
MAX_TRIALS = 1_000_000
MAX_FAMILY_ATTEMPTS = 2_000  # random placements tried per family scene before giving up


class TuneError(SweepError):
    """Malformed tune spec or unusable study: '<file>: <field>: <reason>'."""


@dataclass(frozen=True)
class Scene:
    name: str
    doc: dict  # scenario document with the spec's overrides applied (recording as in sweeps)
    source: str  # the scenario file it came from
    record_every: int | None = None  # the file's own integration.record_every (for best.toml)


@dataclass(frozen=True)
class Param:
    name: str
    fields: tuple[str, ...]
    kind: str  # float | int | categorical
    low: float | int | None = None
    high: float | int | None = None
    log: bool = False
    step: float | int | None = None
    choices: tuple[Any, ...] = ()

    def describe(self) -> str:
        if self.kind == "categorical":
            return f"one of {list(self.choices)}"
        scale = "log " if self.log else ""
        step = f" step {self.step}" if self.step is not None else ""
        return f"{scale}{self.kind} in [{self.low}, {self.high}]{step}"


@dataclass(frozen=True)
class Family:
    base: str
    train: int
    holdout: int
    seed: int
    ellipses: int
    semi_low: float
    semi_high: float
    region: tuple[tuple[float, float], tuple[float, float]]
    keep_clear: float


@dataclass(frozen=True)
class TuneSpec:
    source: str
    name: str
    scenes: tuple[Scene, ...]
    holdout: tuple[Scene, ...]
    params: tuple[Param, ...]
    clearance_mode: str
    min_clearance: float
    sampler: str
    seed: int
    trials: int | None
    workers: int | None
    enqueue: tuple[dict[str, Any], ...]
    time_scale: float  # the objective's time term is mean time to target / time_scale (< 1)
    family: Family | None = None
    batch: bool = True  # [run] batch: a trial's scenes of one shape in lockstep batches (false: one at a time)

    @property
    def multi_objective(self) -> bool:
        return self.clearance_mode == "maximize"

    @property
    def directions(self) -> list[str]:
        return ["minimize", "maximize"] if self.multi_objective else ["minimize"]

    def assignment(self, params: dict[str, Any]) -> list[tuple[str, Any]]:
        """(field, value) for every field a parameter sets, in spec order."""
        return [(f, params[p.name]) for p in self.params for f in p.fields]

    @property
    def fields(self) -> tuple[str, ...]:
        return tuple(f for p in self.params for f in p.fields)

    def scenario_doc(self, scene: Scene, params: dict[str, Any]) -> dict:
        return apply_assignments(copy.deepcopy(scene.doc), [(parse_path(f), v) for f, v in self.assignment(params)])


_TOP = {"name", "description", "scenes", "overrides", "params", "objective", "study", "enqueue", "run"}
_SCENES_KEYS = {"files", "family"}
_FAMILY_KEYS = {"base", "train", "holdout", "seed", "ellipses", "semi_axes", "region", "keep_clear"}
_PARAM_KEYS = {"name", "field", "fields", "low", "high", "log", "int", "step", "choices", "note"}
_OBJECTIVE_KEYS = {"clearance", "min_clearance"}
_STUDY_KEYS = {"sampler", "seed", "trials", "workers"}
_RUN_KEYS = {"t_final", "record_every", "clearance", "batch"}


class _Reader(SpecReader):
    """The sweeps' typed reader, failing with TuneError; numbers come back as floats."""

    def __init__(self, source: str) -> None:
        super().__init__(source, TuneError)

    def number(self, value: Any, where: str) -> float:
        return float(super().number(value, where))


def _quoted(name: str) -> str:
    return f'"{name}"' if "[" in name else name


def load_spec(path: str | Path) -> TuneSpec:
    path = Path(path)
    return parse_spec(scenario.read_toml(path, TuneError), path)


def _read_scenario(r: _Reader, value: Any, where: str, anchor: Path) -> tuple[Path, dict]:
    if not isinstance(value, str) or not value:
        raise r.fail(where, "must be a scenario file name (string), relative to the spec")
    path = Path(value)
    if not path.is_absolute():
        path = anchor / path
    try:
        return path, tomllib.loads(path.read_text())
    except OSError as err:
        raise r.fail(where, f"cannot read {path}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise r.fail(where, f"{path} is not valid TOML: {err}") from None
    except UnicodeDecodeError:
        raise r.fail(where, f"{path} is not a text file") from None


def _validated(r: _Reader, doc: dict, source: Path, where: str) -> None:
    try:
        scenario.parse(copy.deepcopy(doc), str(source))  # any scene: one train or several, static or moving
    except ScenarioError as err:
        raise r.fail(where, f"the scenario with the spec's overrides is invalid: {err}") from None


def parse_spec(data: dict, spec_path: str | Path) -> TuneSpec:
    """Validate a parsed tune spec; ``spec_path`` names it and anchors relative file names."""
    spec_path = Path(spec_path)
    anchor = spec_path.parent
    r = _Reader(str(spec_path))
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise r.fail(unknown[0], f"unknown key (allowed: {', '.join(sorted(_TOP))})")
    name = data.get("name", spec_path.stem)
    if not isinstance(name, str) or not name.strip():
        raise r.fail("name", "must be a non-empty string")

    # ---- overrides and [run] (as in sweeps), checked against each scene below
    overrides_raw = data.get("overrides", {})
    if not isinstance(overrides_raw, dict):
        raise r.fail("overrides", "must be a table of field = value")
    overrides: list[tuple[tuple, Any, str]] = []
    for fname, value in flatten(overrides_raw):
        where = f"overrides.{_quoted(fname)}"
        try:
            fpath = parse_path(fname)
        except ValueError as err:
            raise r.fail(where, str(err)) from None
        if is_integer_field(fpath) and (isinstance(value, bool) or not isinstance(value, int)):
            raise r.fail(where, f"{format_path(fpath)} takes integers, got {value!r}")
        overrides.append((fpath, value, where))
    run_tab = r.table(data.get("run", {}), "run", _RUN_KEYS)
    if "t_final" in run_tab:
        if r.number(run_tab["t_final"], "run.t_final") <= 0:
            raise r.fail("run.t_final", "must be positive")
        overrides.append((("integration", "t_final"), float(run_tab["t_final"]), "run.t_final"))
    record_every = None
    if "record_every" in run_tab:
        record_every = r.integer(run_tab["record_every"], "run.record_every", 1)
    clearance = r.boolean(run_tab.get("clearance", True), "run.clearance")
    batched = r.boolean(run_tab.get("batch", True), "run.batch")

    def prepare(doc: dict, source: Path, where: str) -> dict:
        """The scene document with the overrides (and the sweeps' recording default)."""
        for fpath, _, owhere in overrides:
            try:
                check_path(doc, fpath)
            except ValueError as err:
                raise r.fail(owhere, f"{err} (in {source})") from None
        items = [(p, v) for p, v, _ in overrides]
        every = record_every
        if every is None and not any(p == ("integration", "record_every") for p, _ in items):
            base_every = doc.get("integration", {}).get("record_every", DEFAULT_RECORD_EVERY)
            if isinstance(base_every, int) and not isinstance(base_every, bool) and base_every < DEFAULT_RECORD_EVERY:
                every = DEFAULT_RECORD_EVERY  # no trajectories are kept: record like sweeps
        if every is not None:
            items.append((("integration", "record_every"), every))
        try:
            doc = apply_assignments(doc, items)
        except ScenarioError as err:
            raise r.fail(where, str(err)) from None
        _validated(r, doc, source, where)
        return doc

    # ---- scenes
    if "scenes" not in data:
        raise r.fail("scenes", "missing table: give scenes.files = [...] or a [scenes.family]")
    scenes_tab = r.table(data["scenes"], "scenes", _SCENES_KEYS)
    if ("files" in scenes_tab) == ("family" in scenes_tab):
        raise r.fail("scenes", "give exactly one of files = [...] or [scenes.family]")
    family: Family | None = None
    holdout: list[Scene] = []
    if "files" in scenes_tab:
        files = scenes_tab["files"]
        if isinstance(files, str):
            files = [files]
        if not isinstance(files, list) or not files:
            raise r.fail("scenes.files", "must be a non-empty list of scenario files")
        if len(files) > MAX_SCENES:
            raise r.fail("scenes.files", f"at most {MAX_SCENES} scenes")
        scenes: list[Scene] = []
        names: set[str] = set()
        for i, value in enumerate(files):
            where = f"scenes.files[{i}]"
            path, doc = _read_scenario(r, value, where, anchor)
            integ = doc.get("integration")
            own_every = integ.get("record_every") if isinstance(integ, dict) else None
            if record_every is not None or any(p == ("integration", "record_every") for p, _, _ in overrides):
                own_every = None  # the spec chose the recording: best.toml keeps it
            doc = prepare(doc, path, where)
            sname = str(doc.get("name") or path.stem)
            if sname in names:
                sname = f"{sname}_{i}"
            names.add(sname)
            scenes.append(Scene(sname, doc, str(path), own_every if isinstance(own_every, int) else None))
    else:
        family, base_path, base_doc = _parse_family(r, scenes_tab["family"], anchor)
        base_doc = prepare(base_doc, base_path, "scenes.family.base")
        scenes = [_family_scene(r, family, base_doc, base_path, k) for k in range(family.train)]
        holdout = [_family_scene(r, family, base_doc, base_path, k)
                   for k in range(family.train, family.train + family.holdout)]

    # ---- the search space
    params_raw = data.get("params")
    if not isinstance(params_raw, list) or not params_raw:
        raise r.fail("params", "missing or empty: give at least one [[params]] table")
    params: list[Param] = []
    seen_names: set[str] = set()
    seen_fields: dict[tuple, str] = {}
    for k, raw in enumerate(params_raw):
        param = _parse_param(r, raw, f"params[{k}]", scenes + holdout, seen_fields)
        if param.name in seen_names:
            raise r.fail(f"params[{k}].name", f"{param.name!r} is already a parameter")
        seen_names.add(param.name)
        params.append(param)
    by_name = {p.name: p for p in params}

    # ---- objective and study
    obj = r.table(data.get("objective", {}), "objective", _OBJECTIVE_KEYS)
    mode = obj.get("clearance", "constraint")
    if mode not in CLEARANCE_MODES:
        raise r.fail("objective.clearance", f"must be one of {', '.join(CLEARANCE_MODES)}, got {mode!r}")
    min_clearance = r.number(obj.get("min_clearance", 0.0), "objective.min_clearance")
    if "min_clearance" in obj and mode != "constraint":
        raise r.fail("objective.min_clearance", "only used with clearance = \"constraint\"")
    if mode != "ignore" and not clearance:
        raise r.fail("run.clearance", f"objective.clearance = {mode!r} needs the clearance (run.clearance = true)")
    study = r.table(data.get("study", {}), "study", _STUDY_KEYS)
    sampler = study.get("sampler", "nsga2" if mode == "maximize" else "tpe")
    if sampler not in SAMPLERS:
        raise r.fail("study.sampler", f"must be one of {', '.join(SAMPLERS)}, got {sampler!r}")
    if sampler == "cmaes" and mode == "maximize":
        raise r.fail("study.sampler", "cmaes optimises one objective; use nsga2 or tpe with clearance = \"maximize\"")
    seed = r.integer(study.get("seed", 0), "study.seed", 0, 2**32 - 1)
    trials = r.integer(study["trials"], "study.trials", 1, MAX_TRIALS) if "trials" in study else None
    workers = r.integer(study["workers"], "study.workers", 1, 256) if "workers" in study else None

    enqueue_raw = data.get("enqueue", [])
    if not isinstance(enqueue_raw, list):
        raise r.fail("enqueue", "must be an array of tables ([[enqueue]])")
    enqueue: list[dict[str, Any]] = []
    by_field = {f: p for p in params for f in p.fields}
    for k, raw in enumerate(enqueue_raw):
        where = f"enqueue[{k}]"
        if not isinstance(raw, dict):
            raise r.fail(where, "must be a table of parameter = value")
        point: dict[str, Any] = {}
        for key, value in flatten(raw):
            param = by_name.get(key) or by_field.get(key)
            if param is None:
                raise r.fail(f"{where}.{_quoted(key)}", f"not a parameter (parameters: {', '.join(by_name)})")
            point[param.name] = _check_value(r, param, value, f"{where}.{_quoted(key)}")
        missing = [p.name for p in params if p.name not in point]
        if missing:
            raise r.fail(where, f"no value for {', '.join(missing)} (an enqueued trial sets every parameter)")
        enqueue.append(point)
    # the time term of the objective stays below 1: one more scene reached always wins
    horizons = [float(s.doc["integration"]["t_final"]) for s in scenes]
    for p in params:
        if "integration.t_final" in p.fields:
            horizons.append(float(max(p.choices) if p.kind == "categorical" else p.high))
    time_scale = max(horizons) * (1.0 + 1e-9)
    return TuneSpec(str(spec_path), name.strip(), tuple(scenes), tuple(holdout), tuple(params), mode,
                    min_clearance, sampler, seed, trials, workers, tuple(enqueue), time_scale, family, batched)


def _parse_param(r: _Reader, raw: Any, where: str, scenes: list[Scene], seen: dict[tuple, str]) -> Param:
    tab = r.table(raw, where, _PARAM_KEYS)
    if ("field" in tab) == ("fields" in tab):
        raise r.fail(where, "give exactly one of field = \"...\" or fields = [...]")
    names = [tab["field"]] if "field" in tab else tab["fields"]
    key = "field" if "field" in tab else "fields"
    if not isinstance(names, list) or not names:
        raise r.fail(f"{where}.fields", "must be a non-empty list of field paths")
    paths: list[tuple] = []
    for i, text in enumerate(names):
        fwhere = f"{where}.{key}" + (f"[{i}]" if key == "fields" else "")
        try:
            fpath = parse_path(text)
        except ValueError as err:
            raise r.fail(fwhere, str(err)) from None
        if fpath in seen:
            raise r.fail(fwhere, f"{format_path(fpath)} is already set by parameter {seen[fpath]!r}")
        if fpath in paths:
            raise r.fail(fwhere, f"{format_path(fpath)} is listed twice")
        if is_trailers(fpath):
            raise r.fail(fwhere, f"{format_path(fpath)} cannot be tuned (the scenes fix the train)")
        for sc in scenes:
            try:
                current = check_path(sc.doc, fpath)
            except ValueError as err:
                raise r.fail(fwhere, f"{format_path(fpath)}: {err} (scene {sc.name})") from None
            if "choices" not in tab and current is not None and (
                    isinstance(current, bool) or not isinstance(current, (int, float))):
                raise r.fail(fwhere, f"{format_path(fpath)} is not a numeric field (it holds "
                                     f"{type(current).__name__} {current!r}); list choices = [...] instead")
        paths.append(fpath)
    fields = tuple(format_path(p) for p in paths)
    pname = tab.get("name", fields[0])
    if not isinstance(pname, str) or not pname:
        raise r.fail(f"{where}.name", "must be a non-empty string")
    for p in paths:
        seen[p] = pname
    integer_field = any(is_integer_field(p) for p in paths)
    if "choices" in tab:
        for k in ("low", "high", "log", "int", "step"):
            if k in tab:
                raise r.fail(f"{where}.{k}", "not used with choices")
        choices = tab["choices"]
        if not isinstance(choices, list) or not choices:
            raise r.fail(f"{where}.choices", "must be a non-empty list")
        for i, c in enumerate(choices):
            if not (isinstance(c, (str, int, float)) or c is None) or (isinstance(c, float) and not math.isfinite(c)):
                raise r.fail(f"{where}.choices[{i}]", f"must be a string or a finite number, got {c!r}")
            if integer_field and (isinstance(c, bool) or not isinstance(c, int)):
                raise r.fail(f"{where}.choices[{i}]", f"{fields[0]} takes integers, got {c!r}")
        if len({repr(c) for c in choices}) != len(choices):
            raise r.fail(f"{where}.choices", "repeats a value")
        param = Param(pname, fields, "categorical", choices=tuple(choices))
        for sc in scenes:  # every choice must give a valid scenario
            for i, c in enumerate(choices):
                doc = apply_assignments(copy.deepcopy(sc.doc), [(p, c) for p in paths])
                try:
                    scenario.parse(doc, sc.source, check=False)
                except ScenarioError as err:
                    raise r.fail(f"{where}.choices[{i}]", f"{c!r} is not a valid value: {err}") from None
        return param
    for k in ("low", "high"):
        if k not in tab:
            raise r.fail(f"{where}.{k}", "missing key (or give choices = [...])")
    is_int = r.boolean(tab.get("int", integer_field), f"{where}.int")
    if integer_field and not is_int:
        raise r.fail(f"{where}.int", f"{fields[0]} takes integers")
    log = r.boolean(tab.get("log", False), f"{where}.log")
    if is_int:
        low = r.integer(tab["low"], f"{where}.low", -2**62)
        high = r.integer(tab["high"], f"{where}.high", -2**62)
        step = r.integer(tab.get("step", 1), f"{where}.step", 1)
    else:
        low, high = r.number(tab["low"], f"{where}.low"), r.number(tab["high"], f"{where}.high")
        step = r.number(tab["step"], f"{where}.step") if "step" in tab else None
        if step is not None and step <= 0:
            raise r.fail(f"{where}.step", "must be positive")
    if not low < high:
        raise r.fail(where, f"low ({low}) must be below high ({high})")
    if log and low <= 0:
        raise r.fail(f"{where}.log", "log = true needs low > 0")
    if log and ((is_int and step != 1) or (not is_int and step is not None)):
        raise r.fail(f"{where}.step", "log = true takes no step")
    if is_int and step == 1:
        step = None
    return Param(pname, fields, "int" if is_int else "float", low, high, log, step)


def _check_value(r: _Reader, param: Param, value: Any, where: str) -> Any:
    if param.kind == "categorical":
        for c in param.choices:
            if c == value and type(c) is type(value):
                return c
        raise r.fail(where, f"{value!r} is not one of {list(param.choices)}")
    if param.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise r.fail(where, f"must be an integer, got {value!r}")
    else:
        value = r.number(value, where)
    if not param.low <= value <= param.high:
        raise r.fail(where, f"{value} is outside [{param.low}, {param.high}]")
    return value


# ============================================================================ random-scene family
def _parse_family(r: _Reader, raw: Any, anchor: Path) -> tuple[Family, Path, dict]:
    w = "scenes.family"
    tab = r.table(raw, w, _FAMILY_KEYS)
    if "base" not in tab:
        raise r.fail(f"{w}.base", "missing key: the base scenario file")
    base_path, doc = _read_scenario(r, tab["base"], f"{w}.base", anchor)
    train = r.integer(tab.get("train", 8), f"{w}.train", 1, MAX_SCENES)
    holdout = r.integer(tab.get("holdout", 0), f"{w}.holdout", 0, MAX_SCENES)
    seed = r.integer(tab.get("seed", 0), f"{w}.seed", 0, 2**32 - 1)
    base_ellipses = doc.get("ellipses", [])
    count = r.integer(tab.get("ellipses", len(base_ellipses) if isinstance(base_ellipses, list) else 0),
                      f"{w}.ellipses", 0, 64)
    semi = r.table(tab.get("semi_axes", {"low": 1.0, "high": 4.0}), f"{w}.semi_axes", {"low", "high"})
    lo = r.number(semi.get("low", 1.0), f"{w}.semi_axes.low")
    hi = r.number(semi.get("high", 4.0), f"{w}.semi_axes.high")
    if not 0 < lo <= hi:
        raise r.fail(f"{w}.semi_axes", f"need 0 < low <= high, got low {lo}, high {hi}")
    ws = doc.get("workspace", {})
    eta1, eta2 = (ws.get("eta1"), ws.get("eta2")) if isinstance(ws, dict) else (None, None)
    if "region" in tab:
        reg = tab["region"]
        if (not isinstance(reg, list) or len(reg) != 2
                or not all(isinstance(x, list) and len(x) == 2 for x in reg)):
            raise r.fail(f"{w}.region", "must be [[x_low, x_high], [y_low, y_high]]")
        region = tuple((r.number(a, f"{w}.region"), r.number(b, f"{w}.region")) for a, b in reg)
        if not all(a < b for a, b in region):
            raise r.fail(f"{w}.region", "each range needs low < high")
    else:
        if not all(isinstance(e, (int, float)) and not isinstance(e, bool) and e > hi for e in (eta1, eta2)):
            raise r.fail(f"{w}.region", "missing, and the base's workspace cannot provide it")
        region = ((-eta1 + hi, eta1 - hi), (-eta2 + hi, eta2 - hi))
    robot = (_train_tables(doc) or [{}])[0].get("robot", {})
    l0 = robot.get("tractor_length", 1.0) if isinstance(robot, dict) else 1.0
    default_clear = 2.0 * float(l0) if isinstance(l0, (int, float)) and not isinstance(l0, bool) else 2.0
    keep = r.number(tab.get("keep_clear", default_clear), f"{w}.keep_clear")
    if keep < 0:
        raise r.fail(f"{w}.keep_clear", "must be >= 0")
    return Family(str(base_path), train, holdout, seed, count, lo, hi, region, keep), base_path, doc


def _family_scene(r: _Reader, fam: Family, base_doc: dict, base_path: Path, k: int) -> Scene:
    """Scene k of the family: the base with ``fam.ellipses`` random axis-aligned ellipses,
    drawn from numpy's PCG64 seeded with (seed, k).  An ellipse is redrawn if it comes within
    ``keep_clear`` of the start or target position, and the whole set if the start is not
    admissible; the same (spec, k) always gives the same scene."""
    rng = np.random.default_rng([fam.seed, k])
    keep_away = [part[key]["position"] for part in _train_tables(base_doc) for key in ("start", "target")]
    (x0, x1), (y0, y1) = fam.region
    for _ in range(MAX_FAMILY_ATTEMPTS):
        ellipses = []
        tries = 0
        while len(ellipses) < fam.ellipses and tries < MAX_FAMILY_ATTEMPTS:
            tries += 1
            a = float(rng.uniform(fam.semi_low, fam.semi_high))
            b = float(rng.uniform(fam.semi_low, a)) if a > fam.semi_low else a
            cx, cy = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
            if any(math.hypot(cx - p[0], cy - p[1]) <= max(a, b) + fam.keep_clear for p in keep_away):
                continue
            ellipses.append({"centre": [round(cx, 3), round(cy, 3)], "semi_axes": [round(a, 3), round(b, 3)]})
        if len(ellipses) < fam.ellipses:
            break
        doc = copy.deepcopy(base_doc)
        doc["ellipses"] = ellipses
        _resize_ellipse_weights(doc, fam.ellipses)
        name = f"{base_doc.get('name') or base_path.stem}_family{fam.seed}_{k:03d}"
        doc["name"] = name
        try:
            scenario.parse(copy.deepcopy(doc), str(base_path))
        except ScenarioError:
            continue
        return Scene(name, doc, str(base_path))
    raise r.fail("scenes.family", f"could not place {fam.ellipses} ellipses for scene {k} in "
                                  f"{MAX_FAMILY_ATTEMPTS} attempts (region too small or keep_clear too large)")


def _train_tables(doc: dict) -> list[dict]:
    """Each train's tables: the document itself for a one-train file, else its ``[[trains]]``."""
    trains = doc.get("trains")
    return [t for t in trains if isinstance(t, dict)] if isinstance(trains, list) else [doc]


def _resize_ellipse_weights(doc: dict, q: int) -> None:
    """Per-ellipse weight lists ([n+1][2][q]) of every train follow the family's ellipse count."""
    for part in _train_tables(doc):
        control = part.get("control", {})
        for key in ("xi", "xi_star"):
            value = control.get(key)
            if isinstance(value, list):
                control[key] = [[(side[:q] + [side[-1]] * (q - len(side)))[:q] if side else side for side in body]
                                for body in value]


def fingerprint(spec: TuneSpec) -> str:
    """What makes two calls the same study: scenes, search space and objective."""
    blob = json.dumps({"scenes": [s.doc for s in spec.scenes],
                       "params": [[p.name, p.fields, p.kind, p.low, p.high, p.log, p.step, list(p.choices)]
                                  for p in spec.params],
                       "objective": [spec.clearance_mode, spec.min_clearance, spec.time_scale]},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]
