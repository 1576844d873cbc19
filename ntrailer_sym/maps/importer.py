"""``ntrailer import``: a map + a robot scenario + start/target -> a ready-to-run scenario.

The robot, limits, control weights, convergence, integration and escape tables come from the
robot file; the obstacles are the map's, grown and simplified into segments
(``polygons.grow_simplify``); the workspace is the map's extent. Map coordinates go to the
scenario frame by ``polygons.Frame``: centred on the extent's centre, times ``scale``, y
flipped for formats whose y axis points down (SVG, grids), so the picture stays upright and
a heading is counter-clockwise from the picture's rightward direction.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from .. import geometry, layout
from ..scenario import MAX_LINES, Scenario, ScenarioError, display_path, parse, read_toml
from . import geojson, grid, svg, wkt
from .polygons import MAX_SIDES, Frame, MapShapes, default_tolerance, fail, grow_simplify, obstacle_union, segments
from .toml_text import dumps

READERS = {".svg": svg.read, ".geojson": geojson.read, ".json": geojson.read, ".wkt": wkt.read,
           ".map": grid.read_movingai, ".png": grid.read_image}
ROBOT_TABLES = ("robot", "limits", "control", "convergence", "integration", "escape")
PER_OBSTACLE = ("xi", "xi_star", "varsigma", "varsigma_star")  # shaped by q, m: one number each here


@dataclass(frozen=True)
class Imported:
    document: dict
    text: str
    segments: int
    sides_before: int
    tolerance: float
    frame: Frame
    workspace: tuple[float, float]
    scenario: Scenario


def read_map(path: str) -> MapShapes:
    suffix = Path(path).suffix.lower()
    if suffix not in READERS:
        raise fail(path, "(file)", f"unknown map format {suffix or '(no suffix)'!r}; one of {', '.join(READERS)}")
    return READERS[suffix](path)


def _robot_tables(robot_path: str) -> dict:
    doc = read_toml(robot_path)
    parse(doc, robot_path, check=False)  # its own errors name its own file
    out = {k: doc[k] for k in ROBOT_TABLES if k in doc}
    for key in PER_OBSTACLE:
        if isinstance(out["control"][key], list):
            raise ScenarioError(f"{display_path(robot_path)}: control.{key}: must be one number for an imported "
                                "map (the map decides how many obstacles there are)")
    out["mdt"] = doc.get("mdt", "exact")
    out["radius"] = doc["target"]["radius"]
    return out


def _bounds(shapes: MapShapes, override: tuple[float, float, float, float] | None) -> tuple[float, ...]:
    if override is not None:
        x0, y0, x1, y1 = override
        if not all(math.isfinite(v) for v in override) or not (x1 > x0 and y1 > y0):
            raise ScenarioError(f"{display_path(shapes.source)}: --bounds: need XMIN < XMAX and YMIN < YMAX, finite")
        return override
    if shapes.bounds is not None:
        return shapes.bounds
    return tuple(float(v) for v in obstacle_union(shapes.polygons).bounds)


def build(map_path: str, robot_path: str, start: tuple[float, float, float], target: tuple[float, float], *,
          scale: float = 1.0, tolerance: float | None = None,
          bounds: tuple[float, float, float, float] | None = None) -> Imported:
    """The scenario document of a map; every refusal is one ``ScenarioError`` line."""
    src = display_path(map_path)
    if not (math.isfinite(scale) and 1e-6 <= scale <= 1e6):
        raise ScenarioError(f"{src}: --scale: must be a number from 1e-6 to 1e6, got {scale:g}")
    if tolerance is not None and not (math.isfinite(tolerance) and 0.0 <= tolerance <= 1e6):
        raise ScenarioError(f"{src}: --tolerance: must be a number from 0 to 1e6, got {tolerance:g}")
    if not all(math.isfinite(v) for v in (*start, *target)):
        raise ScenarioError(f"{src}: --start/--target: coordinates must be finite numbers")
    robot = _robot_tables(robot_path)
    shapes = read_map(map_path)
    x0, y0, x1, y1 = _bounds(shapes, bounds)
    frame = Frame(((x0 + x1) / 2, (y0 + y1) / 2), scale, shapes.y_down)
    workspace = (scale * (x1 - x0) / 2, scale * (y1 - y0) / 2)
    if min(workspace) < 1e-6 or max(workspace) > 1e6:
        raise ScenarioError(f"{src}: (extent): the workspace half sizes {workspace[0]:g} x {workspace[1]:g} after "
                            "--scale must lie from 1e-6 to 1e6")
    tol = default_tolerance(workspace, None if shapes.cell is None else shapes.cell * scale) \
        if tolerance is None else tolerance
    sides_before = int(shapely.get_num_coordinates(np.array(shapes.polygons, dtype=object)).sum()) - sum(
        1 + len(p.interiors) for p in shapes.polygons)  # each ring repeats its first vertex
    if sides_before > MAX_SIDES:
        raise ScenarioError(f"{src}: (obstacles): {sides_before} polygon sides, more than the {MAX_SIDES} that are "
                            f"simplified (to at most {MAX_LINES} segments); simplify the map first")
    originals = frame.polygons(shapes.polygons)
    union = obstacle_union(tuple(originals), disjoint=shapes.cell is not None)
    grown = grow_simplify(union, tol, workspace)
    seg = segments(grown, workspace)
    if len(seg) > MAX_LINES:
        raise ScenarioError(f"{src}: (obstacles): {len(seg)} segments after simplifying within tolerance {tol:g}, "
                            f"more than the supported {MAX_LINES}; give a larger --tolerance")
    sx, sy = frame.point(start[0], start[1])
    tx, ty = frame.point(*target)
    n = robot["robot"]["trailers"]
    doc: dict = {"name": Path(map_path).stem, "description": f"imported from {Path(map_path).name}",
                 "mdt": robot["mdt"], "robot": robot["robot"],
                 "start": {"position": [sx + 0.0, sy + 0.0], "angles_deg": [float(start[2])] * (n + 1)},
                 "target": {"position": [tx + 0.0, ty + 0.0], "radius": robot["radius"]},
                 "limits": robot["limits"], "workspace": {"eta1": workspace[0], "eta2": workspace[1]},
                 "control": robot["control"], "convergence": robot["convergence"],
                 "integration": robot["integration"]}
    if "escape" in robot:
        doc["escape"] = robot["escape"]
    doc["lines"] = [{"from": [float(a) + 0.0, float(b) + 0.0], "to": [float(c) + 0.0, float(d) + 0.0]}
                    for a, b, c, d in seg]  # + 0.0: no -0.0 in the file
    sc = parse(doc, map_path)  # start/target against the segments and walls (independent geometry)
    _check_inside(sc, grown, originals, shapes.labels, src)
    header = (f"Imported by `ntrailer import` from {Path(map_path).name} (robot and parameters from "
              f"{Path(robot_path).name}).\n"
              f"Frame: X = {scale:g} (x - {frame.centre[0]:g}), Y = {'-' if frame.flip else ''}{scale:g} "
              f"(y - {frame.centre[1]:g}) for map coordinates (x, y).\n"
              f"Obstacles: {len(seg)} segments from {sides_before} polygon sides, grown by at most {tol:g} "
              "(they contain the map's obstacles; docs/maps.md).")
    return Imported(doc, dumps(doc, header), len(seg), sides_before, tol, frame, workspace, sc)


def _check_inside(sc, grown: shapely.Geometry, originals: list, labels: tuple[str, ...], src: str) -> None:  # noqa: ANN001
    """Refuse a start train or target inside an obstacle: the loader's check sees only the sides."""
    rb = sc.robot
    corners = geometry.body_rectangles(sc.initial_state()[None, :], rb.lengths, rb.half_lengths,
                                       np.full(len(rb.lengths), rb.half_width))[0]
    shapely.prepare(grown)
    for body, rect in enumerate(corners):
        poly = shapely.Polygon(rect)
        if grown.intersects(poly):
            raise ScenarioError(f"{src}: start.position: the {layout.body_label(body)} (with clearances) lies inside "
                                f"{_which(poly, originals, labels)}")
    point = shapely.Point(sc.target)
    if grown.intersects(point):
        raise ScenarioError(f"{src}: target.position: the target lies inside {_which(point, originals, labels)}")


def _which(geom: shapely.Geometry, originals: list, labels: tuple[str, ...]) -> str:
    d = [o.distance(geom) for o in originals]
    k = int(np.argmin(d))
    return f"the map's obstacle {labels[k]}" + ("" if d[k] == 0 else " (as grown by the tolerance)")


def write(imported: Imported, out: str) -> Path:
    """The scenario file, written whole or not at all."""
    path = Path(out)
    tmp = path.with_name(path.name + ".tmp")
    try:
        tmp.write_text(imported.text)
        os.replace(tmp, path)
    except OSError as err:
        raise ScenarioError(f"{display_path(out)}: --out: cannot write: {err.strerror or err}") from None
    return path
