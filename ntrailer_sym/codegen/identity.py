"""Which generator wrote a module: its name and the hash of every source its output depends on."""

from __future__ import annotations

import hashlib
from pathlib import Path

GENERATOR = "ntrailer_sym.codegen"
_PACKAGE = Path(__file__).resolve().parent.parent
# what the output depends on: the generator, the symbolic model, the layouts of p and of the variant
SOURCES = ("codegen", "symbolic", "layout.py", "variant.py")


def source_files(root: Path = _PACKAGE) -> list[Path]:
    files: list[Path] = []
    for name in SOURCES:
        path = root / name
        files += sorted(path.glob("*.py")) if path.is_dir() else [path]
    return files


def source_hash(root: Path = _PACKAGE) -> str:
    digest = hashlib.sha256()
    for path in source_files(root):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


# Taken once, at import: the hash must describe the code that is running, not files that
# may have been edited on disk since (which would stamp old output with a new hash).
_HASH_AT_IMPORT = source_hash()


def generator_hash() -> str:
    """Hash of the generator's own source: it changes exactly when the output may."""
    return _HASH_AT_IMPORT
