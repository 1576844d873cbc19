"""Escape on scenes beyond one train among static obstacles: pure LbCS against the escape
strategy on (a) two 4-trailer trains swapping sides through a gap in a wall and (b) one train
with an obstacle crossing its route at up to v_max (docs/escape.md).

``python bench/escape_scenes_bench.py [swap|swap-random|crossing|all] [--limit N] [--escape-only] [--reverse]`` prints
one line per layout (pure / escape outcome, both verified by ``verify.verify``) and the success rates.
``swap-random``: layouts off the ``swap`` grid (narrower and wider gaps, other heights and headings).
Success: every train arrived and ``verify`` finds no collision (at the records and between them).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402

from ntrailer_sym import runner, scenario, verify  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
GAP_HALF = 8.0  # the gap is 16 wide: one 3-wide train passes at a time
GAP_CENTRES = (-10.0, 0.0, 10.0)
HEIGHTS = ((4.0, -4.0), (-4.0, 4.0))
HEADINGS = ((0.0, 0.0), (15.0, -15.0), (-15.0, 15.0), (30.0, 0.0))  # degrees off each train's way


def swap_layouts() -> list[tuple[str, scenario.Scenario]]:
    """24 layouts of the bundled swap scene with a 16-wide gap: gap centre x start heights x headings."""
    base = scenario.load(ROOT / "scenarios" / "trains" / "swap.toml")
    out = []
    for yg, (ya, yb), (ha, hb) in itertools.product(GAP_CENTRES, HEIGHTS, HEADINGS):
        changes = {"lines[0].to": [0.0, yg - GAP_HALF], "lines[1].from": [0.0, yg + GAP_HALF],
                   "trains[0].start.position": [-25.0, ya], "trains[0].target.position": [45.0, ya],
                   "trains[0].start.angles_deg": [ha] * 5,
                   "trains[1].start.position": [25.0, yb], "trains[1].target.position": [-45.0, yb],
                   "trains[1].start.angles_deg": [180.0 + hb] * 5}
        out.append((f"gap y={yg:+g} A y={ya:+g} {ha:+g}deg B y={yb:+g} {hb:+g}deg", base.with_changes(changes)))
    return out


def swap_random_layouts(seed: int = 7, count: int = 8) -> list[tuple[str, scenario.Scenario]]:
    """Swap layouts off the grid: a gap 12, 14 or 20 wide at a random height in [-20, 20], start
    heights in [-15, 15], each train's target at the other's start height, headings in [-30, 30]."""
    base = scenario.load(ROOT / "scenarios" / "trains" / "swap.toml")
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        gap = float(rng.choice([12.0, 14.0, 20.0]))
        yg = round(float(rng.uniform(-20, 20)), 1)
        ya, yb = (round(float(rng.uniform(-15, 15)), 1) for _ in range(2))
        ha, hb = (round(float(rng.uniform(-30, 30)), 1) for _ in range(2))
        changes = {"lines[0].to": [0.0, yg - gap / 2], "lines[1].from": [0.0, yg + gap / 2],
                   "trains[0].start.position": [-25.0, ya], "trains[0].target.position": [45.0, yb],
                   "trains[0].start.angles_deg": [ha] * 5,
                   "trains[1].start.position": [25.0, yb], "trains[1].target.position": [-45.0, ya],
                   "trains[1].start.angles_deg": [180.0 + hb] * 5}
        out.append((f"gap {gap:g} at y={yg:+g} A y={ya:+g} {ha:+g}deg B y={yb:+g} {hb:+g}deg",
                    base.with_changes(changes)))
    return out


def crossing_layouts() -> list[tuple[str, scenario.Scenario]]:
    """40 layouts of the bundled moving crossing scene: its first ellipse crosses the route at
    0.2..1 times the train's v_max, from above or below, at four places along the route."""
    base = scenario.load(ROOT / "scenarios" / "moving" / "crossing.toml")
    v_max = base.limits.v_max
    out = []
    for fraction, x, side in itertools.product((0.2, 0.4, 0.6, 0.8, 1.0), (-15.0, -5.0, 5.0, 15.0), (1.0, -1.0)):
        changes = {"ellipses[0].centre": [x, 20.0 * side],
                   "ellipses[0].motion.velocity": [0.0, -fraction * v_max * side]}
        out.append((f"ellipse at x={x:+g} from {'above' if side > 0 else 'below'} at {fraction:g} v_max",
                    base.with_changes(changes)))
    return out


def success(sc: scenario.Scenario, result: runner.RunResult) -> tuple[bool, bool, str]:
    """(all trains arrived, collision-free by verify's own geometry, a short outcome)."""
    trains = result.summary.trains
    arrived = all(t.status == "arrived" for t in trains)
    row = verify.verify(sc, result.trajectory)
    free = bool(row["collision_free_at_records"] and row["collision_free_between_records"])
    return arrived, free, "/".join(t.status for t in trains) + ("" if free else " COLLISION")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("family", nargs="?", default="swap", choices=("swap", "swap-random", "crossing", "all"))
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--escape-only", action="store_true")
    ap.add_argument("--reverse", action="store_true", help="last layout first (a second process from the other end)")
    args = ap.parse_args()
    families = ("swap", "crossing") if args.family == "all" else (args.family,)
    for fam in families:
        layouts = {"swap": swap_layouts, "swap-random": swap_random_layouts, "crossing": crossing_layouts}[fam]()
        if args.reverse:
            layouts = layouts[::-1]
        if args.limit:
            layouts = layouts[:args.limit]
        module = runner.kernels_for(layouts[0][1], quiet=True)
        counts = {"pure": 0, "escape": 0}
        started = time.perf_counter()
        for name, sc in layouts:
            line = [name]
            for label, enabled in (("pure", False), ("escape", True)):
                if label == "pure" and args.escape_only:
                    continue
                s = replace(sc, escape=replace(sc.escape, enabled=enabled))
                clock = time.perf_counter()
                res = runner.run(s, module=module)
                arrived, free, text = success(s, res)
                counts[label] += arrived and free
                line.append(f"{label}: {text} ({time.perf_counter() - clock:.1f} s)")
            print(" | ".join(line), flush=True)
        n = len(layouts)
        print(f"{fam}: {n} layouts; pure LbCS {counts['pure']}/{n}, escape {counts['escape']}/{n} "
              f"(arrived, no collision); {time.perf_counter() - started:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
