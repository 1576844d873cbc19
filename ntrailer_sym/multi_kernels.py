"""Finding, generating on demand and importing several-trains modules (``generated/trains/``)."""

from __future__ import annotations

import sys
from pathlib import Path
from types import ModuleType

from . import codegen, kernels, multi_codegen

_LOADED: dict[tuple[str, str], ModuleType] = {}


def trains_dir() -> Path:
    # $NTRAILER_GENERATED_DIR, else the checkout's generated/, else the per-user cache (installed)
    return kernels.default_gen_dir() / "trains"


def write_module(ns: tuple[int, ...], q: int, m: int, mdt: str, directory: Path) -> Path:
    gm = multi_codegen.generate(ns, q, m, mdt)
    return codegen.write_source(gm.name, gm.source, directory)


def load(ns: tuple[int, ...], q: int, m: int, mdt: str = "exact", *, directory: Path | None = None,
         quiet: bool = False) -> ModuleType:
    """Import the module for trains with n = ns and shared q, m (generated if missing or stale)."""
    file_name = f"{multi_codegen.module_name(tuple(ns), q, m, mdt)}.py"
    if directory is None:
        # the committed module if it is current, else one generated on demand into the per-user
        # cache (or $NTRAILER_GENERATED_DIR), never into the checkout's generated/
        committed = trains_dir() / file_name
        fresh = committed.exists() and f"generator source hash {multi_codegen.generator_hash()}" in \
            committed.read_text()[:300]
        directory = trains_dir() if fresh else kernels.on_demand_dir() / "trains"
    path = directory / file_name
    key = (str(path), multi_codegen.generator_hash())
    if key in _LOADED:
        return _LOADED[key]
    stale = path.exists() and f"generator source hash {multi_codegen.generator_hash()}" not in path.read_text()[:300]
    if not path.exists() or stale:
        if not quiet:
            print(f"ntrailer: generating kernels for trains n={','.join(map(str, ns))}, q={q}, m={m}, mdt={mdt} "
                  f"-> {path}", file=sys.stderr)
        write_module(tuple(ns), q, m, mdt, directory)
    module = kernels.import_module_file(path)
    _LOADED[key] = module
    return module
