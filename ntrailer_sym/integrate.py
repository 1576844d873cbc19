"""Guarded fixed-step Runge-Kutta integration of the closed loop.

The method is data (a Butcher tableau); the loop itself is compiled into every generated
module (``codegen/loop.py``, ``rk_loop``) so that it and the kernels share numba's cache.

Why guarded: the closed loop is stiff near barriers (with Table 1 parameters the sigma1
denominator reaches ~1e5 near v_max), and unguarded RK4 left the admissible domain at
dt = 0.01, 0.002 and 0.0005.  Exact solutions never leave it (L is non-increasing), so a
step that leaves it, or raises L beyond round-off, is a numerical error: it is rejected
and retried with dt halved, down to ``dt_min``; reaching that floor ends the run as
``left-domain`` and names the barrier.

State coordinates (``IntegrationOptions.coordinates``): with "accurate" (default) the integrator's
state is the tractor's offset from the target and u, r where v = v_max tanh u, omega = omega_max
tanh r (``AccurateFrame``), so F and S1 = v_max^2 / (2 cosh^2 u) keep full relative precision near
the target and as |v| -> v_max (in v itself S1 cannot be resolved below ~1e-15 v_max^2); "direct"
integrates x = (x0, y0, theta, v, omega) as the paper writes it. Everything returned (records,
Trajectory) is in the original variables either way.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import ModuleType

import numpy as np

from . import layout, llvmopt, typecache
from .trajectory import Event, Trajectory
from .variant import Variant

__all__ = ["AccurateFrame", "ButcherTableau", "Event", "IntegrationOptions", "OptionError", "Trajectory",
           "checked_inputs", "compile_seconds_unreported", "first_call", "integrate", "loop_trajectory",
           "module_variant", "one_train_inputs", "uses_accurate"]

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


class OptionError(ValueError):
    """An integration option out of its documented range: ``field`` and one-line ``reason``."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


# Documented bounds (README, "Bad input"): what a run may ask for, checked before any work.
MAX_T_FINAL = 1e7  # s
MAX_NOMINAL_STEPS = 10**9  # t_final / dt
MAX_STEPS = 10**9  # max_steps (accepted + rejected)
MAX_RECORDS = 5 * 10**6  # t_final / (dt * record_every): bounds the memory a run can use
MIN_DT_MIN = 1e-12  # s; also dt_min >= t_final * 1e-14 so that t + dt_min > t until t_final
MAX_TOLERANCE = 1e6  # v_tol, w_tol, l_rtol, l_atol


def _short(value: int) -> str:
    text = str(value)
    return text if len(text) <= 24 else f"{text[:6]}... ({len(text)} digits)"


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
    coordinates: str = "accurate"  # the integrator's state: "accurate" (AccurateFrame) or "direct" (x itself)

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in METHODS:
            raise OptionError("method", f"must be one of {', '.join(sorted(METHODS))}")
        if not isinstance(self.coordinates, str) or self.coordinates not in layout.STATE_COORDINATES:
            raise OptionError("coordinates", f"must be one of {', '.join(layout.STATE_COORDINATES)}")
        for name in ("dt", "t_final", "dt_min", "v_tol", "w_tol", "stall_time", "l_rtol", "l_atol"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise OptionError(name, f"must be a finite number, got {value!r}")
            if name in ("l_rtol", "l_atol"):
                if not value >= 0:
                    raise OptionError(name, f"must be non-negative, got {value:g}")
            elif not value > 0:
                raise OptionError(name, f"must be positive, got {value:g}")
        for name in ("record_every", "max_steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                shown = _short(value) if isinstance(value, int) else repr(value)[:40]
                raise OptionError(name, f"must be an integer >= 1, got {shown}")
        for name in ("v_tol", "w_tol", "l_rtol", "l_atol"):
            if getattr(self, name) > MAX_TOLERANCE:
                raise OptionError(name, f"must be at most {MAX_TOLERANCE:g}")
        if self.t_final > MAX_T_FINAL:
            raise OptionError("t_final", f"must be at most {MAX_T_FINAL:g} s, got {self.t_final:g}")
        if self.stall_time > MAX_T_FINAL:
            raise OptionError("stall_time", f"must be at most {MAX_T_FINAL:g} s, got {self.stall_time:g}")
        if self.dt > self.t_final:
            raise OptionError("dt", f"must not exceed t_final = {self.t_final:g}, got {self.dt:g}")
        if self.dt_min > self.dt:
            raise OptionError("dt_min", f"must not exceed dt = {self.dt:g}, got {self.dt_min:g}")
        floor = max(MIN_DT_MIN, self.t_final * 1e-14)
        if self.dt_min < floor:
            raise OptionError("dt_min", f"must be at least {floor:g} s (max(1e-12, t_final * 1e-14), so that "
                                        f"time still advances), got {self.dt_min:g}")
        if self.t_final / self.dt > MAX_NOMINAL_STEPS:
            raise OptionError("dt", f"t_final / dt = {self.t_final / self.dt:.3g} nominal steps, more than the "
                                    f"supported {MAX_NOMINAL_STEPS:.0e}: raise dt or lower t_final")
        if self.max_steps > MAX_STEPS:
            raise OptionError("max_steps", f"must be at most {MAX_STEPS:.0e}, got {_short(self.max_steps)}")
        if self.record_every > MAX_STEPS:
            raise OptionError("record_every", f"must be at most {MAX_STEPS:.0e}, got {_short(self.record_every)}")
        if self.records_bound > MAX_RECORDS:
            raise OptionError("record_every", f"t_final / (dt * record_every) + 3 = {self.records_bound:,} records, "
                                              f"more than the supported {MAX_RECORDS:,}: raise record_every")

    @property
    def records_bound(self) -> int:
        """Most records a run can write (the initial state, one per record interval, the end)."""
        return int(self.t_final / (self.dt * self.record_every)) + 3


@dataclass(frozen=True)
class AccurateFrame:
    """The integrator's state for ``coordinates = "accurate"``, and the maps to and from it.

    z = (x0 - tau1, y0 - tau2, theta0..thetan, u, r) with v = v_max tanh u, omega = omega_max tanh r
    (tau, v_max, omega_max from the parameter vector). Near the target F = (ex^2 + ey^2) / 2 keeps
    its relative precision (x0 near 50 carries ~1e-14 absolute error, so F computed from it near
    1e-12 is off by ~1%), and S1 = v_max^2 / (2 cosh^2 u) keeps its relative precision as |v| -> v_max.
    """

    origin: tuple[float, float]
    bounds: tuple[float, float]

    @classmethod
    def of(cls, module: ModuleType, params: np.ndarray) -> AccurateFrame:
        tau, lim = module.TARGET_OFFSET, module.LIMITS_OFFSET
        return cls((float(params[tau]), float(params[tau + 1])), (float(params[lim]), float(params[lim + 1])))

    def to_internal(self, x: np.ndarray) -> np.ndarray:
        """State(s) x (x0, y0, ..., v, omega) -> z; |v| >= v_max gives inf or nan (S1 <= 0: refused)."""
        z = np.array(x, dtype=np.float64)
        z[..., 0] -= self.origin[0]
        z[..., 1] -= self.origin[1]
        with np.errstate(divide="ignore", invalid="ignore"):
            z[..., -2] = np.arctanh(z[..., -2] / self.bounds[0])
            z[..., -1] = np.arctanh(z[..., -1] / self.bounds[1])
        return z

    def to_original(self, z: np.ndarray) -> np.ndarray:
        """Inverse of ``to_internal``. v within an ulp of v_max shows as v_max (z is still inside)."""
        x = np.array(z, dtype=np.float64)
        x[..., 0] += self.origin[0]
        x[..., 1] += self.origin[1]
        x[..., -2] = self.bounds[0] * np.tanh(x[..., -2])
        x[..., -1] = self.bounds[1] * np.tanh(x[..., -1])
        return x

    def speed_tolerance(self, tol: float, which: int) -> float:
        """|v| < tol  <=>  |u| < atanh(tol / v_max) (tanh is increasing); always if tol >= v_max."""
        bound = self.bounds[which]
        return math.atanh(tol / bound) if tol < bound else math.inf


FIRST_CHUNK_RECORDS = 1 << 16  # rows of the first record chunk (Scenario 1 needs 40,003)
MAX_CHUNK_RECORDS = 1 << 20
BUFFER_FULL = 4  # loop status: the record chunk is full, resume


MAX_RECORD_BYTES = 512 * 2**20  # what the record buffer of a moving / several-train run may grow to


def record_bytes(options: IntegrationOptions, values_per_record: int) -> int:
    """Bytes the growing record buffer reaches if the run writes every record it can."""
    return options.records_bound * (values_per_record + 1) * 8


def check_record_bytes(options: IntegrationOptions, variant: Variant) -> None:
    """OptionError (record_every) if a run's records could exceed MAX_RECORD_BYTES (moving-obstacle and
    several-train runs, whose records are wider: every train's state, dL/dt; a one-train static run is
    bounded by MAX_RECORDS alone)."""
    if not (variant.timed or variant.several):
        return
    values_per_record = variant.state_size + len(variant.record_columns)
    need = record_bytes(options, values_per_record)
    if need > MAX_RECORD_BYTES:
        raise OptionError("record_every", f"{options.records_bound:,} records of {values_per_record} values could "
                                          f"take {need / 2**20:,.0f} MiB (moving-obstacle and several-train runs "
                                          f"keep at most {MAX_RECORD_BYTES // 2**20} MiB of records): "
                                          "raise record_every or lower t_final")


def _record_buffers(rows: int, nx: int, columns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return np.empty(rows), np.empty((rows, nx)), np.empty((rows, columns))


LoopCall = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]


def run_growing(loop: LoopCall, x0: np.ndarray, columns: int, records_bound: int, carry: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Run a generated loop (``codegen.loop.rk_loop``) with a record buffer that grows with the run.

    ``loop(x, rec_t, rec_x, rec_s, counters)`` calls the module's ``integrate`` from state x. The
    buffer is not sized for t_final up front: the loop stops with status 4 when a chunk is full and
    is resumed from the recorded state (in the integrator's own coordinates), bit-identical to an
    uninterrupted run. ``carry``: the counters to start with (a run resumed at a later time,
    ``start_carry``). Returns the records, the counters and the wall time of the loop itself.
    """
    capacity = min(records_bound, FIRST_CHUNK_RECORDS)
    chunks: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    counters = np.zeros(16) if carry is None else carry.copy()
    x = x0
    wall = 0.0
    while True:
        rec_t, rec_x, rec_s = _record_buffers(capacity, x0.shape[0], columns)
        start = time.perf_counter()
        loop(x, rec_t, rec_x, rec_s, counters)
        wall += time.perf_counter() - start
        filled = int(counters[2])
        chunks.append((rec_t[:filled], rec_x[:filled], rec_s[:filled]))
        if int(counters[3]) != BUFFER_FULL:
            break
        x = rec_x[filled - 1].copy()  # the loop stopped right after recording this state
        counters[8] = 1.0  # resume with the carry (t, h, next record, slow-since) in counters[9:13]
        capacity = min(2 * capacity, MAX_CHUNK_RECORDS)
    if len(chunks) == 1:
        rec_t, rec_x, rec_s = (a.copy() for a in chunks[0])
    else:
        rec_t, rec_x, rec_s = (np.concatenate([c[i] for c in chunks]) for i in range(3))
    return rec_t, rec_x, rec_s, counters, wall


def start_carry(start_time: float, dt: float, record_dt: float) -> np.ndarray:
    """The counters of a run that starts at time ``start_time`` (the loop's resume carry, see
    ``codegen.loop.rk_loop``: t, the step dt, the next record time, not slow), with no steps yet."""
    carry = np.zeros(16)
    carry[8], carry[9], carry[10], carry[11], carry[12] = 1.0, start_time, dt, start_time + record_dt, -1.0
    return carry


def failure_text(counters: np.ndarray, options: IntegrationOptions, barrier: Callable[[int], str]) -> str:
    """Why a run left the domain ("" otherwise); ``barrier(index)`` names a barrier."""
    if OUTCOMES[int(counters[3])] != "left-domain":
        return ""
    index, kind = int(counters[4]), int(counters[6])
    where = barrier(index) if index >= 0 else "no single barrier"
    text = f"{FAILURE_KINDS[kind]} at t={counters[5]:.6g} with dt below {options.dt_min:g}: {where}"
    return text + (f" (L rose by {counters[7]:.3e})" if kind == 2 else "")




def module_variant(module: ModuleType) -> Variant:
    """The Variant a generated module was made for (its VARIANT, else its shape constants)."""
    given = getattr(module, "VARIANT", None)
    if isinstance(given, Variant):
        return given
    timed = bool(getattr(module, "TIMED", getattr(module, "MOVING", False)))
    trains = tuple(module.TRAINS) if hasattr(module, "TRAINS") else (module.N_TRAILERS,)
    return Variant(tuple(int(n) for n in trains), int(module.N_ELLIPSES), int(module.N_LINES),
                   str(getattr(module, "MDT", "exact")), timed)


def barrier_label(module: ModuleType, variant: Variant, index: int, train_names: tuple[str, ...] = ()) -> str:
    """The name of barrier ``index`` of the module's barrier list (per train, then train pairs)."""
    if not variant.several:
        return layout.barrier_name(variant.shapes[0], index)
    names = train_names or tuple(f"train {a + 1}" for a in range(len(variant.trains)))
    offsets = module.BARRIER_OFFSETS
    for a, shape in enumerate(variant.shapes):
        if offsets[a] <= index < offsets[a + 1]:
            return f"{names[a]}: {layout.barrier_name(shape, index - offsets[a])}"
    for (a, b), base in zip(module.PAIRS, module.PAIR_BARRIER_OFFSETS):
        nb = variant.shapes[b].bodies
        if base <= index < base + variant.shapes[a].bodies * nb:
            i, j = divmod(index - base, nb)
            return f"{names[a]} {layout.body_label(i)} vs {names[b]} {layout.body_label(j)}: rectangle distance"
    return "no single barrier"


# ----------------------------------------------------------------------------- compile / cache load
_WARM: set[tuple[str, str]] = set()  # (module, entry point) already called in this process
_UNREPORTED: dict[str, float] = {}  # module -> compile/load seconds no run summary has reported yet


def _cached_on_disk(entry: object) -> bool | None:
    """Does numba's cache hold machine code for ``entry`` (its index file exists)? None: cannot tell."""
    try:
        return bool(os.path.exists(entry._cache._cache_file._index_path))  # type: ignore[attr-defined]
    except AttributeError:
        return None


ENTRY_TEXT = {"integrate": "the guarded RK4 loop", "integrate_accurate": "the guarded RK4 loop",
              "integrate_batch": "the lockstep batch loop", "integrate_batch_accurate": "the lockstep batch loop"}


def _compile_notice(variant: Variant, entry_name: str) -> str:
    kind = ", ".join(filter(None, ("several trains" if variant.several else "",
                                   "moving obstacles" if variant.timed else "")))
    trains = "-".join(str(n) for n in variant.trains)
    what = ENTRY_TEXT.get(entry_name, entry_name)
    return (f"compiling kernels for n={trains} q={variant.q} m={variant.m} {variant.mdt}{f' ({kind})' if kind else ''}"
            f": {what} (first use of this shape on this machine: up to a minute, once; numba caches the result)")


def first_call(module: ModuleType, entry_name: str, variant: Variant, call: Callable[[], None]) -> float:
    """Run ``call`` (a zero-length run) the first time this process uses ``entry_name`` of ``module``:
    numba compiles it (one line on stderr says so) or loads its cached machine code. Returns the
    seconds it took (0 if already warm) and keeps them for the next run summary."""
    key = (module.__name__, entry_name)
    if key in _WARM:
        return 0.0
    if _cached_on_disk(getattr(module, entry_name)) is False:
        print(_compile_notice(variant, entry_name), file=sys.stderr, flush=True)
    start = time.perf_counter()
    with typecache.memoised(), llvmopt.level(2):
        call()
    seconds = time.perf_counter() - start
    _WARM.add(key)
    _UNREPORTED[module.__name__] = _UNREPORTED.get(module.__name__, 0.0) + seconds
    return seconds


def compile_seconds_unreported(module: ModuleType) -> float:
    """Compile/load seconds of ``module`` paid in this process since the last call (then 0)."""
    return _UNREPORTED.pop(module.__name__, 0.0)


# ----------------------------------------------------------------------------- the run
def checked_inputs(module: ModuleType, variant: Variant, x0: np.ndarray, params: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """``x0`` and ``params`` as contiguous float arrays of the module's sizes; ValueError otherwise."""
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    params = np.ascontiguousarray(params, dtype=np.float64)
    if x0.shape != (variant.state_size,):
        raise ValueError(f"state must have {variant.state_size} entries, got {x0.shape}")
    if params.shape != (module.PARAM_SIZE,):
        raise ValueError(f"parameter vector must have {module.PARAM_SIZE} entries, got {params.shape}")
    return x0, params


def uses_accurate(variant: Variant, options: IntegrationOptions) -> bool:
    """Does a run with ``options`` integrate in the accurate coordinates of this module?"""
    return options.coordinates == "accurate" and "accurate" in variant.coordinates


def one_train_inputs(module: ModuleType, variant: Variant, x0: np.ndarray, params: np.ndarray, target: object,
                     target_radius: object, options: IntegrationOptions
                     ) -> tuple[np.ndarray, tuple[float, float, float], float, float, AccurateFrame | None]:
    """What a one-train loop takes in its own coordinates: (state, (target x, y, radius), v_tol,
    w_tol, the accurate frame or None), shared by ``integrate`` and ``batch.integrate_batch``."""
    goal = (float(target[0]), float(target[1]), float(target_radius))  # type: ignore[index, arg-type]
    v_tol, w_tol = options.v_tol, options.w_tol
    if not uses_accurate(variant, options):
        return x0, goal, v_tol, w_tol, None
    frame = AccurateFrame.of(module, params)
    return (frame.to_internal(x0), (goal[0] - frame.origin[0], goal[1] - frame.origin[1], goal[2]),
            frame.speed_tolerance(v_tol, 0), frame.speed_tolerance(w_tol, 1), frame)


def integrate(module: ModuleType, x0: np.ndarray, params: np.ndarray, *, target, target_radius,  # noqa: ANN001
              options: IntegrationOptions = IntegrationOptions(), motion: np.ndarray | None = None,
              arrive_without_stopping: bool = False, train_names: tuple[str, ...] = (),
              start_time: float = 0.0) -> Trajectory:
    """Run the guarded integrator of ``module`` from ``x0`` with parameter vector ``params``.

    One train: ``target`` is (x, y) and ``target_radius`` a number; several trains: one of each per
    train. ``motion``: the obstacles' motion vector, for a module with moving obstacles.
    ``arrive_without_stopping``: end as ``converged`` as soon as the tractor is within
    ``target_radius``, moving or not (one leg of a route, see ``escape``; one-train static only).
    ``start_time``: the obstacles' clock at ``x0``, for a module with moving obstacles (a leg
    that starts where an earlier one ended: the kernels see the obstacles at c + u (start_time
    + tau)); the run lasts ``options.t_final`` from there and its records, t and t_end, count
    tau from 0 as any run's do.
    """
    variant = module_variant(module)
    x0, params = checked_inputs(module, variant, x0, params)
    if variant.timed and motion is None:
        raise ValueError("a module with moving obstacles needs the motion vector")
    start_time = float(start_time)
    if start_time != 0.0 and not (variant.timed and math.isfinite(start_time) and start_time > 0.0):
        raise ValueError(f"start_time {start_time!r}: a finite positive start time is for a module with moving "
                         "obstacles (the others do not depend on time)")
    if arrive_without_stopping and (variant.timed or variant.several):
        raise ValueError("arrive_without_stopping is for one-train runs among static obstacles")
    check_record_bytes(options, variant)
    tab_a, tab_b = METHODS[options.method].arrays()
    entry, v_tol, w_tol = "integrate", options.v_tol, options.w_tol
    frame = None
    if variant.several:
        goals: tuple = (np.array([list(map(float, t)) for t in target], dtype=np.float64).reshape(-1, 2),
                        np.array([float(r) for r in target_radius], dtype=np.float64))
        if goals[0].shape[0] != len(variant.trains) or goals[1].shape[0] != len(variant.trains):
            raise ValueError(f"one target and one radius per train ({len(variant.trains)}) are needed")
        goals = (np.array([0, *np.cumsum([s.state_size for s in variant.shapes])], dtype=np.int64), *goals)
    else:
        x0, goals, v_tol, w_tol, frame = one_train_inputs(module, variant, x0, params, target, target_radius, options)
        entry = "integrate_accurate" if frame is not None else entry
    run = getattr(module, entry)
    data = (params, np.ascontiguousarray(motion, dtype=np.float64)) if variant.timed else (params,)
    tail = (1.0 if arrive_without_stopping else 0.0,) if not (variant.timed or variant.several) else ()
    record_dt = options.dt * options.record_every
    columns = len(variant.record_columns)

    def zero_length() -> None:
        run(x0, *data, tab_a, tab_b, options.dt, 0.0, options.dt_min, record_dt, options.l_rtol, options.l_atol,
            *(goals if variant.several else (0.0, 0.0, 0.0)), v_tol, w_tol, options.stall_time, 1,
            *_record_buffers(2, variant.state_size, columns), np.zeros(16), *tail)

    compile_time = first_call(module, entry, variant, zero_length)

    def loop(x, rec_t, rec_x, rec_s, counters):  # noqa: ANN001, ANN202
        run(x, *data, tab_a, tab_b, options.dt, start_time + options.t_final, options.dt_min, record_dt,
            options.l_rtol, options.l_atol, *goals, v_tol, w_tol, options.stall_time, options.max_steps, rec_t, rec_x,
            rec_s, counters, *tail)

    carry = start_carry(start_time, options.dt, record_dt) if start_time else None
    rec_t, rec_x, rec_s, counters, wall = run_growing(loop, x0, columns, options.records_bound, carry)
    if start_time:  # a resumed loop records from its first step: the start's record first, times from x0
        if counters[5] == 0.0:  # refused at its start: the loop wrote no time
            counters[5] = start_time
        first = list(module.evaluate(x0, start_time, *data))
        first[variant.record_columns.index("h")] = options.dt
        rec_t = np.concatenate([[0.0], rec_t - start_time])
        rec_x = np.concatenate([x0[None], rec_x])
        rec_s = np.concatenate([np.array(first, dtype=np.float64)[None], rec_s])
    return loop_trajectory(module, variant, rec_t, rec_x, rec_s, counters, options, frame, wall, compile_time,
                           lambda index: barrier_label(module, variant, index, train_names), start_time)


def loop_trajectory(module: ModuleType, variant: Variant, rec_t: np.ndarray, rec_x: np.ndarray, rec_s: np.ndarray,
                    counters: np.ndarray, options: IntegrationOptions, frame: AccurateFrame | None, wall: float,
                    compile_time: float, barrier: Callable[[int], str], start_time: float = 0.0) -> Trajectory:
    """The Trajectory of a generated loop's records and counters (one run's, or one lane's of a batch);
    its clock starts at x0, ``start_time`` on the loop's (the failure text keeps the loop's)."""
    if frame is not None:
        rec_x = frame.to_original(rec_x)  # records are shown in the original variables
    failure = failure_text(counters, options, barrier)
    names = tuple(getattr(module, "STATE", ())) or tuple(
        f"{name}[{a}]" for a, s in enumerate(variant.shapes) for name in layout.state_names(s.n))
    return Trajectory.from_records(variant, names, rec_t, rec_x, rec_s, outcome=OUTCOMES[int(counters[3])],
                                   steps_accepted=int(counters[0]), steps_rejected=int(counters[1]),
                                   t_end=float(counters[5]) - start_time, failure=failure, wall_time=wall,
                                   compile_time=compile_time)
