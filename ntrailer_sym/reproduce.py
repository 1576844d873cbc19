"""Reproduce the paper's three scenarios (Section 7) and verify each run independently.

``python -m ntrailer_sym.reproduce`` (``make scenarios``) runs ``scenarios/scenario{1,2,3}.toml``,
writes ``trajectory.npz``, ``summary.json``, ``verification.json`` and the figures into
``out/<scenario>/`` and prints one table row per scenario; each scenario runs twice, as the
paper's pure LbCS (whatever the file's ``[escape]`` table says) and with the escape strategy
(``escape.py``; written into ``out/<scenario>/escape/``):

    scenario | outcome | time to converge | smallest true clearance | largest L-dot deviation | wall time

Each run is verified by ``verify.verify`` (convergence, the parking bay where there is one, true
clearance of every body at every record and a bound between records, L non-increasing within each
leg, the L-dot identity), without using the barrier functions for the geometry.

The random obstacle sizes (and Scenario 3's random positions) in the scenario files were drawn with
``random_sizes`` and ``random_band_ellipses`` below; ``tests/test_scenarios.py`` checks that the
files still match them.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import resources, runner
from .integrate import Trajectory
from .scenario import Scenario, ScenarioError, load
from .verify import verify

SCENARIO_DIR = resources.scenarios_dir()
DEFAULT_SCENARIOS = ("scenario1", "scenario2", "scenario3")
BAY_NOTE = "parking bay"


# ----------------------------------------------------------------------------- random obstacles
def random_sizes(seed: int, count: int, a_range: tuple[float, float] = (1.5, 4.0),
                 b_min: float = 1.0) -> list[tuple[float, float]]:
    """Semi-axes (a, b) of ``count`` ellipses: a ~ U[a_range], b ~ U[b_min, a], rounded to 0.1.

    ``rng = numpy.random.default_rng(seed)``; all a are drawn first, then all b.
    """
    rng = np.random.default_rng(seed)
    a = np.round(rng.uniform(a_range[0], a_range[1], count), 1)
    b = np.round(rng.uniform(b_min, a), 1)
    return [(float(x), float(y)) for x, y in zip(a, b)]


def random_band_ellipses(seed: int, count: int, start: tuple[float, float], target: tuple[float, float],
                         avoid_points: list[tuple[float, float]], *, along: tuple[float, float] = (25.0, 165.0),
                         across: float = 30.0, spacing: float = 14.0, point_gap: float = 12.0,
                         target_gap: float = 22.0) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """Random ellipses (centre, semi-axes) in a band around the start-target line.

    Per candidate: s ~ U[along] along the line from ``start``, o ~ U[-across, across] across it,
    centre rounded to integers, then a ~ U[1.5, 4], b ~ U[1, a] (rounded to 0.1). A candidate is
    rejected if its centre is within ``spacing`` of an accepted centre, within ``point_gap`` of one
    of ``avoid_points`` (e.g. the triangle's vertices and centroid) or within ``target_gap`` of
    the target.
    """
    rng = np.random.default_rng(seed)
    p0, p1 = np.array(start, dtype=float), np.array(target, dtype=float)
    u = (p1 - p0) / np.linalg.norm(p1 - p0)
    nrm = np.array([-u[1], u[0]])
    avoid = np.array(avoid_points, dtype=float).reshape(-1, 2)
    out: list[tuple[tuple[float, float], tuple[float, float]]] = []
    while len(out) < count:
        s = rng.uniform(*along)
        o = rng.uniform(-across, across)
        c = np.round(p0 + s * u + o * nrm, 0)
        a = round(float(rng.uniform(1.5, 4.0)), 1)
        b = round(float(rng.uniform(1.0, a)), 1)
        if any(np.hypot(*(c - np.array(e[0]))) < spacing for e in out):
            continue
        if len(avoid) and np.min(np.hypot(*(avoid - c).T)) < point_gap:
            continue
        if np.hypot(*(c - p1)) < target_gap:
            continue
        out.append(((float(c[0]), float(c[1])), (a, b)))
    return out


# ----------------------------------------------------------------------------- command line
def scenario_path(name: str) -> Path:
    """A path to a TOML file, or a bundled scenario's name (``scenario2``)."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    return SCENARIO_DIR / f"{name}.toml"


def _fmt(value: float | None, spec: str) -> str:
    return "-" if value is None or (isinstance(value, float) and math.isnan(value)) else format(value, spec)


def _outcome(row: dict) -> str:
    if "parked" not in row:
        return row["outcome"]
    return row["outcome"] + (", in the bay" if row["parked"]["inside"] else ", NOT in the bay")


def escape_label(name: str, legs: int) -> str:
    """The table's name of an escape run: ``scenario1 + escape (1 leg)``, ``... (21 legs)``."""
    return f"{name} + escape ({legs} leg{'' if legs == 1 else 's'})"


def table(rows: list[dict]) -> str:
    """Markdown table: one row per verified run (``verify``)."""
    head = ("scenario", "outcome", "time to converge (s)", "smallest true clearance", "largest L-dot deviation",
            "wall time (s)", "with checks (s)")
    body = [(r["scenario"], _outcome(r), _fmt(r["time_to_converge"], ".1f"), _fmt(r["min_clearance"], ".3f"),
             _fmt(r["Ldot_max_rel_deviation"], ".1e"), _fmt(r["wall_time"], ".2f"),
             _fmt(r.get("total_time"), ".1f")) for r in rows]
    widths = [max(len(h), *(len(b[k]) for b in body)) for k, h in enumerate(head)]
    line = lambda cells: "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " |"  # noqa: E731
    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, body)])


def write_doc_figure(scenario: Scenario, trajectory: Trajectory, path: Path) -> Path:
    """Small trajectory PNG for the README (docs/<scenario>.png)."""
    from . import plots

    fig = plots.trajectory_figure(scenario, trajectory)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=62)
    return path


def run_one(path: Path, out: Path | None, *, plots_fmt: str | None, animate: bool, docs: Path | None,
            quiet: bool = False, escape: bool = False) -> dict:
    """Run and verify one scenario: the paper's pure LbCS (whatever the file's ``[escape]``
    says), or with ``escape`` the escape strategy (into OUT/<name>/escape/)."""
    sc = load(path)
    sc = replace(sc, escape=replace(sc.escape, enabled=escape))
    module = runner.kernels_for(sc)
    started = time.perf_counter()
    result = runner.run(sc, module=module)
    row = verify(sc, result.trajectory, result.summary)
    row["total_time"] = time.perf_counter() - started  # compile/load, integration, planning, independent checks
    row["compile_time"] = result.summary.compile_time
    if escape:
        row["scenario"] = escape_label(sc.name, row["legs"])
    if out is not None:
        target = out / sc.name / "escape" if escape else out / sc.name
        runner.write_outputs(result, target)
        (target / "verification.json").write_text(json.dumps(row, indent=2) + "\n")
        if plots_fmt:
            from . import plots
            plots.write_figures(sc, result.trajectory, target, fmt=plots_fmt)
            if animate:
                plots.write_animation(sc, result.trajectory, target / plots.animation_filename(),
                                      progress=not quiet)
    if docs is not None:
        write_doc_figure(sc, result.trajectory, docs / f"{sc.name}{'_escape' if escape else ''}.png")
    return row


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m ntrailer_sym.reproduce",
                                description="Run the paper's scenarios, verify them independently (convergence, "
                                            "true clearance of every body rectangle, L non-increasing, L-dot "
                                            "identity), write figures and print a table.")
    p.add_argument("--out", default="out", help="output folder; each scenario goes to OUT/<name>/ (default out)")
    p.add_argument("--scenarios", nargs="+", default=list(DEFAULT_SCENARIOS), metavar="NAME",
                   help="bundled scenario names or TOML paths (default: scenario1 scenario2 scenario3)")
    p.add_argument("--no-plots", action="store_true", help="do not write figures")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format (default png)")
    p.add_argument("--animate", action="store_true", help="also write an animation per scenario")
    p.add_argument("--docs", metavar="DIR", help="also write small trajectory PNGs DIR/<name>.png (README figures)")
    p.add_argument("--json", metavar="FILE", help="also write every verification row to FILE")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    out = Path(args.out)
    docs = Path(args.docs) if args.docs else None
    rows = []
    for name in args.scenarios:
        path = scenario_path(name)
        print(f"reproduce: running {path} ...", file=sys.stderr, flush=True)
        for escape in (False, True):  # the paper's pure LbCS, then the escape strategy
            try:
                row = run_one(path, out, plots_fmt=None if args.no_plots else args.format, animate=args.animate,
                              docs=docs, escape=escape)
            except ScenarioError as err:
                print(f"reproduce: error: {err}", file=sys.stderr)
                return 2
            print(f"reproduce: {row['scenario']}: {_outcome(row)}, smallest clearance {row['min_clearance']:.3f}, "
                  f"{'ok' if row['ok'] else 'CHECK FAILED'}", file=sys.stderr, flush=True)
            rows.append(row)
    print(table(rows))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
