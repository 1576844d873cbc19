"""Run many independent tasks in parallel: in this process, a process pool or a Dask cluster.

``execute`` is generic over the task function, so sweeps, tune trials and the fields
benchmark share one implementation of the hard parts:

- tasks are pulled lazily from an iterable, with a bounded window in flight, so millions
  of tasks cost no memory up front (and a tune study can ask for trials as slots free up);
- results come back to the caller's ``emit`` in completion order, in the calling process;
- a task whose worker process dies (segfault, OOM killer, ``os._exit``) is retried alone in
  a fresh pool, so only the task that kills its worker gets the ``failed`` stand-in result;
- Ctrl-C: while tasks run, SIGINT only sets a flag (``Interrupts``); the executor then
  emits every result that has already arrived, stops the workers and joins them, and only
  then raises ``KeyboardInterrupt``.  Nothing is interrupted half-way: no half-written row,
  no pool torn down from inside its own bookkeeping, no thread left running at exit.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

from .errors import SweepError

EXECUTORS = ("process", "dask", "serial")
POLL = 0.1  # s between checks for Ctrl-C while waiting for results
JOIN_TIMEOUT = 10.0  # s to wait for stopped workers before killing them

T = TypeVar("T")
_END = object()


class Interrupts:
    """SIGINT handling of the process that runs the executors (a context manager).

    Inside it, SIGINT sets ``requested``; it raises ``KeyboardInterrupt`` at once only within
    an ``interruptible()`` block (preparation, a serial task) and only outside numba's and
    llvmlite's compiler, which calls back into Python from C (ctypes): an exception raised
    there is printed and swallowed, the Ctrl-C is lost and the compiler's state half-built.
    Everywhere else the interrupt waits for the next ``check()`` (or the end of the block).
    It is delivered once, so clean-up code (closing the table, the manifest) always runs to
    its end.  Outside the main thread it does nothing (signals go to the main thread only).
    """

    def __init__(self) -> None:
        self.requested = 0
        self._open = 0
        self._delivered = False
        self._previous: Any = None
        self._installed = False

    def __enter__(self) -> Interrupts:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
            self._installed = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self._installed:
            signal.signal(signal.SIGINT, self._previous)
            self._installed = False

    def _handle(self, signum: int, frame: Any) -> None:
        self.requested += 1
        if self._open and not self._delivered and not _in_compiler(frame):
            raise KeyboardInterrupt  # marked delivered when it leaves the interruptible block

    @contextlib.contextmanager
    def interruptible(self, *, check_on_exit: bool = True) -> Iterator[None]:
        """A block that Ctrl-C may interrupt at once (it holds nothing that must be finished).
        ``check_on_exit=False`` leaves a deferred interrupt to the caller's next ``check()``
        (e.g. after the block's result has been recorded)."""
        self.check()
        self._open += 1
        try:
            yield
        except KeyboardInterrupt:
            self._delivered = True
            raise
        finally:
            self._open -= 1
        if check_on_exit:
            self.check()

    def check(self) -> None:
        """Raise ``KeyboardInterrupt`` (once) if Ctrl-C was pressed."""
        if self.requested and not self._delivered:
            self._delivered = True
            raise KeyboardInterrupt


_COMPILER_PARTS = (f"{os.sep}numba{os.sep}", f"{os.sep}llvmlite{os.sep}")


def _in_compiler(frame: Any, depth: int = 200) -> bool:
    """Is Python running numba's or llvmlite's code (anywhere up the stack) right now?"""
    while frame is not None and depth > 0:
        name = frame.f_code.co_filename
        if any(part in name for part in _COMPILER_PARTS):
            return True
        frame, depth = frame.f_back, depth - 1
    return False


def default_workers() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def execute(function: Callable[[T], Any], tasks: Iterable[T], emit: Callable[[T, Any], None], *,
            failed: Callable[[T, str], Any], executor: str = "process", workers: int = 1,
            scheduler: str | None = None, setup: Callable[..., None] | None = None, setup_args: tuple = (),
            window: int | None = None, interrupts: Interrupts | None = None,
            split: Callable[[T], list[T]] | None = None) -> None:
    """Run ``function(task)`` for every task and hand each result to ``emit(task, result)``.

    ``function`` and ``setup`` must be module-level (picklable) functions; ``setup(*setup_args)``
    prepares each worker process once (process pool: its initializer; Dask: before every task,
    so it must be idempotent and cheap; serial: once here).  ``failed(task, message)`` makes
    the stand-in result of a task that produced none (its worker died, its result could not
    be returned).  ``window`` bounds the tasks in flight (default 4 per worker; a study that
    learns from finished trials passes ``workers``).  ``executor``: "serial", "process"
    (fork on Linux, so workers inherit what this process compiled) or "dask" (``scheduler``
    address, else a local cluster of ``workers`` processes).  Ctrl-C: see ``Interrupts``;
    pass the caller's own to keep it in force around the call.  ``split(task)``: the smaller
    tasks a task of several parts stands for (a batch of runs); a task that kills its worker even
    when run alone is then retried as those parts, one at a time, so only the part that kills
    its worker gets the stand-in result (process executor).
    """
    if executor not in EXECUTORS:
        raise SweepError(f"--executor: must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    workers = max(1, int(workers))
    window = max(1, window if window is not None else max(2, 4 * workers))
    own = interrupts is None
    guard = interrupts if interrupts is not None else Interrupts()
    with guard if own else contextlib.nullcontext(guard):
        if executor == "serial":
            _execute_serial(function, tasks, emit, failed, setup, setup_args, guard)
        elif executor == "process":
            _execute_process(function, tasks, emit, failed, workers, setup, setup_args, window, guard, split)
        else:
            _execute_dask(function, tasks, emit, failed, workers, scheduler, setup, setup_args, window, guard)


# ---------------------------------------------------------------------------- serial
def _execute_serial(function: Callable, tasks: Iterable, emit: Callable, failed: Callable,
                    setup: Callable | None, setup_args: tuple, guard: Interrupts) -> None:
    if setup is not None:
        setup(*setup_args)
    for task in tasks:
        with guard.interruptible(check_on_exit=False):  # a finished task is recorded first
            try:
                result = function(task)
            except Exception as err:  # noqa: BLE001 - the task's failure is its result
                result = failed(task, f"{type(err).__name__}: {err}")
        emit(task, result)
        guard.check()


# ---------------------------------------------------------------------------- process pool
def _init_worker(parent: int, setup: Callable | None, setup_args: tuple) -> None:
    """Process-pool initializer: leave Ctrl-C to the parent, die with it, then ``setup``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # pragma: no cover
            pass
        if os.getppid() != parent:  # the parent died before prctl took effect
            os._exit(1)
    if setup is not None:
        setup(*setup_args)


def _stop_pool(pool: Any) -> None:
    """Stop a pool now: cancel queued tasks, terminate its workers, join everything."""
    processes = list(getattr(pool, "_processes", {}).values())
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.terminate()
    pool.shutdown(wait=False, cancel_futures=True)
    manager = getattr(pool, "_executor_manager_thread", None)
    if manager is not None:
        manager.join(JOIN_TIMEOUT)
    for proc in processes:
        with contextlib.suppress(Exception):
            proc.join(JOIN_TIMEOUT)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


def _execute_process(function: Callable, tasks: Iterable, emit: Callable, failed: Callable, workers: int,
                     setup: Callable | None, setup_args: tuple, window: int, guard: Interrupts,
                     split: Callable | None = None) -> None:
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool

    method = "fork" if "fork" in mp.get_all_start_methods() and sys.platform.startswith("linux") else "spawn"
    ctx = mp.get_context(method)
    source = iter(tasks)
    exhausted = False
    suspects: deque = deque()  # tasks in flight when a worker died: retried one at a time
    while True:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(os.getpid(), setup, setup_args))
        pending: dict[Any, Any] = {}
        broken = False
        try:
            alone: set = set()  # the future of a suspect running alone (until it is done)
            while not broken:
                guard.check()
                isolating = bool(suspects) or bool(alone)
                if isolating:
                    if not pending:
                        task = suspects.popleft()
                        fut = pool.submit(function, task)
                        pending[fut] = task
                        alone = {fut}
                else:
                    while len(pending) < window and not exhausted:
                        task = next(source, _END)
                        if task is _END:
                            exhausted = True
                            break
                        pending[pool.submit(function, task)] = task
                if not pending:
                    break
                done, _ = wait(list(pending), timeout=POLL, return_when=FIRST_COMPLETED)
                for fut in done:
                    task = pending.pop(fut)
                    was_alone = fut in alone  # (a slow suspect can die after many polls)
                    alone.discard(fut)
                    try:
                        result = fut.result()
                    except BrokenProcessPool:
                        parts = split(task) if (was_alone and split is not None) else []
                        if len(parts) > 1:  # a batch that kills its worker alone: its parts, one at a time
                            suspects.extendleft(reversed(parts))
                        elif was_alone:
                            emit(task, failed(task, "worker process died while running this task"))
                        else:
                            suspects.append(task)
                        broken = True
                        continue
                    except Exception as err:  # noqa: BLE001 - e.g. a result that cannot be pickled
                        result = failed(task, f"{type(err).__name__}: {err}")
                    emit(task, result)
            if broken:
                suspects.extend(pending.values())
                pending.clear()
        except BaseException:
            _drain(pending, emit, failed)
            _stop_pool(pool)
            raise
        if broken:
            _stop_pool(pool)
            continue
        pool.shutdown(wait=True)
        return


def _drain(pending: dict, emit: Callable, failed: Callable) -> None:
    """Emit the results that have already arrived (a finished task is never lost)."""
    for fut, task in list(pending.items()):
        if fut.done() and not fut.cancelled():
            pending.pop(fut)
            try:
                result = fut.result()
            except Exception:  # noqa: BLE001 - a lost result: the task runs again on resume
                continue
            with contextlib.suppress(Exception):
                emit(task, result)


# ---------------------------------------------------------------------------- Dask
def _dask_call(function: Callable, setup: Callable | None, setup_args: tuple, task: Any) -> Any:
    if setup is not None:
        setup(*setup_args)
    return function(task)


def _execute_dask(function: Callable, tasks: Iterable, emit: Callable, failed: Callable, workers: int,
                  scheduler: str | None, setup: Callable | None, setup_args: tuple, window: int,
                  guard: Interrupts) -> None:
    try:
        from distributed import Client, LocalCluster
        from distributed import wait as dask_wait
    except ImportError:
        raise SweepError("--executor dask: the 'distributed' package is not installed "
                         "(pip install 'dask[distributed]')") from None
    import logging

    cluster = None
    try:
        if scheduler:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as err:
                raise SweepError(f"--scheduler {scheduler}: cannot connect to the Dask scheduler: {err}") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                                   dashboard_address=None, silence_logs=logging.ERROR)
            client = Client(cluster)
        try:
            slots = max(1, sum(client.nthreads().values()))
            [args_future] = client.scatter([setup_args], broadcast=True, hash=False)
            source = iter(tasks)
            exhausted = False
            pending: dict[Any, Any] = {}
            limit = max(window, 2 * slots) if scheduler else window
            try:
                while True:
                    guard.check()
                    while len(pending) < limit and not exhausted:
                        task = next(source, _END)
                        if task is _END:
                            exhausted = True
                            break
                        pending[client.submit(_dask_call, function, setup, args_future, task, pure=False)] = task
                    if not pending:
                        break
                    try:
                        done, _ = dask_wait(list(pending), timeout=POLL, return_when="FIRST_COMPLETED")
                    except TimeoutError:
                        continue
                    for fut in done:
                        task = pending.pop(fut)
                        try:
                            result = fut.result()
                        except Exception as err:  # noqa: BLE001 - e.g. KilledWorker
                            result = failed(task, f"{type(err).__name__}: {err}")
                        fut.release()
                        emit(task, result)
            except BaseException:
                for fut, task in list(pending.items()):
                    if fut.status == "finished":
                        with contextlib.suppress(Exception):
                            emit(task, fut.result())
                client.cancel(list(pending))
                raise
        finally:
            client.close()
    finally:
        if cluster is not None:
            cluster.close()
