"""Scale with the number of segments: an imported map with m = 50, 200, 500, 1000 sides.

One workspace (572 x 144 units) with m / 4 rotated squares (one hexagon or pentagon when m is
not a multiple of 4) at seeded random cells of a 32 x 8 grid, imported from GeoJSON with
tolerance 0, for a 2-trailer train (``scenarios/maps/robot_n2.toml``) crossing it. Timed per m:

* the import; generation and the cold numba compile of the shape's module (fresh folder);
* the closed loop ``_rhs`` per call (njit loop at the start state) and the guarded RK4
  (``integrate``, 2,000 steps of pure LbCS), each per barrier;
* ``route.feasibility`` (the no-route test), ``route.plan`` (a fresh plan: a new start each
  repeat), the progress field and one ``escape.train_planner.plan`` of at most 500 expansions;
* verification of a 20,000-record run: ``reproduce.verify`` (per-record clearance of every
  body against every segment, motion between records, the summary with ``metrics``) and
  ``clearance.min_trajectory_clearance`` alone. The records are those of one guarded run,
  repeated in order up to 20,000 when the run ends earlier (the cost is per record).

    python bench/maps_bench.py [--m 50 200 500 1000] [--write]

``--write`` replaces the "Maps: scale with the number of segments" section of BENCHMARKS.md.
Every figure is CPU time of the measuring thread (``time.thread_time``), not wall time: the
machine's cores are shared with other jobs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from ntrailer_sym import clearance, codegen, geometry, kernels, metrics, reproduce, route  # noqa: E402
from ntrailer_sym.escape import progress, train_path, train_planner  # noqa: E402
from ntrailer_sym.integrate import integrate  # noqa: E402
from ntrailer_sym.maps import importer  # noqa: E402

COLS, ROWS, CELL, MARGIN = 32, 8, 16.0, 30.0
ROBOT = ROOT / "scenarios" / "maps" / "robot_n2.toml"
RECORDS = 20_000
# CPU time of this thread (numba, shapely and numpy run in it): the cores are shared with other
# jobs, whose share of them would otherwise be counted, more the longer a measurement lasts
CLOCK = time.thread_time
SECTION = "## Maps: scale with the number of segments"


def map_document(m: int, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    cells = rng.permutation(COLS * ROWS)
    count, extra = divmod(m, 4)
    if extra:
        count -= 1  # one polygon of 4 + extra sides
        extra += 4
    polys = []
    for k in range(count + (1 if extra else 0)):
        c, r = divmod(int(cells[k]), ROWS)
        cx, cy = MARGIN + CELL * (c + 0.5), CELL * (r + 0.5)
        sides = extra if (extra and k == 0) else 4
        rot = rng.uniform(0, 2 * math.pi)
        radius = 3.0 * math.sqrt(2.0)
        ang = rot + 2 * math.pi * np.arange(sides) / sides
        ring = [[round(cx + radius * math.cos(a), 6), round(cy + radius * math.sin(a), 6)] for a in ang]
        polys.append({"type": "Feature", "properties": {},
                      "geometry": {"type": "Polygon", "coordinates": [ring + [ring[0]]]}})
    return {"type": "FeatureCollection", "bbox": [0, 0, 2 * MARGIN + COLS * CELL, ROWS * CELL], "features": polys}


def scenario_for(m: int, folder: Path):  # noqa: ANN201
    path = folder / f"squares_m{m}.geojson"
    path.write_text(json.dumps(map_document(m)))
    t0 = CLOCK()
    imp = importer.build(str(path), str(ROBOT), (MARGIN * 0.7, ROWS * CELL / 2, 0.0),
                         (2 * MARGIN + COLS * CELL - 10.0, ROWS * CELL / 2), tolerance=0.0)
    took = CLOCK() - t0
    assert imp.segments == m, (imp.segments, m)
    return imp.scenario, took


def rhs_per_call(module, x: np.ndarray, p: np.ndarray) -> float:  # noqa: ANN001
    from numba import njit

    rh, ws = module._rhs, module.WORK_SIZE

    @njit(cache=False)
    def loop(x, p, reps):  # noqa: ANN001, ANN202
        g = np.empty(x.shape[0])
        w = np.empty(ws)
        dx = np.empty(x.shape[0])
        nob = np.empty(0)
        acc = 0.0
        for _ in range(reps):
            acc += rh(x, p, g, w, dx, nob)[0]
        return acc

    loop(x, p, 1)
    times = []
    for _ in range(7):
        t0 = CLOCK()
        loop(x, p, 300)
        times.append((CLOCK() - t0) / 300)
    return float(np.median(times))


def best_of(fn, repeats: int = 3) -> float:  # noqa: ANN001
    best = math.inf
    for k in range(repeats):
        t0 = CLOCK()
        fn(k)
        best = min(best, CLOCK() - t0)
    return best


def per_barrier(module, sc, barriers: int) -> tuple[float, float]:  # noqa: ANN001
    """(``_rhs`` per call, guarded RK4 step) per barrier, ns, of ``module`` at the scene's start."""
    x0, p = sc.initial_state(), sc.params()
    opts = replace(sc.integration, t_final=2000 * sc.integration.dt, record_every=100)
    steps = []
    for _ in range(3):
        t0 = CLOCK()
        traj = integrate(module, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)
        steps.append((CLOCK() - t0) / max(traj.steps_accepted + traj.steps_rejected, 1))
    return 1e9 * rhs_per_call(module, x0, p) / barriers, 1e9 * float(np.median(steps)) / barriers


def reference() -> dict:
    """The Scenario 1 shape (n=4, q=8, m=4), measured the same way in the same run: the shape
    whose per-barrier cost 'Where the generated code spends its time' quotes."""
    from ntrailer_sym import scenario

    sc = scenario.load(ROOT / "scenarios" / "scenario1.toml")
    shape = sc.shape
    barriers = 2 + shape.n + shape.bodies * (4 * shape.q + 4 * shape.m + 8)
    module = kernels.load(sc.variant, quiet=True)
    integrate(module, sc.initial_state(), sc.params(), target=sc.target, target_radius=sc.target_radius,
              options=replace(sc.integration, t_final=5 * sc.integration.dt))  # compiled before timing
    rhs, step = per_barrier(module, sc, barriers)
    return {"barriers": barriers, "rhs_per_barrier_ns": rhs, "step_per_barrier_ns": step}


def measure(m: int, folder: Path) -> dict:
    sc, import_time = scenario_for(m, folder)
    shape = sc.shape
    barriers = 2 + shape.n + shape.bodies * (4 * shape.q + 4 * shape.m + 8)
    kdir = folder / f"kernels_m{m}"
    t0 = CLOCK()
    codegen.write_module(sc.variant, kdir)
    gen_time = CLOCK() - t0
    t0 = CLOCK()
    module = kernels.load(sc.variant, directory=kdir, quiet=True)
    x0, p = sc.initial_state(), sc.params()
    integrate(module, x0, p, target=sc.target, target_radius=sc.target_radius,
              options=replace(sc.integration, t_final=5 * sc.integration.dt))
    compile_time = CLOCK() - t0
    rhs = rhs_per_call(module, x0, p)
    opts = replace(sc.integration, t_final=2000 * sc.integration.dt, record_every=100)
    steps = []
    for _ in range(3):
        t0 = CLOCK()
        traj = integrate(module, x0, p, target=sc.target, target_radius=sc.target_radius, options=opts)
        steps.append((CLOCK() - t0) / max(traj.steps_accepted + traj.steps_rejected, 1))
    step = float(np.median(steps))
    sx, sy = sc.start_position
    feas = best_of(lambda k: route.feasibility(replace(sc), (sx + 1e-9 * (k + 1), sy)))
    plan_time = best_of(lambda k: route.plan(replace(sc), sc.escape.margin, start=(sx + 1e-9 * (k + 1), sy)))
    planned = route.plan(replace(sc), sc.escape.margin, start=(sx, sy)) is not None
    t0 = CLOCK()
    field = progress.progress_field(sc)
    field_time = CLOCK() - t0
    margin, goal, tail = train_path.PLANS[0]
    t0 = CLOCK()
    _, report = train_planner.plan(sc, x0[:-2], field, margin=margin, goal=goal, tail=tail, max_expansions=500)
    train_time = CLOCK() - t0
    run_opts = replace(sc.integration, t_final=RECORDS * sc.integration.dt, record_every=1)
    run = integrate(module, x0, p, target=sc.target, target_radius=sc.target_radius, options=run_opts)
    reps = -(-RECORDS // len(run.t))
    idx = np.tile(np.arange(len(run.t)), reps)[:RECORDS]
    t = np.arange(RECORDS) * sc.integration.dt
    long = replace(run, t=t, x=run.x[idx], lyapunov=run.lyapunov[idx], lyapunov_dot=run.lyapunov_dot[idx],
                   sigma1=run.sigma1[idx], sigma2=run.sigma2[idx], min_barrier=run.min_barrier[idx],
                   step=run.step[idx], t_end=float(t[-1]), events=())
    t0 = CLOCK()
    reproduce.verify(sc, long)
    verify_time = CLOCK() - t0
    rb = sc.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    t0 = CLOCK()
    clearance.min_trajectory_clearance(long.x, robot, sc.ellipse_array(), sc.line_array(), *sc.workspace)
    min_clear_time = CLOCK() - t0
    t0 = CLOCK()
    metrics.run_metrics(sc, long, planning_time=0.0, simulation_time=0.0)
    metrics_time = CLOCK() - t0
    return {"m": m, "n": shape.n, "barriers": barriers, "import_s": import_time, "gen_s": gen_time,
            "compile_s": compile_time, "rhs_s": rhs, "rhs_per_barrier_ns": 1e9 * rhs / barriers,
            "step_s": step, "step_per_barrier_ns": 1e9 * step / barriers, "feasibility_s": feas,
            "plan_s": plan_time, "planned": planned, "field_s": field_time, "trainpath_s": train_time,
            "trainpath_expansions": report.expansions, "run_records": int(len(run.t)), "run_outcome": run.outcome,
            "verify_s": verify_time, "min_clearance_s": min_clear_time, "metrics_s": metrics_time}


def growth(rows: list[dict], key: str) -> str:
    """Exponent of a power law through the smallest and largest m."""
    a, b = rows[0], rows[-1]
    if a[key] <= 0 or b[key] <= 0 or a["m"] == b["m"]:
        return "-"
    return f"m^{math.log(b[key] / a[key]) / math.log(b['m'] / a['m']):.2f}"


def report(rows: list[dict], machine: str, ref: dict) -> str:
    cols = [("import", "import_s", 1e3, "ms"), ("generate", "gen_s", 1.0, "s"), ("compile", "compile_s", 1.0, "s"),
            ("`_rhs` / barrier", "rhs_per_barrier_ns", 1.0, "ns"),
            ("guarded step / barrier", "step_per_barrier_ns", 1.0, "ns"),
            ("no-route test", "feasibility_s", 1e3, "ms"), ("route plan", "plan_s", 1e3, "ms"),
            ("progress field", "field_s", 1e3, "ms"), ("train-aware path (500 exp.)", "trainpath_s", 1e3, "ms"),
            ("verify 20,000 records", "verify_s", 1.0, "s"), ("min clearance alone", "min_clearance_s", 1.0, "s"),
            ("metrics", "metrics_s", 1.0, "s")]
    lines = [SECTION, "", f"`python bench/maps_bench.py` ({machine}). " + __doc__.split("\n\n")[1].replace("\n", " "),
             "", "| m | barriers | " + " | ".join(f"{c[0]} ({c[3]})" for c in cols) + " |",
             "|---:|---:|" + "---:|" * len(cols)]
    for r in rows:
        cells = [f"{r[key] * scale:.3g}" for _, key, scale, _ in cols]
        lines.append(f"| {r['m']} | {r['barriers']} | " + " | ".join(cells) + " |")
    lines.append("| growth | | " + " | ".join(growth(rows, key) for _, key, _, _ in cols) + " |")
    lines += ["", "Density: m / 4 of the 256 cells hold an obstacle (" + ", ".join(
        f"m={r['m']}: {-(-r['m'] // 4)}" for r in rows) + "), at least 7.5 units apart: the train (3.4 wide) "
        "fits through every gap, but at the escape strategy's default margin (3 beyond the half width 1.7, "
        "so gaps under 9.4 are closed) the nearly full m = 1000 map has no route, and ``route.plan`` spends "
        "its time proving that. Per-barrier figures are CPU time with other jobs sharing the cores and "
        "their caches (every figure here is CPU time of the measuring thread, `time.thread_time`); the "
        "6.5 ns of 'Where the generated code spends its time' was measured on a quiet machine; what "
        "matters here is that they do not grow with m."]
    at500 = next((r for r in rows if r["m"] == 500), None)
    lines.append("")
    lines.append("Did `route.plan` find a route: " + ", ".join(
        f"m={r['m']}: {'yes' if r['planned'] else 'no'}" for r in rows) + ". The pure LbCS runs behind the "
        "verification (their records repeated in order up to 20,000): " + ", ".join(
        f"m={r['m']}: {r['run_records']} records ({r['run_outcome']})" for r in rows) + ".")
    if at500:
        lines += ["", "Targets at m = 500: route planning <= 200 ms: "
                  f"{1e3 * at500['plan_s']:.0f} ms ({'met' if at500['plan_s'] <= 0.2 else 'missed'}); verification "
                  f"of a 20,000-record run <= 5 s: {at500['verify_s']:.2f} s "
                  f"({'met' if at500['verify_s'] <= 5.0 else 'missed'}); closed loop per barrier ~6.5 ns: "
                  f"{at500['rhs_per_barrier_ns']:.1f} ns per `_rhs` call, against "
                  f"{ref['rhs_per_barrier_ns']:.1f} ns for the Scenario 1 shape (n=4, q=8, m=4: {ref['barriers']} "
                  f"barriers) measured the same way in this run (guarded step {ref['step_per_barrier_ns']:.1f} ns "
                  f"per barrier against {at500['step_per_barrier_ns']:.1f}): the ~6.5 ns is that shape's figure on "
                  "the machine of 'Where the generated code spends its time' (an Intel Xeon, 2026-12-15); per "
                  f"barrier, m = 500 costs {at500['rhs_per_barrier_ns'] / ref['rhs_per_barrier_ns']:.2f}x what "
                  "the Scenario 1 shape costs on this machine."]
    return "\n".join(lines) + "\n"


def write_section(text: str) -> None:
    path = ROOT / "BENCHMARKS.md"
    old = path.read_text()
    if SECTION in old:
        head, rest = old.split(SECTION, 1)
        nxt = rest.find("\n## ")
        old = head + (rest[nxt + 1:] if nxt >= 0 else "")
        path.write_text(old.rstrip("\n") + "\n\n" + text if nxt < 0 else head + text + "\n" + rest[nxt + 1:])
    else:
        path.write_text(old.rstrip("\n") + "\n\n" + text)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--m", type=int, nargs="+", default=[50, 200, 500, 1000])
    parser.add_argument("--write", action="store_true", help="replace the section of BENCHMARKS.md")
    args = parser.parse_args()
    import platform

    start = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    ref = reference()
    print(json.dumps({"reference": ref}), flush=True)
    rows = []
    with tempfile.TemporaryDirectory(prefix="ntrailer_maps_bench_") as tmp:
        for m in sorted(args.m):
            rows.append(measure(m, Path(tmp)))
            print(json.dumps(rows[-1]), flush=True)
    load = " / ".join(f"{v:.2f}" for v in os.getloadavg())
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, {start}, load at end {load}"
    text = report(rows, machine, ref)
    print(text)
    data = {"machine": machine, "reference": ref, "rows": rows}
    (ROOT / "bench" / "maps_last_run.json").write_text(json.dumps(data, indent=1) + "\n")
    if args.write:
        write_section(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
