"""Finding, generating on demand and importing moving-obstacle kernel modules.

They live in ``generated/moving/`` (under ``NTRAILER_GENERATED_DIR`` when set), apart from the
static modules, and are regenerated when their header hash differs from the generator's.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

from . import kernels, moving_codegen
from .kernels import KernelError
from .layout import Shape

_LOADED: dict[tuple[str, str], ModuleType] = {}


def moving_dir() -> Path:
    # $NTRAILER_GENERATED_DIR, else the checkout's generated/, else the per-user cache (installed)
    return kernels.default_gen_dir() / "moving"


def module_path(n: int, q: int, m: int, mdt: str, directory: Path | None = None) -> Path:
    return (directory or moving_dir()) / f"{moving_codegen.module_name(n, q, m, mdt)}.py"


def load(n: int, q: int, m: int, mdt: str = "exact", *, generate_missing: bool = True,
         directory: Path | None = None, quiet: bool = False) -> ModuleType:
    """Import the moving-obstacle module for shape (n, q, m, mdt), generating it if missing or stale."""
    Shape(n, q, m)
    if directory is None:
        # the committed module if it is current, else one generated on demand into the per-user
        # cache (or $NTRAILER_GENERATED_DIR), never into the checkout's generated/
        committed = module_path(n, q, m, mdt, moving_dir())
        fresh = committed.exists() and f"generator source hash {moving_codegen.generator_hash()}" in \
            committed.read_text()[:300]
        directory = moving_dir() if fresh else kernels.on_demand_dir() / "moving"
    path = module_path(n, q, m, mdt, directory)
    key = (str(path), moving_codegen.generator_hash())
    if key in _LOADED:
        return _LOADED[key]
    stale = path.exists() and f"generator source hash {moving_codegen.generator_hash()}" not in path.read_text()[:300]
    if not path.exists() or stale:
        if not generate_missing:
            raise KernelError(f"no {'current ' if stale else ''}moving-obstacle kernels for n={n}, q={q}, m={m}, "
                              f"mdt={mdt} in {directory}; run: ntrailer gen --moving --n {n} --q {q} --m {m}")
        if not quiet:
            print(f"ntrailer: generating moving-obstacle kernels for n={n}, q={q}, m={m}, mdt={mdt} -> {path}",
                  file=sys.stderr)
        moving_codegen.write_module(n, q, m, mdt, directory)
    module = kernels.import_module_file(path)
    _LOADED[key] = module
    return module
