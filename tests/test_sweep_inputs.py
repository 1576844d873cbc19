"""Hostile sweep specs: one line 'ntrailer: error: SPEC: FIELD: REASON', exit 2, fast, nothing written.

The corpus covers every spec field (base, name, description, overrides, axes[].field /
values / range.* / samples.* / group / note, run.*) and the classes of issue 8: encoding
and binary junk, deep nesting, huge integers, subnormal and overflowing ranges, trailer
counts that cannot work, grids that are too large.  A hypothesis test mutates valid specs
and asserts that ``parse_spec`` raises nothing but ``SweepError``.  A valid grid of 9.9
million runs must stream: its first row comes without building the grid.
"""

from __future__ import annotations

import copy
import itertools
import json
import os
import signal
import subprocess
import sys
import time
import tomllib
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ntrailer_sym import cli, sweep
from ntrailer_sym.layout import MAX_TRAILERS
from ntrailer_sym.sweep import SweepError

DATA = Path(__file__).parent / "data"
TINY = DATA / "sweep_tiny.toml"
ROOT = Path(__file__).resolve().parent.parent
AX = '[[axes]]\nfield = "convergence.delta1"\n'
HUGE = "1" + "0" * 400  # an integer far beyond the float range
TOO_LONG = "9" * 5000  # more digits than Python converts by default (4,300)


def shared_kernel_dir() -> Path:
    """Kernels for the tiny test shape: the user cache's on-demand folder, where every test file
    loads it (conftest ``kernel_dir``), so it is generated and compiled once per machine."""
    from ntrailer_sym import resources

    return resources.user_cache_dir()


def warm_kernels(tmp: Path) -> dict:
    """An environment for ``ntrailer`` subprocesses whose tiny-shape kernels are compiled."""
    gen = shared_kernel_dir()
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(gen)
    try:
        spec = tmp / "warm.toml"
        spec.write_text(f'base = "{TINY}"\n[run]\nt_final = 1.0\n[[axes]]\nfield = "convergence.delta1"\n'
                        'values = [5.0]\n')
        sweep.run_sweep(spec, tmp / "warm", workers=1, executor="serial", progress=False)
    finally:
        if old is None:
            os.environ.pop("NTRAILER_GENERATED_DIR", None)
        else:
            os.environ["NTRAILER_GENERATED_DIR"] = old
    return dict(os.environ, NTRAILER_GENERATED_DIR=str(gen),
                PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


# (name, spec text after the base line, the field the message must name)
SPECS: list[tuple[str, str, str]] = [
    # top level
    ("unknown top key", 'colour = 1\n', "colour"),
    ("name not a string", 'name = 3\n', "name"),
    ("description not a string", 'description = [1, 2]\n', "description"),
    # overrides
    ("overrides not a table", 'overrides = 3\n', "overrides"),
    ("override unknown field", '[overrides]\n"control.nope" = 1\n', "overrides.control.nope"),
    ("override malformed path", '[overrides]\n"control..xi" = 1\n', "overrides.control..xi"),
    ("override n huge", f'[overrides]\n"robot.trailers" = {10**9}\n', "overrides.robot.trailers"),
    ("override n 2**70", f'[overrides]\n"robot.trailers" = {2**70}\n', "overrides.robot.trailers"),
    ("override n negative", '[overrides]\n"robot.trailers" = -1\n', "overrides.robot.trailers"),
    ("override makes base invalid", '[overrides]\n"integration.dt" = -1.0\n', "base"),
    ("override start on segment", '[overrides]\n"start.position[1]" = -8.0\n', "base"),
    # run
    ("run not a table", 'run = 1\n', "run"),
    ("run unknown key", '[run]\nspeed = 1\n', "run.speed"),
    ("run workers zero", '[run]\nworkers = 0\n', "run.workers"),
    ("run workers huge", f'[run]\nworkers = {10**9}\n', "run.workers"),
    ("run workers float", '[run]\nworkers = 2.0\n', "run.workers"),
    ("run t_final negative", '[run]\nt_final = -1.0\n', "run.t_final"),
    ("run t_final inf", '[run]\nt_final = inf\n', "run.t_final"),
    ("run t_final huge int", f'[run]\nt_final = {HUGE}\n', "run.t_final"),
    ("run record_every zero", '[run]\nrecord_every = 0\n', "run.record_every"),
    ("run clearance not bool", '[run]\nclearance = 1\n', "run.clearance"),
    # axes structure
    ("axes not an array", 'axes = 1\n', "axes"),
    ("axis not a table", 'axes = [1]\n', "axes[0]"),
    ("axis without field", '[[axes]]\nvalues = [1.0]\n', "axes[0].field"),
    ("axis field not a string", '[[axes]]\nfield = 3\nvalues = [1.0]\n', "axes[0].field"),
    ("axis field unknown", '[[axes]]\nfield = "control.nope"\nvalues = [1.0]\n', "axes[0].field"),
    ("axis field too long", f'[[axes]]\nfield = "{"a" * 5000}"\nvalues = [1.0]\n', "axes[0].field"),
    ("axis field index too big", f'[[axes]]\nfield = "start.position[{10**30}]"\nvalues = [1.0]\n',
     "axes[0].field"),
    ("axis field not numeric", '[[axes]]\nfield = "mdt"\nvalues = [1.0]\n', "axes[0].field"),
    ("axis unknown key", AX + 'values = [1.0]\nweight = 2\n', "axes[0].weight"),
    ("axis two kinds", AX + 'values = [1.0]\nrange = {start = 1, stop = 2, num = 2}\n', "axes[0]"),
    ("axis no kind", AX, "axes[0]"),
    ("axis repeated", AX + 'values = [1.0]\n' + AX + 'values = [2.0]\n', "axes[1].field"),
    ("axis note not a string", AX + 'values = [1.0]\nnote = 5\n', "axes[0].note"),
    ("axis group on values", AX + 'values = [1.0]\ngroup = "g"\n', "axes[0].group"),
    ("axis group empty", AX + 'samples = {n = 2, low = 1, high = 2}\ngroup = ""\n', "axes[0].group"),
    # values
    ("values empty", AX + 'values = []\n', "axes[0].values"),
    ("values not a list", AX + 'values = 3\n', "axes[0].values"),
    ("values string", AX + 'values = ["a"]\n', "axes[0].values[0]"),
    ("values bool", AX + 'values = [true]\n', "axes[0].values[0]"),
    ("values nan", AX + 'values = [nan]\n', "axes[0].values[0]"),
    ("values huge int", AX + f'values = [{HUGE}]\n', "axes[0].values[0]"),
    ("values table", AX + 'values = [{a = 1}]\n', "axes[0].values[0]"),
    ("values nested list with inf", '[[axes]]\nfield = "start.position"\nvalues = [[1.0, inf]]\n',
     "axes[0].values[0]"),
    ("n values 10**6", '[[axes]]\nfield = "robot.trailers"\nvalues = [1, 1000000]\n', "axes[0].values[1]"),
    ("n values 10**9", '[[axes]]\nfield = "robot.trailers"\nvalues = [1000000000]\n', "axes[0].values[0]"),
    ("n values 2**70", f'[[axes]]\nfield = "robot.trailers"\nvalues = [{2**70}]\n', "axes[0].values[0]"),
    ("n values past the maximum", f'[[axes]]\nfield = "robot.trailers"\nvalues = [{MAX_TRAILERS + 1}]\n',
     "axes[0].values[0]"),
    ("n values fraction", '[[axes]]\nfield = "robot.trailers"\nvalues = [1.5]\n', "axes[0].values[0]"),
    # range
    ("range not a table", AX + 'range = 3\n', "axes[0].range"),
    ("range unknown key", AX + 'range = {start = 1, stop = 2, num = 2, by = 1}\n', "axes[0].range.by"),
    ("range without start", AX + 'range = {stop = 2, num = 2}\n', "axes[0].range.start"),
    ("range without stop", AX + 'range = {start = 2, num = 2}\n', "axes[0].range.stop"),
    ("range start string", AX + 'range = {start = "a", stop = 2, num = 2}\n', "axes[0].range.start"),
    ("range stop inf", AX + 'range = {start = 1, stop = inf, num = 2}\n', "axes[0].range.stop"),
    ("range start huge int", AX + f'range = {{start = 1, stop = {HUGE}, num = 2}}\n', "axes[0].range.stop"),
    ("range num and step", AX + 'range = {start = 1, stop = 2, num = 2, step = 1}\n', "axes[0].range"),
    ("range num zero", AX + 'range = {start = 1, stop = 2, num = 0}\n', "axes[0].range.num"),
    ("range num huge", AX + f'range = {{start = 1, stop = 2, num = {10**12}}}\n', "axes[0].range.num"),
    ("range num float", AX + 'range = {start = 1, stop = 2, num = 2.0}\n', "axes[0].range.num"),
    ("range full float span", AX + 'range = {start = -1.7e308, stop = 1.7e308, num = 3}\n', "axes[0].range"),
    ("range full span by step", AX + 'range = {start = -1.7e308, stop = 1.7e308, step = 1e307}\n',
     "axes[0].range.step"),
    ("range subnormal step", AX + 'range = {start = 0.0, stop = 1.0, step = 5e-324}\n', "axes[0].range.step"),
    ("range tiny step", AX + 'range = {start = 0.0, stop = 1.0, step = 1e-12}\n', "axes[0].range.step"),
    ("range step zero", AX + 'range = {start = 0.0, stop = 1.0, step = 0.0}\n', "axes[0].range.step"),
    ("range step backwards", AX + 'range = {start = 1.0, stop = 2.0, step = -1.0}\n', "axes[0].range.step"),
    ("range log not bool", AX + 'range = {start = 1, stop = 2, num = 2, log = 1}\n', "axes[0].range.log"),
    ("range log non-positive", AX + 'range = {start = 0, stop = 2, num = 2, log = true}\n', "axes[0].range"),
    ("range log with step", AX + 'range = {start = 1, stop = 2, step = 1, log = true}\n', "axes[0].range.log"),
    ("n range to 10**9", '[[axes]]\nfield = "robot.trailers"\nrange = {start = 0, stop = 1000000000, num = 3}\n',
     "axes[0].range.stop"),
    # samples
    ("samples not a table", AX + 'samples = 3\n', "axes[0].samples"),
    ("samples unknown key", AX + 'samples = {n = 2, low = 1, high = 2, dist = "x"}\n', "axes[0].samples.dist"),
    ("samples without n", AX + 'samples = {low = 1, high = 2}\n', "axes[0].samples.n"),
    ("samples without low", AX + 'samples = {n = 2, high = 2}\n', "axes[0].samples.low"),
    ("samples without high", AX + 'samples = {n = 2, low = 2}\n', "axes[0].samples.high"),
    ("samples n huge", AX + f'samples = {{n = {10**15}, low = 1, high = 2}}\n', "axes[0].samples.n"),
    ("samples n zero", AX + 'samples = {n = 0, low = 1, high = 2}\n', "axes[0].samples.n"),
    ("samples low above high", AX + 'samples = {n = 2, low = 2, high = 1}\n', "axes[0].samples"),
    ("samples low huge int", AX + f'samples = {{n = 2, low = -{HUGE}, high = 1}}\n', "axes[0].samples.low"),
    ("samples full span", AX + 'samples = {n = 2, low = -1.7e308, high = 1.7e308}\n', "axes[0].samples"),
    ("samples kind unknown", AX + 'samples = {n = 2, low = 1, high = 2, kind = "sobol"}\n', "axes[0].samples.kind"),
    ("samples kind list", AX + 'samples = {n = 2, low = 1, high = 2, kind = ["lhs"]}\n', "axes[0].samples.kind"),
    ("samples seed negative", AX + 'samples = {n = 2, low = 1, high = 2, seed = -1}\n', "axes[0].samples.seed"),
    ("samples seed huge", AX + f'samples = {{n = 2, low = 1, high = 2, seed = {2**200}}}\n',
     "axes[0].samples.seed"),
    ("samples log not bool", AX + 'samples = {n = 2, low = 1, high = 2, log = "yes"}\n', "axes[0].samples.log"),
    ("samples log non-positive", AX + 'samples = {n = 2, low = 0, high = 2, log = true}\n', "axes[0].samples"),
    ("n samples to 10**6", '[[axes]]\nfield = "robot.trailers"\nsamples = {n = 2, low = 0, high = 1000000}\n',
     "axes[0].samples.high"),
    ("group n mismatch", AX + 'samples = {n = 2, low = 1, high = 2}\ngroup = "g"\n[[axes]]\nfield = "control.xi"\n'
     'samples = {n = 3, low = 1, high = 2}\ngroup = "g"\n', "axes[1].samples.n"),
    ("group kind mismatch", AX + 'samples = {n = 2, low = 1, high = 2, kind = "lhs"}\ngroup = "g"\n[[axes]]\n'
     'field = "control.xi"\nsamples = {n = 2, low = 1, high = 2, kind = "random"}\ngroup = "g"\n',
     "axes[1].samples.kind"),
    ("group seed mismatch", AX + 'samples = {n = 2, low = 1, high = 2, seed = 1}\ngroup = "g"\n[[axes]]\n'
     'field = "control.xi"\nsamples = {n = 2, low = 1, high = 2, seed = 2}\ngroup = "g"\n', "axes[1].samples.seed"),
    # too many runs
    ("grid too large", "".join(f'[[axes]]\nfield = "{f}"\nrange = {{start = 1, stop = 2, num = 1000}}\n'
                               for f in ("convergence.delta1", "convergence.delta2", "control.xi")), "axes"),
]

# whole files (spec text as bytes, field named); the base line is written by the test when wanted
FILES: list[tuple[str, bytes, str]] = [
    ("spec not UTF-8", b'base = "x.toml"\nname = "\xff\xfe"\n', ""),
    ("spec UTF-16", 'base = "x.toml"\n'.encode("utf-16"), ""),
    ("spec binary junk", bytes(range(256)) * 8, ""),
    ("spec deeply nested", b"x = " + b"[" * 3000 + b"]" * 3000 + b"\n", ""),
    ("spec nested table", b"x = " + b"{a = " * 2000 + b"1" + b"}" * 2000 + b"\n", ""),
    ("spec integer too long", f"base = 1\nname = {TOO_LONG}\n".encode(), ""),
    ("spec not TOML", b"base = [\n", ""),
    ("spec empty", b"", "base"),
    ("spec too large", b"# " + b"x" * (9 * 2**20) + b"\n", ""),
]

BASES: list[tuple[str, bytes]] = [
    ("base not UTF-8", b'name = "\xff"\n'),
    ("base UTF-16", TINY.read_text().encode("utf-16")),
    ("base binary junk", bytes(range(256)) * 4),
    ("base deeply nested", b"x = " + b"[" * 3000 + b"]" * 3000 + b"\n"),
    ("base integer too long", TINY.read_text().replace("trailers = 1", f"trailers = {TOO_LONG}").encode()),
    ("base n 10**9", TINY.read_text().replace("trailers = 1", "trailers = 1000000000").encode()),
    ("base n 2**70", TINY.read_text().replace("trailers = 1", f"trailers = {2**70}").encode()),
    ("base method a table", TINY.read_text().replace("record_every = 5", 'record_every = 5\nmethod = {a = 1}')
     .encode()),
]


def _cli(argv: list[str], capsys) -> tuple[int, list[str], float, float, int]:
    """Run the CLI in this process: exit code, stderr lines, CPU s, wall s, peak traced bytes."""
    tracemalloc.start()
    t_cpu, t_wall = time.process_time(), time.perf_counter()
    try:
        rc = cli.main(argv)
    finally:
        cpu, wall = time.process_time() - t_cpu, time.perf_counter() - t_wall
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
    err = capsys.readouterr().err
    return rc, err.splitlines(), cpu, wall, peak


def _assert_refused(spec: Path, out: Path, field: str, capsys, source: Path | None = None) -> str:
    rc, lines, cpu, wall, peak = _cli(["sweep", str(spec), "--out", str(out)], capsys)
    assert rc == 2, lines
    assert len(lines) == 1, lines
    prefix = f"ntrailer: error: {source or spec}: {field}" if field else f"ntrailer: error: {source or spec}: "
    assert lines[0].startswith(prefix), (lines[0][:300], prefix)
    assert len(lines[0]) < 1000, lines[0][:300]
    assert not out.exists(), "something was written into --out"
    assert cpu < 1.0, f"{cpu:.2f} s of CPU"
    assert wall < 10.0, f"{wall:.2f} s"  # generous: the machine may be loaded; CPU time is the measure
    assert peak < 64 * 2**20, f"{peak / 2**20:.0f} MiB"
    return lines[0]


@pytest.fixture(scope="module", autouse=True)
def warm_imports():
    """Import what the CLI imports lazily, so the first case does not pay for it."""
    import ntrailer_sym.sweep.orchestrate  # noqa: F401

    sweep.parse_spec(tomllib.loads('base = "sweep_tiny.toml"\n'), DATA / "warm.toml")


@pytest.mark.parametrize("name, body, field", SPECS, ids=[s[0] for s in SPECS])
def test_bad_spec_is_one_line_exit_2_nothing_written(tmp_path, capsys, name, body, field):
    spec = tmp_path / "spec.toml"
    spec.write_text(f'base = "{TINY}"\n' + body)
    _assert_refused(spec, tmp_path / "out", f"{field}:" if field else "", capsys)


@pytest.mark.parametrize("name, data, field", FILES, ids=[f[0] for f in FILES])
def test_bad_spec_file_is_one_line(tmp_path, capsys, name, data, field):
    spec = tmp_path / "spec.toml"
    spec.write_bytes(data)
    _assert_refused(spec, tmp_path / "out", f"{field}:" if field else "", capsys)


@pytest.mark.parametrize("name, data", BASES, ids=[b[0] for b in BASES])
def test_bad_base_is_one_line(tmp_path, capsys, name, data):
    base = tmp_path / "base.toml"
    base.write_bytes(data)
    spec = tmp_path / "spec.toml"
    spec.write_text('base = "base.toml"\n' + AX + "values = [1.0, 2.0]\n")
    _assert_refused(spec, tmp_path / "out", "base", capsys)


def test_corpus_covers_every_spec_field():
    """Every key the spec format has appears in some refused case."""
    text = "\n".join(body for _, body, _ in SPECS)
    keys = {"name", "description", "overrides", "axes", "run", "field", "values", "range", "samples", "group",
            "note", "start", "stop", "num", "step", "log", "n", "low", "high", "kind", "seed", "workers",
            "t_final", "record_every", "clearance"}
    missing = {k for k in keys if f"{k} =" not in text and f"{k} " not in text}
    assert not missing, missing
    assert len(SPECS) + len(FILES) + len(BASES) >= 40


# ----------------------------------------------------------------------------- property test
VALID = {
    "base": "sweep_tiny.toml",
    "name": "prop",
    "overrides": {"integration": {"t_final": 5.0}},
    "run": {"workers": 2, "t_final": 4.0, "record_every": 5, "clearance": True},
    "axes": [
        {"field": "convergence.delta1", "values": [1.0, 5.0]},
        {"field": "control.xi", "range": {"start": 0.001, "stop": 0.1, "num": 3, "log": True}},
        {"field": "start.angles_deg[1]", "range": {"start": -10.0, "stop": 10.0, "step": 10.0}},
        {"field": "convergence.delta2", "samples": {"n": 3, "low": 1.0, "high": 2.0, "kind": "lhs", "seed": 1},
         "group": "g"},
        {"field": "control.chi", "samples": {"n": 3, "low": 0.1, "high": 1.0, "log": True}, "group": "g"},
        {"field": "robot.trailers", "values": [0, 1]},
    ],
}

junk = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30), st.sampled_from([2**70, -(2**70), 10**400, 0, 1, -1, 64, 65]),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([5e-324, 1.7e308, -1.7e308, 1e-300]),
    st.booleans(), st.text(max_size=12), st.sampled_from(["control.xi", "robot.trailers", "start.position[9]", ""]),
    st.lists(st.floats(allow_nan=True), max_size=4), st.just([]), st.just({}), st.just({"a": {"b": 1}}),
)


def _paths(node, prefix=()):
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


ALL_PATHS = [p for p in _paths(VALID) if p]


@st.composite
def mutated(draw):
    doc = copy.deepcopy(VALID)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            action = draw(st.sampled_from(["replace", "delete", "add"]))
            if action == "replace":
                parent[path[-1]] = draw(junk)
            elif action == "delete":
                del parent[path[-1]]
            elif isinstance(parent, dict):
                key = draw(st.sampled_from(["extra", "num", "step", "values", "samples", "group", "log"]))
                parent[key] = draw(junk)
            elif isinstance(parent, list):
                parent.append(draw(junk))
        except (KeyError, IndexError, TypeError):
            continue  # an earlier mutation removed or replaced this path
    return doc


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(mutated())
def test_mutated_specs_raise_only_sweep_error(doc):
    try:
        spec = sweep.parse_spec(doc, DATA / "prop.toml")
    except SweepError as err:
        assert "\n" not in str(err) and str(err).startswith(f"{DATA / 'prop.toml'}: ")
        return
    assert spec.size() >= 1
    for run in list(itertools.islice(spec.runs(), 3)):
        assert len(run.run_id) == 16


# ----------------------------------------------------------------------------- streaming
def test_a_huge_grid_streams(tmp_path):
    """9.9 million runs: the spec parses, its size is known and runs come out lazily,
    with a small memory footprint (no run id is built before it is needed)."""
    body = "".join(f'[[axes]]\nfield = "{f}"\nrange = {{start = 1.0, stop = 2.0, num = 215}}\n'
                   for f in ("convergence.delta1", "convergence.delta2", "control.xi"))
    data = tomllib.loads('base = "sweep_tiny.toml"\n' + body)
    tracemalloc.start()
    t0 = time.process_time()
    spec = sweep.parse_spec(data, DATA / "huge.toml")
    first = list(itertools.islice(spec.runs(), 1000))
    cpu = time.process_time() - t0
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert spec.size() == 215**3 == 9_938_375
    assert len({r.run_id for r in first}) == 1000
    assert first[1].assignment[2][1] != first[0].assignment[2][1]  # the last axis varies fastest
    assert peak < 32 * 2**20 and cpu < 2.0, (peak, cpu)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_a_huge_sweep_writes_its_first_rows_soon(tmp_path):
    """End to end: a 9.9-million-run sweep starts writing rows without building its grid,
    stays small in memory, and Ctrl-C stops it with exit 130."""
    spec = tmp_path / "huge.toml"
    spec.write_text(f'base = "{TINY}"\n[run]\nt_final = 0.5\nworkers = 1\n' + "".join(
        f'[[axes]]\nfield = "{f}"\nrange = {{start = 1.0, stop = 2.0, num = 215}}\n'
        for f in ("convergence.delta1", "convergence.delta2", "control.xi")))
    out = tmp_path / "out"
    env = warm_kernels(tmp_path)
    proc = subprocess.Popen([sys.executable, "-m", "ntrailer_sym.cli", "sweep", str(spec), "--out", str(out),
                             "--no-progress"], env=env, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        rows = 0
        while time.monotonic() < deadline and proc.poll() is None:
            if (out / "results.csv").exists():
                rows = (out / "results.csv").read_bytes().count(b"\n") - 1
                if rows >= 5:
                    break
            time.sleep(0.1)
        assert rows >= 5, proc.stderr.read().decode() if proc.poll() is not None else "no rows"
        rss = int(next(line.split()[1] for line in Path(f"/proc/{proc.pid}/status").read_text().splitlines()
                       if line.startswith("VmRSS:")))  # kB
        assert rss < 600 * 1024, f"{rss / 1024:.0f} MiB resident"
        assert json.loads((out / "sweep.json").read_text())["total_runs"] == 9_938_375
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=60) == 130
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
