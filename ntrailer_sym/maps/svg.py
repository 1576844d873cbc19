"""SVG polygon maps (as drawn in Inkscape; Bench-MR's parking and warehouse maps).

Every closed ``<path>`` subpath, ``<polygon>``, ``<rect>``, ``<circle>`` and ``<ellipse>`` is an
obstacle, whatever its fill (a subpath inside another is an obstacle of its own, so holes are
filled: the obstacle only grows). Coordinates are user units after every ``transform``; the
map's extent is the ``viewBox`` (else ``width``/``height``). Curves are flattened and the
polygon is then buffered by the flattening's error bound, so it contains the true curve;
circles and ellipses become circumscribed polygons. Elided: ``<defs>`` and other never-drawn
containers, hidden elements (``display:none``) and text. Refused: arcs in paths, ``<use>``,
open shapes (``<line>``, unclosed ``<polyline>`` and subpaths), entity declarations.
"""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import numpy as np
from shapely.geometry import Polygon

from .polygons import MAX_MAP_POINTS, MAX_POLYGONS, MapShapes, fail, read_bytes, ring_polygon

_SKIP = {"defs", "clipPath", "mask", "symbol", "marker", "pattern", "metadata", "title", "desc", "text",
         "style", "script", "linearGradient", "radialGradient", "filter", "image", "foreignObject"}
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")
_TOKEN = re.compile(r"([MmLlHhVvZzCcSsQqTtAa])|([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)|([\s,]+)|(.)")
_ARGS = {"M": 2, "L": 2, "H": 1, "V": 1, "C": 6, "S": 4, "Q": 4, "T": 2, "A": 7, "Z": 0}
_UNITS = {"": 1.0, "px": 1.0, "pt": 4.0 / 3.0, "pc": 16.0, "mm": 96.0 / 25.4, "cm": 96.0 / 2.54, "in": 96.0}
CIRCLE_SIDES = 32


class _Points:
    """Counts vertices against MAX_MAP_POINTS while the file is read (bounded memory)."""

    def __init__(self, source: str) -> None:
        self.source, self.count = source, 0

    def add(self, k: int, where: str) -> None:
        self.count += k
        if self.count > MAX_MAP_POINTS:
            raise fail(self.source, where, f"more than {MAX_MAP_POINTS} vertices in the map, the supported maximum")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1] if isinstance(tag, str) else ""


def _numbers(text: str, source: str, where: str) -> list[float]:
    values = [float(v) for v in _NUMBER.findall(text or "")]
    if not all(math.isfinite(v) for v in values):
        raise fail(source, where, "a number is not finite")
    return values


def _transform(text: str, source: str, where: str) -> np.ndarray:
    """The 3x3 matrix of an SVG transform list."""
    out = np.eye(3)
    pos = 0
    text = text or ""
    for match in re.finditer(r"\s*,?\s*(matrix|translate|scale|rotate|skewX|skewY)\s*\(([^)]*)\)", text):
        if text[pos: match.start()].strip(" ,\t\n\r"):
            break
        pos = match.end()
        name, args = match.group(1), _numbers(match.group(2), source, f"{where}.transform")
        m = np.eye(3)
        counts = {"matrix": (6,), "translate": (1, 2), "scale": (1, 2), "rotate": (1, 3), "skewX": (1,),
                  "skewY": (1,)}
        if len(args) not in counts[name]:
            raise fail(source, f"{where}.transform", f"{name}() takes {' or '.join(map(str, counts[name]))} numbers")
        if name == "matrix":
            a, b, c, d, e, f = args
            m = np.array([[a, c, e], [b, d, f], [0, 0, 1.0]])
        elif name == "translate":
            m[0, 2], m[1, 2] = args[0], (args[1] if len(args) > 1 else 0.0)
        elif name == "scale":
            m[0, 0], m[1, 1] = args[0], (args[1] if len(args) > 1 else args[0])
        elif name == "rotate":
            r = math.radians(args[0])
            rot = np.array([[math.cos(r), -math.sin(r), 0], [math.sin(r), math.cos(r), 0], [0, 0, 1.0]])
            if len(args) == 3:
                cx, cy = args[1], args[2]
                rot = np.array([[1, 0, cx], [0, 1, cy], [0, 0, 1.0]]) @ rot @ np.array([[1, 0, -cx], [0, 1, -cy],
                                                                                      [0, 0, 1.0]])
            m = rot
        elif name == "skewX":
            m[0, 1] = math.tan(math.radians(args[0]))
        else:
            m[1, 0] = math.tan(math.radians(args[0]))
        out = out @ m
    if text[pos:].strip(" ,\t\n\r"):
        raise fail(source, f"{where}.transform", f"cannot read {text[pos:pos + 30]!r}")
    if not np.all(np.isfinite(out)) or abs(np.linalg.det(out[:2, :2])) < 1e-300:
        raise fail(source, f"{where}.transform", "not an invertible finite transform")
    return out


def _cubic(p: np.ndarray) -> tuple[np.ndarray, float]:
    """Points of a cubic Bezier after p[0] and the flattening error bound (3/4 M / N^2, M the
    largest second difference of the control points)."""
    mm = max(np.hypot(*(p[0] - 2 * p[1] + p[2])), np.hypot(*(p[1] - 2 * p[2] + p[3])))
    size = max(float(np.ptp(p, axis=0).max()), 1e-12)
    n = int(min(64, max(2, math.ceil(math.sqrt(0.75 * mm / (1e-3 * size))))))
    t = np.linspace(0.0, 1.0, n + 1)[1:, None]
    pts = (1 - t) ** 3 * p[0] + 3 * (1 - t) ** 2 * t * p[1] + 3 * (1 - t) * t ** 2 * p[2] + t ** 3 * p[3]
    return pts, 0.75 * mm / n ** 2


def _quadratic(p: np.ndarray) -> tuple[np.ndarray, float]:
    mm = float(np.hypot(*(p[0] - 2 * p[1] + p[2])))
    size = max(float(np.ptp(p, axis=0).max()), 1e-12)
    n = int(min(64, max(2, math.ceil(math.sqrt(0.25 * mm / (1e-3 * size))))))
    t = np.linspace(0.0, 1.0, n + 1)[1:, None]
    pts = (1 - t) ** 2 * p[0] + 2 * (1 - t) * t * p[1] + t ** 2 * p[2]
    return pts, 0.25 * mm / n ** 2


def path_subpaths(d: str, source: str, where: str, points: _Points) -> list[tuple[np.ndarray, bool, float]]:
    """(vertices, closed, flattening error) of every subpath of path data ``d``."""
    tokens: list[str | float] = []
    for m in _TOKEN.finditer(d or ""):
        if m.group(1):
            tokens.append(m.group(1))
        elif m.group(2):
            tokens.append(float(m.group(2)))
        elif m.group(4):
            raise fail(source, f"{where}.d", f"unexpected character {m.group(4)!r} at offset {m.start()}")
    out: list[tuple[np.ndarray, bool, float]] = []
    cur = np.zeros(2)
    start = np.zeros(2)
    pts: list[np.ndarray] = []
    err = 0.0
    last_ctrl: np.ndarray | None = None
    last_cmd = ""
    i, cmd = 0, ""

    def finish(closed: bool) -> None:
        nonlocal pts, err
        if pts:
            out.append((np.array(pts), closed, err))
        pts, err = [], 0.0

    while i < len(tokens):
        tok = tokens[i]
        if isinstance(tok, str):
            cmd = tok
            i += 1
            if cmd in "Zz":
                if pts:
                    finish(True)
                cur = start.copy()
                last_cmd, last_ctrl = "Z", None
                continue
        elif not cmd or cmd in "Zz":
            raise fail(source, f"{where}.d", "a number where a command letter belongs")
        up = cmd.upper()
        k = _ARGS[up]
        args = tokens[i: i + k]
        if len(args) < k or any(isinstance(a, str) for a in args):
            raise fail(source, f"{where}.d", f"command {cmd} needs {k} numbers")
        if not all(math.isfinite(a) for a in args):
            raise fail(source, f"{where}.d", "a number is not finite")
        i += k
        rel = cmd.islower()
        base = cur if rel else np.zeros(2)
        a = np.array(args, dtype=float)
        if up == "A":
            raise fail(source, f"{where}.d", "arc commands (A/a) are not supported: flatten the path first "
                                             "(Inkscape: Extensions > Modify Path > Flatten Beziers, after "
                                             "Path > Object to Path)")
        if up == "M":
            finish(False)
            cur = base + a
            start = cur.copy()
            pts = [cur.copy()]
            cmd = "l" if rel else "L"  # further pairs are line-tos
            last_ctrl = None
        elif up in "LHV":
            if up == "H":
                cur = np.array([cur[0] + a[0] if rel else a[0], cur[1]])
            elif up == "V":
                cur = np.array([cur[0], cur[1] + a[0] if rel else a[0]])
            else:
                cur = base + a
            if not pts:
                pts = [start.copy()]
            pts.append(cur.copy())
            last_ctrl = None
        else:
            if not pts:
                pts = [start.copy()]
            if up in "CS":
                if up == "C":
                    c1, c2, end = base + a[0:2], base + a[2:4], base + a[4:6]
                else:
                    c1 = 2 * cur - last_ctrl if last_ctrl is not None and last_cmd in "CS" else cur.copy()
                    c2, end = base + a[0:2], base + a[2:4]
                new, e = _cubic(np.array([cur, c1, c2, end]))
                last_ctrl = c2
            else:
                if up == "Q":
                    c1, end = base + a[0:2], base + a[2:4]
                else:
                    c1 = 2 * cur - last_ctrl if last_ctrl is not None and last_cmd in "QT" else cur.copy()
                    end = base + a[0:2]
                new, e = _quadratic(np.array([cur, c1, end]))
                last_ctrl = c1
            pts.extend(new)
            err = max(err, e)
            cur = end
        last_cmd = up
        points.add(1, f"{where}.d")
    finish(False)
    return out


def _length(text: str | None) -> float | None:
    if not text:
        return None
    m = re.fullmatch(r"\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-z]*)\s*", text)
    if not m or m.group(2) not in _UNITS:
        return None
    value = float(m.group(1)) * _UNITS[m.group(2)]
    return value if math.isfinite(value) and value > 0 else None


def _hidden(el: ET.Element) -> bool:
    style = (el.get("style") or "").replace(" ", "")
    return el.get("display") == "none" or "display:none" in style or el.get("visibility") == "hidden"


def _apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
    return pts @ m[:2, :2].T + m[:2, 2]


def _element_rings(el: ET.Element, tag: str, source: str, where: str,
                   points: _Points) -> list[tuple[np.ndarray, bool, float]]:
    def num(key: str, default: float | None = None) -> float:
        text = el.get(key)
        if text is None:
            if default is None:
                raise fail(source, where, f"missing attribute {key}")
            return default
        values = _numbers(text, source, f"{where}.{key}")
        if len(values) != 1:
            raise fail(source, f"{where}.{key}", f"must be one number, got {text[:30]!r}")
        return values[0]

    if tag == "path":
        return path_subpaths(el.get("d", ""), source, where, points)
    if tag in ("polygon", "polyline"):
        values = _numbers(el.get("points", ""), source, f"{where}.points")
        if len(values) % 2:
            raise fail(source, f"{where}.points", "an odd count of numbers")
        points.add(len(values) // 2, where)
        pts = np.array(values, dtype=float).reshape(-1, 2)
        closed = tag == "polygon" or (len(pts) > 2 and np.allclose(pts[0], pts[-1]))
        return [(pts, closed, 0.0)]
    if tag == "rect":
        x, y, w, h = num("x", 0.0), num("y", 0.0), num("width"), num("height")
        if w <= 0 or h <= 0:
            raise fail(source, where, "not a polygon: width and height must be positive")
        points.add(4, where)
        return [(np.array([[x, y], [x + w, y], [x + w, y + h], [x, y + h]]), True, 0.0)]
    if tag in ("circle", "ellipse"):
        cx, cy = num("cx", 0.0), num("cy", 0.0)
        rx, ry = (num("r"),) * 2 if tag == "circle" else (num("rx"), num("ry"))
        if rx <= 0 or ry <= 0:
            raise fail(source, where, "not a polygon: radii must be positive")
        points.add(CIRCLE_SIDES, where)
        ang = 2 * math.pi * (np.arange(CIRCLE_SIDES) + 0.5) / CIRCLE_SIDES
        grow = 1.0 / math.cos(math.pi / CIRCLE_SIDES)  # circumscribed: contains the ellipse
        return [(np.column_stack([cx + grow * rx * np.cos(ang), cy + grow * ry * np.sin(ang)]), True, 0.0)]
    if tag == "line":
        raise fail(source, where, "not a polygon: a <line> is an open shape")
    raise fail(source, where, f"<{tag}> is not supported")


def read(path: str) -> MapShapes:
    raw = read_bytes(path)
    if b"<!ENTITY" in raw:
        raise fail(path, "(document)", "entity declarations are not supported")
    try:
        root = ET.fromstring(raw)
    except ET.ParseError as err:
        raise fail(path, "(document)", f"not valid XML: {err}") from None
    except (ValueError, RecursionError) as err:
        raise fail(path, "(document)", f"not valid XML: {type(err).__name__}") from None
    if _local(root.tag) != "svg":
        raise fail(path, "(document)", f"not an SVG document: the root element is <{_local(root.tag)}>")
    bounds = None
    view = root.get("viewBox")
    if view is not None:
        vb = _numbers(view, path, "svg.viewBox")
        if len(vb) != 4 or vb[2] <= 0 or vb[3] <= 0:
            raise fail(path, "svg.viewBox", f"must be 4 numbers with positive width and height, got {view[:40]!r}")
        bounds = (vb[0], vb[1], vb[0] + vb[2], vb[1] + vb[3])
    else:
        w, h = _length(root.get("width")), _length(root.get("height"))
        if w is not None and h is not None:
            bounds = (0.0, 0.0, w, h)
    points = _Points(path)
    polygons: list[Polygon] = []
    labels: list[str] = []
    counter: dict[str, int] = {}
    stack = [(root, np.eye(3), "svg")]
    while stack:
        el, parent_m, parent_where = stack.pop()
        for child in reversed(list(el)):
            tag = _local(child.tag)
            if not isinstance(child.tag, str) or tag in _SKIP or _hidden(child) or "}" in child.tag \
                    and "svg" not in child.tag.split("}")[0]:
                continue
            k = counter.get(tag, 0)
            counter[tag] = k + 1
            where = f"<{tag} id={child.get('id')!r}>" if child.get("id") else f"{tag}[{k}]"
            where = where if len(where) < 60 else where[:57] + "..."
            m = parent_m @ _transform(child.get("transform", ""), path, where) if child.get("transform") \
                else parent_m
            if tag in ("g", "svg", "a", "switch"):
                stack.append((child, m, where))
                continue
            if tag == "use":
                raise fail(path, where, "<use> is not supported (Inkscape: Edit > Clone > Unlink Clone)")
            rings = _element_rings(child, tag, path, where, points)
            for j, (pts, closed, err) in enumerate(rings):
                label = where if len(rings) == 1 else f"{where} subpath {j}"
                pts = _apply(m, pts)
                extent = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
                if not closed and len(pts) > 2 and np.hypot(*(pts[0] - pts[-1])) <= 1e-6 * max(extent, 1e-300):
                    closed = True  # ends where it starts (Inkscape's "v 0"): closed
                if not closed:
                    raise fail(path, label, "not a polygon: the subpath is not closed (no Z, and it ends "
                                            "away from its start)")
                ring = [tuple(p) for p in pts]
                if ring[0] != ring[-1]:
                    ring.append(ring[0])
                poly = ring_polygon(path, label, ring)
                if err > 0:  # flattened curves: grown by the error bound, so the true curve is inside
                    scale = float(np.linalg.norm(m[:2, :2], 2))  # the transform's largest stretch
                    poly = poly.buffer(err * scale, join_style="mitre", mitre_limit=2.0)
                polygons.append(poly)
                labels.append(label)
                if len(polygons) > MAX_POLYGONS:
                    raise fail(path, label, f"more than {MAX_POLYGONS} polygons, the supported maximum")
    if not polygons:
        raise fail(path, "(document)", "no obstacle: no closed path, polygon, rect, circle or ellipse")
    return MapShapes(path, tuple(polygons), tuple(labels), bounds, y_down=True)
