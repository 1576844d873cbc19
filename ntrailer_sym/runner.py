"""One run of any scene: scenario -> kernels -> guarded integration (or the escape strategy) -> summary.

Shared by ``ntrailer run``, the bundled runs, the sweeps and the scenario reproductions. Every
scene runs the escape strategy when its ``[escape]`` table enables it (``escape.run``: the
direct run first, then the stages that apply to the scene, docs/escape.md), else the paper's
pure LbCS.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from . import kernels, metrics, steering, verify
from .batch import PreparedRun
from .integrate import IntegrationOptions, Trajectory, compile_seconds_unreported, integrate, module_variant


@dataclass(frozen=True)
class TrainOutcome:
    """Where one train ended and how it got there."""

    name: str
    trailers: int
    status: str  # arrived (within its radius, stopped), stopped (elsewhere) or moving
    final_distance: float
    final_v: float
    final_omega: float
    path_length: float
    steering: dict  # steering.steering_report of its tractor

    def as_dict(self) -> dict:
        return {"train": self.name, "n": self.trailers, "status": self.status,
                "final_distance": self.final_distance, "final_v": self.final_v, "final_omega": self.final_omega,
                "path_length": self.path_length, **self.steering}


@dataclass(frozen=True)
class Summary(Mapping):
    """What summary.json says about a run (``as_dict``); read as a mapping, it is that dict."""

    scenario: str
    source: str
    variant: Any  # variant.Variant
    outcome: str
    failure: str
    time: float
    trains: tuple[TrainOutcome, ...]
    min_barrier: float
    L_start: float
    L_end: float
    L_max_rise: float
    Ldot_max_rel_deviation: float
    steps_accepted: int
    steps_rejected: int
    records: int
    wall_time: float  # the integration (all legs)
    compile_time: float  # numba compile or cache load of the kernels, paid in this process for this run
    total_time: float  # the whole run: compile/load, integration, planning and searches
    strategy: str  # "escape" or "pure LbCS"
    escape: dict | None  # escape.EscapeReport.as_dict (None: pure LbCS)
    events: tuple = ()
    motion: dict | None = None  # moving obstacles: largest dL/dt and the compensation (kappa, eps)
    extra: dict = field(default_factory=dict)

    @property
    def time_to_converge(self) -> float | None:
        return self.time if self.outcome == "converged" else None

    def as_dict(self) -> dict:
        v = self.variant
        lead = self.trains[0]
        if v.several:
            shape: dict = {"trains": list(v.trains), "q": v.q, "m": v.m, "mdt": v.mdt}
        else:
            shape = {"n": v.trains[0], "q": v.q, "m": v.m, "mdt": v.mdt}
        out = {
            "scenario": self.scenario, "source": self.source, "shape": shape,
            "outcome": self.outcome, "failure": self.failure, "time": self.time,
            "time_to_converge": self.time_to_converge,
        }
        if not v.several:  # one train: its outcome at the top level, as always
            out.update({"final_distance": lead.final_distance, "final_v": lead.final_v,
                        "final_omega": lead.final_omega})
        out.update({"min_barrier": self.min_barrier, "L_start": self.L_start, "L_end": self.L_end,
                    "L_max_rise": self.L_max_rise, "Ldot_max_rel_deviation": self.Ldot_max_rel_deviation})
        if not v.several:
            out.update({"path_length": lead.path_length, **lead.steering})
        else:
            out["trains"] = [t.as_dict() for t in self.trains]
        out.update({"steps_accepted": self.steps_accepted, "steps_rejected": self.steps_rejected,
                    "records": self.records, "wall_time": self.wall_time, "compile_time": self.compile_time,
                    "total_time": self.total_time, "strategy": self.strategy, "escape": self.escape,
                    "events": [{"t": e.t, "record": e.record, "target": list(e.target), "kind": e.kind,
                                "weight": e.weight} for e in self.events]})
        if self.motion is not None:
            out.update({"moving": True, **self.motion})
        out.update(self.extra)
        return out

    def __getitem__(self, key: str) -> Any:
        return self.as_dict()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.as_dict())

    def __len__(self) -> int:
        return len(self.as_dict())


@dataclass(frozen=True)
class RunResult:
    scenario: Any  # the scene that ran
    trajectory: Trajectory
    summary: Summary


class UnsupportedScene(ValueError):
    """No kernel module of this version serves the scene's variant."""


def kernels_for(scenario: Any, *, generate_missing: bool = True, quiet: bool = False) -> ModuleType:
    """The kernel module of the scene's variant (generated on demand)."""
    module = kernels.load(scenario.variant, generate_missing=generate_missing, quiet=quiet)
    if module_variant(module) != scenario.variant:
        raise UnsupportedScene(f"ellipses: no kernels for {scenario.variant} in this version (several trains among "
                               "moving obstacles need the joint timed kernels)")
    return module


def train_names(scenario: Any) -> tuple[str, ...]:
    return tuple(str(getattr(t, "name", "") or f"train {k + 1}") for k, t in enumerate(scenario.trains))


def run(scenario: Any, *, options: IntegrationOptions | None = None,
        module: ModuleType | None = None, prepared: PreparedRun | None = None) -> RunResult:
    """One run: the escape strategy (``escape.run``) for any scene whose ``[escape]`` enables it
    (its direct run first: where that arrives it is pure LbCS's run), else the paper's pure LbCS,
    one integration of the joint controller.  ``prepared``: the direct run, integrated ahead in a
    lockstep batch (``batch``); used where the run's first integration has exactly its inputs."""
    started = time.perf_counter()
    module = module or kernels_for(scenario)
    options = options or scenario.integration
    wanted = scenario.escape.enabled
    report: dict | None = None
    if wanted:
        from . import escape
        traj, esc = escape.run(scenario, module, options, prepared=prepared)
        report = esc.as_dict()
    else:
        trains = [scenario.train_scenario(k) for k in range(len(scenario.trains))]
        several = scenario.variant.several
        x0, params = scenario.initial_state(), scenario.params()
        target = [t.target for t in trains] if several else trains[0].target
        radius = [t.target_radius for t in trains] if several else trains[0].target_radius
        if prepared is not None and not several and prepared.matches(x0, params, target, radius, options):
            traj = prepared.trajectory
        else:
            traj = integrate(module, x0, params, target=target, target_radius=radius, options=options,
                             motion=scenario.motion_vector() if scenario.variant.timed else None,
                             train_names=train_names(scenario))
    compile_time = compile_seconds_unreported(module)
    known = prepared.known_clearances(traj, scenario.params()) if prepared is not None else None
    return RunResult(scenario, traj, summarize(scenario, traj, report, compile_time=compile_time,
                                               total_time=time.perf_counter() - started, module=module,
                                               clearances=known))


def leg_rises(traj: Trajectory) -> np.ndarray:
    """Rise of L between consecutive records of the same leg (a switch changes L's target)."""
    rises = np.diff(traj.lyapunov)
    boundary = traj.leg_starts()[1:] - 1
    rises[boundary[(boundary >= 0) & (boundary < len(rises))]] = -np.inf
    return rises


def train_outcomes(scenario: Any, traj: Trajectory) -> tuple[TrainOutcome, ...]:
    opts = scenario.integration
    names = train_names(scenario)
    out = []
    for a in range(len(scenario.trains)):
        train = scenario.train_scenario(a)
        xa = traj.train_states(a)
        final = xa[-1]
        dist = math.hypot(final[0] - train.target[0], final[1] - train.target[1])
        slow = abs(final[-2]) < opts.v_tol and abs(final[-1]) < opts.w_tol
        status = "arrived" if slow and dist <= train.target_radius else ("stopped" if slow else "moving")
        path = float(np.sum(np.hypot(*np.diff(xa[:, :2], axis=0).T))) if len(xa) > 1 else 0.0
        steer = steering.steering_report(traj.t, xa[:, -2], xa[:, -1], train.robot.tractor_length,
                                         train.limits.phi_max)
        out.append(TrainOutcome(names[a], train.robot.trailers, status, dist, float(final[-2]), float(final[-1]),
                                path, steer))
    return tuple(out)


def summarize(scenario: Any, traj: Trajectory, escape: dict | None = None, *, compile_time: float | None = None,
              total_time: float | None = None, module: ModuleType | None = None,
              clearances: tuple[float, float] | None = None) -> Summary:
    """The run's Summary; ``clearances``: its (smallest, mean) clearance, computed already (a lockstep batch's)."""
    motion = None
    if traj.variant.timed:
        mc = scenario.motion_control
        motion = {"dLdt_max": float(np.max(traj.lyapunov_t)), "compensation": {"kappa": mc.kappa, "eps": mc.eps}}
    used = escape is not None
    extra = {}
    if not traj.variant.several:  # the numbers planners are compared on (docs/maps.md)
        extra = metrics.run_metrics(scenario, traj, planning_time=(escape or {}).get("planning_time", 0.0),
                                    simulation_time=traj.wall_time, clearances=clearances)
    return Summary(
        scenario=scenario.name, source=scenario.source, variant=traj.variant, outcome=traj.outcome,
        failure=traj.failure, time=traj.t_end, trains=train_outcomes(scenario, traj),
        min_barrier=float(np.min(traj.min_barrier)), L_start=float(traj.lyapunov[0]),
        L_end=float(traj.lyapunov[-1]), L_max_rise=float(np.max(leg_rises(traj), initial=0.0)),
        Ldot_max_rel_deviation=float(np.max(verify.ldot_deviation(scenario, traj, module))),
        steps_accepted=traj.steps_accepted, steps_rejected=traj.steps_rejected, records=int(len(traj.t)),
        wall_time=traj.wall_time, compile_time=traj.compile_time if compile_time is None else compile_time,
        total_time=traj.wall_time if total_time is None else total_time,
        strategy="escape" if used else "pure LbCS", escape=escape, events=traj.events, motion=motion, extra=extra)


def _steering_text(summary: dict) -> str:
    largest = summary.get("max_implied_steering_deg")
    if largest is None:
        return ""
    text = f", implied steering up to {largest:.1f} deg"
    if summary["time_beyond_phi_max"] > 0:
        text += f" (beyond phi_max {summary['phi_max_deg']:g} deg for {summary['time_beyond_phi_max']:.2f} s)"
    return text


def one_line(summary: Summary | dict) -> str:
    """``<name>: <outcome>[ (why)] at t=...``: the run in one line (what ``ntrailer run`` prints)."""
    s = summary.as_dict() if isinstance(summary, Summary) else summary
    extra = f" ({s['failure']})" if s["failure"] else ""
    esc = s.get("escape")
    tail = ""  # after the figures, so that the line still starts "<name>: <outcome>[ (why)] at t="
    if esc and s["outcome"] != "no-route":
        from .escape import DIRECT_NOTE
        direct = " (the paper's direct run)" if esc.get("note") == DIRECT_NOTE else ""
        tail = (f" [escape: {esc['legs']} leg{'s' if esc['legs'] != 1 else ''}{direct}, {esc['replans']} replans, "
                f"route planned in {1e3 * esc['planning_time']:.0f} ms"
                + (f", searches {esc['time']['search']:.1f} s" if (esc.get("time") or {}).get("search") else "")
                + "]")
    if "trains" in s:
        where = "; " + ", ".join(f"{r['train']} {r['status']} ({r['final_distance']:.3g} from target)"
                                 for r in s["trains"]) + ";"
    else:
        where = f", distance to target {s['final_distance']:.3g},"
    compile_text = f" (+{s['compile_time']:.0f} s compile)" if s["compile_time"] > 1.0 else ""
    return (f"{s['scenario']}: {s['outcome']}{extra} at t={s['time']:.2f} s{where} "
            f"smallest barrier {s['min_barrier']:.3g}" + _steering_text(s) +
            f", steps {s['steps_accepted']} accepted / {s['steps_rejected']} rejected, "
            f"wall {s['wall_time']:.2f} s{compile_text}" + tail)


def write_outputs(result: RunResult, out_dir: Path) -> tuple[Path, Path]:
    """trajectory.npz and summary.json in ``out_dir``, written whole or not at all."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    npz, js = out_dir / "trajectory.npz", out_dir / "summary.json"
    tmp_npz = out_dir / "trajectory.tmp.npz"
    result.trajectory.save(tmp_npz)
    tmp_npz.replace(npz)
    tmp_js = out_dir / "summary.json.tmp"
    tmp_js.write_text(json.dumps(result.summary.as_dict(), indent=2) + "\n")
    tmp_js.replace(js)
    return npz, js
