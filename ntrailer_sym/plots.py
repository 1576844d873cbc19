"""Figures and animations of a run (matplotlib, Agg backend, nothing is displayed).

``write_figures`` writes the four kinds of figure of the paper's Figs. 3-11:

* ``trajectory``: workspace, ellipses, line segments, target, the tractor's path, and the
  bodies drawn as their protective rectangles (with clearances eps1, eps2) at regular
  intervals of the tractor's path length, plus the final configuration;
* ``velocities``: v and omega against time (Figs. 4a, 7a, 9a);
* ``controllers``: sigma1 and sigma2 against time (Figs. 4b, 7b, 9b), and below them the implied
  steering angle atan(l0 omega / v) against +-phi_max (not in the paper; see ``steering``);
* ``lyapunov``: L and L-dot against time, with -delta1 v^2 - delta2 omega^2 for
  comparison (Figs. 5, 10, 11).

``write_animation`` renders the train moving (GIF with Pillow, MP4 when ffmpeg exists).

Only the object-oriented API is used (``Figure`` + ``FigureCanvasAgg``), never pyplot,
so importing this module changes no global matplotlib state and needs no display.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import PolyCollection
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Polygon, Rectangle
from matplotlib.text import Text

from . import geometry, steering
from .integrate import Trajectory
from .scenario import Scenario

FORMATS = ("png", "svg", "pdf")
FIGURES = ("trajectory", "velocities", "controllers", "lyapunov")
TRACTOR_COLOUR = "tab:red"
TRAILER_COLOUR = "tab:blue"
V_COLOUR, W_COLOUR = "tab:blue", "tab:red"  # the paper's colours (Figs. 4, 7, 9)
L_COLOUR, LDOT_COLOUR = "tab:red", "tab:blue"  # the paper's colours (Figs. 5, 10, 11)


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def rectangles(scenario: Scenario, state: np.ndarray) -> np.ndarray:
    """(n+1, 4, 2) corners of every body's protective rectangle at one state."""
    rb = scenario.robot
    return geometry.body_rectangles(np.asarray(state, dtype=float), np.array(rb.lengths), rb.half_lengths,
                                    np.full(rb.trailers + 1, rb.half_width))


def snapshot_indices(scenario: Scenario, trajectory: Trajectory, count: int = 9) -> np.ndarray:
    """Record indices at ``count`` equal steps of the tractor's path length (first and last included).

    Path length rather than time, so that a long slow approach to the target does not pile
    every snapshot up at the end.
    """
    xy = trajectory.x[:, :2]
    if len(xy) < 2:
        return np.zeros(1, dtype=int)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    if s[-1] <= 0:
        return np.array([0, len(xy) - 1])
    idx = np.searchsorted(s, np.linspace(0.0, s[-1], count))
    idx = np.unique(np.clip(idx, 0, len(xy) - 1))
    if idx[-1] != len(xy) - 1:
        idx = np.append(idx, len(xy) - 1)
    return idx


def draw_scene(ax, scenario: Scenario) -> None:  # noqa: ANN001
    """Workspace boundary, ellipses, line segments, start and target on ``ax``."""
    eta1, eta2 = scenario.workspace
    ax.add_patch(Rectangle((-eta1, -eta2), 2 * eta1, 2 * eta2, fill=False, lw=1.5, ec="black",
                           label="workspace boundary"))
    for k, e in enumerate(scenario.ellipses):
        ax.add_patch(Ellipse(e.centre, 2 * e.semi_axes[0], 2 * e.semi_axes[1], fc="0.55", ec="black", lw=0.8,
                             alpha=0.9, label="elliptic obstacles" if k == 0 else None))
    for k, s in enumerate(scenario.lines):
        ax.plot([s.start[0], s.end[0]], [s.start[1], s.end[1]], color="black", lw=2.5, solid_capstyle="round",
                label="line obstacles" if k == 0 else None)
    tx, ty = scenario.target
    ax.add_patch(Circle((tx, ty), scenario.target_radius, fill=False, ec="tab:green", lw=1.2, ls="--"))
    ax.plot([tx], [ty], marker="*", ms=14, color="tab:green", ls="none", label="target")
    sx, sy = scenario.start_position
    ax.plot([sx], [sy], marker="o", ms=6, color="black", ls="none", label="start (tractor)")
    margin = 0.04 * max(eta1, eta2)
    ax.set_xlim(-eta1 - margin, eta1 + margin)
    ax.set_ylim(-eta2 - margin, eta2 + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("$z_1$ (units)")
    ax.set_ylabel("$z_2$ (units)")


def _body_polys(scenario: Scenario, state: np.ndarray) -> tuple[list, list]:
    rects = rectangles(scenario, state)
    colours = [TRACTOR_COLOUR] + [TRAILER_COLOUR] * scenario.robot.trailers
    return list(rects), colours


def draw_escape(ax, trajectory: Trajectory) -> None:  # noqa: ANN001
    """Escape runs: planned routes (dashed), sub-targets (x) and the switch points (diamonds)."""
    routes = trajectory.routes
    for k, (_, start, corners) in enumerate(routes):
        pts = np.array([start, *corners], dtype=float)
        ax.plot(pts[:, 0], pts[:, 1], color="tab:purple", lw=0.9, ls="--", alpha=0.8,
                label="planned route" + ("s (one per plan)" if len(routes) > 1 else "") if k == 0 else None)
    targets = ([trajectory.first_target] if trajectory.first_target else []) + [e.target for e in trajectory.events]
    if len(targets) > 1:
        xy = np.array(targets, dtype=float)
        ax.plot(xy[:-1, 0], xy[:-1, 1], "x", color="tab:purple", ms=7, ls="none", label="sub-targets of the legs")
    if trajectory.events:
        sw = trajectory.x[[e.record for e in trajectory.events], :2]
        ax.plot(sw[:, 0], sw[:, 1], "D", color="tab:orange", ms=4, ls="none", label="sub-target switches")


def trajectory_figure(scenario: Scenario, trajectory: Trajectory, *, snapshots: int = 9) -> Figure:
    eta1, eta2 = scenario.workspace
    axes_width = 6.4
    fig = _figure(axes_width + 3.4, axes_width * eta2 / eta1 + 1.3)
    ax = fig.add_subplot()
    draw_scene(ax, scenario)
    x = trajectory.x
    ax.plot(x[:, 0], x[:, 1], color=TRACTOR_COLOUR, lw=1.0, label="tractor path $(x_0, y_0)$")
    draw_escape(ax, trajectory)
    idx = snapshot_indices(scenario, trajectory, snapshots)
    for k in idx[:-1]:
        polys, colours = _body_polys(scenario, x[k])
        ax.add_collection(PolyCollection(polys, facecolors="none", edgecolors=colours, linewidths=0.7,
                                         alpha=0.65))
    polys, colours = _body_polys(scenario, x[-1])
    ax.add_collection(PolyCollection(polys, facecolors=colours, edgecolors="black",
                                     linewidths=0.6, alpha=0.8))
    # legend proxies for the bodies
    ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fill=False, ec=TRACTOR_COLOUR,
                         label="tractor (protective rectangle)"))
    ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fill=False, ec=TRAILER_COLOUR,
                         label="trailers (protective rectangles)"))
    ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc=TRAILER_COLOUR, ec="black", alpha=0.8,
                         label="final configuration (filled)"))
    n = scenario.robot.trailers
    ax.set_title(f"{scenario.name}: {n}-trailer system, outcome {trajectory.outcome} at t = {trajectory.t_end:.1f} s"
                 f"\nbodies drawn at {len(idx) - 1} equal steps of the tractor's path, and at the end",
                 fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    return fig


def velocities_figure(scenario: Scenario, trajectory: Trajectory) -> Figure:
    fig = _figure(7.0, 3.6)
    ax = fig.add_subplot()
    t, v, w = trajectory.t, trajectory.x[:, -2], trajectory.x[:, -1]
    ax.plot(t, v, color=V_COLOUR, lw=1.2, label="$v$ (units/s)")
    ax.plot(t, w, color=W_COLOUR, lw=1.2, label=r"$\omega$ (rad/s)")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.axhline(scenario.limits.v_max, color=V_COLOUR, lw=0.6, ls=":", label=r"$\pm v_{max}$")
    ax.axhline(-scenario.limits.v_max, color=V_COLOUR, lw=0.6, ls=":")
    ax.axhline(scenario.omega_max, color=W_COLOUR, lw=0.6, ls=":", label=r"$\pm v_{max}\tan\phi_{max}/\ell_0$")
    ax.axhline(-scenario.omega_max, color=W_COLOUR, lw=0.6, ls=":")
    ax.set_xlabel("time $t$ (s)")
    ax.set_ylabel("velocity")
    ax.set_title(f"{scenario.name}: translational and rotational velocities", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    return fig


def controllers_figure(scenario: Scenario, trajectory: Trajectory) -> Figure:
    """sigma1, sigma2 (top) and the implied steering angle atan(l0 omega / v) against +-phi_max (bottom)."""
    fig = _figure(7.0, 5.2)
    ax, steer = fig.subplots(2, 1, sharex=True, height_ratios=(3, 2))
    t = trajectory.t
    ax.plot(t, trajectory.sigma1, color=V_COLOUR, lw=1.2, label=r"$\sigma_1 = \dot v$ (units/s$^2$)")
    ax.plot(t, trajectory.sigma2, color=W_COLOUR, lw=1.2, label=r"$\sigma_2 = \dot\omega$ (rad/s$^2$)")
    ax.axhline(0.0, color="0.6", lw=0.6)
    ax.set_ylabel("acceleration")
    ax.set_title(f"{scenario.name}: nonlinear acceleration controllers (eq. 18)", fontsize=10)
    ax.legend(fontsize=8, loc="best")
    ax.grid(alpha=0.3)
    phi = np.degrees(steering.implied_steering_angle(trajectory.x[:, -2], trajectory.x[:, -1],
                                                     scenario.robot.tractor_length))
    phi_max = np.degrees(scenario.limits.phi_max)
    steer.plot(t, phi, color="black", lw=1.1, label=r"implied steering $\phi = \arctan(\ell_0\omega/v)$")
    steer.axhline(phi_max, color="tab:orange", lw=0.9, ls="--", label=rf"$\pm\phi_{{max}}$ = {phi_max:g} deg")
    steer.axhline(-phi_max, color="tab:orange", lw=0.9, ls="--")
    steer.set_ylim(-95, 95)
    steer.set_yticks([-90, -45, 0, 45, 90])
    steer.set_xlabel("time $t$ (s)")
    steer.set_ylabel(r"$\phi$ (deg)")
    steer.legend(fontsize=8, loc="best")
    steer.grid(alpha=0.3)
    return fig


def lyapunov_figure(scenario: Scenario, trajectory: Trajectory) -> Figure:
    fig = _figure(7.0, 5.2)
    top, bottom = fig.subplots(2, 1, sharex=True)
    t = trajectory.t
    top.plot(t, trajectory.lyapunov, color=L_COLOUR, lw=1.3, label=r"$L(\mathbf{x})$")
    top.set_ylabel(r"$L$ (units$^2$)")
    if np.all(trajectory.lyapunov > 0):
        top.set_yscale("log")
    top.legend(fontsize=8)
    top.grid(alpha=0.3)
    top.set_title(f"{scenario.name}: Lyapunov function and its time derivative", fontsize=10)
    d1, d2 = scenario.control.delta1, scenario.control.delta2
    ident = -d1 * trajectory.x[:, -2] ** 2 - d2 * trajectory.x[:, -1] ** 2
    bottom.plot(t, trajectory.lyapunov_dot, color=LDOT_COLOUR, lw=1.3,
                label=r"$\dot L = \nabla L\cdot\dot{\mathbf{x}}$")
    bottom.plot(t, ident, color="black", lw=0.8, ls="--",
                label=rf"$-\delta_1 v^2 - \delta_2\omega^2$ ($\delta_1$={d1:g}, $\delta_2$={d2:g})")
    bottom.set_xlabel("time $t$ (s)")
    bottom.set_ylabel(r"$\dot L$ (units$^2$/s)")
    bottom.legend(fontsize=8)
    bottom.grid(alpha=0.3)
    return fig


def save_figures(makers: dict[str, Callable], scenario, trajectory, out_dir: Path, fmt: str = "png", *,  # noqa: ANN001
                 dpi: int = 130) -> list[Path]:
    """``maker(scenario, trajectory)`` of each entry as ``out_dir/<name>.<fmt>``, in order."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for name, maker in makers.items():
        path = out_dir / f"{name}.{fmt}"
        maker(scenario, trajectory).savefig(path, format=fmt, dpi=dpi)
        written.append(path)
    return written


def write_figures(scenario: Scenario, trajectory: Trajectory, out_dir: Path, fmt: str = "png", *,
                  dpi: int = 130) -> list[Path]:
    """Write trajectory, velocities, controllers and lyapunov figures as ``out_dir/<name>.<fmt>``."""
    makers = {"trajectory": trajectory_figure, "velocities": velocities_figure,
              "controllers": controllers_figure, "lyapunov": lyapunov_figure}
    return save_figures({name: makers[name] for name in FIGURES}, scenario, trajectory, out_dir, fmt, dpi=dpi)


# ----------------------------------------------------------------------------- animation
class _Progress:
    """tqdm when installed, else a plain counter on stderr."""

    def __init__(self, total: int, enabled: bool, desc: str) -> None:
        self.total, self.enabled, self.desc, self.count = total, enabled, desc, 0
        self.bar = None
        if enabled:
            try:
                from tqdm import tqdm
                self.bar = tqdm(total=total, desc=desc, unit="frame", file=sys.stderr)
            except ImportError:
                self.bar = None

    def update(self) -> None:
        self.count += 1
        if not self.enabled:
            return
        if self.bar is not None:
            self.bar.update(1)
        else:
            print(f"\r{self.desc}: frame {self.count}/{self.total}", end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled:
            print(file=sys.stderr)


def frame_indices(trajectory: Trajectory, fps: int, max_frames: int, speedup: float | None,
                  path_fraction: float = 0.995) -> np.ndarray:
    """Record indices of the frames: uniform in time, at most ``max_frames``, last record included.

    The LbCS approaches the target exponentially, so the last part of a run is a long crawl over
    a few centimetres: frames stop once the tractor has covered ``path_fraction`` of its path,
    and the final record is appended (the on-screen clock shows the true time).
    """
    t = trajectory.t
    if len(t) < 2:
        return np.zeros(1, dtype=int)
    xy = trajectory.x[:, :2]
    s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
    cut = int(np.searchsorted(s, path_fraction * s[-1])) if s[-1] > 0 else len(t) - 1
    t_end = t[min(max(cut, 1), len(t) - 1)]
    duration = float(t_end - t[0])
    if speedup is None:
        frames = max_frames
    else:
        frames = int(min(max_frames, max(2, np.ceil(duration / speedup * fps))))
    frames = max(2, min(frames, len(t)))
    times = np.linspace(t[0], t_end, frames - 1)
    idx = np.clip(np.searchsorted(t, times), 0, len(t) - 1)
    return np.unique(np.append(idx, len(t) - 1))


def animation_filename(stem: str = "animation") -> str:
    """``animation.mp4`` where ffmpeg is on PATH, else ``animation.gif``."""
    return f"{stem}.mp4" if shutil.which("ffmpeg") else f"{stem}.gif"


def animation_canvas(scene: Scenario) -> tuple[Figure, Axes, Text]:
    """An animation's figure, its axes with ``scene`` drawn, and the clock text in the corner."""
    eta1, eta2 = scene.workspace
    fig = _figure(6.4, max(3.5, 6.0 * eta2 / eta1))
    ax = fig.add_subplot()
    draw_scene(ax, scene)
    clock = ax.text(0.02, 0.98, "", transform=ax.transAxes, va="top", ha="left", fontsize=9,
                    bbox={"fc": "white", "ec": "0.7", "alpha": 0.85})
    return fig, ax, clock


def write_frames(fig: Figure, path: Path, frames: np.ndarray, draw: Callable[[int], None], *, fps: int,
                 progress: bool, desc: str, dpi: int) -> Path:
    """Render ``draw(k)`` for each record k of ``frames`` into ``path``: MP4 with ffmpeg when the
    path asks for it and ffmpeg is on PATH, else a GIF with Pillow. Returns the path written."""
    from matplotlib.animation import FFMpegWriter, PillowWriter

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".mp4" and shutil.which("ffmpeg"):
        writer = FFMpegWriter(fps=fps, bitrate=1800)
    else:
        if path.suffix.lower() != ".gif":
            path = path.with_suffix(".gif")
        writer = PillowWriter(fps=fps)
    bar = _Progress(len(frames), progress, desc)
    try:
        with writer.saving(fig, str(path), dpi=dpi):
            for k in frames:
                draw(int(k))
                writer.grab_frame()
                bar.update()
    finally:
        bar.close()
    return path


def write_animation(scenario: Scenario, trajectory: Trajectory, path: Path, *, progress: bool = True,
                    fps: int = 20, max_frames: int = 240, speedup: float | None = None, dpi: int = 80) -> Path:
    """Animate the train along its trajectory; returns the path written.

    A ``.mp4`` path is written with ffmpeg when ``shutil.which("ffmpeg")`` finds it;
    otherwise (and for any other suffix) a GIF is written with Pillow, and a requested
    ``.mp4`` becomes ``.gif`` (``animation_filename()`` picks the suffix for you). Frames are
    uniform in simulated time up to the end of the motion (``frame_indices``), ``max_frames`` at
    most (``speedup`` = simulated seconds per real second; default: ``max_frames`` frames).
    Progress: a tqdm bar on stderr when tqdm is installed, else a frame counter.
    """
    fig, ax, clock = animation_canvas(scenario)
    x = trajectory.x
    idx = frame_indices(trajectory, fps, max_frames, speedup)
    (trail,) = ax.plot([], [], color=TRACTOR_COLOUR, lw=1.0, label="tractor path")
    draw_escape(ax, trajectory)
    # escape: the current leg's sub-target, moved at every switch event
    leg_targets = [trajectory.first_target] + [e.target for e in trajectory.events] if trajectory.first_target else []
    leg_starts = trajectory.leg_starts()
    (aim,) = ax.plot([], [], marker="*", ms=11, color="tab:purple", ls="none", label="current sub-target")
    polys, colours = _body_polys(scenario, x[idx[0]])
    bodies = PolyCollection(polys, facecolors=colours, edgecolors="black", linewidths=0.5, alpha=0.75)
    ax.add_collection(bodies)
    ax.set_title(f"{scenario.name}: {scenario.robot.trailers}-trailer system", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)

    def draw(k: int) -> None:
        trail.set_data(x[: k + 1, 0], x[: k + 1, 1])
        if leg_targets:
            leg = int(np.searchsorted(leg_starts, k, side="right")) - 1
            aim.set_data([leg_targets[leg][0]], [leg_targets[leg][1]])
        polys, _ = _body_polys(scenario, x[k])
        bodies.set_verts(polys)
        clock.set_text(f"t = {trajectory.t[k]:6.1f} s   v = {x[k, -2]:+.2f}   "
                       f"$\\omega$ = {x[k, -1]:+.2f}"
                       + (f"   leg {leg + 1}/{len(leg_targets)}" if leg_targets else ""))

    return write_frames(fig, path, idx, draw, fps=fps, progress=progress, desc=f"animating {scenario.name}", dpi=dpi)
