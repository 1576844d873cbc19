"""The frozen parts of a scene (robot, obstacles, limits, gains, one train) and its document.

Everything here is past the loader: validated, immutable. The document is the parsed TOML
kept as an immutable mapping (``freeze``), so that a changed copy (``with_changes``) can be
re-parsed by exactly the loader that read the file.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from .. import geometry


@dataclass(frozen=True)
class Robot:
    trailers: int
    tractor_length: float  # l0
    trailer_lengths: tuple[float, ...]  # l1..ln
    width: float  # b
    clearance_length: float  # eps1, added at both ends of each body
    clearance_width: float  # eps2, added at both sides

    @property
    def lengths(self) -> tuple[float, ...]:
        return (self.tractor_length, *self.trailer_lengths)

    @property
    def half_lengths(self) -> np.ndarray:
        return (np.array(self.lengths) + 2 * self.clearance_length) / 2

    @property
    def half_width(self) -> float:
        return (self.width + 2 * self.clearance_width) / 2

    def rectangles(self, x: np.ndarray) -> np.ndarray:
        """Corners (..., n+1, 4, 2) of every body's protective rectangle at states x (..., n+5)."""
        return geometry.body_rectangles(x, np.array(self.lengths), self.half_lengths,
                                        np.full(self.trailers + 1, self.half_width))


@dataclass(frozen=True)
class Ellipse:
    centre: tuple[float, float]
    semi_axes: tuple[float, float]


@dataclass(frozen=True)
class Segment:
    start: tuple[float, float]
    end: tuple[float, float]


@dataclass(frozen=True)
class Limits:
    v_max: float
    phi_max: float  # radians
    theta_max: float  # radians


@dataclass(frozen=True)
class Control:
    alpha: np.ndarray  # (n+2,)
    xi: np.ndarray  # (n+1, 2, q)
    xi_star: np.ndarray
    varsigma: np.ndarray  # (n+1, 2, m)
    varsigma_star: np.ndarray
    chi: np.ndarray  # (n+1, 4)
    chi_star: np.ndarray
    delta1: float
    delta2: float


@dataclass(frozen=True)
class Train:
    """One tractor-trailer train: its robot, start, target, limits and gains."""

    name: str
    robot: Robot
    start_position: tuple[float, float]
    start_angles: tuple[float, ...]  # radians, theta0..thetan
    start_velocity: float
    start_omega: float
    target: tuple[float, float]
    target_radius: float
    limits: Limits
    control: Control

    @property
    def omega_max(self) -> float:
        return self.limits.v_max * math.tan(self.limits.phi_max) / self.robot.tractor_length

    @property
    def state_size(self) -> int:
        return self.robot.trailers + 5

    def initial_state(self) -> np.ndarray:
        return np.array([*self.start_position, *self.start_angles, self.start_velocity, self.start_omega])


# ----------------------------------------------------------------------------- the document
def freeze(node: Any) -> Any:
    """A deep immutable copy of a parsed TOML document (tables -> mappings, arrays -> tuples)."""
    if isinstance(node, Mapping):
        return MappingProxyType({k: freeze(v) for k, v in node.items()})
    if isinstance(node, (list, tuple)):
        return tuple(freeze(v) for v in node)
    return node


def thaw(node: Any) -> Any:
    """A plain mutable copy (dicts and lists) of a frozen document, as tomllib returns it."""
    if isinstance(node, Mapping):
        return {k: thaw(v) for k, v in node.items()}
    if isinstance(node, tuple):
        return [thaw(v) for v in node]
    return node


def plain(value: Any) -> Any:
    """A value as TOML would give it: tuples and arrays -> lists, numpy scalars -> Python numbers."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    return value


_PART = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[[0-9]+\])*)")


def dotted_path(key: str) -> list[str | int] | None:
    """'trains[1].target.position' -> ['trains', 1, 'target', 'position']; None if malformed."""
    if not isinstance(key, str) or not key or len(key) > 200:
        return None
    path: list[str | int] = []
    for part in key.split("."):
        match = _PART.fullmatch(part)
        if not match:
            return None
        path.append(match.group(1))
        path += [int(i) for i in re.findall(r"\[([0-9]+)\]", match.group(2))]
    return path


def set_path(doc: dict, path: list[str | int], value: Any) -> str | None:
    """Set ``value`` at ``path`` in a plain document, creating missing tables on the way;
    the reason it cannot be set (an index out of range, a value where a table belongs) or None."""
    node: Any = doc
    for depth, step in enumerate(path[:-1]):
        following = path[depth + 1]
        if isinstance(step, int):
            if not isinstance(node, list) or not 0 <= step < len(node):
                return f"no entry [{step}] here"
            node = node[step]
        else:
            if not isinstance(node, dict):
                return f"{step!r} is inside a value that is not a table"
            if step not in node:
                if isinstance(following, int):
                    return f"no array {step!r} to index"
                node[step] = {}
            node = node[step]
    last = path[-1]
    if isinstance(last, int):
        if not isinstance(node, list) or not 0 <= last < len(node):
            return f"no entry [{last}] here"
    elif not isinstance(node, dict):
        return f"{last!r} is inside a value that is not a table"
    node[last] = value
    return None
