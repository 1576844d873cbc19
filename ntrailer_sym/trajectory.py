"""A recorded run of any scene: states, the per-record columns its kernel module writes, the outcome.

The record columns are those of the module's Variant (``Variant.record_columns``): a one-train
scene records L, L-dot, sigma1, sigma2, the smallest barrier and the step used; several trains
have no per-train sigma columns; a scene with moving obstacles adds dL/dt. Every column has one
attribute and one npz key here, so a one-train static run is saved under the same keys as
always (lyapunov, lyapunov_dot, sigma1, ...) and ``Trajectory.load`` reads files written before
the variant was saved with them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .layout import Shape
from .variant import Variant

#: record column (``Variant.record_columns``) -> Trajectory attribute and npz key
COLUMN_FIELDS = {"L": "lyapunov", "ldot": "lyapunov_dot", "s1": "sigma1", "s2": "sigma2", "minb": "min_barrier",
                 "h": "step", "lt": "lyapunov_t"}


@dataclass(frozen=True)
class Event:
    """A sub-target switch of the escape strategy: from record ``record`` on (the same
    time and state as the record before it), the controller steers to ``target``."""

    t: float
    record: int
    target: tuple[float, float]
    kind: str  # "reached" (within the switch radius), "replanned" (after a stall), "through" (a fresh
    # plan after a carry-through leg) or "search" (a leg a rescue search chose: stage rollouts or tree)
    weight: float = 1.0  # the leg's obstacle weights (xi, xi*, varsigma, varsigma*) over the scenario's


Route = tuple[float, tuple[float, float], tuple[tuple[float, float], ...]]


@dataclass(frozen=True)
class Trajectory:
    """Recorded run. ``x`` rows hold every train's state in order (``state_names``); a record column
    the variant does not have (sigma1/sigma2 with several trains, lyapunov_t without moving
    obstacles) is None."""

    variant: Variant
    state_names: tuple[str, ...]
    t: np.ndarray
    x: np.ndarray
    lyapunov: np.ndarray
    lyapunov_dot: np.ndarray
    sigma1: np.ndarray | None
    sigma2: np.ndarray | None
    min_barrier: np.ndarray
    step: np.ndarray
    outcome: str
    steps_accepted: int
    steps_rejected: int
    t_end: float
    failure: str = ""  # for left-domain: which barrier and why
    wall_time: float = 0.0  # the integration itself
    compile_time: float = 0.0  # numba compile or cache load paid by this call (0 once warm)
    events: tuple[Event, ...] = ()  # escape: sub-target switches (each starts a new leg)
    first_target: tuple[float, float] | None = None  # escape: the first leg's sub-target
    first_weight: float = 1.0  # escape: the first leg's obstacle weights over the scenario's (Event.weight)
    routes: tuple[Route, ...] = ()  # escape: every plan as (time, from, corners), the last corner the target
    lyapunov_t: np.ndarray | None = None  # moving obstacles: dL/dt, the part of L-dot due to their motion

    @classmethod
    def from_records(cls, variant: Variant, state_names: tuple[str, ...], rec_t: np.ndarray, rec_x: np.ndarray,
                     rec_s: np.ndarray, **rest: object) -> Trajectory:
        """The columns of ``rec_s`` named by ``variant.record_columns``, each into its attribute."""
        names = variant.record_columns
        if rec_s.shape[1:] != (len(names),):
            raise ValueError(f"{variant} records {len(names)} columns ({', '.join(names)}), got {rec_s.shape}")
        cols = {COLUMN_FIELDS[name]: rec_s[:, j].copy() for j, name in enumerate(names)}
        for name in COLUMN_FIELDS.values():
            cols.setdefault(name, None)
        return cls(variant, tuple(state_names), rec_t, rec_x, **cols, **rest)

    @property
    def shape(self) -> Shape:
        """The one train's shape (n, q, m); a run of several trains has one per train (``variant.shapes``)."""
        if self.variant.several:
            raise AttributeError("a trajectory of several trains has one shape per train: use variant.shapes")
        return self.variant.shapes[0]

    def state_offsets(self) -> np.ndarray:
        sizes = [s.state_size for s in self.variant.shapes]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def train_states(self, a: int) -> np.ndarray:
        """(records, n_a + 5) states of train ``a``."""
        off = self.state_offsets()
        return self.x[:, off[a]: off[a + 1]]

    def leg_starts(self) -> np.ndarray:
        """Record index where each leg starts (0 and every event's record)."""
        return np.array([0, *(e.record for e in self.events)], dtype=int)

    @classmethod
    def join(cls, pieces: list[Trajectory], **fields: object) -> Trajectory:
        """The pieces' records one after the other (escape legs); ``fields`` set the rest (outcome, ...)."""
        first = pieces[0]
        cat = {name: None if getattr(first, name) is None else np.concatenate([getattr(p, name) for p in pieces])
               for name in ("t", "x", *COLUMN_FIELDS.values())}
        timing = {"wall_time": sum(p.wall_time for p in pieces), "compile_time": sum(p.compile_time for p in pieces)}
        return replace(first, **cat, **timing, **fields)

    def save(self, path) -> None:  # noqa: ANN001
        """The compressed npz ``ntrailer run`` writes as trajectory.npz: one key per array field
        (t, x, lyapunov, lyapunov_dot, ...), the variant, outcome and counts, the events and routes."""
        v = self.variant
        columns = {name: getattr(self, name) for name in COLUMN_FIELDS.values() if getattr(self, name) is not None}
        np.savez_compressed(
            path, t=self.t, x=self.x, **columns,
            state_names=np.array(self.state_names), shape=np.array([v.trains[0], v.q, v.m]),
            trains=np.array(v.trains, dtype=int), mdt=np.array(v.mdt), timed=np.array(v.timed),
            outcome=np.array(self.outcome), failure=np.array(self.failure),
            counts=np.array([self.steps_accepted, self.steps_rejected]), t_end=np.array(self.t_end),
            event_t=np.array([e.t for e in self.events], dtype=float),
            event_record=np.array([e.record for e in self.events], dtype=int),
            event_target=np.array([e.target for e in self.events], dtype=float).reshape(-1, 2),
            event_kind=np.array([e.kind for e in self.events], dtype=str),
            event_weight=np.array([e.weight for e in self.events], dtype=float),
            first_weight=np.array(self.first_weight),
            first_target=np.array(self.first_target if self.first_target else (), dtype=float),
            route_t=np.array([r[0] for r in self.routes], dtype=float),
            route_points=np.array([p for r in self.routes for p in (r[1], *r[2])], dtype=float).reshape(-1, 2),
            route_sizes=np.array([1 + len(r[2]) for r in self.routes], dtype=int),
        )

    @classmethod
    def load(cls, path) -> Trajectory:  # noqa: ANN001
        """A saved run; files from before the variant was saved are one-train runs (``shape`` = n, q, m)."""
        with np.load(path, allow_pickle=False) as z:
            n, q, m = (int(v) for v in z["shape"])
            trains = tuple(int(k) for k in z["trains"]) if "trains" in z.files else (n,)
            mdt = str(z["mdt"]) if "mdt" in z.files else "exact"
            timed = bool(z["timed"]) if "timed" in z.files else "lyapunov_t" in z.files
            variant = Variant(trains, q, m, mdt, timed)
            events: tuple[Event, ...] = ()
            first, routes, first_weight = None, (), 1.0
            if "event_t" in z.files:
                weights = z["event_weight"] if "event_weight" in z.files else np.ones(len(z["event_t"]))
                events = tuple(Event(float(t), int(r), (float(xy[0]), float(xy[1])), str(k), float(w))
                               for t, r, xy, k, w in zip(z["event_t"], z["event_record"], z["event_target"],
                                                         z["event_kind"], weights))
                first_weight = float(z["first_weight"]) if "first_weight" in z.files else 1.0
                first = tuple(float(v) for v in z["first_target"]) or None
                ends = np.cumsum(z["route_sizes"])
                pts = [tuple(map(float, p)) for p in z["route_points"]]
                routes = tuple((float(t), pts[e - k], tuple(pts[e - k + 1: e]))
                               for t, k, e in zip(z["route_t"], z["route_sizes"], ends))
            columns = {name: (z[name] if name in z.files else None) for name in COLUMN_FIELDS.values()}
            return cls(variant, tuple(str(s) for s in z["state_names"]), z["t"], z["x"], **columns,
                       outcome=str(z["outcome"]), steps_accepted=int(z["counts"][0]),
                       steps_rejected=int(z["counts"][1]), t_end=float(z["t_end"]), failure=str(z["failure"]),
                       events=events, first_target=first, first_weight=first_weight, routes=routes)
