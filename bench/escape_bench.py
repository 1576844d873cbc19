"""The escape benchmark: pure LbCS against the escape strategy, ``python bench/escape_bench.py``.

Runs every family ``make bench`` reports on (seeded, so a rerun gives the same scenes) and writes
the section "Escape benchmark" of BENCHMARKS.md in place (``common.merge_sections``), keeping the
others:

- ``ntrailer fields``'s one-train static families (ellipse fields, walls, mazes, corridors, bays;
  n in {1, 4, 8, 12}) and Scenario 1 with its ellipses at random places;
- its ``crossing`` (an ellipse crossing the route) and ``passing`` (two trains through a gap)
  families;
- ``bench/escape_scenes_bench.py``'s layouts: two trains swapping sides through a 16-wide gap
  (24 layouts), the same off the grid (other gaps, heights, headings), and the bundled moving
  crossing scene varied (40 layouts).

Success is reaching the target (every train arrived) with no collision, by geometry independent
of the barriers (``clearance`` for the fields, ``verify.verify`` for the layouts).

    python bench/escape_bench.py              # the full run (about 30 min on 2 cores)
    python bench/escape_bench.py --quick      # a few scenes of each (a smoke run; prints, writes nothing)
"""

from __future__ import annotations

import argparse
import functools
import sys
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import common  # noqa: E402
import escape_scenes_bench as scenes  # noqa: E402

HEADING = "## Escape benchmark: pure LbCS against the escape strategy"
# headings of earlier versions of this section, replaced by it
OLD_HEADINGS = ("## Escape benchmark (`ntrailer fields`)",
                "## Escape on several trains and moving obstacles (`bench/escape_scenes_bench.py`)")
LAYOUTS = {"swap": scenes.swap_layouts, "swap-random": scenes.swap_random_layouts,
           "crossing-layouts": scenes.crossing_layouts}
LAYOUT_TEXT = {"swap": "two 4-trailer trains swapping sides through a 16-wide gap (`swap.toml`; gap height x "
                       "start heights x headings)",
               "swap-random": "the same off the grid: gaps 12, 14 or 20 wide, random heights and headings (seed 7)",
               "crossing-layouts": "`moving/crossing.toml` varied: the ellipse crosses at 0.2-1.0 v_max, four "
                                   "places, from either side"}


@dataclass(frozen=True)
class Plan:
    """What one run of the benchmark covers."""

    seeds: int = 3  # per static family, level and n (make fields)
    s1_seeds: int = 100  # Scenario 1 with random ellipses
    crossing_seeds: int = 15
    passing_seeds: int = 8
    layout_limit: int = 0  # 0: every layout
    workers: int = 2


QUICK = Plan(seeds=1, s1_seeds=2, crossing_seeds=1, passing_seeds=1, layout_limit=2)


@functools.cache
def _layouts(family: str) -> list:
    """The family's layouts, built once per process (each is re-parsed through the loader)."""
    return LAYOUTS[family]()


def _layout_row(item: tuple[str, int]) -> dict:
    """One layout of ``escape_scenes_bench`` both ways (a worker rebuilds it from its index)."""
    from ntrailer_sym import runner

    family, index = item
    name, sc = _layouts(family)[index]
    module = runner.kernels_for(sc, quiet=True)
    row = {"family": family, "layout": name}
    for label, enabled in (("pure", False), ("escape", True)):
        s = replace(sc, escape=replace(sc.escape, enabled=enabled))
        result = runner.run(s, module=module)
        arrived, free, text = scenes.success(s, result)
        row[label] = {"reached": arrived and free, "collision": not free, "outcome": text,
                      "time": result.summary.time if arrived else None}
    return row


def run_layouts(plan: Plan) -> dict[str, list[dict]]:
    from ntrailer_sym import fields, runner

    out: dict[str, list[dict]] = {}
    for family in LAYOUTS:
        layouts = _layouts(family)
        count = min(len(layouts), plan.layout_limit or len(layouts))
        runner.kernels_for(layouts[0][1], quiet=False)  # compiled once here; numba's cache serves the workers
        items = [(family, i) for i in range(count)]
        rows = list(fields.parallel_map(_layout_row, items, plan.workers))
        out[family] = sorted(rows, key=lambda r: r["layout"])
    return out


def run_fields(plan: Plan, folder: Path) -> dict[str, list[dict]]:
    """fields' summaries (one line per family, n and strategy) for each group of families."""
    from ntrailer_sym import fields

    groups = {
        "static": dict(families=[f for f in fields.STATIC_FAMILIES if f != "s1-random"],
                       trailers=fields.TRAILERS, seeds=range(plan.seeds)),
        "s1-random": dict(families=["s1-random"], trailers=(4,), seeds=range(plan.s1_seeds)),
        "crossing": dict(families=["crossing"], trailers=(1, 4), seeds=range(plan.crossing_seeds)),
        "passing": dict(families=["passing"], trailers=(4,), seeds=range(plan.passing_seeds)),
    }
    out = {}
    for name, kwargs in groups.items():
        started = time.perf_counter()
        result = fields.run_benchmark(folder / name, workers=plan.workers, progress=False, **kwargs)
        out[name] = result["summary"]
        print(f"escape bench: fields {name}: {result['scenes']} scenes in {time.perf_counter() - started:.0f} s",
              file=sys.stderr, flush=True)
    return out


def _share(k: int, n: int) -> str:
    return f"{k} / {n} ({100.0 * k / n:.1f}%)" if n else "-"


def _ratio(value: float | None) -> str:
    return "-" if value is None else f"{value:.3f}"


def fields_table(summaries: dict[str, list[dict]]) -> str:
    """One line per family and n: scenes, pure and escape reached, collisions, escape's time ratio."""
    lines = ["| family | n | scenes | pure LbCS reached | escape reached | escape reached where a route exists "
             "| collisions (pure / escape) | escape / pure time where both reach: median, max |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"]
    for group in summaries.values():
        by_key = {(r["family"], r["n"], r["strategy"]): r for r in group}
        keys = sorted({(f, n) for f, n, _ in by_key}, key=lambda k: (k[0] == "all", k[0], k[1] if k[1] != "-" else 0))
        for family, n in keys:
            pure, esc = by_key.get((family, n, "pure")), by_key.get((family, n, "escape"))
            if pure is None or esc is None or (family == "all" and len(keys) <= 2):
                continue
            feasible = esc["success_rate_feasible"]
            lines.append(f"| {family} | {n} | {esc['scenes']} | {_share(pure['reached'], pure['scenes'])} | "
                         f"{_share(esc['reached'], esc['scenes'])} | "
                         f"{'-' if feasible is None else f'{100 * feasible:.1f}%'} | "
                         f"{pure['collisions']} / {esc['collisions']} | "
                         f"{_ratio(esc['time_ratio_median'])}, {_ratio(esc['time_ratio_max'])} |")
    return "\n".join(lines)


def layouts_table(layouts: dict[str, list[dict]]) -> str:
    lines = ["| layouts | count | pure LbCS reached | escape reached | collisions (pure / escape) | "
             "escape: simulated time to every target, min-max |", "| --- | ---: | ---: | ---: | ---: | --- |"]
    for family, rows in layouts.items():
        n = len(rows)
        reached = {s: sum(r[s]["reached"] for r in rows) for s in ("pure", "escape")}
        hits = {s: sum(r[s]["collision"] for r in rows) for s in ("pure", "escape")}
        times = [r["escape"]["time"] for r in rows if r["escape"]["reached"]]
        span = f"{min(times):.0f}-{max(times):.0f} s" if times else "-"
        lines.append(f"| {LAYOUT_TEXT[family]} | {n} | {_share(reached['pure'], n)} | "
                     f"{_share(reached['escape'], n)} | {hits['pure']} / {hits['escape']} | {span} |")
    return "\n".join(lines)


def failures(layouts: dict[str, list[dict]]) -> str:
    missed = [f"- {r['family']}, {r['layout']}: escape {r['escape']['outcome']}" for rows in layouts.values()
              for r in rows if not r["escape"]["reached"]]
    return "\n".join(["Layouts escape did not finish (every train's status):", *missed]) if missed else \
        "Escape finished every layout."


def section(summaries: dict[str, list[dict]], layouts: dict[str, list[dict]], plan: Plan, meta: dict) -> str:
    m = meta["machine"]
    return "\n".join([
        HEADING, "",
        "Seeded random scenes and varied bundled scenes, each run with pure LbCS (`[escape] enabled = false`) "
        "and with the escape strategy (the default; docs/escape.md). *Reached*: the target (every train's) with "
        "no collision; collisions by geometry independent of the barriers (`clearance` on the trajectory's "
        "records for `fields`, `verify.verify` at and between the records for the layouts). A scene without a "
        "route (a corridor narrower than the train) counts as not reached; the column *where a route exists* "
        "leaves those out.", "",
        f"**`ntrailer fields`** (`fields.run_benchmark`): the one-train static families with seeds "
        f"0-{plan.seeds - 1} per level and n (as `make fields`), `s1-random` with seeds 0-{plan.s1_seeds - 1}, "
        f"`crossing` (n = 1, 4) with seeds 0-{plan.crossing_seeds - 1}, `passing` with seeds "
        f"0-{plan.passing_seeds - 1}.", "",
        fields_table(summaries), "",
        "**Layouts of the bundled scenes** (`bench/escape_scenes_bench.py`).", "",
        layouts_table(layouts), "",
        failures(layouts), "",
        f"*Machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}, numba {m['numba']}. Command: "
        f"`python bench/escape_bench.py --workers {plan.workers}` ({meta['minutes']:.0f} min). Revision "
        f"{m['revision']}. Date: {meta['date']}; load average (1/5/15 min) at the start {meta['load_start']}, "
        f"at the end {meta['load_end']}.*", ""])


def owned(heading: str) -> bool:
    return heading == HEADING or heading in OLD_HEADINGS


def merged(old: str, text: str) -> str:
    """BENCHMARKS.md with this section written in: where it was, or where its first earlier
    heading was (the other earlier ones go)."""
    if f"\n{HEADING}\n" not in old and f"\n{OLD_HEADINGS[0]}\n" in old:
        old = old.replace(f"\n{OLD_HEADINGS[0]}\n", f"\n{HEADING}\n", 1)
    return common.merge_sections(old, text, owned, own_preamble=False)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a few scenes of each family; prints, writes nothing")
    ap.add_argument("--workers", type=int, default=2, help="parallel processes (default 2)")
    ap.add_argument("--no-write", action="store_true", help="print the section, do not touch BENCHMARKS.md")
    args = ap.parse_args(argv)
    plan = replace(QUICK if args.quick else Plan(), workers=args.workers)
    meta = {"machine": common.machine_description(), "date": common.now_utc(), "load_start": common.loadavg()}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="escape-bench-") as folder:
        summaries = run_fields(plan, Path(folder))
    layouts = run_layouts(plan)
    meta.update(minutes=(time.perf_counter() - started) / 60.0, load_end=common.loadavg())
    text = section(summaries, layouts, plan, meta)
    print(text)
    if not (args.quick or args.no_write):
        path = common.ROOT / "BENCHMARKS.md"
        path.write_text(merged(path.read_text(), text))
        print(f"escape bench: wrote its section of {path}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
