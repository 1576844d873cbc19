"""bench/run_all.py and bench/sweep_bench.py write their own sections of BENCHMARKS.md and keep
every other section as it is, where it is; so does bench/escape_bench.py."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

BENCH = Path(__file__).resolve().parent.parent / "bench"


def _bench_module(name: str):  # noqa: ANN202
    """A bench/ script as a module (bench/ is not a package; run_all.py imports ``common`` by name)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, BENCH / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


common = _bench_module("common")

OLD = """# Benchmarks

Written on day 1.

## 1. Generation

old gen table

## Targets

old targets

## Errors during the run

* old error

## Escape benchmark

hand-kept escape table

## 6. Tune

tune section
"""

NEW = """# Benchmarks

Written on day 2.

## 1. Generation

new gen table

## 2. numba

new numba table

## Targets

new targets
"""


def owned(heading: str) -> bool:
    return heading.startswith(("## 1. ", "## 2. ", "## Targets", "## Errors during the run"))


def test_a_rerun_replaces_its_sections_and_keeps_the_others_in_place():
    merged = common.merge_sections(OLD, NEW, owned, own_preamble=True)
    pre, sections = common.split_sections(merged)
    assert "day 2" in pre and "day 1" not in pre
    assert [h for h, _ in sections] == ["## 1. Generation", "## 2. numba", "## Targets", "## Escape benchmark",
                                        "## 6. Tune"]
    body = dict(sections)
    assert "new gen table" in body["## 1. Generation"] and "old gen table" not in merged
    assert "old error" not in merged  # an owned section the rerun did not write is gone
    assert body["## Escape benchmark"] == "## Escape benchmark\n\nhand-kept escape table\n\n"
    assert body["## 6. Tune"].rstrip() == "## 6. Tune\n\ntune section"
    assert common.merge_sections(merged, NEW, owned, own_preamble=True) == merged  # idempotent


def test_a_section_script_keeps_the_preamble_and_every_other_section():
    section = "## 6. Tune\n\nnew tune numbers\n"
    merged = common.merge_sections(OLD, section, lambda h: h.startswith("## 6. "), own_preamble=False)
    assert merged.replace("new tune numbers", "tune section") == OLD
    added = common.merge_sections(OLD, "## 5. Sweeps\n\nsweeps\n", lambda h: h.startswith("## 5. "),
                                  own_preamble=False)
    assert added.startswith(OLD.rstrip("\n")) and added.endswith("## 5. Sweeps\n\nsweeps\n")


def test_run_all_claims_every_heading_it_writes():
    run_all = _bench_module("run_all")
    src = (BENCH / "run_all.py").read_text()
    written = [line.split('"')[1] for line in src.splitlines() if '"## ' in line and "L +=" in line]
    assert written and all(run_all._generated(h) for h in written), written


def test_a_partial_run_replaces_only_the_sections_it_ran():
    run_all = _bench_module("run_all")
    old = OLD.replace("## Targets", "## 2. numba\n\nold numba table\n\n## Targets")
    partial = ("# Benchmarks\n\nWritten on day 2 (--only numba).\n\n## 2. numba\n\nnew numba table\n\n"
               "## Targets\n\npartial\n")
    merged = common.merge_sections(old, partial, run_all.owned_by_run(partial, partial=True), own_preamble=False)
    body = dict(common.split_sections(merged)[1])
    assert "day 1" in merged and "day 2" not in merged  # the full run's preamble stays
    assert "old gen table" in body["## 1. Generation"]  # not run: kept
    assert "new numba table" in body["## 2. numba"] and "old numba table" not in merged
    assert "old targets" in body["## Targets"] and "partial" not in merged
    assert "hand-kept escape table" in body["## Escape benchmark"]
    # a full run still drops an owned section it no longer writes
    full = common.merge_sections(old, NEW, run_all.owned_by_run(NEW, partial=False), own_preamble=True)
    assert "old error" not in full and "day 2" in full


def _group(family: str, n: object, scenes: int, pure: int, escape: int) -> list[dict]:
    base = {"family": family, "n": n, "scenes": scenes, "collisions": 0, "success_rate_feasible": escape / scenes,
            "time_ratio_median": 1.0, "time_ratio_max": 1.2}
    return [dict(base, strategy="pure", reached=pure), dict(base, strategy="escape", reached=escape)]


def test_the_escape_section_counts_what_it_ran_and_replaces_its_earlier_headings():
    eb = _bench_module("escape_bench")
    summaries = {"static": _group("walls", 4, 3, 1, 2) + _group("walls", 12, 3, 0, 3) + _group("all", "-", 6, 1, 5)}
    rows = [{"family": "swap", "layout": "a", "pure": {"reached": False, "collision": False, "outcome": "stopped"},
             "escape": {"reached": True, "collision": False, "outcome": "arrived", "time": 150.2}},
            {"family": "swap", "layout": "b", "pure": {"reached": False, "collision": True, "outcome": "x"},
             "escape": {"reached": False, "collision": False, "outcome": "arrived/moving", "time": None}}]
    meta = {"machine": common.machine_description(), "date": "d", "load_start": "1", "load_end": "2", "minutes": 3.0}
    text = eb.section(summaries, {"swap": rows}, eb.QUICK, meta)
    lines = text.splitlines()
    assert "| walls | 4 | 3 | 1 / 3 (33.3%) | 2 / 3 (66.7%) | 66.7% | 0 / 0 | 1.000, 1.200 |" in lines
    assert [line.split(" | ")[1] for line in lines if line.startswith("| walls")] == ["4", "12"]  # n in order
    assert any(line.startswith("| all | - | 6 | 1 / 6") for line in lines)
    assert any("| 2 | 0 / 2 (0.0%) | 1 / 2 (50.0%) | 1 / 0 | 150-150 s |" in line for line in lines)
    assert "- swap, b: escape arrived/moving" in lines
    old = ("# B\n\n## Escape benchmark (`ntrailer fields`)\n\nold fields\n\n## 8. batches\n\nkeep\n\n"
           "## Escape on several trains and moving obstacles (`bench/escape_scenes_bench.py`)\n\nold layouts\n")
    merged = eb.merged(old, text)
    assert [h for h, _ in common.split_sections(merged)[1]] == [eb.HEADING, "## 8. batches"]
    assert "old fields" not in merged and "old layouts" not in merged and "keep" in merged
