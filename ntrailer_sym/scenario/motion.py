"""Moving obstacles: the motion schema, its runtime vector and plain-numpy motion evaluation.

An ellipse or a segment may carry a ``motion`` table in the scenario file:

* ``velocity = [vx, vy]``: constant velocity from t = 0 on, for ever (the obstacle as written
  is its pose at t = 0);
* ``waypoints = [[t1, x1, y1], [t2, x2, y2], ...]``: a piecewise-linear path of timed
  waypoints of the obstacle's reference point (an ellipse's centre, a segment's ``from``
  endpoint; a segment translates rigidly). Times are strictly increasing and > 0; the path
  starts at the written pose at t = 0 and the obstacle stops at the last waypoint.

Obstacles only translate; semi-axes and segment directions stay as written.

Inside the program every motion is a list of displacement knots (t_j, dx_j, dy_j) with
t_0 = 0 and (dx_0, dy_0) = 0, linear between knots; after the last knot the displacement is
held (waypoints) or extrapolated with the last slope (constant velocity, two knots). The
kernels read the knots from a runtime vector (``motion_vector``), so one compiled module
serves every motion of its shape. ``displacement`` and ``velocity`` evaluate the same
motions with ``numpy.interp``, independently of the generated code.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .reader import Reader, unknown_key_reason

# runtime vector: [kappa, eps, then one header (start, count, extrapolate) per obstacle, then knots]
MOTION_HEADER = 2
MOTION_KEYS = {"velocity", "waypoints", "note"}
CONTROL_KEYS = {"compensation", "eps"}
MAX_WAYPOINTS = 10_000  # bounded memory and kernel scan length for hostile files
MAX_MOTION_VALUE = 1e6  # |velocity|, |waypoint coordinate| (the loader's length bound)
MAX_MOTION_TIME = 1e7  # s, the integrator's t_final bound


@dataclass(frozen=True)
class Motion:
    """Displacement knots of one obstacle: times (K,), offsets (K, 2); see the module doc."""

    times: tuple[float, ...]
    offsets: tuple[tuple[float, float], ...]
    extrapolate: bool

    @classmethod
    def constant_velocity(cls, vx: float, vy: float) -> Motion:
        return cls((0.0, 1.0), ((0.0, 0.0), (vx, vy)), True)

    @classmethod
    def through(cls, reference: tuple[float, float], waypoints: list[tuple[float, float, float]]) -> Motion:
        """Path from ``reference`` at t = 0 through absolute waypoints (t, x, y), then held."""
        times = (0.0, *(w[0] for w in waypoints))
        offsets = ((0.0, 0.0), *((w[1] - reference[0], w[2] - reference[1]) for w in waypoints))
        return cls(times, offsets, False)

    @property
    def max_speed(self) -> float:
        t = np.asarray(self.times)
        d = np.asarray(self.offsets)
        return float(np.max(np.hypot(*(np.diff(d, axis=0) / np.diff(t)[:, None]).T)))


@dataclass(frozen=True)
class MotionControl:
    """What the controllers do with dL/dt (docs/moving_obstacles.md).

    sigma_i gets -kappa max(dL/dt, 0) u_i / (D_i (v^2 + omega^2 + eps^2)), u = (v, omega):
    kappa = 0 gives the paper's controllers unchanged, kappa = 1 cancels a rising dL/dt except
    for the fraction eps^2 / (v^2 + omega^2 + eps^2).
    """

    kappa: float = 1.0
    eps: float = 0.5


def _number(r: Reader, value: Any, where: str, limit: float = MAX_MOTION_VALUE) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise r.fail(where, f"must be a number, got {type(value).__name__} {str(value)[:40]}")
    try:
        value = float(value)
    except OverflowError:
        raise r.fail(where, f"must be at most {limit:g} in size") from None
    if not math.isfinite(value):
        raise r.fail(where, "must be finite")
    if abs(value) > limit:
        raise r.fail(where, f"must be at most {limit:g} in size, got {value:g}")
    return value


def parse_motion(r: Reader, data: Any, where: str, reference: tuple[float, float]) -> Motion:
    """Validate one ``motion`` table (``where`` names it, e.g. ``ellipses[0].motion``)."""
    if not isinstance(data, dict):
        raise r.fail(where, f"must be a table, got {type(data).__name__}")
    unknown = sorted((k for k in data if k not in MOTION_KEYS), key=str)
    if unknown:
        raise r.fail(f"{where}.{unknown[0]}", unknown_key_reason(unknown[0], MOTION_KEYS))
    given = [k for k in ("velocity", "waypoints") if k in data]
    if len(given) != 1:
        raise r.fail(where, "give exactly one of velocity or waypoints")
    if "note" in data and not isinstance(data["note"], str):
        raise r.fail(f"{where}.note", "must be a string")
    if given[0] == "velocity":
        v = data["velocity"]
        if not isinstance(v, list) or len(v) != 2:
            raise r.fail(f"{where}.velocity", "must be a list of 2 numbers [vx, vy]")
        return Motion.constant_velocity(_number(r, v[0], f"{where}.velocity[0]"),
                                        _number(r, v[1], f"{where}.velocity[1]"))
    raw = data["waypoints"]
    if not isinstance(raw, list) or not raw:
        raise r.fail(f"{where}.waypoints", "must be a non-empty list of [t, x, y]")
    if len(raw) > MAX_WAYPOINTS:
        raise r.fail(f"{where}.waypoints", f"at most {MAX_WAYPOINTS} waypoints, got {len(raw)}")
    points: list[tuple[float, float, float]] = []
    previous = 0.0
    for k, w in enumerate(raw):
        at = f"{where}.waypoints[{k}]"
        if not isinstance(w, list) or len(w) != 3:
            raise r.fail(at, "must be a list of 3 numbers [t, x, y]")
        t, x, y = (_number(r, c, f"{at}[{i}]", MAX_MOTION_TIME if i == 0 else MAX_MOTION_VALUE)
                   for i, c in enumerate(w))
        if not t > previous:
            raise r.fail(f"{at}[0]", f"time {t:g} must be after {previous:g} "
                                     "(times strictly increase, the path starts at t = 0)")
        last = points[-1][1:] if points else reference
        if not math.isfinite(math.hypot(x - last[0], y - last[1]) / (t - previous)):
            raise r.fail(at, "implies an infinite speed (waypoints too close in time)")
        points.append((t, x, y))
        previous = t
    return Motion.through(reference, points)


def parse_control(r: Reader, data: Any, where: str = "moving") -> MotionControl:
    """The optional ``[moving]`` table: ``compensation`` (kappa in [0, 1]) and ``eps`` (> 0)."""
    if not isinstance(data, dict):
        raise r.fail(where, f"must be a table, got {type(data).__name__}")
    unknown = sorted((k for k in data if k not in CONTROL_KEYS), key=str)
    if unknown:
        raise r.fail(f"{where}.{unknown[0]}", unknown_key_reason(unknown[0], CONTROL_KEYS))
    default = MotionControl()
    kappa = _number(r, data.get("compensation", default.kappa), f"{where}.compensation")
    if not 0.0 <= kappa <= 1.0:
        raise r.fail(f"{where}.compensation", f"must be in [0, 1], got {kappa:g}")
    eps = _number(r, data.get("eps", default.eps), f"{where}.eps")
    if not eps > 0.0:
        raise r.fail(f"{where}.eps", f"must be positive, got {eps:g}")
    return MotionControl(kappa, eps)


# ----------------------------------------------------------------------------- runtime data
def motion_vector(motions: tuple[Motion | None, ...], control: MotionControl) -> np.ndarray:
    """Flat float64 vector read by the timed kernels.

    [kappa, eps, (start, count, extrapolate) per obstacle (ellipses then segments), knots
    (t, dx, dy) ...]; a static obstacle has count 0.
    """
    head = [control.kappa, control.eps]
    knots: list[float] = []
    start = MOTION_HEADER + 3 * len(motions)
    for mo in motions:
        if mo is None:
            head += [float(start), 0.0, 0.0]
            continue
        head += [float(start + len(knots)), float(len(mo.times)), 1.0 if mo.extrapolate else 0.0]
        for t, (dx, dy) in zip(mo.times, mo.offsets):
            knots += [t, dx, dy]
    return np.array(head + knots, dtype=np.float64)


def displacement(motion: Motion | None, t: np.ndarray | float) -> np.ndarray:
    """Displacement (..., 2) of the obstacle at times t (numpy.interp; independent of the kernels)."""
    t = np.asarray(t, dtype=float)
    if motion is None:
        return np.zeros(t.shape + (2,))
    times = np.asarray(motion.times)
    off = np.asarray(motion.offsets)
    out = np.stack([np.interp(t, times, off[:, 0]), np.interp(t, times, off[:, 1])], axis=-1)
    if motion.extrapolate:
        vel = velocity(motion, t)
        after = (t > times[-1])[..., None]
        out = np.where(after, off[-1] + vel * (t - times[-1])[..., None], out)
    return out


def velocity(motion: Motion | None, t: np.ndarray | float) -> np.ndarray:
    """Velocity (..., 2) at times t: the slope of the piece [t_j, t_j+1) containing t
    (right derivative at a knot); 0 after the last knot unless extrapolated."""
    t = np.asarray(t, dtype=float)
    if motion is None:
        return np.zeros(t.shape + (2,))
    times = np.asarray(motion.times)
    off = np.asarray(motion.offsets)
    slopes = np.diff(off, axis=0) / np.diff(times)[:, None]
    piece = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(slopes) - 1)
    out = slopes[piece]
    if not motion.extrapolate:
        outside = ((t >= times[-1]) | (t < times[0]))[..., None]
        out = np.where(outside, 0.0, out)
    return out


def obstacles_at(ellipses: np.ndarray, lines: np.ndarray, motions: tuple[Motion | None, ...],
                 t: float) -> tuple[np.ndarray, np.ndarray]:
    """Ellipse rows (q, 4) and segment rows (m, 4) translated to their poses at time t."""
    q = ellipses.shape[0]
    ell = ellipses.copy()
    seg = lines.copy()
    for k, mo in enumerate(motions):
        d = displacement(mo, t)
        if k < q:
            ell[k, :2] += d
        else:
            seg[k - q, :2] += d
            seg[k - q, 2:] += d
    return ell, seg
