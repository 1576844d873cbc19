"""Run, verify and draw a folder of bundled scenarios: ``python -m ntrailer_sym.moving_run``
(``make moving``) and ``python -m ntrailer_sym.multi_run`` (``make trains``) share this driver.

Per scenario: compile (a zero-length run, outside the timing), run, verify by independent geometry,
write trajectory.npz, summary.json, verification.json and the figures into OUT/<name>/ (and an
animation, a README figure when asked), print one table row; exit 1 if a check fails, 2 on a bad file.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from types import ModuleType
from typing import Any

from . import plots, runner
from .scenario import ScenarioError


@dataclass(frozen=True)
class BundledKind:
    """One kind of bundled scenario set and the functions that run, check and draw it."""

    name: str  # the module: python -m ntrailer_sym.<name>; names the error lines
    folder: str  # scenarios/<folder>/*.toml by default
    load: Callable[[Path], Any]
    kernels_for: Callable[[Any], ModuleType]
    run: Callable[..., Any]  # run(scenario, options=..., module=...) -> a result with .trajectory, .summary
    verify: Callable[[Any], dict]  # verify(result) -> row with "ok"
    figures: ModuleType  # write_figures, write_animation, trajectory_figure
    row: Callable[[dict], str]  # the printed table row


def main(kind: BundledKind, description: str, argv: list[str] | None = None) -> int:
    from .kernels import PROJECT_ROOT

    parser = argparse.ArgumentParser(prog=f"python -m ntrailer_sym.{kind.name}", description=description)
    parser.add_argument("--out", default="out", help="output folder; OUT/<name>/ per scenario (default out)")
    parser.add_argument("--scenarios", nargs="+", help=f"TOML files (default: scenarios/{kind.folder}/*.toml)")
    parser.add_argument("--animate", action="store_true", help="also write an animation per scenario")
    parser.add_argument("--docs", metavar="DIR", help="also write DIR/<name>.png (README figure)")
    args = parser.parse_args(argv)
    rows = []
    for path in args.scenarios or sorted((PROJECT_ROOT / "scenarios" / kind.folder).glob("*.toml")):
        try:
            sc = kind.load(path)
        except ScenarioError as err:
            print(f"{kind.name}: error: {err}", file=sys.stderr)
            return 2
        module = kind.kernels_for(sc)
        kind.run(sc, options=replace(sc.integration, t_final=sc.integration.dt), module=module)  # compile
        result = kind.run(sc, module=module)
        row = kind.verify(result)
        target = Path(args.out) / sc.name
        runner.write_outputs(result, target)
        (target / "verification.json").write_text(json.dumps(row, indent=2) + "\n")
        kind.figures.write_figures(sc, result.trajectory, target)
        if args.animate:
            kind.figures.write_animation(sc, result.trajectory, target / plots.animation_filename())
        if args.docs:
            Path(args.docs).mkdir(parents=True, exist_ok=True)
            kind.figures.trajectory_figure(sc, result.trajectory).savefig(Path(args.docs) / f"{sc.name}.png", dpi=62)
        rows.append(row)
        print(kind.row(row), flush=True)
    return 0 if all(r["ok"] for r in rows) else 1
