"""One scenario run: scenario -> kernels -> guarded integration -> summary.

Shared by ``ntrailer run``, the sweeps and the scenario reproductions.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np

from . import kernels, metrics, steering
from .check import ldot_deviation
from .integrate import IntegrationOptions, Trajectory, integrate
from .scenario import Scenario


@dataclass(frozen=True)
class RunResult:
    scenario: Scenario
    trajectory: Trajectory
    summary: dict


def kernels_for(scenario: Scenario, *, generate_missing: bool = True, quiet: bool = False) -> ModuleType:
    if scenario.is_moving:  # time-dependent kernels (moving_codegen)
        from . import moving_run
        return moving_run.kernels_for(scenario, generate_missing=generate_missing, quiet=quiet)
    shape = scenario.shape
    return kernels.load(shape.n, shape.q, shape.m, scenario.mdt, generate_missing=generate_missing, quiet=quiet)


def run(scenario: Scenario, *, options: IntegrationOptions | None = None,
        module: ModuleType | None = None) -> RunResult:
    """One run: with ``scenario.escape.enabled`` (the default) the escape strategy of
    ``escape`` (route, legs, replans), else the paper's pure LbCS, one integration.
    Moving obstacles go to ``moving_run`` (LbCS with the moving-obstacle controllers; the
    escape strategy plans on a static map, so it is not used there)."""
    if scenario.is_moving:
        from . import moving_run
        return moving_run.run(scenario, options=options, module=module)
    module = module or kernels_for(scenario)
    options = options or scenario.integration
    if scenario.escape.enabled:
        from . import escape
        traj, report = escape.run(scenario, module, options)
        return RunResult(scenario, traj, summarize(scenario, traj, report.as_dict()))
    traj = integrate(module, scenario.initial_state(), scenario.params(), target=scenario.target,
                     target_radius=scenario.target_radius, options=options)
    return RunResult(scenario, traj, summarize(scenario, traj))


def leg_rises(traj: Trajectory) -> np.ndarray:
    """Rise of L between consecutive records of the same leg (a switch changes L's target)."""
    rises = np.diff(traj.lyapunov)
    boundary = traj.leg_starts()[1:] - 1
    rises[boundary[(boundary >= 0) & (boundary < len(rises))]] = -np.inf
    return rises


def summarize(scenario: Scenario, traj: Trajectory, escape: dict | None = None) -> dict:
    final = traj.x[-1]
    dist = math.hypot(final[0] - scenario.target[0], final[1] - scenario.target[1])
    xy = traj.x[:, :2]
    path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    d1, d2 = scenario.control.delta1, scenario.control.delta2
    ldot_target = -d1 * traj.x[:, -2] ** 2 - d2 * traj.x[:, -1] ** 2
    steer = steering.steering_report(traj.t, traj.x[:, -2], traj.x[:, -1], scenario.robot.tractor_length,
                                     scenario.limits.phi_max)
    return {
        "scenario": scenario.name,
        "source": scenario.source,
        "shape": {"n": traj.shape.n, "q": traj.shape.q, "m": traj.shape.m, "mdt": scenario.mdt},
        "outcome": traj.outcome,
        "failure": traj.failure,
        "time": traj.t_end,
        "time_to_converge": traj.t_end if traj.outcome == "converged" else None,
        "final_distance": dist,
        "final_v": float(final[-2]),
        "final_omega": float(final[-1]),
        "min_barrier": float(np.min(traj.min_barrier)),
        "L_start": float(traj.lyapunov[0]),
        "L_end": float(traj.lyapunov[-1]),
        "L_max_rise": float(np.max(leg_rises(traj), initial=0.0)),  # within legs
        # |L-dot - target| / max(|target|, 1), the measure `ntrailer check` uses (check.ldot_deviation)
        "Ldot_max_rel_deviation": float(np.max(ldot_deviation(traj.lyapunov_dot, ldot_target))),
        "path_length": path,
        **steer,
        "steps_accepted": traj.steps_accepted,
        "steps_rejected": traj.steps_rejected,
        "records": int(len(traj.t)),
        "wall_time": traj.wall_time,
        "compile_time": traj.compile_time,
        "strategy": "escape" if escape is not None else "pure LbCS",
        "escape": escape,
        "events": [{"t": e.t, "record": e.record, "target": list(e.target), "kind": e.kind, "weight": e.weight}
                   for e in traj.events],
        **metrics.run_metrics(scenario, traj, planning_time=(escape or {}).get("planning_time", 0.0),
                              simulation_time=traj.wall_time),  # the planners' numbers (docs/maps.md)
    }


def _steering_text(summary: dict) -> str:
    largest = summary.get("max_implied_steering_deg")
    if largest is None:
        return ""
    text = f", implied steering up to {largest:.1f} deg"
    if summary["time_beyond_phi_max"] > 0:
        text += f" (beyond phi_max {summary['phi_max_deg']:g} deg for {summary['time_beyond_phi_max']:.2f} s)"
    return text


def one_line(summary: dict) -> str:
    extra = f" ({summary['failure']})" if summary["failure"] else ""
    esc = summary.get("escape")
    tail = ""  # after the figures, so that the line still starts "<name>: <outcome>[ (why)] at t="
    if esc and summary["outcome"] != "no-route":
        from .escape import DIRECT_NOTE
        direct = " (the paper's direct run)" if esc.get("note") == DIRECT_NOTE else ""
        tail = (f" [escape: {esc['legs']} leg{'s' if esc['legs'] != 1 else ''}{direct}, {esc['replans']} replans, "
                f"route planned in {1e3 * esc['planning_time']:.0f} ms"
                + (f", searches {esc['time']['search']:.1f} s" if (esc.get("time") or {}).get("search") else "")
                + "]")
    return (f"{summary['scenario']}: {summary['outcome']}{extra} at t={summary['time']:.2f} s, "
            f"distance to target {summary['final_distance']:.3g}, smallest barrier {summary['min_barrier']:.3g}"
            + _steering_text(summary) +
            f", steps {summary['steps_accepted']} accepted / {summary['steps_rejected']} rejected, "
            f"wall {summary['wall_time']:.2f} s"
            + (f" (+{summary['compile_time']:.1f} s numba compile/load)" if summary["compile_time"] > 0.05 else "")
            + tail)


def write_outputs(result: RunResult, out_dir: Path) -> tuple[Path, Path]:
    """trajectory.npz and summary.json in ``out_dir``, written whole or not at all."""
    out_dir.mkdir(parents=True, exist_ok=True)
    npz, js = out_dir / "trajectory.npz", out_dir / "summary.json"
    tmp_npz = out_dir / "trajectory.tmp.npz"
    result.trajectory.save(tmp_npz)
    tmp_npz.replace(npz)
    tmp_js = out_dir / "summary.json.tmp"
    tmp_js.write_text(json.dumps(result.summary, indent=2) + "\n")
    tmp_js.replace(js)
    return npz, js
