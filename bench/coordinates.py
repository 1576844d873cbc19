"""State coordinates of the integrator: "accurate" against "direct" on the paper's scenarios.

For each scenario (the bundled files, and each with Table 1's delta1 = 10) both coordinate
systems run the same guarded RK4 from the same start; the table gives the outcome, the end
time, the final distance to the target, the attempted steps and the time per attempted step:
the best of ``--repeat`` runs of each, alternating between the two (compilation excluded).
The ratio is accurate / direct. A second table follows the delta1 runs in accurate coordinates
with a step floor of ``--follow-dt-min`` to where the solution ends.

    python3 bench/coordinates.py [--repeat 3] [--delta1 10] [--follow-dt-min 1e-60]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ntrailer_sym import runner, scenario  # noqa: E402

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"


def run_both(sc: scenario.Scenario, repeat: int) -> dict[str, dict]:
    """Both coordinate systems, alternating (direct, accurate, direct, ...) so that load changes on
    a shared machine hit both alike; the best time per step of each."""
    rows: dict[str, dict] = {}
    for _ in range(repeat):
        for coordinates in ("direct", "accurate"):
            result = runner.run(sc, options=dataclasses.replace(sc.integration, coordinates=coordinates))
            traj = result.trajectory
            steps = traj.steps_accepted + traj.steps_rejected
            per_step = traj.wall_time / max(1, steps)
            if coordinates in rows:
                rows[coordinates]["per_step_us"] = min(rows[coordinates]["per_step_us"], 1e6 * per_step)
                continue
            rows[coordinates] = {"outcome": traj.outcome, "t_end": traj.t_end,
                                 "distance": result.summary["final_distance"], "steps": steps,
                                 "per_step_us": 1e6 * per_step, "failure": traj.failure}
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--delta1", type=float, default=10.0, help="the Table 1 value also run (default 10)")
    parser.add_argument("--follow-dt-min", type=float, default=1e-60,
                        help="step floor for following the delta1 runs to their end (default 1e-60)")
    args = parser.parse_args()
    print("| scenario | delta1 | coordinates | outcome | t end (s) | final distance | steps | us/step | ratio |")
    print("|---|---|---|---|---|---|---|---|---|")
    for path in sorted(SCENARIOS.glob("scenario*.toml")):
        base = scenario.load(path)
        for delta1 in (base.control.delta1, args.delta1):
            sc = base.with_changes({"convergence.delta1": delta1})
            rows = run_both(sc, args.repeat)
            for c, row in rows.items():
                ratio = row["per_step_us"] / rows["direct"]["per_step_us"]
                print(f"| {base.name} | {delta1:g} | {c} | {row['outcome']} | {row['t_end']:.2f} | "
                      f"{row['distance']:.3g} | {row['steps']} | {row['per_step_us']:.1f} | {ratio:.3f} |")
                if row["failure"]:
                    print(f"|  |  |  | ({row['failure']}) |  |  |  |  |  |")
    print()
    print(f"delta1 = {args.delta1:g}, accurate coordinates, dt_min = {args.follow_dt_min:g}: "
          "how far the solution is followed")
    print()
    print("| scenario | outcome | t end (s) | smallest barrier (S1) | L at the end | L at the start |")
    print("|---|---|---|---|---|---|")
    for path in sorted(SCENARIOS.glob("scenario*.toml")):
        base = scenario.load(path)
        options = dataclasses.replace(base.integration, coordinates="accurate", dt_min=args.follow_dt_min)
        sc = base.with_changes({"convergence.delta1": args.delta1})
        traj = runner.run(sc, options=options).trajectory
        print(f"| {base.name} | {traj.outcome} | {traj.t_end:.6f} | {traj.min_barrier.min():.3g} | "
              f"{traj.lyapunov[-1]:.7g} | {traj.lyapunov[0]:.7g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
