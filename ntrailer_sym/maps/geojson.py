"""GeoJSON polygon maps: every Polygon and MultiPolygon (also inside Features, a
FeatureCollection or a GeometryCollection) is an obstacle, its holes kept as free space.

Coordinates are taken as planar (x, y) with y up (a projected map; longitude/latitude would
need projecting first). The map's extent is the top-level ``bbox`` member when present.
"""

from __future__ import annotations

import json
import math
from typing import Any

from shapely.geometry import Polygon

from .polygons import MAX_MAP_POINTS, MAX_POLYGONS, MapShapes, fail, read_text, ring_polygon

MAX_DEPTH = 64


def _ring(value: Any, source: str, where: str) -> list[tuple[float, float]]:
    if not isinstance(value, list):
        raise fail(source, where, f"a ring must be an array of positions, got {type(value).__name__}")
    out = []
    for k, pos in enumerate(value):
        if not isinstance(pos, list) or len(pos) < 2 or not all(
                isinstance(c, (int, float)) and not isinstance(c, bool) for c in pos[:2]):
            raise fail(source, f"{where}[{k}]", "a position must be an array of at least 2 numbers")
        x, y = float(pos[0]), float(pos[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise fail(source, f"{where}[{k}]", "a coordinate is not finite")
        out.append((x, y))
    return out


def read(path: str) -> MapShapes:
    text = read_text(path)
    try:
        doc = json.loads(text)
    except RecursionError:
        raise fail(path, "(document)", "not valid JSON: nested too deeply") from None
    except ValueError as err:
        raise fail(path, "(document)", f"not valid JSON: {str(err)[:100]}") from None
    if not isinstance(doc, dict):
        raise fail(path, "(document)", "a GeoJSON document must be an object")
    bounds = None
    if "bbox" in doc:
        bb = doc["bbox"]
        if (not isinstance(bb, list) or len(bb) not in (4, 6)
                or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in bb)):
            raise fail(path, "bbox", "must be an array of 4 finite numbers [xmin, ymin, xmax, ymax]")
        half = len(bb) // 2
        bounds = (float(bb[0]), float(bb[1]), float(bb[half]), float(bb[half + 1]))
        if not (bounds[2] > bounds[0] and bounds[3] > bounds[1]):
            raise fail(path, "bbox", "xmax must exceed xmin and ymax exceed ymin")
    polygons: list[Polygon] = []
    labels: list[str] = []
    count = 0
    stack: list[tuple[Any, str, int]] = [(doc, "(document)", 0)]
    while stack:
        obj, where, depth = stack.pop()
        if depth > MAX_DEPTH:
            raise fail(path, where, "nested too deeply")
        if not isinstance(obj, dict):
            raise fail(path, where, f"must be an object, got {type(obj).__name__}")
        kind = obj.get("type")
        if kind == "FeatureCollection":
            feats = obj.get("features")
            if not isinstance(feats, list):
                raise fail(path, f"{where}.features", "must be an array")
            stack.extend((f, f"features[{k}]", depth + 1) for k, f in reversed(list(enumerate(feats))))
        elif kind == "Feature":
            if obj.get("geometry") is None:
                continue  # a feature without geometry draws nothing
            stack.append((obj["geometry"], f"{where}.geometry", depth + 1))
        elif kind == "GeometryCollection":
            geoms = obj.get("geometries")
            if not isinstance(geoms, list):
                raise fail(path, f"{where}.geometries", "must be an array")
            stack.extend((g, f"{where}.geometries[{k}]", depth + 1) for k, g in reversed(list(enumerate(geoms))))
        elif kind in ("Polygon", "MultiPolygon"):
            coords = obj.get("coordinates")
            if not isinstance(coords, list):
                raise fail(path, f"{where}.coordinates", "must be an array")
            polys = [coords] if kind == "Polygon" else coords
            for j, rings in enumerate(polys):
                label = ("coordinates" if where == "(document)" else f"{where}.coordinates") + (
                    f"[{j}]" if kind == "MultiPolygon" else "")
                if not isinstance(rings, list) or not rings:
                    raise fail(path, label, "a polygon must be a non-empty array of rings")
                parsed = [_ring(r, path, f"{label}[{k}]") for k, r in enumerate(rings)]
                count += sum(len(r) for r in parsed)
                if count > MAX_MAP_POINTS:
                    raise fail(path, label, f"more than {MAX_MAP_POINTS} vertices, the supported maximum")
                polygons.append(ring_polygon(path, label, parsed[0], parsed[1:]))
                labels.append(label)
                if len(polygons) > MAX_POLYGONS:
                    raise fail(path, label, f"more than {MAX_POLYGONS} polygons, the supported maximum")
        elif isinstance(kind, str):
            raise fail(path, where, f"not a polygon: a {kind[:30]} (only Polygon and MultiPolygon are obstacles)")
        else:
            raise fail(path, f"{where}.type", "missing or not a string")
    if not polygons:
        raise fail(path, "(document)", "no obstacle: no Polygon or MultiPolygon")
    return MapShapes(path, tuple(polygons), tuple(labels), bounds, y_down=False)
