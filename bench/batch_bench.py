"""Lockstep batches and the single guarded step (issue 21, points 2 and 3), side by side in one run.

1. **The single step**: one guarded RK4 step of the Scenario 1 shape (n=4, q=8, m=4), the
   project's ``integrate`` over 120 s of Scenario 1 (12,000 steps), with the module of a
   reference commit (default STEP_BASELINE_REV: the module before the obstacle loops were split
   into a vectorised and an ordered pass, imported from a temporary folder) and with the current
   one, interleaved rounds (medians); the same outcome and steps (the end states differ by
   rounding: the sums run in another order), and the same run as one lane of a lockstep batch of
   BATCH_LANES copies (cost per run and step; its end state equal to the one run's to 1e-9 relative).
2. **A 64-run gains sweep** (Scenario 1, delta1 x delta2 = 8 x 8 grid over 15..60 x 2..20, as
   scenarios/sweeps/scenario1_gains.toml without its xi axis), run in this process (serial
   executor, one core) one run at a time and with batches, interleaved; throughput per core
   from CPU time (``time.process_time``), which the machine's other jobs do not inflate. The two
   tables are compared row by row (outcome, steps, time to converge).

Writes its section of BENCHMARKS.md in place (``common.merge_sections``), keeping the others.

Usage: python3 bench/batch_bench.py [--repeats N] [--step-rounds N] [--reference REV] [--no-write]
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common import merge_sections  # noqa: E402  (bench/ is this script's folder, on sys.path)

MARK = "## 8. Lockstep batches and the single guarded step (n=4, q=8, m=4)"
MODULE = "generated/lbcs_n4_q8_m4_exact.py"
GUARDED_T = 120.0
# the commit before the obstacle loops were split into a branch-free (vectorised) pass and an
# ordered pass (codegen.train): its module is the single step's "before" row
STEP_BASELINE_REV = "7fe4991"


def log(msg: str) -> None:
    print(f"[batch bench {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)


def reference_module(rev: str, tmp: Path):  # noqa: ANN201
    """The Scenario 1 shape's module as committed at ``rev``, imported from a temporary folder
    (numba compiles it there: its own cache, apart from the current module's)."""
    text = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{MODULE}"], capture_output=True, text=True,
                          check=True).stdout
    return module_from_text(text, tmp, "reference")


def without_passes(text: str, which: tuple[str, ...]) -> str:
    """The current module with the obstacle loops of the run path's ``_rhs_accurate`` (which holds
    the evaluation) marked ``which`` ("in order", "branch-free") cut to no iteration: what is left of
    a step without them."""
    head, sep, rest = text.partition("\ndef _rhs_accurate(")
    body, nxt, tail = rest.partition("\n@njit")
    for mark in which:
        body, count = re.subn(rf"in range\(\d+\):  # {mark}", f"in range(0):  # {mark}", body)
        assert count, mark
    return head + sep + body + nxt + tail


def module_from_text(text: str, tmp: Path, name: str):  # noqa: ANN201
    path = tmp / name / f"lbcs_n4_q8_m4_exact_{name}.py"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    spec = importlib.util.spec_from_file_location(f"ntrailer_{name}.lbcs_n4_q8_m4_exact", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def bench_step(reference, repeats: int, tmp: Path) -> dict:  # noqa: ANN001
    """Per-step CPU time of the reference and the current module and of one batch lane, ``repeats``
    interleaved rounds; the reference and current runs must take the same steps to the same outcome.
    Where the current step's time goes: the current module without its ordered obstacle passes and
    without any obstacle pass (those runs take other paths, of the same 12,000 steps)."""
    import numpy as np

    from ntrailer_sym import batch, kernels, scenario
    from ntrailer_sym.integrate import IntegrationOptions, integrate
    from ntrailer_sym.variant import Variant

    sc = scenario.load(ROOT / "scenarios" / "scenario1.toml")
    current = kernels.load(Variant.single(4, 8, 4))
    opts = IntegrationOptions(dt=0.01, t_final=GUARDED_T, record_every=10**6)
    x0, p = sc.initial_state(), sc.params()

    def one(module):  # noqa: ANN001, ANN202
        return integrate(module, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)

    lanes = int(current.BATCH_LANES)
    runs = [batch.BatchRun(x0, p, tuple(sc.target), sc.target_radius)] * lanes

    def lockstep():  # noqa: ANN202
        return batch.integrate_batch(current, runs, opts)

    log("step: compile / load the reference, current, cut-down and batched kernels")
    text = (ROOT / MODULE).read_text()
    cut = {"no_ordered": module_from_text(without_passes(text, ("in order",)), tmp, "no_ordered"),
           "no_obstacles": module_from_text(without_passes(text, ("in order", "branch-free")), tmp, "no_obstacles")}
    ref_traj, cur_traj, lock = one(reference), one(current), lockstep()
    cut_steps = {k: (lambda t: t.steps_accepted + t.steps_rejected)(one(m)) for k, m in cut.items()}
    steps = cur_traj.steps_accepted + cur_traj.steps_rejected
    assert (ref_traj.steps_accepted, ref_traj.outcome) == (cur_traj.steps_accepted, cur_traj.outcome)
    end_rel = float(np.max(np.abs(ref_traj.x - cur_traj.x) / np.maximum(np.abs(ref_traj.x), 1e-9)))
    assert all((t.steps_accepted, t.outcome) == (cur_traj.steps_accepted, cur_traj.outcome) for t in lock)
    lane_rel = max(float(np.max(np.abs(t.x - cur_traj.x) / np.maximum(np.abs(cur_traj.x), 1e-9))) for t in lock)
    assert lane_rel <= 1e-9, lane_rel  # issue 21: every run equals its one-at-a-time result to 1e-9 relative
    times: dict[str, list[float]] = {"reference": [], "current": [], "lane": [], **{k: [] for k in cut}}
    plan = [("reference", lambda: one(reference), steps), ("current", lambda: one(current), steps),
            ("lane", lockstep, steps * lanes)]
    plan += [(k, lambda m=m: one(m), cut_steps[k]) for k, m in cut.items()]
    for _ in range(repeats):  # interleaved, CPU time of this process
        for key, fn, per in plan:
            start = time.process_time()
            fn()
            times[key].append((time.process_time() - start) / per)
    return {"steps": steps, "outcome": cur_traj.outcome, "lanes": lanes, "rounds": repeats, "end_rel": end_rel,
            "lane_rel": lane_rel, "cut_steps": cut_steps,
            **{k: statistics.median(v) for k, v in times.items()}}


def sweep_spec(tmp: Path, runs_side: int, name: str) -> Path:
    spec = tmp / f"{name}.toml"
    spec.write_text(f"""
base = "{ROOT / 'scenarios' / 'scenario1.toml'}"
[run]
record_every = 10
[[axes]]
field = "convergence.delta1"
range = {{ start = 15.0, stop = 60.0, num = {runs_side} }}
[[axes]]
field = "convergence.delta2"
range = {{ start = 2.0, stop = 20.0, num = {runs_side} }}
""")
    return spec


def rows(path: Path) -> dict[str, dict]:
    with open(path, newline="") as f:
        return {r["run_id"]: r for r in csv.DictReader(f)}


def bench_sweep(tmp: Path, repeats: int) -> dict:
    from ntrailer_sym import sweep

    log("sweep: warm-up (both paths, 9 runs)")
    warm = sweep_spec(tmp, 3, "warm")
    sweep.run_sweep(warm, tmp / "warm-one", executor="serial", progress=False, batched=False)
    sweep.run_sweep(warm, tmp / "warm-lock", executor="serial", progress=False, batched=True)
    spec = sweep_spec(tmp, 8, "gains64")
    cpu: dict[bool, list[float]] = {False: [], True: []}
    wall: dict[bool, list[float]] = {False: [], True: []}
    tables: dict[bool, dict] = {}
    for k in range(repeats):
        for batched in (False, True):
            log(f"sweep: repeat {k + 1}/{repeats}, {'batched' if batched else 'one at a time'}")
            out = tmp / f"run{k}-{int(batched)}"
            c0, w0 = time.process_time(), time.perf_counter()
            path = sweep.run_sweep(spec, out, executor="serial", progress=False, batched=batched)
            cpu[batched].append(time.process_time() - c0)
            wall[batched].append(time.perf_counter() - w0)
            tables[batched] = rows(path)
            shutil.rmtree(out, ignore_errors=True)
    keys = ("outcome", "steps_accepted", "steps_rejected", "time_to_converge", "final_distance", "min_barrier")
    one, lock = tables[False], tables[True]
    same = one.keys() == lock.keys() and all(all(one[r][key] == lock[r][key] for key in keys) for r in one)
    outcomes: dict[str, int] = {}
    for r in one.values():
        outcomes[r["outcome"]] = outcomes.get(r["outcome"], 0) + 1
    steps = sum(int(r["steps_accepted"] or 0) + int(r["steps_rejected"] or 0) for r in one.values())
    return {"runs": len(one), "steps": steps, "outcomes": outcomes, "identical": same,
            "cpu_one": statistics.median(cpu[False]), "cpu_lock": statistics.median(cpu[True]),
            "wall_one": statistics.median(wall[False]), "wall_lock": statistics.median(wall[True])}


def bench_integration(repeats: int) -> dict:
    """The 64 runs' direct runs alone: ``integrate`` one at a time against ``batch.integrate_batch``."""
    import copy
    import tomllib

    from ntrailer_sym import batch, kernels, scenario
    from ntrailer_sym.integrate import integrate
    from ntrailer_sym.variant import Variant

    doc = tomllib.loads((ROOT / "scenarios" / "scenario1.toml").read_text())
    doc["integration"]["record_every"] = 10
    scenes = []
    for d1 in [15.0 + 45.0 * k / 7 for k in range(8)]:
        for d2 in [2.0 + 18.0 * k / 7 for k in range(8)]:
            d = copy.deepcopy(doc)
            d["convergence"].update(delta1=d1, delta2=d2)
            scenes.append(scenario.parse(d, "s1.toml"))
    module = kernels.load(Variant.single(4, 8, 4))
    options = scenes[0].integration
    runs = [batch.BatchRun(sc.initial_state(), sc.params(), tuple(sc.target), sc.target_radius) for sc in scenes]
    cpu: dict[str, list[float]] = {"one": [], "lock": []}
    for _ in range(repeats):
        start = time.process_time()
        for r in runs:
            integrate(module, r.x0, r.params, target=r.target, target_radius=r.target_radius, options=options)
        cpu["one"].append(time.process_time() - start)
        start = time.process_time()
        batch.integrate_batch(module, runs, options)
        cpu["lock"].append(time.process_time() - start)
    return {k: statistics.median(v) for k, v in cpu.items()}


def section(st: dict, sw: dict, rev: str, repeats: int, load: tuple, integ: dict, step_load: tuple) -> str:
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    ratio = sw["cpu_one"] / sw["cpu_lock"]
    step_ok = "met" if st["current"] <= 5e-6 else "**missed**"
    lane_end = "equal bit for bit" if st["lane_rel"] == 0 else f"within {st['lane_rel']:.1e} relative"
    counts = ", ".join(f"{k} {v}" for k, v in sorted(sw["outcomes"].items()))
    return "\n".join([
        MARK, "",
        f"Written by `python3 bench/batch_bench.py --repeats {repeats} --step-rounds {st['rounds']} --reference "
        f"{rev}` on {stamp}; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; load average before / after "
        f"{load[0]:.2f} / {os.getloadavg()[0]:.2f}. All times are CPU time of the process "
        "(`time.process_time`), medians of the interleaved repeats.", "",
        f"**One guarded RK4 step** (`integrate`, Scenario 1 from its start, {st['steps']:,} steps, outcome "
        f"{st['outcome']} at {GUARDED_T:g} s), the module committed at `{rev}` against the current one, "
        f"{st['rounds']} interleaved rounds (load average {step_load[0]:.2f} before, {step_load[1]:.2f} after "
        f"this part), and the same run as one of {st['lanes']} lanes of a lockstep batch (`batch.integrate_batch`, "
        "every lane the same run; cost per run and step; every lane takes the one run's steps to its outcome, "
        f"end states {lane_end}"
        "). The reference and the current run take the same steps to the same outcome; their end states "
        f"differ by at most {st['end_rel']:.1e} relative (the current code sums P and the pose gradient in "
        "another fixed order).", "",
        "| code | per step | vs reference | target <= 5 us |", "| --- | ---: | ---: | --- |",
        f"| reference (`{rev}`) | {st['reference'] * 1e6:.2f} us | 1.00x | |",
        f"| current, one run | {st['current'] * 1e6:.2f} us | {st['reference'] / st['current']:.2f}x | {step_ok} |",
        f"| current, one lane of a batch of {st['lanes']} | {st['lane'] * 1e6:.2f} us | "
        f"{st['reference'] / st['lane']:.2f}x | |", "",
        "Where the current step's time goes (the same rounds; the run path's `_rhs_accurate`, which holds the "
        "evaluation, runs per body a branch-free loop over the ellipses and one over the segments that LLVM "
        "vectorises on ymm registers (kernel values, each obstacle's smallest barrier and shares of P and the "
        "pose gradient into work), then per body the ordered loops (the exact segment-crossing test where "
        "the bounding boxes may meet, the smallest barrier and its index, one addition per obstacle to the "
        "sums), then the walls; the parts are differences of the current module and copies with loops cut "
        "to no iteration, whose runs take other paths of "
        f"{', '.join(f'{v:,}' for v in st['cut_steps'].values())} steps):", "",
        "| part | per step | share |", "| --- | ---: | ---: |",
        *(f"| {label} | {value * 1e6:.2f} us | {value / st['current']:.0%} |" for label, value in (
            ("ordered obstacle passes (exact crossing test, minimum, sums)",
             st["current"] - st["no_ordered"]),
            ("branch-free obstacle passes (vectorised kernels)", st["no_ordered"] - st["no_obstacles"]),
            ("the rest (walls, state, trigonometry, RK loop)", st["no_obstacles"]))), "",
        f"**A {sw['runs']}-run Scenario 1 gains sweep** (delta1 15..60 x delta2 2..20, 8 x 8; record_every 10; "
        f"{sw['steps']:,} RK4 steps; {counts}), serial executor (one core), one run at a time against lockstep "
        "batches (the default):", "",
        "| path | CPU time | runs / CPU s | wall time | throughput per core vs one at a time | target |",
        "| --- | ---: | ---: | ---: | ---: | --- |",
        f"| one at a time (`--one-at-a-time`) | {sw['cpu_one']:.2f} s | {sw['runs'] / sw['cpu_one']:.2f} | "
        f"{sw['wall_one']:.2f} s | 1.00x | |",
        f"| lockstep batches | {sw['cpu_lock']:.2f} s | {sw['runs'] / sw['cpu_lock']:.2f} | {sw['wall_lock']:.2f} s | "
        f"{ratio:.2f}x | >= 2.5x: {'met' if ratio >= 2.5 else '**missed**'} |",
        f"| the integration alone: 64 x `integrate` | {integ['one']:.2f} s | {sw['runs'] / integ['one']:.2f} "
        "| | 1.00x | |",
        f"| the integration alone: `batch.integrate_batch` | {integ['lock']:.2f} s | "
        f"{sw['runs'] / integ['lock']:.2f} | | {integ['one'] / integ['lock']:.2f}x | |", "",
        f"Rows identical in outcome, steps, time to converge, final distance and smallest barrier: "
        f"{'yes' if sw['identical'] else '**no**'}. CPU time includes everything a sweep row costs (parsing, "
        "start check, route planning and the escape strategy's bookkeeping, the summary's planner metrics, "
        "the true clearance, the CSV), not only the integration. Batched: the integration and the planner "
        "clearances (the smallest and the mean of each run, a batch's runs evaluated together; the row's "
        "true clearance is that smallest one, on both paths); the rest goes row by row on both paths. "
        "The last two rows: the same 64 direct runs alone.", "",
    ])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats of each measurement")
    parser.add_argument("--step-rounds", type=int, default=9, help="interleaved rounds of the single-step part")
    parser.add_argument("--reference", default=STEP_BASELINE_REV,
                        help="git revision whose committed module is the old code (default: before the split passes)")
    parser.add_argument("--no-write", action="store_true", help="print the section, do not touch BENCHMARKS.md")
    args = parser.parse_args()
    load = os.getloadavg()
    tmp = Path(tempfile.mkdtemp(prefix="ntrailer_batch_bench_"))
    try:
        step_before = os.getloadavg()[0]
        st = bench_step(reference_module(args.reference, tmp), args.step_rounds, tmp)
        step_load = (step_before, os.getloadavg()[0])
        sw = bench_sweep(tmp, args.repeats)
        log("integration alone: 64 direct runs, one at a time and batched")
        integ = bench_integration(args.repeats)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = section(st, sw, args.reference, args.repeats, load, integ, step_load)
    print(text)
    if not args.no_write:
        path = ROOT / "BENCHMARKS.md"
        old = path.read_text() if path.exists() else "# Benchmarks\n"
        path.write_text(merge_sections(old, text, lambda heading: heading.startswith(MARK), own_preamble=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
