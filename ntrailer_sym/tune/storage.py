"""Where a tune study lives: opening its Optuna storage, the lock its workers share, counting
its trials and reclaiming those of dead processes.

Storages (``--storage URL``):

- ``sqlite:///PATH`` (the default, DIR/study.db): one machine; WAL journal, so a commit
  survives kill -9;
- ``journal:///PATH``: Optuna's JournalStorage on an append-only file (one machine, or a
  shared file system with working ``open(O_EXCL)``);
- any other SQLAlchemy URL Optuna's RDBStorage opens, e.g. ``postgresql://user@host/db``
  (the ``postgres`` extra installs the driver): several machines.

The workers' ask step is serialised by one lock per study: a file lock next to an SQLite or
journal file (else in the output folder), and on PostgreSQL a session-level advisory lock
held on the server, so processes on different machines share it too and together stop at
exactly N trials.  The server drops the lock with the connection of a killed process.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
import warnings
from pathlib import Path
from typing import Any

from ..staging import pid_alive
from .spec import TuneError

STUDY_DB = "study.db"
LOCK_NAME = ".tune.lock"
JOURNAL_SCHEME = "journal:///"
HEARTBEAT_INTERVAL = 2  # s between heartbeats of a trial in flight (Optuna RDB heartbeat)
GRACE_PERIOD = 30  # s without a heartbeat before a trial of another machine counts as dead
MAX_RETRY = 3  # a trial whose process died is re-enqueued at most this often
SCHEMA_RACE_RETRIES = 5
HOST = socket.gethostname()


def quiet_optuna():  # noqa: ANN201 - imported late: `ntrailer run` does not need it
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    # we run Optuna's heartbeat ourselves around ask/tell (study.optimize is not used)
    warnings.filterwarnings("ignore", message="Heartbeat of storage is supposed to be used")
    warnings.filterwarnings("ignore", message="PedAnovaImportanceEvaluator computes the importances")
    return optuna


# ============================================================================ URLs
def default_storage(out_dir: Path) -> str:
    return f"sqlite:///{(out_dir / STUDY_DB).resolve()}"


def sqlite_file(url: str) -> Path | None:
    if url.startswith("sqlite:///") and not url.startswith("sqlite:///:memory:"):
        return Path(url[len("sqlite:///"):])
    return None


def journal_file(url: str) -> Path | None:
    return Path(url[len(JOURNAL_SCHEME):]) if url.startswith(JOURNAL_SCHEME) else None


def is_postgresql(url: str) -> bool:
    return url.split("://", 1)[0].split("+", 1)[0] in ("postgresql", "postgres")


def engine_of(storage: Any) -> Any:
    """The SQLAlchemy engine of an RDB storage (None for a journal)."""
    return getattr(storage, "engine", None) or getattr(getattr(storage, "_backend", None), "engine", None)


# ============================================================================ opening
def retry_callback(storage: Any = None):  # noqa: ANN201
    """What re-enqueues a trial whose process died: the storage's own (RDB, set at opening),
    else Optuna's retry callback made here (a journal has no heartbeat to carry one)."""
    if storage is not None:
        getter = getattr(storage, "get_heartbeat_stale_trial_callback", None) or \
            getattr(storage, "get_failed_trial_callback", None)
        if getter is not None:
            return getter()
    optuna = quiet_optuna()
    # Optuna >= 4.9 renamed the retry callback and its argument (the old names are deprecated)
    retry_class = getattr(optuna.storages, "RetryHeartbeatStaleTrialCallback", None) or \
        optuna.storages.RetryFailedTrialCallback
    return retry_class(max_retry=MAX_RETRY)


def open_storage(url: str, *, checked: bool = False):  # noqa: ANN201
    """The Optuna storage of ``url``: a JournalStorage for ``journal:///PATH``, else an
    RDBStorage with heartbeats and retry of dead trials; TuneError if unusable.
    ``checked``: this call has opened ``url`` already (schema made, version checked), so a
    worker skips both (Optuna's version check costs ~30 ms a process)."""
    optuna = quiet_optuna()
    journal = journal_file(url)
    if journal is not None:
        if not journal.parent.is_dir():
            raise TuneError(f"--storage {url}: folder {journal.parent} does not exist")
        from optuna.storages.journal import JournalFileBackend

        try:
            return optuna.storages.JournalStorage(JournalFileBackend(str(journal)))
        except Exception as err:  # noqa: BLE001 - an unreadable or foreign file is one line
            raise TuneError(f"--storage {url}: cannot open the journal: {' '.join(str(err).split())[:300]}") from None
    kwargs: dict[str, Any] = {"skip_table_creation": True, "skip_compatibility_check": True} if checked else {}
    db = sqlite_file(url)
    if db is not None:
        if not db.parent.is_dir():
            raise TuneError(f"--storage {url}: folder {db.parent} does not exist")
        kwargs["engine_kwargs"] = {"connect_args": {"timeout": 60}}  # wait for another writer, not fail
    import inspect

    names = inspect.signature(optuna.storages.RDBStorage).parameters
    kwargs["heartbeat_stale_trial_callback" if "heartbeat_stale_trial_callback" in names
           else "failed_trial_callback"] = retry_callback()
    for attempt in range(SCHEMA_RACE_RETRIES + 1):
        try:
            storage = optuna.storages.RDBStorage(url, heartbeat_interval=HEARTBEAT_INTERVAL,
                                                 grace_period=GRACE_PERIOD, **kwargs)
            break
        except Exception as err:  # noqa: BLE001 - any driver or URL problem is one line
            # Two processes opening a new database at once both create the schema; the loser sees
            # "table ... already exists" (PostgreSQL: a duplicate key of its catalogue). Opening
            # again finds the schema made and goes on.
            race = "already exists" in str(err) or "duplicate key value" in str(err)
            if race and attempt < SCHEMA_RACE_RETRIES:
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


def release_connections(storage: Any, *, before_fork: bool = False) -> None:
    """Return the storage's session (RDB); before a fork also empty its engine's pool
    (SQLAlchemy's way for forked processes), so no connection is shared with a child."""
    if hasattr(storage, "remove_session"):
        storage.remove_session()
    engine = engine_of(storage)
    if before_fork and engine is not None:
        engine.dispose()


def record_heartbeat(storage: Any, trial_id: int) -> None:
    if hasattr(storage, "record_heartbeat"):  # RDB; a journal has none (dead trials are found by pid)
        storage.record_heartbeat(trial_id)


def has_heartbeat(storage: Any) -> bool:
    return hasattr(storage, "record_heartbeat")


# ============================================================================ the study lock
class FileLock:
    """An exclusive flock on one file: the workers of one machine."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._file = None

    def __enter__(self) -> FileLock:
        import fcntl

        self._file = open(self.path, "a+")  # noqa: SIM115 - held until __exit__
        fcntl.flock(self._file.fileno(), fcntl.LOCK_EX)
        return self

    def __exit__(self, *exc: object) -> None:
        import fcntl

        fcntl.flock(self._file.fileno(), fcntl.LOCK_UN)
        self._file.close()
        self._file = None

    def close(self) -> None:
        """Nothing is kept open between uses."""


class AdvisoryLock:
    """A PostgreSQL session-level advisory lock named after the study: every process using the
    study's server, on any machine.  Each process keeps one connection of its own for it
    (opened on first use; ``close`` before a fork)."""

    def __init__(self, url: str, study_name: str) -> None:
        self.url = url
        digest = hashlib.sha256(f"ntrailer tune:{study_name}".encode()).digest()
        self.key = int.from_bytes(digest[:8], "big", signed=True)
        self._conn: Any = None
        self._pid = -1

    def _connection(self) -> Any:
        if self._conn is None or self._pid != os.getpid():
            import sqlalchemy as sa
            from sqlalchemy.pool import NullPool

            try:
                self._conn = sa.create_engine(self.url, poolclass=NullPool).connect()
            except Exception as err:  # noqa: BLE001 - any driver or URL problem is one line
                raise TuneError(f"--storage {self.url}: cannot connect: {' '.join(str(err).split())[:300]}") from None
            self._pid = os.getpid()
        return self._conn

    def __enter__(self) -> AdvisoryLock:
        from sqlalchemy import text

        conn = self._connection()
        conn.execute(text("SELECT pg_advisory_lock(:k)"), {"k": self.key})
        conn.commit()
        return self

    def __exit__(self, *exc: object) -> None:
        from sqlalchemy import text

        self._conn.execute(text("SELECT pg_advisory_unlock(:k)"), {"k": self.key})
        self._conn.commit()

    def close(self) -> None:
        if self._conn is not None and self._pid == os.getpid():
            self._conn.close()
        self._conn = None


def study_lock(url: str, out_dir: Path, study_name: str) -> FileLock | AdvisoryLock:
    """The lock of the study at ``url``: on the server for PostgreSQL, else a file next to the
    SQLite or journal file (not the journal's own ``.lock``), else in the output folder."""
    if is_postgresql(url):
        return AdvisoryLock(url, study_name)
    db, journal = sqlite_file(url), journal_file(url)
    if db is not None:
        return FileLock(db.with_name(db.name + ".lock"))
    if journal is not None:
        return FileLock(journal.with_name(journal.name + ".tune-lock"))
    return FileLock(out_dir / LOCK_NAME)


# ============================================================================ trial bookkeeping
def reclaim_dead_trials(study: Any, storage: Any, *, own: bool = False) -> int:
    """Fail (and re-enqueue, via the retry callback) RUNNING trials whose process is gone: by
    pid for this machine, by heartbeat age for others (Optuna's ``fail_stale_trials``, RDB
    only).  Returns how many it failed by pid.  Reads only the RUNNING trials' ids and owners
    (one SQL query on an RDB storage).  ``own``: also this process's (its trial in flight when
    Ctrl-C stopped it), so the next call runs it first."""
    optuna = quiet_optuna()
    from optuna.trial import TrialState

    count = 0
    for trial_id, owner in _running_trial_owners(study, storage):
        host, _, pid = owner.rpartition(":")
        if host != HOST or not pid.isdigit() or (pid_alive(int(pid)) and not (own and int(pid) == os.getpid())):
            continue
        try:
            if storage.set_trial_state_values(trial_id, state=TrialState.FAIL):
                count += 1
                callback = retry_callback(storage)
                if callback is not None:
                    callback(study, storage.get_trial(trial_id))
        except optuna.exceptions.UpdateFinishedTrialError:
            pass  # finished meanwhile (a trial is only ever failed while RUNNING)
    optuna.storages.fail_stale_trials(study)
    return count


def _running_trial_owners(study: Any, storage: Any) -> list[tuple[int, str]]:
    """(trial id, owner attribute or "") of the study's RUNNING trials."""
    from optuna.trial import TrialState

    engine = engine_of(storage)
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
    engine = engine_of(storage)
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
