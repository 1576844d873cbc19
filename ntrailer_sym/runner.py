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

from . import kernels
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
    if scenario.is_moving:
        from . import moving_run
        return moving_run.run(scenario, options=options, module=module)
    module = module or kernels_for(scenario)
    options = options or scenario.integration
    traj = integrate(module, scenario.initial_state(), scenario.params(), target=scenario.target,
                     target_radius=scenario.target_radius, options=options)
    return RunResult(scenario, traj, summarize(scenario, traj))


def summarize(scenario: Scenario, traj: Trajectory) -> dict:
    final = traj.x[-1]
    dist = math.hypot(final[0] - scenario.target[0], final[1] - scenario.target[1])
    xy = traj.x[:, :2]
    path = float(np.sum(np.hypot(*np.diff(xy, axis=0).T))) if len(xy) > 1 else 0.0
    d1, d2 = scenario.control.delta1, scenario.control.delta2
    ldot_target = -d1 * traj.x[:, -2] ** 2 - d2 * traj.x[:, -1] ** 2
    scale = np.maximum(1.0, np.abs(ldot_target))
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
        "L_max_rise": float(np.max(np.diff(traj.lyapunov), initial=0.0)),
        "Ldot_max_rel_deviation": float(np.max(np.abs(traj.lyapunov_dot - ldot_target) / scale)),
        "path_length": path,
        "steps_accepted": traj.steps_accepted,
        "steps_rejected": traj.steps_rejected,
        "records": int(len(traj.t)),
        "wall_time": traj.wall_time,
        "compile_time": traj.compile_time,
    }


def one_line(summary: dict) -> str:
    extra = f" ({summary['failure']})" if summary["failure"] else ""
    return (f"{summary['scenario']}: {summary['outcome']}{extra} at t={summary['time']:.2f} s, "
            f"distance to target {summary['final_distance']:.3g}, smallest barrier {summary['min_barrier']:.3g}, "
            f"steps {summary['steps_accepted']} accepted / {summary['steps_rejected']} rejected, "
            f"wall {summary['wall_time']:.2f} s"
            + (f" (+{summary['compile_time']:.1f} s numba compile/load)" if summary["compile_time"] > 0.05 else ""))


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
