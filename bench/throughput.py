"""Sweep throughput on 1 and 2 cores (run as a child process by ``run_all.py``).

If ``ntrailer_sym.sweep`` exists, a real sweep is timed: a spec over Scenario 1 with two
axes (delta1 in 25..40 x delta2 in 5..20, so every run is a different closed loop), ``integration.t_final``
overridden to keep runs short, run with ``sweep.run_sweep(..., workers=W,
executor="process")`` into a fresh folder per repeat (else it would resume and skip).  The
wall time includes the pool start, kernel loading in the workers, scenario parsing, the
clearance post-check and the CSV writing: everything a user waits for.

Otherwise (no sweep module, or its API does not fit) it times N independent guarded
integrations of Scenario 1 with a ``multiprocessing`` pool of W workers and says so.

    python3 bench/throughput.py --runs 16 --t-final 60 --repeats 3 --workers 1 2
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import numpy as np  # noqa: E402

# The sweep and its workers load kernels from the benchmark's own folder.
os.environ.setdefault("NTRAILER_GENERATED_DIR", str(common.KERNEL_DIR))


# Scenario 1's header documents convergence for delta1 = 25..35 and delta2 = 5..20 (delta1 = 30, delta2 = 10
# in the file); smaller delta1 run into the speed limit.  The grid stays in that range so the runs are alike.
DELTA1, DELTA2 = (25.0, 40.0), (5.0, 20.0)


def _axis_values(runs: int) -> tuple[list[float], list[float]]:
    a = max(1, int(round(runs ** 0.5)))
    while runs % a:
        a -= 1
    b = runs // a
    return ([float(v) for v in np.linspace(*DELTA1, a).round(6)],
            [float(v) for v in np.linspace(*DELTA2, b).round(6)])


def sweep_once(runs: int, t_final: float, workers: int) -> dict:
    from ntrailer_sym import sweep

    d1, d2 = _axis_values(runs)
    with tempfile.TemporaryDirectory(prefix="ntrailer_bench_sweep_") as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(
            f'base = "{common.scenario_file("scenario1.toml").as_posix()}"\n'
            f'[overrides]\n"integration.t_final" = {t_final}\n'
            f'[[axes]]\nfield = "convergence.delta1"\nvalues = {d1}\n'
            f'[[axes]]\nfield = "convergence.delta2"\nvalues = {d2}\n')
        out = Path(tmp) / "out"
        c0 = _children_cpu()
        t0 = time.perf_counter()
        path = sweep.run_sweep(spec, out, workers=workers, executor="process", progress=False)
        wall = time.perf_counter() - t0
        cpu = _children_cpu() - c0
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    steps = sum(int(float(r["steps_accepted"] or 0)) + int(float(r["steps_rejected"] or 0)) for r in rows)
    integ = sum(float(r["integrate_time"] or 0.0) for r in rows)
    outcomes: dict[str, int] = {}
    for r in rows:
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    if len(rows) != runs or "error" in outcomes:
        msg = next((r["message"] for r in rows if r["outcome"] == "error"), "")
        raise RuntimeError(f"sweep produced {len(rows)} rows, outcomes {outcomes}: {msg}")
    return {"wall": wall, "runs": len(rows), "steps": steps, "integrate_time": integ, "outcomes": outcomes,
            "worker_cpu": cpu}


def _children_cpu() -> float:
    import resource
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


# ----------------------------------------------------------------------------- fallback: a plain pool
_SC = {}


def _pool_init() -> None:
    from ntrailer_sym import integrate
    sc = common.scenario1()
    mod = common.load_kernels(sc.shape.n, sc.shape.q, sc.shape.m, sc.mdt)
    _SC.update(sc=sc, mod=mod, integrate=integrate)
    _pool_task((0, 0.1))  # compile / load from cache before any timed task


def _pool_task(arg: tuple[int, float]) -> tuple[int, float]:
    k, t_final = arg
    sc, mod, integrate = _SC["sc"], _SC["mod"], _SC["integrate"]
    from dataclasses import replace
    p = sc.params()
    f = common.layout_offset(sc.shape, "delta")
    p[f] = DELTA1[0] + k % 4 * (DELTA1[1] - DELTA1[0]) / 3
    p[f + 1] = DELTA2[0] + k // 4 % 4 * (DELTA2[1] - DELTA2[0]) / 3
    opts = replace(sc.integration, t_final=t_final)
    t0 = time.perf_counter()
    traj = integrate.integrate(mod, sc.initial_state(), p, target=sc.target, target_radius=sc.target_radius,
                               options=opts)
    return traj.steps_accepted + traj.steps_rejected, time.perf_counter() - t0


def pool_once(runs: int, t_final: float, workers: int) -> dict:
    import multiprocessing as mp
    ctx = mp.get_context("spawn")
    c0 = _children_cpu()
    pool = ctx.Pool(workers, initializer=_pool_init)
    pool.map(time.sleep, [0.2] * (2 * workers))  # every worker initialised
    t0 = time.perf_counter()
    out = pool.map(_pool_task, [(k, t_final) for k in range(runs)], chunksize=1)
    wall = time.perf_counter() - t0
    pool.close()
    pool.join()
    return {"wall": wall, "runs": runs, "steps": sum(s for s, _ in out), "integrate_time": sum(t for _, t in out),
            "outcomes": {}, "worker_cpu": _children_cpu() - c0}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=16)
    ap.add_argument("--t-final", type=float, default=60.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--force-pool", action="store_true")
    args = ap.parse_args()

    sc = common.scenario1()
    common.load_kernels(sc.shape.n, sc.shape.q, sc.shape.m, sc.mdt)  # generate + numba cache before timing
    method, note = "pool", ""
    if not args.force_pool:
        try:
            import ntrailer_sym.sweep  # noqa: F401
            sweep_once(2, 0.5, 1)  # warm: kernels cached, API fits
            method = "sweep"
        except Exception as err:  # noqa: BLE001 - fall back, and say why
            note = f"ntrailer_sym.sweep not usable ({type(err).__name__}: {str(err)[:200]})"
    once = sweep_once if method == "sweep" else pool_once
    results: dict[str, list[dict]] = {str(w): [] for w in args.workers}
    loads = [common.loadavg()]
    for _ in range(args.repeats):
        for w in args.workers:  # interleaved, so load changes hit both counts alike
            results[str(w)].append(once(args.runs, args.t_final, w))
    loads.append(common.loadavg())
    print(json.dumps({"method": method, "note": note, "runs": args.runs, "t_final": args.t_final,
                      "repeats": args.repeats, "results": results, "load": loads}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
