"""Occupancy grids: MovingAI ``.map`` files and black-and-white images.

A blocked cell (column c, row r, row 0 at the top) is the square [c, c+1] x [r, r+1] in map
coordinates (y down, as MovingAI's (x, y) = (column, row)); the obstacles are the union of the
blocked squares, traced into polygons (holes kept), built from the row runs merged into
rectangles so the union stays fast. The map's extent is the whole grid.
"""

from __future__ import annotations

import re
import struct

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from .polygons import MapShapes, fail, read_bytes, read_text

MAX_SIDE = 1024  # cells per side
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


def traced(mask: np.ndarray) -> shapely.Geometry:
    """Union of the blocked cells' squares (y down): row runs, merged downwards into rectangles."""
    h, w = mask.shape
    rects: list[Polygon] = []
    open_runs: dict[tuple[int, int], int] = {}  # (c0, c1) -> first row
    for r in range(h + 1):
        runs = set()
        if r < h:
            row = np.concatenate([[False], mask[r], [False]]).astype(np.int8)
            d = np.diff(row)
            runs = set(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))
        for run in list(open_runs):
            if run not in runs:
                rects.append(box(run[0], open_runs.pop(run), run[1], r))
        for run in runs:
            open_runs.setdefault(run, r)
    return shapely.union_all(rects) if rects else shapely.GeometryCollection()


def _shapes(mask: np.ndarray, source: str) -> MapShapes:
    if not mask.any():
        raise fail(source, "map", "no blocked cell")
    union = traced(mask)
    parts = list(union.geoms) if hasattr(union, "geoms") else [union]
    h, w = mask.shape
    labels = []
    for p in parts:
        x0, y0, _, _ = p.bounds
        labels.append(f"blocked region at column {int(x0)}, row {int(y0)}")
    return MapShapes(source, tuple(parts), tuple(labels), (0.0, 0.0, float(w), float(h)), y_down=True, cell=1.0)


def read_movingai(path: str) -> MapShapes:
    return _shapes(parse_movingai(read_text(path), path), path)


def read_image(path: str) -> MapShapes:
    return _shapes(parse_image(path), path)
