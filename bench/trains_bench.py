"""Cost of several trains: a guarded RK4 step of two 4-trailer trains among Scenario 1's obstacles
against one 4-trailer train's step in Scenario 1 (the issue's bound: at most 4x).

``python3 bench/trains_bench.py`` prints both costs per RK4 step attempted (accepted + rejected)
and the ratio (one run, best of 7, same machine).
"""

from __future__ import annotations

import copy
import sys
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from ntrailer_sym import runner, scenario  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TRAIN_TABLES = ("robot", "start", "target", "limits", "control", "convergence")


def two_trains() -> scenario.Scenario:
    """Scenario 1 with a second copy of its train, started and aimed mirrored in y."""
    doc = scenario.read_toml(ROOT / "scenarios" / "scenario1.toml")
    first = {k: copy.deepcopy(doc[k]) for k in TRAIN_TABLES}
    second = copy.deepcopy(first)
    second["start"]["position"] = [-30.0, -45.0]
    second["target"]["position"] = [45.0, 45.0]
    shared = {k: doc[k] for k in ("name", "mdt", "workspace", "ellipses", "lines", "integration")}
    return scenario.parse({**shared, "interaction": {"weight": 0.1}, "trains": [first, second]}, "bench")


def main() -> int:
    t_final = 20.0
    single = scenario.load(ROOT / "scenarios" / "scenario1.toml")
    single = replace(single, integration=replace(single.integration, t_final=t_final))
    module = runner.kernels_for(single, quiet=True)
    runner.run(single, options=replace(single.integration, t_final=single.integration.dt), module=module)
    one = min(t.wall_time / (t.steps_accepted + t.steps_rejected)
              for t in (runner.run(single, module=module).trajectory for _ in range(7)))
    ms = two_trains()
    opts = replace(ms.integration, t_final=t_final)
    mmod = runner.kernels_for(ms, quiet=True)
    runner.run(ms, options=replace(opts, t_final=opts.dt), module=mmod)  # compile or load outside the timing
    two = min(t.wall_time / (t.steps_accepted + t.steps_rejected)
              for t in (runner.run(ms, options=opts, module=mmod).trajectory for _ in range(7)))
    print(f"one train (scenario 1, n=4, q=8, m=4): {one * 1e6:.2f} us per RK4 step")
    print(f"two trains (n=4,4, same obstacles):   {two * 1e6:.2f} us per RK4 step")
    print(f"ratio: {two / one:.2f} (issue's bound: 4)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
