"""What the escape strategy did, for summary.json (``escape``): the routes, the legs, the
stages used and not used (with the reason), and where the run's seconds went."""

from __future__ import annotations

from dataclasses import dataclass

from .drive import Point2, Stall

DIRECT_NOTE = "the paper's direct run reached the target: no route leg was needed"  # summary.json escape.note


@dataclass(frozen=True)
class StageRecord:
    """One stage of one run: whether it ran, why not, its wall seconds."""

    name: str
    used: bool
    reason: str  # why it was not used ("" if it was)
    seconds: float

    def as_dict(self) -> dict:
        return {"name": self.name, "used": self.used, "reason": self.reason, "seconds": self.seconds}


@dataclass(frozen=True)
class TimeSpent:
    """Where the wall seconds of one escape run went: ``integration`` and ``planning`` of the
    direct and route-legs stages (every leg they drove, a direct run that was not kept
    included; the kept run's own integration is the summary's ``wall_time``), ``search`` the
    rescue stages' whole time (their simulations and plans, kept or discarded), and
    ``compile_load`` the kernels' compile or cache load as the integrations measured it (0 once
    warm; the loader's own time before the run is the runtime's to add). ``total`` - the others
    is bookkeeping (joining the legs' records)."""

    integration: float
    planning: float
    search: float
    compile_load: float
    total: float  # the whole of ``escape.run``, from the first plan to the joined trajectory

    def as_dict(self) -> dict:
        return {"integration": self.integration, "planning": self.planning, "search": self.search,
                "compile_load": self.compile_load, "total": self.total}


@dataclass(frozen=True)
class EscapeReport:
    """What the strategy did, for summary.json."""

    route: tuple[Point2, ...]  # the first plan's corners (last: the target)
    routes: tuple[tuple[float, Point2, tuple[Point2, ...]], ...]  # every plan: (time, from, corners)
    margin: float | None  # margin of the first plan (None: no plan was possible)
    planning_time: float  # wall seconds in route.feasibility and route.plan, all replans
    first_planning_time: float  # wall seconds of route.feasibility and the first plan (before the first step)
    legs: int
    replans: int
    no_route: str = ""  # the reason, for outcome no-route
    note: str = ""
    stalls: tuple[Stall, ...] = ()  # every leg that ended stalled, where and against what
    search: dict | None = None  # the rescue searches' reports, if one ran
    stages: tuple[StageRecord, ...] = ()  # every stage in order: used or not, and why not
    time: TimeSpent | None = None

    def as_dict(self) -> dict:
        return {"route": [list(p) for p in self.route],
                "routes": [{"t": t, "from": list(a), "corners": [list(p) for p in c]} for t, a, c in self.routes],
                "margin": self.margin, "planning_time": self.planning_time,
                "first_planning_time": self.first_planning_time,
                "legs": self.legs, "replans": self.replans, "no_route": self.no_route, "note": self.note,
                "stalls": [st.as_dict() for st in self.stalls], "search": self.search,
                "stages": [s.as_dict() for s in self.stages],
                "not_used": {s.name: s.reason for s in self.stages if not s.used},
                "time": self.time.as_dict() if self.time else None}
