"""ntrailer sweep on a Dask cluster of separate OS processes (slow tier, `make test-servers`;
docs/distributed.md).

A scheduler and two single-threaded workers (no nanny) run as their own processes on
127.0.0.1; `ntrailer sweep --executor dask --scheduler ADDRESS` runs a 30-run sweep on them
twice: once undisturbed, once with one worker killed by SIGKILL mid-sweep.  The second
table must hold the same rows (no run lost, none twice), and each worker must have imported
each kernel module and loaded or compiled each kernel once, whatever the number of runs and
sweeps it served.  A preload module on the workers makes each run 0.15 s slower (so the kill
lands mid-sweep) and counts what the worker imports and compiles.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import servers

from ntrailer_sym import runner, scenario

pytestmark = pytest.mark.slow

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"
ROOT = Path(__file__).resolve().parent.parent
RUNS = 30
SPEC = f"""
base = "{TINY}"
[overrides]
"integration.t_final" = 30.0
[[axes]]
field = "convergence.delta1"
values = [1.0, 1.4, 1.8, 2.2, 2.6, 3.0, 3.4, 3.8, 4.2, 4.6]  # all converge in ~1,000 steps
[[axes]]
field = "start.position[1]"
values = [0.0, -1.0, -2.0]
"""
# loaded by every worker (dask worker --preload FILE): slower runs, and what the worker loads
PROBE = '''
import sys
import time
import types

# distributed imports a preload file more than once (and reloads it): patch only the first time
STATE = sys.modules.setdefault("ntrailer_probe_state", types.ModuleType("ntrailer_probe_state"))
if not hasattr(STATE, "imports"):
    import ntrailer_sym.kernels as kernels
    import ntrailer_sym.sweep.worker as worker

    STATE.imports = []  # generated kernel modules imported by this worker process
    _import, _run = kernels.import_module_file, worker.run_task

    def import_module_file(path):
        module = _import(path)
        STATE.imports.append(module)
        return module

    def run_task(run):
        time.sleep({delay})
        return _run(run)

    kernels.import_module_file = import_module_file
    worker.run_task = run_task


def report(dask_worker):
    """pid, tasks run, modules imported, kernels (numba dispatchers) in them, those called from
    Python, their signatures, loads from numba's cache and compilations in this process."""
    import os
    from numba.core.registry import CPUDispatcher

    seen = [v for m in STATE.imports for v in vars(m).values() if isinstance(v, CPUDispatcher)]
    return {{"pid": os.getpid(), "tasks": dask_worker.state.executed_count, "modules": len(STATE.imports),
            "kernels": len(seen), "called": sum(1 for d in seen if d.signatures),
            "signatures": sum(len(d.signatures) for d in seen),
            "cache_loads": sum(sum(d.stats.cache_hits.values()) for d in seen),
            "compiled": sum(sum(d.stats.cache_misses.values()) for d in seen)}}
'''
SAME = ("run_id", "convergence.delta1", "start.position[1]", "outcome", "time_to_converge", "final_distance",
        "min_barrier", "min_clearance", "path_length", "steps_accepted", "steps_rejected", "sim_time", "message")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """Kernels of the tiny shape compiled into a kernel folder first (numba's cache), then
    the cluster, whose workers load them from there."""
    tmp = tmp_path_factory.mktemp("dask")
    gen = tmp / "generated"
    gen.mkdir()
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(gen)
    try:
        runner.run(scenario.load(TINY))
    finally:
        if old is None:
            os.environ.pop("NTRAILER_GENERATED_DIR", None)
        else:
            os.environ["NTRAILER_GENERATED_DIR"] = old
    probe = tmp / "ntrailer_probe.py"
    probe.write_text(PROBE.format(delay=0.15))
    env = dict(os.environ, NTRAILER_GENERATED_DIR=str(gen),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    started = servers.start_dask(2, tmp / "logs", env, preload=probe)
    yield started, env, tmp
    started.stop()


def _sweep(cluster, env: dict, spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "ntrailer_sym.cli", "sweep", str(spec), "--out", str(out),
                             "--executor", "dask", "--scheduler", cluster.address, "--no-progress"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


def _reports(client) -> dict[str, dict]:
    return client.run(lambda dask_worker: __import__("ntrailer_probe").report(dask_worker))


def test_sweep_survives_a_killed_worker_and_compiles_once_per_worker(cluster):
    from distributed import Client

    started, env, tmp = cluster
    spec = tmp / "spec.toml"
    spec.write_text(SPEC)
    with Client(started.address, timeout=30) as client:
        # 1. undisturbed: the reference table; each worker imports and loads its kernels once
        plain = _sweep(started, env, spec, tmp / "plain")
        out, err = plain.communicate(timeout=600)
        assert plain.returncode == 0, err.decode()
        first = _reports(client)
        assert sorted(r["tasks"] for r in first.values())[0] >= 2  # both workers ran several runs
        assert sum(r["tasks"] for r in first.values()) == RUNS
        for r in first.values():
            assert r["modules"] == 1 and r["called"] >= 1  # the kernels called from Python (the rest inlined)
            # each called kernel compiled or loaded from numba's cache once, for one signature: not per run
            assert r["signatures"] == r["called"] == r["cache_loads"] + r["compiled"]

        # 2. the same sweep again, one worker killed with SIGKILL once it has run 3 of its runs
        victim_address, victim = next(iter(first.items()))
        victim_pid = victim["pid"]
        survivor_address = next(a for a in first if a != victim_address)
        killed = _sweep(started, env, spec, tmp / "killed")
        deadline = time.monotonic() + 300
        while True:
            assert killed.poll() is None, killed.stderr.read().decode()
            assert time.monotonic() < deadline
            tasks = client.run(lambda dask_worker: dask_worker.state.executed_count, workers=[victim_address])
            if tasks[victim_address] >= victim["tasks"] + 3:
                break
            time.sleep(0.05)
        os.kill(victim_pid, signal.SIGKILL)
        out, err = killed.communicate(timeout=600)
        assert killed.returncode == 0, err.decode()
        after = _reports(client)
        assert list(after) == [survivor_address]  # the victim is gone for good
        survivor_before, survivor_after = first[survivor_address], after[survivor_address]
        assert survivor_after["tasks"] > survivor_before["tasks"]  # it took over the rest
        # no module imported, no kernel loaded or compiled again for a second sweep
        for key in ("modules", "kernels", "called", "signatures", "cache_loads", "compiled"):
            assert survivor_after[key] == survivor_before[key], key

    plain_rows, killed_rows = _rows(tmp / "plain"), _rows(tmp / "killed")
    assert len(plain_rows) == len(killed_rows) == RUNS
    assert len({r["run_id"] for r in killed_rows}) == RUNS  # none twice
    key = {r["run_id"]: {k: r[k] for k in SAME} for r in plain_rows}
    assert {r["run_id"]: {k: r[k] for k in SAME} for r in killed_rows} == key  # none lost, none changed
    assert all(r["outcome"] != "error" and r["steps_accepted"] for r in plain_rows)  # real runs, not stand-ins
    print(f"\nper worker after the undisturbed sweep: {first}\nsurvivor after the second sweep: {after}")
