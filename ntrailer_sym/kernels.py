"""Finding, generating on demand and importing the generated kernel module of a Variant.

One search order for every kind of module (one train or several, static or moving obstacles),
when no folder is given:

1. ``$NTRAILER_GENERATED_DIR``, if set;
2. the committed modules shipped with the package: ``generated/`` in a source checkout,
   ``ntrailer_sym/generated/`` inside an installed wheel;
3. the per-user cache (``platformdirs.user_cache_dir("ntrailer_sym")/generated``, e.g.
   ``~/.cache/ntrailer_sym/generated``), when ``$NTRAILER_GENERATED_DIR`` is not set.

Modules generated on demand go to the on-demand folder: ``$NTRAILER_GENERATED_DIR`` if set, else
the per-user cache.

A module is used only if its header carries the current generator hash.  A variant with no
current module is generated into the on-demand folder (seconds of SymPy), through a temporary
file unique to this process.  numba's ``cache=True`` writes its cache into ``__pycache__`` beside
the imported module, so an installed package is never written to: a module shipped inside an
installed package is copied into the on-demand folder once and imported from there.  (numba
itself would fall back to its user-wide cache for a read-only folder, but not for root, who can
write anywhere.)
"""

from __future__ import annotations

import importlib.util
import os
import sys
from pathlib import Path
from types import ModuleType

from . import codegen, resources
from .variant import Variant

PROJECT_ROOT = resources.PACKAGE_DIR.parent


class KernelError(RuntimeError):
    """A generated module is missing, stale or cannot be loaded."""


def generated_dir() -> Path | None:
    """The folder named by ``$NTRAILER_GENERATED_DIR``, or None when the default search applies."""
    override = os.environ.get(resources.GENERATED_ENV)
    return Path(override) if override else None


def on_demand_dir() -> Path:
    """Where modules generated on demand are written: ``$NTRAILER_GENERATED_DIR`` or the user cache."""
    return generated_dir() or resources.user_cache_dir()


def default_gen_dir() -> Path:
    """Default output of ``ntrailer gen``: ``$NTRAILER_GENERATED_DIR``, else the checkout's
    ``generated/`` (the project's layout), else the on-demand folder."""
    override = generated_dir()
    if override is not None:
        return override
    root = resources.source_root()
    return root / "generated" if root is not None else resources.user_cache_dir()


def search_path() -> list[Path]:
    """Folders searched, in order, when ``load`` is given no folder."""
    folders = [generated_dir(), resources.shipped_generated_dir(), on_demand_dir()]
    unique: list[Path] = []
    for folder in folders:
        if folder is not None and folder not in unique:
            unique.append(folder)
    return unique


_LOADED: dict[tuple, ModuleType] = {}


def is_current(path: Path) -> bool:
    """True if ``path`` exists and was written by this version of the generator."""
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            head = f.read(300)
    except OSError:
        return False
    return f"generator source hash {codegen.generator_hash()}" in head


def resolve(variant: Variant, directory: Path | None = None, *, generate_missing: bool = True,
            quiet: bool = False) -> Path:
    """The path to import for this variant: found, copied out of an installed package, or generated."""
    name = f"{codegen.module_name(variant)}.py"
    folders = [directory] if directory is not None else search_path()
    target_dir = directory if directory is not None else on_demand_dir()
    packaged = resources.shipped_generated_dir() if resources.source_root() is None else None
    try:
        for folder in folders:
            path = folder / name
            if not is_current(path):
                continue
            if packaged is None or folder != packaged:
                return path
            target = target_dir / name
            data = path.read_bytes()
            if not (target.exists() and target.read_bytes() == data):
                resources.write_atomic(target, data)
            return target
        target = target_dir / name
        if not generate_missing:
            stale = any((folder / name).exists() for folder in folders)
            raise KernelError(f"no {'current ' if stale else ''}kernels for {variant.describe()} in "
                              f"{', '.join(map(str, folders))}; run: {variant.gen_command()}")
        if not quiet:
            print(f"ntrailer: generating kernels for {variant.describe()} (first use of this shape on this machine) "
                  f"-> {target}", file=sys.stderr)
        return resources.write_atomic(target, codegen.generate(variant).source.encode())
    except OSError as err:
        raise KernelError(f"cannot write kernels into {target_dir}: {err.strerror or err}; "
                          f"set {resources.GENERATED_ENV} to a writable folder") from None


def load(variant: Variant | int, q: int | None = None, m: int | None = None, mdt: str = "exact", *,
         generate_missing: bool = True, quiet: bool = False, directory: Path | None = None) -> ModuleType:
    """Import the module of ``variant``, generating it first if no current one exists.

    ``load(n, q, m, mdt)`` is short for ``load(Variant.single(n, q, m, mdt))``, the single-train
    static module.  With ``directory`` only that folder is searched and written; otherwise
    ``search_path()``.  A module written by another version of the generator (hash mismatch)
    is never used, so kernels never silently disagree with the symbolic model.
    """
    if not isinstance(variant, Variant):
        if q is None or m is None:
            raise TypeError("load(variant) or load(n, q, m, mdt)")
        variant = Variant.single(variant, q, m, mdt)
    elif q is not None or m is not None:
        raise TypeError("load(variant) takes no q, m")
    key = (variant, str(directory), os.environ.get(resources.GENERATED_ENV), codegen.generator_hash())
    if key in _LOADED:
        return _LOADED[key]
    module = import_module_file(resolve(variant, directory, generate_missing=generate_missing, quiet=quiet))
    _LOADED[key] = module
    return module


def import_module_file(path: Path) -> ModuleType:
    """Import a generated module from its file as ``ntrailer_generated.<stem>``."""
    name = f"ntrailer_generated.{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise KernelError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
