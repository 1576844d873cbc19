"""Figures and animation of a run with moving obstacles (matplotlib, Agg, object API only).

* ``trajectory``: static obstacles as in ``plots``; each moving obstacle's path (dotted) and its
  outline at the same snapshot times as the train, one colour per snapshot time (colour bar);
  the final configuration filled, with the obstacles where they are at the end;
* ``velocities``, ``controllers``: as in ``plots``;
* ``lyapunov``: L, then L-dot with its derived expression and dL/dt (docs/moving_obstacles.md);
* ``write_animation``: the train and the obstacles at their positions at each frame's time.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.patches import Ellipse, Polygon

from . import plots
from .integrate import Trajectory
from .scenario import Motion, Scenario, displacement, obstacles_at

MOVING_COLOUR = "0.35"


def static_part(scenario: Scenario) -> Scenario:
    """The scenario with its moving obstacles left out (for ``plots.draw_scene``)."""
    motions = scenario.motions or (None,) * (scenario.shape.q + scenario.shape.m)
    q = len(scenario.ellipses)
    ellipses = tuple(e for e, mo in zip(scenario.ellipses, motions[:q]) if mo is None)
    lines = tuple(s for s, mo in zip(scenario.lines, motions[q:]) if mo is None)
    return replace(scenario, ellipses=ellipses, lines=lines, motions=())


def _moving_items(scenario: Scenario) -> list[tuple[int, Motion]]:
    return [(k, mo) for k, mo in enumerate(scenario.motions) if mo is not None]


def _obstacle_artist(scenario: Scenario, k: int, t: float, **style):  # noqa: ANN003, ANN202
    q = len(scenario.ellipses)
    ell, seg = obstacles_at(scenario.ellipse_array(), scenario.line_array(), scenario.motions, t)
    if k < q:
        o1, o2, a, b = ell[k]
        return Ellipse((o1, o2), 2 * a, 2 * b, **style)
    a1, b1, a2, b2 = seg[k - q]
    colour = style.pop("ec", "black")
    for key in ("fc", "fill", "lw"):
        style.pop(key, None)
    return Polygon([[a1, b1], [a2, b2]], closed=False, fill=False, ec=colour, lw=2.5, **style)


def _draw_paths(ax, scenario: Scenario, t_end: float) -> None:  # noqa: ANN001
    q = len(scenario.ellipses)
    ts = np.linspace(0.0, t_end, 400)
    for n, (k, mo) in enumerate(_moving_items(scenario)):
        ts_k = np.unique(np.concatenate([ts, [t for t in mo.times if t <= t_end]]))
        d = displacement(mo, ts_k)
        ref = scenario.ellipses[k].centre if k < q else scenario.lines[k - q].start
        ax.plot(ref[0] + d[:, 0], ref[1] + d[:, 1], ls=":", color=MOVING_COLOUR, lw=1.0,
                label="moving obstacles' paths" if n == 0 else None)


def trajectory_figure(scenario: Scenario, trajectory: Trajectory, *, snapshots: int = 9):  # noqa: ANN201
    eta1, eta2 = scenario.workspace
    axes_width = 6.4
    fig = plots._figure(axes_width + 3.8, axes_width * eta2 / eta1 + 1.3)
    ax = fig.add_subplot()
    plots.draw_scene(ax, static_part(scenario))
    x, t = trajectory.x, trajectory.t
    _draw_paths(ax, scenario, float(t[-1]))
    ax.plot(x[:, 0], x[:, 1], color=plots.TRACTOR_COLOUR, lw=1.0, label="tractor path $(x_0, y_0)$")
    idx = plots.snapshot_indices(scenario, trajectory, snapshots)
    cmap, norm = colormaps["viridis"], Normalize(0.0, max(float(t[-1]), 1e-9))
    for k in idx[:-1]:
        colour = cmap(norm(t[k]))
        ax.add_collection(PolyCollection(list(plots.rectangles(scenario, x[k])), facecolors="none",
                                         edgecolors=[colour], linewidths=0.8, alpha=0.9))
        for j, _ in _moving_items(scenario):
            ax.add_patch(_obstacle_artist(scenario, j, float(t[k]), fill=False, ec=colour, lw=1.0))
    ax.add_collection(PolyCollection(list(plots.rectangles(scenario, x[-1])), facecolors=[plots.TRACTOR_COLOUR]
                                     + [plots.TRAILER_COLOUR] * scenario.robot.trailers, edgecolors="black",
                                     linewidths=0.6, alpha=0.8))
    for n, (j, _) in enumerate(_moving_items(scenario)):
        ax.add_patch(_obstacle_artist(scenario, j, float(t[-1]), fc="0.55", ec="black", alpha=0.9,
                                      label="moving obstacles at the end" if n == 0 else None))
    ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fill=False, ec=cmap(0.5),
                         label="bodies and moving obstacles at\nthe same times (colour = time)"))
    fig.colorbar(cmap_mappable(cmap, norm), ax=ax, label="time $t$ (s)", shrink=0.6, location="bottom")
    ax.set_title(f"{scenario.name}: {scenario.robot.trailers}-trailer system among moving obstacles, outcome "
                 f"{trajectory.outcome} at t = {trajectory.t_end:.1f} s\nbodies and obstacles drawn at "
                 f"{len(idx) - 1} equal steps of the tractor's path, and at the end", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    return fig


def cmap_mappable(cmap, norm):  # noqa: ANN001, ANN201
    from matplotlib.cm import ScalarMappable

    return ScalarMappable(norm=norm, cmap=cmap)


def lyapunov_figure(scenario: Scenario, trajectory) -> object:  # noqa: ANN001
    from .moving_run import ldot_identity

    fig = plots._figure(7.0, 6.6)
    top, mid, bottom = fig.subplots(3, 1, sharex=True)
    t = trajectory.t
    top.plot(t, trajectory.lyapunov, color=plots.L_COLOUR, lw=1.3, label=r"$L(\mathbf{x}, t)$")
    if np.all(trajectory.lyapunov > 0):
        top.set_yscale("log")
    top.set_ylabel(r"$L$")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    top.set_title(f"{scenario.name}: Lyapunov function, its time derivative and dL/dt", fontsize=10)
    mc = scenario.motion_control
    mid.plot(t, trajectory.lyapunov_dot, color=plots.LDOT_COLOUR, lw=1.3,
             label=r"$\dot L = \nabla_x L\cdot\dot{\mathbf{x}} + \partial L/\partial t$")
    mid.plot(t, ldot_identity(scenario, trajectory.x, trajectory.lyapunov_t), color="black", lw=0.8, ls="--",
             label=rf"derived: $-\delta_1 v^2-\delta_2\omega^2+L_t-\kappa L_t^+\,|u|^2/(|u|^2+\epsilon^2)$ "
                   rf"($\kappa$={mc.kappa:g}, $\epsilon$={mc.eps:g})")
    mid.set_ylabel(r"$\dot L$")
    mid.set_yscale("symlog", linthresh=1.0)
    mid.legend(fontsize=7)
    mid.grid(alpha=0.3)
    bottom.plot(t, trajectory.lyapunov_t, color="tab:purple", lw=1.2,
                label=r"$\partial L/\partial t$ (obstacle motion)")
    bottom.set_yscale("symlog", linthresh=1.0)
    bottom.set_xlabel("time $t$ (s)")
    bottom.set_ylabel(r"$\partial L/\partial t$")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    return fig


def write_figures(scenario: Scenario, trajectory, out_dir: Path, fmt: str = "png", *,  # noqa: ANN001
                  dpi: int = 130) -> list[Path]:
    """trajectory, velocities, controllers, lyapunov as ``out_dir/<name>.<fmt>``."""
    makers = {"trajectory": trajectory_figure, "velocities": plots.velocities_figure,
              "controllers": plots.controllers_figure, "lyapunov": lyapunov_figure}
    return plots.save_figures({name: makers[name] for name in plots.FIGURES}, scenario, trajectory, out_dir, fmt,
                              dpi=dpi)


def write_animation(scenario: Scenario, trajectory: Trajectory, path: Path, *, progress: bool = True,
                    fps: int = 20, max_frames: int = 240, dpi: int = 80) -> Path:
    """Animate the train and the moving obstacles (MP4 with ffmpeg, else GIF); returns the path."""
    fig, ax, clock = plots.animation_canvas(static_part(scenario))
    x, t = trajectory.x, trajectory.t
    _draw_paths(ax, scenario, float(t[-1]))
    idx = plots.frame_indices(trajectory, fps, max_frames, None)
    (trail,) = ax.plot([], [], color=plots.TRACTOR_COLOUR, lw=1.0, label="tractor path")
    colours = [plots.TRACTOR_COLOUR] + [plots.TRAILER_COLOUR] * scenario.robot.trailers
    bodies = PolyCollection(list(plots.rectangles(scenario, x[idx[0]])), facecolors=colours, edgecolors="black",
                            linewidths=0.5, alpha=0.75)
    ax.add_collection(bodies)
    obstacles = []
    for j, _ in _moving_items(scenario):
        artist = _obstacle_artist(scenario, j, float(t[idx[0]]), fc="0.55", ec="black", alpha=0.9)
        ax.add_patch(artist)
        obstacles.append((j, artist))
    ax.set_title(f"{scenario.name}: {scenario.robot.trailers}-trailer system among moving obstacles", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    q = len(scenario.ellipses)

    def draw(k: int) -> None:
        trail.set_data(x[: k + 1, 0], x[: k + 1, 1])
        bodies.set_verts(list(plots.rectangles(scenario, x[k])))
        ell, seg = obstacles_at(scenario.ellipse_array(), scenario.line_array(), scenario.motions, float(t[k]))
        for j, artist in obstacles:
            if j < q:
                artist.set_center(tuple(ell[j, :2]))
            else:
                artist.set_xy(seg[j - q].reshape(2, 2))
        clock.set_text(f"t = {t[k]:6.1f} s   v = {x[k, -2]:+.2f}   $\\omega$ = {x[k, -1]:+.2f}")

    return plots.write_frames(fig, path, idx, draw, fps=fps, progress=progress, desc=f"animating {scenario.name}",
                              dpi=dpi)
