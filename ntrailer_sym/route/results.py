"""What a route plan returns (a Route, or NoRoute with the reason), and a route cut into
legs no longer than a bound."""

from __future__ import annotations

import math
from dataclasses import dataclass

Point2 = tuple[float, float]



@dataclass(frozen=True)
class Route:
    """Sub-targets after the start; the last one is the real target."""

    waypoints: tuple[Point2, ...]
    start: Point2
    margin: float  # clearance planned beyond the half width
    inflation: float  # B + margin
    length: float
    planning_time: float  # seconds of wall time

    @property
    def direct(self) -> bool:
        return len(self.waypoints) == 1


@dataclass(frozen=True)
class NoRoute:
    """No collision-free motion exists (a proven necessary condition fails)."""

    reason: str
    planning_time: float


def subdivide(start: Point2, waypoints: tuple[Point2, ...], max_leg: float) -> tuple[Point2, ...]:
    """``waypoints`` with evenly spaced points inserted on every segment (from ``start``) that
    is longer than ``max_leg``, so no two consecutive points are farther apart than it.

    Why (README, "Leg length bound"): the controller's free speed is about the distance to
    its target over delta1; a leg longer than ~delta1 v_max would run at v_max and drive S1 to
    0. The inserted points lie on the route's own segments, so they are as clear as the route."""
    if not max_leg > 0:
        raise ValueError(f"max_leg must be positive, got {max_leg!r}")
    out: list[Point2] = []
    prev = (float(start[0]), float(start[1]))
    for w in waypoints:
        length = math.hypot(w[0] - prev[0], w[1] - prev[1])
        pieces = max(1, math.ceil(length / max_leg - 1e-9))
        for k in range(1, pieces):
            f = k / pieces
            out.append((prev[0] + f * (w[0] - prev[0]), prev[1] + f * (w[1] - prev[1])))
        out.append((float(w[0]), float(w[1])))
        prev = out[-1]
    return tuple(out)
