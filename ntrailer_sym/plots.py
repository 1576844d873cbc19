"""Figures and animations of a run of any scene (matplotlib, Agg backend, nothing is displayed).

``write_figures`` writes the paper's kinds of figure (Figs. 3-11):

* ``trajectory``: workspace, obstacles, every train's start (circle) and target (star and radius),
  its tractor's path, and its bodies as their protective rectangles (with clearances eps1, eps2)
  at snapshots over the whole run, plus the final configuration. Obstacles that move are drawn
  where they are at each snapshot's time (outline coloured by time, dotted path); one train among
  static obstacles is drawn at equal steps of its path length (a slow final approach would pile
  time steps up at the target), everything else at equal steps of time (the same times for every
  train and obstacle, so that positions at one time can be compared);
* ``velocities``: v and omega of every train against time (Figs. 4a, 7a, 9a);
* ``controllers`` (one train): sigma1 and sigma2 against time (Figs. 4b, 7b, 9b), and the implied
  steering angle atan(l0 omega / v) against +-phi_max (not in the paper; see ``steering``);
* ``lyapunov``: L and L-dot against time with the derived L-dot expression (``verify.ldot_identity``;
  Figs. 5, 10, 11), and dL/dt where obstacles move.

``write_animation`` renders every train and moving obstacle (GIF with Pillow, MP4 when ffmpeg exists).

Only the object-oriented API is used (``Figure`` + ``FigureCanvasAgg``), never pyplot,
so importing this module changes no global matplotlib state and needs no display.
"""

from __future__ import annotations

import shutil
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import colormaps
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.cm import ScalarMappable
from matplotlib.collections import PolyCollection
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Ellipse, Polygon, Rectangle
from matplotlib.text import Text

from . import steering, verify
from .scenario.motion import displacement, obstacles_at
from .trajectory import Trajectory

FORMATS = ("png", "svg", "pdf")
FIGURES = ("trajectory", "velocities", "controllers", "lyapunov")  # controllers: one-train runs only
TRACTOR_COLOUR = "tab:red"
TRAILER_COLOUR = "tab:blue"
TRAIN_COLOURS = ("tab:red", "tab:blue", "tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive")
V_COLOUR, W_COLOUR = "tab:blue", "tab:red"  # the paper's colours (Figs. 4, 7, 9)
L_COLOUR, LDOT_COLOUR = "tab:red", "tab:blue"  # the paper's colours (Figs. 5, 10, 11)
MOVING_COLOUR = "0.35"
TIME_MAP = "viridis"


def _figure(width: float, height: float) -> Figure:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _trains(scenario: Any) -> list:
    return [scenario.train_scenario(k) for k in range(len(scenario.trains))]


def _names(scenario: Any) -> list[str]:
    return [str(getattr(t, "name", "") or f"train {k + 1}") for k, t in enumerate(scenario.trains)]


def _motions(scenario: Any) -> tuple:
    return tuple(scenario.motions) or (None,) * (len(scenario.ellipses) + len(scenario.lines))


def _moving_items(scenario: Any) -> list[int]:
    return [k for k, mo in enumerate(_motions(scenario)) if mo is not None]


def rectangles(train: Any, state: np.ndarray) -> np.ndarray:
    """(n+1, 4, 2) corners of every body's protective rectangle of one train at one state."""
    return verify.body_rectangles(train, state)


def _body_colours(scenario: Any, a: int) -> list:
    n = scenario.train_scenario(a).robot.trailers
    if len(scenario.trains) == 1:
        return [TRACTOR_COLOUR] + [TRAILER_COLOUR] * n
    return [TRAIN_COLOURS[a % len(TRAIN_COLOURS)]] * (n + 1)


def snapshot_indices(scenario: Any, trajectory: Trajectory, count: int = 9) -> np.ndarray:
    """Record indices of the snapshots over the whole run (first and last included): equal steps of
    the tractor's path length for one train among static obstacles, equal steps of time otherwise."""
    t = trajectory.t
    if len(t) < 2:
        return np.zeros(1, dtype=int)
    if len(scenario.trains) == 1 and not _moving_items(scenario):
        xy = trajectory.x[:, :2]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        if s[-1] <= 0:
            return np.array([0, len(xy) - 1])
        idx = np.searchsorted(s, np.linspace(0.0, s[-1], count))
    else:
        idx = np.searchsorted(t, np.linspace(t[0], t[-1], count))
    idx = np.unique(np.clip(idx, 0, len(t) - 1))
    return idx if idx[-1] == len(t) - 1 else np.append(idx, len(t) - 1)


def _obstacle_artist(scenario: Any, k: int, t: float, **style: Any):  # noqa: ANN202
    """Obstacle k (ellipses, then segments) where it is at time t."""
    q = len(scenario.ellipses)
    ell, seg = obstacles_at(scenario.ellipse_array(), scenario.line_array(), _motions(scenario), t)
    if k < q:
        o1, o2, a, b = ell[k]
        return Ellipse((o1, o2), 2 * a, 2 * b, **style)
    colour = style.pop("ec", "black")
    for key in ("fc", "fill", "lw"):
        style.pop(key, None)
    return Polygon(seg[k - q].reshape(2, 2), closed=False, fill=False, ec=colour, lw=2.5, **style)


def draw_scene(ax, scenario: Any, t: float | None = 0.0) -> None:  # noqa: ANN001
    """Workspace boundary, obstacles (moving ones where they are at time ``t``; None: left out), and
    every train's start and target on ``ax``."""
    eta1, eta2 = scenario.workspace
    ax.add_patch(Rectangle((-eta1, -eta2), 2 * eta1, 2 * eta2, fill=False, lw=1.5, ec="black",
                           label="workspace boundary"))
    moving_k = set(_moving_items(scenario))
    q = len(scenario.ellipses)
    for k in range(q + len(scenario.lines)):
        if k in moving_k and t is None:
            continue
        first = k == 0 if k < q else k == q
        label = ("elliptic obstacles" if k < q else "line obstacles") if first and k not in moving_k else None
        style = {"fc": "0.55", "ec": "black", "lw": 0.8, "alpha": 0.9} if k < q else {"ec": "black"}
        ax.add_patch(_obstacle_artist(scenario, k, 0.0 if t is None else t, label=label, **style))
    several = len(scenario.trains) > 1
    for a, (train, name) in enumerate(zip(_trains(scenario), _names(scenario))):
        colour = TRAIN_COLOURS[a % len(TRAIN_COLOURS)] if several else "tab:green"
        tx, ty = train.target
        ax.add_patch(Circle((tx, ty), train.target_radius, fill=False, ec=colour, lw=1.2, ls="--"))
        ax.plot([tx], [ty], marker="*", ms=14, color=colour, ls="none",
                label=f"{name}: target" if several else "target")
        sx, sy = train.start_position
        ax.plot([sx], [sy], marker="o", ms=6, mfc="white" if several else "black", mec=colour if several else "black",
                ls="none", label=f"{name}: start (tractor)" if several else "start (tractor)")
    margin = 0.04 * max(eta1, eta2)
    ax.set_xlim(-eta1 - margin, eta1 + margin)
    ax.set_ylim(-eta2 - margin, eta2 + margin)
    ax.set_aspect("equal")
    ax.set_xlabel("$z_1$ (units)")
    ax.set_ylabel("$z_2$ (units)")


def _draw_paths(ax, scenario: Any, t_end: float) -> None:  # noqa: ANN001
    """Each moving obstacle's path (dotted) over [0, t_end]."""
    q = len(scenario.ellipses)
    ts = np.linspace(0.0, t_end, 400)
    motions = _motions(scenario)
    for n, k in enumerate(_moving_items(scenario)):
        mo = motions[k]
        d = displacement(mo, np.unique(np.concatenate([ts, [t for t in mo.times if t <= t_end]])))
        ref = scenario.ellipses[k].centre if k < q else scenario.lines[k - q].start
        ax.plot(ref[0] + d[:, 0], ref[1] + d[:, 1], ls=":", color=MOVING_COLOUR, lw=1.0,
                label="moving obstacles' paths" if n == 0 else None)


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


def trajectory_figure(scenario: Any, trajectory: Trajectory, *, snapshots: int = 9) -> Figure:
    eta1, eta2 = scenario.workspace
    axes_width = 6.4
    fig = _figure(axes_width + 3.8, axes_width * eta2 / eta1 + 1.3)
    ax = fig.add_subplot()
    draw_scene(ax, scenario, t=None)
    t = trajectory.t
    moving_k = _moving_items(scenario)
    several = len(scenario.trains) > 1
    _draw_paths(ax, scenario, float(t[-1]))
    draw_escape(ax, trajectory)
    idx = snapshot_indices(scenario, trajectory, snapshots)
    cmap, norm = colormaps[TIME_MAP], Normalize(0.0, max(float(t[-1]), 1e-9))
    by_time = bool(moving_k) and not several  # one train among moving obstacles: one colour per time
    for a, (train, name) in enumerate(zip(_trains(scenario), _names(scenario))):
        xa = trajectory.train_states(a)
        colours = _body_colours(scenario, a)
        ax.plot(xa[:, 0], xa[:, 1], color=colours[0], lw=1.0,
                label=f"{name}: tractor path" if several else "tractor path $(x_0, y_0)$")
        for k in idx[:-1]:
            edge = [cmap(norm(t[k]))] if by_time else colours
            ax.add_collection(PolyCollection(list(rectangles(train, xa[k])), facecolors="none", edgecolors=edge,
                                             linewidths=0.7, alpha=0.7))
        ax.add_collection(PolyCollection(list(rectangles(train, xa[-1])), facecolors=colours, edgecolors="black",
                                         linewidths=0.6, alpha=0.8))
    for k in idx[:-1]:
        for j in moving_k:
            ax.add_patch(_obstacle_artist(scenario, j, float(t[k]), fill=False, ec=cmap(norm(t[k])), lw=1.0))
    for n, j in enumerate(moving_k):
        ax.add_patch(_obstacle_artist(scenario, j, float(t[-1]), fc="0.55", ec="black", alpha=0.9,
                                      label="moving obstacles at the end" if n == 0 else None))
    if moving_k:
        fig.colorbar(ScalarMappable(norm=norm, cmap=cmap), ax=ax, label="time $t$ (s) of the outlines",
                     shrink=0.6, location="bottom")
    if not several:
        ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fill=False, ec=TRACTOR_COLOUR,
                             label="tractor (protective rectangle)"))
        ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fill=False, ec=TRAILER_COLOUR,
                             label="trailers (protective rectangles)"))
    ax.add_patch(Polygon(np.zeros((4, 2)), closed=True, fc="0.6", ec="black", alpha=0.8,
                         label="final configuration (filled)"))
    what = (f"{len(scenario.trains)} trains" if several
            else f"{scenario.train_scenario(0).robot.trailers}-trailer system")
    steps = "equal time steps (the same times for everything)" if (several or moving_k) else \
        "equal steps of the tractor's path"
    ax.set_title(f"{scenario.name}: {what}{' among moving obstacles' if moving_k else ''}, outcome "
                 f"{trajectory.outcome} at t = {trajectory.t_end:.1f} s\nbodies drawn at {len(idx) - 1} {steps}, "
                 "and at the end", fontsize=10)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, framealpha=0.9)
    return fig


def velocities_figure(scenario: Any, trajectory: Trajectory) -> Figure:
    t = trajectory.t
    if len(scenario.trains) == 1:
        train = scenario.train_scenario(0)
        fig = _figure(7.0, 3.6)
        ax = fig.add_subplot()
        v, w = trajectory.x[:, -2], trajectory.x[:, -1]
        ax.plot(t, v, color=V_COLOUR, lw=1.2, label="$v$ (units/s)")
        ax.plot(t, w, color=W_COLOUR, lw=1.2, label=r"$\omega$ (rad/s)")
        ax.axhline(0.0, color="0.6", lw=0.6)
        for sign in (1, -1):
            ax.axhline(sign * train.limits.v_max, color=V_COLOUR, lw=0.6, ls=":",
                       label=r"$\pm v_{max}$" if sign > 0 else None)
            ax.axhline(sign * train.omega_max, color=W_COLOUR, lw=0.6, ls=":",
                       label=r"$\pm v_{max}\tan\phi_{max}/\ell_0$" if sign > 0 else None)
        ax.set_xlabel("time $t$ (s)")
        ax.set_ylabel("velocity")
        axes = [ax]
    else:
        fig = _figure(7.0, 4.2)
        top, bottom = fig.subplots(2, 1, sharex=True)
        for a, name in enumerate(_names(scenario)):
            xa = trajectory.train_states(a)
            colour = TRAIN_COLOURS[a % len(TRAIN_COLOURS)]
            top.plot(t, xa[:, -2], color=colour, lw=1.1, label=name)
            bottom.plot(t, xa[:, -1], color=colour, lw=1.1, label=name)
        top.set_ylabel("$v$ (units/s)")
        bottom.set_ylabel(r"$\omega$ (rad/s)")
        bottom.set_xlabel("time $t$ (s)")
        axes = [top, bottom]
    axes[0].set_title(f"{scenario.name}: translational and rotational velocities", fontsize=10)
    for ax in axes:
        ax.legend(fontsize=8, loc="best")
        ax.grid(alpha=0.3)
    return fig


def controllers_figure(scenario: Any, trajectory: Trajectory) -> Figure:
    """sigma1, sigma2 (top) and the implied steering angle atan(l0 omega / v) against +-phi_max (bottom)."""
    train = scenario.train_scenario(0)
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
                                                     train.robot.tractor_length))
    phi_max = np.degrees(train.limits.phi_max)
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


def lyapunov_figure(scenario: Any, trajectory: Trajectory) -> Figure:
    timed = trajectory.lyapunov_t is not None
    fig = _figure(7.0, 6.6 if timed else 5.2)
    axes = fig.subplots(3 if timed else 2, 1, sharex=True)
    top, mid = axes[0], axes[1]
    t = trajectory.t
    top.plot(t, trajectory.lyapunov, color=L_COLOUR, lw=1.3,
             label=r"$L(\mathbf{x}, t)$" if timed else r"$L(\mathbf{x})$")
    top.set_ylabel(r"$L$ (units$^2$)")
    if np.all(trajectory.lyapunov > 0):
        top.set_yscale("log")
    top.set_title(f"{scenario.name}: Lyapunov function and its time derivative"
                  + (", and dL/dt" if timed else ""), fontsize=10)
    mid.plot(t, trajectory.lyapunov_dot, color=LDOT_COLOUR, lw=1.3,
             label=r"$\dot L = \nabla L\cdot\dot{\mathbf{x}}$" + (r" $+ \partial L/\partial t$" if timed else ""))
    if len(scenario.trains) == 1:
        c = scenario.train_scenario(0).control
        derived = rf"$-\delta_1 v^2 - \delta_2\omega^2$ ($\delta_1$={c.delta1:g}, $\delta_2$={c.delta2:g})"
    else:
        derived = r"$\sum_a(-\delta_{1a} v_a^2 - \delta_{2a}\omega_a^2)$"
    if timed:
        mc = scenario.motion_control
        derived += rf" $+L_t-\kappa L_t^+|u|^2/(|u|^2+\epsilon^2)$ ($\kappa$={mc.kappa:g}, $\epsilon$={mc.eps:g})"
        mid.set_yscale("symlog", linthresh=1.0)
    mid.plot(t, verify.ldot_identity(scenario, trajectory), color="black", lw=0.8, ls="--", label=derived)
    mid.set_ylabel(r"$\dot L$ (units$^2$/s)")
    if timed:
        bottom = axes[2]
        bottom.plot(t, trajectory.lyapunov_t, color="tab:purple", lw=1.2,
                    label=r"$\partial L/\partial t$ (obstacle motion)")
        bottom.set_yscale("symlog", linthresh=1.0)
        bottom.set_ylabel(r"$\partial L/\partial t$")
    axes[-1].set_xlabel("time $t$ (s)")
    for ax in axes:
        ax.legend(fontsize=7 if timed else 8)
        ax.grid(alpha=0.3)
    return fig


def save_figures(makers: dict[str, Callable], scenario: Any, trajectory: Trajectory, out_dir: Path,
                 fmt: str = "png", *, dpi: int = 130) -> list[Path]:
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


def figure_names(trajectory: Trajectory) -> tuple[str, ...]:
    """The figures a run gets: ``controllers`` where the run records sigma1 and sigma2 (one train)."""
    return tuple(n for n in FIGURES if n != "controllers" or trajectory.sigma1 is not None)


def write_figures(scenario: Any, trajectory: Trajectory, out_dir: Path, fmt: str = "png", *,
                  dpi: int = 130) -> list[Path]:
    """Write the figures of ``figure_names`` as ``out_dir/<name>.<fmt>``."""
    makers = {"trajectory": trajectory_figure, "velocities": velocities_figure,
              "controllers": controllers_figure, "lyapunov": lyapunov_figure}
    return save_figures({name: makers[name] for name in figure_names(trajectory)}, scenario, trajectory, out_dir,
                        fmt, dpi=dpi)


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
    a few centimetres: frames stop once every tractor has covered ``path_fraction`` of its path,
    and the final record is appended (the on-screen clock shows the true time).
    """
    t = trajectory.t
    if len(t) < 2:
        return np.zeros(1, dtype=int)
    cut = 1
    for a in range(len(trajectory.variant.trains)):
        xy = trajectory.train_states(a)[:, :2]
        s = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))])
        cut = max(cut, int(np.searchsorted(s, path_fraction * s[-1])) if s[-1] > 0 else len(t) - 1)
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


def animation_canvas(scene: Any) -> tuple[Figure, Axes, Text]:
    """An animation's figure, its axes with ``scene`` drawn (without its moving obstacles), and the
    clock text in the corner."""
    eta1, eta2 = scene.workspace
    fig = _figure(6.4, max(3.5, 6.0 * eta2 / eta1))
    ax = fig.add_subplot()
    draw_scene(ax, scene, t=None)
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


def write_animation(scenario: Any, trajectory: Trajectory, path: Path, *, progress: bool = True,
                    fps: int = 20, max_frames: int = 240, speedup: float | None = None, dpi: int = 80) -> Path:
    """Animate every train and moving obstacle along the run; returns the path written.

    A ``.mp4`` path is written with ffmpeg when ``shutil.which("ffmpeg")`` finds it;
    otherwise (and for any other suffix) a GIF is written with Pillow, and a requested
    ``.mp4`` becomes ``.gif`` (``animation_filename()`` picks the suffix for you). Frames are
    uniform in simulated time up to the end of the motion (``frame_indices``), ``max_frames`` at
    most (``speedup`` = simulated seconds per real second; default: ``max_frames`` frames).
    Progress: a tqdm bar on stderr when tqdm is installed, else a frame counter.
    """
    fig, ax, clock = animation_canvas(scenario)
    t = trajectory.t
    idx = frame_indices(trajectory, fps, max_frames, speedup)
    _draw_paths(ax, scenario, float(t[-1]))
    draw_escape(ax, trajectory)
    # escape: the current leg's sub-target, moved at every switch event
    leg_targets = [trajectory.first_target] + [e.target for e in trajectory.events] if trajectory.first_target else []
    leg_starts = trajectory.leg_starts()
    (aim,) = ax.plot([], [], marker="*", ms=11, color="tab:purple", ls="none", label="current sub-target")
    trains = _trains(scenario)
    several = len(trains) > 1
    artists = []
    for a, name in enumerate(_names(scenario)):
        colours = _body_colours(scenario, a)
        (trail,) = ax.plot([], [], color=colours[0], lw=1.0, label=f"{name}: path" if several else "tractor path")
        bodies = PolyCollection(list(rectangles(trains[a], trajectory.train_states(a)[idx[0]])), facecolors=colours,
                                edgecolors="black", linewidths=0.5, alpha=0.75)
        ax.add_collection(bodies)
        artists.append((trail, bodies))
    obstacles = []
    for j in _moving_items(scenario):
        artist = _obstacle_artist(scenario, j, float(t[idx[0]]), fc="0.55", ec="black", alpha=0.9)
        ax.add_patch(artist)
        obstacles.append((j, artist))
    what = f"{len(trains)} trains" if several else f"{trains[0].robot.trailers}-trailer system"
    ax.set_title(f"{scenario.name}: {what}{' among moving obstacles' if obstacles else ''}", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.85)
    q = len(scenario.ellipses)

    def draw(k: int) -> None:
        for a, (trail, bodies) in enumerate(artists):
            xa = trajectory.train_states(a)
            trail.set_data(xa[: k + 1, 0], xa[: k + 1, 1])
            bodies.set_verts(list(rectangles(trains[a], xa[k])))
        if obstacles:
            ell, seg = obstacles_at(scenario.ellipse_array(), scenario.line_array(), _motions(scenario),
                                           float(t[k]))
            for j, artist in obstacles:
                if j < q:
                    artist.set_center(tuple(ell[j, :2]))
                else:
                    artist.set_xy(seg[j - q].reshape(2, 2))
        text = f"t = {t[k]:6.1f} s"
        if not several:
            x = trajectory.x
            text += f"   v = {x[k, -2]:+.2f}   $\\omega$ = {x[k, -1]:+.2f}"
        if leg_targets:
            leg = int(np.searchsorted(leg_starts, k, side="right")) - 1
            aim.set_data([leg_targets[leg][0]], [leg_targets[leg][1]])
            text += f"   leg {leg + 1}/{len(leg_targets)}"
        clock.set_text(text)

    return write_frames(fig, path, idx, draw, fps=fps, progress=progress, desc=f"animating {scenario.name}", dpi=dpi)
