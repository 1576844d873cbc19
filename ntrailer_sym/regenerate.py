"""Regenerate the committed kernel modules: one per shape used by a bundled scenario.

``python -m ntrailer_sym.regenerate [--out DIR]`` writes them (default: the checkout's generated/;
outside a source checkout --out is required);
the golden test writes them into a temporary folder and diffs against the committed files.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import codegen, resources, scenario
from .variant import Variant

SCENARIO_DIR = resources.scenarios_dir()


def bundled_shapes(scenario_dir: Path = SCENARIO_DIR) -> list[tuple[int, int, int, str]]:
    shapes = set()
    for path in sorted(scenario_dir.glob("*.toml")):
        sc = scenario.load(path)
        shapes.add((sc.shape.n, sc.shape.q, sc.shape.m, sc.mdt))
    return sorted(shapes)


def bundled_moving_shapes(scenario_dir: Path = SCENARIO_DIR / "moving") -> list[tuple[int, int, int, str]]:
    """Shapes of the moving-obstacle scenarios ."""
    return sorted({(sc.shape.n, sc.shape.q, sc.shape.m, sc.mdt)
                   for sc in map(scenario.load, sorted(scenario_dir.glob("*.toml")))})


def bundled_train_shapes(scenario_dir: Path = SCENARIO_DIR / "trains") -> list[tuple[tuple[int, ...], int, int, str]]:
    """Shapes of the static several-trains scenarios (the timed joint modules of trains among moving
    obstacles are not generated here)."""
    found = (v for v in (scenario.load(p).variant for p in sorted(scenario_dir.glob("*.toml"))) if not v.timed)
    return sorted({(v.trains, v.q, v.m, v.mdt) for v in found})


def bundled_variants() -> list[Variant]:
    """Every variant a bundled scenario uses: one committed module each, all in generated/."""
    variants = {Variant.single(*shape) for shape in bundled_shapes()}
    variants |= {Variant.single(*shape, timed=True) for shape in bundled_moving_shapes()}
    variants |= {Variant(tuple(ns), q, m, mdt) for ns, q, m, mdt in bundled_train_shapes()}
    return sorted(variants, key=lambda v: (v.several, v.timed, v.trains, v.q, v.m, v.mdt))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    root = resources.source_root()
    parser.add_argument("--out", type=Path, default=root / "generated" if root else None,
                        help="output folder (default: generated/ of this source checkout)")
    args = parser.parse_args(argv)
    if args.out is None:
        parser.error("not a source checkout: give --out DIR")
    for variant in bundled_variants():
        print(f"wrote {codegen.write_module(variant, args.out)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
