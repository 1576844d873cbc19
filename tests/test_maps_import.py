"""``ntrailer import``: the obstacles only grow, the frame is the one stated, bad maps are refused.

The containment rule is checked with shapely against obstacles built here from the test maps'
own numbers (not from the importer): every original obstacle lies outside the free region the
imported segments leave around the start, and that free region keeps everything farther than
the tolerance from an obstacle.
"""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import affinity
from shapely.geometry import LineString, Point, Polygon, box

from ntrailer_sym import cli
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.maps import importer, polygons
from ntrailer_sym.scenario import load, read_toml

DATA = PROJECT_ROOT / "tests" / "data" / "maps"
ROBOT0 = str(PROJECT_ROOT / "scenarios" / "maps" / "robot_n0.toml")
ROBOT1 = str(PROJECT_ROOT / "scenarios" / "maps" / "robot_n1.toml")


def _free_face(doc: dict) -> shapely.Geometry:
    """The region bounded by the imported segments and the walls that holds the start."""
    eta1, eta2 = doc["workspace"]["eta1"], doc["workspace"]["eta2"]
    lines = [LineString([s["from"], s["to"]]) for s in doc.get("lines", [])]
    lines.append(box(-eta1, -eta2, eta1, eta2).exterior)
    faces = shapely.get_parts(shapely.polygonize(list(shapely.get_parts(shapely.union_all(lines)))))
    start = Point(doc["start"]["position"])
    holding = [f for f in faces if f.covers(start)]
    assert len(holding) == 1
    face = holding[0]
    # faces nested in this one (obstacles inside it) are not part of the free region
    inner = [f for f in faces if f is not face and face.contains(f.representative_point()) and f.within(face)]
    return face.difference(shapely.union_all(inner)) if inner else face


def _check_containment(doc: dict, originals: list[Polygon], tolerance: float) -> None:
    free = _free_face(doc)
    for poly in originals:
        assert free.intersection(poly).area <= 1e-7 * poly.area, "an original obstacle reaches the free region"
        for xy in poly.exterior.coords:
            assert not free.buffer(-1e-7).contains(Point(xy))
    eta1, eta2 = doc["workspace"]["eta1"], doc["workspace"]["eta2"]
    ws = box(-eta1, -eta2, eta1, eta2)
    needed = ws.difference(shapely.union_all(originals).buffer(tolerance * 1.001, join_style="mitre",
                                                               mitre_limit=10.0))
    part = [p for p in shapely.get_parts(needed) if p.covers(Point(doc["start"]["position"]))]
    assert part, "the start should be farther than the tolerance from every obstacle"
    assert part[0].difference(free).area <= 1e-6 * ws.area, "free space beyond the tolerance was claimed"


def test_svg_import_contains_every_element_and_states_its_frame():
    tol = 1.0
    imp = importer.build(str(DATA / "small.svg"), ROBOT1, (18.0, 50.0, 0.0), (185.0, 75.0), tolerance=tol)
    doc = imp.document
    assert (doc["workspace"]["eta1"], doc["workspace"]["eta2"]) == (100.0, 50.0)  # viewBox 200 x 100
    assert doc["start"]["position"] == [-82.0, 0.0] and doc["target"]["position"] == [85.0, -25.0]

    def frame(g):  # the viewBox centre to the origin, y up
        return affinity.scale(affinity.translate(g, -100.0, -50.0), 1.0, -1.0, origin=(0, 0))

    turned = affinity.rotate(box(120, 50, 150, 62), 30.0, origin=(130.0, 60.0))  # rotate(30,120,60) after translate(10)
    bez = [(((1 - t) ** 3 * 60 + 3 * (1 - t) ** 2 * t * 70 + 3 * (1 - t) * t ** 2 * 90 + t ** 3 * 100) + 10,
            (1 - t) ** 3 * 70 + 3 * (1 - t) ** 2 * t * 60 + 3 * (1 - t) * t ** 2 * 60 + t ** 3 * 70)
           for t in np.linspace(0, 1, 400)]
    curved = Polygon([*bez, (110, 85), (70, 85)])
    originals = [box(50, 20, 80, 45), turned, curved, Point(170, 30).buffer(8.0, 256),  # a fine circle
                 Polygon([(20, 80), (35, 95), (10, 95)])]
    _check_containment(doc, [frame(p) for p in originals], tol)
    loaded = load_written(imp)
    assert loaded.shape.m == imp.segments > 0


def load_written(imp, tmp_dir=None):
    import tempfile
    from pathlib import Path

    folder = Path(tmp_dir or tempfile.mkdtemp())
    path = importer.write(imp, str(folder / "imported.toml"))
    assert read_toml(path) == imp.document  # the TOML written reads back to the same document
    return load(path)


@pytest.mark.parametrize("tol", [0.0, 0.5, 2.0])
def test_movingai_grid_contains_every_blocked_cell(tol):
    imp = importer.build(str(DATA / "small.map"), ROBOT0, (1.5, 0.5, 0.0), (14.5, 9.0), scale=4.0, tolerance=tol)
    doc = imp.document
    assert (doc["workspace"]["eta1"], doc["workspace"]["eta2"]) == (32.0, 20.0)  # 16 x 10 cells of 4 units
    rows = (DATA / "small.map").read_text().splitlines()[4:]
    cells = [box(4 * (c - 8), -4 * (r + 1 - 5), 4 * (c + 1 - 8), -4 * (r - 5))
             for r, row in enumerate(rows) for c, ch in enumerate(row) if ch in "@OTW"]
    assert len(cells) == 4 * 3 + 1 + 3 + 5 + 3 + 1 + 10
    _check_containment(doc, cells, tol)
    if tol == 0.0:  # exact outline: the free region is exactly the workspace minus the cells' union
        free = _free_face(doc)
        ws = box(-32, -20, 32, 20)
        assert free.symmetric_difference(ws.difference(shapely.union_all(cells))).area < 1e-9
    load_written(imp)


def test_geojson_keeps_holes_and_wkt_matches_it():
    tol = 0.5
    outer = Polygon([(20, 10), (50, 10), (50, 30), (20, 30)], [[(30, 15), (40, 15), (40, 25), (30, 25)]])
    others = [Polygon([(70, 35), (90, 35), (80, 50)]), box(95, 5, 110, 20)]
    imp = importer.build(str(DATA / "small.geojson"), ROBOT0, (5.0, 45.0, 0.0), (115.0, 50.0), tolerance=tol)
    doc = imp.document
    assert (doc["workspace"]["eta1"], doc["workspace"]["eta2"]) == (60.0, 30.0)  # from bbox
    shifted = [affinity.translate(p, -60.0, -30.0) for p in (outer, *others)]  # y up: no flip
    _check_containment(doc, shifted, tol)
    hole_sides = [s for s in doc["lines"] if all(-30.0 <= c[0] <= -20.0 and -15 <= c[1] <= -5
                                                 for c in (s["from"], s["to"]))]
    assert hole_sides, "the hole's boundary is kept (free space inside the shed)"
    wkt = importer.build(str(DATA / "small.wkt"), ROBOT0, (5.0, 45.0, 0.0), (115.0, 50.0), tolerance=tol,
                         bounds=(0.0, 0.0, 120.0, 60.0))
    _check_containment(wkt.document, [affinity.translate(p, -60.0, -30.0) for p in
                                      (Polygon(outer.exterior), *others)], tol)
    load_written(imp)


polygon_points = st.lists(st.tuples(st.floats(-40, 40), st.floats(-40, 40)), min_size=3, max_size=12)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(polygon_points, min_size=1, max_size=5), st.floats(0.0, 5.0))
def test_grow_simplify_contains_and_stays_within_tolerance(rings, tol):
    polys = []
    for ring in rings:
        hull = shapely.MultiPoint(ring).convex_hull.buffer(0)
        if isinstance(hull, Polygon) and hull.area > 1.0:
            polys.append(hull)
    if not polys:
        return
    union = shapely.union_all(polys)
    grown = polygons.grow_simplify(union, tol, (50.0, 50.0))
    assert grown.buffer(1e-7).covers(union)
    assert union.buffer(tol + 1e-7, join_style="mitre", mitre_limit=10.0).covers(grown)
    seg = polygons.segments(grown, (50.0, 50.0))
    assert len(seg) >= 3 and np.all(np.abs(seg) <= 50.0 + 1e-9)


def _cli(capsys, *argv) -> tuple[int, str]:
    code = cli.main(["import", *argv])
    err = capsys.readouterr().err
    return code, err


@pytest.mark.parametrize("name, text, expected", [
    ("bowtie.geojson", '{"type": "Polygon", "coordinates": [[[0,0],[10,10],[10,0],[0,10],[0,0]]]}',
     "coordinates: self-intersecting polygon"),
    ("line.geojson", '{"type": "LineString", "coordinates": [[0,0],[10,10]]}', "not a polygon"),
    ("open.geojson", '{"type": "Polygon", "coordinates": [[[0,0],[10,0],[10,10]]]}', "not closed"),
    ("bad.json", '{"type": ', "not valid JSON"),
    ("deep.json", "[" * 100000 + "]" * 100000, "(document)"),
    ("open.svg", '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 10 10"><path d="M 1 1 L 5 1 L 5 5"/></svg>',
     "not closed"),
    ("arc.svg", '<svg xmlns="http://www.w3.org/2000/svg"><path d="M 1 1 A 2 2 0 0 1 5 5 Z"/></svg>', "arc"),
    ("bomb.svg", '<?xml version="1.0"?><!DOCTYPE s [<!ENTITY a "aaaa">]><svg>&a;</svg>', "entity"),
    ("char.map", "type octile\nheight 2\nwidth 3\nmap\n..@\n.X.\n", "map row 1 column 1: unknown grid character 'X'"),
    ("short.map", "type octile\nheight 3\nwidth 3\nmap\n...\n...\n", "height 3 but 2 rows"),
    ("huge.map", "type octile\nheight 100000\nwidth 3\nmap\n", "height: must be an integer from 1 to 1024"),
    ("bad.wkt", "POLYGON ((0 0, 1 0, 1 1))\n", "not valid WKT"),
    ("point.wkt", "POINT (1 1)\n", "not a polygon"),
    ("fake.png", "not a png", "not a PNG"),
    ("map.txt", "whatever", "unknown map format"),
])
def test_bad_maps_get_one_line_naming_the_file_and_element(tmp_path, capsys, name, text, expected):
    path = tmp_path / name
    path.write_text(text)
    code, err = _cli(capsys, str(path), "--robot", ROBOT0, "--start", "1", "1", "0", "--target", "2", "2",
                     "--out", str(tmp_path / "out.toml"))
    assert code == 2
    assert err.count("\n") == 1 and err.startswith(f"ntrailer: error: {path}: ") and expected in err, err
    assert not (tmp_path / "out.toml").exists()


def test_start_inside_an_obstacle_and_too_many_segments_are_refused(tmp_path, capsys):
    out = str(tmp_path / "out.toml")
    big = tmp_path / "big.geojson"
    big.write_text('{"type": "Polygon", "bbox": [0, 0, 200, 200], '
                   '"coordinates": [[[20,20],[180,20],[180,180],[20,180],[20,20]]]}')
    code, err = _cli(capsys, str(big), "--robot", ROBOT0, "--start", "100", "100", "0", "--target", "5", "5",
                     "--out", out)
    assert code == 2 and "start.position: the tractor (with clearances) lies inside the map's obstacle" in err
    code, err = _cli(capsys, str(big), "--robot", ROBOT0, "--start", "5", "10", "90", "--target", "100", "100",
                     "--out", out)
    assert code == 2 and "target.position: the target lies inside" in err
    def checker(h: int, w: int) -> str:
        rows = ["".join("@" if (r + c) % 2 == 0 and r % 4 and c % 4 else "." for c in range(w)) for r in range(h)]
        path = tmp_path / f"checker{h}.map"
        path.write_text(f"type octile\nheight {h}\nwidth {w}\nmap\n" + "\n".join(rows) + "\n")
        return str(path)

    code, err = _cli(capsys, checker(60, 100), "--robot", ROBOT0, "--start", "0.5", "0.5", "0", "--target", "99",
                     "59", "--scale", "10", "--tolerance", "0", "--out", out)
    assert code == 2 and "segments after simplifying within tolerance 0" in err and "give a larger --tolerance" in err
    code, err = _cli(capsys, checker(160, 200), "--robot", ROBOT0, "--start", "0.5", "0.5", "0", "--target", "199",
                     "159", "--scale", "10", "--out", out)
    assert code == 2 and "polygon sides, more than the 20000 that are simplified" in err
    assert not (tmp_path / "out.toml").exists()


def test_cli_writes_a_scenario_that_loads(tmp_path, capsys):
    out = tmp_path / "grid.toml"
    code = cli.main(["import", str(DATA / "small.map"), "--robot", ROBOT1, "--start", "4", "0.6", "0",
                     "--target", "14.5", "9", "--scale", "4", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0 and "obstacles grown by at most 4" in printed  # default: one cell
    sc = load(out)
    assert sc.robot.trailers == 1 and sc.shape.q == 0 and sc.shape.m > 0


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(st.sampled_from([".svg", ".geojson", ".wkt", ".map", ".png"]),
       st.one_of(st.binary(max_size=300), st.text(alphabet='{}[]":,0123456789.-eE MLHVZCmlhvzc<>/=svgpath d'
                                                  'typePolygonoctilemap\n@.TW', max_size=300)))
def test_hostile_maps_never_raise_anything_but_a_map_error(tmp_path_factory, suffix, content):
    path = tmp_path_factory.mktemp("fuzz") / f"m{suffix}"
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    try:
        shapes = importer.read_map(str(path))
    except polygons.MapError as err:
        assert "\n" not in str(err) and str(err).startswith(str(path))
    else:
        assert all(p.is_valid and p.area > 0 for p in shapes.polygons)


SVG_HEAD = '<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 100 100">'


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.text(alphabet="MLHVZCSQTmlhvzcsqt0123456789.-e, ", max_size=80),
       st.text(alphabet="translaterotescal()0123456789.-, matrix", max_size=40))
def test_hostile_svg_paths_and_transforms(tmp_path_factory, d, transform):
    path = tmp_path_factory.mktemp("svg") / "m.svg"
    path.write_text(f'{SVG_HEAD}<g transform="{transform}"><path d="{d}"/></g></svg>')
    try:
        importer.read_map(str(path))
    except polygons.MapError as err:
        assert "\n" not in str(err)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.recursive(st.one_of(st.none(), st.booleans(), st.floats(allow_nan=True), st.integers(), st.text(max_size=5)),
                    lambda c: st.one_of(st.lists(c, max_size=4),
                                        st.dictionaries(st.sampled_from(["type", "coordinates", "features",
                                                                         "geometry", "geometries", "bbox"]), c,
                                                        max_size=4)), max_leaves=30),
       st.sampled_from(["Polygon", "MultiPolygon", "Feature", "FeatureCollection", "GeometryCollection"]))
def test_hostile_geojson_structures(tmp_path_factory, body, kind):
    import json

    doc = {"type": kind, "coordinates": body, "features": body, "geometry": body, "geometries": body}
    path = tmp_path_factory.mktemp("gj") / "m.geojson"
    try:
        path.write_text(json.dumps(doc))
    except ValueError:
        return
    try:
        importer.read_map(str(path))
    except polygons.MapError as err:
        assert "\n" not in str(err)


def test_oversized_map_is_refused_unread(tmp_path, capsys):
    path = tmp_path / "big.svg"
    with path.open("wb") as fh:
        fh.truncate(polygons.MAX_MAP_BYTES + 10)
    code, err = _cli(capsys, str(path), "--robot", ROBOT0, "--start", "1", "1", "0", "--target", "2", "2",
                     "--out", str(tmp_path / "o.toml"))
    assert code == 2 and "too large" in err


def test_black_and_white_png_reads_as_the_same_grid(tmp_path):
    from matplotlib import image as mpimg

    rows = (DATA / "small.map").read_text().splitlines()[4:]
    pixels = np.array([[0.0 if ch in "@OTW" else 1.0 for ch in row] for row in rows])
    png = tmp_path / "small.png"
    mpimg.imsave(png, np.dstack([pixels] * 3))  # black blocked, white free, row 0 at the top
    args = ((4.0, 0.6, 0.0), (14.5, 9.0))
    from_png = importer.build(str(png), ROBOT0, *args, scale=4.0, tolerance=0.0).document
    from_map = importer.build(str(DATA / "small.map"), ROBOT0, *args, scale=4.0, tolerance=0.0).document
    assert from_png["workspace"] == from_map["workspace"]
    assert sorted(map(str, from_png["lines"])) == sorted(map(str, from_map["lines"]))


@settings(max_examples=120, deadline=None)
@given(st.integers(1, 14), st.integers(1, 14), st.floats(0.05, 0.95), st.integers(0, 2**32 - 1))
def test_traced_grid_is_exactly_the_union_of_the_blocked_squares(h, w, frac, seed):
    from ntrailer_sym.maps import grid

    mask = np.random.default_rng(seed).random((h, w)) < frac
    polys = grid.traced(mask)
    if not mask.any():
        assert polys == []
        return
    squares = shapely.union_all([box(c, r, c + 1, r + 1) for r, c in zip(*np.nonzero(mask))])
    traced = shapely.MultiPolygon(polys)
    assert all(p.is_valid for p in polys)
    assert traced.symmetric_difference(squares).area == pytest.approx(0.0, abs=1e-12)
    assert traced.area == pytest.approx(float(mask.sum()))
