"""What the README promises about `ntrailer sweep`, through the command line only.

Every sweep here is a separate `python -m ntrailer_sym.cli sweep ...` process and the checks
read only the files it writes (results.csv, results.parquet, sweep.json, the summary plots),
so they hold whatever the sweep code looks like inside.  Processes get different
PYTHONHASHSEED values: run ids must not depend on the interpreter's hash randomisation.
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from ntrailer_sym.kernels import PROJECT_ROOT

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"


def ntrailer(*args: str, gen_dir: Path, seed: int = 0, popen: bool = False):
    env = dict(os.environ, NTRAILER_GENERATED_DIR=str(gen_dir), PYTHONHASHSEED=str(seed),
               PYTHONPATH=os.pathsep.join([str(PROJECT_ROOT), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "ntrailer_sym.cli", *args]
    if popen:
        return subprocess.Popen(cmd, env=env, cwd=PROJECT_ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=PROJECT_ROOT, timeout=900)


def write_spec(path: Path, axes: str, overrides: str = '"integration.t_final" = 4.0') -> Path:
    path.write_text(f'base = "{TINY}"\n\n[overrides]\n{overrides}\n\n' + textwrap.dedent(axes))
    return path


AXES = """
    [[axes]]
    field = "convergence.delta1"
    values = [1.0, 5.0]

    [[axes]]
    field = "start.position[1]"
    values = [0.0, -8.0]          # -8 puts the tractor on the segment: an error row
"""


def rows(out: Path) -> list[dict]:
    with open(out / "results.csv", newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def gen_dir(cli_kernel_dir) -> Path:
    return cli_kernel_dir


@pytest.fixture(scope="module")
def swept(gen_dir, tmp_path_factory):
    """A 2 x 2 sweep, written by one process."""
    work = tmp_path_factory.mktemp("sweep")
    spec = write_spec(work / "spec.toml", AXES)
    out = work / "out"
    proc = ntrailer("sweep", str(spec), "--out", str(out), "--workers", "2", "--no-progress", gen_dir=gen_dir, seed=1)
    assert proc.returncode == 0, proc.stderr
    return work, spec, out, proc


def test_sweep_through_the_cli_writes_one_row_per_run(swept):
    work, spec, out, proc = swept
    assert proc.stdout.strip().startswith(f"results: {out / 'results.csv'} (plots: ntrailer sweep --summary")
    table = rows(out)
    assert len(table) == 4 and len({r["run_id"] for r in table}) == 4
    points = {(float(r["convergence.delta1"]), float(r["start.position[1]"])) for r in table}
    assert points == {(1.0, 0.0), (1.0, -8.0), (5.0, 0.0), (5.0, -8.0)}
    for r in table:
        if float(r["start.position[1]"]) == -8.0:
            assert r["outcome"] == "error" and "start.position" in r["message"]
        else:
            assert r["outcome"] == "timeout" and float(r["sim_time"]) == pytest.approx(4.0)
    manifest = json.loads((out / "sweep.json").read_text())
    assert manifest["status"] == "complete" and manifest["total_runs"] == 4


def test_resume_in_a_new_interpreter_repeats_nothing_then_new_axis_values_run_alone(swept, gen_dir, tmp_path):
    work, spec, out, _ = swept
    d = tmp_path / "out"
    shutil.copytree(out, d)
    before = (d / "results.csv").read_bytes()
    proc = ntrailer("sweep", str(spec), "--out", str(d), "--no-progress", gen_dir=gen_dir, seed=2)
    assert proc.returncode == 0, proc.stderr
    assert (d / "results.csv").read_bytes() == before  # same ids in another interpreter: nothing rerun
    # one more value on an axis: only the two new runs are done, the old rows stay byte for byte
    wider = write_spec(tmp_path / "spec.toml", AXES.replace("values = [1.0, 5.0]", "values = [1.0, 5.0, 10.0]"))
    proc = ntrailer("sweep", str(wider), "--out", str(d), "--no-progress", gen_dir=gen_dir, seed=3)
    assert proc.returncode == 0, proc.stderr
    after = (d / "results.csv").read_bytes()
    assert after.startswith(before)
    new = rows(d)[4:]
    assert len(new) == 2 and {float(r["convergence.delta1"]) for r in new} == {10.0}
    assert len({r["run_id"] for r in rows(d)}) == 6
    manifest = json.loads((d / "sweep.json").read_text())
    assert manifest["status"] == "complete" and manifest["total_runs"] == 6


def test_a_changed_set_of_axis_fields_is_refused(swept, gen_dir, tmp_path):
    work, spec, out, _ = swept
    d = tmp_path / "out"
    shutil.copytree(out, d)
    snapshot = {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()}
    other = write_spec(tmp_path / "other.toml", AXES.replace('field = "start.position[1]"',
                                                              'field = "convergence.delta2"'))
    proc = ntrailer("sweep", str(other), "--out", str(d), "--no-progress", gen_dir=gen_dir, seed=4)
    assert proc.returncode == 2
    err = proc.stderr.strip()
    assert err.count("\n") == 0 and "holds results of a different sweep" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in d.iterdir() if p.is_file()} == snapshot


@pytest.mark.parametrize("body, where", [
    ('[[axes]]\nfield = "convergence.delta1"\nvalues = []\n', "axes[0]"),
    ('[[axes]]\nfield = "convergence.nope"\nvalues = [1.0]\n', "convergence.nope"),
    ('[[axes]]\nfield = "convergence.delta1"\nvalues = [1.0]\nrange = {start = 1.0, stop = 2.0, num = 2}\n',
     "axes[0]"),
])
def test_a_malformed_spec_exits_2_and_writes_nothing(gen_dir, tmp_path, body, where):
    spec = tmp_path / "bad.toml"
    spec.write_text(f'base = "{TINY}"\n' + body)
    out = tmp_path / "out"
    proc = ntrailer("sweep", str(spec), "--out", str(out), gen_dir=gen_dir)
    assert proc.returncode == 2, proc.stderr
    err = proc.stderr.strip()
    assert err.count("\n") == 0 and err.startswith(f"ntrailer: error: {spec}: ") and where in err, err
    assert not out.exists() and proc.stdout == ""


def test_summary_through_the_cli(swept, gen_dir, tmp_path):
    work, spec, out, _ = swept
    d = tmp_path / "out"
    shutil.copytree(out, d)
    proc = ntrailer("sweep", "--summary", str(d), "--x-axis", "start.position[1]", "--y-axis", "convergence.delta1",
                    gen_dir=gen_dir)
    assert proc.returncode == 0, proc.stderr
    assert "4 runs" in proc.stdout and "error" in proc.stdout and "timeout" in proc.stdout
    for name in ("success_map.png", "time_to_converge_hist.png"):
        assert (d / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    proc = ntrailer("sweep", "--summary", str(d), "--x-axis", "control.alpha", gen_dir=gen_dir)
    assert proc.returncode == 2 and "not an axis" in proc.stderr


def test_parquet_values_equal_the_csv(swept):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is not installed: only the CSV is written")
    _, _, out, _ = swept
    table = rows(out)
    parquet = pq.read_table(out / "results.parquet").to_pylist()
    assert len(parquet) == len(table)
    by_id = {r["run_id"]: r for r in parquet}
    assert set(by_id) == {r["run_id"] for r in table}
    for row in table:
        other = by_id[row["run_id"]]
        assert list(other) == list(row)
        for key, text in row.items():
            value = other[key]
            if text == "":
                assert value is None or value == "", (key, value)
            elif isinstance(value, str):
                assert value == text, key
            elif isinstance(value, bool):
                assert str(value).lower() == text.lower(), key
            else:
                assert float(value) == float(text) or (math.isnan(float(text)) and math.isnan(float(value))), key


def test_two_sweeps_cannot_write_to_one_folder(gen_dir, tmp_path):
    """A second sweep on a folder another sweep holds is refused with one line (exit 2) and
    touches nothing; the first then finishes with every run exactly once."""
    spec = write_spec(tmp_path / "spec.toml", """
        [[axes]]
        field = "convergence.delta1"
        range = {start = 1.0, stop = 10.0, num = 40}
    """)
    out = tmp_path / "out"
    first = ntrailer("sweep", str(spec), "--out", str(out), "--workers", "1", "--no-progress", gen_dir=gen_dir,
                     seed=5, popen=True)
    try:
        deadline = time.monotonic() + 300
        while not (out / "sweep.json").exists():  # written once the folder is locked
            assert first.poll() is None, first.communicate()
            assert time.monotonic() < deadline, "the first sweep did not start"
            time.sleep(0.01)
        first.send_signal(signal.SIGSTOP)  # holds the folder, frozen
        time.sleep(0.2)
        snapshot = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
        second = ntrailer("sweep", str(spec), "--out", str(out), "--no-progress", gen_dir=gen_dir, seed=6)
        assert second.returncode == 2, (second.stdout, second.stderr)
        err = second.stderr.strip()
        assert err.count("\n") == 0 and "another sweep is writing to this folder" in err
        assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == snapshot
    finally:
        first.send_signal(signal.SIGCONT)
    _, stderr = first.communicate(timeout=600)
    assert first.returncode == 0, stderr
    ids = [r["run_id"] for r in rows(out)]
    assert len(ids) == len(set(ids)) == 40
