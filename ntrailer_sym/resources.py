"""Where the project's files are: a source checkout or an installed package.

In a source checkout the committed kernel modules live in ``generated/`` and the bundled
scenarios in ``scenarios/`` at the repository's top level.  A wheel (``pip install .``) ships the
same files inside the package, as ``ntrailer_sym/generated/`` and ``ntrailer_sym/scenarios/``
(``[tool.setuptools] package-dir`` in pyproject.toml), never as top-level packages.  Modules
generated on demand go to a per-user cache folder, or to ``$NTRAILER_GENERATED_DIR``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
GENERATED_ENV = "NTRAILER_GENERATED_DIR"


def source_root() -> Path | None:
    """The repository's top folder when this package is used from a source checkout, else None."""
    root = PACKAGE_DIR.parent
    if (root / "pyproject.toml").is_file() and (root / "generated").is_dir() and (root / "scenarios").is_dir():
        return root
    return None


def shipped_generated_dir() -> Path | None:
    """The committed kernel modules: the checkout's generated/, or the copy inside an installed package."""
    root = source_root()
    if root is not None:
        return root / "generated"
    packaged = PACKAGE_DIR / "generated"
    return packaged if packaged.is_dir() else None


def scenarios_dir() -> Path:
    """The bundled scenario files (and ``sweeps/``): the checkout's scenarios/ or the installed copy."""
    root = source_root()
    if root is not None:
        return root / "scenarios"
    return PACKAGE_DIR / "scenarios"


def user_cache_dir() -> Path:
    """Per-user cache for kernel modules generated on demand (and numba's cache beside them)."""
    import platformdirs

    return Path(platformdirs.user_cache_dir("ntrailer_sym", appauthor=False)) / "generated"


def write_atomic(target: Path, data: bytes) -> Path:
    """Write via a temporary file of this process: a reader never sees half a file, and two
    processes writing the same file at once do not clash."""
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=target.stem + ".", suffix=target.suffix + ".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return target
