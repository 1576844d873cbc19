"""Field paths into a scenario TOML document: parse, look up, assign, resize for n.

A field path names one value of the scenario document (``control.xi``,
``start.position[0]``, ``ellipses[2].semi_axes[0]``, ``trains[1].control.delta1``,
``ellipses[0].motion.velocity[0]``): the same dotted paths as ``Scenario.with_changes``.  Sweeps, tune and the fields
benchmark all address scenario parameters this way, so a path means the same thing in
every spec.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Iterable, Sequence
from typing import Any

from ..escape.options import ESCAPE_KEYS
from ..scenario import ScenarioError
from ..scenario.tables import TABLES, TOP

Path_ = tuple[str | int, ...]

#: fields that take integers (their values are kept as int)
INTEGER_FIELDS = {("robot", "trailers"), ("integration", "record_every"), ("integration", "max_steps")}
TRAILERS = ("robot", "trailers")


def train_prefix(path: Sequence[str | int]) -> tuple:
    """``("trains", k)`` for a path into train k of a file with ``[[trains]]``, else ``()``."""
    if len(path) >= 2 and path[0] == "trains" and isinstance(path[1], int):
        return tuple(path[:2])
    return ()


def is_trailers(path: Sequence[str | int]) -> bool:
    """A trailer count: ``robot.trailers`` or ``trains[k].robot.trailers``."""
    return tuple(path[len(train_prefix(path)):]) == TRAILERS


def is_integer_field(path: Sequence[str | int]) -> bool:
    """A field that takes integers (of the file or of one train)."""
    return tuple(path) in INTEGER_FIELDS or (bool(train_prefix(path))
                                             and tuple(path[2:]) in INTEGER_FIELDS and is_trailers(path))

_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)")
_MAX_PATH = 200  # characters: a longer path cannot name a scenario field


def parse_path(text: str) -> Path_:
    """'ellipses[2].semi_axes[0]' -> ('ellipses', 2, 'semi_axes', 0); ValueError if malformed."""
    if not isinstance(text, str) or not text:
        raise ValueError("must be a non-empty dotted field path such as control.xi or start.position[0]")
    if len(text) > _MAX_PATH:
        raise ValueError(f"field path of {len(text)} characters is too long to name a scenario field")
    parts: list[str | int] = []
    for seg in text.split("."):
        m = _SEGMENT.fullmatch(seg.strip())
        if not m:
            raise ValueError(f"malformed field path {text!r} (expected e.g. control.xi, start.position[0], "
                             f"ellipses[2].semi_axes[0])")
        parts.append(m.group(1))
        parts.extend(int(i) for i in re.findall(r"\[(\d+)\]", m.group(2)))
    return tuple(parts)


def format_path(path: Sequence[str | int]) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out


def _optional_keys(table: str) -> set[str]:
    required, optional = TABLES.get(table, (set(), set()))
    return required | optional


def check_path(doc: dict, path: Path_) -> Any:
    """Value at ``path`` (None for a known optional key not in the document); ValueError if
    the path does not exist there."""
    node: Any = doc
    for depth, key in enumerate(path):
        last = depth == len(path) - 1
        where = format_path(path[:depth]) or "(top level)"
        if isinstance(key, int):
            if not isinstance(node, list):
                raise ValueError(f"{where} is not a list")
            if key >= len(node):
                raise ValueError(f"index {key} out of range ({where} has {len(node)} entries)")
            node = node[key]
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{where} is not a table")
            if key not in node:
                inner = len(train_prefix(path))  # trains[k].control.xi: the table is control
                rel = depth - inner
                table = path[inner] if rel == 1 and isinstance(path[inner], str) else (
                    path[inner] if rel == 2 and isinstance(path[inner + 1], int) else None)
                if last and table is not None and key in _optional_keys(str(table)):
                    return None
                if last and depth == 0 and key in TOP:
                    return None
                if depth == 0 and key == "escape" and len(path) == 2 and path[1] in ESCAPE_KEYS:
                    return None  # the optional [escape] table: every key has a default
                raise ValueError(f"no such field in the base scenario ({key!r} missing in {where})")
            node = node[key]
    return node


def assign(doc: dict, path: Path_, value: Any) -> None:
    """Set ``path`` in ``doc`` to ``value``; ScenarioError naming the path if it does not exist."""
    node: Any = doc
    if len(path) == 2 and path[0] == "escape" and path[1] in ESCAPE_KEYS and "escape" not in doc:
        doc["escape"] = {}  # the optional [escape] table, absent from the base scenario
    for depth, key in enumerate(path[:-1]):
        try:
            node = node[key]
        except (KeyError, IndexError, TypeError):
            raise ScenarioError(f"{format_path(path)}: no such field "
                                f"({format_path(path[:depth + 1])} does not exist)") from None
    last = path[-1]
    try:
        if isinstance(last, int) and not isinstance(node, list):
            raise TypeError
        node[last] = copy.deepcopy(value) if isinstance(value, (list, dict)) else value
    except (IndexError, TypeError, KeyError):
        where = format_path(path[:-1])
        size = f" ({where} has {len(node)} entries)" if isinstance(node, list) else ""
        raise ScenarioError(f"{format_path(path)}: no such field{size}") from None


def _fit(values: list, length: int, pad: Any) -> list:
    """Truncate or extend ``values`` to ``length``, padding with its last entry (or ``pad``)."""
    if len(values) >= length:
        return values[:length]
    fill = values[-1] if values else pad
    return values + [copy.deepcopy(fill) for _ in range(length - len(values))]


def resize_for_trailers(doc: dict, n: int) -> None:
    """Keep a document (or one train's tables of a file with ``[[trains]]``) consistent after
    its trailer count became ``n``.

    ``start.angles_deg`` is fitted to n+1 entries, a list ``robot.trailer_lengths`` to n,
    ``control.alpha`` (a list) to n+2 and the per-body control weights (lists) to n+1 bodies:
    extra entries are dropped, missing ones repeat the last entry.  Scalars are left alone.
    Callers bound ``n`` first (``layout.MAX_TRAILERS``): the lists grow with it.
    """
    robot = doc.get("robot")
    if isinstance(robot, dict):
        robot["trailers"] = n
        tl = robot.get("trailer_lengths")
        if isinstance(tl, list):
            robot["trailer_lengths"] = _fit(tl, n, robot.get("tractor_length", 1.0))
    start = doc.get("start")
    if isinstance(start, dict) and isinstance(start.get("angles_deg"), list):
        start["angles_deg"] = _fit(start["angles_deg"], n + 1, 0.0)
    control = doc.get("control")
    if isinstance(control, dict):
        if isinstance(control.get("alpha"), list) and control["alpha"]:
            control["alpha"] = _fit(control["alpha"], n + 2, None)
        for key in ("xi", "xi_star", "varsigma", "varsigma_star", "chi", "chi_star"):
            if isinstance(control.get(key), list) and control[key]:
                control[key] = _fit(control[key], n + 1, None)


def trailer_table(doc: dict, path: Sequence[str | int]) -> dict | None:
    """The tables a trailer-count path resizes: the document, or train k's of ``[[trains]]`` (None if absent)."""
    prefix = train_prefix(path)
    if not prefix:
        return doc
    trains = doc.get("trains")
    ok = isinstance(trains, list) and prefix[1] < len(trains) and isinstance(trains[prefix[1]], dict)
    return trains[prefix[1]] if ok else None


def apply_assignments(doc: dict, items: Iterable[tuple[Path_, Any]]) -> dict:
    """Set each (path, value) in ``doc`` (in place); a trailer count is applied first and the
    document resized for it (``resize_for_trailers``), so explicit values still win."""
    items = list(items)
    for path, value in items:
        if is_trailers(path):
            table = trailer_table(doc, path)
            if table is None:
                raise ScenarioError(f"{format_path(path)}: no such field (the file has no "
                                    f"{format_path(train_prefix(path))})")
            resize_for_trailers(table, int(value))
    for path, value in items:
        if not is_trailers(path):
            assign(doc, tuple(path), value)
    return doc
