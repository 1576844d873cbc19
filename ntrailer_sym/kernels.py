"""Finding, generating on demand and importing the generated kernel modules.

Modules live in ``generated/`` at the project root (override with the environment
variable ``NTRAILER_GENERATED_DIR``).  A shape with no module is generated on demand
(about a second of SymPy) and written there, so numba's ``cache=True`` can cache it;
``ntrailer gen`` / ``make gen`` writes them ahead of time.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

from . import codegen
from .layout import Shape

PROJECT_ROOT = Path(__file__).resolve().parent.parent


def generated_dir() -> Path:
    override = os.environ.get("NTRAILER_GENERATED_DIR")
    return Path(override) if override else PROJECT_ROOT / "generated"


class KernelError(RuntimeError):
    """A generated module is missing, stale or cannot be loaded."""


_LOADED: dict[tuple[str, str], ModuleType] = {}


def module_path(n: int, q: int, m: int, mdt: str, directory: Path | None = None) -> Path:
    return (directory or generated_dir()) / f"{codegen.module_name(n, q, m, mdt)}.py"


def load(n: int, q: int, m: int, mdt: str = "exact", *, generate_missing: bool = True,
         directory: Path | None = None, quiet: bool = False) -> ModuleType:
    """Import the module for shape (n, q, m, mdt), generating it first if it is missing.

    A module written by another version of the generator (hash mismatch) is regenerated,
    so kernels never silently disagree with the symbolic model.
    """
    Shape(n, q, m)  # validates the integers the file name is built from
    directory = directory or generated_dir()
    path = module_path(n, q, m, mdt, directory)
    key = (str(path), codegen.generator_hash())
    if key in _LOADED:
        return _LOADED[key]
    stale = path.exists() and f"generator source hash {codegen.generator_hash()}" not in path.read_text()[:300]
    if not path.exists() or stale:
        if not generate_missing:
            raise KernelError(
                f"no {'current ' if stale else ''}kernels for n={n}, q={q}, m={m}, mdt={mdt} in {directory}; "
                f"run: make gen N={n} Q={q} M={m} MDT={mdt}")
        if not quiet:
            print(f"ntrailer: generating kernels for n={n}, q={q}, m={m}, mdt={mdt} -> {path}",
                  file=sys.stderr)
        codegen.write_module(n, q, m, mdt, directory)
    name = f"ntrailer_generated.{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise KernelError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    _LOADED[key] = module
    return module
