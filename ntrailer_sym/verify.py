"""Independent verification of a finished run of any scene, without the barrier functions.

* convergence: outcome ``converged``; for a one-train scene with a parking bay (two lines whose
  ``note`` starts with "parking bay") also that the tractor's rectangle lies between the bay lines;
* collision-freedom at every record: the true clearance (``geometry``) of every body's protective
  rectangle of every train against every ellipse and segment placed where it is at the record's
  time (``scenario.motion.displacement``, numpy.interp), against the walls, and against every body of every
  other train (rectangle-rectangle distance);
* between records: if no rectangle corner moves more than d_k between records k and k+1 (for a
  rigid motion a corner is the worst point) and no obstacle more than its top speed times the
  interval, the clearance in between is at least (c_k + c_{k+1} - relative motion) / 2, where the
  relative motion is d_k plus the obstacle's travel (obstacles) or 2 d_k (two trains);
* Lyapunov facts: among static obstacles L never rises between records beyond the integrator's
  round-off tolerance (within each escape leg); L-dot equals its derived expression at every record
  (``ldot_identity``; relative to max(1, |expression|, |dL/dt|)).
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry, layout
from .clearance import trajectory_clearance as pruned_clearance
from .scenario.motion import displacement
from .trajectory import Trajectory

BAY_NOTE = "parking bay"
CHUNK = 1024  # records per block of the clearance tables (bounded memory)


def robot_geometry(train: Any) -> geometry.RobotGeometry:
    rb = train.robot
    return geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)


def body_rectangles(train: Any, x: np.ndarray) -> np.ndarray:
    """(..., n+1, 4, 2) corners of every body's protective rectangle of ``train`` at states x."""
    g = robot_geometry(train)
    return geometry.body_rectangles(np.asarray(x, dtype=float), g.lengths, g.half_length, g.half_width)


def _names(scenario: Any) -> tuple[str, ...]:
    return tuple(str(getattr(t, "name", "") or f"train {k + 1}") for k, t in enumerate(scenario.trains))


def _motions(scenario: Any) -> tuple:
    ell, seg = scenario.ellipse_array(), scenario.line_array()
    return tuple(scenario.motions) or (None,) * (ell.shape[0] + seg.shape[0])


# ----------------------------------------------------------------------------- L-dot identity
OBSTACLE_WEIGHTS = ("xi", "xi_star", "varsigma", "varsigma_star")  # the weights of the ellipse and segment terms


def train_time_derivatives(scenario: Any, traj: Trajectory, module: Any = None) -> np.ndarray:
    """(trains, records) dL_a/dt of each train a among moving obstacles (several trains: the records
    hold only their sum). The inter-train terms do not depend on t, so dL_a/dt is the module's dL/dt
    with every other train's obstacle weights set to 0; the rows sum to the recorded dL/dt."""
    if len(scenario.trains) == 1:
        return traj.lyapunov_t[None, :]
    if module is None:
        from . import kernels
        module = kernels.load(traj.variant, quiet=True)
    p, mo = scenario.params(), scenario.motion_vector()
    offsets = scenario.param_offsets()
    out = np.empty((len(scenario.trains), len(traj.t)))
    for a in range(len(scenario.trains)):
        pa = p.copy()
        for b, shape in enumerate(traj.variant.shapes):
            if b == a:
                continue
            for name in OBSTACLE_WEIGHTS:
                f = layout.field(shape, name)
                pa[offsets[b] + f.offset: offsets[b] + f.offset + f.size] = 0.0
        out[a] = [module.lyapunov_t(x, float(t), pa, mo) for t, x in zip(traj.t, traj.x)]
    return out


def ldot_identity(scenario: Any, traj: Trajectory, module: Any = None) -> np.ndarray:
    """The sum over trains of -delta1 v^2 - delta2 omega^2, with moving obstacles plus dL_a/dt minus
    the compensation kappa max(dL_a/dt, 0) s_a / (s_a + eps^2), s_a = v_a^2 + omega_a^2
    (docs/moving_obstacles.md, docs/trains.md)."""
    total = np.zeros(len(traj.t))
    lt = train_time_derivatives(scenario, traj, module) if traj.lyapunov_t is not None else None
    mc = scenario.motion_control
    for a in range(len(scenario.trains)):
        c = scenario.train_scenario(a).control
        xa = traj.train_states(a)
        v, w = xa[:, -2], xa[:, -1]
        total += -c.delta1 * v ** 2 - c.delta2 * w ** 2
        if lt is not None:
            s = v ** 2 + w ** 2
            total += lt[a] - mc.kappa * np.maximum(lt[a], 0.0) * s / (s + mc.eps ** 2)
    return total


def ldot_deviation(scenario: Any, traj: Trajectory, module: Any = None) -> np.ndarray:
    """|L-dot - ldot_identity| / max(1, |identity|, |dL/dt|) per record."""
    target = ldot_identity(scenario, traj, module)
    scale = np.maximum(1.0, np.abs(target))
    if traj.lyapunov_t is not None:
        scale = np.maximum(scale, np.abs(traj.lyapunov_t))
    return np.abs(traj.lyapunov_dot - target) / scale


# ----------------------------------------------------------------------------- clearance
def obstacle_clearance(scenario: Any, train: Any, t: np.ndarray, X: np.ndarray
                       ) -> tuple[np.ndarray, tuple[float, int, int, str, int]]:
    """Per record: the smallest clearance of ``train``'s bodies at states X (T, n+5) against every
    obstacle where it is at t and the walls; and the worst (value, record, body, kind, index).

    A moving obstacle is placed by translating the rectangles by minus its displacement (an exact
    rigid change of frame), so geometry's routines run unchanged.
    """
    ell, seg = scenario.ellipse_array(), scenario.line_array()
    q = ell.shape[0]
    motions = _motions(scenario)
    eta1, eta2 = scenario.workspace
    if all(mo is None for mo in motions):  # static obstacles: only the pairs that can be nearest (clearance.py)
        found = pruned_clearance(X, robot_geometry(train), ell, seg, eta1, eta2)
        return found.per_record, (found.minimum, found.record, found.body, found.kind, found.index)
    per_record = np.empty(len(t))
    worst: tuple[float, int, int, str, int] = (np.inf, 0, 0, geometry.KIND_WORKSPACE, 0)
    for start in range(0, len(t), CHUNK):
        tt = t[start: start + CHUNK]
        corners = body_rectangles(train, X[start: start + CHUNK])                        # (T, nb, 4, 2)
        cols, labels = [], []
        for k, mo in enumerate(motions):
            shifted = corners if mo is None else corners - displacement(mo, tt)[:, None, None, :]
            if k < q:
                cols.append(geometry.rectangle_ellipse_clearance_many(shifted, ell[k, :2], ell[k, 2:]))
                labels.append((geometry.KIND_ELLIPSE, k))
            else:
                s = seg[k - q]
                cols.append(geometry.rectangle_segment_clearance_many(shifted, s[:2], s[2:]))
                labels.append((geometry.KIND_LINE, k - q))
        wall = np.minimum(eta1 - np.abs(corners[..., 0]), eta2 - np.abs(corners[..., 1]))  # (T, nb, 4)
        for j in range(4):
            cols.append(wall[..., j])
            labels.append((geometry.KIND_WORKSPACE, j))
        table = np.stack(cols, axis=-1)                                                  # (T, nb, K)
        flat = table.reshape(table.shape[0], -1)
        per_record[start: start + len(tt)] = flat.min(axis=1)
        r, cell = np.unravel_index(int(np.argmin(flat)), flat.shape)
        if flat[r, cell] < worst[0] or np.isnan(flat[r, cell]):  # a NaN record is reported, not hidden
            body, col = divmod(int(cell), table.shape[-1])
            worst = (float(flat[r, cell]), start + int(r), body, *labels[col])
    return per_record, worst


def rectangle_rectangle_clearance(c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    """Clearance between filled rectangles c1, c2 (corners (..., 4, 2), broadcast): the least of the
    16 side-to-side distances when a separating axis exists, else minus the smallest overlap."""
    return geometry.rectangle_rectangle_clearance_many(c1, c2)


def corner_motion(train: Any, X: np.ndarray) -> np.ndarray:
    """(T-1,) largest displacement of any rectangle corner of ``train`` between consecutive records."""
    out = np.empty(max(len(X) - 1, 0))
    for start in range(0, len(out), CHUNK):
        stop = min(start + CHUNK, len(out))
        corners = body_rectangles(train, X[start: stop + 1])
        d = np.linalg.norm(np.diff(corners, axis=0), axis=-1)
        out[start:stop] = d.reshape(d.shape[0], -1).max(axis=1)
    return out


def obstacle_speed(scenario: Any) -> float:
    speeds = [mo.max_speed for mo in _motions(scenario) if mo is not None]
    return max(speeds) if speeds else 0.0


# ----------------------------------------------------------------------------- parking bay
def bay_lines(scenario: Any) -> tuple[int, int] | None:
    """Indices of the two segments whose ``note`` starts with "parking bay", read from the file."""
    try:
        data = tomllib.loads(Path(scenario.source).read_text())
    except (OSError, tomllib.TOMLDecodeError, ValueError):
        return None
    idx = [k for k, seg in enumerate(data.get("lines", []))
           if isinstance(seg, dict) and str(seg.get("note", "")).lower().startswith(BAY_NOTE)]
    return (idx[0], idx[1]) if len(idx) == 2 else None


def inside_bay(scenario: Any, state: np.ndarray, bay: tuple[int, int]) -> dict:
    """Is the tractor's protective rectangle strictly between the two bay lines? Between = every
    corner on the inner side of both lines' supporting lines (the side of the other line's
    midpoint) and projecting inside both segments' extent."""
    corners = body_rectangles(scenario.train_scenario(0), np.asarray(state, float))[0]
    segs = scenario.line_array()[list(bay)]
    margins, within = [], []
    for k in range(2):
        a, b = segs[k, :2], segs[k, 2:]
        other_mid = 0.5 * (segs[1 - k, :2] + segs[1 - k, 2:])
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([-d[1], d[0]])
        if np.dot(other_mid - a, nrm) < 0:
            nrm = -nrm
        margins.append(float(np.min((corners - a) @ nrm)))
        proj = (corners - a) @ d
        within.append(bool(np.all(proj >= 0.0) and np.all(proj <= np.linalg.norm(b - a))))
    return {"inside": bool(min(margins) > 0.0 and all(within)), "margin_to_bay_lines": min(margins),
            "within_bay_length": all(within), "bay_lines": list(bay)}


# ----------------------------------------------------------------------------- the verification
def _leg_rises(traj: Trajectory) -> np.ndarray:
    rises = np.diff(traj.lyapunov)
    boundary = traj.leg_starts()[1:] - 1
    rises[boundary[(boundary >= 0) & (boundary < len(rises))]] = -np.inf
    return rises


def verify(scenario: Any, traj: Trajectory, summary: Any = None, module: Any = None) -> dict:
    """The facts of a run (convergence, collision-freedom, Lyapunov) as plain numbers; ``ok`` if all hold."""
    names = _names(scenario)
    several = len(scenario.trains) > 1
    t = traj.t
    T = len(t)
    obstacles, pairs = np.full(T, np.inf), np.full(T, np.inf)
    motion = np.zeros(max(T - 1, 0))
    worst: dict = {"value": np.inf}
    rects = []
    for a in range(len(scenario.trains)):
        train = scenario.train_scenario(a)
        xa = traj.train_states(a)
        per, (value, record, body, kind, index) = obstacle_clearance(scenario, train, t, xa)
        if value < worst["value"] or np.isnan(value):
            where = kind if kind == geometry.KIND_WORKSPACE else f"{kind} {index + 1}"
            worst = {"value": float(value), "t": float(t[record]), "record": int(record),
                     "body": (f"{names[a]} " if several else "") + layout.body_label(body), "against": where}
        obstacles = np.minimum(obstacles, per)
        motion = np.maximum(motion, corner_motion(train, xa))
        if several:
            rects.append(body_rectangles(train, xa))
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            c = rectangle_rectangle_clearance(rects[a][:, :, None], rects[b][:, None, :]).reshape(T, -1)
            rec = c.min(axis=1)
            pairs = np.minimum(pairs, rec)
            k = int(np.argmin(rec))
            if rec[k] < worst["value"]:
                i, j = divmod(int(np.argmin(c[k])), rects[b].shape[1])
                worst = {"value": float(rec[k]), "t": float(t[k]), "record": k,
                         "body": f"{names[a]} {layout.body_label(i)}", "against": f"{names[b]} {layout.body_label(j)}"}
    per_record = np.minimum(obstacles, pairs)
    if T > 1:
        travel = obstacle_speed(scenario) * np.diff(t)
        between = 0.5 * (obstacles[:-1] + obstacles[1:] - motion - travel)
        if several:
            between = np.minimum(between, 0.5 * (pairs[:-1] + pairs[1:] - 2.0 * motion))
    else:
        between = per_record.copy()
    opts = scenario.integration
    L = traj.lyapunov
    rises = _leg_rises(traj)
    allowed = opts.l_rtol * np.abs(L[:-1]) + opts.l_atol
    timed = traj.lyapunov_t is not None  # L may rise where the obstacles' motion raises it
    dev = ldot_deviation(scenario, traj, module)
    row: dict = {
        "scenario": scenario.name, "outcome": traj.outcome, "failure": traj.failure,
        "converged": traj.outcome == "converged",
        "time_to_converge": traj.t_end if traj.outcome == "converged" else None,
    }
    if summary is not None and "trains" in summary:
        row["trains"] = summary["trains"]
    for a in range(len(scenario.trains)):
        train = scenario.train_scenario(a)
        final = traj.train_states(a)[-1]
        dist = float(np.hypot(final[0] - train.target[0], final[1] - train.target[1]))
        keys = {"final_distance": dist, "target_radius": train.target_radius, "final_v": float(final[-2]),
                "final_omega": float(final[-1])}
        if several:
            row.setdefault("per_train", []).append({"train": names[a], **keys})
        else:
            row.update(keys)
    row.update({
        "records": T,
        "record_interval_max": float(np.max(np.diff(t))) if T > 1 else 0.0,
        "min_clearance": float(np.min(per_record)),
        "min_clearance_at": worst,
        "collision_free_at_records": bool(np.all(per_record > 0.0)),
        "max_motion_between_records": float(motion.max()) if len(motion) else 0.0,
        "min_clearance_between_records_bound": float(between.min()),
        "collision_free_between_records": bool(np.all(between > 0.0)),
        "L_start": float(L[0]), "L_end": float(L[-1]), "L_max": float(np.max(L)),
        "L_max_rise": float(rises.max(initial=0.0)),
        "L_rises_beyond_roundoff": None if timed else int(np.sum(rises > allowed)),
        "L_non_increasing": None if timed else bool(np.all(rises <= allowed)),
        "Ldot_max_rel_deviation": float(dev.max()),
        "wall_time": traj.wall_time,
        "strategy": summary.get("strategy", "pure LbCS") if summary is not None else "pure LbCS",
        "legs": len(traj.events) + 1,
    })
    if several:
        row["min_train_train_clearance"] = float(np.min(pairs))
    if timed:
        row["dLdt_max"] = float(np.max(traj.lyapunov_t))
    bay = None if several else bay_lines(scenario)
    if bay is not None:
        row["parked"] = inside_bay(scenario, traj.x[-1], bay)
    row["ok"] = bool(row["converged"] and row["collision_free_at_records"] and row["collision_free_between_records"]
                     and row["L_non_increasing"] is not False and row["Ldot_max_rel_deviation"] < 1e-9
                     and (bay is None or row["parked"]["inside"]))
    return row
