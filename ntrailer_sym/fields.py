"""Random scenes and the escape benchmark (``ntrailer fields``).

Seeded generators of random scenes, each family with a fixed shape (q ellipses, m
segments) so that a handful of kernel modules serve every scene (one per family and n):

* ``ellipses`` (q=8, m=0): ellipse fields; the level sets the covered area fraction;
* ``walls`` (q=0, m=8): four walls across the workspace, each with one gap;
* ``maze`` (q=0, m=8): random axis-parallel wall pieces;
* ``narrow`` (q=0, m=8): two walls with a corridor each (some too narrow for the train);
* ``bay`` (q=0, m=8): the target inside a three-sided bay, with five wall pieces around;
* ``s1-random`` (the Scenario 1 shape, n=4 only): Scenario 1 with its eight ellipses at
  random places in [-45, 45]^2 (sizes, square and parameters unchanged);
* ``crossing`` (q=1 moving, m=0): one ellipse crossing the straight route at ``level * v_max``;
* ``passing`` (two 4-trailer trains, q=0, m=2): swap.toml's trains through a ``level``-wide gap
  (``encounters``).

Every scene is a scenario document run through the ordinary loader (so the start pose is
checked by the independent geometry), then run twice: pure LbCS (``[escape] enabled =
false``) and the escape strategy (which says itself where it is not used:
the summary's ``escape.stages``). Collisions are counted with ``clearance.min_trajectory_clearance``
(one train, static obstacles) or ``verify.verify``'s clearance (obstacles where they are at each
record, other trains), independent of the barrier functions; with several trains a scene is
reached only when every train arrived.
"""

from __future__ import annotations

import copy
import csv
import math
import os
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from . import batch, clearance, encounters, geometry, runner, verify
from .kernels import PROJECT_ROOT
from .scenario import Scenario, parse, read_toml

STATIC_FAMILIES = ("ellipses", "walls", "maze", "narrow", "bay", "s1-random")  # one train, static obstacles
FAMILIES = (*STATIC_FAMILIES, "crossing", "passing")  # the default run is STATIC_FAMILIES (make fields' cost)
SHAPES = {"ellipses": (8, 0), "walls": (0, 8), "maze": (0, 8), "narrow": (0, 8), "bay": (0, 8), "crossing": (1, 0),
          "passing": (0, 2)}
FIXED_TRAILERS = {"s1-random": 4, "passing": 4}  # families of one train shape (Scenario 1's, swap.toml's)
TRAILERS = (1, 4, 8, 12)
LEVELS = {"ellipses": (0.04, 0.08, 0.12, 0.16), "walls": (14.0, 11.0, 8.0), "maze": (20.0, 28.0),
          "narrow": (8.0, 6.0, 3.0), "bay": (12.0, 10.0), "s1-random": (0.0,), "crossing": (0.25, 0.5, 1.0),
          "passing": (30.0, 24.0)}
LEVEL_MEANING = {"ellipses": "ellipse area / region area", "walls": "gap width", "maze": "largest piece length",
                 "narrow": "corridor width (3.0: narrower than the train)", "bay": "bay width",
                 "s1-random": "-", "crossing": "ellipse speed / v_max", "passing": "gap width"}
ETA = (100.0, 60.0)  # workspace of the generated families: the 53-unit 12-trailer train fits at the start
REGION = (-25.0, 75.0, -55.0, 55.0)  # obstacles go here (x0, x1, y0, y1)
START_X, TARGET_X = -40.0, 85.0


@dataclass(frozen=True)
class SceneSpec:
    family: str
    n: int
    level: float
    seed: int

    @property
    def label(self) -> str:
        return f"{self.family}-n{self.n}-{self.level:g}-s{self.seed}"


# ----------------------------------------------------------------------------- documents
def _base(n: int, start: tuple[float, float], target: tuple[float, float]) -> dict:
    """Scenario 1's robot and limits and Table 1's weights (varsigma 0.01, as in Scenarios 2 and 3)
    for n trailers; delta1 by Scenario 1's rule (|x0 - tau| / v_max rounded up to a multiple of 10)."""
    v_max = 5.0
    delta1 = 10.0 * math.ceil(math.hypot(target[0] - start[0], target[1] - start[1]) / v_max / 10.0)
    return {
        "mdt": "exact",
        "robot": {"trailers": n, "tractor_length": 5.0, "trailer_lengths": 4.0, "width": 3.0,
                  "clearance_length": 0.3, "clearance_width": 0.2},
        "start": {"position": list(start), "angles_deg": [0.0] * (n + 1)},
        "target": {"position": list(target), "radius": 1.0},
        "limits": {"v_max": v_max, "phi_max_deg": 70.0, "theta_max_deg": 80.0},
        "workspace": {"eta1": ETA[0], "eta2": ETA[1]},
        "control": {"alpha": 0.01, "xi": 0.01, "xi_star": 0.01, "varsigma": 0.01, "varsigma_star": 0.01,
                    "chi": 0.1, "chi_star": 0.1},
        "convergence": {"delta1": delta1, "delta2": 10.0},
        "integration": {"dt": 0.01, "t_final": 600.0, "record_every": 1},
        "ellipses": [], "lines": [],
    }


def _seg(a: tuple[float, float], b: tuple[float, float]) -> dict:
    return {"from": [round(a[0], 2), round(a[1], 2)], "to": [round(b[0], 2), round(b[1], 2)]}


def _keep_out(start: tuple[float, float], target: tuple[float, float]) -> Callable[[float, float, float], bool]:
    """Does a disc (x, y, radius) stay clear of the start train (x < -28 near start y) and the target?"""
    def ok(x: float, y: float, r: float) -> bool:
        if x - r < -28.0 and abs(y - start[1]) < r + 8.0:
            return False
        return math.hypot(x - target[0], y - target[1]) > r + 8.0
    return ok


def _ellipse_field(rng: np.random.Generator, level: float, doc: dict) -> None:
    x0, x1, y0, y1 = REGION
    area = level * (x1 - x0) * (y1 - y0) / 8.0  # per ellipse
    ok = _keep_out(tuple(doc["start"]["position"]), tuple(doc["target"]["position"]))
    out = []
    while len(out) < 8:
        ratio = rng.uniform(0.4, 1.0)
        a = math.sqrt(area / (math.pi * ratio))
        b = a * ratio
        if rng.random() < 0.5:
            a, b = b, a
        cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if ok(cx, cy, max(a, b)):
            out.append({"centre": [round(cx, 2), round(cy, 2)], "semi_axes": [round(a, 2), round(b, 2)]})
    doc["ellipses"] = out


def _walls(rng: np.random.Generator, gap: float, doc: dict) -> None:
    eta2 = ETA[1]
    lines = []
    for x in np.linspace(-10.0, 60.0, 4):
        yc = rng.uniform(-eta2 + gap, eta2 - gap)
        lines += [_seg((x, -eta2 + 0.5), (x, yc - gap / 2)), _seg((x, yc + gap / 2), (x, eta2 - 0.5))]
    doc["lines"] = lines


def _maze(rng: np.random.Generator, longest: float, doc: dict) -> None:
    x0, x1, y0, y1 = REGION
    ok = _keep_out(tuple(doc["start"]["position"]), tuple(doc["target"]["position"]))
    lines = []
    while len(lines) < 8:
        length = rng.uniform(0.5 * longest, longest)
        cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        if not ok(cx, cy, length / 2):
            continue
        if rng.random() < 0.5:
            lines.append(_seg((cx - length / 2, cy), (cx + length / 2, cy)))
        else:
            lines.append(_seg((cx, max(cy - length / 2, -ETA[1] + 0.5)), (cx, min(cy + length / 2, ETA[1] - 0.5))))
    doc["lines"] = lines


def _narrow(rng: np.random.Generator, width: float, doc: dict) -> None:
    """Two walls across the workspace, each pierced by a straight corridor of ``width``."""
    eta2 = ETA[1]
    lines = []
    for x in (5.0, 45.0):
        yc = rng.uniform(-eta2 + 15.0, eta2 - 15.0)
        depth = rng.uniform(6.0, 14.0)
        lo, hi = yc - width / 2, yc + width / 2
        lines += [_seg((x, -eta2 + 0.5), (x, lo)), _seg((x, hi), (x, eta2 - 0.5)),
                  _seg((x, lo), (x + depth, lo)), _seg((x, hi), (x + depth, hi))]
    doc["lines"] = lines


def _bay(rng: np.random.Generator, width: float, doc: dict) -> None:
    """The target 4 units inside a bay (three sides, opening towards the start), five pieces around."""
    tx, ty = doc["target"]["position"]
    depth = rng.uniform(10.0, 14.0)
    heading = math.radians(rng.uniform(-60.0, 60.0))  # the bay opens towards -u
    u = np.array([math.cos(heading), math.sin(heading)])
    nrm = np.array([-u[1], u[0]])
    back = np.array([tx, ty]) + 4.0 * u
    mouth = back - depth * u
    corners = [mouth + nrm * width / 2, back + nrm * width / 2, back - nrm * width / 2, mouth - nrm * width / 2]
    lines = [_seg(tuple(corners[k]), tuple(corners[k + 1])) for k in range(3)]
    x0, x1, y0, y1 = REGION
    while len(lines) < 8:
        length = rng.uniform(10.0, 25.0)
        cx, cy = rng.uniform(x0, x1 - 20.0), rng.uniform(y0, y1)
        if math.hypot(cx - tx, cy - ty) < length / 2 + depth + 10.0 or (cx - length / 2 < -28.0):
            continue
        ang = rng.uniform(0.0, math.pi)
        d = np.array([math.cos(ang), math.sin(ang)]) * length / 2
        lines.append(_seg((cx - d[0], cy - d[1]), (cx + d[0], cy + d[1])))
    doc["lines"] = lines


def _scenario1_random(seed: int) -> dict:
    """Scenario 1 with its ellipses at uniform random centres in [-45, 45]^2 (sizes unchanged);
    a centre is drawn again while the start pose is not admissible or the ellipse comes
    within 3 units of the target."""
    doc = copy.deepcopy(read_toml(PROJECT_ROOT / "scenarios" / "scenario1.toml"))
    rng = np.random.default_rng(seed)
    tx, ty = doc["target"]["position"]
    for k, e in enumerate(doc["ellipses"]):
        while True:
            c = [round(float(v), 2) for v in rng.uniform(-45.0, 45.0, 2)]
            a = max(e["semi_axes"])
            if math.hypot(c[0] - tx, c[1] - ty) < a + 3.0:
                continue
            e["centre"] = c
            trial = copy.deepcopy(doc)
            trial["ellipses"] = doc["ellipses"][: k + 1]
            trial["control"] = {**doc["control"], "xi": 0.01, "xi_star": 0.01}
            try:
                parse(trial, "s1-random")
            except ValueError:
                continue
            break
    doc["name"] = f"s1-random-{seed}"
    return doc


GENERATORS = {"ellipses": _ellipse_field, "walls": _walls, "maze": _maze, "narrow": _narrow, "bay": _bay}


def scene_document(spec: SceneSpec) -> dict:
    """The scenario document of one scene (deterministic in the spec)."""
    if spec.family in FIXED_TRAILERS and spec.n != FIXED_TRAILERS[spec.family]:
        raise ValueError(f"{spec.family} has {FIXED_TRAILERS[spec.family]}-trailer trains only")
    if spec.family == "s1-random":
        return _scenario1_random(spec.seed)
    rng = np.random.default_rng([spec.seed, FAMILIES.index(spec.family), spec.n, int(spec.level * 1000)])
    if spec.family == "passing":
        return encounters.passing(rng, spec.level, spec.label)
    if spec.family not in GENERATORS and spec.family != "crossing":
        raise ValueError(f"unknown family {spec.family!r}; one of {', '.join(FAMILIES)}")
    start = (START_X, round(float(rng.uniform(-30.0, 30.0)), 2))
    target = (TARGET_X, round(float(rng.uniform(-30.0, 30.0)), 2))
    doc = _base(spec.n, start, target)
    if spec.family == "crossing":
        return encounters.crossing_document(doc, rng, spec.level, spec.label)
    GENERATORS[spec.family](rng, spec.level, doc)
    doc["name"] = spec.label
    return doc


def scene(spec: SceneSpec) -> Scenario:
    return parse(scene_document(spec), f"fields:{spec.label}")


def occupied_fraction(sc: Scenario) -> float | None:
    """Share of the workspace within the bodies' half width of an obstacle (shapely areas):
    the density axis that fits every family of one train among static obstacles (None otherwise:
    obstacles that move have no one area, several trains no one half width)."""
    if len(sc.trains) > 1 or sc.is_moving:
        return None
    import shapely
    from shapely.geometry import box

    from . import route

    polys = route.obstacle_polygons(sc, sc.robot.half_width, outer=False)
    eta1, eta2 = sc.workspace
    ws = box(-eta1, -eta2, eta1, eta2)
    return float(shapely.union_all(polys).intersection(ws).area / ws.area) if polys else 0.0


# ----------------------------------------------------------------------------- evaluation
PLANNER_ROW_FIELDS = ("curvature_max", "curvature_mean", "clearance_mean", "cusps", "hitch_angle_max_deg",
                      "simulation_time")  # the rest of metrics.METRIC_KEYS is in the rows already (docs/maps.md)
ROW_FIELDS = ("scene", "family", "n", "level", "seed", "density", "strategy", "outcome", "reached", "collision",
              "min_clearance", "time_to_target", "path_length", "compute_time", "planning_time", "first_planning_time",
              "legs", "replans", "rollouts", "path_expansions", "tree_legs", *PLANNER_ROW_FIELDS, "note")


def evaluate(spec: SceneSpec) -> list[dict]:
    """Pure LbCS and the escape strategy on one scene: two rows."""
    return evaluate_many([spec], batched=False)


def evaluate_many(spec_list: list[SceneSpec], batched: bool = True) -> list[dict]:
    """Two rows per scene, in order; with ``batched`` the direct runs (pure LbCS's run, which is
    also the escape strategy's first leg) of the scenes of one single-train static shape advance
    in lockstep batches first (``batch.prepare_runs``): the same rows, from less CPU time."""
    scenes: list[Scenario | ValueError] = []
    for spec in spec_list:
        try:
            scenes.append(scene(spec))
        except ValueError as err:  # a generator that cannot place a valid start (ScenarioError): reported
            scenes.append(err)
    prepared = batch.prepare_runs(scenes, lambda sc: runner.kernels_for(sc, quiet=True)) if batched else {}
    rows: list[dict] = []
    for k, (spec, sc) in enumerate(zip(spec_list, scenes)):
        labels = {"scene": spec.label, "family": spec.family, "n": spec.n, "level": spec.level, "seed": spec.seed}
        if isinstance(sc, ValueError):
            rows += [{**labels, "strategy": s, "outcome": "invalid-scene", "note": str(sc)} for s in ("pure", "escape")]
        else:
            rows += evaluate_scene(sc, labels, prepared.get(k))
    return rows


def evaluate_batched(spec_list: list[SceneSpec]) -> list[dict]:
    """``evaluate_many`` with batches (a picklable task function)."""
    return evaluate_many(spec_list, batched=True)


def evaluate_scene(sc: Scenario, labels: dict, prepared: batch.PreparedRun | None = None) -> list[dict]:
    """Pure LbCS and the escape strategy on a valid scenario: two rows starting with ``labels``
    (scene, family, n, level, seed), shared with ``ntrailer fields --maps``.  ``prepared``: the
    direct run from a lockstep batch (its share of the batch's time counts in compute_time)."""
    module = runner.kernels_for(sc, quiet=True)
    density = occupied_fraction(sc)
    density = round(density, 4) if density is not None else None
    rows = []
    for strategy, enabled in (("pure", False), ("escape", True)):
        case = replace(sc, escape=replace(sc.escape, enabled=enabled))
        started = time.perf_counter() - (prepared.trajectory.wall_time if prepared is not None else 0.0)
        try:
            result = runner.run(case, module=module, prepared=prepared)
        except Exception as err:  # noqa: BLE001 - a failing run is a row, not a lost benchmark
            rows.append({**labels, "density": density, "strategy": strategy, "outcome": "error",
                         "reached": False, "note": f"{type(err).__name__}: {err}"[:120]})
            continue
        compute = time.perf_counter() - started
        s = result.summary
        clear = true_clearance(case, result, module)
        esc = s.get("escape") or {}
        search = esc.get("search") or {}
        unused = esc.get("note", "") if not esc.get("used", True) else ""
        note = esc.get("no_route", "") or s["failure"][:80] or unused
        rows.append({
            **labels, "density": density, "strategy": strategy, "outcome": s["outcome"],
            "reached": s["outcome"] == "converged" and all(t.status == "arrived" for t in s.trains),
            "collision": bool(not clear > 0.0),
            "min_clearance": round(float(clear), 4), "time_to_target": s["time_to_converge"],
            "path_length": round(sum(t.path_length for t in s.trains), 2), "compute_time": round(compute, 4),
            "planning_time": round(esc.get("planning_time", 0.0), 5),
            "first_planning_time": round(esc.get("first_planning_time", 0.0), 5), "legs": esc.get("legs", 1),
            "replans": esc.get("replans", 0), "rollouts": search.get("rollouts", 0),
            "path_expansions": (search.get("path") or {}).get("expansions", 0),
            "tree_legs": (search.get("tree") or {}).get("legs", 0),
            "note": note, **{k: s.get(k) for k in PLANNER_ROW_FIELDS},
        })
    return rows


def true_clearance(sc: Scenario, result: runner.RunResult, module: object) -> float:
    """Smallest true clearance of the run: ``clearance.min_trajectory_clearance`` for one train among
    static obstacles, else ``verify.verify``'s (obstacles where they are at each record, and the
    other trains' bodies)."""
    if len(sc.trains) == 1 and not sc.is_moving:
        rb = sc.robot
        robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
        return float(clearance.min_trajectory_clearance(result.trajectory.x, robot, sc.ellipse_array(),
                                                       sc.line_array(), *sc.workspace))
    return float(verify.verify(sc, result.trajectory, result.summary, module)["min_clearance"])


def parallel_map(fn: Callable, items: Iterable, workers: int) -> Iterable:
    """The benchmark's executor (one place to swap in the sweep package's executors):
    results in completion order."""
    items = list(items)
    if workers <= 1:
        for item in items:
            yield fn(item)
        return
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = [pool.submit(fn, item) for item in items]
        for fut in as_completed(futures):
            yield fut.result()


def specs(families: Iterable[str], trailers: Iterable[int], seeds: Iterable[int],
          levels: dict[str, tuple[float, ...]] | None = None) -> list[SceneSpec]:
    levels = levels or LEVELS
    out = []
    for fam in families:
        for n in ((FIXED_TRAILERS[fam],) if fam in FIXED_TRAILERS else trailers):
            for level in levels[fam]:
                out.extend(SceneSpec(fam, n, level, seed) for seed in seeds)
    return out


def warm_kernels(spec_list: list[SceneSpec], batched: bool = False) -> None:
    """Generate and compile each shape once, in this process, before the workers start
    (numba's cache then serves every worker); with ``batched``, a shape that has no batched
    kernels is named on stderr (its runs go one at a time)."""
    seen = set()
    for spec in spec_list:
        key = (spec.family if spec.family == "s1-random" else SHAPES[spec.family], spec.n)
        if key in seen:
            continue
        seen.add(key)
        try:
            sc = scene(spec)
        except ValueError:  # ScenarioError included
            continue
        module = runner.kernels_for(sc, quiet=False)
        if batched and batch.batch_key(sc) is None:
            print(f"fields: {batch.why_not_batched(sc.variant)}", file=sys.stderr)
        if batched:
            batch.warm_up(sc, module)
        runner.run(replace(sc, escape=replace(sc.escape, enabled=False)),
                   options=replace(sc.integration, t_final=sc.integration.dt), module=module)


# ----------------------------------------------------------------------------- tables
def _median(values: list[float]) -> float | None:
    return float(np.median(values)) if values else None


def aggregate(rows: list[dict]) -> list[dict]:
    """One line per (family, n, strategy) and an 'all' line per strategy."""
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        for key in ((r["family"], r["n"], r["strategy"]), ("all", "-", r["strategy"])):
            groups.setdefault(key, []).append(r)
    pure = {r["scene"]: r for r in rows if r["strategy"] == "pure"}
    out = []
    for (fam, n, strategy), members in sorted(groups.items(), key=lambda kv: (kv[0][0] == "all", str(kv[0]))):
        valid = [m for m in members if m["outcome"] != "invalid-scene"]
        feasible = [m for m in valid if m["outcome"] != "no-route"]
        ratios = []
        for m in valid:
            p = pure.get(m["scene"])
            if strategy == "escape" and p and p["reached"] and m["reached"]:
                ratios.append(m["time_to_target"] / p["time_to_target"])
        outcomes = [m["outcome"] for m in valid]
        count = outcomes.count
        out.append({
            "family": fam, "n": n, "strategy": strategy, "scenes": len(valid),
            "reached": sum(1 for m in valid if m["reached"]), "stalled": count("stalled"),
            "left_domain": count("left-domain"), "timeout": count("timeout"), "no_route": count("no-route"),
            "errors": count("error"),
            "collisions": sum(1 for m in valid if m.get("collision")),
            "success_rate_feasible": (sum(1 for m in feasible if m["reached"]) / len(feasible)) if feasible else None,
            "median_time_to_target": _median([m["time_to_target"] for m in valid if m["reached"]]),
            "time_ratio_median": _median(ratios), "time_ratio_max": max(ratios) if ratios else None,
            "median_path_length": _median([m["path_length"] for m in valid if m["reached"]]),
            "median_compute_time": _median([m["compute_time"] for m in valid]),
            "max_compute_time": max((m["compute_time"] for m in valid), default=None),
            "searched": (sum(1 for m in valid if m.get("rollouts") or m.get("path_expansions") or m.get("tree_legs"))
                         if strategy == "escape" else None),
            "median_first_plan_ms": _median([1e3 * m["first_planning_time"] for m in valid])
            if strategy == "escape" else None,
            "max_first_plan_ms": max((1e3 * m["first_planning_time"] for m in valid), default=None)
            if strategy == "escape" else None,
            "median_planning_ms": _median([1e3 * m["planning_time"] for m in valid]) if strategy == "escape" else None,
            **planner_medians(valid),
        })
    return out


def planner_medians(members: list[dict]) -> dict:
    """The planners' numbers of a group (docs/maps.md): medians over the runs that reached the
    target (curvature, clearance, cusps), the largest hitch angle over every run, the median
    simulation time over every run."""
    def values(key: str, rows: list[dict]) -> list:
        return [m[key] for m in rows if m.get(key) is not None]

    reached = [m for m in members if m.get("reached")]
    out = {f"median_{k}": _median(values(k, reached)) for k in ("curvature_max", "curvature_mean",
                                                                 "clearance_mean", "cusps")}
    hitch = values("hitch_angle_max_deg", members)
    out["max_hitch_angle_deg"] = max(hitch) if hitch else None
    out["median_simulation_time"] = _median(values("simulation_time", members))
    return out


def _cell(value: object, spec: str = "") -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return format(value, spec or ".3g")
    return str(value)


TABLE_COLUMNS = (("family", ""), ("n", ""), ("strategy", ""), ("scenes", ""), ("reached", ""), ("stalled", ""),
                 ("left_domain", ""), ("timeout", ""), ("no_route", ""), ("errors", ""), ("collisions", ""),
                 ("success_rate_feasible", ".1%"), ("median_time_to_target", ".1f"), ("time_ratio_median", ".3f"),
                 ("time_ratio_max", ".3f"), ("median_path_length", ".1f"), ("median_compute_time", ".2f"),
                 ("max_compute_time", ".2f"), ("searched", ""), ("median_first_plan_ms", ".1f"),
                 ("max_first_plan_ms", ".1f"), ("median_planning_ms", ".1f"), ("median_curvature_max", ".3f"),
                 ("median_curvature_mean", ".3f"), ("median_clearance_mean", ".2f"), ("median_cusps", ".0f"),
                 ("max_hitch_angle_deg", ".1f"), ("median_simulation_time", ".2f"))


def markdown(summary: list[dict]) -> str:
    head = [c for c, _ in TABLE_COLUMNS]
    lines = ["| " + " | ".join(h.replace("_", " ") for h in head) + " |", "|" + "---|" * len(head)]
    for row in summary:
        lines.append("| " + " | ".join(_cell(row[c], f) for c, f in TABLE_COLUMNS) + " |")
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict], fields: Iterable[str]) -> None:
    fields = list(fields)
    tmp = path.with_suffix(".tmp")
    with tmp.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    tmp.replace(path)


def density_figure(rows: list[dict], path: Path) -> Path:
    """Success rate against the occupied fraction (binned), one line per strategy."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 4.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    valid = [r for r in rows if r["outcome"] not in ("invalid-scene", "no-route") and r.get("density") is not None]
    if valid:
        dens = np.array([r["density"] for r in valid])
        edges = np.unique(np.quantile(dens, np.linspace(0, 1, 7)))
        for strategy, colour in (("pure", "tab:blue"), ("escape", "tab:red")):
            xs, ys, ns = [], [], []
            for lo, hi in zip(edges[:-1], edges[1:]):
                sel = [r for r in valid if r["strategy"] == strategy and lo <= r["density"] <= hi]
                if sel:
                    xs.append(0.5 * (lo + hi))
                    ys.append(sum(r["reached"] for r in sel) / len(sel))
                    ns.append(len(sel))
            ax.plot(xs, ys, marker="o", color=colour, label=f"{'pure LbCS' if strategy == 'pure' else 'escape'}")
    ax.set_xlabel("occupied fraction (workspace within the half width of an obstacle)")
    ax.set_ylabel("share of scenes reaching the target")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:  # no density for moving obstacles or several trains
        ax.legend()
    ax.set_title("ntrailer fields: success rate against obstacle density (scenes with a route)", fontsize=10)
    fig.savefig(path, dpi=110)
    return path


BATCH_SCENES = 32  # scenes per task with batches (consecutive scenes: one family and n, mostly one shape)


def run_benchmark(out: Path, *, families: Iterable[str] = STATIC_FAMILIES, trailers: Iterable[int] = TRAILERS,
                  seeds: Iterable[int] = range(3), workers: int | None = None, progress: bool = True,
                  batched: bool = True) -> dict:
    """Run every scene both ways; write rows.csv, summary.csv, summary.md, success_vs_density.png.
    ``batched``: scenes of one single-train static shape run their direct runs in lockstep
    batches (the same rows); False: one run at a time."""
    out.mkdir(parents=True, exist_ok=True)
    spec_list = specs(families, trailers, seeds)
    workers = workers or (os.cpu_count() or 1)
    started = time.perf_counter()
    warm_kernels(spec_list, batched)
    rows: list[dict] = []
    if batched:
        size = max(1, min(BATCH_SCENES, -(-len(spec_list) // workers)))
        tasks: list = [spec_list[i:i + size] for i in range(0, len(spec_list), size)]
        fn: Callable = evaluate_batched
    else:
        tasks, fn = spec_list, evaluate
    done = 0
    for result in parallel_map(fn, tasks, workers):
        rows.extend(result)
        done += len(result) // 2
        if progress:
            print(f"\rfields: {done}/{len(spec_list)} scenes", end="", flush=True)
    if progress:
        print()
    summary, table = write_tables(out, rows)
    return {"rows": rows, "summary": summary, "table": table, "seconds": time.perf_counter() - started,
            "scenes": len(spec_list)}


def write_tables(out: Path, rows: list[dict]) -> tuple[list[dict], str]:
    """rows.csv, summary.csv, summary.md and success_vs_density.png of finished rows (sorted here)."""
    rows.sort(key=lambda r: (r["family"], r["n"], r["level"], r["seed"], r["strategy"]))
    summary = aggregate(rows)
    write_csv(out / "rows.csv", rows, ROW_FIELDS)
    write_csv(out / "summary.csv", summary, [c for c, _ in TABLE_COLUMNS])
    table = markdown(summary)
    (out / "summary.md").write_text(table + "\n")
    density_figure(rows, out / "success_vs_density.png")
    return summary, table
