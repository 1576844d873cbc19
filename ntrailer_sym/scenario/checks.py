"""Checks of a loaded scene by independent geometry: every start admissible, every target
reachable, the starts of different trains apart, the first step possible.

Each refusal is one ``ScenarioError`` line naming the field to change. Starts and targets are
tested with the actual rectangles (``geometry``), not with the barrier functions, which are
checked again when the run starts.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from .. import geometry, layout
from ..integrate import integrate
from ..layout import Shape
from .motion import obstacles_at
from .reader import ScenarioError, display_path

Scene = Any  # scene.Scenario (not imported: scene imports these checks)

TARGET_HEADINGS = 180  # target test: the tractor's rectangle at headings k * 1 deg, k < 180 (symmetric)
TARGET_PAIR_STEP_DEG = 3  # targets of two trains: every pair of headings 3 deg apart


def check_scene(scenario: Scene) -> None:
    """Every train's start and target (fields ``trains[k].`` when there are several), then the
    starts and the targets of different trains apart."""
    several = len(scenario.trains) > 1
    for k in range(len(scenario.trains)):
        train = scenario.train_scenario(k)
        prefix = f"trains[{k}]." if several else ""
        check_start(train, prefix)
        check_target(train, prefix)
    if several:
        check_starts_apart(scenario)
        check_targets_apart(scenario)


def check_start(scenario: Scene, prefix: str = "") -> None:
    """Refuse a start (of a one-train scene) outside the admissible domain, naming what is
    violated: the limits directly, the obstacles and walls by their true clearance."""
    src = f"{display_path(scenario.source)}: {prefix}"
    lim = scenario.limits
    if abs(scenario.start_velocity) >= lim.v_max:
        raise ScenarioError(f"{src}start.v: |v| = {abs(scenario.start_velocity):g} "
                            f"must be below v_max = {lim.v_max:g}")
    if abs(scenario.start_omega) >= scenario.omega_max:
        raise ScenarioError(f"{src}start.omega: |omega| must be below v_max tan(phi_max)/l0 = {scenario.omega_max:g}")
    angles = scenario.start_angles
    for i in range(1, len(angles)):
        if abs(angles[i] - angles[i - 1]) >= lim.theta_max:
            raise ScenarioError(
                f"{src}start.angles_deg[{i}]: hitch {i} bends {math.degrees(abs(angles[i] - angles[i - 1])):g} deg, "
                f"at or beyond theta_max = {math.degrees(lim.theta_max):g} deg")
    rb = scenario.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    eta1, eta2 = scenario.workspace
    x0 = scenario.initial_state()
    # Only obstacles whose bounding box meets some body's bounding box can touch it (the
    # others are at a positive distance), so the exact clearances are computed for those
    # alone: bounded time with up to MAX_ELLIPSES + MAX_LINES obstacles.
    cx, cy, th = geometry.body_centres(x0, rb.lengths)
    ac, as_ = np.abs(np.cos(th)), np.abs(np.sin(th))
    ex = rb.half_lengths * ac + rb.half_width * as_
    ey = rb.half_lengths * as_ + rb.half_width * ac
    ell_keep, lin_keep = _obstacles_near(scenario.ellipse_array(), scenario.line_array(),
                                         np.column_stack([cx - ex, cx + ex, cy - ey, cy + ey]))
    report = geometry.clearance_report(x0, robot, scenario.ellipse_array()[ell_keep],
                                       scenario.line_array()[lin_keep], eta1, eta2)
    if report.clear:
        return
    if report.kind == geometry.KIND_ELLIPSE:
        report = replace(report, index=int(ell_keep[report.index]))
    elif report.kind == geometry.KIND_LINE:
        report = replace(report, index=int(lin_keep[report.index]))
    who = layout.body_label(report.body)
    if report.kind == geometry.KIND_WORKSPACE:
        raise ScenarioError(f"{src}start.position: {who} (with clearances) lies outside the workspace "
                            f"|x| < {eta1:g}, |y| < {eta2:g}")
    if report.kind == geometry.KIND_ELLIPSE:
        raise ScenarioError(f"{src}start.position: {who} (with clearances) overlaps ellipses[{report.index}]")
    raise ScenarioError(f"{src}start.position: {who} (with clearances) touches lines[{report.index}]")


def _obstacles_near(ell: np.ndarray, lin: np.ndarray, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ellipse rows ``ell`` and segment rows ``lin`` whose bounding boxes meet any
    of ``boxes`` (rows xmin, xmax, ymin, ymax); every other obstacle is at a positive distance."""
    def near(obstacle_boxes: np.ndarray) -> np.ndarray:
        if obstacle_boxes.shape[0] == 0:
            return np.zeros(0, dtype=int)
        o, b = obstacle_boxes[:, None, :], boxes[None, :, :]
        meets = ((o[..., 0] <= b[..., 1]) & (b[..., 0] <= o[..., 1])
                 & (o[..., 2] <= b[..., 3]) & (b[..., 2] <= o[..., 3]))
        return np.flatnonzero(meets.any(axis=1))

    ell_boxes = np.column_stack([ell[:, 0] - ell[:, 2], ell[:, 0] + ell[:, 2], ell[:, 1] - ell[:, 3],
                                 ell[:, 1] + ell[:, 3]])
    lin_boxes = np.column_stack([np.minimum(lin[:, 0], lin[:, 2]), np.maximum(lin[:, 0], lin[:, 2]),
                                 np.minimum(lin[:, 1], lin[:, 3]), np.maximum(lin[:, 1], lin[:, 3])])
    return near(ell_boxes), near(lin_boxes)


def check_target(scenario: Scene, prefix: str = "") -> None:
    """Refuse a target (of a one-train scene) the tractor cannot reach collision-free.

    Rule: the tractor's protective rectangle, centred at the target centre, must be clear of
    every ellipse, every segment and the walls (true clearance > 0) for at least one heading
    among k * 1 deg, k = 0..179 (a rectangle is symmetric under a half turn, so these cover
    every heading at 1 deg spacing), with the obstacles where they are at t = 0 and again
    where those moving along waypoints come to rest for ever (those at a constant velocity
    move on). Otherwise the run could only stall or leave the domain. The reason names what
    blocks the best heading.
    """
    ell, lin = scenario.ellipse_array(), scenario.line_array()
    q = len(ell)
    _target_clear(scenario, prefix, ell, lin, np.arange(q), np.arange(len(lin)), "")
    motions = scenario.motions
    parked = [mo.times[-1] for mo in motions if mo is not None and not mo.extrapolate]
    if parked:
        t_rest = max(parked)
        ell_t, lin_t = obstacles_at(ell, lin, motions, t_rest)
        stays = [k for k, mo in enumerate(motions) if mo is None or not mo.extrapolate]
        e_idx = np.array([k for k in stays if k < q], dtype=int)
        l_idx = np.array([k - q for k in stays if k >= q], dtype=int)
        _target_clear(scenario, prefix, ell_t[e_idx], lin_t[l_idx], e_idx, l_idx,
                      f" once the obstacles moving along waypoints have stopped (t >= {t_rest:g} s)")


def _target_clear(scenario: Scene, prefix: str, ell_all: np.ndarray, lin_all: np.ndarray, ell_index: np.ndarray,
                  lin_index: np.ndarray, when: str) -> None:
    """The target test among the rows given (``*_index``: their indices in the file)."""
    rb = scenario.robot
    tractor = geometry.RobotGeometry.of(rb.lengths[:1], rb.half_lengths[:1], rb.half_width)
    headings = np.arange(TARGET_HEADINGS) * (math.pi / TARGET_HEADINGS)
    states = np.zeros((TARGET_HEADINGS, 5))
    states[:, 0], states[:, 1], states[:, 2] = scenario.target[0], scenario.target[1], headings
    eta1, eta2 = scenario.workspace
    # at any heading the rectangle lies in the disk of radius hypot(A, B) around the target:
    # obstacles whose bounding box misses that disk's box cannot touch it
    reach = math.hypot(rb.half_lengths[0], rb.half_width)
    tx, ty = scenario.target
    ell_keep, lin_keep = _obstacles_near(ell_all, lin_all, np.array([[tx - reach, tx + reach, ty - reach, ty + reach]]))
    ell, lin = ell_all[ell_keep], lin_all[lin_keep]
    per_heading = geometry.trajectory_clearance(states, tractor, ell, lin, eta1, eta2).per_record
    best = int(np.argmax(per_heading))
    if per_heading[best] > 0.0:
        return
    report = geometry.clearance_report(states[best], tractor, ell, lin, eta1, eta2)
    if report.kind in (geometry.KIND_ELLIPSE, geometry.KIND_LINE):
        keep, index = (ell_keep, ell_index) if report.kind == geometry.KIND_ELLIPSE else (lin_keep, lin_index)
        report = replace(report, index=int(index[keep[report.index]]))
    what = {geometry.KIND_WORKSPACE: "crosses the workspace boundary",
            geometry.KIND_ELLIPSE: f"overlaps ellipses[{report.index}]",
            geometry.KIND_LINE: f"touches lines[{report.index}]"}[report.kind]
    raise ScenarioError(
        f"{display_path(scenario.source)}: {prefix}target.position: unreachable: the tractor's rectangle (with "
        f"clearances) centred at the target {what} at every heading{when} (tested every "
        f"{180 / TARGET_HEADINGS:g} deg)")


def check_starts_apart(scenario: Scene) -> None:
    """Refuse starts where a body of one train overlaps or touches a body of another."""
    rects = [train.robot.rectangles(train.initial_state()) for train in scenario.trains]
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            c = geometry.rectangle_rectangle_clearance_many(rects[a][:, None], rects[b][None, :])
            if np.min(c) <= 0.0:
                i, j = np.unravel_index(int(np.argmin(c)), c.shape)
                raise ScenarioError(
                    f"{display_path(scenario.source)}: trains[{b}].start.position: {layout.body_label(int(j))} "
                    f"(with clearances) overlaps {layout.body_label(int(i))} of trains[{a}]")


def check_targets_apart(scenario: Scene) -> None:
    """Refuse two targets so close that the two tractors cannot both stand on them: their
    rectangles (with clearances) overlap at every pair of headings, every 3 deg (symmetric
    under a half turn, so 0..177 deg each)."""
    headings = np.radians(np.arange(0, 180, TARGET_PAIR_STEP_DEG))
    tractors = []
    for train in scenario.trains:
        rb = train.robot
        states = np.zeros((len(headings), 5))
        states[:, 0], states[:, 1], states[:, 2] = train.target[0], train.target[1], headings
        corners = geometry.body_rectangles(states, rb.lengths[:1], rb.half_lengths[:1], rb.half_width)[:, 0]
        tractors.append((corners, math.hypot(rb.half_lengths[0], rb.half_width)))
    for a in range(len(tractors)):
        for b in range(a + 1, len(tractors)):
            (ca, ra), (cb, rb_) = tractors[a], tractors[b]
            ta, tb = scenario.trains[a].target, scenario.trains[b].target
            if math.hypot(ta[0] - tb[0], ta[1] - tb[1]) > ra + rb_:
                continue  # the disks around the targets that hold every heading are apart
            if np.max(geometry.rectangle_rectangle_clearance_many(ca[:, None], cb[None, :])) <= 0.0:
                raise ScenarioError(
                    f"{display_path(scenario.source)}: trains[{b}].target.position: unreachable together with the "
                    f"target of trains[{a}]: the two tractors' rectangles (with clearances) overlap at every pair "
                    f"of headings (tested every {TARGET_PAIR_STEP_DEG:g} deg)")


def barrier_weights(scenario: Scene) -> np.ndarray:
    """The weight of every barrier term of a one-train scene in the kernels' order
    (``layout.barrier_name``)."""
    ct, shape = scenario.control, scenario.shape
    per_body = []
    for i in range(shape.bodies):
        for l in range(shape.q):
            per_body += [ct.xi[i, 0, l], ct.xi[i, 1, l], ct.xi_star[i, 0, l], ct.xi_star[i, 1, l]]
        for k in range(shape.m):
            per_body += [ct.varsigma[i, 0, k], ct.varsigma[i, 1, k], ct.varsigma_star[i, 0, k],
                         ct.varsigma_star[i, 1, k]]
        for j in range(4):
            per_body += [ct.chi[i, j], ct.chi_star[i, j]]
    return np.array([*ct.alpha, *per_body], dtype=float)


def barrier_cause(shape: Shape, index: int) -> tuple[str, str]:
    """(scenario field, what) a barrier index stands for, in the file's own terms."""
    if index == 0:
        return "start.v", "the speed limit v_max"
    if index == 1:
        return "start.omega", "the turn-rate limit v_max tan(phi_max)/l0"
    if index < 2 + shape.n:
        return f"start.angles_deg[{index - 1}]", f"the bending limit theta_max of hitch {index - 1}"
    body, local = divmod(index - 2 - shape.n, layout.barriers_per_body(shape))
    who = layout.body_label(body)
    if local < 4 * shape.q:
        return "start.position", f"the {who} is too close to ellipses[{local // 4}]"
    local -= 4 * shape.q
    if local < 4 * shape.m:
        return "start.position", f"the {who} is too close to lines[{local // 4}]"
    return "start.position", f"the {who} is too close to the workspace walls"


def check_first_step(scenario: Scene, module: Any) -> None:
    """Refuse a start (of a one-train static scene) from which the guarded integrator cannot
    take a single step.

    A start that is clear but very close to an obstacle (say 1e-6) has a tiny barrier there,
    so its term w / barrier dominates L and the controllers' first accelerations are enormous
    (|sigma1| ~ 1e14 at 1e-6 from an ellipse in Scenario 1): every step down to dt_min then
    overshoots the speed or turn-rate limit, and the run would end ``left-domain`` at t = 0
    blaming S1 or S2. The real cause is the barrier whose term w / value dominates L at the
    start; it is named, with the field to change.
    """
    opts = replace(scenario.integration, t_final=scenario.integration.dt, max_steps=256)
    x0, p = scenario.initial_state(), scenario.params()
    traj = integrate(module, x0, p, target=scenario.target, target_radius=scenario.target_radius, options=opts)
    if traj.outcome != "left-domain" or traj.steps_accepted > 0:
        return
    values = np.asarray(module.barriers(x0, p), dtype=float)
    with np.errstate(all="ignore"):
        share = np.where(values > 0.0, barrier_weights(scenario) / values, np.inf)
    index = int(np.argmax(np.nan_to_num(share, nan=np.inf)))
    field, what = barrier_cause(scenario.shape, index)
    _, _, sigma1, sigma2, _, _ = module.evaluate(x0, p)
    raise ScenarioError(
        f"{display_path(scenario.source)}: {field}: the run cannot leave the start: {what} (its barrier is "
        f"{values[index]:.3g}, so its term dominates L and the first accelerations |sigma1| = {abs(sigma1):.3g}, "
        f"|sigma2| = {abs(sigma2):.3g} fail every step down to "
        f"dt_min = {scenario.integration.dt_min:g})")
