"""Running a tune study on Optuna: storage, resume, local workers, progress.

The study lives in an Optuna RDB storage (``sqlite:///DIR/study.db`` unless ``--storage``
names another URL), which is the only record: the trials table, the best scenario and the
figures are derived from it at the end of every call.  ``--trials N`` is the number of
finished trials the study should hold; running the command again continues a study that
has fewer (and does nothing more for one that has N).

Every worker (a forked process, or this one for ``--workers 1``) loops: under a lock,
reclaim dead trials, bring its in-memory copy of the study up to date and count (one SQL
query), sample on the copy and create the trial RUNNING with its parameters and owner in one
transaction (``local.LocalStudy``; WAITING trials are taken with Optuna's own ``study.ask()``
on the storage); outside the lock, evaluate, then write the result and the final state.
A trial in flight is RUNNING in the storage and sends Optuna heartbeats; one whose process
died is failed and re-enqueued with the same parameters (``RetryFailedTrialCallback``):
at once if the process ran on this machine (its pid is recorded), else when its heartbeat
is older than ``GRACE_PERIOD``.  So a kill -9 loses only the trials in flight, and those are
run again on resume.  Several ``ntrailer tune`` processes may share one study through one
storage URL; on one machine they also share the lock (next to an SQLite file, else in DIR),
so together they stop at exactly N; on several machines each checks the count before every
trial, so the study can end up to one trial per process above N.
"""

from __future__ import annotations

import contextlib
import gc
import hashlib
import json
import math
import os
import signal
import socket
import sys
import threading
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from .. import kernels
from . import evaluate as ev
from .spec import Param, TuneError, TuneSpec, load_spec

STUDY_DB = "study.db"
LOCK_NAME = ".tune.lock"
DEFAULT_TRIALS = 50
HEARTBEAT_INTERVAL = 2  # s between heartbeats of a trial in flight (Optuna RDB heartbeat)
GRACE_PERIOD = 30  # s without a heartbeat before a trial of another machine counts as dead
MAX_RETRY = 3  # a trial whose process died is re-enqueued at most this often
MAX_ROUNDS = 4  # rounds of workers when workers die (a parameter set that crashes every time)
NSGA2_POPULATION = 20
RECLAIM_INTERVAL = 2.0  # s: a worker looks for dead trials at most this often (and before it stops)
RESULT_ATTR = "ntrailer"  # the trial's user attribute holding its scenes' results


def trial_result(trial: Any) -> dict:
    """What a finished trial recorded: reached, scenes, mean_time, min_clearance, runs."""
    return trial.user_attrs.get(RESULT_ATTR, {})


def _optuna():  # noqa: ANN202 - imported late: `ntrailer run` does not need it
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # we run Optuna's heartbeat ourselves around ask/tell (study.optimize is not used)
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used")
    warnings.filterwarnings("ignore", message="PedAnovaImportanceEvaluator computes the importances")
    return optuna


# ============================================================================ storage and study
def default_storage(out_dir: Path) -> str:
    return f"sqlite:///{(out_dir / STUDY_DB).resolve()}"


SCHEMA_RACE_RETRIES = 5


def sqlite_file(url: str) -> Path | None:
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        return Path(url[len("sqlite:///"):])
    return None


def open_storage(url: str, *, checked: bool = False):  # noqa: ANN201
    """An Optuna RDBStorage with heartbeats and retry of dead trials; TuneError if unusable.
    ``checked``: this call has opened ``url`` already (schema made, version checked), so a
    worker skips both (Optuna's version check costs ~30 ms a process)."""
    optuna = _optuna()
    kwargs: dict[str, Any] = {"skip_table_creation": True, "skip_compatibility_check": True} if checked else {}
    db = sqlite_file(url)
    if db is not None:
        if not db.parent.is_dir():
            raise TuneError(f"--storage {url}: folder {db.parent} does not exist")
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}  # wait for another writer, not fail
    import inspect

    # Optuna >= 4.9 renamed the retry callback and its argument (the old names are deprecated)
    retry_class = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None) or \
        optuna.storages.RetryFailedTrialCallback
    retry = retry_class(max_retry=MAX_RETRY)
    names = inspect.signature(optuna.storages.RDBStorage).parameters
    kwargs["heartbeat_stale_trial_callback" if "heartbeat_stale_trial_callback" in names
           else "failed_trial_callback"] = retry
    for attempt in range(SCHEMA_RACE_RETRIES + 1):
        try:
            storage = optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT_INTERVAL,
                                                 grace_period=GRACE_PERIOD, **kwargs)
            break
        except Exception as err:  # noqa: BLE001 - any driver or URL problem is one line
            # Two processes opening a new database at once both create the schema; the loser sees
            # "table ... already exists". Opening again finds the schema made and goes on.
            if "already exists" in str(err) and attempt < SCHEMA_RACE_RETRIES:
                time.sleep(0.1 * (attempt + 1))
                continue
            raise TuneError(f"--storage {url}: cannot open the Optuna storage: "
                            f"{' '.join(str(err).split())[:300]}") from None
    if db is not None:
        _sqlite_wal(storage)
    return storage


def _sqlite_wal(storage: Any) -> None:
    """Write-ahead log, fsync at checkpoints: a commit survives a killed process (kill -9)
    and costs no fsync of its own; only a crash of the machine can lose the last ones."""
    from sqlalchemy import event

    def pragmas(dbapi_connection: Any, _record: Any) -> None:
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=NORMAL")
        cursor.close()

    event.listen(storage.engine, "connect", pragmas)
    storage.engine.dispose()  # connections opened before the listener get the pragmas too


def fingerprint(spec: TuneSpec) -> str:
    """What makes two calls the same study: scenes, search space and objective."""
    blob = json.dumps({"scenes": [s.doc for s in spec.scenes],
                       "params": [[p.name, p.fields, p.kind, p.low, p.high, p.log, p.step, list(p.choices)]
                                  for p in spec.params],
                       "objective": [spec.clearance_mode, spec.min_clearance, spec.time_scale]},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def make_sampler(spec: TuneSpec, seed: int):  # noqa: ANN201
    optuna = _optuna()
    if spec.sampler == "tpe":
        return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True)
    if spec.sampler == "cmaes":
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False)
    if spec.sampler == "nsga2":
        return optuna.samplers.NSGAIISampler(seed=seed, population_size=NSGA2_POPULATION)
    return optuna.samplers.RandomSampler(seed=seed)


def process_seed(spec: TuneSpec, trials_before: int, worker: int) -> int:
    """A fresh random stream per process and call: a resumed or second process must not
    replay the first one's random start-up points."""
    digest = hashlib.sha256(f"{spec.seed}:{trials_before}:{worker}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


@contextlib.contextmanager
def file_lock(path: Path) -> Iterator[None]:
    import fcntl

    with open(path, "a+") as f:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f.fileno(), fcntl.LOCK_UN)


def lock_path(url: str, out_dir: Path) -> Path:
    db = sqlite_file(url)
    return db.with_name(db.name + ".lock") if db is not None else out_dir / LOCK_NAME


def open_study(spec: TuneSpec, url: str, storage: Any, sampler: Any):  # noqa: ANN201
    """Create the study (enqueueing the spec's [[enqueue]] points) or load it; refuse a
    study of the same name made from a different spec."""
    optuna = _optuna()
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


# ============================================================================ trial bookkeeping
def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


_HOST = socket.gethostname()


def reclaim_dead_trials(study: Any, storage: Any, *, own: bool = False) -> int:
    """Fail (and re-enqueue, via the storage's retry callback) RUNNING trials whose process
    is gone: by pid for this machine, by heartbeat age for others (Optuna's
    ``fail_stale_trials``).  Returns how many it failed by pid.  Reads only the RUNNING
    trials' ids and owners (one SQL query on an RDB storage).  ``own``: also this process's
    (its trial in flight when Ctrl-C stopped it), so the next call runs it first."""
    optuna = _optuna()
    from optuna.trial import TrialState

    count = 0
    for trial_id, owner in _running_trial_owners(study, storage):
        host, _, pid = owner.rpartition(":")
        if host != _HOST or not pid.isdigit() or (_alive(int(pid)) and not (own and int(pid) == os.getpid())):
            continue
        try:
            if storage.set_trial_state_values(trial_id, state=TrialState.FAIL):
                count += 1
                getter = getattr(storage, "get_heartbeat_stale_trial_callback", None) or \
                    storage.get_failed_trial_callback
                callback = getter()
                if callback is not None:
                    callback(study, storage.get_trial(trial_id))
        except optuna.exceptions.UpdateFinishedTrialError:
            pass  # finished meanwhile (a trial is only ever failed while RUNNING)
    optuna.storages.fail_stale_trials(study)
    return count


def _engine(storage: Any) -> Any:
    return getattr(storage, "engine", None) or getattr(getattr(storage, "_backend", None), "engine", None)


def _running_trial_owners(study: Any, storage: Any) -> list[tuple[int, str]]:
    """(trial id, owner attribute or "") of the study's RUNNING trials."""
    from optuna.trial import TrialState

    engine = _engine(storage)
    if engine is not None:
        try:
            from sqlalchemy import text

            with engine.connect() as conn:
                rows = conn.execute(text(
                    "SELECT t.trial_id, a.value_json FROM trials t LEFT JOIN trial_user_attributes a "
                    "ON a.trial_id = t.trial_id AND a.key = 'worker' WHERE t.study_id = :s AND t.state = :r"),
                    {"s": study._study_id, "r": TrialState.RUNNING.name}).all()
            owners = []
            for tid, raw in rows:
                owner = json.loads(raw) if raw else ""
                owners.append((int(tid), owner if isinstance(owner, str) else ""))
            return owners
        except Exception:  # noqa: BLE001 - another schema: the slow way
            pass
    return [(t._trial_id, str(t.user_attrs.get("worker", "")))
            for t in study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))]


def state_counts(study: Any, storage: Any = None) -> dict[str, int]:
    """Trials per state name: one SQL COUNT on an RDB storage (Optuna's own schema) instead
    of loading every trial; the loaded trials otherwise."""
    by_state: dict[str, int] = {}
    engine = _engine(storage)
    if engine is not None:
        try:
            from sqlalchemy import text

            with engine.connect() as conn:
                rows = conn.execute(text("SELECT state, COUNT(*) FROM trials WHERE study_id = :s GROUP BY state"),
                                    {"s": study._study_id}).all()
            by_state = {str(state).split(".")[-1].upper(): int(n) for state, n in rows}
            if by_state or not study.get_trials(deepcopy=False):
                return by_state
        except Exception:  # noqa: BLE001 - another schema: count the slow way
            by_state = {}
    for t in study.get_trials(deepcopy=False):
        by_state[t.state.name] = by_state.get(t.state.name, 0) + 1
    return by_state


def counts(study: Any, storage: Any = None) -> tuple[int, int, int]:
    """(done, running, waiting): done = complete trials plus pruned ones (a trial whose
    objective raised is told PRUNED: finished, recorded, not retried); running = in flight
    anywhere; waiting = enqueued or retries."""
    from optuna.trial import TrialState

    by_state = state_counts(study, storage)
    done = by_state.get(TrialState.COMPLETE.name, 0) + by_state.get(TrialState.PRUNED.name, 0)
    return done, by_state.get(TrialState.RUNNING.name, 0), by_state.get(TrialState.WAITING.name, 0)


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
def worker_loop(spec: TuneSpec, url: str, n_target: int, worker: int, lock: Path, contexts: list[dict],
                seed: int, report: Callable[[tuple], None], storage: Any = None, interrupts: Any = None) -> int:
    """Run trials until the study holds ``n_target`` done or in-flight trials.

    The sampler works on this process's in-memory copy of the study (``local.LocalStudy``),
    synchronised from the storage before every ask; WAITING trials (enqueued points, retries)
    are taken with Optuna's own ask on the storage.  ``storage``: run_tune's storage object
    for ``url`` (in a forked worker: its engine disposed just before the fork, so the worker
    opens connections of its own), which saves opening another (~15-35 ms a worker).
    ``interrupts``: the caller's ``Interrupts`` guard (one worker in the calling process):
    Ctrl-C then interrupts a trial's runs at once but never a storage write."""
    from .local import LocalStudy

    if storage is None:
        storage = open_storage(url, checked=True)  # run_tune opened it and checked the study before any worker
    # the storage's own sampler only fills what an enqueued point leaves open: another stream
    study = _optuna().load_study(study_name=spec.name, storage=storage, sampler=make_sampler(spec, seed ^ 0x5BD1E995))
    local = LocalStudy(storage, study, make_sampler(spec, seed), spec.directions)
    owner = f"{_HOST}:{os.getpid()}"
    beat = _Heartbeat(storage)
    gc.freeze()  # what this process holds so far (kernels, modules) is not garbage: skip it in collections
    try:
        ran = _trial_loop(spec, n_target, lock, contexts, report, storage, study, local, owner, beat, interrupts)
    finally:
        beat.close()
        gc.unfreeze()
    storage.remove_session()
    return ran


def _trial_loop(spec: TuneSpec, n_target: int, lock: Path, contexts: list[dict], report: Callable[[tuple], None],
                storage: Any, study: Any, local: Any, owner: str, beat: _Heartbeat, interrupts: Any = None) -> int:
    from optuna.trial import TrialState

    runs = interrupts.interruptible if interrupts is not None else contextlib.nullcontext
    ran = 0
    reclaimed = -math.inf
    while True:
        if interrupts is not None:
            interrupts.check()
        mem_trial = None
        with file_lock(lock):
            if time.monotonic() - reclaimed >= RECLAIM_INTERVAL:
                reclaim_dead_trials(study, storage)
                reclaimed = time.monotonic()
            done, running, waiting = local.sync()
            if done + running >= n_target and reclaimed < time.monotonic() - 0.01:
                reclaim_dead_trials(study, storage)  # before stopping: are those in flight alive?
                reclaimed = time.monotonic()
                done, running, waiting = local.sync()
            if done + running >= n_target:
                break
            # parameters chosen under the lock: the next ask sees them (constant liar), and a
            # trial killed in flight always has parameters to retry
            if waiting:
                trial = study.ask()
                trial_id, number = trial._trial_id, trial.number
                trial.set_user_attr("worker", owner)
                params = suggest(trial, spec.params)
            else:
                mem_trial, trial_id, number, params = local.ask(spec.params, suggest, owner)
        storage.record_heartbeat(trial_id)  # from now on a trial of a dead process can be found
        beat.trial_id = trial_id
        values, attrs = None, {}
        try:
            with runs():  # Ctrl-C here leaves the trial RUNNING: released by run_tune, run again on resume
                result = ev.evaluate(spec, contexts, spec.scenes, spec.assignment(params), f"t{number}")
            values = result.values(spec)
            attrs = {RESULT_ATTR: {"reached": result.reached, "scenes": result.scenes,
                                   "mean_time": result.mean_time, "min_clearance": result.min_clearance,
                                   "runs": compact_rows(result.rows)}}  # one write, not five
        except Exception as err:  # noqa: BLE001 - recorded with the trial, which counts as done (PRUNED)
            attrs = {"error": f"{type(err).__name__}: {' '.join(str(err).split())[:300]}"}
        finally:
            beat.trial_id = None
        if mem_trial is not None:
            if local.finish(mem_trial, trial_id, values, attrs) == "lost":
                continue  # declared dead by another machine meanwhile: its retry runs it again
        else:
            for key, value in attrs.items():
                trial.set_user_attr(key, value)
            if values is not None:
                study.tell(trial, values)
            else:
                study.tell(trial, state=TrialState.PRUNED)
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
def prepare_kernels(spec: TuneSpec, contexts: list[dict], scenes: tuple, quiet: bool) -> None:
    """Generate (if missing), import and compile every shape in this process before any
    worker is forked, so each worker starts with its kernels compiled."""
    from ._sweep import run_scene

    mdt_choices: list[Any] = [None]
    for p in spec.params:
        if "mdt" in p.fields:
            mdt_choices = list(p.choices)
    seen: set[tuple] = set()
    for scene, ctx in zip(scenes, contexts):
        for mdt in mdt_choices:
            doc = scene.doc
            key = (doc["robot"]["trailers"], len(doc.get("ellipses", [])), len(doc.get("lines", [])),
                   mdt or doc.get("mdt", "exact"))
            if key in seen:
                continue
            seen.add(key)
            kernels.load(*key, quiet=quiet)
            dt = float(doc["integration"]["dt"])
            warm = [("integration.t_final", 2 * dt)] + ([("mdt", mdt)] if mdt is not None else [])
            run_scene(ctx, "warm-up", warm)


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
    from . import report

    best = report.best_trial(study, spec)
    if best is None:
        return "no finished trial yet"
    ua = trial_result(best)
    mt = f", mean {ua['mean_time']:.1f} s" if ua.get("mean_time") is not None else ""
    return f"best {best.values[0]:.4f} ({ua.get('reached')}/{ua.get('scenes')} reached{mt})"


# ============================================================================ the command
def run_tune(spec_path: str | Path, out_dir: str | Path, *, trials: int | None = None, workers: int | None = None,
             storage_url: str | None = None, progress: bool = True) -> dict:
    """Run (or continue) the study of ``spec_path``; write its outputs into ``out_dir``.

    Returns the manifest (also DIR/tune.json).  Raises TuneError for a bad spec, bad
    arguments or an unusable storage, before anything is written."""
    for name, value in (("--trials", trials), ("--workers", workers)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, int) or value < 1):
            raise TuneError(f"{name}: must be a positive integer, got {value!r}")
    spec = load_spec(spec_path)
    out_dir = Path(out_dir)
    n_target = trials or spec.trials or DEFAULT_TRIALS
    n_workers = workers or spec.workers or 1
    url = storage_url or default_storage(out_dir)
    if storage_url is not None and "://" not in storage_url:
        raise TuneError(f"--storage: {storage_url!r} is not a database URL (e.g. sqlite:///path/study.db, "
                        f"postgresql://user@host/db)")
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
    lock = lock_path(url, out_dir)
    with file_lock(lock):  # two processes creating one SQLite file's tables at once would collide
        storage = opened or open_storage(url)
        study = open_study(spec, url, storage, make_sampler(spec, spec.seed))
        reclaim_dead_trials(study, storage)
    trials_before = len(study.get_trials(deepcopy=False))
    done0, _, _ = counts(study, storage)

    gdir = kernels.generated_dir()
    contexts = ev.contexts(spec, spec.scenes, str(gdir) if gdir else None)
    t_compile = time.perf_counter()
    if done0 < n_target:
        if progress:
            print(f"tune {spec.name}: {done0} of {n_target} trials done; loading the kernels of "
                  f"{len(spec.scenes)} scene(s) first (a shape with no cached module compiles for about 20-60 s) ...",
                  file=sys.stderr, flush=True)
        prepare_kernels(spec, contexts, spec.scenes, quiet=not progress)
    t_compile = time.perf_counter() - t_compile
    bar = Progress(spec, n_target, done0, best_summary(study, spec), progress and done0 < n_target)
    storage.remove_session()
    ran = 0
    interrupted = False
    t_trials, cpu_trials = time.perf_counter(), time.process_time()
    from . import report
    from ._sweep import Interrupts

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
                    with file_lock(lock):
                        reclaim_dead_trials(study, storage)
                    continue
                if rounds == MAX_ROUNDS:  # workers keep dying: leave the study incomplete
                    break
                want = n_target - done - running
                k = max(1, min(n_workers, want))
                seeds = [process_seed(spec, trials_before, rounds * 1000 + w) for w in range(k)]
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
            storage.remove_session()
            with file_lock(lock):
                reclaim_dead_trials(study, storage, own=True)
        manifest = report.write_outputs(spec, study, out_dir, url=url, n_target=n_target, contexts_for=ev.contexts,
                                        generated_dir=str(gdir) if gdir else None, holdout=not interrupted)
        done, running, _ = counts(study, storage)
        manifest.update(trials_this_call=ran, wall_time_this_call=time.perf_counter() - t_start,
                        trial_time_this_call=t_trials, trial_cpu_this_call=cpu_trials,
                        compile_time_this_call=t_compile, workers=n_workers)
        if interrupted:
            manifest["status"] = "interrupted"
        report.write_manifest(out_dir, manifest)
        storage.remove_session()
    if interrupted:
        print(f"tune interrupted: {done} of {n_target} trials finished, kept in {url}; outputs rebuilt from it "
              f"in {out_dir}{os.sep} ({', '.join(Path(f).name for f in manifest['files'])}"
              f"{'; held-out check skipped' if spec.holdout else ''}); run the same command again to resume "
              "(a trial cut short runs again first)", file=sys.stderr)
        raise KeyboardInterrupt
    return manifest


def _run_forked(spec: TuneSpec, url: str, n_target: int, lock: Path, contexts: list[dict], bar: Progress,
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
    storage.remove_session()
    storage.engine.dispose()  # no pooled connection crosses the fork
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
