"""Lockstep batches: many runs of one shape through the module's ``integrate_batch`` at once.

Runs of one single-train static shape and one set of ``IntegrationOptions`` advance together,
one run per lane of BATCH_LANES (``codegen.batch``): the body-obstacle barriers of all lanes are
evaluated by vector instructions, while each run keeps its own step size, guard, halving,
records and outcome.  A lane whose run ends is refilled with the next run.  Every run's
Trajectory equals the one ``integrate`` gives it alone (outcome, steps, times; states to the
last bit), which tests/test_batch.py checks against the one-run path.

Moving-obstacle and several-train shapes have no batched entry point: ``batchable`` says so and
the callers (sweeps, tune, fields) run those one at a time.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

import numpy as np

from . import metrics
from .integrate import (
    METHODS,
    AccurateFrame,
    IntegrationOptions,
    Trajectory,
    barrier_label,
    check_record_bytes,
    checked_inputs,
    first_call,
    loop_trajectory,
    module_variant,
    one_train_inputs,
    uses_accurate,
)
from .variant import Variant

CHUNK_RECORDS = 8192  # record rows per lane before the lane's buffer is emptied into its run's chunks
MIN_BATCH = 3  # fewer runs of one shape than this go one at a time (a batch computes every lane)


def batchable(variant: Variant) -> bool:
    """Does the module of ``variant`` have the lockstep entry point (one train, static obstacles)?"""
    return not (variant.several or variant.timed)


def why_not_batched(variant: Variant) -> str:
    """One line for the user: why runs of this shape go one at a time."""
    kind = "several trains" if variant.several else "moving obstacles"
    return f"{variant.describe()}: {kind} have no batched kernels yet, runs go one at a time"


@dataclass(frozen=True)
class BatchRun:
    """One run of a batch: what ``integrate`` takes besides the module and the options."""

    x0: np.ndarray
    params: np.ndarray
    target: tuple[float, float]
    target_radius: float
    arrive_without_stopping: bool = False


def integrate_batch(module: ModuleType, runs: Sequence[BatchRun], options: IntegrationOptions,
                    train_names: tuple[str, ...] = ()) -> list[Trajectory]:
    """The Trajectory of every run, in order, integrated in lockstep batches (``integrate`` of each).

    Each run's ``wall_time`` is its share of the batches' loop time (by its steps); the compile or
    cache-load time of the batched kernels goes to the first run, as ``integrate`` reports it.
    """
    variant = module_variant(module)
    if not batchable(variant):
        raise ValueError(why_not_batched(variant))
    if not runs:
        return []
    nx, npar, lanes = variant.state_size, module.PARAM_SIZE, int(module.BATCH_LANES)
    check_record_bytes(options, variant)
    accurate = uses_accurate(variant, options)
    entry = "integrate_batch_accurate" if accurate else "integrate_batch"
    kernel = getattr(module, entry)
    tab_a, tab_b = METHODS[options.method].arrays()
    prepared = [_prepare(module, variant, run, options) for run in runs]
    cap = min(options.records_bound, CHUNK_RECORDS)
    xb, pb = np.zeros((nx, lanes)), np.zeros((npar, lanes))
    goals = np.zeros((6, lanes))  # target x, y, radius, v_tol, w_tol, arrive
    counters = np.zeros((lanes, 16))
    counters[:, 13] = -1.0
    rec_t, rec_x, rec_s = np.empty((lanes, cap)), np.empty((lanes, cap, nx)), np.empty((lanes, cap, 6))
    record_dt = options.dt * options.record_every

    def call(t_final: float) -> None:
        kernel(xb.reshape(-1), pb.reshape(-1), tab_a, tab_b, options.dt, t_final, options.dt_min, record_dt,
               options.l_rtol, options.l_atol, goals[0], goals[1], goals[2], goals[3], goals[4], options.stall_time,
               options.max_steps, goals[5], rec_t, rec_x, rec_s, counters)

    def assign(b: int, r: int) -> None:
        z0, p, goal, _ = prepared[r]
        xb[:, b], pb[:, b], goals[:, b] = z0, p, goal
        counters[b] = 0.0
        lane_run[b] = r

    lane_run = [-1] * lanes
    for b in range(lanes):  # idle lanes compute on a copy of the first run (finite, never read)
        assign(b, 0)
        counters[b, 13] = -1.0
    compile_time = first_call(module, entry, variant, lambda: call(0.0))
    counters[:, 13] = -1.0
    pending = iter(range(len(runs)))
    for b in range(lanes):
        r = next(pending, None)
        if r is not None:
            assign(b, r)
        else:
            lane_run[b] = -1
    chunks: list[list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = [[] for _ in runs]
    ends: list[np.ndarray | None] = [None] * len(runs)
    wall = 0.0
    while any(r >= 0 for r in lane_run):
        start = time.perf_counter()
        call(options.t_final)
        wall += time.perf_counter() - start
        for b in range(lanes):
            r, state = lane_run[b], counters[b, 13]
            if r < 0 or state not in (2.0, 3.0):
                continue
            filled = int(counters[b, 2])
            chunks[r].append((rec_t[b, :filled].copy(), rec_x[b, :filled].copy(), rec_s[b, :filled].copy()))
            if state == 3.0:  # buffer full: emptied, the run goes on in this lane
                counters[b, 2] = 0.0
                counters[b, 13] = 1.0
                continue
            ends[r] = counters[b].copy()
            nxt = next(pending, None)
            if nxt is None:
                lane_run[b] = -1
                counters[b, 13] = -1.0
            else:
                assign(b, nxt)
    steps = np.array([e[0] + e[1] for e in ends], dtype=float)
    share = steps / steps.sum() if steps.sum() > 0 else np.full(len(runs), 1.0 / len(runs))
    out = []
    for r, ((_, _, _, frame), end) in enumerate(zip(prepared, ends)):
        pieces = chunks[r]
        rec = tuple(np.concatenate([c[i] for c in pieces]) if pieces else np.empty((0,) + shape)
                    for i, shape in enumerate(((), (nx,), (6,))))
        out.append(loop_trajectory(module, variant, *rec, end, options, frame, float(wall * share[r]),
                                   compile_time if r == 0 else 0.0,
                                   lambda index: barrier_label(module, variant, index, train_names)))
    return out


def _prepare(module: ModuleType, variant: Variant, run: BatchRun, options: IntegrationOptions
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, AccurateFrame | None]:
    """(state in the integrator's coordinates, params, per-lane goal column, accurate frame) of one
    run, checked as ``integrate`` checks them."""
    x0, params = checked_inputs(module, variant, run.x0, run.params)
    z0, (tx, ty, radius), v_tol, w_tol, frame = one_train_inputs(module, variant, x0, params, run.target,
                                                                 run.target_radius, options)
    arrive = 1.0 if run.arrive_without_stopping else 0.0
    return z0, params, np.array([tx, ty, radius, v_tol, w_tol, arrive]), frame


@dataclass(frozen=True)
class PreparedRun:
    """A run integrated ahead in a batch: ``integrate`` with these inputs returns ``trajectory``.

    ``runner.run`` and the escape strategy's first leg take it in place of integrating when their
    call's inputs are exactly these (``matches``), so a batched sweep row is the one-run row."""

    run: BatchRun
    options: IntegrationOptions
    trajectory: Trajectory
    clearances: tuple[float, float] | None = None  # its (clearance_min, clearance_mean), with the batch's

    def known_clearances(self, traj: Trajectory, params: np.ndarray) -> tuple[float, float] | None:
        """``clearances`` when ``traj`` holds exactly this run's records among the same obstacles
        and robot (``params``), else None (the caller computes them)."""
        ours = self.trajectory
        if self.clearances is None or traj.x.shape != ours.x.shape or traj.t.shape != ours.t.shape:
            return None
        same = (np.array_equal(traj.t, ours.t) and np.array_equal(traj.x, ours.x)
                and np.array_equal(np.asarray(params, dtype=np.float64), self.run.params))
        return self.clearances if same else None

    def matches(self, x0: np.ndarray, params: np.ndarray, target: object, target_radius: object,
                options: IntegrationOptions, arrive_without_stopping: bool = False) -> bool:
        r = self.run
        try:
            same_goal = (float(target[0]), float(target[1])) == (float(r.target[0]), float(r.target[1])) \
                and float(target_radius) == float(r.target_radius)  # type: ignore[index, arg-type]
        except (TypeError, IndexError, ValueError):
            return False
        return (same_goal and bool(arrive_without_stopping) == r.arrive_without_stopping and options == self.options
                and np.array_equal(np.asarray(x0, dtype=np.float64), r.x0)
                and np.array_equal(np.asarray(params, dtype=np.float64), r.params))


def batch_key(sc: Any) -> tuple | None:
    """Scenes with equal keys can share a lockstep batch (one train among static obstacles, the same
    shape and integration options); None: this one goes alone."""
    if len(sc.trains) != 1 or not batchable(sc.variant):
        return None
    return (sc.variant, sc.integration)


def prepare_runs(scenarios: Sequence[Any], module_for: Callable[[Any], ModuleType]) -> dict[int, PreparedRun]:
    """The direct runs of the scenes (``scenario.Scenario``; anything else is skipped) that can
    share lockstep batches, integrated in them: index -> PreparedRun, for ``runner.run(...,
    prepared=)``.  ``module_for(scene)``: its kernel module.  A group whose batch fails in any way
    is left out (the one-run path then runs it and reports what fails, as it would)."""
    groups: dict[tuple, list[int]] = {}
    for k, sc in enumerate(scenarios):
        key = batch_key(sc) if hasattr(sc, "variant") and hasattr(sc, "trains") else None
        if key is not None:
            groups.setdefault(key, []).append(k)
    out: dict[int, PreparedRun] = {}
    for (_, options), members in groups.items():
        if len(members) < MIN_BATCH:
            continue
        try:
            module = module_for(scenarios[members[0]])
            runs = [BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius)
                    for sc in (scenarios[k] for k in members)]
            trajectories = integrate_batch(module, runs, options)
        except Exception:  # noqa: BLE001 - the one-run path runs them and reports what fails
            continue
        found = metrics.batch_clearances([(scenarios[k], traj) for k, traj in zip(members, trajectories)])
        out.update({k: PreparedRun(run, options, traj, known) for k, run, traj, known
                    in zip(members, runs, trajectories, found)})
    return out


def warm_up(sc: Any, module: ModuleType) -> None:
    """Compile (or load from numba's cache) the batched kernels of a scene's shape with a two-step
    batch, here: before worker processes are forked, so that none compiles them itself."""
    if batch_key(sc) is None:
        return
    from dataclasses import replace

    options = replace(sc.integration, t_final=2 * sc.integration.dt)
    integrate_batch(module, [BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius)], options)
