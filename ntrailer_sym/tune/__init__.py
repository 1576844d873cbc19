"""``ntrailer tune``: Optuna studies over scenario parameters (docs/tuning.md).

- ``spec``: the spec file (scenes, search space, objective, study options) -> TuneSpec
- ``evaluate``: one trial = every scene run once, scored lexicographically
- ``storage``: the study's Optuna storage (SQLite, journal file, PostgreSQL), its lock, counts
  and reclaiming dead trials
- ``study``: the study, resume, local workers, progress
- ``report``: best scenario TOML, trials table, figures, held-out check
- ``_sweep``: the only place the sweep code is imported from
"""

from .spec import TuneError, TuneSpec, load_spec, parse_spec
from .study import run_tune

__all__ = ["TuneError", "TuneSpec", "load_spec", "parse_spec", "run_tune"]
