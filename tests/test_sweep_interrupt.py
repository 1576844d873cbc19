"""Ctrl-C ends a sweep cleanly at any moment: exit 130, every finished row kept, resumable.

Each round starts ``ntrailer sweep`` on the same folder and sends SIGINT at a random moment
after the sweep has begun (kernel loading and compilation, the pool starting, runs in
flight, the pool shutting down, the Parquet copy), sometimes to the whole process group as
a terminal does, sometimes twice.  After every round the table must be intact (whole lines,
the right cells, no repeated run) and the manifest must say why it stopped; at the end a
plain resume must finish the sweep with every run exactly once.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ntrailer_sym import sweep

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"
ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals and process groups")


def shared_kernel_dir() -> Path:
    """Kernels for the tiny test shape: the user cache's on-demand folder, where every test file
    loads it (conftest ``kernel_dir``), so it is generated and compiled once per machine."""
    from ntrailer_sym import resources

    return resources.user_cache_dir()


def warm_kernels(tmp: Path) -> dict:
    """An environment for ``ntrailer`` subprocesses whose tiny-shape kernels are compiled."""
    gen = shared_kernel_dir()
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(gen)
    try:
        spec = tmp / "warm.toml"
        spec.write_text(f'base = "{TINY}"\n[run]\nt_final = 1.0\n[[axes]]\nfield = "convergence.delta1"\n'
                        'values = [5.0]\n')
        sweep.run_sweep(spec, tmp / "warm", workers=1, executor="serial", progress=False)
    finally:
        if old is None:
            os.environ.pop("NTRAILER_GENERATED_DIR", None)
        else:
            os.environ["NTRAILER_GENERATED_DIR"] = old
    return dict(os.environ, NTRAILER_GENERATED_DIR=str(gen),
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    return warm_kernels(tmp_path_factory.mktemp("warm"))


def _spec(tmp_path: Path, runs: int) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(f'base = "{TINY}"\n' + textwrap.dedent(f"""
        [run]
        t_final = 30.0
        workers = 2
        [[axes]]
        field = "convergence.delta1"
        range = {{start = 2.0, stop = 8.0, num = {runs // 2}}}
        [[axes]]
        field = "start.position[1]"
        values = [0.0, -8.0]            # -8.0: an error row (the start touches the segment)
    """))
    return path


def _status(out: Path) -> str | None:
    try:
        return json.loads((out / "sweep.json").read_text()).get("status")
    except (OSError, ValueError):
        return None


def _rows(out: Path) -> int:
    try:
        return (out / "results.csv").read_bytes().count(b"\n") - 1
    except OSError:
        return 0


def _check_table(out: Path, columns: tuple[str, ...], valid: set[str]) -> list[str]:
    """The table is whole: header, complete lines of the right width, no repeated run."""
    raw = (out / "results.csv").read_bytes()
    assert raw.endswith(b"\n"), "a line was cut short"
    lines = raw.decode("utf-8").split("\n")[:-1]
    rows = list(csv.reader(lines))
    assert tuple(rows[0]) == columns
    ids = [r[0] for r in rows[1:]]
    assert all(len(r) == len(columns) for r in rows[1:])
    assert len(ids) == len(set(ids)), "a run was written twice"
    assert set(ids) <= valid
    table = sweep.ResultsTable(out / "results.csv", columns)  # nothing for the reader to repair
    table.close()
    assert table.repaired == 0
    return ids


def _interrupt_rounds(tmp_path: Path, env: dict, rounds: int, runs: int, seed: int, window: int = 0) -> dict:
    """``window``: the row counts the rounds wait for are drawn from it (default: ``runs``)."""
    window = window or runs
    spec = _spec(tmp_path, runs)
    out = tmp_path / "out"
    parsed = sweep.load_spec(spec)
    valid = {r.run_id for r in parsed.runs()}
    assert len(valid) == runs
    rng = random.Random(seed)
    seen: dict[str, int] = {}
    command = [sys.executable, "-m", "ntrailer_sym.cli", "sweep", str(spec), "--out", str(out), "--no-progress"]
    for k in range(rounds):
        before = _status(out)
        rows_before = _rows(out)
        if out.exists():
            (out / "sweep.json").unlink(missing_ok=True)  # so that "running" below is this round's
        proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                start_new_session=True)
        deadline = time.monotonic() + 120
        while _status(out) is None and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)  # the spec is valid and the table open: the sweep has begun
        # when to interrupt, measured in progress rather than seconds, so that the rounds really
        # interrupt mid-sweep however fast this machine runs them: at once (preparation, pool
        # start), or once a random number of rows is in the table, plus a random short delay
        rows_wanted = rng.choice([0, 0, rng.randrange(1, window // 16), rng.randrange(window // 16, window // 8)])
        while _rows(out) < rows_before + rows_wanted and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.002)
        delay = rng.choice([0.0, rng.uniform(0, 0.05), rng.uniform(0, 0.2)])
        time.sleep(delay)
        group = rng.random() < 0.5
        twice = rng.random() < 0.25
        try:
            for _ in range(2 if twice else 1):
                if group:
                    os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: workers get it too
                else:
                    proc.send_signal(signal.SIGINT)
                time.sleep(0.05)
        except ProcessLookupError:
            pass  # it had already finished
        try:
            rc = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            raise AssertionError(f"round {k}: the sweep did not stop within 60 s of Ctrl-C") from None
        err = proc.stderr.read().decode()
        status = _status(out)
        where = (f"round {k} (after {rows_wanted} rows + {delay:.2f} s, group {group}, twice {twice}, "
                 f"before {before}): rc {rc}\n{err}")
        assert "Traceback" not in err and "Fatal Python error" not in err, where
        if status == "complete":  # the signal came after the last run (or during exit)
            assert rc in (0, 130, -signal.SIGINT), where
        else:
            assert rc == 130, where
            assert status == "interrupted", where
            assert "run the same command again to resume" in err, where
        _check_table(out, parsed.columns, valid)
        seen[str(status)] = seen.get(str(status), 0) + 1
    done = subprocess.run(command, env=env, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()
    ids = _check_table(out, parsed.columns, valid)
    assert sorted(ids) == sorted(valid), "a run was lost"
    assert _status(out) == "complete"
    return seen


def test_ctrl_c_at_random_moments_leaves_a_resumable_table(tmp_path, env):
    # 8 rounds of the random moments (test_ctrl_c_stress_long, under -m slow, runs 40)
    seen = _interrupt_rounds(tmp_path, env, rounds=8, runs=240, seed=1)
    assert seen.get("interrupted", 0) >= 4, seen  # most rounds really were interrupted mid-sweep


@pytest.mark.slow
def test_ctrl_c_stress_long(tmp_path, env):
    # rounds that wait for rows of a 600-run window, in a sweep their 40 rounds cannot finish
    seen = _interrupt_rounds(tmp_path, env, rounds=40, runs=2400, seed=2, window=600)
    assert seen.get("interrupted", 0) >= 25, seen


def test_interrupts_wait_outside_the_compiler_and_come_once():
    """The guard raises at once in an interruptible block, but never inside numba's or
    llvmlite's code (C callbacks swallow exceptions there): it raises at the block's end
    instead; elsewhere it waits for check(); and it is delivered only once."""
    before = signal.getsignal(signal.SIGINT)  # Python's default, or SIG_IGN when started in the background
    ns: dict = {}
    fake = f"{os.sep}site-packages{os.sep}numba{os.sep}fake_compiler.py"
    exec(compile("import signal\ndef compile_step():\n    signal.raise_signal(signal.SIGINT)\n    return 'compiled'\n",
                 fake, "exec"), ns)
    with sweep.Interrupts() as guard:
        finished = []
        with pytest.raises(KeyboardInterrupt):
            with guard.interruptible():
                finished.append(ns["compile_step"]())  # not interrupted inside the compiler ...
        assert finished == ["compiled"]  # ... but right after it
        guard.check()  # delivered already: no second KeyboardInterrupt
    with sweep.Interrupts() as guard:
        with pytest.raises(KeyboardInterrupt):
            with guard.interruptible():
                signal.raise_signal(signal.SIGINT)
                pytest.fail("not interrupted")
    with sweep.Interrupts() as guard:
        signal.raise_signal(signal.SIGINT)  # outside an interruptible block: only noted
        assert guard.requested == 1
        with pytest.raises(KeyboardInterrupt):
            guard.check()
        signal.raise_signal(signal.SIGINT)
        guard.check()
    assert signal.getsignal(signal.SIGINT) is before  # restored
