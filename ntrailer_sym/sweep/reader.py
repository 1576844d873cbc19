"""Reading sweep and tune specs: a TOML file as data with one-line failures, and typed access to
its values, every failure naming the file, the field and the reason."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .. import scenario
from .errors import SweepError

MAX_FILE_BYTES = 8 * 2**20  # a spec or scenario file larger than this is refused before it is read


class ReadFailure(Exception):
    """A spec or scenario file that cannot be read as TOML (its message names the file)."""


def read_document(path: Path) -> dict:
    """A TOML file as data (``scenario.read_toml``); every failure (unreadable, too large,
    not UTF-8, nested too deeply, an integer too long to convert, not TOML) is a
    ``ReadFailure`` with a one-line reason that starts with the file name."""
    try:
        size = path.stat().st_size
    except OSError:
        size = 0  # let the reader name the problem
    if size > MAX_FILE_BYTES:
        raise ReadFailure(f"{path}: too large ({size} bytes; a spec or scenario file is at most "
                           f"{MAX_FILE_BYTES} bytes)")
    try:
        return scenario.read_toml(path, ReadFailure)
    except ReadFailure:
        raise
    except UnicodeDecodeError as err:
        raise ReadFailure(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except RecursionError:
        raise ReadFailure(f"{path}: not valid TOML: nested too deeply") from None
    except (ValueError, MemoryError) as err:  # e.g. an integer with more than 4,300 digits
        raise ReadFailure(f"{path}: not valid TOML: {' '.join(str(err).split())[:200]}") from None


class SpecReader:
    """Typed access to spec values; every failure is one ``error`` (SweepError or a subclass) of one
    line, '<spec>: <where>: <reason>'."""

    def __init__(self, source: str, error: type[SweepError] = SweepError) -> None:
        self.source = source
        self.error = error

    def fail(self, where: str, reason: str) -> SweepError:
        return self.error(" ".join(f"{self.source}: {where}: {reason}".split()))  # always one line

    def number(self, value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {type(value).__name__} {short(value)}")
        try:
            finite = math.isfinite(value)  # an int beyond the float range raises OverflowError
        except OverflowError:
            finite = False
        if not finite:
            raise self.fail(where, f"must be a finite number within the float range, got {short(value)}")
        return value

    def integer(self, value: Any, where: str, minimum: int, maximum: int | None = None) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {type(value).__name__} {short(value)}")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {short(value)}")
        if maximum is not None and value > maximum:
            raise self.fail(where, f"must be <= {maximum}, got {short(value)}")
        return value

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, "must be true or false")
        return value

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"must be a string, got {type(value).__name__}")
        return value

    def table(self, value: Any, where: str, keys: set[str]) -> dict:
        if not isinstance(value, dict):
            raise self.fail(where, f"must be a table, got {type(value).__name__}")
        unknown = sorted(set(value) - keys)
        if unknown:
            raise self.fail(f"{where}.{short(unknown[0], 60)}",
                            f"unknown key (allowed: {', '.join(sorted(keys))})")
        return value


def short(value: Any, limit: int = 80) -> str:
    """repr for messages, cut short (a hostile value may be huge); ints by digit count."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"an integer of {len(str(abs(value))) if abs(value) < 10**4000 else 'over 4000'} digits"
    text = repr(value) if not isinstance(value, str) else value
    return text if len(text) <= limit else text[: limit - 3] + "..."


def flatten(table: dict, prefix: str = "") -> list[tuple[str, Any]]:
    """The leaves of a nested table as (dotted name, value)."""
    out: list[tuple[str, Any]] = []
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, dict):
            out.extend(flatten(value, name))
        else:
            out.append((name, value))
    return out
