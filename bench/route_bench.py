"""Route planning time per scene (route.feasibility + the first plan, as escape.run does it),
on the scenes of ``ntrailer fields``, in one process; prints a markdown table.

    python bench/route_bench.py [--seeds 3] [--s1-seeds 200]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from ntrailer_sym import fields, route
from ntrailer_sym.escape.legs import plan_from
from ntrailer_sym.route import clearance as route_clearance
from ntrailer_sym.route import memo as route_memo


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--s1-seeds", type=int, default=200)
    parser.add_argument("--repeat", type=int, default=3, help="time each scene this often, keep the fastest")
    args = parser.parse_args()
    groups: dict[str, list[float]] = {}
    specs = fields.specs([f for f in fields.STATIC_FAMILIES if f != "s1-random"], fields.TRAILERS, range(args.seeds))
    specs += fields.specs(["s1-random"], [4], range(args.s1_seeds))
    for spec in specs:
        sc = fields.scene(spec)
        best = np.inf
        for _ in range(args.repeat):
            route_clearance.GRID_CACHE.clear()  # each repeat plans from scratch, as a first plan on a new map
            route_memo.MEMO.clear()
            t0 = time.perf_counter()
            if route.feasibility(sc) is None:
                plan_from(sc, sc.escape.margin, 0, sc.start_position)
            best = min(best, time.perf_counter() - t0)
        groups.setdefault(spec.family, []).append(1e3 * best)
    print(f"load average at end: {' / '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print("| family | scenes | median (ms) | 95th percentile (ms) | max (ms) | share <= 50 ms |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    every = [v for vals in groups.values() for v in vals]
    for name, vals in [*groups.items(), ("all", every)]:
        v = np.array(vals)
        print(f"| {name} | {len(v)} | {np.median(v):.1f} | {np.percentile(v, 95):.1f} | {v.max():.1f} "
              f"| {np.mean(v <= 50.0):.1%} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
