"""Interrupted work is never passed off as a result (a real SIGINT, as a terminal's Ctrl-C sends).

``ntrailer run`` writes into a hidden folder next to --out and renames it into place only when
every file is written: after a Ctrl-C at any moment --out is exactly what it was before (absent,
or the previous complete run), and no staging folder is left behind.  ``ntrailer tune`` on
Ctrl-C rebuilds its outputs from the storage, says how to resume, and the same command then
finishes the study with every trial exactly once.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ntrailer_sym import staging

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"
TUNE_SPEC = DATA / "tune_tiny.toml"

posix = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="POSIX signals")


def _env(gen_dir: Path) -> dict:
    return dict(os.environ, NTRAILER_GENERATED_DIR=str(gen_dir),
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())} if folder.exists() else {}


def _leftovers(parent: Path) -> list[str]:
    return [p.name for p in parent.iterdir() if ".incomplete-" in p.name or ".replaced-" in p.name]


# ----------------------------------------------------------------------------- the staging folder
def test_commit_replaces_a_previous_run_whole_and_keeps_a_users_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "out"
    with staging.staged_folder(out) as staged:
        (staged / "summary.json").write_text("1")
        (staged / "trajectory.png").write_text("old figure")
        assert not out.exists()  # nothing at --out until the block has finished
    assert _contents(out) == {"summary.json": b"1", "trajectory.png": b"old figure"}
    with staging.staged_folder(out) as staged:  # a run without figures: the old figure must not survive
        (staged / "summary.json").write_text("2")
    assert _contents(out) == {"summary.json": b"2"}
    (out / "notes.txt").write_text("mine")  # the user's own file in --out: kept, run files replaced
    (out / "lyapunov.svg").write_text("stale")
    with staging.staged_folder(out) as staged:
        (staged / "summary.json").write_text("3")
    assert _contents(out) == {"notes.txt": b"mine", "summary.json": b"3"}
    with pytest.raises(RuntimeError), staging.staged_folder(out) as staged:  # a failure: --out untouched
        (staged / "summary.json").write_text("4")
        raise RuntimeError
    assert _contents(out) == {"notes.txt": b"mine", "summary.json": b"3"}
    assert _leftovers(tmp_path) == []


@posix
def test_a_ctrl_c_swallowed_inside_the_block_still_keeps_out_as_it_was(tmp_path):
    # numba's compiler runs Python callbacks from C and drops an exception raised there (printed as
    # "Exception ignored on calling ctypes callback function"): the run goes on to write every file
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        out = tmp_path / "out"
        with pytest.raises(KeyboardInterrupt), staging.staged_folder(out) as staged:
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.5)  # the handler runs here
            except KeyboardInterrupt:
                pass  # swallowed, as inside the compiler's callback
            (staged / "summary.json").write_text("complete-looking")
        assert not out.exists() and _leftovers(tmp_path) == []
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, previous)


def test_the_working_folder_is_never_renamed_and_stale_staging_is_removed(tmp_path, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (work / "summary.json").write_text("old")
    monkeypatch.chdir(work)
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    stale = tmp_path / f".work.incomplete-{int(dead.stdout)}"  # a kill -9 mid-run left it
    stale.mkdir()
    with staging.staged_folder(Path(".")) as staged:
        (staged / "summary.json").write_text("new")
    assert Path.cwd() == work and (work / "summary.json").read_text() == "new"
    assert not stale.exists() and _leftovers(tmp_path) == []


# ----------------------------------------------------------------------------- ntrailer run
@posix
def test_ctrl_c_during_run_leaves_out_as_it_was(cli_kernel_dir, tmp_path):
    env = _env(cli_kernel_dir)
    out = tmp_path / "out"
    base = [sys.executable, "-m", "ntrailer_sym.cli", "run", str(TINY), "--out", str(out), "--plot"]
    first = subprocess.run(base + ["--t-final", "5"], capture_output=True, text=True, env=env, timeout=600)
    assert first.returncode == 0, first.stderr
    assert f"outputs in {out}" in first.stderr  # says where the files went
    before = _contents(out)
    assert {"summary.json", "trajectory.npz", "trajectory.png", "lyapunov.png"} <= set(before)
    rng = random.Random(0)
    interrupted = 0
    # as soon as the staging folder exists (it still has to integrate and draw: interrupted),
    # a random moment while it integrates or writes, then the moment it reports its outputs
    # (the signal lands while it prints, returns or shuts the interpreter down)
    for round_, when in enumerate([0.0, rng.uniform(0.0, 1.0), "outputs"]):
        proc = subprocess.Popen(base + ["--t-final", "40"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, env=env)
        staged = tmp_path / f".out.incomplete-{proc.pid}"
        early = ""
        if when == "outputs":
            for line in proc.stderr:
                early += line
                if "outputs in" in line:
                    break
            time.sleep(0.1)  # it is returning or shutting down (the old entry point died by SIGINT here)
        else:
            deadline = time.monotonic() + 300
            while not staged.exists() and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.01)  # the run has passed every check and is integrating or writing
            time.sleep(when)
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=300)
        stderr = early + stderr
        assert proc.returncode in (0, 130), stderr[-2000:]  # never a death by SIGINT (-2)
        assert _leftovers(tmp_path) == [], round_
        after = _contents(out)
        complete_new = after != before
        if complete_new:  # a new run only ever arrives whole
            summary = json.loads(after["summary.json"])  # whole JSON, and the 40 s run's own
            assert summary["time"] > 5.0 + 1e-9 or summary["outcome"] == "converged"
            assert {"trajectory.npz", "trajectory.png", "velocities.png", "controllers.png",
                    "lyapunov.png"} <= set(after)
            assert f"outputs in {out}" in stderr
        if proc.returncode == 130 and not complete_new:
            interrupted += 1
            assert "nothing partial written" in stderr
            assert "converged" not in stdout and "timeout" not in stdout  # no result line for an unfinished run
        if proc.returncode == 0:
            assert complete_new, f"round {round_}: exit 0 without a new run in --out"
        before = after
    assert interrupted >= 1, "no round was interrupted: the signal came too late every time"


# ----------------------------------------------------------------------------- ntrailer tune
def _finished(db: Path) -> int:
    if not db.exists():
        return 0
    try:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=1) as conn:
            return conn.execute("SELECT COUNT(*) FROM trials WHERE state = 'COMPLETE'").fetchone()[0]
    except sqlite3.Error:
        return 0


@posix
def test_ctrl_c_during_tune_rebuilds_outputs_and_the_same_command_resumes(cli_kernel_dir, tmp_path):
    env = _env(cli_kernel_dir)
    spec = tmp_path / "spec.toml"
    spec.write_text(TUNE_SPEC.read_text().replace('"tune_tiny_scene.toml"', f'"{DATA / "tune_tiny_scene.toml"}"')
                    .replace("trials = 25", "trials = 12"))
    out = tmp_path / "out"
    command = [sys.executable, "-m", "ntrailer_sym.cli", "tune", str(spec), "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 300
    while _finished(out / "study.db") < 3 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 130, (proc.returncode, stderr[-2000:])
    assert "run the same command again to resume" in stderr and str(out) in stderr
    manifest = json.loads((out / "tune.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["trials_running"] == 0
    done = manifest["trials_done"]
    assert 3 <= done < 12
    with open(out / "trials.csv", newline="") as f:
        assert len({row["trial"] for row in csv.DictReader(f)}) == done  # rebuilt from the storage
    assert (out / "best.toml").exists() and (out / "history.png").exists()

    again = subprocess.run(command, capture_output=True, text=True, env=env, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    manifest = json.loads((out / "tune.json").read_text())
    assert manifest["status"] == "complete" and manifest["trials_done"] == 12
    with sqlite3.connect(out / "study.db") as conn:
        states = dict(conn.execute("SELECT state, COUNT(*) FROM trials GROUP BY state").fetchall())
    assert states.get("COMPLETE") == 12 and "RUNNING" not in states and "WAITING" not in states
    with open(out / "trials.csv", newline="") as f:
        trials = [row["trial"] for row in csv.DictReader(f)]
    assert len(trials) == len(set(trials)) == 12


def test_ctrl_c_while_tune_loads_its_kernels_says_how_to_resume(tmp_path, monkeypatch, capsys):
    from ntrailer_sym.tune import run_tune
    from ntrailer_sym.tune import study as tune_study

    def interrupted(*args, **kwargs):  # Ctrl-C during the first compile of a scene's shape
        raise KeyboardInterrupt

    monkeypatch.setattr(tune_study, "prepare_kernels", interrupted)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_tune(TUNE_SPEC, out, trials=3, progress=False)
    err = capsys.readouterr().err
    assert "tune interrupted while loading the kernels: 0 of 3 trials finished" in err
    assert "run the same command again to resume" in err and str(out) in err
    assert not (out / "tune.json").exists() and not (out / "best.toml").exists()  # nothing passed off as a result
