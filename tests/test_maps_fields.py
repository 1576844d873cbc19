"""``ntrailer fields --maps``: the bundled maps and their pair files, and refused pair files."""

from __future__ import annotations

import pytest

from ntrailer_sym import cli, fields
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.maps import benchmark
from ntrailer_sym.scenario import ScenarioError

MAPS = PROJECT_ROOT / "scenarios" / "maps"


def test_every_bundled_pair_imports_for_a_car_and_for_trailers():
    cases = benchmark.read_cases(MAPS)
    assert {c.map_name for c in cases} == {"parking", "warehouse", "campus"}
    trailers = {}
    for case in cases:
        sc = benchmark.scenario_of(case)  # the importer's and the loader's checks
        trailers.setdefault(case.map_name, set()).add(sc.robot.trailers)
        assert sc.shape.q == 0 and 0 < sc.shape.m <= 100
    assert all(ns == {0, 1, 2} for ns in trailers.values()), trailers


@pytest.mark.parametrize("text, expected", [
    ('map = 3\n[[pairs]]\nname="a"\nrobot="r.toml"\nstart=[0,0,0]\ntarget=[1,1]\n', "map: must be the map's"),
    ('map = "m.svg"\n', "pairs: must be an array of tables"),
    ('map = "m.svg"\n[[pairs]]\nname="a"\nrobot="r.toml"\nstart=[0,0]\ntarget=[1,1]\n',
     "pairs[0].start: must be a list of 3 finite numbers"),
    ('map = "m.svg"\n[[pairs]]\nname="a"\nrobot="r.toml"\ntarget=[1,1]\n', "pairs[0].start: missing key"),
    ('map = "m.svg"\nspeed = 3\n', "speed: unknown key"),
])
def test_bad_pair_files_get_one_line(tmp_path, capsys, text, expected):
    (tmp_path / "pairs.toml").write_text(text)
    code = cli.main(["fields", "--maps", str(tmp_path), "--out", str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and expected in err and str(tmp_path / "pairs.toml") in err, err


def test_a_folder_without_pair_files_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match="no pair file"):
        benchmark.read_cases(tmp_path)


def test_a_refused_pair_is_a_row_not_a_crash(tmp_path):
    (tmp_path / "pairs.toml").write_text(
        f'map = "{MAPS / "campus.geojson"}"\n[[pairs]]\nname="inside"\nrobot="{MAPS / "robot_n0.toml"}"\n'
        'start=[50,80,0]\ntarget=[140,92]\n')
    rows = benchmark.evaluate_case(benchmark.read_cases(tmp_path)[0])
    assert [r["outcome"] for r in rows] == ["invalid-scene"] * 2 and "lies inside" in rows[0]["note"]


@pytest.mark.slow
def test_a_bundled_pair_runs_both_ways_with_the_planner_columns():
    case = next(c for c in benchmark.read_cases(MAPS) if c.map_name == "campus" and c.name == "car-across")
    rows = benchmark.evaluate_case(case)
    assert [r["strategy"] for r in rows] == ["pure", "escape"]
    for r in rows:
        assert set(fields.ROW_FIELDS) <= set(r) and r["collision"] is False
        assert (r["curvature_max"] is None) == (r["path_length"] < 1.0)
    table = fields.markdown(fields.aggregate(rows))
    assert "median curvature max" in table and "max hitch angle deg" in table


@pytest.mark.slow
@pytest.mark.parametrize("pair_file", ["parking.toml", "warehouse.toml", "campus.toml"])
def test_an_imported_svg_grid_and_geojson_map_runs_with_ntrailer_run(tmp_path, capsys, pair_file):
    """The car pair of each bundled map, imported by the command line and run unchanged."""
    import json

    from ntrailer_sym.scenario import read_toml

    spec = read_toml(MAPS / pair_file)
    pair = spec["pairs"][0]
    out = tmp_path / "imported.toml"
    assert cli.main(["import", str(MAPS / spec["map"]), "--robot", str(MAPS / pair["robot"]),
                     "--start", *map(str, pair["start"]), "--target", *map(str, pair["target"]),
                     "--scale", str(spec.get("scale", 1.0)), "--out", str(out)]) == 0
    assert cli.main(["run", str(out), "--out", str(tmp_path / "run"), "--t-final", "5"]) == 0
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["clearance_min"] > 0.0 and summary["path_length"] > 0.0
