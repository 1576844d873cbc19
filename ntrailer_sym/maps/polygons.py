"""Obstacle polygons of an imported map -> grown, simplified line segments.

The rule (docs/maps.md): an imported obstacle may only grow. With tolerance t > 0 the union
O of the map's obstacles is buffered by t/3 (mitred corners, mitre limit 2, so no point moves
more than 2t/3), simplified by Douglas-Peucker within t/3, and united with O again: the result
contains O by construction (the buffer's margin makes that last union a no-op almost
everywhere) and lies within t of O, so a collision-free run on the imported map is
collision-free on the original, and no free space farther than t from an obstacle is lost.
The result is clipped to the workspace (what lies outside it is out of reach anyway), and
sides lying on the workspace walls are dropped (the walls are barriers already). Where the
exact outline (collinear vertices merged, no growth) has no more sides, it is used instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import MultiPolygon, Polygon, box
from shapely.validation import explain_validity

from ..scenario import ScenarioError, display_path

MAX_MAP_BYTES = 4 * 1024 * 1024  # a map file is read whole only below this
MAX_MAP_POINTS = 200_000  # polygon vertices in one map, counted while parsing
MAX_POLYGONS = 20_000
MAX_SIDES = 20_000  # polygon sides before simplification: more are refused before any geometry is built


class MapError(ScenarioError):
    """Invalid map: one line '<file>: <element>: <reason>' (printed by the CLI, exit 2)."""


def fail(source: str, where: str, reason: str) -> MapError:
    return MapError(f"{display_path(source)}: {where}: {reason}")


@dataclass(frozen=True)
class MapShapes:
    """A map as read: obstacle polygons in the file's own coordinates.

    ``labels`` name each polygon's element for error lines; ``bounds`` (xmin, ymin, xmax,
    ymax) are the map's extent when the file states one; ``y_down``: the file's y axis points
    down the page (SVG, grids), so the importer flips it to keep the picture upright;
    ``cell``: a grid's cell size (map units), None for polygon maps.
    """

    source: str
    polygons: tuple[Polygon, ...]
    labels: tuple[str, ...]
    bounds: tuple[float, float, float, float] | None
    y_down: bool
    cell: float | None = None


def read_bytes(path: str, limit: int = MAX_MAP_BYTES) -> bytes:
    """The file's bytes, refused unread beyond ``limit`` (and never blocking on a FIFO)."""
    from pathlib import Path

    p = Path(path)
    try:
        if p.exists() and not p.is_file():
            raise fail(path, "(file)", "cannot read: not a regular file")
        with p.open("rb") as handle:
            raw = handle.read(limit + 1)
    except OSError as err:
        raise fail(path, "(file)", f"cannot read: {err.strerror or err}") from None
    if len(raw) > limit:
        raise fail(path, "(file)", f"too large: more than {limit // (1024 * 1024)} MiB, the supported maximum")
    return raw


def read_text(path: str) -> str:
    raw = read_bytes(path)
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise fail(path, "(file)", f"not UTF-8 text: byte 0x{raw[err.start]:02x} at offset {err.start}") from None


def ring_polygon(source: str, where: str, points: list[tuple[float, float]],
                 holes: list[list[tuple[float, float]]] = (), *, closed_required: bool = True) -> Polygon:
    """A validated polygon from a ring (first point repeated at the end when ``closed_required``)."""
    rings = [points, *holes]
    for k, ring in enumerate(rings):
        what = where if k == 0 else f"{where} hole {k - 1}"
        arr = np.asarray(ring, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(arr)):
            raise fail(source, what, "a coordinate is not a finite number")
        if np.any(np.abs(arr) > 1e9):
            raise fail(source, what, "a coordinate exceeds 1e9 in size")
        if closed_required and (len(arr) < 2 or not np.array_equal(arr[0], arr[-1])):
            raise fail(source, what, "not a polygon: the ring is not closed (its last point must equal its first)")
        distinct = np.unique(arr, axis=0)
        if len(distinct) < 3:
            raise fail(source, what, f"not a polygon: {len(distinct)} distinct point(s), at least 3 needed")
    poly = Polygon(rings[0], rings[1:])
    if not poly.is_valid:
        reason = explain_validity(poly)
        what = "self-intersecting" if "Self-intersection" in reason or "Ring Self" in reason else "invalid"
        raise fail(source, where, f"{what} polygon ({reason[:80]})")
    if poly.area <= 0.0:
        raise fail(source, where, "not a polygon: it encloses no area (all points on one line)")
    return poly


@dataclass(frozen=True)
class Frame:
    """Map coordinates -> scenario coordinates: X = s (x - cx), Y = +-s (y - cy) (minus when the
    map's y axis points down), so the workspace |X| <= eta1, |Y| <= eta2 is the map's extent."""

    centre: tuple[float, float]
    scale: float
    flip: bool

    def point(self, x: float, y: float) -> tuple[float, float]:
        sy = -self.scale if self.flip else self.scale
        return self.scale * (x - self.centre[0]), sy * (y - self.centre[1])

    def polygons(self, polys: tuple[Polygon, ...]) -> list[Polygon]:
        sy = -self.scale if self.flip else self.scale
        cx, cy = self.centre
        moved = shapely.transform(np.array(polys, dtype=object),
                                  lambda xy: np.column_stack([self.scale * (xy[:, 0] - cx), sy * (xy[:, 1] - cy)]))
        return moved.tolist()


def grow_simplify(obstacles: shapely.Geometry, tolerance: float, workspace: tuple[float, float]) -> shapely.Geometry:
    """The obstacles grown by at most ``tolerance`` and simplified, containing ``obstacles``
    (see the module docstring), clipped to the workspace box."""
    eta1, eta2 = workspace
    ws = box(-eta1, -eta2, eta1, eta2)
    exact = shapely.make_valid(obstacles.simplify(0.0, preserve_topology=True).intersection(ws))
    if tolerance <= 0.0:
        return exact
    d = tolerance / 3.0
    parts = shapely.get_parts(obstacles)  # buffered one by one, then united: far faster than at once
    grown = shapely.union_all(shapely.buffer(parts, d, join_style="mitre", mitre_limit=2.0))
    grown = shapely.make_valid(shapely.union(grown.simplify(d, preserve_topology=True), obstacles).intersection(ws))
    # the grown outline only pays where it has fewer sides (a grid's exact outline has no growth)
    return exact if len(segments(exact, workspace)) <= len(segments(grown, workspace)) else grown


def _rings(geom: shapely.Geometry) -> list[np.ndarray]:
    polys: list[Polygon] = []
    stack = [geom]
    while stack:
        g = stack.pop()
        if isinstance(g, Polygon):
            if not g.is_empty:
                polys.append(g)
        elif hasattr(g, "geoms"):
            stack.extend(g.geoms)
    out = []
    for p in polys:
        for ring in (p.exterior, *p.interiors):
            out.append(np.asarray(ring.coords, dtype=float))
    return out


def segments(geom: shapely.Geometry, workspace: tuple[float, float]) -> np.ndarray:
    """(m, 4) sides of every ring of ``geom``, zero-length sides and sides on the walls dropped."""
    eta1, eta2 = workspace
    rows = []
    for ring in _rings(geom):
        a, b = ring[:-1], ring[1:]
        rows.append(np.column_stack([a, b]))
    if not rows:
        return np.zeros((0, 4))
    seg = np.concatenate(rows)
    seg = seg[np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1]) > 1e-9 * max(eta1, eta2)]
    tol = 1e-9 * max(eta1, eta2)
    on_wall = np.zeros(len(seg), dtype=bool)
    for col, lim in ((0, eta1), (1, eta2)):
        for sign in (-1.0, 1.0):
            on_wall |= (np.abs(seg[:, col] - sign * lim) <= tol) & (np.abs(seg[:, col + 2] - sign * lim) <= tol)
    return seg[~on_wall]


def obstacle_union(polygons: tuple[Polygon, ...], disjoint: bool = False) -> shapely.Geometry:
    """The union of the obstacles; ``disjoint`` ones (a grid's traced regions, which meet at most
    at corners) are only collected."""
    if not polygons:
        return MultiPolygon()
    return MultiPolygon(list(polygons)) if disjoint else shapely.union_all(list(polygons))


def default_tolerance(workspace: tuple[float, float], cell: float | None) -> float:
    """One cell for grids (the grid's own resolution: enough to merge the stair steps of its
    diagonals), else 0.2 % of the workspace diagonal (docs/maps.md); in scenario units."""
    return cell if cell is not None else 0.002 * 2.0 * math.hypot(*workspace)
