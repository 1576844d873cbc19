"""Tune benchmarks, two storages side by side: overhead per trial beyond the runs, and 2
workers against 1.

Writes its section of BENCHMARKS.md in place (``common.merge_sections``), keeping the others.
Each measurement is made on
both storages of one machine, with Optuna's own ask/suggest/tell: SQLite (the default) and
Optuna's JournalStorage on a file.

1. overhead per trial: studies of Scenario 1 cut to 5 RK4 steps (a trial's run costs ~13 ms,
   most of it the escape strategy's route planner), after a warm-up study (kernels compiled);
   overhead = (workers x wall time of the trial loop - wall time inside the runs, the sweeps'
   one-run function timed around each call in every worker) / trials, and with one worker
   the same in CPU time.  This is everything ntrailer tune adds: the storage, the sampler,
   heartbeats, counting and the lock.  TPE (the default) and the random sampler (which shows
   the storage's share without TPE's model) with one worker, TPE with two; then the CPU
   time of each of a worker's steps alone;
2. speed-up: the same 40-trial study of Scenario 1 as it is (converges at 172 s: 17,211
   steps) over integration.l_atol, which leaves every run the same, so every trial costs the
   same; 1 and 2 workers and both storages interleaved, median of --repeats; the trial loop's
   wall time (kernels compiled before it); the same trials' runs alone in one and two
   processes; each measurement starts on a quiet machine (other processes < 0.1 core over a
   second, waited for up to 2 min), is made again if other processes used > 0.2 core
   meanwhile (at most 5 tries, --wait-budget s of waiting and retries in all), and records
   what other processes used and the steal time (/proc/stat).

Usage: python3 bench/tune_bench.py [--quick] [--repeats N] [--wait-budget S] [--no-write]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

import common  # noqa: E402

from ntrailer_sym.tune import run_tune  # noqa: E402

MARK = "## 6. Tune: overhead per trial and 2 workers against 1"
SCENARIO1 = ROOT / "scenarios" / "scenario1.toml"
GAINS = """
[[params]]
field = "convergence.delta1"
low = 25.0
high = 40.0
[[params]]
field = "convergence.delta2"
low = 5.0
high = 20.0
"""
# a parameter that leaves the trajectory as it is (the L-rise tolerance is never reached), so
# every trial costs the same whatever the sampler picks: a fair 1-against-2-worker comparison
SAME_COST = """
[[params]]
field = "integration.l_atol"
low = 1e-12
high = 1e-11
log = true
"""


def spec_file(path: Path, name: str, t_final: float, trials: int, sampler: str, params: str = "") -> Path:
    path.write_text(f"""
name = "{name}"
[scenes]
files = ["{SCENARIO1}"]
[run]
t_final = {t_final}
{params or GAINS}
[study]
sampler = "{sampler}"
trials = {trials}
""")
    return path


class RunClock:
    """Wall and CPU time spent inside the sweeps' one-run function (``result_row``) of this
    process and of the workers it forks (shared counters): what a trial's runs cost,
    measured around the call, so the overhead figures do not depend on the runs' own timing."""

    def __init__(self) -> None:
        import multiprocessing as mp

        from ntrailer_sym.tune import _sweep

        self.module, self.original = _sweep, _sweep.result_row
        ctx = mp.get_context("fork")
        self._wall, self._cpu = ctx.Value("d", 0.0), ctx.Value("d", 0.0)

    @property
    def wall(self) -> float:
        return self._wall.value

    @property
    def cpu(self) -> float:
        return self._cpu.value

    def __enter__(self) -> RunClock:
        def timed(*args, **kwargs):  # noqa: ANN002, ANN003, ANN202
            w, c = time.perf_counter(), time.process_time()
            try:
                return self.original(*args, **kwargs)
            finally:
                with self._wall.get_lock():
                    self._wall.value += time.perf_counter() - w
                with self._cpu.get_lock():
                    self._cpu.value += time.process_time() - c

        self.module.result_row = timed
        return self

    def __exit__(self, *exc: object) -> None:
        self.module.result_row = self.original


STORAGES = ("sqlite", "journal")
STORAGE_NAMES = {"sqlite": "SQLite (the default), Optuna's own ask/tell",
                 "journal": "Optuna's JournalStorage on a file, Optuna's own ask/tell"}


def storage_url(tmp: Path, storage: str, name: str) -> str | None:
    """None: the default, sqlite:///DIR/study.db; else a journal file of its own."""
    return f"journal:///{tmp / (name + '.journal')}" if storage == "journal" else None


def overhead(tmp: Path, trials: int) -> list[dict]:
    """The same studies (200 trials of Scenario 1 cut to 5 steps) on each storage: TPE and
    random with one worker, TPE with two."""
    warm = spec_file(tmp / "warm.toml", "warm", 0.05, 2, "tpe")
    run_tune(warm, tmp / "warm", progress=False)
    out = []
    for storage in STORAGES:
        for sampler, workers in (("tpe", 1), ("random", 1), ("tpe", 2)):
            name = f"over_{storage}_{sampler}_{workers}"
            spec = spec_file(tmp / f"{name}.toml", name, 0.05, trials, sampler)
            with RunClock() as runs:
                m = run_tune(spec, tmp / name, workers=workers, progress=False,
                             storage_url=storage_url(tmp, storage, name))
            loop = m["trial_time_this_call"]
            n = m["trials_this_call"]
            # worker time beyond the runs: each of the `workers` processes spends the loop's wall time
            out.append({"storage": storage, "sampler": sampler, "workers": workers, "trials": n, "loop": loop,
                        "runs": runs.wall, "runs_cpu": runs.cpu, "per_trial": (workers * loop - runs.wall) / n,
                        "cpu_per_trial": (m["trial_cpu_this_call"] - runs.cpu) / n if workers == 1 else None,
                        "whole_call": m["wall_time_this_call"], "done": m["trials_done"]})
    return out


def breakdown(tmp: Path, trials: int, sampler: str, storage_kind: str) -> dict[str, float]:
    """CPU time per trial of each step a worker takes (2 parameters, Optuna's own
    ask/suggest/tell, the storage as ntrailer tune opens it, its heartbeat), without runs."""
    import optuna

    from ntrailer_sym.tune import study as st
    from ntrailer_sym.tune.spec import Param

    storage = st.open_storage(f"journal:///{tmp / f'breakdown_{sampler}.journal'}" if storage_kind == "journal"
                              else f"sqlite:///{tmp / f'breakdown_{sampler}.db'}")
    sampler_obj = (optuna.samplers.TPESampler(seed=0, multivariate=True, constant_liar=True) if sampler == "tpe"
                   else optuna.samplers.RandomSampler(seed=0))
    study = optuna.create_study(storage=storage, study_name="b", sampler=sampler_obj)
    params = tuple(Param(name=k, fields=(k,), kind="float", low=0.0, high=1.0, log=False, step=None, choices=())
                   for k in ("a", "b"))
    cost: dict[str, float] = {}

    def tick(name: str, t0: float) -> float:
        t = time.process_time()
        cost[name] = cost.get(name, 0.0) + t - t0
        return t

    for _ in range(trials):
        t = time.process_time()
        st.counts(study, storage)
        t = tick("count", t)
        trial = study.ask()
        trial.set_user_attr("worker", "host:1")
        t = tick("ask, owner attribute", t)
        values = st.suggest(trial, params)
        t = tick("suggest (sample)", t)
        st.record_heartbeat(storage, trial._trial_id)
        t = tick("heartbeat (SQLite only)", t)
        trial.set_user_attr(st.RESULT_ATTR, {"reached": 1, "runs": [{"outcome": "converged"}]})
        study.tell(trial, [values["a"] + values["b"]])
        tick("result attribute + tell", t)
    return {k: v / trials for k, v in cost.items()}


def _burn(n: int) -> float:
    t = time.perf_counter()
    total = 0
    for i in range(n):
        total += i * i
    return time.perf_counter() - t


def machine_parallelism(n: int = 3_000_000) -> float:
    """What the machine gives two CPU-bound processes at once right now: time of one pure
    Python loop alone / time of the same loop run twice in parallel (2.0 on two free cores)."""
    import multiprocessing as mp

    alone = _burn(n)
    with mp.get_context("fork").Pool(2) as pool:
        pair = max(pool.map(_burn, [n, n]))
    return 2 * alone / pair


def _bare_worker(count: int) -> None:
    from ntrailer_sym.tune import evaluate as ev

    spec, contexts = BARE["spec"], BARE["contexts"]
    assignment = spec.assignment({p.name: p.low for p in spec.params})
    for i in range(count):
        ev.evaluate(spec, contexts, spec.scenes, assignment, f"bare{i}")


BARE: dict = {}


def bare_runs(spec_path: Path, trials: int, processes: int) -> tuple[float, float]:
    """Wall time of the study's runs alone (one trial's runs ``trials`` times: no Optuna, no
    storage), in one process or split over forked processes: what the machine gives these
    runs in parallel, the reference for the 2-worker study."""
    import multiprocessing as mp

    from ntrailer_sym import kernels
    from ntrailer_sym.tune import evaluate as ev
    from ntrailer_sym.tune import study as st
    from ntrailer_sym.tune.spec import load_spec

    if "contexts" not in BARE:  # kernels compiled before the clock starts, as in the study
        BARE["spec"] = spec = load_spec(spec_path)
        gdir = kernels.generated_dir()
        BARE["contexts"] = ev.contexts(spec, spec.scenes, str(gdir) if gdir else None)
        st.prepare_kernels(spec, BARE["contexts"], spec.scenes, quiet=True)
    t, c0 = time.perf_counter(), os.times()
    if processes == 1:
        _bare_worker(trials)
    else:
        ctx = mp.get_context("fork")
        procs = [ctx.Process(target=_bare_worker, args=(trials // processes,))
                 for _ in range(processes)]
        for proc in procs:
            proc.start()
        for proc in procs:
            proc.join()
    wall, c1 = time.perf_counter() - t, os.times()
    return wall, sum(getattr(c1, k) - getattr(c0, k) for k in ("user", "system", "children_user", "children_system"))


def own_cpu() -> float:
    """CPU seconds of this process and of its children that have been waited for."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def machine_cpu() -> tuple[float, float] | None:
    """(busy, steal) CPU seconds of the whole machine since boot (/proc/stat; None off Linux):
    busy = user + nice + system + irq + softirq over all cores; steal = time the hypervisor
    gave this machine's virtual cores to others."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
    except OSError:
        return None
    tick = os.sysconf("SC_CLK_TCK")
    user, nice, system, _idle, _iowait, irq, softirq, steal = v
    return (user + nice + system + irq + softirq) / tick, steal / tick


REPEATS = 5  # of each 1- and 2-worker measurement (interleaved)
QUIET = 0.1  # cores: the machine counts as quiet when other processes use less than this
QUIET_WAIT = 120.0  # s: at most this long waited for a quiet machine before a measurement
DISTURBED = 0.2  # cores: a measurement during which other processes used more is made again
ATTEMPTS = 5  # at most this many tries of one measurement
WAIT_BUDGET = 900.0  # s: waiting and retrying stop once this much time has gone into them


def wait_quiet() -> float:
    """Wait until other processes used < QUIET cores over one second (at most QUIET_WAIT s);
    the time waited.  The machine is shared: a measurement should not start in the middle
    of another job's burst (each one then says what the others used, see Outside)."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < min(QUIET_WAIT, max(0.0, WAIT_BUDGET - SPENT["wait"])):
        m0, c0, w0 = machine_cpu(), own_cpu(), time.perf_counter()
        if m0 is None:
            return 0.0
        time.sleep(1.0)
        m1, c1, w1 = machine_cpu(), own_cpu(), time.perf_counter()
        if (m1[0] - m0[0] - (c1 - c0)) / (w1 - w0) < QUIET:
            break
    SPENT["wait"] += time.perf_counter() - t0
    return time.perf_counter() - t0


SPENT = {"wait": 0.0}  # s spent waiting for quiet and on measurements made again


def measured(fn, record: dict):  # noqa: ANN001, ANN201
    """``fn()`` on a quiet machine: waited for (wait_quiet), and made again (at most ATTEMPTS
    times, within WAIT_BUDGET) if other processes used more than DISTURBED cores meanwhile.
    Appends what the others used and the steal time of the attempt kept to ``record``."""
    for attempt in range(ATTEMPTS):
        wait_quiet()
        t = time.perf_counter()
        with Outside() as out:
            result = fn()
        if out.others <= DISTURBED or attempt == ATTEMPTS - 1 or SPENT["wait"] >= WAIT_BUDGET:
            break
        SPENT["wait"] += time.perf_counter() - t
        record["redone"] += 1
    record["others"].append(out.others)
    record["steal"].append(out.steal)
    return result


class Outside:
    """What the rest of the machine did during a measurement: CPU used by other processes
    (machine busy time - this process tree's), in cores on average, and steal time."""

    def __enter__(self) -> Outside:
        self.m0, self.c0, self.w0 = machine_cpu(), own_cpu(), time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        m1, c1, wall = machine_cpu(), own_cpu(), time.perf_counter() - self.w0
        if self.m0 is None or m1 is None:
            self.others = self.steal = math.nan
            return
        self.others = max(0.0, m1[0] - self.m0[0] - (c1 - self.c0)) / wall
        self.steal = (m1[1] - self.m0[1]) / wall


def speedup(tmp: Path, trials: int, repeats: int) -> dict:
    """The heavy study with 1 and 2 workers on each storage, interleaved with the bare runs."""
    times = {(st, w): [] for st in STORAGES for w in (1, 2)}
    cpu = {(st, w): [] for st in STORAGES for w in (1, 2)}
    bare: dict[int, list[float]] = {1: [], 2: []}
    bare_cpu: dict[int, list[float]] = {1: [], 2: []}
    record: dict = {"others": [], "steal": [], "redone": 0}
    for k in range(repeats):
        for workers in (1, 2):
            spec = spec_file(tmp / f"speed{k}_{workers}.toml", f"speed{k}_{workers}", 400.0, trials, "tpe",
                             SAME_COST)
            wall, cpu_s = measured(lambda: bare_runs(spec, trials, workers), record)  # noqa: B023
            bare[workers].append(wall)
            bare_cpu[workers].append(cpu_s)
            for storage in STORAGES:
                def study() -> tuple[dict, float]:
                    out = tmp / f"speed{k}_{workers}_{storage}"  # noqa: B023
                    shutil.rmtree(out, ignore_errors=True)  # a study made again starts empty
                    url = storage_url(tmp, storage, f"speed{k}_{workers}")  # noqa: B023
                    if url is not None:
                        Path(url[len("journal:///"):]).unlink(missing_ok=True)
                    c0 = own_cpu()
                    m = run_tune(spec, out, workers=workers, progress=False, storage_url=url)  # noqa: B023
                    return m, own_cpu() - c0

                m, cpu_s = measured(study, record)
                times[(storage, workers)].append(m["trial_time_this_call"])
                cpu[(storage, workers)].append(cpu_s)
    b1, b2 = statistics.median(bare[1]), statistics.median(bare[2])
    available = [machine_parallelism() for _ in range(3)]
    med = {key: statistics.median(v) for key, v in times.items()}
    return {"available": statistics.median(available), "trials": trials, "repeats": repeats,
            "median": {f"{st}/{w}": t for (st, w), t in med.items()},
            "speedup": {st: med[(st, 1)] / med[(st, 2)] for st in STORAGES},
            "times": {f"{st}/{w}": v for (st, w), v in times.items()},
            "cpu": {f"{st}/{w}": statistics.median(v) for (st, w), v in cpu.items()},
            "bare": bare, "bare1": b1, "bare2": b2, "bare_speedup": b1 / b2,
            "bare_cpu": {w: statistics.median(v) for w, v in bare_cpu.items()},
            "others": record["others"], "steal": record["steal"], "redone": record["redone"],
            "waited": SPENT["wait"]}


def _meets(over: list[dict], sp: dict, storage: str) -> bool:
    return all(o["per_trial"] <= 0.020 for o in over if o["storage"] == storage and o["workers"] == 1) \
        and sp["speedup"][storage] >= 1.8


def section(over: list[dict], sp: dict, parts: dict[str, dict[str, float]], parts_trials: int, load0: tuple,
            load1: tuple, date: str) -> str:
    lines = [MARK, "",
             f"Written by `python3 bench/tune_bench.py` (`make bench`) on {date}; {platform.machine()}, "
             f"{os.cpu_count()} cores; load average (1/5/15 min) {load0[0]:.2f} / {load0[1]:.2f} / {load0[2]:.2f} "
             f"at the start, {load1[0]:.2f} / {load1[1]:.2f} / {load1[2]:.2f} at the end. Two storages side by "
             "side, from this one run: " + "; ".join(f"**{k}**: {v}" for k, v in STORAGE_NAMES.items()) + ".", "",
             "**Overhead per trial beyond the runs.** Studies over delta1, delta2 of Scenario 1 cut to 5 RK4 steps, "
             "after a warm-up study, the storage in the output folder (SQLite) or a journal file beside it: (workers x "
             "trial loop wall time - wall time inside the runs, summed over the workers) / trials, the runs being the "
             "sweeps' one-run function (scenario parse and checks, integration, true clearance), timed around each "
             "call. With 2 workers this is worker time per trial, waiting for the study's lock included. The CPU "
             "column (1 worker) is the same difference in this process's CPU time: it does not grow with other jobs "
             "on the machine as the wall time does. The 2-worker speed-up here is the 1-worker TPE loop over the "
             "2-worker one: with runs of ~15 ms a trial, the storage's share decides it.", "",
             "| storage | sampler | workers | trials | trial loop | runs | overhead per trial | CPU per trial beyond "
             "runs | speed-up | target |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    one = {o["storage"]: o["loop"] for o in over if o["sampler"] == "tpe" and o["workers"] == 1}
    for o in over:
        if o["workers"] == 1:
            verdict = "<= 20 ms: " + ("met" if o["per_trial"] <= 0.020 else "**missed**")
            speed, cpu = "", f"{o['cpu_per_trial'] * 1e3:.1f} ms"
        else:
            verdict, speed, cpu = "", f"{one[o['storage']] / o['loop']:.2f}x", ""
        lines.append(f"| {o['storage']} | {o['sampler']} | {o['workers']} | {o['trials']} | {o['loop']:.2f} s | "
                     f"{o['runs']:.2f} s | {o['per_trial'] * 1e3:.1f} ms | {cpu} | {speed} | {verdict} |")
    lines += ["", f"Where it goes (CPU time per trial of each step of a worker, no runs, 2 parameters, "
              f"{parts_trials}-trial studies; Optuna's own ask, suggest and tell on both). SQLite: every read and "
              "write is SQL through Optuna's RDB storage (its cache keeps finished trials). Journal: every read "
              "first replays the log lines it has not seen (Optuna keeps the replayed study in memory), every "
              "write appends one line under the journal's file lock:", ""]
    for key, steps in parts.items():
        lines.append(f"- {key}: " + ", ".join(f"{k} {v * 1e3:.2f} ms" for k, v in steps.items())
                     + f"; total {sum(steps.values()) * 1e3:.1f} ms.")
    others, steal = sp["others"], sp["steal"]
    lines += ["", f"**2 workers against 1.** The same {sp['trials']}-trial TPE study of Scenario 1 as it is "
                  "(converged at 172.1 s) over `integration.l_atol` in [1e-12, 1e-11], which leaves the trajectory "
                  "unchanged, so every trial costs the same; 1 and 2 workers and both storages interleaved, median of "
                  f"{sp['repeats']}; wall time of the trial loop (kernels compiled before it; the 2 workers are "
                  "forked processes sharing the study). The machine is shared: each measurement (these and "
                  f"the bare runs below) started once other processes had used less than {QUIET} core over one "
                  f"second (waiting at most {QUIET_WAIT:.0f} s), and one during which they used more than "
                  f"{DISTURBED} core was made again (at most {ATTEMPTS} tries, within a budget of "
                  f"{WAIT_BUDGET:.0f} s; {sp['redone']} made again, {sp['waited']:.0f} s spent waiting and on tries "
                  f"not kept); during the kept measurements other processes used {min(others):.2f}-{max(others):.2f} "
                  f"cores (median {statistics.median(others):.2f}) and the hypervisor stole "
                  f"{min(steal):.2f}-{max(steal):.2f} cores (from /proc/stat: the machine's busy time less this "
                  "process tree's).", "",
              "| storage | workers | trial loop (median) | all repeats | CPU time of the call | speed-up | target |",
              "| --- | ---: | ---: | --- | ---: | ---: | --- |"]
    for storage in STORAGES:
        for w in (1, 2):
            key = f"{storage}/{w}"
            speed = "1.00x" if w == 1 else f"{sp['speedup'][storage]:.2f}x"
            verdict = "" if w == 1 else ">= 1.8x: " + ("met" if sp["speedup"][storage] >= 1.8 else "**missed**")
            lines.append(f"| {storage} | {w} | {sp['median'][key]:.2f} s | "
                         f"{', '.join(f'{t:.2f}' for t in sp['times'][key])} | {sp['cpu'][key]:.2f} s | {speed} | "
                         f"{verdict} |")
    meets = [st for st in STORAGES if _meets(over, sp, st)]
    lines += ["", f"Parallelism the machine offered in the same run: the same {sp['trials']} trials' runs alone (no "
              f"Optuna, no storage; interleaved with the studies, median of {sp['repeats']}) took {sp['bare1']:.2f} s "
              f"in one process and {sp['bare2']:.2f} s split over two forked processes: "
              f"**{sp['bare_speedup']:.2f}x** (all repeats: {', '.join(f'{t:.2f}' for t in sp['bare'][1])} / "
              f"{', '.join(f'{t:.2f}' for t in sp['bare'][2])} s; CPU time {sp['bare_cpu'][1]:.2f} s / "
              f"{sp['bare_cpu'][2]:.2f} s), the reference for the 2-worker studies; two pure-Python CPU loops at "
              f"once ran {sp['available']:.2f}x as fast as one (2.00x on two free cores; median of 3). Relative to "
              "the bare runs, the 2-worker speed-up is "
              + ", ".join(f"{sp['speedup'][st] / sp['bare_speedup']:.2f} of theirs ({st})" for st in STORAGES) + ".",
              "", "**Targets in this run** (<= 20 ms per trial beyond the runs with one worker, >= 1.8x with two): "
              + ("met by " + " and ".join(meets) if meets else "met by neither storage") + ". What is kept and why: "
              "docs/distributed.md.", ""]
    return "\n".join(lines)




def main() -> int:
    global WAIT_BUDGET
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer trials")
    parser.add_argument("--repeats", type=int, default=REPEATS, help=f"of the 2-worker comparison (default {REPEATS})")
    parser.add_argument("--wait-budget", type=float, default=WAIT_BUDGET,
                        help="s spent at most waiting for a quiet machine and on tries not kept "
                             f"(default {WAIT_BUDGET:.0f})")
    parser.add_argument("--no-write", action="store_true", help="print the section, do not touch BENCHMARKS.md")
    args = parser.parse_args()
    WAIT_BUDGET = args.wait_budget
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        over = overhead(tmp, 60 if args.quick else 200)
        parts_trials = 40 if args.quick else 100
        parts = {f"{kind}, {sampler}": breakdown(tmp, parts_trials, sampler, kind)
                 for kind in STORAGES for sampler in ("tpe", "random")}
        sp = speedup(tmp, 20 if args.quick else 40, 1 if args.quick else args.repeats)
    load1 = os.getloadavg()
    text = section(over, sp, parts, parts_trials, load0, load1, datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"))
    print(text)
    record = {"overhead": over, "breakdown": parts, "speedup": sp}
    (ROOT / "bench" / "tune_last_run.json").write_text(json.dumps(record, indent=2, default=str) + "\n")
    if not args.no_write:
        path = ROOT / "BENCHMARKS.md"
        path.write_text(common.merge_sections(path.read_text(), text, lambda h: h == MARK, own_preamble=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
