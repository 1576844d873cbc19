"""Cost of time-dependent kernels: a guarded RK4 step of the moving-obstacle module against the
static module of the same shape, on the bundled crossing scenario (docs/moving_obstacles.md).

``python3 bench/moving_bench.py`` prints one line per module and the ratio (one run, same machine).
The static module integrates the same scenario with the obstacles frozen at their t = 0 poses, so
the two runs take different paths: the cost is compared per RK4 step attempted (accepted + rejected).
"""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ntrailer_sym import runner, scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def per_step(sc: scenario.Scenario, repeats: int = 5) -> tuple[float, int]:
    module = runner.kernels_for(sc, quiet=True)
    runner.run(sc, options=replace(sc.integration, t_final=sc.integration.dt), module=module)  # compile / load
    best, steps = float("inf"), 0
    for _ in range(repeats):
        traj = runner.run(sc, module=module).trajectory  # wall_time: the integration alone
        steps = traj.steps_accepted + traj.steps_rejected
        best = min(best, traj.wall_time / steps)
    return best, steps


def main() -> int:
    sc = scenario.load(ROOT / "scenarios" / "moving" / "crossing.toml")
    sc = replace(sc, integration=replace(sc.integration, t_final=40.0))
    moving_cost, moving_steps = per_step(sc)
    frozen = replace(sc, motions=())
    static_cost, static_steps = per_step(frozen)
    print(f"moving module: {moving_cost * 1e6:.2f} us per RK4 step ({moving_steps} steps in 40 s simulated)")
    print(f"static module: {static_cost * 1e6:.2f} us per RK4 step ({static_steps} steps in 40 s simulated)")
    print(f"ratio moving / static: {moving_cost / static_cost:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
