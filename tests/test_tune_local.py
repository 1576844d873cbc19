"""The worker's in-memory copy of a tune study (ntrailer_sym/tune/local.py).

The copy is checked against the SQLite study as plain Optuna reads it from a fresh
connection: what another process wrote must reach the copy (so the sampler sees it), and
what the copy's worker writes must be an ordinary Optuna trial in the storage.
"""

from __future__ import annotations

import math

import optuna
import pytest
from optuna.distributions import FloatDistribution, IntDistribution
from optuna.trial import TrialState

from ntrailer_sym.tune import study as st
from ntrailer_sym.tune.local import LocalStudy
from ntrailer_sym.tune.spec import Param

optuna.logging.set_verbosity(optuna.logging.WARNING)

X = FloatDistribution(-1.0, 1.0)
K = IntDistribution(1, 5)
PARAMS = (Param(name="x", fields=("x",), kind="float", low=-1.0, high=1.0),
          Param(name="k", fields=("k",), kind="int", low=1, high=5))


@pytest.fixture
def url(tmp_path):
    return f"sqlite:///{tmp_path / 'study.db'}"


def _fresh(url: str) -> optuna.Study:
    """The study as another process sees it: a new storage object, plain Optuna."""
    return optuna.load_study(study_name="s", storage=url)


def _local(url: str, sampler=None) -> LocalStudy:
    storage = st.open_storage(url)
    study = optuna.create_study(study_name="s", storage=storage, load_if_exists=True)
    return LocalStudy(storage, study, sampler or optuna.samplers.RandomSampler(seed=1), ["minimize"])


def _copy_by_params(local: LocalStudy) -> dict:
    return {tuple(sorted(t.params.items())): t for t in local.study.get_trials(deepcopy=False)}


def test_sync_copies_other_processes_trials_and_counts(url):
    other = optuna.create_study(study_name="s", storage=url)
    other.add_trial(optuna.trial.create_trial(params={"x": 0.5, "k": 2}, distributions={"x": X, "k": K}, value=3.0))
    other.add_trial(optuna.trial.create_trial(params={"x": -0.5, "k": 1}, distributions={"x": X, "k": K},
                                              state=TrialState.FAIL))
    running = other.ask()
    running.suggest_float("x", -1.0, 1.0)
    running.suggest_int("k", 1, 5)
    other.enqueue_trial({"x": 0.25, "k": 3})
    other.enqueue_trial({"x": 0.75, "k": 4})
    local = _local(url)
    assert local.sync() == (1, 1, 2)  # done, running, waiting as the storage holds them
    copy = _copy_by_params(local)
    truth = [t for t in _fresh(url).trials if t.state != TrialState.WAITING]
    assert len(copy) == len(truth) == 3  # WAITING trials stay with the storage (Optuna's ask claims them)
    for t in truth:
        mine = copy[tuple(sorted(t.params.items()))]
        assert (mine.state, mine.values, mine.distributions) == (t.state, t.values, t.distributions)
    # the other process finishes its trial: the next sync brings the value into the copy
    other.tell(running, 1.5)
    assert local.sync() == (2, 0, 2)
    mine = _copy_by_params(local)[tuple(sorted(running.params.items()))]
    assert mine.state == TrialState.COMPLETE and mine.value == 1.5
    assert len(local.study.trials) == 3  # updated in place, not copied twice


def test_ask_writes_one_ordinary_running_trial_and_finish_completes_it(url):
    optuna.create_study(study_name="s", storage=url)
    local = _local(url)
    local.sync()
    trial, trial_id, number, params = local.ask(PARAMS, st.suggest, "host:123")
    seen = _fresh(url).trials
    assert [t.number for t in seen] == [number] == [0]
    t = seen[0]
    # in flight: RUNNING in the storage with every parameter, its distribution and its owner
    assert t.state == TrialState.RUNNING and t.params == params
    assert t.distributions == {"x": X, "k": K} and t.user_attrs == {"worker": "host:123"}
    assert local.finish(trial, trial_id, [0.25], {st.RESULT_ATTR: {"reached": 1}}) == "COMPLETE"
    t = _fresh(url).trials[0]
    assert t.state == TrialState.COMPLETE and t.values == [0.25]
    assert t.user_attrs == {"worker": "host:123", st.RESULT_ATTR: {"reached": 1}}
    assert local.study.trials[0].state == TrialState.COMPLETE and local.study.trials[0].values == [0.25]
    assert local.sync() == (1, 0, 0)
    assert len(local.study.trials) == 1  # its own trial is not copied back


@pytest.mark.parametrize("values, state", [(None, TrialState.PRUNED), ([math.nan], TrialState.FAIL),
                                           ([math.inf], TrialState.FAIL)])
def test_finish_without_a_finite_value(url, values, state):
    optuna.create_study(study_name="s", storage=url)
    local = _local(url)
    trial, trial_id, _, _ = local.ask(PARAMS, st.suggest, "host:1")
    assert local.finish(trial, trial_id, values, {"error": "boom"}) == state.name
    t = _fresh(url).trials[0]
    assert t.state == state and t.values is None and t.user_attrs["error"] == "boom"
    assert local.study.trials[0].state == state


def test_trial_failed_elsewhere_meanwhile_is_lost_not_overwritten(url):
    optuna.create_study(study_name="s", storage=url)
    local = _local(url)
    trial, trial_id, _, _ = local.ask(PARAMS, st.suggest, "host:1")
    # another machine declared it dead (no heartbeat) while it ran
    st.open_storage(url).set_trial_state_values(trial_id, TrialState.FAIL)
    assert local.finish(trial, trial_id, [1.0], {st.RESULT_ATTR: {}}) == "lost"
    t = _fresh(url).trials[0]
    assert t.state == TrialState.FAIL and st.RESULT_ATTR not in t.user_attrs
    local.sync()
    assert local.study.trials[0].state == TrialState.FAIL


def test_sampler_state_in_system_attrs_goes_both_ways(url):
    """CMA-ES keeps its optimizer in the trials' system attributes: they are written with the
    trial, and a second copy (a resumed process) reads them back."""
    optuna.create_study(study_name="s", storage=url)
    params = (Param(name="x", fields=("x",), kind="float", low=-1.0, high=1.0),
              Param(name="y", fields=("y",), kind="float", low=-1.0, high=1.0))
    local = _local(url, optuna.samplers.CmaEsSampler(seed=0, n_startup_trials=2))
    for _ in range(6):
        local.sync()
        trial, trial_id, _, p = local.ask(params, st.suggest, "host:1")
        local.finish(trial, trial_id, [(p["x"] - 0.3) ** 2 + p["y"] ** 2], {})
    stored = _fresh(url).trials
    assert any(any(k.startswith("cma:") for k in t.system_attrs) for t in stored)
    for mine, t in zip(local.study.trials, stored):
        assert mine.system_attrs == t.system_attrs and mine.params == t.params
    again = _local(url, optuna.samplers.CmaEsSampler(seed=0, n_startup_trials=2))
    again.sync()
    assert [t.system_attrs for t in again.study.trials] == [t.system_attrs for t in stored]


@pytest.fixture
def not_utc(monkeypatch):
    """Local time is not UTC (Optuna stores UTC and shows local time)."""
    import time

    monkeypatch.setenv("TZ", "America/New_York")
    time.tzset()
    yield
    monkeypatch.undo()
    time.tzset()


def test_lean_trial_read_matches_optunas_own(url, not_utc):
    """The copy reads other processes' trials with its own queries (no user attributes):
    every other field must be what Optuna's get_trial reads, for every kind of value."""
    other = optuna.create_study(study_name="s", storage=url, directions=["minimize", "maximize"])
    c = optuna.distributions.CategoricalDistribution(["exact", "bound", None])
    lf = FloatDistribution(1e-6, 1.0, log=True)
    other.add_trial(optuna.trial.create_trial(params={"x": 0.5, "k": 2, "c": "bound", "l": 1e-3},
                                              distributions={"x": X, "k": K, "c": c, "l": lf}, values=[3.0, math.inf],
                                              user_attrs={"big": list(range(50))}, system_attrs={"s": {"a": [1, 2]}},
                                              intermediate_values={0: 1.0, 3: math.nan, 5: -math.inf}))
    other.add_trial(optuna.trial.create_trial(params={"c": None}, distributions={"c": c}, values=[-math.inf, -2.5]))
    other.add_trial(optuna.trial.create_trial(params={"x": -0.25}, distributions={"x": X}, state=TrialState.FAIL))
    running = other.ask()
    running.suggest_float("x", -1.0, 1.0)
    local = LocalStudy(st.open_storage(url), other, optuna.samplers.RandomSampler(seed=1), ["minimize", "maximize"])
    truth = {t._trial_id: t for t in st.open_storage(url).get_all_trials(other._study_id)}
    assert len(truth) == 4
    mine = {t._trial_id: t for t in local._read_trials(sorted(truth))}
    assert local._lean  # read the lean way, not through the fallback
    assert mine.keys() == truth.keys()
    for tid, t in truth.items():
        m = mine[tid]
        assert m.user_attrs == {}
        for field in ("number", "state", "values", "params", "distributions", "system_attrs", "datetime_start",
                      "datetime_complete"):
            assert getattr(m, field) == getattr(t, field), (tid, field)
        assert m.intermediate_values.keys() == t.intermediate_values.keys()
        for step, v in t.intermediate_values.items():
            assert v == m.intermediate_values[step] or (math.isnan(v) and math.isnan(m.intermediate_values[step]))


def test_sync_of_more_trials_than_one_query_list_takes(url, monkeypatch):
    """A resumed process copies the whole study: ids go in several IN lists."""
    import ntrailer_sym.tune.local as local_module

    monkeypatch.setattr(local_module, "ID_CHUNK", 7)
    other = optuna.create_study(study_name="s", storage=url)
    for i in range(23):
        other.add_trial(optuna.trial.create_trial(params={"x": i / 23}, distributions={"x": X}, value=float(i)))
    local = _local(url)
    assert local.sync() == (23, 0, 0) and local._lean
    assert sorted(t.value for t in local.study.trials) == [float(i) for i in range(23)]
    assert sorted(t.params["x"] for t in local.study.trials) == [i / 23 for i in range(23)]


def test_reclaim_fails_and_retries_only_this_machines_dead_trials(url):
    """Owners are read with one query of our own: a RUNNING trial whose process on this
    machine is gone is failed and re-enqueued with its parameters; trials of a live process,
    of another machine (left to the heartbeat) or with no owner are left running."""
    import os
    import subprocess
    import sys

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    storage = st.open_storage(url)
    study = optuna.create_study(study_name="s", storage=storage)
    owners = {"dead": f"{st.HOST}:{dead.pid}", "alive": f"{st.HOST}:{os.getpid()}", "elsewhere": "other-host:1",
              "none": None}
    trials = {}
    for name, owner in owners.items():
        t = study.ask()
        t.suggest_float("x", -1.0, 1.0)
        if owner is not None:
            t.set_user_attr("worker", owner)
        trials[name] = t
    finished = study.ask()
    finished.set_user_attr("worker", owners["dead"])
    study.tell(finished, 1.0)
    assert st.reclaim_dead_trials(study, storage) == 1
    seen = {t.number: t for t in _fresh(url).trials}
    assert seen[trials["dead"].number].state == TrialState.FAIL
    for name in ("alive", "elsewhere", "none"):
        assert seen[trials[name].number].state == TrialState.RUNNING, name
    assert seen[finished.number].state == TrialState.COMPLETE
    (retry,) = [t for t in seen.values() if t.state == TrialState.WAITING]
    assert retry.params == trials["dead"].params
    assert st.reclaim_dead_trials(study, storage) == 0  # failed once, not again
