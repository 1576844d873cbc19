"""Outputs of a tune study, derived from its storage: the best scenario TOML, the trials
table (the sweeps' columns plus trial, scene, objective and parameters), figures (history,
parameter importances, Pareto front) and the held-out check of a random-scene family."""

from __future__ import annotations

import csv
import io
import json
import math
import re
import time
import tomllib
from pathlib import Path
from typing import Any

from ._sweep import RESULT_COLUMNS
from .evaluate import trial_result
from .spec import Scene, TuneSpec

TRIALS_CSV = "trials.csv"
TRIALS_PARQUET = "trials.parquet"
BEST_TOML = "best.toml"
BEST_DIR = "best"
MANIFEST = "tune.json"
HOLDOUT_CSV = "holdout.csv"
HOLDOUT_JSON = "holdout.json"
HISTORY_PNG = "history.png"
IMPORTANCES_PNG = "importances.png"
PARETO_PNG = "pareto_front.png"


# ============================================================================ best trial
def complete_trials(study: Any) -> list:
    from optuna.trial import TrialState

    return sorted(study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)), key=lambda t: t.number)


def best_trial(study: Any, spec: TuneSpec):  # noqa: ANN201
    """Lowest score (ties: the earlier trial); with two objectives the Pareto trial with the
    lowest score, then the largest clearance."""
    trials = complete_trials(study)
    if not trials:
        return None
    if spec.multi_objective:
        return min(trials, key=lambda t: (t.values[0], -t.values[1], t.number))
    return min(trials, key=lambda t: (t.values[0], t.number))


def pareto_front(trials: list) -> list:
    front = []
    for t in trials:
        a = t.values
        if not any((b.values[0] <= a[0] and b.values[1] >= a[1]) and (b.values[0] < a[0] or b.values[1] > a[1])
                   for b in trials):
            front.append(t)
    return front


# ============================================================================ TOML
_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _string(text: str) -> str:
    """A TOML basic string: quote, backslash and control characters (DEL too) escaped."""
    out = ['"']
    for ch in text:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return "".join(out) + '"'


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else _string(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ValueError(f"cannot write {v} to TOML")
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + " }"
    raise ValueError(f"cannot write {type(v).__name__} to TOML")


def to_toml(doc: dict, comment: str = "") -> str:
    """A scenario document as TOML (scalars, then tables, then arrays of tables); checked to
    read back equal."""
    lines = [f"# {line}".rstrip() for line in comment.splitlines()]
    tables = {k: v for k, v in doc.items() if isinstance(v, dict)}
    arrays = {k: v for k, v in doc.items() if isinstance(v, list) and v and all(isinstance(x, dict) for x in v)}
    for k, v in doc.items():
        if k not in tables and k not in arrays:
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in tables.items():
        lines += ["", f"[{_key(k)}]"] + [f"{_key(a)} = {_value(b)}" for a, b in v.items()]
    for k, items in arrays.items():
        for item in items:
            lines += ["", f"[[{_key(k)}]]"] + [f"{_key(a)} = {_value(b)}" for a, b in item.items()]
    text = "\n".join(lines) + "\n"
    if tomllib.loads(text) != doc:
        raise RuntimeError("TOML writer: the document does not read back equal")
    return text


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    tmp.replace(path)


def _fmt(v: Any) -> str:
    return f"{v:.6g}" if isinstance(v, float) else repr(v)


def best_comment(spec: TuneSpec, trial: Any, scene: Scene, n_done: int) -> str:
    import optuna

    ua = trial_result(trial)
    mt = f"{ua['mean_time']:.2f} s" if ua.get("mean_time") is not None else "none reached"
    values = "; ".join(f"{' = '.join(p.fields)} = {_fmt(trial.params[p.name])}" for p in spec.params)
    extra = ""
    if spec.multi_objective:
        extra = f", smallest true clearance {trial.values[1]:.4g} (second objective)"
    return (f"Found by `ntrailer tune {spec.source}` (study {spec.name!r}, Optuna {optuna.__version__}, "
            f"sampler {spec.sampler}, seed {spec.seed}),\n"
            f"trial #{trial.number}, the best of {n_done} finished trials: {ua.get('reached')}/{ua.get('scenes')} "
            f"scenes reached, mean time to target {mt}{extra};\n"
            f"objective {trial.values[0]:.6g} = scenes missed + mean time / {spec.time_scale:.6g} s.\n"
            f"Tuned: {values}.\n"
            f"Scene {scene.name} (from {scene.source}) with the spec's overrides; written "
            f"{time.strftime('%Y-%m-%d %H:%M:%S UTC', time.gmtime())}.")


def write_best(spec: TuneSpec, trial: Any, out_dir: Path, n_done: int) -> list[Path]:
    """best.toml (the first scene with the best parameters) and, for several scenes,
    best/<scene>.toml for each; each one reads and runs as an ordinary scenario."""
    from .. import scenario

    written = []
    targets = [(spec.scenes[0], out_dir / BEST_TOML)]
    if len(spec.scenes) > 1:
        (out_dir / BEST_DIR).mkdir(exist_ok=True)
        targets += [(s, out_dir / BEST_DIR / f"{re.sub(r'[^A-Za-z0-9_.-]', '_', s.name)}.toml") for s in spec.scenes]
    for scene, path in targets:
        doc = spec.scenario_doc(scene, trial.params)
        if scene.record_every is not None and not any(f == "integration.record_every" for f in spec.fields):
            doc["integration"]["record_every"] = scene.record_every  # the file's own recording, not the study's
        doc.pop("description", None)
        doc["description"] = f"{scene.name} with parameters tuned by ntrailer tune (study {spec.name})"
        text = to_toml(doc, best_comment(spec, trial, scene, n_done))
        scenario.parse(tomllib.loads(text), str(path), check=False)
        _atomic_write(path, text)
        written.append(path)
    return written


# ============================================================================ trials table
def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return str(v)


def table_columns(spec: TuneSpec) -> list[str]:
    objective = ["objective", "objective_clearance"] if spec.multi_objective else ["objective"]
    return ["trial", "scene", "run_id", *spec.fields, *RESULT_COLUMNS, *objective, "reached", "params"]


def trial_rows(spec: TuneSpec, study: Any) -> list[dict]:
    from optuna.trial import TrialState

    rows = []
    for t in sorted(study.get_trials(deepcopy=False), key=lambda t: t.number):
        if t.state == TrialState.COMPLETE:
            runs = trial_result(t).get("runs", [])
        elif t.state == TrialState.PRUNED and "error" in t.user_attrs:
            runs = [{"run_id": f"t{t.number}", "scene": "", "outcome": "error", "message": t.user_attrs["error"]}]
        else:
            continue
        fields = {f: t.params.get(p.name) for p in spec.params for f in p.fields}
        for run in runs:
            row = {"trial": t.number, **fields, **run, "reached": trial_result(t).get("reached"),
                   "params": json.dumps(t.params, sort_keys=True)}
            if t.values:
                row["objective"] = t.values[0]
                if spec.multi_objective:
                    row["objective_clearance"] = t.values[1]
            rows.append(row)
    return rows


def write_table(spec: TuneSpec, study: Any, out_dir: Path) -> list[Path]:
    columns = table_columns(spec)
    rows = trial_rows(spec, study)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    w.writerows([_cell(r.get(c)) for c in columns] for r in rows)
    _atomic_write(out_dir / TRIALS_CSV, buf.getvalue())
    written = [out_dir / TRIALS_CSV]
    try:
        import pyarrow as pa
        import pyarrow.csv as pacsv
        import pyarrow.parquet as pq
    except ImportError:
        return written
    strings = {c: pa.string() for c in ("scene", "run_id", "outcome", "message", "params")}
    table = pacsv.read_csv(io.BytesIO(buf.getvalue().encode()),
                           convert_options=pacsv.ConvertOptions(column_types=strings))
    tmp = out_dir / (TRIALS_PARQUET + ".tmp")
    pq.write_table(table, tmp)
    tmp.replace(out_dir / TRIALS_PARQUET)
    return written + [out_dir / TRIALS_PARQUET]


# ============================================================================ figures
def importances(study: Any, spec: TuneSpec) -> tuple[dict[str, float] | None, str]:
    """PED-ANOVA importances of the first objective (Optuna's own evaluator, no scikit-learn)."""
    import optuna

    trials = complete_trials(study)
    if len(spec.params) == 1:
        return {spec.params[0].name: 1.0}, "one parameter"
    if len(trials) < 4:
        return None, f"{len(trials)} finished trials: too few for importances"
    try:
        evaluator = optuna.importance.PedAnovaImportanceEvaluator()
        values = optuna.importance.get_param_importances(study, evaluator=evaluator,
                                                         target=lambda t: t.values[0])
        return {k: float(v) for k, v in values.items()}, "PED-ANOVA (optuna.importance), first objective"
    except Exception as err:  # noqa: BLE001 - e.g. every trial equal
        return None, f"importances not available: {' '.join(str(err).split())[:200]}"


def write_figures(spec: TuneSpec, study: Any, out_dir: Path, imp: dict | None, imp_note: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trials = complete_trials(study)
    written = []
    # ---- optimisation history
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if trials:
        xs = [t.number for t in trials]
        ys = [t.values[0] for t in trials]
        ax.scatter(xs, ys, s=14, color="#2a788e", label="trial", zorder=3)
        best, bx, by = math.inf, [], []
        for x, y in zip(xs, ys):
            best = min(best, y)
            bx.append(x)
            by.append(best)
        ax.step(bx, by, where="post", color="#d62728", label="best so far")
        for k in range(1, len(spec.scenes) + 1):
            ax.axhline(k, color="#bbbbbb", lw=0.6, zorder=1)
        ax.set_xlabel("trial")
        ax.set_ylabel(f"objective: scenes missed + mean time / {spec.time_scale:.4g} s")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "no finished trials", ha="center", va="center", transform=ax.transAxes)
    ax.set_title(f"optimisation history: {spec.name} ({len(trials)} trials, {len(spec.scenes)} scenes)", fontsize=10)
    fig.tight_layout()
    fig.savefig(out_dir / HISTORY_PNG, dpi=110)
    plt.close(fig)
    written.append(out_dir / HISTORY_PNG)
    # ---- importances
    fig, ax = plt.subplots(figsize=(6.5, 0.6 + 0.45 * max(len(spec.params), 2)))
    if imp:
        names = list(imp)[::-1]
        ax.barh(names, [imp[n] for n in names], color="#2a788e")
        ax.set_xlabel("importance (normalised)")
    else:
        ax.text(0.5, 0.5, imp_note, ha="center", va="center", transform=ax.transAxes, fontsize=9)
        ax.set_axis_off()
    ax.set_title(f"parameter importances: {imp_note}", fontsize=9)
    fig.tight_layout()
    fig.savefig(out_dir / IMPORTANCES_PNG, dpi=110)
    plt.close(fig)
    written.append(out_dir / IMPORTANCES_PNG)
    # ---- Pareto front
    if spec.multi_objective:
        fig, ax = plt.subplots(figsize=(6.5, 4.5))
        if trials:
            front = sorted(pareto_front(trials), key=lambda t: t.values[0])
            ax.scatter([t.values[0] for t in trials], [t.values[1] for t in trials], s=12, color="#999999",
                       label="trial")
            ax.plot([t.values[0] for t in front], [t.values[1] for t in front], "o-", color="#d62728",
                    label=f"Pareto front ({len(front)})")
            ax.legend(fontsize=8)
        ax.set_xlabel("objective: scenes missed + mean time / T (minimise)")
        ax.set_ylabel("smallest true clearance (maximise)")
        ax.set_title(f"Pareto front: {spec.name}", fontsize=10)
        fig.tight_layout()
        fig.savefig(out_dir / PARETO_PNG, dpi=110)
        plt.close(fig)
        written.append(out_dir / PARETO_PNG)
    return written


# ============================================================================ held-out scenes
def holdout_check(spec: TuneSpec, trial: Any, out_dir: Path, fp: str, contexts_for: Any,
                  generated_dir: str | None) -> dict | None:
    """Success on the family's held-out scenes: the scenes as they are (defaults) against the
    best parameters.  Cached in holdout.json for the same study and best trial."""
    if not spec.holdout or trial is None:
        return None
    key = {"fingerprint": fp, "trial": trial.number, "params": trial.params}
    cached = out_dir / HOLDOUT_JSON
    if cached.exists():
        try:
            old = json.loads(cached.read_text())
            if old.get("key") == json.loads(json.dumps(key)):
                return old
        except ValueError:
            pass
    from .evaluate import evaluate, prepare_kernels

    contexts = contexts_for(spec, spec.holdout, generated_dir)
    prepare_kernels(spec, contexts, spec.holdout, quiet=True)
    t0 = time.perf_counter()
    results = {"defaults": evaluate(spec, contexts, spec.holdout, [], "defaults"),
               "tuned": evaluate(spec, contexts, spec.holdout, spec.assignment(trial.params), f"t{trial.number}")}
    wall = time.perf_counter() - t0
    columns = ["setting", "scene", "run_id", *RESULT_COLUMNS]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for setting, res in results.items():
        for row in res.rows:
            w.writerow([_cell({**row, "setting": setting}.get(c)) for c in columns])
    _atomic_write(out_dir / HOLDOUT_CSV, buf.getvalue())
    out = {"key": key, "scenes": len(spec.holdout), "wall_time": wall,
           **{k: {"reached": r.reached, "success_rate": r.reached / r.scenes, "mean_time": r.mean_time,
                  "objective": r.score} for k, r in results.items()}}
    _atomic_write(cached, json.dumps(out, indent=2) + "\n")
    return out


# ============================================================================ all outputs
EDGE_FRACTION = 0.02  # of a range's width (log width for log ranges): "at the edge"


def edge_warnings(spec: TuneSpec, params: dict[str, Any]) -> list[str]:
    """One line per numeric parameter whose best value lies at an edge of its search range:
    the optimum may lie outside the range searched."""
    lines = []
    for p in spec.params:
        value = params.get(p.name)
        if p.kind == "categorical" or not isinstance(value, int | float) or p.low is None or p.high is None:
            continue
        if p.log and p.low > 0 and value > 0:
            lo, hi, v = math.log(p.low), math.log(p.high), math.log(value)
        else:
            lo, hi, v = float(p.low), float(p.high), float(value)
        width = hi - lo
        if width <= 0:
            continue
        near = "lower" if v - lo <= EDGE_FRACTION * width else "upper" if hi - v <= EDGE_FRACTION * width else ""
        if near:
            lines.append(f"best {p.name} = {_fmt(value)} lies at the {near} edge of its search range "
                         f"[{_fmt(p.low)}, {_fmt(p.high)}]: the optimum may lie beyond it (widen the range "
                         "in the spec and run it into another --out: a study keeps its search space)")
    return lines


def write_manifest(out_dir: Path, data: dict) -> None:
    _atomic_write(out_dir / MANIFEST, json.dumps(data, indent=2, default=str) + "\n")


def write_outputs(spec: TuneSpec, study: Any, out_dir: Path, *, url: str, n_target: int, contexts_for: Any,
                  generated_dir: str | None, holdout: bool = True) -> dict:
    """Every output rebuilt from the storage; ``holdout=False`` skips the held-out runs (after
    Ctrl-C: they are runs, and the study is not finished)."""
    from .spec import fingerprint
    from .storage import counts

    done, running, waiting = counts(study, study._storage)
    best = best_trial(study, spec)
    files = write_table(spec, study, out_dir)
    if best is not None:
        files += write_best(spec, best, out_dir, done)
    imp, imp_note = importances(study, spec)
    files += write_figures(spec, study, out_dir, imp, imp_note)
    fp = fingerprint(spec)
    holdout = holdout_check(spec, best, out_dir, fp, contexts_for, generated_dir) if holdout else None
    if holdout is not None:
        files += [out_dir / HOLDOUT_CSV, out_dir / HOLDOUT_JSON]
    manifest = {
        "spec": str(Path(spec.source).resolve()), "study": spec.name, "storage": url, "fingerprint": fp,
        "sampler": spec.sampler, "seed": spec.seed, "directions": spec.directions,
        "scenes": [s.name for s in spec.scenes], "holdout_scenes": len(spec.holdout),
        "params": {p.name: {"fields": list(p.fields), "space": p.describe()} for p in spec.params},
        "objective": {"clearance": spec.clearance_mode, "min_clearance": spec.min_clearance,
                      "time_scale": spec.time_scale},
        "trials_target": n_target, "trials_done": done, "trials_running": running, "trials_waiting": waiting,
        "status": "complete" if done >= n_target else "incomplete",
        "best": None if best is None else {
            "trial": best.number, "values": best.values, "params": best.params,
            **{k: trial_result(best).get(k) for k in ("reached", "scenes", "mean_time", "min_clearance")}},
        "importances": imp, "importances_note": imp_note, "holdout": holdout,
        "edge_warnings": [] if best is None else edge_warnings(spec, best.params),
        "files": [str(f) for f in files], "written": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    return manifest
