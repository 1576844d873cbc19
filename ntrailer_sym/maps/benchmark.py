"""``ntrailer fields --maps DIR``: every map in DIR with its start/target pairs, each run with
pure LbCS and with the escape strategy, tabulated like the random-scene benchmark (``fields``).

A pair file is any ``*.toml`` in DIR with a ``map`` key (robot files have none)::

    map = "parking.svg"        # beside the pair file
    scale = 1.0                # optional, as --scale
    tolerance = 0.5            # optional, as --tolerance
    bounds = [0, 0, 120, 80]   # optional, as --bounds
    [[pairs]]
    name = "car-across"
    robot = "robot_n0.toml"    # beside the pair file
    start = [8.0, 8.0, 0.0]    # x, y, heading_deg in map coordinates
    target = [80.0, 72.0]
"""

from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from .. import fields, runner
from ..scenario import ScenarioError, display_path, read_toml
from . import importer

MAX_PAIRS = 1000
_TOP = {"map", "scale", "tolerance", "bounds", "pairs", "description"}
_PAIR = {"name", "robot", "start", "target"}


@dataclass(frozen=True)
class MapCase:
    """One start/target pair on one map, everything resolved to paths and numbers."""

    pair_file: str
    map_path: str
    robot_path: str
    name: str
    index: int
    start: tuple[float, float, float]
    target: tuple[float, float]
    scale: float = 1.0
    tolerance: float | None = None
    bounds: tuple[float, float, float, float] | None = None

    @property
    def map_name(self) -> str:
        return Path(self.map_path).stem


def _numbers(value: Any, count: int, where: str, fail) -> tuple[float, ...]:  # noqa: ANN001
    if not isinstance(value, list) or len(value) != count or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value):
        raise fail(where, f"must be a list of {count} finite numbers")
    return tuple(float(v) for v in value)


def read_pair_file(path: Path) -> list[MapCase]:
    doc = read_toml(path)
    shown = display_path(path)

    def fail(where: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{shown}: {where}: {reason}")

    unknown = sorted(set(doc) - _TOP)
    if unknown:
        raise fail(unknown[0], "unknown key")
    if not isinstance(doc.get("map"), str) or not doc["map"]:
        raise fail("map", "must be the map's file name (a string)")
    scale = 1.0
    if "scale" in doc:
        scale = _numbers([doc["scale"]], 1, "scale", fail)[0]
    tolerance = _numbers([doc["tolerance"]], 1, "tolerance", fail)[0] if "tolerance" in doc else None
    bounds = _numbers(doc["bounds"], 4, "bounds", fail) if "bounds" in doc else None
    pairs = doc.get("pairs")
    if not isinstance(pairs, list) or not pairs or not all(isinstance(p, dict) for p in pairs):
        raise fail("pairs", "must be an array of tables [[pairs]] (at least one)")
    if len(pairs) > MAX_PAIRS:
        raise fail("pairs", f"at most {MAX_PAIRS} are supported, got {len(pairs)}")
    cases = []
    for k, pair in enumerate(pairs):
        where = f"pairs[{k}]"
        extra = sorted(set(pair) - _PAIR)
        if extra:
            raise fail(f"{where}.{extra[0]}", "unknown key")
        missing = sorted(_PAIR - set(pair))
        if missing:
            raise fail(f"{where}.{missing[0]}", "missing key")
        if not isinstance(pair["name"], str) or not isinstance(pair["robot"], str):
            raise fail(f"{where}.name", "name and robot must be strings")
        cases.append(MapCase(str(path), str(path.parent / doc["map"]), str(path.parent / pair["robot"]),
                             pair["name"], k, _numbers(pair["start"], 3, f"{where}.start", fail),
                             _numbers(pair["target"], 2, f"{where}.target", fail), scale, tolerance, bounds))
    return cases


def read_cases(folder: Path) -> list[MapCase]:
    if not folder.is_dir():
        raise ScenarioError(f"{display_path(folder)}: --maps: not a folder")
    cases = []
    for path in sorted(folder.glob("*.toml")):
        doc = read_toml(path)
        if "map" in doc:
            cases.extend(read_pair_file(path))
    if not cases:
        raise ScenarioError(f"{display_path(folder)}: --maps: no pair file (a TOML with map = \"...\" and [[pairs]])")
    return cases


def scenario_of(case: MapCase):  # noqa: ANN201
    return importer.build(case.map_path, case.robot_path, case.start, case.target, scale=case.scale,
                          tolerance=case.tolerance, bounds=case.bounds).scenario


def evaluate_case(case: MapCase) -> list[dict]:
    labels = {"scene": f"{case.map_name}/{case.name}", "family": case.map_name, "level": 0.0, "seed": case.index}
    try:
        sc = scenario_of(case)
    except ScenarioError as err:  # a pair the importer refuses: reported as a row, not hidden
        return [{**labels, "n": -1, "strategy": s, "outcome": "invalid-scene", "note": str(err)[:160]}
                for s in ("pure", "escape")]
    return fields.evaluate_scene(sc, {**labels, "n": sc.robot.trailers})


def warm_kernels(cases: list[MapCase]) -> None:
    """Generate and compile each shape once before the workers start (numba's cache serves them)."""
    seen = set()
    for case in cases:
        try:
            sc = scenario_of(case)
        except ScenarioError:
            continue
        if sc.shape in seen:
            continue
        seen.add(sc.shape)
        module = runner.kernels_for(sc, quiet=False)
        runner.run(replace(sc, escape=replace(sc.escape, enabled=False)),
                   options=replace(sc.integration, t_final=sc.integration.dt), module=module)


def run_maps(folder: Path, out: Path, *, workers: int | None = None, progress: bool = True) -> dict:
    """Every pair of every map in ``folder`` both ways; the fields benchmark's files in ``out``."""
    cases = read_cases(folder)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    warm_kernels(cases)
    rows: list[dict] = []
    for k, result in enumerate(fields.parallel_map(evaluate_case, cases, workers or (os.cpu_count() or 1))):
        rows.extend(result)
        if progress:
            print(f"\rfields --maps: {k + 1}/{len(cases)} pairs", end="", flush=True)
    if progress:
        print()
    summary, table = fields.write_tables(out, rows)
    return {"rows": rows, "summary": summary, "table": table, "seconds": time.perf_counter() - started,
            "scenes": len(cases)}
