"""One run inside a worker process: scenario document -> ``runner.run`` -> result row.

Every run goes through ``runner.run`` (so whatever the runner does for ``ntrailer run``
applies to sweeps and tune trials alike).  A process keeps its kernel modules by shape and
the start-check verdict of every distinct start, so a run costs its integration only.

Two levels, for the commands built on the executors:

- ``result_row(doc, source)``: the ``RESULT_COLUMNS`` of one scenario document (any
  failure becomes an ``error`` row with a one-line message); tune trials use it directly.
- ``run_one(run_id, assignment)``: one sweep run, from the process's installed context
  (``install_context(make_context(spec, ...))``, the process pool's initializer).
"""

from __future__ import annotations

import json
import math
import pickle
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .. import batch, clearance, geometry, kernels, runner, scenario, verify
from ..scenario import ScenarioError
from .paths import apply_assignments, parse_path
from .results import PLANNER_COLUMNS, RESULT_COLUMNS, TRAIN_FIELDS

_MESSAGE_LIMIT = 400
_CTX: dict[str, Any] = {}  # per process: the sweep context (base document, options)
_MODULES: dict[tuple, Any] = {}  # per process: kernel modules by shape
_START_CHECKS: dict[str, str | None] = {}  # per process: start-validity verdicts by start-relevant data
_START_KEYS = ("start", "robot", "limits", "workspace", "ellipses", "lines", "moving")
_TRAIN_START_KEYS = ("start", "robot", "limits", "target")  # of each train, with several: their targets too


def make_context(spec: Any, generated: Path | None) -> dict:
    """What a worker needs to run any run of ``spec`` (a ``SweepSpec``): small and picklable."""
    return {"base": pickle.dumps(spec.base_doc, protocol=pickle.HIGHEST_PROTOCOL),
            "source": str(spec.base_path.name), "clearance": spec.clearance,
            "generated_dir": str(generated) if generated else None, "fingerprint": spec.fingerprint(),
            "fields": spec.fields}


def install_context(context: dict) -> None:
    """Make ``context`` this process's sweep context (idempotent; a new sweep clears the caches)."""
    if _CTX.get("fingerprint") != context["fingerprint"]:
        _CTX.clear()
        _CTX.update(context)
        _START_CHECKS.clear()


def module_for(sc: scenario.Scenario) -> Any:
    """The kernel module of ``sc``'s variant (trains, obstacles, mdt, moving or not), loaded once per process."""
    key = sc.variant
    module = _MODULES.get(key)
    if module is None:
        gdir = _CTX.get("generated_dir")
        directory = Path(gdir) if gdir and Path(gdir).is_dir() else None
        module = kernels.load(key, directory=directory, quiet=True)
        _MODULES[key] = module
    return module


def remember_module(key: Any, module: Any) -> None:
    """Keep a module loaded by the parent (forked workers then inherit it compiled)."""
    _MODULES[key] = module


def parse_run(doc: dict, source: str) -> scenario.Scenario:
    """``scenario.parse`` with the start check done once per distinct start in this process
    (several trains: every train's start and target, and the trains apart, as ``ntrailer run``)."""
    trains = doc.get("trains")
    per_train = [{k: t.get(k) for k in _TRAIN_START_KEYS} if isinstance(t, dict) else t
                 for t in (trains if isinstance(trains, list) else [])]
    key = json.dumps([doc.get(k) for k in _START_KEYS] + per_train, sort_keys=True, default=str)
    sc = scenario.parse(doc, source, check=False)
    if key not in _START_CHECKS:
        try:
            if len(sc.trains) > 1:
                scenario.check_scene(sc)
            else:
                scenario.check_start(sc)
            _START_CHECKS[key] = None
        except ScenarioError as err:
            _START_CHECKS[key] = str(err)
    if _START_CHECKS[key] is not None:
        raise ScenarioError(_START_CHECKS[key])
    return sc


def smallest_clearance(sc: scenario.Scenario, X: np.ndarray) -> float:
    """Smallest true clearance of the scenario's protective rectangles over the states X
    (``clearance.min_trajectory_clearance``: equal to ``trajectory_clearance(...).minimum``)."""
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    return clearance.min_trajectory_clearance(X, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace)


def true_clearance(sc: scenario.Scenario, t: np.ndarray, X: np.ndarray) -> float:
    """Smallest true clearance over the records (times t, joint states X) of any scene: every
    train's bodies against every obstacle where it is at t and the walls, and against every other
    train's bodies (``verify``'s independent geometry).  One train among static obstacles takes
    ``smallest_clearance`` (the same number, without the per-record table)."""
    if len(sc.trains) == 1 and not sc.is_moving:
        return smallest_clearance(sc, X)
    offsets = sc.state_offsets()
    parts = [X[:, offsets[a]:offsets[a + 1]] for a in range(len(sc.trains))]
    smallest = np.inf
    rects = []
    for a, xa in enumerate(parts):
        train = sc.train_scenario(a)
        _, worst = verify.obstacle_clearance(sc, train, t, xa)
        smallest = min(smallest, worst[0]) if not np.isnan(worst[0]) else np.nan
        rects.append(verify.body_rectangles(train, xa))
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            pair = verify.rectangle_rectangle_clearance(rects[a][:, :, None], rects[b][:, None, :])
            smallest = min(smallest, float(np.min(pair)))
    return float(smallest)


def warm_up(sc: scenario.Scenario, module: Any, clearance: bool, batched: bool = False) -> None:
    """Compile ``module``'s kernels (and the clearance routines) with a two-step run of ``sc``;
    ``batched``: its batched kernels too (``batch.warm_up``)."""
    from dataclasses import replace

    if batched:
        batch.warm_up(sc, module)
    short = replace(sc, integration=replace(sc.integration, t_final=2 * sc.integration.dt),
                    escape=replace(sc.escape, enabled=False))
    traj = runner.run(short, module=module).trajectory
    if clearance:
        true_clearance(short, traj.t, traj.x)


def one_line(text: str) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= _MESSAGE_LIMIT else text[: _MESSAGE_LIMIT - 3] + "..."


class _NonFinite(ArithmeticError):
    pass


def _simulate(sc: scenario.Scenario, clearance: bool = True,
              prepared: batch.PreparedRun | None = None) -> tuple[dict, float | None]:
    """Integrate one scenario: (runner summary, smallest true clearance or None)."""
    result = runner.run(sc, module=module_for(sc), prepared=prepared)
    traj = result.trajectory
    if not np.all(np.isfinite(traj.x)):
        raise _NonFinite("non-finite state in the recorded trajectory")
    if not clearance:
        return result.summary, None
    # one train among static obstacles: the summary's clearance_min is smallest_clearance of these records
    known = result.summary.extra.get("clearance_min") if len(sc.trains) == 1 and not sc.is_moving else None
    return result.summary, (known if known is not None else true_clearance(sc, traj.t, traj.x))


def _message(s: Any) -> str:
    """The run's failure text (why it left the domain), empty otherwise."""
    return s.get("failure") or ""


def result_row(doc: dict, source: str, *, clearance: bool = True, parsed: Any = None,
               prepared: batch.PreparedRun | None = None) -> dict:
    """``RESULT_COLUMNS`` of the scenario document ``doc`` (consumed), and with several trains
    each train's ``trainK_*`` columns: an ``error`` row with a one-line message if it is invalid
    or its run fails in any way.  With several trains ``final_distance`` is the farthest train's
    and ``path_length`` the trains' total; ``outcome`` is converged only when every train arrived.
    ``parsed``: ``parse_run(doc, source)`` done already (a Scenario, or the exception it raised);
    ``prepared``: the run's direct run from a lockstep batch (``result_rows``)."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {}
    try:
        if isinstance(parsed, BaseException):
            raise parsed
        sc = parsed if parsed is not None else parse_run(doc, source)
        s, smallest = _simulate(sc, clearance, prepared)
        trains = s.get("trains")  # several trains: their outcomes (runner.TrainOutcome.as_dict)
        row.update(outcome=s["outcome"], time_to_converge=s["time_to_converge"],
                   final_distance=max(t["final_distance"] for t in trains) if trains else s["final_distance"],
                   min_barrier=s["min_barrier"], min_clearance=smallest,
                   path_length=sum(t["path_length"] for t in trains) if trains else s["path_length"],
                   steps_accepted=s["steps_accepted"], steps_rejected=s["steps_rejected"], sim_time=s["time"],
                   integrate_time=s["wall_time"], message=_message(s), **{k: s.get(k) for k in PLANNER_COLUMNS})
        for k, outcome in enumerate(trains or ()):
            row.update({f"train{k + 1}_{f}": outcome[f] for f in TRAIN_FIELDS})
        for key in ("time_to_converge", "final_distance", "min_barrier", "min_clearance", "path_length", "sim_time"):
            value = row[key]
            if value is not None and not math.isfinite(value):
                raise _NonFinite(f"non-finite {key} ({value})")
    except Exception as err:  # noqa: BLE001 - every failure becomes an error row
        row = {key: None for key in RESULT_COLUMNS}
        row.update(outcome="error", message=one_line(
            str(err) if isinstance(err, (ScenarioError, _NonFinite)) else f"{type(err).__name__}: {err}"))
    ahead = prepared.trajectory.wall_time if prepared is not None else 0.0  # its part of the batch's loop
    row["wall_time"] = time.perf_counter() - t0 + ahead
    return row


def result_rows(docs: Sequence[tuple[dict, str]], *, clearance: bool = True, batched: bool = True) -> list[dict]:
    """``result_row`` of every (document, source), in order; with ``batched`` the direct runs of
    those that share a single-train static shape and options are integrated first in lockstep
    batches (``batch``), so each row is the one-run row, from less CPU time."""
    parsed: list[Any] = []
    for doc, source in docs:
        try:
            parsed.append(parse_run(doc, source))
        except Exception as err:  # noqa: BLE001 - result_row turns it into the run's error row
            parsed.append(err)
    prepared = batch.prepare_runs(parsed, module_for) if batched else {}
    return [result_row(doc, source, clearance=clearance, parsed=sc, prepared=prepared.get(k))
            for k, ((doc, source), sc) in enumerate(zip(docs, parsed))]


def run_one(run_id: str, assignment: Sequence[tuple[str, Any]]) -> dict:
    """One sweep run in this process (context installed): its full result row."""
    t0 = time.perf_counter()
    row: dict[str, Any] = {"run_id": run_id, **dict(assignment)}
    try:
        doc = pickle.loads(_CTX["base"])
        apply_assignments(doc, [(parse_path(f), v) for f, v in assignment])
    except Exception as err:  # noqa: BLE001
        row.update({key: None for key in RESULT_COLUMNS})
        row.update(outcome="error", message=one_line(str(err) if isinstance(err, ScenarioError)
                                                     else f"{type(err).__name__}: {err}"))
    else:
        row.update(result_row(doc, _CTX["source"], clearance=_CTX.get("clearance", True)))
    row["wall_time"] = time.perf_counter() - t0
    return row


def run_task(run: Any) -> dict:
    """Executor task function of a sweep: ``run`` is a ``spec.Run``."""
    return run_one(run.run_id, run.assignment)


def run_batch_task(runs: Sequence[Any]) -> list[dict]:
    """Executor task function of a batched sweep: the rows of several ``spec.Run``, their direct
    runs in lockstep batches (``result_rows``); each row's ``wall_time`` is its own run's part."""
    heads: list[dict] = []
    docs: list[tuple[dict, str]] = []
    bad: dict[int, dict] = {}
    for k, run in enumerate(runs):
        head: dict[str, Any] = {"run_id": run.run_id, **dict(run.assignment)}
        try:
            doc = pickle.loads(_CTX["base"])
            apply_assignments(doc, [(parse_path(f), v) for f, v in run.assignment])
        except Exception as err:  # noqa: BLE001
            bad[k] = error_row(head, str(err) if isinstance(err, ScenarioError) else f"{type(err).__name__}: {err}")
            doc = None
        heads.append(head)
        if doc is not None:
            docs.append((doc, _CTX["source"]))
    rows = iter(result_rows(docs, clearance=_CTX.get("clearance", True), batched=True))
    return [bad[k] if k in bad else {**head, **next(rows)} for k, head in enumerate(heads)]


def error_row(keys: dict, message: str) -> dict:
    """A result row for a run that produced none (its worker died, its result was lost)."""
    row: dict[str, Any] = dict(keys)
    row.update({k: None for k in RESULT_COLUMNS})
    row.update(outcome="error", message=one_line(message), wall_time=0.0)
    return row
