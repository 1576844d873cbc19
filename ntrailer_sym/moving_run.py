"""Runs with moving obstacles: guarded integration, summary, and independent verification.

``run`` is what ``runner.run`` hands a scenario with moving obstacles to. ``verify`` checks a
finished run without the barrier functions: the true clearance (``geometry``) of every body's
protective rectangle against every obstacle placed where it is at each record's time
(``moving.obstacles_at`` semantics, by numpy.interp) and against the walls, a bound between
records from the relative motion, and the L-dot identity of ``moving_model``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from types import ModuleType

import numpy as np

from . import geometry, kernels, layout, moving
from .integrate import METHODS, OUTCOMES, IntegrationOptions, Trajectory, check_record_bytes, failure_text, run_growing
from .layout import Shape
from .scenario import Scenario
from .variant import Variant


@dataclass(frozen=True)
class MovingTrajectory(Trajectory):
    """A Trajectory with dL/dt per record (the part of L-dot due to the obstacles' motion)."""

    lyapunov_t: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def save(self, path) -> None:  # noqa: ANN001
        np.savez_compressed(
            path, t=self.t, x=self.x, lyapunov=self.lyapunov, lyapunov_dot=self.lyapunov_dot,
            lyapunov_t=self.lyapunov_t, sigma1=self.sigma1, sigma2=self.sigma2, min_barrier=self.min_barrier,
            step=self.step, state_names=np.array(self.state_names),
            shape=np.array([self.shape.n, self.shape.q, self.shape.m]), outcome=np.array(self.outcome),
            failure=np.array(self.failure), counts=np.array([self.steps_accepted, self.steps_rejected]),
            t_end=np.array(self.t_end), moving=np.array(True),
        )


def kernels_for(scenario: Scenario, *, generate_missing: bool = True, quiet: bool = False) -> ModuleType:
    shape = scenario.shape
    return kernels.load(Variant.single(shape.n, shape.q, shape.m, scenario.mdt, timed=True),
                        generate_missing=generate_missing, quiet=quiet)


def motion_vector(scenario: Scenario) -> np.ndarray:
    motions = scenario.motions or (None,) * (scenario.shape.q + scenario.shape.m)
    return moving.motion_vector(motions, scenario.motion_control)


def integrate(module: ModuleType, x0: np.ndarray, params: np.ndarray, mo: np.ndarray, *,
              target: tuple[float, float], target_radius: float,
              options: IntegrationOptions | None = None) -> MovingTrajectory:
    """Run the moving module's guarded integrator (``templates.rk_loop(templates.MOVING_LOOP)``)."""
    options = options or IntegrationOptions()
    shape = Shape(module.N_TRAILERS, module.N_ELLIPSES, module.N_LINES)
    x0 = np.ascontiguousarray(x0, dtype=np.float64)
    params = np.ascontiguousarray(params, dtype=np.float64)
    mo = np.ascontiguousarray(mo, dtype=np.float64)
    if x0.shape != (shape.state_size,) or params.shape != (module.PARAM_SIZE,):
        raise ValueError("state or parameter vector does not match the module's shape")
    tab_a, tab_b = METHODS[options.method].arrays()
    record_dt = options.dt * options.record_every
    check_record_bytes(options, shape.state_size + 7)  # bounded memory: what the record buffer may grow to
    goal = (float(target[0]), float(target[1]), float(target_radius))
    start = time.perf_counter()  # a zero-length run first: numba's compile or cache load is not run time
    module.integrate(x0, params, mo, tab_a, tab_b, options.dt, 0.0, options.dt_min, record_dt, options.l_rtol,
                     options.l_atol, 0.0, 0.0, 0.0, options.v_tol, options.w_tol, options.stall_time, 1,
                     np.empty(2), np.empty((2, shape.state_size)), np.empty((2, 7)), np.zeros(16))
    compile_time = time.perf_counter() - start

    def loop(x, rec_t, rec_x, rec_s, counters):  # noqa: ANN001, ANN202
        module.integrate(x, params, mo, tab_a, tab_b, options.dt, options.t_final, options.dt_min, record_dt,
                         options.l_rtol, options.l_atol, *goal, options.v_tol, options.w_tol, options.stall_time,
                         options.max_steps, rec_t, rec_x, rec_s, counters)

    rec_t, rec_x, rec_s, counters, wall = run_growing(loop, x0, 7, options.records_bound)
    failure = failure_text(counters, options, lambda index: layout.barrier_name(shape, index))
    cols = [rec_s[:, c].copy() for c in range(7)]
    return MovingTrajectory(shape, tuple(module.STATE), rec_t, rec_x, cols[0], cols[1], cols[2], cols[3], cols[4],
                            cols[5], OUTCOMES[int(counters[3])], int(counters[0]), int(counters[1]),
                            float(counters[5]), failure, wall, compile_time, lyapunov_t=cols[6])


def ldot_identity(scenario: Scenario, x: np.ndarray, lt: np.ndarray) -> np.ndarray:
    """-delta1 v^2 - delta2 omega^2 + dL/dt - kappa max(dL/dt, 0)(v^2 + omega^2)/(v^2 + omega^2 + eps^2)."""
    d1, d2 = scenario.control.delta1, scenario.control.delta2
    kappa, eps = scenario.motion_control.kappa, scenario.motion_control.eps
    v, w = x[:, -2], x[:, -1]
    speed2 = v**2 + w**2
    return -d1 * v**2 - d2 * w**2 + lt - kappa * np.maximum(lt, 0.0) * speed2 / (speed2 + eps**2)


def ldot_deviation(scenario: Scenario, traj: MovingTrajectory) -> np.ndarray:
    target = ldot_identity(scenario, traj.x, traj.lyapunov_t)
    scale = np.maximum.reduce([np.ones_like(target), np.abs(target), np.abs(traj.lyapunov_t)])
    return np.abs(traj.lyapunov_dot - target) / scale


def run(scenario: Scenario, *, options: IntegrationOptions | None = None, module: ModuleType | None = None):  # noqa: ANN201
    from . import runner

    if module is None or not getattr(module, "MOVING", False):
        module = kernels_for(scenario)
    options = options or scenario.integration
    traj = integrate(module, scenario.initial_state(), scenario.params(), motion_vector(scenario),
                     target=scenario.target, target_radius=scenario.target_radius, options=options)
    return runner.RunResult(scenario, traj, summarize(scenario, traj))


def summarize(scenario: Scenario, traj: MovingTrajectory) -> dict:
    from . import runner

    summary = runner.summarize(scenario, traj)
    summary["moving"] = True
    summary["Ldot_max_rel_deviation"] = float(np.max(ldot_deviation(scenario, traj)))
    summary["dLdt_max"] = float(np.max(traj.lyapunov_t))
    summary["compensation"] = {"kappa": scenario.motion_control.kappa, "eps": scenario.motion_control.eps}
    return summary


# ----------------------------------------------------------------------------- verification
def _robot(scenario: Scenario) -> geometry.RobotGeometry:
    rb = scenario.robot
    return geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)


@dataclass(frozen=True)
class MovingClearance:
    """Per-record minimum clearance with the obstacles at each record's time."""

    per_record: np.ndarray
    minimum: float
    record: int
    body: int
    kind: str
    index: int


def trajectory_clearance(scenario: Scenario, t: np.ndarray, X: np.ndarray, chunk: int = 1024) -> MovingClearance:
    """True clearance (geometry.py) of every body rectangle at every record (t_k, x_k)
    against every ellipse and segment where it is at t_k, and against the walls.

    A moving obstacle is placed by translating the rectangles by minus its displacement
    (an exact rigid change of frame), so geometry's own routines run unchanged.
    """
    g = _robot(scenario)
    ell, seg = scenario.ellipse_array(), scenario.line_array()
    q = ell.shape[0]
    motions = scenario.motions or (None,) * (q + seg.shape[0])
    eta1, eta2 = scenario.workspace
    per_record = np.empty(len(t))
    worst = (np.inf, 0, 0, geometry.KIND_WORKSPACE, 0)
    for start in range(0, len(t), chunk):
        tt, xx = t[start: start + chunk], X[start: start + chunk]
        corners = geometry.body_rectangles(xx, g.lengths, g.half_length, g.half_width)       # (T, nb, 4, 2)
        cols, labels = [], []
        for k, mo in enumerate(motions):
            d = moving.displacement(mo, tt)[:, None, None, :]
            if k < q:
                cols.append(geometry.rectangle_ellipse_clearance_many(corners - d, ell[k, :2], ell[k, 2:]))
                labels.append((geometry.KIND_ELLIPSE, k))
            else:
                s = seg[k - q]
                cols.append(geometry.rectangle_segment_clearance_many(corners - d, s[:2], s[2:]))
                labels.append((geometry.KIND_LINE, k - q))
        wall = np.minimum(eta1 - np.abs(corners[..., 0]), eta2 - np.abs(corners[..., 1]))    # (T, nb, 4)
        for j in range(4):
            cols.append(wall[..., j])
            labels.append((geometry.KIND_WORKSPACE, j))
        table = np.stack(cols, axis=-1)                                                    # (T, nb, K)
        flat = table.reshape(table.shape[0], -1)
        per_record[start: start + len(tt)] = flat.min(axis=1)
        r, cell = np.unravel_index(int(np.argmin(flat)), flat.shape)
        if flat[r, cell] < worst[0] or np.isnan(flat[r, cell]):
            body, col = divmod(int(cell), table.shape[-1])
            worst = (float(flat[r, cell]), start + int(r), body, *labels[col])
    minimum, record, body, kind, index = worst
    return MovingClearance(per_record, minimum, record, body, kind, int(index))


def relative_motion(scenario: Scenario, traj: Trajectory) -> np.ndarray:
    """Per interval between records: the largest corner movement of any body plus the largest
    distance any obstacle can travel in it (its top speed times the interval)."""
    from .reproduce import record_motion

    corner = record_motion(scenario, traj)
    speeds = [mo.max_speed for mo in scenario.motions if mo is not None]
    return corner + (max(speeds) if speeds else 0.0) * np.diff(traj.t)


def verify(scenario: Scenario, traj: MovingTrajectory, summary: dict | None = None) -> dict:
    """Convergence, collision-freedom with the obstacles at each record's time, L-dot identity."""
    summary = summary or summarize(scenario, traj)
    tc = trajectory_clearance(scenario, traj.t, traj.x)
    c = tc.per_record
    motion = relative_motion(scenario, traj)
    between = 0.5 * (c[:-1] + c[1:] - motion) if len(motion) else c.copy()
    dev = ldot_deviation(scenario, traj)
    where = tc.kind if tc.kind == geometry.KIND_WORKSPACE else f"{tc.kind} {tc.index + 1}"
    result = {
        "scenario": scenario.name,
        "outcome": traj.outcome,
        "failure": traj.failure,
        "converged": traj.outcome == "converged",
        "time_to_converge": traj.t_end if traj.outcome == "converged" else None,
        "final_distance": summary["final_distance"],
        "records": int(len(traj.t)),
        "record_interval_max": float(np.max(np.diff(traj.t))) if len(traj.t) > 1 else 0.0,
        "min_clearance": float(tc.minimum),
        "min_clearance_at": {"t": float(traj.t[tc.record]), "record": int(tc.record),
                             "body": layout.body_label(tc.body), "against": where},
        "collision_free_at_records": bool(np.all(c > 0.0)),
        "max_relative_motion_between_records": float(motion.max()) if len(motion) else 0.0,
        "min_clearance_between_records_bound": float(between.min()) if len(between) else float(c[0]),
        "collision_free_between_records": bool(np.all(between > 0.0)),
        "L_start": float(traj.lyapunov[0]),
        "L_end": float(traj.lyapunov[-1]),
        "L_max": float(np.max(traj.lyapunov)),
        "dLdt_max": float(np.max(traj.lyapunov_t)),
        "Ldot_max_rel_deviation": float(dev.max()),
        "wall_time": traj.wall_time,
    }
    result["ok"] = bool(result["converged"] and result["collision_free_at_records"]
                        and result["collision_free_between_records"] and result["Ldot_max_rel_deviation"] < 1e-9)
    return result


# ----------------------------------------------------------------------------- bundled scenarios
def _row(row: dict) -> str:
    return (f"| {row['scenario']} | {row['outcome']} | {row['time_to_converge'] or '-'} | "
            f"{row['min_clearance']:.3f} (t = {row['min_clearance_at']['t']:.1f} s) | "
            f"{row['min_clearance_between_records_bound']:.3f} | {row['Ldot_max_rel_deviation']:.1e} | "
            f"{row['wall_time']:.2f} | {'ok' if row['ok'] else 'CHECK FAILED'} |")


def main(argv: list[str] | None = None) -> int:
    """``python -m ntrailer_sym.moving_run`` (``make moving``): run, verify and draw the bundled
    moving-obstacle scenarios; prints one table row per scenario, exit 1 if a check fails."""
    from . import bundled, moving_plots
    from .scenario import load

    kind = bundled.BundledKind("moving_run", "moving", load, kernels_for, run,
                               lambda r: verify(r.scenario, r.trajectory, r.summary), moving_plots, _row)
    return bundled.main(kind, main.__doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
