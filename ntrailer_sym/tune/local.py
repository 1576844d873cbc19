"""A worker's in-memory working copy of the study, for the sampler.

Optuna's ``study.ask()`` / ``trial.suggest_*()`` / ``study.tell()`` on an RDB storage cost
~20 ms of SQL per trial (a dozen commits, the trials re-read through Optuna's cache), more
than the runs of a small study.  So a worker asks its sampler on a copy of the study kept in
Optuna's ``InMemoryStorage`` and writes each trial to the RDB study, which stays the only
record, in a few transactions of its own:

- before every ask, ``sync`` reads (trial id, state) of every trial of the RDB study in one
  query and copies into memory the trials it has not seen and those whose state changed (other
  workers' and other machines' trials, retries), so the sampler sees all of them: finished ones
  for its model, RUNNING ones for TPE's constant liar;
- ``ask`` samples on the copy, then creates the trial in the RDB study RUNNING, with its
  parameters, their distributions, the sampler's system attributes and the worker's owner
  attribute, in ONE transaction (``create_new_trial(template_trial=...)``): a trial killed in
  flight always has its parameters, as with ``ask`` + ``suggest`` under a lock;
- ``finish`` writes the result attribute and the final state and values (two commits), then
  tells the copy.

WAITING trials (enqueued points, retries of dead trials) are not copied: while the RDB study
holds any, the worker takes them with Optuna's own ``study.ask()`` on the RDB study (the slow
path, which claims a WAITING trial atomically), exactly as before.  The RDB study written this
way is an ordinary Optuna study: ``optuna.load_study`` opens it, and a resumed or second
process rebuilds its copy from it (CMA-ES and NSGA-II keep their state in the trials' system
attributes, which are copied both ways).
"""

from __future__ import annotations

import math
from typing import Any

_FINAL = ("COMPLETE", "PRUNED", "FAIL")
BULK_LOAD = 8  # more new or changed trials than this: read them all in one query, not one by one


def _state_name(raw: Any) -> str:
    return str(raw).split(".")[-1].upper()


class LocalStudy:
    """The in-memory copy of one RDB study, with ``sampler`` attached."""

    def __init__(self, storage: Any, rdb_study: Any, sampler: Any, directions: list[str]) -> None:
        import optuna

        self.optuna = optuna
        self.rdb = storage  # the RDBStorage itself (not Optuna's cache around it)
        self.rdb_study = rdb_study
        self.study_id = rdb_study._study_id
        self.mem = optuna.storages.InMemoryStorage()
        self.study = optuna.create_study(storage=self.mem, sampler=sampler, directions=directions)
        self.mirror: dict[int, tuple[int, str]] = {}  # RDB trial id -> (in-memory trial id, state copied)
        self._sql = True

    # ------------------------------------------------------------------ reading the RDB study
    def _states(self) -> list[tuple[int, str]]:
        """(trial id, state) of every trial of the study: one SQL query on Optuna's schema."""
        if self._sql:
            try:
                from sqlalchemy import text

                with self.rdb.engine.connect() as conn:
                    rows = conn.execute(text("SELECT trial_id, state FROM trials WHERE study_id = :s"),
                                        {"s": self.study_id}).all()
                return [(int(tid), _state_name(state)) for tid, state in rows]
            except Exception:  # noqa: BLE001 - another schema: read the trials through Optuna
                self._sql = False
        return [(t._trial_id, t.state.name) for t in self.rdb.get_all_trials(self.study_id, deepcopy=False)]

    def sync(self) -> tuple[int, int, int]:
        """Bring the copy up to date; return the RDB study's (done, running, waiting), done =
        COMPLETE + PRUNED (a trial whose objective raised is told PRUNED: finished, not retried)."""
        rows = self._states()
        done = running = waiting = 0
        stale: list[int] = []
        for tid, state in rows:
            if state in ("COMPLETE", "PRUNED"):
                done += 1
            elif state == "RUNNING":
                running += 1
            elif state == "WAITING":
                waiting += 1
                continue
            known = self.mirror.get(tid)
            if known is None or (known[1] != state and known[1] not in _FINAL):
                stale.append(tid)
        if stale:
            if len(stale) > BULK_LOAD:
                wanted = set(stale)
                trials = [t for t in self.rdb.get_all_trials(self.study_id, deepcopy=False) if t._trial_id in wanted]
            else:
                trials = [self.rdb.get_trial(tid) for tid in stale]
            for t in sorted(trials, key=lambda t: t.number):
                self._copy(t)
        return done, running, waiting

    def _copy(self, t: Any) -> None:
        TrialState = self.optuna.trial.TrialState
        if t.state == TrialState.WAITING:  # taken back between the two reads: the slow path's
            return
        known = self.mirror.get(t._trial_id)
        if known is None:
            # user attributes (the runs) stay in the RDB study: no sampler reads them
            template = self.optuna.trial.FrozenTrial(
                number=-1, state=t.state, value=None, values=t.values, datetime_start=t.datetime_start,
                datetime_complete=t.datetime_complete, params=t.params, distributions=t.distributions,
                user_attrs={}, system_attrs=t.system_attrs, intermediate_values=t.intermediate_values, trial_id=-1)
            self.mirror[t._trial_id] = (self.mem.create_new_trial(self.study._study_id, template_trial=template),
                                        t.state.name)
            return
        mem_id, _ = known
        if t.state == TrialState.RUNNING:
            return
        mine = self.mem.get_trial(mem_id)
        if mine.state.is_finished():  # already final in the copy (e.g. failed there first)
            self.mirror[t._trial_id] = (mem_id, mine.state.name)
            return
        for name, value in t.params.items():  # a trial copied while another machine still suggested
            if name not in mine.params:
                dist = t.distributions[name]
                self.mem.set_trial_param(mem_id, name, dist.to_internal_repr(value), dist)
        for key, value in t.system_attrs.items():
            self.mem.set_trial_system_attr(mem_id, key, value)
        for step, value in t.intermediate_values.items():
            self.mem.set_trial_intermediate_value(mem_id, step, value)
        self.mem.set_trial_state_values(mem_id, t.state, t.values)
        self.mirror[t._trial_id] = (mem_id, t.state.name)

    # ------------------------------------------------------------------ one trial
    def ask(self, params: Any, suggest: Any, owner: str) -> tuple[Any, int, int, dict]:
        """Sample on the copy; create the trial in the RDB study in one transaction.
        Returns (in-memory trial, RDB trial id, trial number, parameters)."""
        trial = self.study.ask()
        values = suggest(trial, params)
        t = self.mem.get_trial(trial._trial_id)
        template = self.optuna.trial.FrozenTrial(
            number=-1, state=self.optuna.trial.TrialState.RUNNING, value=None, datetime_start=t.datetime_start,
            datetime_complete=None, params=t.params, distributions=t.distributions,
            user_attrs={**t.user_attrs, "worker": owner}, system_attrs=t.system_attrs, intermediate_values={},
            trial_id=-1)
        rdb_id = self.rdb.create_new_trial(self.study_id, template_trial=template)
        self.mirror[rdb_id] = (trial._trial_id, "RUNNING")
        return trial, rdb_id, self._number(rdb_id), values

    def _number(self, rdb_id: int) -> int:
        """The trial's number, read alone (Optuna's own lookup reads the whole trial)."""
        if self._sql:
            try:
                from sqlalchemy import text

                with self.rdb.engine.connect() as conn:
                    return int(conn.execute(text("SELECT number FROM trials WHERE trial_id = :t"),
                                            {"t": rdb_id}).scalar_one())
            except Exception:  # noqa: BLE001 - another schema
                self._sql = False
        return self.rdb.get_trial_number_from_id(rdb_id)

    def finish(self, trial: Any, rdb_id: int, values: list[float] | None, attrs: dict[str, Any]) -> str:
        """Record a trial's end in the RDB study, then in the copy: COMPLETE with ``values``,
        PRUNED for None (its objective raised), FAIL for a non-finite value (as ``study.tell``).
        Returns the state written, or "lost" if the trial had been finished elsewhere
        (declared dead by another machine: its retry runs it again)."""
        TrialState = self.optuna.trial.TrialState
        if values is None:
            state = TrialState.PRUNED
        elif all(isinstance(v, float | int) and math.isfinite(v) for v in values):
            state = TrialState.COMPLETE
        else:
            state, values = TrialState.FAIL, None
        try:
            for key, value in attrs.items():
                self.rdb.set_trial_user_attr(rdb_id, key, value)
            self.rdb.set_trial_state_values(rdb_id, state, values if state == TrialState.COMPLETE else None)
        except self.optuna.exceptions.UpdateFinishedTrialError:
            self.mirror[rdb_id] = (self.mirror[rdb_id][0], "RUNNING")  # the next sync copies its state
            return "lost"
        if state == TrialState.COMPLETE:
            self.study.tell(trial, values)
        else:
            self.study.tell(trial, state=state)
        self.mirror[rdb_id] = (trial._trial_id, state.name)
        return state.name
