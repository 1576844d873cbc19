"""Finding, generating on demand and importing the generated kernel modules.

Search order for the module of a shape (n, q, m, mdt), when no folder is given:

1. ``$NTRAILER_GENERATED_DIR``, if set;
2. the committed modules shipped with the package: ``generated/`` in a source checkout,
   ``ntrailer_sym/generated/`` inside an installed wheel;
3. the on-demand folder: ``$NTRAILER_GENERATED_DIR`` if set, else the per-user cache
   (``platformdirs.user_cache_dir("ntrailer_sym")/generated``, e.g. ``~/.cache/ntrailer_sym/generated``).

A module is used only if its header carries the current generator hash.  A shape with no
current module is generated into the on-demand folder (about a second of SymPy).  numba's
``cache=True`` writes its cache into ``__pycache__`` beside the imported module, so an
installed package is never written to: a module shipped inside an installed package is copied
into the on-demand folder once and imported from there.  (numba itself would fall back to its
user-wide cache for a read-only folder, but not for root, who can write anywhere.)
"""

from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
from pathlib import Path
from types import ModuleType

from . import codegen, resources
from .layout import Shape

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


def _write_atomic(target: Path, data: bytes) -> Path:
    """Write via a temporary file of this process: a reader never sees half a module, and two
    processes writing the same module at once do not clash."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.stem + ".", suffix=".py.tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target


def _resolve(n: int, q: int, m: int, mdt: str, directory: Path | None, generate_missing: bool,
             quiet: bool) -> Path:
    """The path to import for this shape: found, copied out of an installed package, or generated."""
    name = f"{codegen.module_name(n, q, m, mdt)}.py"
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
                _write_atomic(target, data)
            return target
        target = target_dir / name
        if not generate_missing:
            stale = any((folder / name).exists() for folder in folders)
            raise KernelError(
                f"no {'current ' if stale else ''}kernels for n={n}, q={q}, m={m}, mdt={mdt} in "
                f"{', '.join(map(str, folders))}; run: ntrailer gen --n {n} --q {q} --m {m} --mdt {mdt}")
        if not quiet:
            print(f"ntrailer: generating kernels for n={n}, q={q}, m={m}, mdt={mdt} -> {target}", file=sys.stderr)
        return _write_atomic(target, codegen.generate(n, q, m, mdt).source.encode())
    except OSError as err:
        raise KernelError(f"cannot write kernels into {target_dir}: {err.strerror or err}; "
                          f"set {resources.GENERATED_ENV} to a writable folder") from None


def load(n: int, q: int, m: int, mdt: str = "exact", *, generate_missing: bool = True,
         directory: Path | None = None, quiet: bool = False) -> ModuleType:
    """Import the module for shape (n, q, m, mdt), generating it first if no current one exists.

    With ``directory`` only that folder is searched and written; otherwise ``search_path()``.
    A module written by another version of the generator (hash mismatch) is never used, so
    kernels never silently disagree with the symbolic model.
    """
    Shape(n, q, m)  # validates the integers the file name is built from
    key = (n, q, m, mdt, str(directory), os.environ.get(resources.GENERATED_ENV), codegen.generator_hash())
    if key in _LOADED:
        return _LOADED[key]
    path = _resolve(n, q, m, mdt, directory, generate_missing, quiet)
    module = import_module_file(path)
    _LOADED[key] = module
    return module


def import_module_file(path: Path) -> ModuleType:
    """Import a generated module from its file as ``ntrailer_generated.<stem>`` (shared by the
    static, moving-obstacle and several-trains loaders)."""
    name = f"ntrailer_generated.{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise KernelError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module
