"""Reproduce the paper's three scenarios (Section 7) and verify each run independently.

``python -m ntrailer_sym.reproduce`` (``make scenarios``) runs ``scenarios/scenario{1,2,3}.toml``,
writes ``trajectory.npz``, ``summary.json``, ``verification.json`` and the figures into
``out/<scenario>/`` and prints one table row per scenario; each scenario runs twice, as the
paper's pure LbCS (whatever the file's ``[escape]`` table says) and with the escape strategy
(``escape.py``; written into ``out/<scenario>/escape/``):

    scenario | outcome | time to converge | smallest true clearance | largest L-dot deviation | wall time

What is verified (``verify``), without using the barrier functions for the geometry:

* convergence: outcome ``converged`` (tractor within the target radius with |v|, |omega| below
  the tolerances); for a scenario with a parking bay (two lines whose ``note`` starts with
  "parking bay") also that the tractor's protective rectangle lies between the two bay lines;
* collision-freedom: ``geometry.trajectory_clearance`` (true Euclidean distances between the
  actual rectangles of every body, with clearances eps1 and eps2, and every ellipse, segment and
  the workspace walls) at every record, plus a bound for the motion between records: if no point
  of any rectangle moves more than d_k between records k and k+1 (the largest corner
  displacement; for a rigid motion the displacement of a point is affine in the point, so a
  corner is the worst), the clearance in between is at least (c_k + c_{k+1} - d_k) / 2 (first
  order in the step: within one record the bodies turn by at most ~omega_max dt);
* Lyapunov facts: L never rises between records beyond round-off (the integrator's own
  tolerance l_rtol |L| + l_atol; for an escape run within each leg, since a sub-target switch
  changes the target in L), and L-dot = -delta1 v^2 - delta2 omega^2 at every record
  (largest relative deviation, scaled by max(1, |target|)).

The random obstacle sizes (and Scenario 3's random positions) in the scenario files were drawn with
``random_sizes`` and ``random_band_ellipses`` below; ``tests/test_scenarios.py`` checks that the
files still match them.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import replace
from pathlib import Path

import numpy as np

from . import geometry, layout, resources, runner
from .clearance import trajectory_clearance as pruned_clearance
from .integrate import Trajectory
from .scenario import Scenario, ScenarioError, load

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


# ----------------------------------------------------------------------------- verification
def robot_geometry(scenario: Scenario) -> geometry.RobotGeometry:
    rb = scenario.robot
    return geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)


def clearance(scenario: Scenario, trajectory: Trajectory) -> geometry.TrajectoryClearance:
    """True clearance of every body rectangle against every obstacle and the walls, per record."""
    return pruned_clearance(trajectory.x, robot_geometry(scenario), scenario.ellipse_array(),  # = geometry's, pruned
                            scenario.line_array(), *scenario.workspace)


def record_motion(scenario: Scenario, trajectory: Trajectory, chunk: int = 4096) -> np.ndarray:
    """(T-1,) largest displacement of any rectangle corner between consecutive records."""
    g = robot_geometry(scenario)
    x = trajectory.x
    out = np.empty(max(len(x) - 1, 0))
    for start in range(0, len(out), chunk):
        stop = min(start + chunk, len(out))
        corners = geometry.body_rectangles(x[start: stop + 1], g.lengths, g.half_length, g.half_width)
        d = np.linalg.norm(np.diff(corners, axis=0), axis=-1)  # (k, nb, 4)
        out[start:stop] = d.reshape(d.shape[0], -1).max(axis=1)
    return out


def bay_lines(scenario: Scenario) -> tuple[int, int] | None:
    """Indices of the two segments whose ``note`` starts with "parking bay", read from the file."""
    try:
        data = tomllib.loads(Path(scenario.source).read_text())
    except (OSError, tomllib.TOMLDecodeError):
        return None
    idx = [k for k, seg in enumerate(data.get("lines", []))
           if str(seg.get("note", "")).lower().startswith(BAY_NOTE)]
    if len(idx) != 2:
        return None
    return idx[0], idx[1]


def inside_bay(scenario: Scenario, state: np.ndarray, bay: tuple[int, int]) -> dict:
    """Is the tractor's protective rectangle strictly between the two bay lines?

    Between = every corner lies on the inner side of both lines' supporting lines (the side of
    the other line's midpoint) and projects inside both segments' extent.
    """
    g = robot_geometry(scenario)
    corners = geometry.body_rectangles(np.asarray(state, float), g.lengths, g.half_length, g.half_width)[0]
    segs = scenario.line_array()[list(bay)]
    margins, within = [], []
    for k in range(2):
        a, b = segs[k, :2], segs[k, 2:]
        other_mid = 0.5 * (segs[1 - k, :2] + segs[1 - k, 2:])
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0]])
        if np.dot(other_mid - a, nrm) < 0:
            nrm = -nrm
        margins.append(float(np.min((corners - a) @ nrm)))          # > 0: inner side
        proj = (corners - a) @ d
        within.append(bool(np.all(proj >= 0.0) and np.all(proj <= np.linalg.norm(b - a))))
    return {"inside": bool(min(margins) > 0.0 and all(within)), "margin_to_bay_lines": min(margins),
            "within_bay_length": all(within), "bay_lines": list(bay)}


def verify(scenario: Scenario, trajectory: Trajectory, summary: dict | None = None) -> dict:
    """The three facts of a run (convergence, collision-freedom, Lyapunov), as plain numbers."""
    return verify_details(scenario, trajectory, summary)[0]


def verify_details(scenario: Scenario, trajectory: Trajectory, summary: dict | None = None
                   ) -> tuple[dict, geometry.TrajectoryClearance, np.ndarray]:
    """``verify``'s row, the per-record clearance and the per-interval motion ``record_motion``."""
    summary = summary or runner.summarize(scenario, trajectory)
    x_final = trajectory.x[-1]
    tc = clearance(scenario, trajectory)
    motion = record_motion(scenario, trajectory)
    c = tc.per_record
    between = 0.5 * (c[:-1] + c[1:] - motion) if len(motion) else c.copy()
    k_between = int(np.argmin(between)) if len(between) else 0
    opts = scenario.integration
    L = trajectory.lyapunov
    rises = runner.leg_rises(trajectory)  # an escape run's sub-target switches start a new L
    allowed = opts.l_rtol * np.abs(L[:-1]) + opts.l_atol
    d1, d2 = scenario.control.delta1, scenario.control.delta2
    target = -d1 * trajectory.x[:, -2] ** 2 - d2 * trajectory.x[:, -1] ** 2
    dev = np.abs(trajectory.lyapunov_dot - target) / np.maximum(1.0, np.abs(target))
    where = tc.kind if tc.kind == geometry.KIND_WORKSPACE else f"{tc.kind} {tc.index + 1}"
    result = {
        "scenario": scenario.name,
        "outcome": trajectory.outcome,
        "failure": trajectory.failure,
        "converged": trajectory.outcome == "converged",
        "time_to_converge": trajectory.t_end if trajectory.outcome == "converged" else None,
        "final_distance": summary["final_distance"],
        "target_radius": scenario.target_radius,
        "final_v": float(x_final[-2]),
        "final_omega": float(x_final[-1]),
        "records": int(len(trajectory.t)),
        "record_interval_max": float(np.max(np.diff(trajectory.t))) if len(trajectory.t) > 1 else 0.0,
        "min_clearance": float(tc.minimum),
        "min_clearance_at": {"t": float(trajectory.t[tc.record]), "record": int(tc.record),
                             "body": layout.body_label(tc.body), "against": where},
        "collision_free_at_records": bool(np.all(c > 0.0)),
        "max_motion_between_records": float(motion.max()) if len(motion) else 0.0,
        "min_clearance_between_records_bound": float(between[k_between]) if len(between) else float(c[0]),
        "collision_free_between_records": bool(np.all(between > 0.0)),
        "L_start": float(L[0]),
        "L_end": float(L[-1]),
        "L_max_rise": float(rises.max(initial=0.0)),
        "L_rises_beyond_roundoff": int(np.sum(rises > allowed)),
        "L_non_increasing": bool(np.all(rises <= allowed)),
        "Ldot_max_rel_deviation": float(dev.max()),
        "wall_time": trajectory.wall_time,
        "strategy": summary.get("strategy", "pure LbCS"),
        "legs": len(trajectory.events) + 1,
    }
    bay = bay_lines(scenario)
    if bay is not None:
        result["parked"] = inside_bay(scenario, x_final, bay)
    result["ok"] = bool(result["converged"] and result["collision_free_at_records"]
                        and result["collision_free_between_records"] and result["L_non_increasing"]
                        and result["Ldot_max_rel_deviation"] < 1e-9
                        and (bay is None or result["parked"]["inside"]))
    return result, tc, motion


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
    """Small trajectory PNG for docs/results.md (docs/<scenario>.png)."""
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
    # compile (or load numba's cache) outside the timed run
    runner.run(replace(sc, escape=replace(sc.escape, enabled=False)),
               options=replace(sc.integration, t_final=sc.integration.dt), module=module)
    started = time.perf_counter()
    result = runner.run(sc, module=module)
    row = verify(sc, result.trajectory, result.summary)
    row["total_time"] = time.perf_counter() - started  # integration (+ route planning) + independent checks
    if escape:
        row["scenario"] = f"{sc.name} + escape ({row['legs']} legs)"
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
    p.add_argument("--docs", metavar="DIR",
                   help="also write small trajectory PNGs DIR/<name>.png (the figures of docs/results.md)")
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
    names = sorted({str(r["scenario"]).split(" ")[0] for r in rows})
    print(f"reproduce: outputs in {out}{os.sep}<scenario>/ and {out}{os.sep}<scenario>/escape/ for "
          f"{', '.join(names)} (trajectory.npz, summary.json, verification.json"
          f"{'' if args.no_plots else ', figures'})" + (f"; figures for docs/results.md in {docs}" if docs else ""),
          file=sys.stderr)
    return 0 if all(r["ok"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
