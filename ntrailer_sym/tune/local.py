"""A worker's in-memory working copy of the study, for the sampler.

Optuna's ``study.ask()`` / ``trial.suggest_*()`` / ``study.tell()`` on an RDB storage cost
~20 ms of SQL per trial (a dozen commits, the trials re-read through Optuna's cache), more
than the runs of a small study.  So a worker asks its sampler on a copy of the study kept in
Optuna's ``InMemoryStorage`` and writes each trial to the RDB study, which stays the only
record, in a few transactions of its own:

- before every ask, ``sync`` reads (trial id, state) of every trial of the RDB study in one
  query and copies into memory the trials it has not seen and those whose state changed (other
  workers' and other machines' trials, retries), so the sampler sees all of them: finished ones
  for its model, RUNNING ones for TPE's constant liar.  Those trials are read in five queries
  over Optuna's own tables for all of them at once, without their user attributes (the runs,
  which no sampler reads): Optuna's ``get_trial`` costs ~1.5 ms of ORM work a trial, and
  with two workers each sync copies about two trials of the other one;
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

import json
import math
from typing import Any

_FINAL = ("COMPLETE", "PRUNED", "FAIL")
ID_CHUNK = 500  # trial ids per IN (...) list (SQLite allows 999 bound variables before 3.32)
BULK_LOAD = 8  # Optuna's own reads: more trials than this are read all in one query, not one by one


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
        self._lean = True  # trials read with five queries of our own (``_read_trials``)
        self._datetime_key: str | None = None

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
            for t in sorted(self._read_trials(stale), key=lambda t: t.number):
                self._copy(t)
        return done, running, waiting

    def _read_trials(self, trial_ids: list[int]) -> list[Any]:
        """The trials ``trial_ids`` as FrozenTrials without their user attributes: five queries
        on Optuna's tables (SQLAlchemy Core, Optuna's column types and decoders) per
        ``ID_CHUNK`` trials; Optuna's own reads if the schema is another."""
        if self._lean:
            try:
                out = []
                for i in range(0, len(trial_ids), ID_CHUNK):
                    out += self._read_chunk(trial_ids[i:i + ID_CHUNK])
                return out
            except Exception:  # noqa: BLE001 - another schema or Optuna version: the slow way
                self._lean = False
        if len(trial_ids) > BULK_LOAD:
            wanted = set(trial_ids)
            return [t for t in self.rdb.get_all_trials(self.study_id, deepcopy=False) if t._trial_id in wanted]
        return [self.rdb.get_trial(tid) for tid in trial_ids]

    def _read_chunk(self, ids: list[int]) -> list[Any]:
        import sqlalchemy as sa
        from optuna.distributions import json_to_distribution
        from optuna.storages._rdb import models

        T, P, V = models.TrialModel.__table__, models.TrialParamModel.__table__, models.TrialValueModel.__table__
        S, I = models.TrialSystemAttributeModel.__table__, models.TrialIntermediateValueModel.__table__
        # trials first: a trial read finished has its values and parameters already (they are
        # written before or with its final state); one read RUNNING that finishes meanwhile is
        # copied again by the next sync
        with self.rdb.engine.connect() as conn:
            heads = conn.execute(sa.select(T.c.trial_id, T.c.number, T.c.state, T.c.datetime_start,
                                           T.c.datetime_complete).where(T.c.trial_id.in_(ids))).all()
            params = conn.execute(sa.select(P.c.trial_id, P.c.param_name, P.c.param_value, P.c.distribution_json)
                                  .where(P.c.trial_id.in_(ids)).order_by(P.c.param_id)).all()
            values = conn.execute(sa.select(V.c.trial_id, V.c.objective, V.c.value, V.c.value_type)
                                  .where(V.c.trial_id.in_(ids))).all()
            system = conn.execute(sa.select(S.c.trial_id, S.c.key, S.c.value_json).where(S.c.trial_id.in_(ids))).all()
            steps = conn.execute(sa.select(I.c.trial_id, I.c.step, I.c.intermediate_value, I.c.intermediate_value_type)
                                 .where(I.c.trial_id.in_(ids))).all()
        parts: dict[int, dict] = {tid: {"params": {}, "dists": {}, "values": {}, "system": {}, "steps": {}}
                                  for tid, *_ in heads}
        for tid, name, internal, dist_json in params:
            dist = json_to_distribution(dist_json)
            parts[tid]["dists"][name] = dist
            parts[tid]["params"][name] = dist.to_external_repr(internal)
        for tid, objective, value, kind in values:
            parts[tid]["values"][objective] = models.TrialValueModel.stored_repr_to_value(value, kind)
        for tid, key, value_json in system:
            parts[tid]["system"][key] = json.loads(value_json)
        for tid, step, value, kind in steps:
            parts[tid]["steps"][step] = models.TrialIntermediateValueModel.stored_repr_to_intermediate_value(value,
                                                                                                               kind)
        out = []
        for tid, number, state, start, complete in heads:
            p = parts[tid]
            values_list = [p["values"][k] for k in sorted(p["values"])] or None
            out.append(self.optuna.trial.FrozenTrial(
                number=number, state=state, value=None, values=values_list,
                datetime_start=self._datetime(start), datetime_complete=self._datetime(complete),
                params=p["params"], distributions=p["dists"], user_attrs={}, system_attrs=p["system"],
                intermediate_values=p["steps"], trial_id=tid))
        return out

    def _datetime(self, stored: Any) -> Any:
        """A stored datetime column as Optuna's TrialModel presents it (naive local time from
        the naive UTC column since Optuna 4.x; the column as it is before)."""
        if stored is None:
            return None
        from optuna.storages._rdb import models

        if self._datetime_key is None:  # the mapped attribute of the column (renamed in Optuna 4.x)
            import sqlalchemy as sa

            mapper = sa.inspect(models.TrialModel)
            self._datetime_key = mapper.get_property_by_column(models.TrialModel.__table__.c.datetime_start).key
        row = models.TrialModel()  # transient, never added to a session: only its conversion is used
        setattr(row, self._datetime_key, stored)
        return row.datetime_start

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
