"""One trial: a parameter set run on every scene, scored lexicographically.

score = (scenes not reached) + (mean time to target over the reached scenes) / time_scale,
where time_scale is a little more than the longest horizon, so the time term stays in [0, 1):
one more scene reached always beats any saving in time, and among equal counts the shorter
mean time wins (floor(score) is the number of scenes missed).  With no scene reached the time
term is its largest value (every scene as if it took the whole horizon).  A scene counts as
reached if its run converged with every train at its target and, with ``clearance = "constraint"``, its smallest true
clearance (the sweeps' ``min_clearance``: independent geometry over the recorded states,
every train against the obstacles where they are at that time and against the other trains) is
at least ``min_clearance``.  With ``clearance = "maximize"`` the smallest clearance over the
scenes is a second objective (-1 when no run produced a trajectory).
"""

from __future__ import annotations

import copy
import math
import sys
from dataclasses import dataclass
from typing import Any

from .. import batch, kernels, scenario
from ..scenario import ScenarioError
from ._sweep import run_scene, run_scenes, scene_context
from .spec import Scene, TuneSpec

NO_CLEARANCE = -1.0


@dataclass(frozen=True)
class Evaluation:
    rows: tuple[dict, ...]
    reached: int
    scenes: int
    mean_time: float | None
    min_clearance: float | None
    score: float

    def values(self, spec: TuneSpec) -> list[float]:
        if spec.multi_objective:
            return [self.score, self.min_clearance if self.min_clearance is not None else NO_CLEARANCE]
        return [self.score]


def contexts(spec: TuneSpec, scenes: tuple[Scene, ...], generated_dir: str | None) -> list[dict]:
    return [scene_context(s.doc, s.source, clearance=spec.clearance_mode != "ignore", generated_dir=generated_dir)
            for s in scenes]


def reached(spec: TuneSpec, row: dict) -> bool:
    """Converged, every train arrived (several trains: each ``trainK_status``), and enough clearance
    if the objective constrains it (the smallest true clearance, between trains included)."""
    if row.get("outcome") != "converged":
        return False
    if any(row[k] != "arrived" for k in row if k.startswith("train") and k.endswith("_status")):
        return False
    if spec.clearance_mode == "constraint":
        c = row.get("min_clearance")
        return c is not None and c >= spec.min_clearance
    return True


def score(spec: TuneSpec, rows: list[dict]) -> tuple[int, float | None, float]:
    ok = [r for r in rows if reached(spec, r)]
    times = [float(r["time_to_converge"]) for r in ok]
    mean_time = sum(times) / len(times) if times else None
    longest = max(float(s.doc["integration"]["t_final"]) for s in spec.scenes)
    term = (mean_time if mean_time is not None else longest) / spec.time_scale
    return len(ok), mean_time, (len(rows) - len(ok)) + min(term, 1.0 - 1e-12)


def evaluate(spec: TuneSpec, scene_contexts: list[dict], scenes: tuple[Scene, ...],
             assignment: list[tuple[str, Any]], label: str) -> Evaluation:
    """Run every scene with ``assignment`` ((field, value) pairs, e.g. ``spec.assignment(params)``;
    empty for the scenes as they are) in this process, kernels already loaded.  Rows are the
    sweeps' rows with ``run_id`` = '<label>:<scene index>' and a ``scene`` column.  With
    ``spec.batch`` the scenes of one single-train static shape run their direct runs in lockstep
    batches (``sweep.worker.result_rows``: the same rows)."""
    rows = run_scenes(list(scene_contexts), [f"{label}:{i}" for i in range(len(scenes))], assignment,
                      batched=spec.batch)
    for row, scene in zip(rows, scenes):
        row["scene"] = scene.name
    n_ok, mean_time, value = score(spec, rows)
    clearances = [r["min_clearance"] for r in rows if r.get("min_clearance") is not None
                  and math.isfinite(r["min_clearance"])]
    return Evaluation(tuple(rows), n_ok, len(rows), mean_time, min(clearances) if clearances else None, value)


RESULT_ATTR = "ntrailer"  # the trial's user attribute holding its scenes' results


def trial_result(trial: Any) -> dict:
    """What a finished trial recorded: reached, scenes, mean_time, min_clearance, runs."""
    return trial.user_attrs.get(RESULT_ATTR, {})


def prepare_kernels(spec: TuneSpec, contexts: list[dict], scenes: tuple, quiet: bool) -> None:
    """Generate (if missing), import and compile every shape in this process before any
    worker is forked, so each worker starts with its kernels compiled."""
    mdt_choices: list[Any] = [None]
    for p in spec.params:
        if "mdt" in p.fields:
            mdt_choices = list(p.choices)
    seen: set = set()
    for scene, ctx in zip(scenes, contexts):
        for mdt in mdt_choices:
            doc = copy.deepcopy(scene.doc)
            if mdt is not None:
                doc["mdt"] = mdt
            try:
                variant = scenario.parse(doc, scene.source, check=False).variant
            except ScenarioError:
                continue  # the trials report it as error rows
            if variant in seen:
                continue
            seen.add(variant)
            kernels.load(variant, quiet=quiet)
            if spec.batch and not quiet and not batch.batchable(variant):
                print(f"tune: {batch.why_not_batched(variant)}", file=sys.stderr, flush=True)
            dt = float(scene.doc["integration"]["dt"])
            warm = [("integration.t_final", 2 * dt)] + ([("mdt", mdt)] if mdt is not None else [])
            run_scene(ctx, "warm-up", warm)
            if spec.batch:  # before any worker is forked
                try:
                    batch.warm_up(scenario.parse(doc, scene.source, check=False), kernels.load(variant, quiet=True))
                except Exception:  # noqa: BLE001 - the trials report what fails
                    pass
