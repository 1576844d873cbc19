"""Occupancy grids: MovingAI ``.map`` files and black-and-white images.

A blocked cell (column c, row r, row 0 at the top) is the square [c, c+1] x [r, r+1] in map
coordinates (y down, as MovingAI's (x, y) = (column, row)); the obstacles are the union of the
blocked squares, traced into polygons (holes kept) by walking the cell edges between blocked
and free cells, so its cost is linear in the outline's length. The map's extent is the whole grid.
"""

from __future__ import annotations

import re
import struct

import numpy as np
import shapely
from shapely.geometry import Polygon

from .polygons import MapShapes, fail, read_bytes, read_text

MAX_SIDE = 1024  # cells per side
MAX_OUTLINE_EDGES = 50_000  # cell edges between blocked and free cells: traced in about a second
FREE, BLOCKED = ".GS", "@OTW"
IMAGE_THRESHOLD = 0.5  # grey level (0 black .. 1 white) below which a pixel is blocked


def parse_movingai(text: str, source: str) -> np.ndarray:
    """The blocked mask (H, W) of a MovingAI map: header ``type``, ``height H``, ``width W``,
    ``map``, then H rows of W characters."""
    lines = text.splitlines()
    header: dict[str, str] = {}
    k = 0
    while k < len(lines) and lines[k].strip().lower() != "map":
        line = lines[k].strip()
        k += 1
        if not line:
            continue
        parts = line.split()
        if len(parts) != 2 or parts[0].lower() not in ("type", "height", "width"):
            raise fail(source, f"line {k}", f"expected 'type T', 'height H', 'width W' or 'map', got {line[:40]!r}")
        header[parts[0].lower()] = parts[1]
        if k > 16:
            break
    if k >= len(lines) or lines[k].strip().lower() != "map":
        raise fail(source, "(header)", "no 'map' line after the header")
    for key in ("type", "height", "width"):
        if key not in header:
            raise fail(source, f"(header).{key}", "missing")
    dims = []
    for key in ("height", "width"):
        if not re.fullmatch(r"\d{1,7}", header[key]) or not 1 <= int(header[key]) <= MAX_SIDE:
            raise fail(source, f"(header).{key}", f"must be an integer from 1 to {MAX_SIDE}, got {header[key][:20]!r}")
        dims.append(int(header[key]))
    h, w = dims
    rows = lines[k + 1:]
    while rows and not rows[-1].strip():
        rows.pop()
    if len(rows) != h:
        raise fail(source, "map", f"height {h} but {len(rows)} rows follow 'map'")
    mask = np.zeros((h, w), dtype=bool)
    allowed = set(FREE) | set(BLOCKED)
    for r, row in enumerate(rows):
        row = row.rstrip("\r")
        if len(row) != w:
            raise fail(source, f"map row {r}", f"width {w} but {len(row)} characters")
        bad = next((c for c, ch in enumerate(row) if ch not in allowed), None)
        if bad is not None:
            raise fail(source, f"map row {r} column {bad}",
                       f"unknown grid character {row[bad]!r} (free: {FREE}, blocked: {BLOCKED})")
        mask[r] = np.frombuffer(row.encode("ascii"), dtype=np.uint8)[:, None].__eq__(
            np.frombuffer(BLOCKED.encode(), dtype=np.uint8)[None, :]).any(axis=1)
    return mask


def image_size(raw: bytes, source: str) -> tuple[int, int]:
    """(height, width) from a PNG header, read before decoding so memory stays bounded."""
    if raw[:8] != b"\x89PNG\r\n\x1a\n" or raw[12:16] != b"IHDR" or len(raw) < 24:
        raise fail(source, "(file)", "not a PNG image (the supported image format)")
    w, h = struct.unpack(">II", raw[16:24])
    return h, w


def parse_image(path: str) -> np.ndarray:
    """The blocked mask of a black-and-white PNG: pixels darker than IMAGE_THRESHOLD (after
    alpha over white) are blocked; row 0 is the top row."""
    import io

    from matplotlib import image as mpimg

    raw = read_bytes(path)
    h, w = image_size(raw, path)
    if not (1 <= h <= MAX_SIDE and 1 <= w <= MAX_SIDE):
        raise fail(path, "(image)", f"{w} x {h} pixels: each side must be 1 to {MAX_SIDE}")
    try:
        img = np.asarray(mpimg.imread(io.BytesIO(raw), format="png"), dtype=float)
    except Exception as err:  # noqa: BLE001 - whatever the decoder raises, the file is bad input
        raise fail(path, "(image)", f"cannot decode the PNG: {' '.join(str(err).split())[:80]}") from None
    if img.max(initial=0.0) > 1.0:
        img = img / 255.0
    if img.ndim == 3:
        alpha = img[..., 3] if img.shape[2] == 4 else 1.0
        grey = img[..., :3].mean(axis=2) if img.shape[2] >= 3 else img[..., 0]
        img = grey * alpha + (1.0 - alpha)
    if img.shape != (h, w):
        raise fail(path, "(image)", "the decoded size differs from the header's")
    return img < IMAGE_THRESHOLD


def outline_rings(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The boundary of the blocked cells as rings: vertex coordinates (x = column, y = row) and
    each vertex's ring number, collinear vertices merged, rings not repeating their first vertex.
    Every boundary edge is directed with its blocked cell on the left (in x, y), so outer rings
    have positive signed area and holes negative; where two blocked cells touch only at a
    corner the walk turns left, keeping them apart."""
    h, w = mask.shape
    if h * w == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    pad = np.zeros((h + 2, w + 2), dtype=bool)
    pad[1:-1, 1:-1] = mask
    starts, ends = [], []
    # horizontal edges on row line r (between rows r-1 and r), column c..c+1
    above, below = pad[:-1, 1:-1], pad[1:, 1:-1]
    r, c = np.nonzero(below & ~above)
    starts.append(np.column_stack([c, r]))
    ends.append(np.column_stack([c + 1, r]))
    r, c = np.nonzero(above & ~below)
    starts.append(np.column_stack([c + 1, r]))
    ends.append(np.column_stack([c, r]))
    # vertical edges on column line c (between columns c-1 and c), row r..r+1
    left, right = pad[1:-1, :-1], pad[1:-1, 1:]
    r, c = np.nonzero(left & ~right)
    starts.append(np.column_stack([c, r]))
    ends.append(np.column_stack([c, r + 1]))
    r, c = np.nonzero(right & ~left)
    starts.append(np.column_stack([c, r + 1]))
    ends.append(np.column_stack([c, r]))
    a, b = np.concatenate(starts), np.concatenate(ends)
    if len(a) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    if len(a) > MAX_OUTLINE_EDGES:
        raise OutlineTooLarge(len(a))
    key_a = (a[:, 1] * (w + 1) + a[:, 0]).tolist()
    out_of: dict[int, list[int]] = {}
    for k, v in enumerate(key_a):
        out_of.setdefault(v, []).append(k)
    key_b = (b[:, 1] * (w + 1) + b[:, 0]).tolist()
    d = (b - a).tolist()
    used = np.zeros(len(a), dtype=bool)
    order: list[int] = []
    ring_of: list[int] = []
    for first in range(len(a)):
        if used[first]:
            continue
        k = first
        used[k] = True
        ring = len(ring_of) and ring_of[-1] + 1
        order.append(k)
        ring_of.append(ring)
        while True:
            options = [j for j in out_of[key_b[k]] if not used[j]]
            if not options:
                break
            if len(options) > 1:  # a corner shared by two blocked cells: the left turn
                dx, dy = d[k]
                options.sort(key=lambda j: -(dx * d[j][1] - dy * d[j][0]))
            k = options[0]
            used[k] = True
            order.append(k)
            ring_of.append(ring)
    idx, rid = np.array(order), np.array(ring_of)
    first_of = np.flatnonzero(np.diff(rid, prepend=-1))  # where each ring starts in ``idx``
    last_of = np.append(first_of[1:], len(idx)) - 1
    prev = np.arange(len(idx)) - 1
    prev[first_of] = last_of
    dirs = (b - a)[idx]
    corner = np.any(dirs != dirs[prev], axis=1)  # keep the corners only (collinear vertices merged)
    return a[idx][corner].astype(float), rid[corner]


class OutlineTooLarge(ValueError):
    def __init__(self, edges: int) -> None:
        super().__init__(edges)
        self.edges = edges


def traced(mask: np.ndarray) -> list[Polygon]:
    """The blocked cells' union as polygons with holes (y down, cell (c, r) = [c, c+1] x [r, r+1])."""
    pts, rid = outline_rings(mask)
    if len(pts) == 0:
        return []
    rings = shapely.linearrings(pts, indices=rid)
    nxt = np.roll(pts, -1, axis=0)
    starts = np.flatnonzero(np.diff(rid, prepend=-1))
    nxt[np.append(starts[1:], len(pts)) - 1] = pts[starts]  # each ring's last vertex closes to its first
    area = np.add.reduceat(pts[:, 0] * nxt[:, 1] - nxt[:, 0] * pts[:, 1], starts)  # twice the signed area
    outer, holes = rings[area > 0], rings[area < 0]
    shells = shapely.polygons(outer)
    inner: dict[int, list] = {}
    if len(holes):
        h_idx, s_idx = shapely.STRtree(shells).query(shapely.polygons(holes), predicate="within")
        areas = shapely.area(shells)
        best: dict[int, int] = {}
        for hi, si in zip(h_idx.tolist(), s_idx.tolist()):
            if hi not in best or areas[si] < areas[best[hi]]:
                best[hi] = si
        for hi, si in best.items():
            inner.setdefault(si, []).append(holes[hi])
    polys = shells.copy()
    for si, hs in inner.items():
        polys[si] = shapely.polygons(outer[si], hs)
    out = []
    for poly, valid in zip(polys.tolist(), shapely.is_valid(polys).tolist()):
        # a ring through a corner twice (two free cells of one hole meeting there) is split there
        out.extend([poly] if valid else shapely.get_parts(shapely.make_valid(poly)).tolist())
    return [p for p in out if isinstance(p, Polygon) and p.area > 0]


def _shapes(mask: np.ndarray, source: str) -> MapShapes:
    if not mask.any():
        raise fail(source, "map", "no blocked cell")
    try:
        parts = traced(mask)
    except OutlineTooLarge as err:
        raise fail(source, "map", f"the blocked cells' outline has more than {MAX_OUTLINE_EDGES} cell edges "
                                  f"({err.edges}), the supported maximum") from None
    h, w = mask.shape
    corners = shapely.bounds(np.array(parts, dtype=object))[:, :2].astype(int).tolist() if parts else []
    labels = [f"blocked region at column {x0}, row {y0}" for x0, y0 in corners]
    return MapShapes(source, tuple(parts), tuple(labels), (0.0, 0.0, float(w), float(h)), y_down=True, cell=1.0)


def read_movingai(path: str) -> MapShapes:
    return _shapes(parse_movingai(read_text(path), path), path)


def read_image(path: str) -> MapShapes:
    return _shapes(parse_image(path), path)
