"""Summary plots of a results table: the success map over two parameters and the
histogram of the time to converge.

Both take rows as read back from a table (strings, as ``results.read_results`` gives
them), so sweeps, tune trials and the fields benchmark plot their tables the same way.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np

OUTCOME_COLOURS = {"left-domain": "#d62728", "stalled": "#ff7f0e", "timeout": "#7f7f7f", "no-route": "#9467bd",
                   "error": "#000000"}


def to_float(text: str | None) -> float | None:
    """A table cell as a finite float, or None."""
    try:
        v = float(text)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def _pyplot():  # noqa: ANN202
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def success_map(rows: list[dict], x_axis: str | None, y_axis: str | None, path: Path, *,
                log_axes: set[str] = frozenset(), dpi: int = 110) -> Path:
    """Outcome of every run over two parameters (square markers; converged runs shaded by
    their time to converge; where several runs share a point, the majority outcome and the
    median time); a single row of markers without ``y_axis``."""
    plt = _pyplot()
    from matplotlib.lines import Line2D

    fig, ax = plt.subplots(figsize=(7, 5.5))
    if x_axis is None:
        ax.text(0.5, 0.5, "no numeric axis varies in this sweep", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    else:
        cells: dict[tuple[float, float], list[dict]] = {}
        for r in rows:
            key = (to_float(r[x_axis]), to_float(r[y_axis]) if y_axis else 0.0)
            cells.setdefault(key, []).append(r)
        aggregated = any(len(v) > 1 for v in cells.values())
        xs, ys, outs, shade = [], [], [], []
        for (x, y), members in cells.items():
            outcome = Counter(m["outcome"] for m in members).most_common(1)[0][0]
            times = [t for t in (to_float(m.get("time_to_converge")) for m in members if m["outcome"] == "converged")
                     if t is not None]
            xs.append(x)
            ys.append(y)
            outs.append(outcome)
            shade.append(float(np.median(times)) if times and outcome == "converged" else np.nan)
        xs_a, ys_a, shade_a = np.array(xs), np.array(ys), np.array(shade)
        size = float(np.clip(30000.0 / max(len(xs), 1), 12, 400))
        conv = np.array([o == "converged" for o in outs])
        handles = []
        if conv.any():
            from matplotlib.colors import LinearSegmentedColormap

            greens = LinearSegmentedColormap.from_list("converged", plt.get_cmap("Greens")(np.linspace(0.3, 1.0, 64)))
            sc = ax.scatter(xs_a[conv], ys_a[conv], c=shade_a[conv], cmap=greens, s=size, marker="s",
                            edgecolors="none")
            fig.colorbar(sc, ax=ax, label="converged: time to converge (s)" + (", median" if aggregated else ""))
            handles.append(Line2D([], [], marker="s", ls="", color=greens(0.5), label="converged"))
        for outcome, colour in OUTCOME_COLOURS.items():
            sel = np.array([o == outcome for o in outs])
            if sel.any():
                ax.scatter(xs_a[sel], ys_a[sel], color=colour, s=size, marker="x" if outcome == "error" else "s",
                           edgecolors="none" if outcome != "error" else None)
                handles.append(Line2D([], [], marker="x" if outcome == "error" else "s", ls="", color=colour,
                                      label=outcome))
        ax.legend(handles=handles, loc="best", fontsize=8, framealpha=0.8)
        ax.set_xlabel(x_axis)
        if x_axis in log_axes:
            ax.set_xscale("log")
        if y_axis:
            ax.set_ylabel(y_axis)
            if y_axis in log_axes:
                ax.set_yscale("log")
        else:
            ax.set_yticks([])
        title = "success map"
        if aggregated:
            title += " (majority outcome over the other axes)"
        ax.set_title(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def histogram_figure(times: list[float], total: int):  # noqa: ANN201 - a matplotlib Figure
    """The figure of ``time_histogram``; its y axis counts runs, so its ticks are whole numbers."""
    from matplotlib.ticker import MaxNLocator

    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    if times:
        ax.hist(times, bins=int(np.clip(np.sqrt(len(times)), 5, 40)), color="#2a788e", edgecolor="white")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.set_xlabel("time to converge (s)")
        ax.set_ylabel("runs")
        ax.set_title(f"time to converge, {len(times)} converged of {total} runs", fontsize=10)
    else:
        ax.text(0.5, 0.5, "no converged runs", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    fig.tight_layout()
    return fig


def time_histogram(times: list[float], total: int, path: Path, *, dpi: int = 110) -> Path:
    """Histogram of the time to converge of the converged runs (``total``: all runs)."""
    fig = histogram_figure(times, total)
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    return path
