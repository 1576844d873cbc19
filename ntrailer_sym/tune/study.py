"""Running a tune study on Optuna: the study, resume, local workers, progress.

The study lives in an Optuna storage (``storage``: ``sqlite:///DIR/study.db`` unless
``--storage`` names another URL), which is the only record: the trials table, the best
scenario and the figures are derived from it at the end of every call.  ``--trials N`` is
the number of finished trials the study should hold; running the command again continues a
study that has fewer (and does nothing more for one that has N).

Every worker (a forked process, or this one for ``--workers 1``) loops: under the study's
lock, reclaim dead trials, count, and take the next trial with Optuna's own ``study.ask()``
(a WAITING trial first: an enqueued point, the retry of a dead trial) and its parameters;
outside the lock, evaluate, then write the result and tell the final state.  A trial in
flight is RUNNING in the storage (and sends Optuna heartbeats on an RDB storage); one whose
process died is failed and re-enqueued with the same parameters (Optuna's retry callback):
at once if the process ran on this machine (its pid is recorded), else when its heartbeat is
older than ``GRACE_PERIOD``.  So a kill -9 loses only the trials in flight, and those are run
again on resume.  Several ``ntrailer tune`` processes may share one study through one
storage URL; they share its lock (``storage.study_lock``: a file next to an SQLite or
journal file, a PostgreSQL advisory lock across machines), so together they stop at exactly
N; on another server each machine checks the count before every trial, so the study can end
up to one trial per process above N.  The per-trial cost of each storage:
BENCHMARKS.md, section 6; which storage to use when: docs/distributed.md.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

from .. import kernels
from .evaluate import RESULT_ATTR, evaluate, prepare_kernels, trial_result  # noqa: F401 - RESULT_ATTR for the tests
from .evaluate import contexts as scene_contexts
from .spec import Param, TuneError, TuneSpec, fingerprint, load_spec
from .storage import (  # noqa: F401 - re-exported for the tests and the benchmark
    GRACE_PERIOD,
    HEARTBEAT_INTERVAL,
    HOST,
    STUDY_DB,
    counts,
    default_storage,
    has_heartbeat,
    journal_file,
    open_storage,
    quiet_optuna,
    reclaim_dead_trials,
    record_heartbeat,
    release_connections,
    sqlite_file,
    state_counts,
    study_lock,
)

DEFAULT_TRIALS = 50
MAX_ROUNDS = 4  # rounds of workers when workers die (a parameter set that crashes every time)
NSGA2_POPULATION = 20
RECLAIM_INTERVAL = 2.0  # s: a worker looks for dead trials at most this often (and before it stops)


# ============================================================================ study
def make_sampler(spec: TuneSpec, seed: int):  # noqa: ANN201
    optuna = quiet_optuna()
    if spec.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=NSGA2_POPULATION)
    return optuna.samplers.RandomSampler(seed=seed)


CALLS_ATTR = "ntrailer_calls"  # study attribute: how many ntrailer tune calls have opened the study


def claim_call(study: Any) -> int:
    """This call's number among all calls on the study (under the study's lock): two
    processes started at once on an empty study, on one machine or two, get different ones."""
    call = int(study.user_attrs.get(CALLS_ATTR, 0))
    study.set_user_attr(CALLS_ATTR, call + 1)
    return call


def process_seed(spec: TuneSpec, call: int, worker: int) -> int:
    """A fresh random stream per call and worker process: a resumed or second process must
    not replay another one's random start-up points; the same spec seed and calls in the
    same order give the same streams."""
    digest = hashlib.sha256(f"{spec.seed}:{call}:{worker}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def open_study(spec: TuneSpec, url: str, storage: Any, sampler: Any):  # noqa: ANN201
    """Create the study (enqueueing the spec's [[enqueue]] points) or load it; refuse a
    study of the same name made from a different spec."""
    optuna = quiet_optuna()
    study = optuna.create_study(study_name=spec.name, storage=storage, sampler=sampler,
                                directions=spec.directions, load_if_exists=True)
    attrs = study.user_attrs
    fp = fingerprint(spec)
    if "ntrailer_fingerprint" not in attrs:
        if study.get_trials(deepcopy=False):
            raise TuneError(f"--storage {url}: study {spec.name!r} exists and was not made by ntrailer tune")
        study.set_user_attr("ntrailer_fingerprint", fp)
        study.set_user_attr("ntrailer_spec", str(Path(spec.source).resolve()))
        for point in spec.enqueue:
            study.enqueue_trial(point, user_attrs={"enqueued": True}, skip_if_exists=True)
    elif attrs["ntrailer_fingerprint"] != fp:
        raise TuneError(f"--storage {url}: study {spec.name!r} was made from a different spec (scenes, search "
                        f"space or objective differ from {spec.source}); use another --out, --storage or name")
    if [d.name.lower() for d in study.directions] != spec.directions:
        raise TuneError(f"--storage {url}: study {spec.name!r} has other objectives")
    return study


# ============================================================================ trials
def suggest(trial: Any, params: tuple[Param, ...]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for p in params:
        if p.kind == "categorical":
            out[p.name] = trial.suggest_categorical(p.name, list(p.choices))
        elif p.kind == "int":
            out[p.name] = trial.suggest_int(p.name, int(p.low), int(p.high), step=int(p.step or 1), log=p.log)
        else:
            out[p.name] = trial.suggest_float(p.name, float(p.low), float(p.high), step=p.step, log=p.log)
    return out


_RUN_KEYS = ("run_id", "scene")


def compact_rows(rows: tuple[dict, ...]) -> list[dict]:
    """The per-scene rows kept with a trial (its parameters are the trial's own)."""
    from ._sweep import RESULT_COLUMNS

    return [{k: r.get(k) for k in (*_RUN_KEYS, *RESULT_COLUMNS)} for r in rows]


class _Heartbeat:
    """Optuna's heartbeat for the worker's trial in flight, from one thread per worker (numba
    runs hold the GIL, so beats can be late by one run; GRACE_PERIOD is far longer than a run).
    The first beat of a trial is recorded by the worker itself before the trial runs."""

    def __init__(self, storage: Any) -> None:
        self.storage = storage
        self.trial_id: int | None = None
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._beat, daemon=True)
        self.thread.start()

    def _beat(self) -> None:
        while not self.stop.wait(HEARTBEAT_INTERVAL):
            trial_id = self.trial_id
            if trial_id is None:
                continue
            try:
                self.storage.record_heartbeat(trial_id)  # a beat just after the trial ended is harmless
            except Exception:  # noqa: BLE001 - a missed beat only makes the trial look older
                pass

    def close(self) -> None:
        self.stop.set()
        self.thread.join()


# ============================================================================ workers
def worker_loop(spec: TuneSpec, url: str, n_target: int, worker: int, lock: Any, contexts: list[dict],
                seed: int, report: Callable[[tuple], None], storage: Any = None, interrupts: Any = None) -> int:
    """Run trials until the study holds ``n_target`` done or in-flight trials, with Optuna's
    own ask/suggest/tell on the storage.  ``lock``: the study's lock (``storage.study_lock``).
    ``storage``: run_tune's storage object for ``url`` (in a forked worker: its connections
    released just before the fork, so the worker opens its own), which saves opening
    another (~15-35 ms a worker).  ``interrupts``: the caller's ``Interrupts`` guard (one worker
    in the calling process): Ctrl-C then interrupts a trial's runs at once, never a storage write."""
    if storage is None:
        storage = open_storage(url, checked=True)  # run_tune opened it and checked the study before any worker
    study = quiet_optuna().load_study(study_name=spec.name, storage=storage, sampler=make_sampler(spec, seed))
    owner = f"{HOST}:{os.getpid()}"
    beat = _Heartbeat(storage) if has_heartbeat(storage) else None
    gc.freeze()  # what this process holds so far (kernels, modules) is not garbage: skip it in collections
    try:
        ran = _trial_loop(spec, n_target, lock, contexts, report, storage, study, owner, beat, interrupts)
    finally:
        if beat is not None:
            beat.close()
        gc.unfreeze()
        lock.close()
    release_connections(storage)
    return ran


def _trial_loop(spec: TuneSpec, n_target: int, lock: Any, contexts: list[dict], report: Callable[[tuple], None],
                storage: Any, study: Any, owner: str, beat: _Heartbeat | None, interrupts: Any = None) -> int:
    optuna = quiet_optuna()
    TrialState = optuna.trial.TrialState

    runs = interrupts.interruptible if interrupts is not None else contextlib.nullcontext
    ran = 0
    reclaimed = -math.inf
    while True:
        if interrupts is not None:
            interrupts.check()
        with lock:
            if time.monotonic() - reclaimed >= RECLAIM_INTERVAL:
                reclaim_dead_trials(study, storage)
                reclaimed = time.monotonic()
            done, running, _ = counts(study, storage)
            if done + running >= n_target and reclaimed < time.monotonic() - 0.01:
                reclaim_dead_trials(study, storage)  # before stopping: are those in flight alive?
                reclaimed = time.monotonic()
                done, running, _ = counts(study, storage)
            if done + running >= n_target:
                break
            # parameters chosen under the lock: the next ask sees them (constant liar), and a
            # trial killed in flight always has parameters to retry; ask takes a WAITING trial
            # (an enqueued point, the retry of a dead trial) first
            trial = study.ask()
            trial_id, number = trial._trial_id, trial.number
            trial.set_user_attr("worker", owner)
            params = suggest(trial, spec.params)
        record_heartbeat(storage, trial_id)  # from now on a trial of a dead process can be found
        if beat is not None:
            beat.trial_id = trial_id
        values, attrs = None, {}
        try:
            with runs():  # Ctrl-C here leaves the trial RUNNING: released by run_tune, run again on resume
                result = evaluate(spec, contexts, spec.scenes, spec.assignment(params), f"t{number}")
            values = result.values(spec)
            attrs = {RESULT_ATTR: {"reached": result.reached, "scenes": result.scenes,
                                   "mean_time": result.mean_time, "min_clearance": result.min_clearance,
                                   "runs": compact_rows(result.rows)}}  # one write, not five
        except Exception as err:  # noqa: BLE001 - recorded with the trial, which counts as done (PRUNED)
            attrs = {"error": f"{type(err).__name__}: {' '.join(str(err).split())[:300]}"}
        finally:
            if beat is not None:
                beat.trial_id = None
        try:
            for key, value in attrs.items():
                trial.set_user_attr(key, value)
            if values is not None:
                study.tell(trial, values)
            else:
                study.tell(trial, state=TrialState.PRUNED)
        except optuna.exceptions.UpdateFinishedTrialError:
            continue  # declared dead by another machine meanwhile: its retry runs it again
        if values is not None:
            report((number, values, result.reached, result.scenes, result.mean_time))
        else:
            report((number, None, 0, len(spec.scenes), None))
        ran += 1
    return ran


def _child_main(conn: Any, args: tuple, storage: Any) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass
    try:
        worker_loop(*args, report=conn.send, storage=storage)
        code = 0
    except BaseException as err:  # noqa: BLE001
        conn.send(("error", f"{type(err).__name__}: {err}"))
        code = 1
    conn.close()
    os._exit(code)


# ============================================================================ kernels
# ============================================================================ progress
class Progress:
    def __init__(self, spec: TuneSpec, total: int, initial: int, best: str, enabled: bool) -> None:
        self.spec, self.enabled = spec, enabled
        self.best_value = math.inf
        self.front: list[list[float]] = []
        self.bar = None
        self.best_text = best
        if enabled:
            from tqdm import tqdm

            class _Bar(tqdm):  # no monitor thread: workers are forked after this
                monitor_interval = 0

            self.bar = _Bar(total=total, initial=min(initial, total), unit="trial", desc=f"tune {spec.name}",
                            file=sys.stderr, dynamic_ncols=True)
            self.bar.set_postfix_str(best, refresh=True)

    def update(self, event: tuple) -> None:
        _number, values, n_ok, n_scenes, mean_time = event
        if values is not None:
            if not self.spec.multi_objective and values[0] < self.best_value:
                self.best_value = values[0]
                mt = f", mean {mean_time:.1f} s" if mean_time is not None else ""
                self.best_text = f"best {values[0]:.4f} ({n_ok}/{n_scenes} reached{mt})"
            elif self.spec.multi_objective:
                if not any(f[0] <= values[0] and f[1] >= values[1] for f in self.front):
                    self.front = [f for f in self.front if not (values[0] <= f[0] and values[1] >= f[1])]
                    self.front.append(values)
                self.best_text = f"pareto front {len(self.front)} (this call)"
        if self.bar is not None:
            self.bar.set_postfix_str(self.best_text, refresh=False)
            self.bar.update(1)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def best_summary(study: Any, spec: TuneSpec) -> str:
    from .report import best_trial

    best = best_trial(study, spec)
    if best is None:
        return "no finished trial yet"
    ua = trial_result(best)
    mt = f", mean {ua['mean_time']:.1f} s" if ua.get("mean_time") is not None else ""
    return f"best {best.values[0]:.4f} ({ua.get('reached')}/{ua.get('scenes')} reached{mt})"


# ============================================================================ the command
def run_tune(spec_path: str | Path, out_dir: str | Path, *, trials: int | None = None, workers: int | None = None,
             storage_url: str | None = None, progress: bool = True, batched: bool | None = None) -> dict:
    """Run (or continue) the study of ``spec_path``; write its outputs into ``out_dir``.
    ``batched``: a trial's scenes of one single-train static shape in lockstep batches (default:
    the spec's ``[run] batch``, else true); False: one run at a time (the same rows).

    Returns the manifest (also DIR/tune.json).  Raises TuneError for a bad spec, bad
    arguments or an unusable storage, before anything is written."""
    for name, value in (("--trials", trials), ("--workers", workers)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise TuneError(f"{name}: must be a positive integer, got {value!r}")
    spec = load_spec(spec_path)
    if batched is not None:
        spec = replace(spec, batch=batched)
    out_dir = Path(out_dir)
    n_target = trials or spec.trials or DEFAULT_TRIALS
    n_workers = workers or spec.workers or 1
    url = storage_url or default_storage(out_dir)
    if storage_url is not None and "://" not in storage_url:
        raise TuneError(f"--storage: {storage_url!r} is not a storage URL (e.g. sqlite:///path/study.db, "
                        f"journal:///path/study.journal, postgresql://user@host/db)")
    db = sqlite_file(url)
    opened = None
    if storage_url is not None:  # a bad --storage is refused before anything is written
        if db is not None and not db.parent.is_dir():
            raise TuneError(f"--storage {url}: folder {db.parent} does not exist")
        if db is None:
            opened = open_storage(url)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise TuneError(f"{out_dir}: cannot create the output folder: {err.strerror or err}") from None
    t_start = time.perf_counter()
    lock = study_lock(url, out_dir, spec.name)
    with lock:  # two processes creating one database's tables at once would collide
        storage = opened or open_storage(url)
        study = open_study(spec, url, storage, make_sampler(spec, spec.seed))
        reclaim_dead_trials(study, storage)
        call = claim_call(study)
    done0, _, _ = counts(study, storage)

    gdir = kernels.generated_dir()
    contexts = scene_contexts(spec, spec.scenes, str(gdir) if gdir else None)
    t_compile = time.perf_counter()
    if done0 < n_target:
        if progress:
            print(f"tune {spec.name}: {done0} of {n_target} trials done; loading the kernels of "
                  f"{len(spec.scenes)} scene(s) first (a shape with no cached module compiles for about 10-30 s) ...",
                  file=sys.stderr, flush=True)
        try:
            prepare_kernels(spec, contexts, spec.scenes, quiet=not progress)
        except KeyboardInterrupt:  # before any trial of this call: the study and DIR are as they were
            lock.close()
            release_connections(storage)
            print(f"tune interrupted while loading the kernels: {done0} of {n_target} trials finished, kept in "
                  f"{url}; no trial of this call started, so the outputs in {out_dir}{os.sep} are unchanged; "
                  "run the same command again to resume", file=sys.stderr)
            raise
    t_compile = time.perf_counter() - t_compile
    bar = Progress(spec, n_target, done0, best_summary(study, spec), progress and done0 < n_target)
    release_connections(storage)
    ran = 0
    interrupted = False
    t_trials, cpu_trials = time.perf_counter(), time.process_time()
    from ._sweep import Interrupts
    from .report import write_manifest, write_outputs

    # Ctrl-C interrupts a trial's runs (or the forked workers) at once, never a storage write;
    # afterwards the outputs are rebuilt from the storage, which a second Ctrl-C cannot stop
    with Interrupts() as guard:
        try:
            rounds = 0
            while True:
                guard.check()
                done, running, _ = counts(study, storage)
                if done >= n_target:
                    break
                if done + running >= n_target:  # in flight elsewhere, or dead and not yet reclaimed
                    time.sleep(0.5)
                    with lock:
                        reclaim_dead_trials(study, storage)
                    continue
                if rounds == MAX_ROUNDS:  # workers keep dying: leave the study incomplete
                    break
                want = n_target - done - running
                k = max(1, min(n_workers, want))
                seeds = [process_seed(spec, call, rounds * 1000 + w) for w in range(k)]
                rounds += 1
                if k == 1:
                    ran += worker_loop(spec, url, n_target, 0, lock, contexts, seeds[0], bar.update, storage,
                                       interrupts=guard)
                else:
                    with guard.interruptible(check_on_exit=False):
                        ran += _run_forked(spec, url, n_target, lock, contexts, bar, seeds, storage)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            bar.close()
        t_trials = time.perf_counter() - t_trials
        cpu_trials = time.process_time() - cpu_trials  # this process only (all of it with --workers 1)
        if interrupted:  # this process's trial in flight: failed and re-enqueued, run first on resume
            release_connections(storage)
            with lock:
                reclaim_dead_trials(study, storage, own=True)
        manifest = write_outputs(spec, study, out_dir, url=url, n_target=n_target, contexts_for=scene_contexts,
                                        generated_dir=str(gdir) if gdir else None, holdout=not interrupted)
        done, running, _ = counts(study, storage)
        manifest.update(trials_this_call=ran, wall_time_this_call=time.perf_counter() - t_start,
                        trial_time_this_call=t_trials, trial_cpu_this_call=cpu_trials,
                        compile_time_this_call=t_compile, workers=n_workers)
        if interrupted:
            manifest["status"] = "interrupted"
        write_manifest(out_dir, manifest)
    lock.close()
    release_connections(storage)
    if interrupted:
        print(f"tune interrupted: {done} of {n_target} trials finished, kept in {url}; outputs rebuilt from it "
              f"in {out_dir}{os.sep} ({', '.join(Path(f).name for f in manifest['files'])}"
              f"{'; held-out check skipped' if spec.holdout else ''}); run the same command again to resume "
              "(a trial cut short runs again first)", file=sys.stderr)
        raise KeyboardInterrupt
    return manifest


def _run_forked(spec: TuneSpec, url: str, n_target: int, lock: Any, contexts: list[dict], bar: Progress,
                seeds: list[int], storage: Any) -> int:
    """Fork one worker per seed; read their events until every one has exited.

    The workers take ``storage`` with them: its session is removed and its engine's pool
    emptied right before the fork (SQLAlchemy's way for forked processes), so no database
    connection is shared and each worker opens its own; this process uses ``storage`` again
    only after every worker has exited.

    Each worker reports on its own pipe, whose only writing end it holds: the parent wakes
    on an event or on the end of the pipe (the worker exited, however it died), never on a
    polling timeout.  The parent's objects are frozen out of the garbage collector while the
    workers run, so a collection in a worker does not copy the parent's whole heap (copy on
    write) and one in the parent does not either."""
    import gc
    import multiprocessing as mp
    from multiprocessing.connection import wait

    ctx = mp.get_context("fork")
    procs, readers = [], []
    release_connections(storage, before_fork=True)  # no pooled connection crosses the fork
    lock.close()  # nor the lock's own (PostgreSQL)
    gc.freeze()
    try:
        for w in range(len(seeds)):
            reader, writer = ctx.Pipe(duplex=False)
            proc = ctx.Process(target=_child_main, daemon=False,
                               args=(writer, (spec, url, n_target, w, lock, contexts, seeds[w]), storage))
            proc.start()
            writer.close()  # the worker's end only: its exit ends the pipe
            procs.append(proc)
            readers.append(reader)
        ran = 0
        errors: list[str] = []
        try:
            while readers:
                for reader in wait(readers):
                    try:
                        event = reader.recv()
                    except (EOFError, OSError):
                        readers.remove(reader)
                        reader.close()
                        continue
                    if event and event[0] == "error":
                        errors.append(event[1])
                    else:
                        ran += 1
                        bar.update(event)
        except BaseException:
            for p in procs:
                if p.is_alive():
                    p.kill()
            for p in procs:
                p.join()
            raise
        for p in procs:
            p.join()
    finally:
        gc.unfreeze()
    for message in errors:
        if "TuneError" in message:
            raise TuneError(message.split(": ", 1)[1])
        print(f"tune: a worker stopped: {message}", file=sys.stderr)
    return ran


def run(spec_path: str | Path, out_dir: str | Path, **kwargs: Any) -> dict:
    return run_tune(spec_path, out_dir, **kwargs)
