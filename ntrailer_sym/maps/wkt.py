"""WKT polygon maps: a POLYGON, MULTIPOLYGON or GEOMETRYCOLLECTION of them (one per line, or
one collection), y up. The map's extent is the obstacles' bounding box (or ``--bounds``)."""

from __future__ import annotations

import shapely
from shapely.geometry import MultiPolygon, Polygon

from .polygons import MAX_MAP_POINTS, MAX_POLYGONS, MapShapes, fail, read_text, ring_polygon


def read(path: str) -> MapShapes:
    text = read_text(path)
    lines = [(k, ln.strip()) for k, ln in enumerate(text.splitlines())
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise fail(path, "(document)", "no geometry")
    polygons: list[Polygon] = []
    labels: list[str] = []
    count = 0
    for k, line in lines:
        where = f"line {k + 1}"
        try:
            geom = shapely.from_wkt(line)
        except (shapely.errors.GEOSException, ValueError, TypeError) as err:
            raise fail(path, where, f"not valid WKT: {' '.join(str(err).split())[:100]}") from None
        stack = [(geom, where)]
        while stack:
            g, label = stack.pop()
            if isinstance(g, Polygon):
                if g.is_empty:
                    continue
                rings = [list(g.exterior.coords), *(list(r.coords) for r in g.interiors)]
                count += sum(len(r) for r in rings)
                if count > MAX_MAP_POINTS:
                    raise fail(path, label, f"more than {MAX_MAP_POINTS} vertices, the supported maximum")
                polygons.append(ring_polygon(path, label, rings[0], rings[1:]))
                labels.append(label)
                if len(polygons) > MAX_POLYGONS:
                    raise fail(path, label, f"more than {MAX_POLYGONS} polygons, the supported maximum")
            elif isinstance(g, (MultiPolygon, shapely.GeometryCollection)):
                stack.extend((sub, f"{label} part {j}") for j, sub in reversed(list(enumerate(g.geoms))))
            else:
                raise fail(path, label, f"not a polygon: a {g.geom_type} (only polygons are obstacles)")
    if not polygons:
        raise fail(path, "(document)", "no obstacle: no non-empty polygon")
    return MapShapes(path, tuple(polygons), tuple(labels), None, y_down=False)
