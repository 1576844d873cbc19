"""Reading scenario files: bounded TOML reading, the documented limits and the one error format.

Every error is a ``ScenarioError`` whose message is one line '<file>: <field>: <reason>'; the
CLI prints it and exits with status 2. ``Reader`` checks one value at a time against its
documented range and builds those lines; a Reader for one train of several prefixes every
field with ``trains[k].``.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .. import layout, variant


class ScenarioError(ValueError):
    """Invalid scenario: ``str(err)`` is '<file>: <field>: <reason>'."""


# ----------------------------------------------------------------------------- documented limits
# Sizes are checked before anything of that size is built (docs/scenario_format.md, "Limits").
MAX_TRAILERS = layout.MAX_TRAILERS  # generation + numba's first compile of a new shape stay under ~1 min
MAX_TRAINS = variant.MAX_TRAINS  # the joint L has (trains choose 2) pair blocks
MAX_ELLIPSES = 1000  # obstacles are runtime data: the cost per step grows as (n+1)(q+m)
MAX_LINES = 1000
MAX_FILE_BYTES = 256 * 1024  # tomllib parses ~0.7 MiB/s here (less under load): refused within a second
MAX_LENGTH = 1e6  # |coordinates|, lengths, semi-axes, workspace half sizes, speeds
MIN_LENGTH = 1e-6  # smallest positive length, semi-axis, width, workspace half size, radius, v_max
MAX_WEIGHT = 1e9  # control weights alpha, xi, varsigma, chi and delta1, delta2 ...
MIN_WEIGHT = 1e-12  # ... lie in [MIN_WEIGHT, MAX_WEIGHT]
MAX_ANGLE_DEG = 3600.0  # |start.angles_deg|
MAX_PHI_DEG = 89.9  # omega_max = v_max tan(phi_max) / l0 must stay finite
MAX_THETA_DEG = 180.0  # exclusive: at a 180 deg hitch a trailer lies folded back onto the body ahead
MAX_TOL = 1e6  # v_tol, w_tol, l_rtol, l_atol
DEFAULT_INTERACTION = 0.01  # rho, the weight of each inter-train barrier


def show(value: Any, limit: int = 40) -> str:
    """repr of a value, cut short: an error line must stay one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def display_path(path: str | Path) -> str:
    """A path as it goes into an error line: repr'd if it holds control characters."""
    text = str(path)
    return text if text.isprintable() else repr(text)


def one_line(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def unknown_key_reason(key: Any, valid: Iterable[str]) -> str:
    """'unknown key', with the nearest valid key when one is close (a typo)."""
    if isinstance(key, str):
        near = difflib.get_close_matches(key, sorted(valid), n=1, cutoff=0.6)
        if near:
            return f'unknown key (did you mean "{near[0]}"?)'
    return "unknown key"


class Reader:
    """Checks values and builds the one-line errors of one file (and one train of it)."""

    def __init__(self, source: str | Path, prefix: str = "") -> None:
        self.source = display_path(source)
        self.prefix = prefix

    def train(self, k: int) -> Reader:
        """The reader of train k of several: every field is named ``trains[k].FIELD``."""
        return Reader(self.source, f"trains[{k}].")

    def fail(self, where: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {self.prefix}{where}: {reason}")

    def keys(self, data: dict, where: str, required: set[str], optional: set[str], *,
             missing: str = "missing key") -> None:
        """Refuse an unknown key (naming the nearest valid one) or a missing one."""
        valid = required | optional
        unknown = sorted((k for k in data if k not in valid), key=str)
        if unknown:
            at = f"{where}.{display_path(unknown[0])}" if where else display_path(unknown[0])
            raise self.fail(at, unknown_key_reason(unknown[0], valid))
        absent = sorted(required - set(data))
        if absent:
            raise self.fail(f"{where}.{absent[0]}" if where else absent[0], missing)

    def table(self, data: Any, where: str, required: set[str], optional: set[str] = frozenset()) -> dict:
        if not isinstance(data, dict):
            raise self.fail(where, f"must be a table, got {type(data).__name__}")
        self.keys(data, where, required, set(optional))
        return data

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False,
               low: float | None = None, high: float | None = None) -> float:
        """A finite number (bools refused); ``positive``/``nonneg`` and the range [low, high]:
        ``low`` applies to positive values, ``high`` to the magnitude."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {type(value).__name__} {show(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise self.fail(where, "must be finite (an integer too large for a float)") from None
        if not math.isfinite(value):
            raise self.fail(where, "must be finite")
        if positive and value <= 0:
            raise self.fail(where, f"must be positive, got {value:g}")
        if nonneg and value < 0:
            raise self.fail(where, f"must be non-negative, got {value:g}")
        if high is not None and abs(value) > high:
            raise self.fail(where, f"must be at most {high:g} in magnitude, got {value:g}")
        if low is not None and 0 < value < low:
            raise self.fail(where, f"must be at least {low:g}, got {value:g}")
        return value

    def length(self, value: Any, where: str) -> float:
        return self.number(value, where, positive=True, low=MIN_LENGTH, high=MAX_LENGTH)

    def weight(self, value: Any, where: str) -> float:
        return self.number(value, where, positive=True, low=MIN_WEIGHT, high=MAX_WEIGHT)

    def integer(self, value: Any, where: str, *, minimum: int = 0, maximum: int | None = None,
                why: str = "") -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {type(value).__name__} {show(value)}")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {show(value)}")
        if maximum is not None and value > maximum:
            raise self.fail(where, f"must be at most {maximum}{why}, got {show(value)}")
        return value

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"must be a string, got {type(value).__name__} {show(value)}")
        return value

    def vector(self, value: Any, where: str, length: int, **kw: Any) -> tuple[float, ...]:
        if not isinstance(value, list):
            raise self.fail(where, f"must be a list of {length} numbers, got {type(value).__name__}")
        if len(value) != length:
            raise self.fail(where, f"must have {length} entries, got {len(value)}")
        return tuple(self.number(v, f"{where}[{k}]", **kw) for k, v in enumerate(value))

    def weights(self, value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
        """A positive scalar (same for every index) or a nested list of exactly ``shape``,
        checked element by element (a bool or a list where a number belongs is refused)."""
        if not isinstance(value, list):
            return np.full(shape, self.weight(value, where))
        flat: list[float] = []

        def walk(item: Any, depth: int, path: str) -> None:
            if depth == len(shape):
                flat.append(self.weight(item, path))
                return
            if not isinstance(item, list):
                raise self.fail(path, f"must be a list of {shape[depth]} (shape {shape}, one value per index), "
                                      f"got {type(item).__name__}")
            if len(item) != shape[depth]:
                raise self.fail(path, f"must be a number or have shape {shape} (one value per index): "
                                      f"{shape[depth]} entries here, got {len(item)}")
            for k, sub in enumerate(item):
                walk(sub, depth + 1, f"{path}[{k}]")

        walk(value, 0, where)
        return np.array(flat, dtype=float).reshape(shape)


def read_toml(path: str | Path, error: type[Exception] = ScenarioError) -> dict:
    """Parse a TOML file as data; every failure becomes one one-line ``error`` naming the file.

    Bounded: files above ``MAX_FILE_BYTES`` are refused unread; the bytes must be UTF-8
    (a UTF-8 byte-order mark is allowed); whatever the parser raises (a syntax error,
    nesting too deep for the recursive parser, an integer beyond Python's 4,300-digit
    conversion limit, ...) is reported as the file not being valid TOML.
    """
    path = Path(path)
    shown = display_path(path)
    try:
        if path.exists() and not path.is_file():  # a folder, FIFO or device: never block on it
            raise error(f"{shown}: cannot read: not a regular file")
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise error(f"{shown}: cannot read: {err.strerror or err}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{shown}: too large: more than {MAX_FILE_BYTES // 1024} KiB, the supported maximum")
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0  # a UTF-8 byte-order mark is allowed
    try:
        text = raw[bom:].decode("utf-8")
    except UnicodeDecodeError as err:
        at = bom + err.start
        raise error(f"{shown}: not UTF-8 text: byte 0x{raw[at]:02x} at offset {at}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{shown}: not valid TOML: {one_line(str(err))}") from None
    except RecursionError:
        raise error(f"{shown}: not valid TOML: arrays or tables nested too deeply") from None
    except ValueError as err:  # not a TOMLDecodeError: Python's limit on integer digits
        reason = "an integer with more than 4,300 digits" if "digits" in str(err) else one_line(str(err))
        raise error(f"{shown}: not valid TOML: {reason}") from None
    except Exception as err:  # noqa: BLE001 - whatever else the parser may raise is still bad input
        raise error(f"{shown}: not valid TOML: {one_line(str(err)) or type(err).__name__}") from None
