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


BUNDLED_FOLDERS = ("", "moving", "trains")  # scenario folders whose scenes get committed modules


def bundled_variants(scenario_dir: Path = SCENARIO_DIR) -> list[Variant]:
    """Every variant a bundled scene uses (one train or several, static or moving obstacles):
    one committed module each, all in generated/."""
    variants = {scenario.load(path).variant for folder in BUNDLED_FOLDERS
                for path in sorted((scenario_dir / folder).glob("*.toml"))}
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
