"""Run, verify and draw a folder of bundled scenes: ``python -m ntrailer_sym.bundled moving`` (``make
moving``), ``... trains`` (``make trains``), or any scene files (``--scenarios``).

Per scene: run (``runner.run``), verify by independent geometry (``verify.verify``), write
trajectory.npz, summary.json, verification.json and the figures into OUT/<name>/ (and an animation,
a README figure when asked). A progress line per scene goes to stderr; the table (a header, then
one row per scene as it finishes, rounded) to stdout; at the end, where the outputs are. Exit 1
if a check fails, 2 on a bad file.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import plots, resources, runner
from .scenario import ScenarioError, load
from .verify import verify

COLUMNS = (("scenario", 22), ("outcome", 36), ("converged at (s)", 16), ("smallest clearance", 18),
           ("between trains", 14), ("between records", 15), ("L-dot deviation", 15), ("compile (s)", 11),
           ("total (s)", 9), ("check", 12))


def _cells(cells: list[str]) -> str:
    return "| " + " | ".join(c.ljust(w) for c, (_, w) in zip(cells, COLUMNS)) + " |"


def header() -> str:
    return "\n".join([_cells([name for name, _ in COLUMNS]), "|" + "|".join("-" * (w + 2) for _, w in COLUMNS) + "|"])


def _num(value: float | None, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def row_text(row: dict, summary: runner.Summary) -> str:
    outcome = row["outcome"]
    if "trains" in row:
        arrived = sum(t["status"] == "arrived" for t in row["trains"])
        outcome += f" ({arrived} of {len(row['trains'])} trains arrived)"
    if "parked" in row:
        outcome += ", in the bay" if row["parked"]["inside"] else ", NOT in the bay"
    return _cells([
        row["scenario"], outcome, _num(row["time_to_converge"], ".1f"),
        f"{row['min_clearance']:.3f} (t = {row['min_clearance_at']['t']:.1f} s)",
        _num(row.get("min_train_train_clearance"), ".3f"), f"{row['min_clearance_between_records_bound']:.3f}",
        f"{row['Ldot_max_rel_deviation']:.1e}", f"{summary.compile_time:.1f}", f"{summary.total_time:.1f}",
        "ok" if row["ok"] else "CHECK FAILED"])


def folder_scenes(name: str) -> list[Path]:
    return sorted((resources.scenarios_dir() / name).glob("*.toml"))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m ntrailer_sym.bundled", description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", nargs="?", default="moving",
                        help="bundled scene folder: scenarios/FOLDER/*.toml (moving, trains; default moving)")
    parser.add_argument("--out", default="out", help="output folder; OUT/<name>/ per scene (default out)")
    parser.add_argument("--scenarios", nargs="+", help="scene TOML files (instead of the folder's)")
    parser.add_argument("--animate", action="store_true", help="also write an animation per scene")
    parser.add_argument("--docs", metavar="DIR", help="also write DIR/<name>.png (README figure)")
    args = parser.parse_args(argv)
    paths = [Path(p) for p in args.scenarios] if args.scenarios else folder_scenes(args.folder)
    if not paths:
        print(f"bundled: error: no scene files in scenarios/{args.folder}/", file=sys.stderr)
        return 2
    try:  # every file is checked before any work
        scenes = [(path, load(path)) for path in paths]
    except ScenarioError as err:
        print(f"bundled: error: {err}", file=sys.stderr)
        return 2
    rows, written = [], []
    print(header(), flush=True)
    for k, (path, sc) in enumerate(scenes, 1):
        print(f"bundled: [{k}/{len(paths)}] {sc.name} ({path}): running, verifying, drawing ...", file=sys.stderr,
              flush=True)
        started = time.perf_counter()
        result = runner.run(sc)
        row = verify(sc, result.trajectory, result.summary)
        target = Path(args.out) / sc.name
        runner.write_outputs(result, target)
        (target / "verification.json").write_text(json.dumps(row, indent=2) + "\n")
        plots.write_figures(sc, result.trajectory, target)
        if args.animate:
            plots.write_animation(sc, result.trajectory, target / plots.animation_filename())
        if args.docs:
            Path(args.docs).mkdir(parents=True, exist_ok=True)
            plots.trajectory_figure(sc, result.trajectory).savefig(Path(args.docs) / f"{sc.name}.png", dpi=62)
        print(f"bundled: [{k}/{len(paths)}] {sc.name}: {result.summary.outcome}, "
              f"{'ok' if row['ok'] else 'CHECK FAILED'} in {time.perf_counter() - started:.1f} s", file=sys.stderr,
              flush=True)
        rows.append(row)
        written.append(target)
        print(row_text(row, result.summary), flush=True)
    print(f"outputs: {', '.join(f'{p}/' for p in written)} (trajectory.npz, summary.json, verification.json, "
          f"figures{', animation' if args.animate else ''})")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
