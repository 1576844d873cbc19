"""Figures and animation of a run with several trains (matplotlib, Agg, object API only).

* ``trajectory``: the shared scene, every train's tractor path and its bodies at the same
  regular times (so positions at one time can be compared), the final configuration filled;
* ``velocities``: v and omega of every train;
* ``lyapunov``: the joint L, and L-dot against sum_a (-delta1_a v_a^2 - delta2_a omega_a^2);
* ``write_animation``: every train moving.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.collections import PolyCollection

from . import plots
from .multi_run import MultiTrajectory, ldot_identity
from .scenario import Scenario

COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")


def _per_train(scenario: Scenario) -> list[Scenario]:
    """Each train as a one-train scene with the shared obstacles and workspace."""
    return [scenario.train_scenario(k) for k in range(len(scenario.trains))]


def _snapshot_records(traj: MultiTrajectory, count: int = 8) -> np.ndarray:
    times = np.linspace(traj.t[0], traj.t[-1], count)
    return np.unique(np.clip(np.searchsorted(traj.t, times), 0, len(traj.t) - 1))


def trajectory_figure(scenario: Scenario, traj: MultiTrajectory, *, snapshots: int = 8):  # noqa: ANN201
    first = scenario.train_scenario(0)
    eta1, eta2 = first.workspace
    fig = plots._figure(6.4 + 3.4, 6.4 * eta2 / eta1 + 1.3)
    ax = fig.add_subplot()
    plots.draw_scene(ax, first)
    idx = _snapshot_records(traj, snapshots)
    for a, train in enumerate(_per_train(scenario)):
        colour = COLOURS[a % len(COLOURS)]
        xa = traj.part(scenario, a)
        ax.plot(xa[:, 0], xa[:, 1], color=colour, lw=1.0, label=f"{scenario.trains[a].name}: tractor path")
        tx, ty = train.target
        ax.plot([tx], [ty], marker="*", ms=12, color=colour, ls="none")
        for k in idx[:-1]:
            ax.add_collection(PolyCollection(list(train.robot.rectangles(xa[k])), facecolors="none", edgecolors=colour,
                                             linewidths=0.7, alpha=0.6))
        ax.add_collection(PolyCollection(list(train.robot.rectangles(xa[-1])), facecolors=colour, edgecolors="black",
                                         linewidths=0.6, alpha=0.8))
    ax.set_title(f"{scenario.name}: {len(scenario.trains)} trains, outcome {traj.outcome} at t = {traj.t_end:.1f} s\n"
                 f"bodies drawn at {len(idx) - 1} equal time steps (same times for every train), and at the end",
                 fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    return fig


def velocities_figure(scenario: Scenario, traj: MultiTrajectory):  # noqa: ANN201
    fig = plots._figure(7.0, 4.2)
    top, bottom = fig.subplots(2, 1, sharex=True)
    for a in range(len(scenario.trains)):
        xa = traj.part(scenario, a)
        colour = COLOURS[a % len(COLOURS)]
        top.plot(traj.t, xa[:, -2], color=colour, lw=1.1, label=scenario.trains[a].name)
        bottom.plot(traj.t, xa[:, -1], color=colour, lw=1.1, label=scenario.trains[a].name)
    top.set_ylabel("$v$ (units/s)")
    bottom.set_ylabel(r"$\omega$ (rad/s)")
    bottom.set_xlabel("time $t$ (s)")
    top.set_title(f"{scenario.name}: translational and rotational velocities", fontsize=10)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return fig


def lyapunov_figure(scenario: Scenario, traj: MultiTrajectory):  # noqa: ANN201
    fig = plots._figure(7.0, 5.2)
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(traj.t, traj.lyapunov, color=plots.L_COLOUR, lw=1.3, label="joint $L$")
    if np.all(traj.lyapunov > 0):
        top.set_yscale("log")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    top.set_title(f"{scenario.name}: joint Lyapunov function and its time derivative", fontsize=10)
    bottom.plot(traj.t, traj.lyapunov_dot, color=plots.LDOT_COLOUR, lw=1.3, label=r"$\dot L$")
    bottom.plot(traj.t, ldot_identity(scenario, traj), color="black", lw=0.8, ls="--",
                label=r"$\sum_a(-\delta_{1a} v_a^2 - \delta_{2a}\omega_a^2)$")
    bottom.set_xlabel("time $t$ (s)")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    return fig


def write_figures(scenario: Scenario, traj: MultiTrajectory, out_dir: Path, fmt: str = "png", *,
                  dpi: int = 130) -> list[Path]:
    makers = {"trajectory": trajectory_figure, "velocities": velocities_figure, "lyapunov": lyapunov_figure}
    return plots.save_figures(makers, scenario, traj, out_dir, fmt, dpi=dpi)


def write_animation(scenario: Scenario, traj: MultiTrajectory, path: Path, *, progress: bool = True,
                    fps: int = 20, max_frames: int = 240, dpi: int = 80) -> Path:
    fig, ax, clock = plots.animation_canvas(scenario.train_scenario(0))
    idx = _snapshot_records(traj, min(max_frames, len(traj.t)))
    artists = []
    for a, train in enumerate(_per_train(scenario)):
        colour = COLOURS[a % len(COLOURS)]
        (trail,) = ax.plot([], [], color=colour, lw=1.0)
        bodies = PolyCollection(list(train.robot.rectangles(traj.part(scenario, a)[0])), facecolors=colour,
                                edgecolors="black", linewidths=0.5, alpha=0.75)
        ax.add_collection(bodies)
        artists.append((trail, bodies))
    ax.set_title(f"{scenario.name}: {len(scenario.trains)} trains", fontsize=10)

    def draw(k: int) -> None:
        for a, (trail, bodies) in enumerate(artists):
            xa = traj.part(scenario, a)
            trail.set_data(xa[: k + 1, 0], xa[: k + 1, 1])
            bodies.set_verts(list(scenario.trains[a].robot.rectangles(xa[k])))
        clock.set_text(f"t = {traj.t[k]:6.1f} s")

    return plots.write_frames(fig, path, idx, draw, fps=fps, progress=progress, desc=f"animating {scenario.name}",
                              dpi=dpi)
