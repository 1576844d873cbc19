"""The escape strategy's leg length bound (escape.LEG_SPEED_FRACTION = kappa) on the paper's
scenarios: one run per line, printing the outcome, end time, legs, replans, the smallest
barrier value and the largest recorded |v|.

    python3 bench/leg_bound.py SCENARIO.toml [delta1=10] [kappa=0.8] [escape=0]

``delta1=`` overrides the file's delta1, ``kappa=`` the bound's fraction, ``escape=0`` runs
the paper's pure LbCS (README, "Leg length bound").
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from ntrailer_sym import escape, runner, scenario  # noqa: E402


def main(argv: list[str]) -> None:
    path, options = argv[0], dict(a.split("=", 1) for a in argv[1:])
    sc = scenario.load(path)
    if "delta1" in options:
        sc = sc.with_changes({"convergence.delta1": float(options["delta1"])})
    if "kappa" in options:
        escape.LEG_SPEED_FRACTION = float(options["kappa"])
    if options.get("escape") == "0":
        sc = replace(sc, escape=replace(sc.escape, enabled=False))
    clock = time.perf_counter()
    result = runner.run(sc)
    s, traj = result.summary, result.trajectory
    esc = s["escape"] or {}
    print(f"{path} {options} {s['outcome']} t_end={traj.t_end:.2f} legs={esc.get('legs')} "
          f"replans={esc.get('replans')} min_barrier={traj.min_barrier.min():.3g} "
          f"max_v={np.abs(traj.x[:, -2]).max():.3f} final_distance={s['final_distance']:.3g} "
          f"wall={time.perf_counter() - clock:.1f}s {s.get('failure', '')[:80]}")


if __name__ == "__main__":
    main(sys.argv[1:])
