"""Where a tune study lives (ntrailer_sym/tune/storage.py): opening each kind of storage, and
reclaiming the trials of dead processes, checked against the study as plain Optuna reads it
from a fresh storage object (another process's view)."""

from __future__ import annotations

import optuna
import pytest
from optuna.trial import TrialState

from ntrailer_sym.tune import TuneError
from ntrailer_sym.tune import study as st

optuna.logging.set_verbosity(optuna.logging.WARNING)


@pytest.fixture(params=["sqlite", "journal"])
def url(request, tmp_path):
    return f"sqlite:///{tmp_path / 'study.db'}" if request.param == "sqlite" else \
        f"journal:///{tmp_path / 'study.journal'}"


def _fresh(url: str) -> optuna.Study:
    """The study as another process sees it: a new storage object, plain Optuna."""
    return optuna.load_study(study_name="s", storage=st.open_storage(url))


def test_a_study_written_through_one_storage_object_reads_back_through_another(url):
    study = optuna.create_study(study_name="s", storage=st.open_storage(url))
    study.optimize(lambda t: (t.suggest_float("x", -1.0, 1.0) - 0.25) ** 2, n_trials=5)
    again = _fresh(url)
    assert [(t.number, t.params, t.values) for t in again.trials] == \
        [(t.number, t.params, t.values) for t in study.trials]
    assert st.counts(again, again._storage) == (5, 0, 0)


@pytest.mark.parametrize("scheme", ["sqlite:///", "journal:///"])
def test_a_storage_in_a_missing_folder_is_one_line(tmp_path, scheme):
    with pytest.raises(TuneError, match="does not exist"):
        st.open_storage(f"{scheme}{tmp_path / 'nope' / 'study.x'}")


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
