"""Sweeps: spec parsing, parallel runs, resume, error rows, summary, Dask executor.

Uses the tiny 1-trailer scenario tests/data/sweep_tiny.toml (q = 1, m = 1, short horizon),
with kernels from the session's kernel folder (conftest ``kernel_dir``; NTRAILER_GENERATED_DIR,
which worker processes inherit).
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ntrailer_sym import geometry, scenario, sweep
from ntrailer_sym.sweep import SweepError, paths, worker

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"
SPEC = DATA / "sweep_tiny_spec.toml"
ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module", autouse=True)
def generated_dir(kernel_dir):
    """Kernels for the tiny shapes: the session's kernel folder (conftest), compiled there once."""
    path = kernel_dir
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("NTRAILER_GENERATED_DIR", None)
    else:
        os.environ["NTRAILER_GENERATED_DIR"] = old


def rows_of(out_dir: Path) -> list[dict]:
    with open(out_dir / sweep.RESULTS_CSV, newline="") as f:
        return list(csv.DictReader(f))


def spec_file(tmp_path: Path, body: str, name: str = "spec.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'base = "{TINY}"\n' + textwrap.dedent(body))
    return path


def parse(body: str) -> sweep.SweepSpec:
    return sweep.parse_spec(tomllib.loads('base = "sweep_tiny.toml"\n' + textwrap.dedent(body)), DATA / "x.toml")


# ----------------------------------------------------------------------------- spec parsing
def test_escape_keys_are_field_paths_even_without_an_escape_table():
    """[escape] is optional in a scenario (every key has a default): its keys can be overridden
    or swept on a base file without it, and reach the loaded scenario; unknown keys still fail."""

    doc = tomllib.loads((Path(__file__).parents[1] / "scenarios" / "scenario1.toml").read_text())
    assert "escape" not in doc
    path = sweep.parse_path("escape.search_rollouts")
    assert paths.check_path(doc, path) is None
    paths.assign(doc, path, 0)
    assert scenario.parse(doc, "s1.toml").escape.search_rollouts == 0
    for bad in ("escape.search_rolouts", "escape.search_rollouts.x"):
        with pytest.raises(ValueError, match="no such field"):
            paths.check_path(tomllib.loads('name = "x"'), sweep.parse_path(bad))


@pytest.mark.parametrize(("text", "value", "read"), [
    ("integration.l_atol", 3e-12, lambda sc: sc.integration.l_atol),
    ("integration.l_rtol", 3e-9, lambda sc: sc.integration.l_rtol),
    ("integration.stall_time", 7.5, lambda sc: sc.integration.stall_time),
])
def test_optional_field_absent_from_the_base_file_can_be_set(text, value, read):
    """A field the file leaves at its default is still a field: sweeps and tune may vary it,
    and the parser reads the value set (its default is different)."""
    doc = tomllib.loads((ROOT / "scenarios" / "scenario1.toml").read_text())
    path = sweep.parse_path(text)
    assert paths.check_path(doc, path) is None
    assert read(scenario.parse(copy.deepcopy(doc), "s1.toml")) != value
    paths.assign(doc, path, value)
    assert read(scenario.parse(doc, "s1.toml")) == value
    with pytest.raises(ValueError, match="no such field"):
        paths.check_path(doc, sweep.parse_path(text + "x"))


def test_field_paths():
    assert sweep.parse_path("ellipses[2].semi_axes[0]") == ("ellipses", 2, "semi_axes", 0)
    assert sweep.parse_path("control.xi") == ("control", "xi")
    assert sweep.format_path(("start", "position", 1)) == "start.position[1]"
    for bad in ("", "a..b", "a[x]", "1a", "a[0"):
        with pytest.raises(ValueError):
            sweep.parse_path(bad)


def test_values_range_grid():
    spec = parse("""
        [[axes]]
        field = "convergence.delta1"
        values = [1, 2.5]
        [[axes]]
        field = "control.xi"
        range = {start = 0.001, stop = 0.1, num = 3, log = true}
        [[axes]]
        field = "start.angles_deg[1]"
        range = {start = -10.0, stop = 10.0, step = 10.0}
    """)
    assert [a.values for a in spec.axes] == [(1.0, 2.5), (0.001, 0.01, 0.1), (-10.0, 0.0, 10.0)]
    runs = list(spec.runs())
    assert len(runs) == 18 == spec.size()
    assert len({r.run_id for r in runs}) == 18
    # ids depend on the values only: the same spec parsed again gives the same ids
    again = [r.run_id for r in parse("""
        [[axes]]
        field = "convergence.delta1"
        values = [1.0, 2.5]
        [[axes]]
        field = "control.xi"
        values = [0.001, 0.01, 0.1]
        [[axes]]
        field = "start.angles_deg[1]"
        values = [-10, 0, 10]
    """).runs()]
    assert again == [r.run_id for r in runs]
    # integers stay integers for integer fields
    spec = parse("""
        [[axes]]
        field = "integration.record_every"
        range = {start = 1, stop = 5, step = 2}
    """)
    assert spec.axes[0].values == (1, 3, 5)


def test_samples_reproducible_and_lhs():
    body = """
        [[axes]]
        field = "convergence.delta1"
        samples = {n = 10, low = 1.0, high = 11.0, kind = "lhs", seed = 7}
        group = "g"
        [[axes]]
        field = "convergence.delta2"
        samples = {n = 10, low = 0.1, high = 10.0, kind = "lhs", log = true}
        group = "g"
        [[axes]]
        field = "control.xi"
        samples = {n = 3, low = 0.001, high = 0.01, seed = 1}
    """
    a, b = parse(body), parse(body)
    assert [x.values for x in a.axes] == [x.values for x in b.axes]
    assert len(list(a.runs())) == 10 * 3  # the group is sampled jointly, the third axis is crossed
    d1 = np.array(a.axes[0].values)
    assert sorted(np.floor(d1 - 1.0).astype(int)) == list(range(10))  # one sample per stratum
    d2 = np.log10(np.array(a.axes[1].values))  # log-uniform strata over [-1, 1]
    assert sorted(np.floor((d2 + 1) / 0.2).astype(int)) == list(range(10))
    assert all(0.001 <= v < 0.01 for v in a.axes[2].values)
    other = parse(body.replace("seed = 7", "seed = 8"))
    assert other.axes[0].values != a.axes[0].values
    rnd = parse("""
        [[axes]]
        field = "convergence.delta1"
        samples = {n = 5, low = 1.0, high = 2.0, kind = "random", seed = 3}
    """)
    assert rnd.axes[0].values == parse("""
        [[axes]]
        field = "convergence.delta1"
        samples = {n = 5, low = 1.0, high = 2.0, kind = "random", seed = 3}
    """).axes[0].values


@pytest.mark.parametrize("body, where", [
    ('[[axes]]\nfield = "control.nope"\nvalues = [1]', "axes[0].field"),
    ('[[axes]]\nfield = "start.position[5]"\nvalues = [1]', "axes[0].field"),
    ('[[axes]]\nfield = "mdt"\nvalues = [1]', "axes[0].field"),
    ('[[axes]]\nfield = "control.xi"\nvalues = [1]\nrange = {start = 1, stop = 2, num = 2}', "axes[0]"),
    ('[[axes]]\nfield = "control.xi"', "axes[0]"),
    ('[[axes]]\nfield = "control.xi"\nrange = {start = 1, stop = 2, num = 0}', "axes[0].range.num"),
    ('[[axes]]\nfield = "control.xi"\nrange = {start = 1, stop = 2, step = -1}', "axes[0].range.step"),
    ('[[axes]]\nfield = "control.xi"\nsamples = {n = 3, low = 2, high = 1}', "axes[0].samples"),
    ('[[axes]]\nfield = "control.xi"\nsamples = {n = 3, low = 1, high = 2, kind = "sobol"}', "axes[0].samples.kind"),
    ('[[axes]]\nfield = "control.xi"\nvalues = ["a"]', "axes[0].values[0]"),
    ('[[axes]]\nfield = "control.xi"\nvalues = [1]\ngroup = "g"', "axes[0].group"),
    ('[[axes]]\nfield = "robot.trailers"\nvalues = [1.5]', "axes[0].values[0]"),
    ('[[axes]]\nfield = "control.xi"\nsamples = {n = 3, low = 1, high = 2}\ngroup = "g"\n'
     '[[axes]]\nfield = "control.chi"\nsamples = {n = 4, low = 1, high = 2}\ngroup = "g"', "axes[1].samples.n"),
    ('[[axes]]\nfield = "control.xi"\nvalues = [1]\n[[axes]]\nfield = "control.xi"\nvalues = [2]', "axes[1].field"),
    ('[overrides]\n"control.nope" = 1', "overrides.control.nope"),
    ('[overrides]\n"start.position[0]" = 0.0\n"start.position[1]" = -8.0', "base"),
    ('[run]\nworkers = 0', "run.workers"),
    ('[run]\nspeed = 1', "run.speed"),
    ('colour = 1', "colour"),
])
def test_bad_spec_names_file_and_field(body, where):
    with pytest.raises(SweepError) as err:
        parse(body)
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"{DATA / 'x.toml'}: {where}: "), message


def test_bad_base_and_missing_file(tmp_path):
    with pytest.raises(SweepError, match=r"spec.toml: base: cannot read"):
        sweep.parse_spec({"base": "nowhere.toml"}, tmp_path / "spec.toml")
    with pytest.raises(SweepError, match=r"missing.toml: cannot read"):
        sweep.load_spec(tmp_path / "missing.toml")
    (tmp_path / "broken.toml").write_text("base = [")
    with pytest.raises(SweepError, match=r"broken.toml: not valid TOML"):
        sweep.load_spec(tmp_path / "broken.toml")


def test_trailer_axis_keeps_document_consistent():
    doc = tomllib.loads(TINY.read_text())
    doc["robot"]["trailer_lengths"] = [2.0]
    doc["start"]["angles_deg"] = [0.0, 10.0]
    doc["control"]["alpha"] = [0.01, 0.02, 0.03]
    doc["control"]["chi"] = [[0.1] * 4, [0.2] * 4]
    sweep.apply_assignments(doc, [(("robot", "trailers"), 3)])
    assert doc["robot"]["trailer_lengths"] == [2.0, 2.0, 2.0]
    assert doc["start"]["angles_deg"] == [0.0, 10.0, 10.0, 10.0]
    assert doc["control"]["alpha"] == [0.01, 0.02, 0.03, 0.03, 0.03]
    assert doc["control"]["chi"] == [[0.1] * 4] + [[0.2] * 4] * 3
    scenario.parse(doc, "resized")  # consistent
    sweep.apply_assignments(doc, [(("robot", "trailers"), 0)])
    assert doc["start"]["angles_deg"] == [0.0] and doc["robot"]["trailer_lengths"] == []
    scenario.parse(doc, "resized")


def test_results_table_drops_truncated_line(tmp_path):
    cols = ("run_id", "a", *sweep.RESULT_COLUMNS)
    path = tmp_path / "results.csv"
    table = sweep.ResultsTable(path, cols)
    for k in range(3):
        table.append({"run_id": f"id{k}", "a": 1.5, "outcome": "converged", "message": "x, \"quoted\""})
    table.close()
    with open(path, "a") as f:
        f.write("id3,2.0,conv")  # a killed writer
    table = sweep.ResultsTable(path, cols)
    assert set(table.done) == {"id0", "id1", "id2"} and table.repaired == 1
    table.append({"run_id": "id3", "a": 2.0, "outcome": "timeout"})
    table.close()
    assert [r["run_id"] for r in csv.DictReader(open(path))] == ["id0", "id1", "id2", "id3"]
    with pytest.raises(SweepError, match="header does not match"):
        sweep.ResultsTable(path, ("run_id", "b", *sweep.RESULT_COLUMNS))


# ----------------------------------------------------------------------------- clearance
@pytest.mark.parametrize("path", [TINY, ROOT / "scenarios" / "scenario1.toml"])
def test_smallest_clearance_equals_geometry(path):
    sc = scenario.load(path)
    n = sc.robot.trailers
    rng = np.random.default_rng(1)
    T = 300
    X = np.zeros((T, n + 5))
    eta1, eta2 = sc.workspace
    X[:, 0] = np.cumsum(rng.normal(0, 0.5, T)) % (1.6 * eta1) - 0.8 * eta1  # wandering, hits things
    X[:, 1] = np.cumsum(rng.normal(0, 0.5, T)) % (1.6 * eta2) - 0.8 * eta2
    X[:, 2] = np.cumsum(rng.normal(0, 0.1, T))
    for i in range(1, n + 1):
        X[:, 2 + i] = X[:, 1 + i] + rng.uniform(-1, 1, T)
    rb = sc.robot
    g = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    for part in (X, X[:1], X[:37], X[100:140]):
        ref = geometry.trajectory_clearance(part, g, sc.ellipse_array(), sc.line_array(), *sc.workspace).minimum
        assert sweep.smallest_clearance(sc, part) == pytest.approx(ref, rel=1e-12, abs=1e-12)


# ----------------------------------------------------------------------------- sweeps
@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The 9-run test spec swept with 2 worker processes."""
    out = tmp_path_factory.mktemp("sweep") / "out"
    t0 = time.perf_counter()
    path = sweep.run_sweep(SPEC, out, workers=2, progress=False)
    return out, path, time.perf_counter() - t0


def test_sweep_writes_one_row_per_run(swept):
    out, path, _ = swept
    assert path == out / "results.csv"
    rows = rows_of(out)
    spec = sweep.load_spec(SPEC)
    assert sorted(r["run_id"] for r in rows) == sorted(r.run_id for r in spec.runs())
    assert list(rows[0]) == list(spec.columns)
    errors = [r for r in rows if r["outcome"] == "error"]
    assert len(errors) == 3 and {r["start.position[1]"] for r in errors} == {"-8.0"}
    assert all("start.position" in r["message"] and "lines[0]" in r["message"] for r in errors)
    ok = [r for r in rows if r["outcome"] != "error"]
    assert {r["outcome"] for r in ok} <= set(sweep.OUTCOMES) and "converged" in {r["outcome"] for r in ok}
    for r in ok:
        for key in ("final_distance", "min_barrier", "min_clearance", "path_length", "sim_time", "wall_time"):
            assert math.isfinite(float(r[key])), (key, r)
        assert int(r["steps_accepted"]) > 0
        assert (r["time_to_converge"] != "") == (r["outcome"] == "converged")
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["status"] == "complete" and manifest["total_runs"] == 9 and manifest["runs_done"] == 9


def test_resume_completes_without_repeating(swept, tmp_path):
    out, _, _ = swept
    work = tmp_path / "out"
    work.mkdir()
    for name in ("results.csv", "sweep.json"):
        (work / name).write_bytes((out / name).read_bytes())
    lines = (work / "results.csv").read_text().splitlines(keepends=True)
    intact = lines[1:3] + lines[5:-1]  # drop rows 3 and 4 ...
    (work / "results.csv").write_text("".join(lines[:1] + intact) + lines[-1][: len(lines[-1]) // 2])
    before = {r["run_id"]: r for r in csv.DictReader(lines[:1] + intact)}  # ... and cut the last one short
    assert len(before) == 6
    sweep.run_sweep(SPEC, work, workers=2, progress=False)
    rows = rows_of(work)
    ids = [r["run_id"] for r in rows]
    assert len(ids) == len(set(ids)) == 9
    assert sorted(ids) == sorted(r["run_id"] for r in rows_of(out))
    for r in rows:  # finished rows were kept as they were, not redone (same wall times)
        if r["run_id"] in before:
            assert r == before[r["run_id"]]
    size = (work / "results.csv").stat().st_size
    sweep.run_sweep(SPEC, work, workers=2, progress=False)  # nothing left to do
    assert (work / "results.csv").stat().st_size == size


def test_resume_refuses_a_different_sweep(swept, tmp_path):
    out, _, _ = swept
    other = spec_file(tmp_path, """
        [overrides]
        "integration.t_final" = 20.0
        [[axes]]
        field = "convergence.delta1"
        values = [1.0, 5.0, 10.0]
        [[axes]]
        field = "start.position[1]"
        values = [0.0, -2.0, -8.0]
    """)
    with pytest.raises(SweepError, match="holds results of a different sweep"):
        sweep.run_sweep(other, out, workers=1, progress=False)


FORKED = pytest.mark.skipif(not sys.platform.startswith("linux"),
                            reason="worker processes are forked only on Linux; the test patches them that way")


@FORKED
def test_failing_runs_become_error_rows(tmp_path, monkeypatch):
    original = worker._simulate

    def flaky(sc, *rest):
        if sc.control.delta1 == 5.0:
            raise RuntimeError("injected failure")
        summary, clearance = original(sc, *rest)
        if sc.control.delta1 == 10.0:
            summary = dict(summary, final_distance=float("nan"))
        return summary, clearance

    monkeypatch.setattr(worker, "_simulate", flaky)  # forked workers inherit it
    spec = spec_file(tmp_path, """
        [run]
        t_final = 20.0
        [[axes]]
        field = "convergence.delta1"
        values = [1.0, 5.0, 10.0]
    """)
    rows = {float(r["convergence.delta1"]): r for r in rows_of(Path(sweep.run_sweep(spec, tmp_path / "out",
                                                                                       workers=2,
                                                                                       progress=False)).parent)}
    assert rows[1.0]["outcome"] != "error"
    assert rows[5.0]["outcome"] == "error" and rows[5.0]["message"] == "RuntimeError: injected failure"
    assert rows[10.0]["outcome"] == "error" and "non-finite final_distance" in rows[10.0]["message"]


@FORKED
def test_a_run_that_kills_its_worker_is_isolated(tmp_path, monkeypatch):
    original = worker._simulate

    def deadly(sc, *rest):
        if sc.control.delta1 == 5.0:
            os._exit(3)  # the worker process dies (like a segfault or the OOM killer)
        return original(sc, *rest)

    monkeypatch.setattr(worker, "_simulate", deadly)
    spec = spec_file(tmp_path, """
        [run]
        t_final = 5.0
        [[axes]]
        field = "convergence.delta1"
        values = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    """)
    rows = {float(r["convergence.delta1"]): r for r in rows_of(sweep.run_sweep(spec, tmp_path / "out", workers=2,
                                                                                 progress=False).parent)}
    assert len(rows) == 8
    assert rows[5.0]["outcome"] == "error" and "worker process died" in rows[5.0]["message"]
    assert all(r["outcome"] != "error" for d, r in rows.items() if d != 5.0), [r["message"] for r in rows.values()]


def test_summary_counts_and_plots(swept, capsys):
    out, _, _ = swept
    info = sweep.summarize(out, x_axis="convergence.delta1", y_axis="start.position[1]")
    assert sum(info["counts"].values()) == 9 and info["counts"]["error"] == 3
    assert set(info["counts"]) == set(sweep.OUTCOMES_ALL)
    for name in ("success_map.png", "time_to_converge_hist.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000
    printed = capsys.readouterr().out
    assert "error" in printed and "9 runs" in printed
    assert sweep.summarize(out, echo=False)["x_axis"] == "convergence.delta1"  # default: first two axes
    with pytest.raises(SweepError, match="not an axis"):
        sweep.summarize(out, x_axis="control.alpha")
    with pytest.raises(SweepError, match="no results.csv"):
        sweep.summarize(out / "nothing")


def test_trailer_count_axis_generates_kernels(tmp_path, generated_dir):
    spec = spec_file(tmp_path, """
        [run]
        t_final = 15.0
        [[axes]]
        field = "robot.trailers"
        values = [0, 1]
    """)
    rows = rows_of(sweep.run_sweep(spec, tmp_path / "out", workers=2, progress=False).parent)
    assert sorted(r["robot.trailers"] for r in rows) == ["0", "1"]
    assert all(r["outcome"] != "error" for r in rows), rows
    assert (generated_dir / "lbcs_n0_q1_m1_exact.py").exists()


@FORKED
def test_interrupt_and_kill_leave_a_resumable_table(tmp_path):
    spec = spec_file(tmp_path, """
        [run]
        t_final = 10.0
        [[axes]]
        field = "convergence.delta1"
        range = {start = 2.0, stop = 8.0, num = 12}
    """)
    out = tmp_path / "out"
    script = tmp_path / "slow_sweep.py"
    script.write_text(textwrap.dedent(f"""
        import sys, time
        from ntrailer_sym import sweep
        from ntrailer_sym.sweep import worker
        original = worker._simulate
        def slow(sc, *rest):
            time.sleep(0.25)
            return original(sc, *rest)
        worker._simulate = slow
        try:
            sweep.run_sweep({str(spec)!r}, {str(out)!r}, workers=2, progress=False)
        except KeyboardInterrupt:
            sys.exit(130)
    """))
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))

    def start_and_wait(min_rows: int) -> subprocess.Popen:
        proc = subprocess.Popen([sys.executable, str(script)], env=env, stderr=subprocess.PIPE)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            csv_path = out / "results.csv"
            if csv_path.exists() and csv_path.read_text().count("\n") >= min_rows + 1:
                return proc
            if proc.poll() is not None:
                raise AssertionError(proc.stderr.read().decode())
            time.sleep(0.05)
        proc.kill()
        raise AssertionError("no rows appeared")

    proc = start_and_wait(2)
    proc.send_signal(signal.SIGINT)  # Ctrl-C
    assert proc.wait(timeout=30) == 130
    assert b"run the same command again to resume" in proc.stderr.read()
    assert json.loads((out / "sweep.json").read_text())["status"] == "interrupted"
    after_int = len(rows_of(out))
    assert 2 <= after_int < 12

    proc = start_and_wait(min(after_int + 2, 11))
    proc.kill()  # SIGKILL: no clean-up at all
    proc.wait(timeout=30)
    with open(out / "results.csv", "a") as f:
        f.write("deadbeef,3.0,conv")  # as if killed in the middle of a row
    sweep.run_sweep(spec, out, workers=2, progress=False)
    ids = [r["run_id"] for r in rows_of(out)]
    assert len(ids) == len(set(ids)) == 12
    assert "deadbeef" not in ids


def test_dask_local_cluster_gives_the_same_rows(swept, tmp_path):
    pytest.importorskip("distributed", reason="dask.distributed is not installed (pip install 'dask[distributed]')")
    out, _, _ = swept
    sweep.run_sweep(SPEC, tmp_path / "dask", workers=2, executor="dask", progress=False)
    ours = {r["run_id"]: r for r in rows_of(tmp_path / "dask")}
    theirs = {r["run_id"]: r for r in rows_of(out)}
    assert set(ours) == set(theirs)
    same = ("outcome", "time_to_converge", "final_distance", "min_barrier", "min_clearance", "path_length",
            "steps_accepted", "steps_rejected", "sim_time", "message")
    for rid, row in ours.items():
        assert {k: row[k] for k in same} == {k: theirs[rid][k] for k in same}


def test_parquet_written_when_pyarrow_is_installed(swept):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed: only the CSV is written")
    out, _, _ = swept
    table = pq.read_table(out / "results.parquet")
    assert table.num_rows == 9 and table.column_names == list(sweep.load_spec(SPEC).columns)


def test_bad_api_arguments(tmp_path):
    with pytest.raises(SweepError, match="--executor"):
        sweep.run_sweep(SPEC, tmp_path, executor="threads")
    with pytest.raises(SweepError, match="--scheduler"):
        sweep.run_sweep(SPEC, tmp_path, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(SweepError, match="--workers"):
        sweep.run_sweep(SPEC, tmp_path, workers=0)


def test_start_check_is_cached_when_parse_can_skip_it(monkeypatch):
    """With ``scenario.parse(..., check=False)`` available, a worker checks each distinct
    start (start, robot, limits, workspace, obstacles) once and reuses the verdict."""
    calls = []
    real_parse, real_check = scenario.parse, scenario.check_start

    def parse(data, source="<scenario>", *, check=True):
        return real_parse(data, source, check=check)

    def check_start(sc):
        calls.append(sc.start_position)
        return real_check(sc)

    monkeypatch.setattr(scenario, "parse", parse)
    monkeypatch.setattr(scenario, "check_start", check_start)
    monkeypatch.setattr(worker, "_simulate", lambda sc, *rest: ({"outcome": "timeout", "time_to_converge": None,
                                                         "final_distance": 1.0, "min_barrier": 1.0,
                                                         "path_length": 1.0, "steps_accepted": 1,
                                                         "steps_rejected": 0, "time": 1.0, "wall_time": 0.0},
                                                        1.0))
    spec = sweep.load_spec(SPEC)  # validates the base (with its start check) once
    calls.clear()
    worker.install_context(worker.make_context(spec, None))
    monkeypatch.setattr(worker, "_START_CHECKS", {})
    rows = [sweep.run_one(r.run_id, r.assignment) for r in spec.runs()]
    assert len(calls) == 3  # three distinct starts for nine runs
    assert [r["outcome"] == "error" for r in rows] == [r.assignment[1][1] == -8.0 for r in spec.runs()]
    assert all("lines[0]" in r["message"] for r in rows if r["outcome"] == "error")
    worker._CTX.clear()


# ----------------------------------------------------------------------------- generic executors
def _square(x: int) -> int:
    if x == 7:
        raise ValueError("seven")
    return x * x


@pytest.mark.parametrize("executor", ["serial", pytest.param("process", marks=FORKED)])
def test_execute_is_generic_lazy_and_reports_failures(executor):
    """``execute`` runs any picklable task function over a lazily consumed iterable, with at
    most ``window`` tasks pulled ahead of the results, and hands failures to ``failed``."""
    pulled = []

    def tasks():
        for k in range(20):
            pulled.append(k)
            yield k

    results: dict[int, object] = {}
    ahead = []

    def emit(task, result):
        ahead.append(len(pulled) - len(results))
        results[task] = result

    sweep.execute(_square, tasks(), emit, failed=lambda task, msg: f"failed: {msg}", executor=executor,
                  workers=2, window=3)
    assert set(results) == set(range(20))
    assert all(results[k] == k * k for k in range(20) if k != 7)
    assert results[7] in ("failed: ValueError: seven",)
    assert max(ahead) <= 3  # never more than the window in flight


def test_time_histogram_counts_whole_runs():
    """The y axis counts runs: with 4 runs its ticks must not read 1.75 (matplotlib's default)."""
    import matplotlib.pyplot as plt

    from ntrailer_sym.sweep.plots import histogram_figure

    for times in ([10.0, 11.0, 11.5, 30.0], [float(t) for t in range(7)], [5.0] * 3):
        fig = histogram_figure(times, total=10)
        ax = fig.axes[0]
        low, high = ax.get_ylim()
        ticks = [t for t in ax.get_yticks() if low <= t <= high]
        assert len(ticks) >= 2 and all(float(t).is_integer() for t in ticks), ticks
        assert max(p.get_height() for p in ax.patches) <= high
        plt.close(fig)
