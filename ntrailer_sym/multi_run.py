"""Runs with several trains: guarded integration, outcomes per train, independent verification.

Verification never looks at a barrier value: every body of every train against every obstacle and
the walls (``geometry.trajectory_clearance``), and every body of one train against every body of
another (``multi_geometry``), at every record, with a bound between records from the corner
movements of both trains.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from types import ModuleType

import numpy as np

from . import geometry, kernels, layout, multi_geometry
from .integrate import METHODS, OUTCOMES, IntegrationOptions, check_record_bytes, failure_text, run_growing
from .multi import MultiScenario, rectangles
from .variant import Variant


@dataclass(frozen=True)
class MultiTrajectory:
    t: np.ndarray
    x: np.ndarray  # (records, every train's state in order)
    lyapunov: np.ndarray
    lyapunov_dot: np.ndarray
    min_barrier: np.ndarray
    step: np.ndarray
    outcome: str
    steps_accepted: int
    steps_rejected: int
    t_end: float
    failure: str
    wall_time: float
    compile_time: float

    def part(self, scenario: MultiScenario, a: int) -> np.ndarray:
        off = scenario.state_offsets()
        return self.x[:, off[a]: off[a + 1]]

    def save(self, path) -> None:  # noqa: ANN001
        np.savez_compressed(path, t=self.t, x=self.x, lyapunov=self.lyapunov, lyapunov_dot=self.lyapunov_dot,
                            min_barrier=self.min_barrier, step=self.step, outcome=np.array(self.outcome),
                            failure=np.array(self.failure), counts=np.array([self.steps_accepted, self.steps_rejected]),
                            t_end=np.array(self.t_end))


def kernels_for(scenario: MultiScenario, *, quiet: bool = False) -> ModuleType:
    return kernels.load(Variant(tuple(scenario.shapes), scenario.q, scenario.m, scenario.mdt), quiet=quiet)


def barrier_name(scenario: MultiScenario, module: ModuleType, index: int) -> str:
    for a, train in enumerate(scenario.trains):
        lo, hi = module.BARRIER_OFFSETS[a], module.BARRIER_OFFSETS[a + 1]
        if lo <= index < hi:
            return f"{scenario.train_names[a]}: {layout.barrier_name(train.shape, index - lo)}"
    for (a, b), base in zip(module.PAIRS, module.PAIR_BARRIER_OFFSETS):
        nb = scenario.trains[b].shape.bodies
        size = scenario.trains[a].shape.bodies * nb
        if base <= index < base + size:
            i, j = divmod(index - base, nb)
            return (f"{scenario.train_names[a]} {layout.body_label(i)} vs {scenario.train_names[b]} "
                    f"{layout.body_label(j)}: rectangle distance")
    return "no single barrier"


def integrate(module: ModuleType, scenario: MultiScenario, options: IntegrationOptions | None = None
              ) -> MultiTrajectory:
    options = options or scenario.integration
    x0 = np.ascontiguousarray(scenario.initial_state())
    p = np.ascontiguousarray(scenario.params())
    if x0.shape != (module.STATE_SIZE,) or p.shape != (module.PARAM_SIZE,):
        raise ValueError("scenario does not match the module's trains")
    tab_a, tab_b = METHODS[options.method].arrays()
    record_dt = options.dt * options.record_every
    check_record_bytes(options, x0.size + 4)  # bounded memory: what the record buffer may grow to
    xoff = scenario.state_offsets()
    targets = np.array([t.target for t in scenario.trains], dtype=float)
    radii = np.array([t.target_radius for t in scenario.trains], dtype=float)
    common = (options.v_tol, options.w_tol, options.stall_time)
    start = time.perf_counter()  # a zero-length run first: numba's compile or cache load is not run time
    module.integrate(x0, p, tab_a, tab_b, options.dt, 0.0, options.dt_min, record_dt, options.l_rtol, options.l_atol,
                     xoff, targets, radii, *common, 1, np.empty(2), np.empty((2, x0.size)), np.empty((2, 4)),
                     np.zeros(16))
    compile_time = time.perf_counter() - start

    def loop(x, rec_t, rec_x, rec_s, counters):  # noqa: ANN001, ANN202
        module.integrate(x, p, tab_a, tab_b, options.dt, options.t_final, options.dt_min, record_dt, options.l_rtol,
                         options.l_atol, xoff, targets, radii, *common, options.max_steps, rec_t, rec_x, rec_s,
                         counters)

    rec_t, rec_x, rec_s, counters, wall = run_growing(loop, x0, 4, options.records_bound)
    failure = failure_text(counters, options, lambda index: barrier_name(scenario, module, index))
    return MultiTrajectory(rec_t, rec_x, rec_s[:, 0].copy(), rec_s[:, 1].copy(), rec_s[:, 2].copy(),
                           rec_s[:, 3].copy(), OUTCOMES[int(counters[3])], int(counters[0]), int(counters[1]),
                           float(counters[5]), failure, wall, compile_time)


def ldot_identity(scenario: MultiScenario, traj: MultiTrajectory) -> np.ndarray:
    total = np.zeros(len(traj.t))
    for a, train in enumerate(scenario.trains):
        xa = traj.part(scenario, a)
        total += -train.control.delta1 * xa[:, -2] ** 2 - train.control.delta2 * xa[:, -1] ** 2
    return total


def train_outcomes(scenario: MultiScenario, traj: MultiTrajectory) -> list[dict]:
    rows = []
    opts = scenario.integration
    for a, train in enumerate(scenario.trains):
        final = traj.part(scenario, a)[-1]
        dist = math.hypot(final[0] - train.target[0], final[1] - train.target[1])
        slow = abs(final[-2]) < opts.v_tol and abs(final[-1]) < opts.w_tol
        status = "arrived" if slow and dist <= train.target_radius else ("stopped" if slow else "moving")
        rows.append({"train": scenario.train_names[a], "n": train.robot.trailers, "status": status,
                     "final_distance": dist, "final_v": float(final[-2]), "final_omega": float(final[-1])})
    return rows


def summarize(scenario: MultiScenario, traj: MultiTrajectory) -> dict:
    ident = ldot_identity(scenario, traj)
    dev = np.abs(traj.lyapunov_dot - ident) / np.maximum(1.0, np.abs(ident))
    return {
        "scenario": scenario.name, "source": scenario.source, "trains": train_outcomes(scenario, traj),
        "shape": {"trains": list(scenario.shapes), "q": scenario.q, "m": scenario.m, "mdt": scenario.mdt},
        "outcome": traj.outcome, "failure": traj.failure, "time": traj.t_end,
        "time_to_converge": traj.t_end if traj.outcome == "converged" else None,
        "min_barrier": float(np.min(traj.min_barrier)), "L_start": float(traj.lyapunov[0]),
        "L_end": float(traj.lyapunov[-1]), "L_max_rise": float(np.max(np.diff(traj.lyapunov), initial=0.0)),
        "Ldot_max_rel_deviation": float(dev.max()), "steps_accepted": traj.steps_accepted,
        "steps_rejected": traj.steps_rejected, "records": int(len(traj.t)), "wall_time": traj.wall_time,
        "compile_time": traj.compile_time,
    }


def one_line(summary: dict) -> str:
    extra = f" ({summary['failure']})" if summary["failure"] else ""
    trains = ", ".join(f"{r['train']} {r['status']} ({r['final_distance']:.3g} from target)" for r in summary["trains"])
    return (f"{summary['scenario']}: {summary['outcome']}{extra} at t={summary['time']:.2f} s; {trains}; "
            f"smallest barrier {summary['min_barrier']:.3g}, steps {summary['steps_accepted']} accepted / "
            f"{summary['steps_rejected']} rejected, wall {summary['wall_time']:.2f} s")


@dataclass(frozen=True)
class MultiResult:
    scenario: MultiScenario
    trajectory: MultiTrajectory
    summary: dict


def run(scenario: MultiScenario, *, options: IntegrationOptions | None = None,
        module: ModuleType | None = None) -> MultiResult:
    module = module or kernels_for(scenario)
    traj = integrate(module, scenario, options)
    return MultiResult(scenario, traj, summarize(scenario, traj))


# ----------------------------------------------------------------------------- verification
def _corner_motion(corners: np.ndarray) -> np.ndarray:
    return np.linalg.norm(np.diff(corners, axis=0), axis=-1).reshape(corners.shape[0] - 1, -1).max(axis=1)


def verify(scenario: MultiScenario, traj: MultiTrajectory) -> dict:
    """Per train and for the run: obstacles, walls and other trains by independent geometry."""
    per_record = np.full(len(traj.t), np.inf)
    motion = np.zeros(max(len(traj.t) - 1, 0))
    rects = []
    worst = {"value": np.inf}
    for a, train in enumerate(scenario.trains):
        xa = traj.part(scenario, a)
        rb = train.robot
        g = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
        tc = geometry.trajectory_clearance(xa, g, train.ellipse_array(), train.line_array(), *train.workspace)
        if tc.minimum < worst["value"]:
            worst = {"value": float(tc.minimum), "t": float(traj.t[tc.record]),
                     "what": f"{scenario.train_names[a]} {layout.body_label(tc.body)} vs {tc.kind} {tc.index + 1}"}
        per_record = np.minimum(per_record, tc.per_record)
        corners = rectangles(train, xa)
        rects.append(corners)
        if len(traj.t) > 1:
            motion = np.maximum(motion, _corner_motion(corners))
    pair_min = np.inf
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            c = multi_geometry.rectangle_rectangle_clearance_many(rects[a][:, :, None], rects[b][:, None, :])
            flat = c.reshape(len(traj.t), -1)
            rec = flat.min(axis=1)
            per_record = np.minimum(per_record, rec)
            k = int(np.argmin(rec))
            if rec[k] < pair_min:
                pair_min = float(rec[k])
            if rec[k] < worst["value"]:
                i, j = divmod(int(np.argmin(flat[k])), rects[b].shape[1])
                worst = {"value": float(rec[k]), "t": float(traj.t[k]),
                         "what": f"{scenario.train_names[a]} {layout.body_label(i)} vs "
                                 f"{scenario.train_names[b]} {layout.body_label(j)}"}
    # between records both bodies of a pair (or a body and a static obstacle) move: twice the largest corner motion
    between = 0.5 * (per_record[:-1] + per_record[1:] - 2.0 * motion) if len(motion) else per_record.copy()
    opts = scenario.integration
    rises = np.diff(traj.lyapunov)
    allowed = opts.l_rtol * np.abs(traj.lyapunov[:-1]) + opts.l_atol
    ident = ldot_identity(scenario, traj)
    dev = np.abs(traj.lyapunov_dot - ident) / np.maximum(1.0, np.abs(ident))
    row = {
        "scenario": scenario.name, "outcome": traj.outcome, "failure": traj.failure,
        "trains": train_outcomes(scenario, traj), "converged": traj.outcome == "converged",
        "time_to_converge": traj.t_end if traj.outcome == "converged" else None,
        "records": int(len(traj.t)), "min_clearance": float(per_record.min()), "min_clearance_at": worst,
        "min_train_train_clearance": pair_min,
        "collision_free_at_records": bool(np.all(per_record > 0.0)),
        "min_clearance_between_records_bound": float(between.min()) if len(between) else float(per_record[0]),
        "collision_free_between_records": bool(np.all(between > 0.0)),
        "L_non_increasing": bool(np.all(rises <= allowed)), "Ldot_max_rel_deviation": float(dev.max()),
        "wall_time": traj.wall_time,
    }
    row["ok"] = bool(row["converged"] and row["collision_free_at_records"] and row["collision_free_between_records"]
                     and row["L_non_increasing"] and row["Ldot_max_rel_deviation"] < 1e-9)
    return row


def quick_options(scenario: MultiScenario) -> IntegrationOptions:
    return replace(scenario.integration, t_final=scenario.integration.dt)


# ----------------------------------------------------------------------------- bundled scenarios
def _row(row: dict) -> str:
    trains = ", ".join(f"{t['train']} {t['status']}" for t in row["trains"])
    return (f"| {row['scenario']} | {row['outcome']} ({trains}) | {row['time_to_converge'] or '-'} | "
            f"{row['min_clearance']:.3f} | {row['min_train_train_clearance']:.3f} | "
            f"{row['min_clearance_between_records_bound']:.3f} | {row['Ldot_max_rel_deviation']:.1e} | "
            f"{row['wall_time']:.2f} | {'ok' if row['ok'] else 'CHECK FAILED'} |")


def main(argv: list[str] | None = None) -> int:
    """``python -m ntrailer_sym.multi_run`` (``make trains``): run, verify and draw the bundled
    several-trains scenarios (scenarios/trains/*.toml); one table row each, exit 1 if a check fails."""
    from . import bundled, multi, multi_plots

    kind = bundled.BundledKind("multi_run", "trains", multi.load_multi, kernels_for, run,
                               lambda r: verify(r.scenario, r.trajectory), multi_plots, _row)
    return bundled.main(kind, main.__doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
