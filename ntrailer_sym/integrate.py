"""Guarded fixed-step Runge-Kutta integration of the closed loop.

The method is data (a Butcher tableau); the loop itself is compiled into every generated
module (see ``templates.RK_LOOP``) so that it and the kernels share numba's cache.

Why guarded: the closed loop is stiff near barriers (with Table 1 parameters the sigma1
denominator reaches ~1e5 near v_max), and unguarded RK4 left the admissible domain at
dt = 0.01, 0.002 and 0.0005.  Exact solutions never leave it (L is non-increasing), so a
step that leaves it, or raises L beyond round-off, is a numerical error: it is rejected
and retried with dt halved, down to ``dt_min``; reaching that floor ends the run as
``left-domain`` and names the barrier.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import layout
from .layout import Shape

OUTCOMES = ("converged", "left-domain", "stalled", "timeout", "no-route")  # no-route: escape, before any step
FAILURE_KINDS = ("barrier not positive", "non-finite value", "L increased beyond round-off")


@dataclass(frozen=True)
class ButcherTableau:
    """Explicit Runge-Kutta method: x' = x + h sum b_j k_j, k_s = f(x + h sum_{j<s} a_sj k_j)."""

    name: str
    a: tuple[tuple[float, ...], ...]
    b: tuple[float, ...]
    order: int

    def __post_init__(self) -> None:
        s = len(self.b)
        if len(self.a) != s or any(len(row) != s for row in self.a):
            raise ValueError(f"{self.name}: a must be {s}x{s}")
        if any(self.a[i][j] != 0.0 for i in range(s) for j in range(i, s)):
            raise ValueError(f"{self.name}: a must be strictly lower triangular (explicit method)")
        if abs(sum(self.b) - 1.0) > 1e-14:
            raise ValueError(f"{self.name}: weights b must sum to 1")

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.a, dtype=np.float64), np.array(self.b, dtype=np.float64)


RK4 = ButcherTableau(
    "rk4",
    a=((0.0, 0.0, 0.0, 0.0), (0.5, 0.0, 0.0, 0.0), (0.0, 0.5, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    order=4,
)
EULER = ButcherTableau("euler", a=((0.0,),), b=(1.0,), order=1)
HEUN = ButcherTableau("heun", a=((0.0, 0.0), (1.0, 0.0)), b=(0.5, 0.5), order=2)
METHODS: dict[str, ButcherTableau] = {t.name: t for t in (RK4, HEUN, EULER)}


@dataclass(frozen=True)
class IntegrationOptions:
    """Step control and stopping rules (all times in seconds of simulated time)."""

    dt: float = 0.01
    t_final: float = 300.0
    record_every: int = 10  # record every this many nominal steps (dt * record_every)
    dt_min: float = 1e-7  # refinement floor: a step still failing below it ends the run
    l_rtol: float = 1e-9  # allowed rise of L per step, relative to |L| (round-off)
    l_atol: float = 1e-12
    v_tol: float = 1e-2  # |v| below this counts as stopped
    w_tol: float = 1e-2  # |omega| below this counts as stopped
    stall_time: float = 20.0  # stopped away from the target this long -> stalled
    max_steps: int = 50_000_000
    method: str = "rk4"

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {sorted(METHODS)}")
        for name in ("dt", "t_final", "dt_min", "v_tol", "w_tol", "stall_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive")
        if self.dt_min > self.dt:
            raise ValueError("dt_min must not exceed dt")
        if self.record_every < 1:
            raise ValueError("record_every must be >= 1")


@dataclass(frozen=True)
class Event:
    """A sub-target switch of the escape strategy: from record ``record`` on (the same
    time and state as the record before it), the controller steers to ``target``."""

    t: float
    record: int
    target: tuple[float, float]
    kind: str  # "reached" (within the switch radius) or "replanned" (after a stall)


@dataclass(frozen=True)
class Trajectory:
    """Recorded run. ``x`` rows follow ``state_names``; scalars are per record."""

    shape: Shape
    state_names: tuple[str, ...]
    t: np.ndarray
    x: np.ndarray
    lyapunov: np.ndarray
    lyapunov_dot: np.ndarray
    sigma1: np.ndarray
    sigma2: np.ndarray
    min_barrier: np.ndarray
    step: np.ndarray
    outcome: str
    steps_accepted: int
    steps_rejected: int
    t_end: float
    failure: str = ""  # for left-domain: which barrier and why
    wall_time: float = 0.0  # the integration itself
    compile_time: float = 0.0  # numba compile or cache load before it (0 once warm)
    events: tuple[Event, ...] = ()  # escape: sub-target switches (each starts a new leg)
    first_target: tuple[float, float] | None = None  # escape: the first leg's sub-target
    routes: tuple[tuple[float, tuple[float, float], tuple[tuple[float, float], ...]], ...] = ()  # escape: every
    # plan as (time, from, corners), the last corner being the target

    def leg_starts(self) -> np.ndarray:
        """Record index where each leg starts (0 and every event's record)."""
        return np.array([0, *(e.record for e in self.events)], dtype=int)

    def save(self, path) -> None:  # noqa: ANN001
        np.savez_compressed(
            path, t=self.t, x=self.x, lyapunov=self.lyapunov, lyapunov_dot=self.lyapunov_dot,
            sigma1=self.sigma1, sigma2=self.sigma2, min_barrier=self.min_barrier, step=self.step,
            state_names=np.array(self.state_names), shape=np.array([self.shape.n, self.shape.q, self.shape.m]),
            outcome=np.array(self.outcome), failure=np.array(self.failure),
            counts=np.array([self.steps_accepted, self.steps_rejected]), t_end=np.array(self.t_end),
            event_t=np.array([e.t for e in self.events], dtype=float),
            event_record=np.array([e.record for e in self.events], dtype=int),
            event_target=np.array([e.target for e in self.events], dtype=float).reshape(-1, 2),
            event_kind=np.array([e.kind for e in self.events], dtype=str),
            first_target=np.array(self.first_target if self.first_target else (), dtype=float),
            route_t=np.array([r[0] for r in self.routes], dtype=float),
            route_points=np.array([p for r in self.routes for p in (r[1], *r[2])], dtype=float).reshape(-1, 2),
            route_sizes=np.array([1 + len(r[2]) for r in self.routes], dtype=int),
        )

    @classmethod
    def load(cls, path) -> Trajectory:  # noqa: ANN001
        with np.load(path, allow_pickle=False) as z:
            n, q, m = (int(v) for v in z["shape"])
            events: tuple[Event, ...] = ()
            first, routes = None, ()
            if "event_t" in z.files:
                events = tuple(Event(float(t), int(r), (float(xy[0]), float(xy[1])), str(k)) for t, r, xy, k in
                               zip(z["event_t"], z["event_record"], z["event_target"], z["event_kind"]))
                first = tuple(float(v) for v in z["first_target"]) or None
                ends = np.cumsum(z["route_sizes"])
                pts = [tuple(map(float, p)) for p in z["route_points"]]
                routes = tuple((float(t), pts[e - k], tuple(pts[e - k + 1: e]))
                               for t, k, e in zip(z["route_t"], z["route_sizes"], ends))
            return cls(Shape(n, q, m), tuple(str(s) for s in z["state_names"]), z["t"], z["x"],
                       z["lyapunov"], z["lyapunov_dot"], z["sigma1"], z["sigma2"], z["min_barrier"],
                       z["step"], str(z["outcome"]), int(z["counts"][0]), int(z["counts"][1]),
                       float(z["t_end"]), str(z["failure"]), events=events, first_target=first,
                       routes=routes)


def integrate(module: ModuleType, x0: np.ndarray, params: np.ndarray, *, target: tuple[float, float],
              target_radius: float, options: IntegrationOptions = IntegrationOptions(),
              arrive_without_stopping: bool = False) -> Trajectory:
    """Run the guarded integrator of ``module`` from ``x0`` with parameter vector ``params``.

    ``arrive_without_stopping``: end as ``converged`` as soon as the tractor is within
    ``target_radius``, moving or not (one leg of a route, see ``escape``).
    """
    shape = Shape(module.N_TRAILERS, module.N_ELLIPSES, module.N_LINES)
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    params = np.ascontiguousarray(params, dtype=np.float64)
    if x0.shape != (shape.state_size,):
        raise ValueError(f"state must have {shape.state_size} entries, got {x0.shape}")
    if params.shape != (module.PARAM_SIZE,):
        raise ValueError(f"parameter vector must have {module.PARAM_SIZE} entries, got {params.shape}")
    tab_a, tab_b = METHODS[options.method].arrays()
    record_dt = options.dt * options.record_every
    capacity = int(np.floor(options.t_final / record_dt)) + 3
    rec_t = np.empty(capacity)
    rec_x = np.empty((capacity, shape.state_size))
    rec_s = np.empty((capacity, 6))
    counters = np.zeros(8)
    # A zero-length run first, so numba's compile or cache load is not counted as run time.
    start = time.perf_counter()
    module.integrate(x0, params, tab_a, tab_b, options.dt, 0.0, options.dt_min, record_dt, options.l_rtol,
                     options.l_atol, 0.0, 0.0, 0.0, options.v_tol, options.w_tol, options.stall_time, 1,
                     rec_t, rec_x, rec_s, counters, 0.0)
    compile_time = time.perf_counter() - start
    start = time.perf_counter()
    module.integrate(x0, params, tab_a, tab_b, options.dt, options.t_final, options.dt_min, record_dt,
                     options.l_rtol, options.l_atol, float(target[0]), float(target[1]), float(target_radius),
                     options.v_tol, options.w_tol, options.stall_time, options.max_steps,
                     rec_t, rec_x, rec_s, counters, 1.0 if arrive_without_stopping else 0.0)
    wall = time.perf_counter() - start
    nrec = int(counters[2])
    outcome = OUTCOMES[int(counters[3])]
    failure = ""
    if outcome == "left-domain":
        index, kind = int(counters[4]), int(counters[6])
        where = layout.barrier_name(shape, index) if index >= 0 else "no single barrier"
        failure = f"{FAILURE_KINDS[kind]} at t={counters[5]:.6g} with dt below {options.dt_min:g}: {where}"
        if kind == 2:
            failure += f" (L rose by {counters[7]:.3e})"
    return Trajectory(shape, tuple(module.STATE), rec_t[:nrec].copy(), rec_x[:nrec].copy(),
                      rec_s[:nrec, 0].copy(), rec_s[:nrec, 1].copy(), rec_s[:nrec, 2].copy(),
                      rec_s[:nrec, 3].copy(), rec_s[:nrec, 4].copy(), rec_s[:nrec, 5].copy(),
                      outcome, int(counters[0]), int(counters[1]), float(counters[5]), failure, wall,
                      compile_time)
