"""Sweep benchmarks: per-run overhead and the 1,000-run Scenario 1 sweep.

Writes its section of BENCHMARKS.md in place, keeping the others (run after bench/run_all.py, as
`make bench` does):

1. overhead per run beyond the integration itself: a sweep of very short runs (5 RK4 steps)
   on one worker; overhead = (whole sweep wall time - integration time) / runs, and the
   worker-side overhead per run (row wall_time - integrate_time), median;
2. the 1,000-run sweep of scenarios/sweeps/scenario1_gains.toml (delta1 x delta2 x xi) on
   every core: wall time, runs per second, outcome counts.

Usage: python3 bench/sweep_bench.py [--quick] [--no-write]
"""

from __future__ import annotations

import argparse
import csv
import os
import platform
import shutil
import statistics
import sys
import tempfile
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from common import merge_sections  # noqa: E402  (bench/ is this script's folder, on sys.path)

from ntrailer_sym import sweep  # noqa: E402

MARK = "## 5. Sweeps: per-run overhead and the 1,000-run sweep"


def rows(csv_path: Path) -> list[dict[str, str]]:
    with open(csv_path, newline="") as f:
        return list(csv.DictReader(f))


def overhead(runs: int, tmp: Path) -> dict:
    spec = tmp / "overhead.toml"
    spec.write_text(f"""
base = "{ROOT / 'scenarios' / 'scenario1.toml'}"
[run]
t_final = 0.05
[[axes]]
field = "convergence.delta1"
range = {{ start = 20.0, stop = 40.0, num = {runs} }}
""")
    sweep.run_sweep(spec, tmp / "warm", workers=1, progress=False)  # compile / load caches first
    out = tmp / "overhead"
    start = time.perf_counter()
    path = sweep.run_sweep(spec, out, workers=1, progress=False)
    wall = time.perf_counter() - start
    table = rows(path)
    integ = [float(r["integrate_time"]) for r in table]
    worker = [float(r["wall_time"]) - float(r["integrate_time"]) for r in table]
    return {"runs": len(table), "wall": wall, "per_run_total": (wall - sum(integ)) / len(table),
            "worker_median": statistics.median(worker), "steps": int(table[0]["steps_accepted"])}


def big_sweep(tmp: Path, quick: bool) -> dict:
    spec = ROOT / "scenarios" / "sweeps" / "scenario1_gains.toml"
    if quick:
        text = spec.read_text().replace("num = 10", "num = 3")
        spec = tmp / "gains_quick.toml"
        spec.write_text(text.replace('base = "../scenario1.toml"', f'base = "{ROOT / "scenarios" / "scenario1.toml"}"'))
    out = tmp / "gains"
    start = time.perf_counter()
    path = sweep.run_sweep(spec, out, progress=False)
    wall = time.perf_counter() - start
    table = rows(path)
    counts = Counter(r["outcome"] for r in table)
    conv = [float(r["time_to_converge"]) for r in table if r["outcome"] == "converged"]
    steps = sum(int(r["steps_accepted"] or 0) + int(r["steps_rejected"] or 0) for r in table)
    return {"runs": len(table), "wall": wall, "counts": counts, "steps": steps,
            "median_converge": statistics.median(conv) if conv else None, "spec": spec.name}


def section(o: dict, b: dict, quick: bool) -> str:
    load = os.getloadavg()
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    counts = ", ".join(f"{k} {v}" for k, v in sorted(b["counts"].items()))
    median = "" if b["median_converge"] is None else f"{b['median_converge']:.1f} s"
    overhead_ok = "met" if o["per_run_total"] <= 5e-3 else "**missed**"
    lines = [
        MARK, "",
        f"Written by `python3 bench/sweep_bench.py{' --quick' if quick else ''}` (`make bench`) on {stamp}; "
        f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; load average at the end "
        f"{load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f}.", "",
        f"**Overhead per run beyond the integration.** {o['runs']} runs of Scenario 1 of {o['steps']} RK4 steps "
        "each, one worker, after a warm-up sweep (kernels compiled and cached): whole sweep wall time minus the "
        "summed integration time, divided by the runs. This includes parsing and validating each run's "
        "scenario, the start check, the true-clearance post-check, the CSV row and the pool's messaging.", "",
        "| runs | sweep wall time | overhead per run (whole sweep) | worker-side overhead per run (median) | target |",
        "| ---: | ---: | ---: | ---: | --- |",
        f"| {o['runs']} | {o['wall']:.2f} s | {o['per_run_total'] * 1e3:.2f} ms | {o['worker_median'] * 1e3:.2f} ms "
        f"| <= 5 ms: {overhead_ok} |", "",
        f"**The {b['runs']:,}-run sweep** of `scenarios/sweeps/{b['spec']}` (delta1 x delta2 x xi) on every core "
        f"(`ntrailer sweep scenarios/sweeps/scenario1_gains.toml --out DIR`):", "",
        "| runs | wall time | runs / s | RK4 steps / s | outcomes | median time to converge |",
        "| ---: | ---: | ---: | ---: | --- | ---: |",
        f"| {b['runs']:,} | {b['wall']:.1f} s | {b['runs'] / b['wall']:.1f} | {b['steps'] / b['wall']:,.0f} "
        f"| {counts} | {median} |", "",
    ]
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="27 runs instead of 1,000, 60 overhead runs")
    parser.add_argument("--no-write", action="store_true", help="print the section, do not touch BENCHMARKS.md")
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="ntrailer_sweep_bench_"))
    try:
        o = overhead(60 if args.quick else 300, tmp)
        b = big_sweep(tmp, args.quick)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    text = section(o, b, args.quick)
    print(text)
    if not args.no_write:
        path = ROOT / "BENCHMARKS.md"
        old = path.read_text() if path.exists() else "# Benchmarks\n"
        path.write_text(merge_sections(old, text, lambda heading: heading.startswith(MARK), own_preamble=False))
    return 0


if __name__ == "__main__":
    sys.exit(main())
