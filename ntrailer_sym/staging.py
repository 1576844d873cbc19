"""An output folder written whole or not at all.

``ntrailer run`` writes its files into a hidden folder next to ``--out`` and renames it into
place only when every file is written, so an interrupted or failed run leaves ``--out`` as it
was (absent, or the previous complete run) and never a half-written folder that looks like a
result.  A folder left behind by a killed process (``kill -9``) is hidden, named
``.NAME.incomplete-PID``, and removed by the next run into the same ``--out``.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import threading
from collections.abc import Iterator
from pathlib import Path

# What a previous run may have left in --out: an existing folder holding only such files is
# swapped whole; one holding anything else (a user's own files) keeps them, and only these are
# replaced (the new run's files) or removed (files of the previous run the new one did not write).
RUN_OUTPUT = re.compile(r"^(trajectory\.npz|summary\.json|[A-Za-z0-9_.-]+\.(png|svg|pdf|gif|mp4))$")


def pid_alive(pid: int) -> bool:
    """Is process ``pid`` of this machine still running (signal 0 reaches it, or it is another user's)?"""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_stale(out: Path) -> None:
    """Hidden staging folders of ``out`` whose process is gone (a kill -9 mid-run)."""
    prefix = f".{out.name}.incomplete-"
    try:
        entries = list(out.parent.iterdir())
    except OSError:
        return
    for entry in entries:
        pid = entry.name.removeprefix(prefix)
        if entry.name.startswith(prefix) and pid.isdigit() and not pid_alive(int(pid)) and entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)


@contextlib.contextmanager
def _no_interrupt() -> Iterator[None]:
    """Defer Ctrl-C while the staged files are moved into place (a few renames)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    pending: list[int] = []
    previous = signal.signal(signal.SIGINT, lambda signum, frame: pending.append(signum))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    if pending:
        raise KeyboardInterrupt


@contextlib.contextmanager
def _interrupts_noted() -> Iterator[list[int]]:
    """Ctrl-C raises KeyboardInterrupt as usual and is also noted, so that one swallowed on the
    way (numba's compiler calls back into Python from C, where an exception is printed and
    dropped) still keeps the folder from being committed. A Ctrl-C the process ignores (a
    background job) stays ignored."""
    seen: list[int] = []
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGINT) in (signal.SIG_IGN, None):
        yield seen
        return

    def note(signum: int, frame: object) -> None:
        seen.append(signum)
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGINT, note)
    try:
        yield seen
    finally:
        signal.signal(signal.SIGINT, previous)


def _swappable(folder: Path) -> bool:
    """Only a previous run's files in it, and not the working folder (renaming that would
    leave the user's shell in a deleted folder)."""
    try:
        if folder.samefile(Path.cwd()):
            return False
    except OSError:
        return False
    return all(entry.is_file() and RUN_OUTPUT.match(entry.name) for entry in folder.iterdir())


def commit(staged: Path, out: Path) -> None:
    """Put the complete folder ``staged`` in place of ``out``."""
    with _no_interrupt():
        if not out.exists():
            staged.rename(out)
            return
        if _swappable(out):  # a previous run's folder: swapped whole
            old = out.parent / f".{out.name}.replaced-{os.getpid()}"
            out.rename(old)
            staged.rename(out)
            shutil.rmtree(old, ignore_errors=True)
            return
        # a folder with the user's own files in it: those stay; the previous run's files go
        for entry in out.iterdir():
            if entry.is_file() and RUN_OUTPUT.match(entry.name) and not (staged / entry.name).exists():
                entry.unlink()
        for entry in staged.iterdir():
            entry.replace(out / entry.name)
        staged.rmdir()


@contextlib.contextmanager
def staged_folder(out: Path) -> Iterator[Path]:
    """A fresh folder next to ``out`` to write into; renamed to ``out`` when the block ends
    normally, removed when it raises or a Ctrl-C came during it (even one swallowed inside)."""
    out = Path(os.path.abspath(out))
    out.parent.mkdir(parents=True, exist_ok=True)
    _remove_stale(out)
    staged = out.parent / f".{out.name}.incomplete-{os.getpid()}"
    if staged.exists():
        shutil.rmtree(staged)
    staged.mkdir()
    try:
        with _interrupts_noted() as interrupts:
            yield staged
            if interrupts:  # a Ctrl-C something swallowed: the files may be whole, the run was stopped
                raise KeyboardInterrupt
            commit(staged, out)
    finally:
        if staged.exists():
            shutil.rmtree(staged, ignore_errors=True)
