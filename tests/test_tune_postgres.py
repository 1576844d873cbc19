"""ntrailer tune on a real PostgreSQL server (slow tier, `make test-servers`; docs/distributed.md).

Two `ntrailer tune` processes, as on two machines (each its own output folder), share one
study through ``--storage postgresql://...``; one is killed with SIGKILL while a trial of
its own is in flight.  The study must end with exactly N finished trials (the workers share
a PostgreSQL advisory lock), the killed trial failed and run again once with the same
parameters, no trial counted twice, and the outputs equal to what the server's own tables
say (read with plain SQL) and to the outputs rebuilt from the storage by another call.
"""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
import servers

from ntrailer_sym import runner, scenario

optuna = pytest.importorskip("optuna")

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork and PR_SET_PDEATHSIG are Linux")]

DATA = Path(__file__).parent / "data"
TINY = DATA / "tune_tiny_scene.toml"
TINY_SPEC = DATA / "tune_tiny.toml"  # study "tiny_ellipse", one float parameter
ROOT = Path(__file__).resolve().parent.parent
N = 10
DELAY = 0.4  # s added to every trial, so one is surely in flight when the kill comes

# `ntrailer tune` itself (cli.main), each trial made DELAY s slower
TUNE = """
import sys, time
from ntrailer_sym import cli
from ntrailer_sym.tune import evaluate, study
original = evaluate.evaluate
def slow(*args, **kwargs):
    time.sleep({delay})
    return original(*args, **kwargs)
evaluate.evaluate = study.evaluate = slow  # the trial loop (tune.study) calls its own imported name
sys.exit(cli.main(sys.argv[1:]))
"""


@pytest.fixture(scope="module")
def postgres():
    server = servers.start_postgres()
    yield server
    server.stop()


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    """Kernels of the tiny shape compiled once into a folder the subprocesses load them from."""
    gen = tmp_path_factory.mktemp("generated")
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(gen)
    try:
        runner.run(scenario.load(TINY))
    finally:
        if old is None:
            os.environ.pop("NTRAILER_GENERATED_DIR", None)
        else:
            os.environ["NTRAILER_GENERATED_DIR"] = old
    return dict(os.environ, NTRAILER_GENERATED_DIR=str(gen),
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _sql(url: str, query: str, *args) -> list[tuple]:
    psycopg = pytest.importorskip("psycopg")  # the servers extra (make test-servers)

    with psycopg.connect(url) as conn, conn.cursor() as cur:
        cur.execute(query, args)
        return cur.fetchall()


def _states(url: str) -> dict[str, int]:
    try:
        return dict(_sql(url, "SELECT state::text, COUNT(*) FROM trials GROUP BY state"))
    except Exception:  # noqa: BLE001 - the schema is being created right now
        return {}


def _trials_of(url: str, pid: int, state: str) -> list[int]:
    """Numbers of the trials of process ``pid`` in ``state`` with their parameter written;
    RUNNING ones only once they have run at least 0.1 s (well inside their DELAY)."""
    try:
        rows = _sql(url, "SELECT t.number FROM trials t JOIN trial_user_attributes a ON a.trial_id = t.trial_id "
                         "AND a.key = 'worker' JOIN trial_params p ON p.trial_id = t.trial_id "
                         "WHERE t.state::text = %s AND a.value_json LIKE %s AND (t.state::text <> 'RUNNING' "
                         "OR t.datetime_start < (now() at time zone 'utc') - interval '0.1 second')",
                    state, f'%:{pid}"')
    except Exception:  # noqa: BLE001 - the schema is being created right now
        return []
    return [r[0] for r in rows]


def test_two_tune_processes_on_postgresql_survive_a_kill_9(postgres, env, tmp_path):
    url = postgres.url
    script = tmp_path / "tune.py"
    script.write_text(TUNE.format(delay=DELAY))
    outs = [tmp_path / "machine_a", tmp_path / "machine_b"]
    procs = [subprocess.Popen([sys.executable, str(script), "tune", str(TINY_SPEC), "--out", str(out), "--trials",
                               str(N), "--storage", url, "--no-progress"], env=env, stderr=subprocess.PIPE,
                              stdout=subprocess.PIPE) for out in outs]
    victim, survivor = procs
    deadline = time.monotonic() + 300
    while True:  # kill once the victim has finished a trial and has another in flight
        assert victim.poll() is None and survivor.poll() is None, \
            (victim.stderr.read() if victim.poll() is not None else survivor.stderr.read()).decode()
        assert time.monotonic() < deadline, "no trial of the victim in flight within 300 s"
        if _trials_of(url, victim.pid, "COMPLETE"):
            killed = _trials_of(url, victim.pid, "RUNNING")
            if killed:
                break
        time.sleep(0.02)
    victim.send_signal(signal.SIGKILL)
    assert victim.wait(timeout=30) == -signal.SIGKILL
    out, err = survivor.communicate(timeout=300)
    assert survivor.returncode == 0, err.decode()
    assert f"tune tiny_ellipse: {N} trials" in out.decode()

    study = optuna.load_study(study_name="tiny_ellipse", storage=url)
    State = optuna.trial.TrialState
    complete = [t for t in study.trials if t.state == State.COMPLETE]
    failed = [t for t in study.trials if t.state == State.FAIL]
    assert len(complete) == N  # exactly N, though two processes asked for trials until N
    assert not [t for t in study.trials if t.state in (State.RUNNING, State.WAITING, State.PRUNED)]
    # the victim's trial in flight (no other of its trials can have been in flight) failed ...
    assert [t.number for t in failed] == killed
    (dead,) = failed
    assert dead.user_attrs["worker"].endswith(f":{victim.pid}")
    # ... and was run again once, by the survivor, with the same parameters
    (again,) = [t for t in complete if t.system_attrs.get("failed_trial") == dead.number]
    assert again.params == dead.params and again.user_attrs["worker"].endswith(f":{survivor.pid}")
    params = [json.dumps(t.params, sort_keys=True) for t in complete]
    assert len(set(params)) == N  # no trial counted twice
    owners = {t.user_attrs["worker"].rsplit(":", 1)[1] for t in complete}
    assert owners == {str(victim.pid), str(survivor.pid)}  # both processes ran trials of the one study

    # the server's own tables, read with plain SQL, against the survivor's trials table
    stored = {number: (value, internal) for number, value, internal in _sql(
        url, "SELECT t.number, v.value, p.param_value FROM trials t JOIN trial_values v ON v.trial_id = t.trial_id "
             "JOIN trial_params p ON p.trial_id = t.trial_id WHERE t.state = 'COMPLETE'")}
    assert len(stored) == N and _states(url) == {"COMPLETE": N, "FAIL": 1}
    with open(outs[1] / "trials.csv") as f:
        table = list(csv.DictReader(f))
    assert {int(r["trial"]) for r in table} == set(stored)
    for r in table:
        value, internal = stored[int(r["trial"])]
        assert float(r["objective"]) == pytest.approx(value, rel=1e-12)
        assert float(r["ellipses[0].centre[1]"]) == pytest.approx(internal, rel=1e-12)
    manifest = json.loads((outs[1] / "tune.json").read_text())
    assert manifest["trials_done"] == N and manifest["status"] == "complete" and manifest["storage"] == url

    # another call on the finished study runs nothing and rebuilds the same outputs from the storage
    rebuilt = tmp_path / "rebuilt"
    again_run = subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", "tune", str(TINY_SPEC), "--out",
                                str(rebuilt), "--trials", str(N), "--storage", url, "--no-progress"], env=env,
                               capture_output=True, text=True, timeout=300)
    assert again_run.returncode == 0, again_run.stderr
    assert f"({0} this call" in again_run.stdout
    assert (rebuilt / "trials.csv").read_text() == (outs[1] / "trials.csv").read_text()
    # the same scenario (its header comment says when it was written)
    assert tomllib.loads((rebuilt / "best.toml").read_text()) == tomllib.loads((outs[1] / "best.toml").read_text())
    assert json.loads((rebuilt / "tune.json").read_text())["best"] == manifest["best"]
