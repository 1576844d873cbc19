"""``ntrailer sweep --summary DIR``: counts per outcome and the summary plots of a sweep folder."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import SweepError
from .plots import success_map, time_histogram, to_float
from .results import OUTCOMES_ALL, read_json, read_results

MANIFEST = "sweep.json"
SUCCESS_MAP = "success_map.png"
HISTOGRAM = "time_to_converge_hist.png"


def summarize(out_dir: str | Path, x_axis: str | None = None, y_axis: str | None = None, *,
              echo: bool = True) -> dict:
    """Counts per outcome (printed), success_map.png over two axes (outcome colour, time to
    converge as shade for converged runs) and time_to_converge_hist.png in ``out_dir``."""
    out_dir = Path(out_dir)
    header, rows = read_results(out_dir)
    manifest = read_json(out_dir / MANIFEST)
    axes_info = [a for a in manifest.get("axes", []) if isinstance(a, dict) and "field" in a]
    if header and "outcome" in header:
        axis_fields = header[1: header.index("outcome")]
    else:
        axis_fields = [a["field"] for a in axes_info]
    log_axes = {a["field"] for a in axes_info if a.get("log")}
    counts = {k: 0 for k in OUTCOMES_ALL}
    for row in rows:
        counts[row.get("outcome", "error")] = counts.get(row.get("outcome", "error"), 0) + 1
    ttc = [v for v in (to_float(r.get("time_to_converge")) for r in rows if r.get("outcome") == "converged")
           if v is not None]
    numeric = [f for f in axis_fields
               if rows and all(to_float(r[f]) is not None for r in rows) and len({r[f] for r in rows}) > 1]
    for name, value in (("--x-axis", x_axis), ("--y-axis", y_axis)):
        if value is not None and value not in axis_fields:
            raise SweepError(f"{out_dir}: {name}: {value!r} is not an axis of this sweep "
                             f"(axes: {', '.join(axis_fields) or 'none'})")
        if value is not None and value not in numeric:
            raise SweepError(f"{out_dir}: {name}: {value!r} does not vary numerically in the results")
    if x_axis is None:
        x_axis = next((f for f in numeric if f != y_axis), None)
    if y_axis is None:
        y_axis = next((f for f in numeric if f != x_axis), None)
    map_path = success_map(rows, x_axis, y_axis, out_dir / SUCCESS_MAP, log_axes=log_axes)
    hist_path = time_histogram(ttc, len(rows), out_dir / HISTOGRAM)
    total_spec = manifest.get("total_runs")
    info = {
        "out_dir": str(out_dir), "runs": len(rows), "total_runs": total_spec, "counts": counts,
        "x_axis": x_axis, "y_axis": y_axis, "axes": axis_fields,
        "time_to_converge": ({"count": len(ttc), "min": min(ttc), "median": float(np.median(ttc)), "max": max(ttc)}
                             if ttc else {"count": 0}),
        "success_map": str(map_path), "histogram": str(hist_path),
    }
    if echo:
        of = f" ({len(rows)} of {total_spec} in the spec)" if total_spec is not None else ""
        print(f"sweep {out_dir}: {len(rows)} runs{of}")
        for k, v in counts.items():
            pct = 100 * v / len(rows) if rows else 0.0
            print(f"  {k:<12} {v:>7}  ({pct:5.1f}%)")
        if ttc:
            print(f"time to converge: min {min(ttc):.4g} s, median {np.median(ttc):.4g} s, max {max(ttc):.4g} s")
        print(f"plots: {map_path}, {hist_path}")
    return info
