"""ntrailer tune: specs, the objective, the TOML writer, studies against brute force, resume
after kill -9, two processes on one SQLite study, Optuna compatibility of the storage.

Uses the tiny 1-trailer scenario tests/data/sweep_tiny.toml, with kernels from the session's kernel
folder (conftest ``kernel_dir``; NTRAILER_GENERATED_DIR, inherited by subprocesses).
"""

from __future__ import annotations

import copy
import csv
import json
import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntrailer_sym import cli, runner, scenario
from ntrailer_sym.tune import TuneError, parse_spec, report, run_tune
from ntrailer_sym.tune import evaluate as tune_eval
from ntrailer_sym.tune import spec as tune_spec
from ntrailer_sym.tune import study as tune_study

optuna = pytest.importorskip("optuna")

DATA = Path(__file__).parent / "data"
TINY = DATA / "tune_tiny_scene.toml"  # sweep_tiny.toml with escape off (pure LbCS)
TINY_SPEC = DATA / "tune_tiny.toml"
ROOT = Path(__file__).resolve().parent.parent
FIELD = "ellipses[0].centre[1]"


@pytest.fixture(scope="module", autouse=True)
def generated_dir(kernel_dir):
    path = kernel_dir  # the session's kernel folder (conftest): the tiny shape is compiled there once
    old = os.environ.get("NTRAILER_GENERATED_DIR")
    os.environ["NTRAILER_GENERATED_DIR"] = str(path)
    yield path
    if old is None:
        os.environ.pop("NTRAILER_GENERATED_DIR", None)
    else:
        os.environ["NTRAILER_GENERATED_DIR"] = old


def spec_text(body: str, scenes: str = f'[scenes]\nfiles = ["{TINY}"]\n') -> str:
    return textwrap.dedent(body) + "\n" + scenes


def parse(body: str, **kw) -> tune_spec.TuneSpec:
    return parse_spec(tomllib.loads(spec_text(body, **kw)), DATA / "x.toml")


PARAM = '[[params]]\nfield = "convergence.delta1"\nlow = 1.0\nhigh = 10.0\n'


# ============================================================================ specs
@pytest.mark.parametrize("body, where", [
    ("bogus = 1\n" + PARAM, "bogus"),
    ("", "params"),
    ('[[params]]\nfield = "convergence.delta9"\nlow = 1.0\nhigh = 2.0\n', "params[0].field"),
    ('[[params]]\nfield = "convergence..x"\nlow = 1.0\nhigh = 2.0\n', "params[0].field"),
    ('[[params]]\nfield = "convergence.delta1"\nlow = 3.0\nhigh = 2.0\n', "params[0]"),
    ('[[params]]\nfield = "convergence.delta1"\nlow = 0.0\nhigh = 2.0\nlog = true\n', "params[0].log"),
    ('[[params]]\nfield = "convergence.delta1"\nhigh = 2.0\n', "params[0].low"),
    ('[[params]]\nfield = "name"\nlow = 0.0\nhigh = 2.0\n', "params[0].field"),
    ('[[params]]\nfield = "mdt"\nchoices = ["exact", "nope"]\n', "params[0].choices[1]"),
    ('[[params]]\nfield = "robot.trailers"\nlow = 0\nhigh = 2\n', "params[0].field"),
    ('[[params]]\nfields = ["convergence.delta1", "convergence.delta1"]\nlow = 1.0\nhigh = 2.0\n',
     "params[0].fields[1]"),
    (PARAM + '[study]\nsampler = "annealing"\n', "study.sampler"),
    (PARAM + '[study]\ntrials = 0\n', "study.trials"),
    (PARAM + '[objective]\nclearance = "maximize"\n[study]\nsampler = "cmaes"\n', "study.sampler"),
    (PARAM + '[[enqueue]]\n"convergence.delta1" = 50.0\n', "enqueue[0].convergence.delta1"),
    (PARAM + '[[enqueue]]\ndelta3 = 5.0\n', "enqueue[0].delta3"),
    (PARAM + '[overrides]\n"start.position[1]" = -8.0\n', "scenes.files[0]"),  # start on the segment
    (PARAM + '[overrides]\n"lines[3].from[0]" = 0.5\n', 'overrides."lines[3].from[0]"'),
])
def test_bad_spec_names_file_and_field(body, where):
    with pytest.raises(TuneError) as info:
        parse(body)
    message = str(info.value)
    assert message.startswith(f"{DATA / 'x.toml'}: {where}: "), message
    assert "\n" not in message


def test_bad_scenes():
    with pytest.raises(TuneError, match=r"x.toml: scenes: missing table"):
        parse_spec(tomllib.loads(PARAM), DATA / "x.toml")
    with pytest.raises(TuneError, match=r"x.toml: scenes.files\[0\]: cannot read"):
        parse(PARAM, scenes='[scenes]\nfiles = ["nowhere.toml"]\n')
    with pytest.raises(TuneError, match=r"x.toml: scenes: give exactly one"):
        parse(PARAM, scenes=f'[scenes]\nfiles = ["{TINY}"]\n[scenes.family]\nbase = "{TINY}"\n')


def test_cli_bad_spec_is_one_line_exit_2_and_writes_nothing(tmp_path, capsys):
    spec = tmp_path / "bad.toml"
    spec.write_text(spec_text('[[params]]\nfield = "convergence.delta1"\nlow = "a"\nhigh = 2.0\n'))
    out = tmp_path / "out"
    start = time.perf_counter()
    assert cli.main(["tune", str(spec), "--out", str(out), "--no-progress"]) == 2
    assert time.perf_counter() - start < 1.0
    err = capsys.readouterr().err
    assert err.startswith(f"ntrailer: error: {spec}: params[0].low: must be a number")
    assert err.count("\n") == 1
    assert not out.exists()
    assert cli.main(["tune", str(TINY_SPEC), "--out", str(out), "--trials", "0"]) == 2
    assert "--trials: must be a positive integer" in capsys.readouterr().err
    for url in ("nonsense", "sqlite:////no/such/folder/x.db", "nosuchdriver://host/db"):
        assert cli.main(["tune", str(TINY_SPEC), "--out", str(out), "--storage", url]) == 2
        err = capsys.readouterr().err
        assert err.startswith("ntrailer: error: --storage") and err.count("\n") == 1, err
    assert not out.exists()


def test_tied_fields_integer_and_categorical_params():
    s = parse("""
        [[params]]
        name = "varsigma"
        fields = ["control.varsigma", "control.varsigma_star"]
        low = 0.001
        high = 1.0
        log = true
        [[params]]
        field = "integration.record_every"
        low = 1
        high = 20
        [[params]]
        field = "mdt"
        choices = ["exact", "paper"]
        [[enqueue]]
        varsigma = 0.01
        "integration.record_every" = 10
        mdt = "paper"
    """)
    assert [p.kind for p in s.params] == ["float", "int", "categorical"]
    assert s.fields == ("control.varsigma", "control.varsigma_star", "integration.record_every", "mdt")
    doc = s.scenario_doc(s.scenes[0], {"varsigma": 0.2, "integration.record_every": 7, "mdt": "paper"})
    assert doc["control"]["varsigma"] == doc["control"]["varsigma_star"] == 0.2
    assert doc["integration"]["record_every"] == 7 and doc["mdt"] == "paper"
    assert s.enqueue == ({"varsigma": 0.01, "integration.record_every": 10, "mdt": "paper"},)
    assert s.scenes[0].doc["control"]["varsigma"] == 0.01  # the scene itself is unchanged


# ============================================================================ random-scene family
FAMILY = f"""[scenes.family]
base = "{TINY}"
train = 4
holdout = 3
seed = 7
ellipses = 3
semi_axes = {{ low = 0.5, high = 1.5 }}
keep_clear = 2.0
"""


def test_family_scenes_are_seeded_admissible_and_keep_clear():
    a = parse(PARAM, scenes=FAMILY)
    b = parse(PARAM, scenes=FAMILY)
    assert len(a.scenes) == 4 and len(a.holdout) == 3
    assert [s.doc for s in a.scenes + a.holdout] == [s.doc for s in b.scenes + b.holdout]
    docs = [s.doc for s in a.scenes + a.holdout]
    assert len({json.dumps(d["ellipses"]) for d in docs}) == 7  # all different
    other = parse(PARAM, scenes=FAMILY.replace("seed = 7", "seed = 8"))
    assert other.scenes[0].doc["ellipses"] != a.scenes[0].doc["ellipses"]
    for d in docs:
        assert len(d["ellipses"]) == 3
        scenario.parse(copy.deepcopy(d), "family")  # start admissible (independent geometry)
        for e in d["ellipses"]:
            (cx, cy), (sa, sb) = e["centre"], e["semi_axes"]
            assert 0.5 <= sb <= sa <= 1.5
            for px, py in (d["start"]["position"], d["target"]["position"]):
                assert math.hypot(cx - px, cy - py) > sa + 2.0
            assert abs(cx) <= 20.0 - 1.5 and abs(cy) <= 20.0 - 1.5  # inside the workspace
        assert {k: v for k, v in d.items() if k not in ("ellipses", "name", "integration")} == \
            {k: v for k, v in docs[0].items() if k not in ("ellipses", "name", "integration")}


def test_family_that_cannot_be_placed_is_an_error():
    with pytest.raises(TuneError, match=r"scenes.family: could not place"):
        parse(PARAM, scenes=FAMILY.replace("keep_clear = 2.0", "keep_clear = 60.0"))


# ============================================================================ objective, TOML
ROWS = st.lists(st.tuples(st.booleans(), st.floats(0.0, 30.0)), min_size=1, max_size=6)


@pytest.fixture(scope="module")
def plain_spec():
    return parse(PARAM)


@settings(max_examples=200, deadline=None)
@given(a=ROWS, b=ROWS)
def test_score_is_lexicographic(plain_spec, a, b):
    """More scenes reached always scores lower; equal counts: the lower mean time does."""
    s = plain_spec
    a, b = a[: len(b)], b[: len(a)]

    def rows(items):
        return [{"outcome": "converged" if ok else "stalled", "time_to_converge": t if ok else None,
                 "min_clearance": 1.0} for ok, t in items]

    na, ma, va = tune_eval.score(s, rows(a))
    nb, mb, vb = tune_eval.score(s, rows(b))
    assert math.floor(va) == len(a) - na
    if na != nb:
        assert (va < vb) == (na > nb)
    elif na and not math.isclose(ma, mb, rel_tol=1e-12, abs_tol=1e-12):
        assert (va < vb) == (ma < mb)


def test_clearance_constraint_counts_as_missed():
    s = parse(PARAM + "[objective]\nclearance = \"constraint\"\nmin_clearance = 0.5\n")
    rows = [{"outcome": "converged", "time_to_converge": 10.0, "min_clearance": 0.4}]
    assert tune_eval.score(s, rows)[0] == 0
    rows[0]["min_clearance"] = 0.6
    assert tune_eval.score(s, rows)[0] == 1


@pytest.mark.parametrize("path", [TINY, *sorted((ROOT / "scenarios").glob("scenario*.toml"))])
def test_toml_writer_round_trips_scenarios(path):
    doc = tomllib.loads(path.read_text())
    text = report.to_toml(doc, "a comment\nover two lines")
    assert tomllib.loads(text) == doc
    assert text.startswith("# a comment\n# over two lines\n")


KEYS = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), min_size=1, max_size=8)
SCALARS = st.one_of(st.booleans(), st.integers(-2**63, 2**63 - 1), st.floats(allow_nan=False, allow_infinity=False),
                    st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=10))


@settings(max_examples=150, deadline=None)
@given(st.dictionaries(KEYS, st.one_of(SCALARS, st.lists(SCALARS, max_size=3),
                                       st.dictionaries(KEYS, st.one_of(SCALARS, st.lists(st.lists(SCALARS, max_size=2),
                                                                                          max_size=2)), max_size=3),
                                       st.lists(st.dictionaries(KEYS, SCALARS, min_size=1, max_size=3), min_size=1,
                                                max_size=2)), max_size=5))
def test_toml_writer_round_trips_documents(doc):
    assert tomllib.loads(report.to_toml(doc)) == doc


# ============================================================================ studies
def brute_force_times(values: np.ndarray) -> np.ndarray:
    """Time to converge (nan if not) for each ellipse height: the runner on its own, no tune code."""
    base = tomllib.loads(TINY.read_text())
    base["integration"]["t_final"] = 30.0
    base["integration"]["record_every"] = 10
    out = []
    for y in values:
        doc = copy.deepcopy(base)
        doc["ellipses"][0]["centre"][1] = float(y)
        try:
            s = runner.run(scenario.parse(doc, "grid")).summary
        except scenario.ScenarioError:
            out.append(np.nan)
            continue
        out.append(s["time"] if s["outcome"] == "converged" else np.nan)
    return np.array(out)


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "out"
    manifest = run_tune(TINY_SPEC, out, progress=False)
    return out, manifest


def test_tiny_study_finds_the_brute_force_optimum(tiny_study):
    out, manifest = tiny_study
    grid = np.linspace(-6.0, 6.0, 121)
    times = brute_force_times(grid)
    assert np.isnan(times[np.abs(grid) < 0.3]).all()  # the blocked middle does not converge
    t_best = np.nanmin(times)
    best = manifest["best"]
    assert best["reached"] == 1
    y = best["params"][FIELD]
    # the study's best is as fast as the grid's best, and lies where the grid is that fast
    assert best["mean_time"] <= t_best + 0.1, (best, t_best)
    near = np.linspace(y - 0.05, y + 0.05, 3)
    assert np.nanmin(brute_force_times(near)) <= t_best + 0.15
    assert 2.0 < abs(y) < 5.5
    # and it is a ready-to-run scenario that gives the same run
    doc = tomllib.loads((out / report.BEST_TOML).read_text())
    assert doc["ellipses"][0]["centre"][1] == y
    s = runner.run(scenario.parse(doc, "best")).summary
    assert s["outcome"] == "converged" and s["time"] == pytest.approx(best["mean_time"], abs=1e-9)
    assert (out / report.BEST_TOML).read_text().startswith("# Found by `ntrailer tune")


def test_study_outputs_and_plain_optuna(tiny_study):
    out, manifest = tiny_study
    study = optuna.load_study(study_name="tiny_ellipse", storage=f"sqlite:///{out / 'study.db'}")
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    assert len(complete) == 25 == manifest["trials_done"]
    assert study.best_trial.number == manifest["best"]["trial"]
    with open(out / report.TRIALS_CSV, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["trial"]) for r in rows] == [t.number for t in complete]
    from ntrailer_sym.tune._sweep import RESULT_COLUMNS

    assert list(rows[0])[:3] == ["trial", "scene", "run_id"] and FIELD in rows[0]
    assert set(RESULT_COLUMNS) <= set(rows[0]) and {"objective", "params"} <= set(rows[0])
    for r, t in zip(rows, complete):
        assert float(r[FIELD]) == t.params[FIELD] and float(r["objective"]) == t.value
        assert json.loads(r["params"]) == t.params
    for name in (report.HISTORY_PNG, report.IMPORTANCES_PNG, report.MANIFEST):
        assert (out / name).stat().st_size > 0
    # the same command again continues: nothing to do at 25, five more at 30
    again = run_tune(TINY_SPEC, out, progress=False)
    assert again["trials_this_call"] == 0 and again["trials_done"] == 25
    more = run_tune(TINY_SPEC, out, trials=30, progress=False)
    assert more["trials_this_call"] == 5
    numbers = sorted(t.number for t in optuna.load_study(study_name="tiny_ellipse",
                                                         storage=f"sqlite:///{out / 'study.db'}").trials)
    assert numbers == list(range(30))


def test_enqueued_points_run_first_then_the_sampler_and_workers_continue(tmp_path):
    """Enqueued points go through Optuna's own ask on the storage, sampled trials through the
    worker's in-memory copy: both end up as one ordinary study, numbered without gaps."""
    spec = tmp_path / "enq.toml"
    text = TINY_SPEC.read_text().replace('"tune_tiny_scene.toml"', f'"{TINY}"').replace("trials = 25", "trials = 5")
    spec.write_text(text + "".join(f'\n[[enqueue]]\n"{FIELD}" = {y}\n' for y in (4.0, -3.5)))
    first = run_tune(spec, tmp_path / "o", progress=False)
    more = run_tune(spec, tmp_path / "o", trials=9, workers=2, progress=False)
    assert (first["trials_this_call"], more["trials_this_call"]) == (5, 4)
    study = optuna.load_study(study_name="tiny_ellipse", storage=f"sqlite:///{tmp_path / 'o' / 'study.db'}")
    trials = study.trials
    assert [t.number for t in trials] == list(range(9))
    assert all(t.state == optuna.trial.TrialState.COMPLETE for t in trials)
    assert [t.params[FIELD] for t in trials[:2]] == [4.0, -3.5]
    assert [bool(t.user_attrs.get("enqueued")) for t in trials] == [True, True] + [False] * 7
    values = [t.params[FIELD] for t in trials]
    assert len(set(values)) == 9 and all(-6.0 <= v <= 6.0 for v in values)
    here = f"{socket.gethostname()}:{os.getpid()}"  # --workers 1 runs in this process, --workers 2 forks
    assert [t.user_attrs["worker"] == here for t in trials] == [True] * 5 + [False] * 4
    for t in trials:  # every trial carries its runs' result
        assert t.user_attrs[tune_study.RESULT_ATTR]["scenes"] == 1


def test_other_spec_on_the_same_study_is_refused(tiny_study, tmp_path):
    out, _ = tiny_study
    other = tmp_path / "other.toml"
    text = TINY_SPEC.read_text().replace("high = 6.0", "high = 5.0")
    other.write_text(text.replace('"tune_tiny_scene.toml"', f'"{TINY}"'))
    with pytest.raises(TuneError, match="made from a different spec"):
        run_tune(other, out, progress=False)


def test_nsga2_pareto_front_and_cmaes(tmp_path):
    body = """
        name = "pareto"
        [overrides]
        "integration.t_final" = 30.0
        [[params]]
        field = "ellipses[0].centre[1]"
        low = -6.0
        high = 6.0
        [[params]]
        field = "convergence.delta2"
        low = 1.0
        high = 20.0
        [objective]
        clearance = "maximize"
        [study]
        trials = 12
    """
    spec = tmp_path / "pareto.toml"
    spec.write_text(spec_text(body))
    m = run_tune(spec, tmp_path / "p", progress=False)
    assert m["sampler"] == "nsga2" and m["directions"] == ["minimize", "maximize"]
    assert (tmp_path / "p" / report.PARETO_PNG).stat().st_size > 0
    study = optuna.load_study(study_name="pareto", storage=f"sqlite:///{tmp_path / 'p' / 'study.db'}")
    values = [t.values for t in study.trials if t.values]
    front = {t.number for t in study.best_trials}
    for t in study.trials:  # brute force: on the front iff nobody dominates it
        dominated = any(v[0] <= t.values[0] and v[1] >= t.values[1] and v != t.values for v in values)
        assert (t.number in front) == (not dominated)
    with open(tmp_path / "p" / report.TRIALS_CSV, newline="") as f:
        row = next(csv.DictReader(f))
    assert float(row["objective_clearance"]) == pytest.approx(float(row["min_clearance"]))
    spec.write_text(spec_text(body.replace('clearance = "maximize"', 'clearance = "ignore"')
                              .replace("trials = 12", 'trials = 6\nsampler = "cmaes"').replace("pareto", "cma")))
    m = run_tune(spec, tmp_path / "c", progress=False)
    assert m["trials_done"] == 6 and m["sampler"] == "cmaes"


# ============================================================================ kill -9, two processes
SLOW_SCRIPT = """
import sys, time
from ntrailer_sym.tune import evaluate, run_tune, study
original = evaluate.evaluate
def slow(*args, **kwargs):
    time.sleep({delay})
    return original(*args, **kwargs)
evaluate.evaluate = study.evaluate = slow  # the trial loop (tune.study) calls its own imported name
run_tune(sys.argv[1], sys.argv[2], trials=int(sys.argv[3]), workers=int(sys.argv[4]),
         storage_url=sys.argv[5] if len(sys.argv) > 5 else None, progress=False)
"""


@pytest.fixture(scope="module")
def tiny_kernels(generated_dir):
    """Compile the tiny shape here once (numba's cache), so subprocesses only load it."""
    runner.run(scenario.load(TINY))


def _env() -> dict:
    return dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))


def _load(url: str, name: str = "tiny_ellipse"):  # noqa: ANN202
    """The study at ``url`` (SQLite or journal file) as a fresh process would see it, or None
    while it does not exist yet."""
    import sqlalchemy.exc

    path = tune_study.sqlite_file(url) or tune_study.journal_file(url)
    if not path.exists():
        return None
    try:
        return optuna.load_study(study_name=name, storage=tune_study.open_storage(url))
    except KeyError:
        return None
    except sqlalchemy.exc.OperationalError:  # the tune process is creating the schema right now
        return None


def _complete(url: str, name: str = "tiny_ellipse") -> list:
    study = _load(url, name)
    return [] if study is None else [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]


def _in_flight(url: str, name: str = "tiny_ellipse") -> bool:
    """A trial has been running for at least 0.1 s (well inside its 0.4 s delay)."""
    import datetime

    study = _load(url, name)
    now = datetime.datetime.now()
    return any(t.state == optuna.trial.TrialState.RUNNING and t.datetime_start is not None
               and 0.1 <= (now - t.datetime_start).total_seconds() <= 0.3 for t in study.trials)


FORKED = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork and PR_SET_PDEATHSIG are Linux")


@FORKED
@pytest.mark.parametrize("storage", ["sqlite", "journal"])
def test_resume_after_kill_9_loses_and_repeats_nothing(tmp_path, tiny_kernels, storage):
    script = tmp_path / "slow.py"
    script.write_text(SLOW_SCRIPT.format(delay=0.4))
    out = tmp_path / "out"
    url = f"sqlite:///{out / 'study.db'}" if storage == "sqlite" else f"journal:///{tmp_path / 'study.journal'}"
    given = [] if storage == "sqlite" else [url]  # the default storage, or --storage
    # asked for far more trials than it can finish before the kill, however slow this machine is
    proc = subprocess.Popen([sys.executable, str(script), str(TINY_SPEC), str(out), "200", "2", *given], env=_env(),
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 300
    # kill once 3 trials are done and one is surely in flight (each trial sleeps 0.4 s first)
    while len(_complete(url)) < 3 or not _in_flight(url):
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "no trials finished"
        time.sleep(0.02)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    before = {t.number: (t.params, t.values) for t in _complete(url)}
    time.sleep(0.5)  # the workers die with their parent (PR_SET_PDEATHSIG)
    study = _load(url)
    running = [t for t in study.trials if t.state == optuna.trial.TrialState.RUNNING]
    assert 1 <= len(running) <= 2  # in flight when killed
    target = len(before) + 4  # room for the retries of the in-flight trials and new ones
    m = run_tune(TINY_SPEC, out, trials=target, workers=2, progress=False, storage_url=given[0] if given else None)
    study = _load(url)
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    failed = [t for t in study.trials if t.state == optuna.trial.TrialState.FAIL]
    assert m["trials_done"] == len(complete) == target
    assert not [t for t in study.trials if t.state in (optuna.trial.TrialState.RUNNING,
                                                      optuna.trial.TrialState.WAITING)]
    for number, (params, values) in before.items():  # finished trials kept as they were
        assert (study.trials[number].params, study.trials[number].values) == (params, values)
    assert sorted(t.number for t in failed) == sorted(t.number for t in running)
    retried = {t.system_attrs.get("failed_trial") for t in complete} - {None}
    assert retried == {t.number for t in failed}  # each in-flight trial was run again, once
    for t in failed:
        (again,) = [c for c in complete if c.system_attrs.get("failed_trial") == t.number]
        if t.params:  # killed after its parameters were chosen: the retry runs the same ones
            assert again.params == t.params
    params = [json.dumps(t.params, sort_keys=True) for t in complete]
    assert len(set(params)) == len(params)  # no trial repeated


@FORKED
@pytest.mark.slow  # ~20 s: two fresh processes (make test-slow)
def test_two_processes_share_one_sqlite_study(tmp_path, tiny_kernels):
    script = tmp_path / "slow.py"
    script.write_text(SLOW_SCRIPT.format(delay=0.3))
    url = f"sqlite:///{tmp_path / 'shared.db'}"
    procs = [subprocess.Popen([sys.executable, str(script), str(TINY_SPEC), str(tmp_path / f"out{k}"), "12", "1",
                               url], env=_env(), stderr=subprocess.PIPE) for k in range(2)]
    for p in procs:
        assert p.wait(timeout=180) == 0, p.stderr.read().decode()
    complete = _complete(url)
    assert len(complete) == 12
    assert sorted(t.number for t in complete) == list(range(12))
    owners = {t.user_attrs["worker"] for t in complete}
    assert len(owners) == 2  # both processes ran trials of the one study
    for k in range(2):
        m = json.loads((tmp_path / f"out{k}" / report.MANIFEST).read_text())
        assert m["storage"] == url and m["trials_done"] == 12


# ============================================================================ edge warnings
def test_a_best_value_at_an_edge_of_its_range_is_warned_about():
    from ntrailer_sym.tune.report import edge_warnings

    spec = parse('[[params]]\nfield = "convergence.delta1"\nlow = 1.0\nhigh = 10.0\n'
                 '[[params]]\nname = "varsigma"\nfields = ["control.varsigma", "control.varsigma_star"]\n'
                 'low = 0.002\nhigh = 1.0\nlog = true\n'
                 '[[params]]\nfield = "mdt"\nchoices = ["exact", "paper"]\n')
    # linear range [1, 10]: 2% of 9 is 0.18 from either end; log range: 2% of log(500) ~ 0.124 in log
    cases = {(5.0, 0.03): [], (1.1, 0.03): ["convergence.delta1 lower"], (9.9, 0.03): ["convergence.delta1 upper"],
             (5.0, 0.999): ["varsigma upper"], (5.0, 0.0022): ["varsigma lower"], (5.0, 0.0024): [],
             (1.0, 1.0): ["convergence.delta1 lower", "varsigma upper"]}
    for (d1, vs), expected in cases.items():
        lines = edge_warnings(spec, {"convergence.delta1": d1, "varsigma": vs, "mdt": "paper"})
        got = [f"{line.split()[1]} {line.split(' edge')[0].split()[-1]}" for line in lines]
        assert got == expected, (d1, vs, lines)
    (line,) = edge_warnings(spec, {"convergence.delta1": 5.0, "varsigma": 0.999, "mdt": "exact"})
    assert "[0.002, 1]" in line and "= 0.999 " in line
