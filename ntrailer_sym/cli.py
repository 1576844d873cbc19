"""The ``ntrailer`` command: gen, run, check, sweep, scenarios."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

from . import __version__

if TYPE_CHECKING:
    from .runner import Summary

EXIT_BAD_INPUT = 2
MAX_CHECK_STATES = 10_000
BUNDLED_SUFFIXES = (".toml", ".svg", ".map", ".geojson")  # scenario files and the maps beside them (docs/maps.md)


class InputError(Exception):
    """One-line user-facing error; printed without a traceback, exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with the project's one-line error: ``ntrailer: error: command line: ...``, exit 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        text = " ".join(message.split())
        self.exit(EXIT_BAD_INPUT, f"ntrailer: error: command line: {self.prog}: {text} (see {self.prog} --help)\n")


def _count(maximum: int, minimum: int = 0, why: str = ""):  # noqa: ANN202
    """argparse type: an integer in [minimum, maximum], checked before anything is built."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text[:40]!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        if value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}{why}, got {str(value)[:40]}")
        return value
    return parse


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number, got {text[:40]!r}") from None


def output_folder(text: str, option: str = "--out") -> Path:
    """Check an output folder before any work: non-empty, not a file, creatable and writable.

    Nothing is created here; the folder is made when results are written.
    """
    from .scenario import display_path

    shown = display_path(text)
    if not text.strip():
        raise InputError(f"{shown!r}: {option}: must not be empty")
    try:
        path = Path(text)
        if path.exists():
            if not path.is_dir():
                raise InputError(f"{shown}: {option}: exists and is not a folder")
            if not os.access(path, os.W_OK | os.X_OK):
                raise InputError(f"{shown}: {option}: folder is not writable")
            return path
        parent = path.absolute().parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
    except (OSError, ValueError) as err:
        raise InputError(f"{shown}: {option}: not a usable path ({err})") from None
    if not parent.is_dir():
        raise InputError(f"{shown}: {option}: cannot be created: {display_path(parent)} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise InputError(f"{shown}: {option}: cannot be created: {display_path(parent)} is not writable")
    return path


def variant_of(args: argparse.Namespace, command: str):  # noqa: ANN201 - a Variant
    """The Variant named by --n or --trains, --q, --m, --mdt and --moving (gen, check)."""
    from .variant import Variant

    if args.trains and args.n is not None:
        raise InputError(f"{command}: give --n N (one train) or --trains N1,N2,..., not both")
    if not args.trains and args.n is None:
        raise InputError(f"{command}: give --n N (one train) or --trains N1,N2,...")
    trains = tuple(args.trains) if args.trains else (args.n,)
    return Variant(trains, args.q, args.m, args.mdt, args.moving)


def cmd_gen(args: argparse.Namespace) -> int:
    from . import codegen, kernels

    variant = variant_of(args, "gen")
    directory = output_folder(args.out) if args.out is not None else kernels.default_gen_dir()
    start = time.perf_counter()
    path = codegen.write_module(variant, directory)
    print(f"wrote {path} ({path.stat().st_size} bytes) in {time.perf_counter() - start:.2f} s")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from . import scenario  # no SymPy or numba import until the input has passed every check
    from .integrate import OptionError, check_record_bytes

    sc = scenario.load(args.scenario)
    changes = {k: v for k, v in (("t_final", args.t_final), ("dt", args.dt)) if v is not None}
    if changes:  # held to exactly the rules of the file's [integration] table
        sc = scenario.override_integration(sc, {"t_final": "--t-final", "dt": "--dt"}, **changes)
    out = output_folder(args.out)
    try:  # wider records (several trains, moving obstacles) have their own bound, checked before any work
        check_record_bytes(sc.integration, sc.variant)
    except OptionError as err:
        raise InputError(f"{scenario.display_path(args.scenario)}: integration.{err.field}: {err.reason}") from None
    from . import runner

    try:
        module = runner.kernels_for(sc)
    except runner.UnsupportedScene as err:
        raise InputError(f"{scenario.display_path(args.scenario)}: {err}") from None
    if not (sc.variant.timed or sc.variant.several):  # the first-step test uses the one-train static integrator
        scenario.check_first_step(sc, module)
    with _staged(args.out) as staged:  # made now, after every check: refused input leaves nothing behind
        result = runner.run(sc, module=module)
        try:
            written = list(runner.write_outputs(result, staged))
            if args.plot or args.animate:
                from . import plots
                if args.plot:
                    written += plots.write_figures(sc, result.trajectory, staged, fmt=args.format)
                if args.animate:
                    written.append(plots.write_animation(sc, result.trajectory, staged / plots.animation_filename()))
        except OSError as err:
            raise InputError(f"{scenario.display_path(args.out)}: --out: cannot write: {err.strerror or err}") from None
    return _report_run(args, out, runner.one_line(result.summary), result.summary, written)


@contextlib.contextmanager
def _staged(out_text: str) -> Iterator[Path]:
    """``staging.staged_folder``: the run's files go into a hidden folder next to ``--out``,
    renamed into place only once all are written (Ctrl-C leaves ``--out`` as it was)."""
    from . import staging
    from .scenario import display_path

    try:
        with staging.staged_folder(Path(out_text)) as staged:
            yield staged
    except OSError as err:
        raise InputError(f"{display_path(out_text)}: --out: cannot write: {err.strerror or err}") from None
    except KeyboardInterrupt:
        print(f"ntrailer run: interrupted before its outputs were complete; {display_path(out_text)} is as it "
              "was (nothing partial written)", file=sys.stderr)
        raise


def _report_run(args: argparse.Namespace, out: Path, line: str, summary: Summary, staged_files: list[Path]) -> int:
    """The one result line (with what the exit code is), where the files went, -v's details."""
    converged = summary["outcome"] == "converged"
    code = 0 if converged or not args.strict else 1
    if not converged:
        line += f" [exit {code}" + ("" if args.strict else "; --strict exits 1 unless converged") + "]"
    print(line)
    written = [out / p.name for p in staged_files]
    if args.verbose:
        print(json.dumps(summary.as_dict(), indent=2))
        for path in written:
            print(f"wrote {path}")
    names = ", ".join(p.name for p in written)
    print(f"ntrailer: outputs in {out}{os.sep}: {names}", file=sys.stderr)
    return code


def _trains(text: str) -> tuple[int, ...]:
    from . import layout

    if len(text) > 200:
        raise argparse.ArgumentTypeError("at most 8 trailer counts separated by commas")
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be trailer counts separated by commas, got {text!r}") from None
    if not 1 <= len(values) <= 8 or min(values) < 0 or max(values) > layout.MAX_TRAILERS:
        raise argparse.ArgumentTypeError(f"1 to 8 trailer counts from 0 to {layout.MAX_TRAILERS}, got {text[:60]!r}")
    return values


def cmd_check(args: argparse.Namespace) -> int:
    from .check import run_check

    variant = variant_of(args, "check")

    def say(line: str) -> None:
        print(f"check: {line}", file=sys.stderr, flush=True)

    r = run_check(variant, states=args.states, seed=args.seed, progress=say)
    what = "joint states" if variant.several else "states"
    print(f"check {variant.describe()}: {r.states} random admissible {what}"
          f"{' and times' if variant.timed else ''}, {r.seconds:.1f} s"
          + (f" (smallest inter-train distance {r.smallest_pair_distance:.3g})" if variant.several else ""))
    width = max(len(row.label) for row in r.rows)
    for row in r.rows:
        print(f"  {row.label:<{width}}  max {'rel' if row.relative else 'abs'} error {row.value:.2e}  "
              f"(tol {row.tol:.0e})")
    ok = r.passed()
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from . import sweep

    if args.summary:
        sweep.summarize(Path(args.summary), x_axis=args.x_axis, y_axis=args.y_axis)
        return 0
    if not args.spec or not args.out:
        raise InputError("sweep: give SPEC.toml and --out DIR, or --summary DIR")
    path = sweep.run_sweep(Path(args.spec), Path(args.out), workers=args.workers, executor=args.executor,
                           scheduler=args.scheduler, progress=not args.no_progress,
                           batched=False if args.one_at_a_time else None)
    print(f"results: {path} (plots: ntrailer sweep --summary {args.out}; rerun the same command to resume)")
    return 0


def cmd_scenarios(args: argparse.Namespace) -> int:
    import shutil

    from . import resources

    source = resources.scenarios_dir()
    files = sorted(p.relative_to(source) for p in source.rglob("*") if p.suffix in BUNDLED_SUFFIXES)
    if args.copy is None:
        print(source)
        for rel in files:
            print(f"  {rel}")
        return 0
    if not args.copy.strip():
        raise InputError("--copy: the folder name is empty")
    dest = Path(args.copy)
    if dest.exists() and not dest.is_dir():
        raise InputError(f"--copy: {dest}: exists and is not a folder")
    clashes = [str(dest / rel) for rel in files if (dest / rel).exists()]
    if clashes:
        raise InputError(f"--copy: {clashes[0]}: exists; nothing copied (choose an empty folder)")
    try:
        for rel in files:
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source / rel, dest / rel)
            print(f"wrote {dest / rel}")
    except OSError as err:
        raise InputError(f"--copy: {dest}: {err.strerror or err}") from None
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from .tune import run_tune

    m = run_tune(Path(args.spec), Path(args.out), trials=args.trials, workers=args.workers,
                 storage_url=args.storage, progress=not args.no_progress,
                 batched=False if args.one_at_a_time else None)
    best = m["best"]
    if best is None:
        print(f"tune {m['study']}: no finished trial")
        return 0
    mean = f", mean time to target {best['mean_time']:.2f} s" if best["mean_time"] is not None else ""
    print(f"tune {m['study']}: {m['trials_done']} trials ({m['trials_this_call']} this call, "
          f"{m['wall_time_this_call']:.1f} s); best trial #{best['trial']}: {best['reached']}/{best['scenes']} "
          f"scenes reached{mean}; params {json.dumps(best['params'])}")
    if m.get("holdout"):
        h = m["holdout"]
        print(f"held-out scenes ({h['scenes']}): defaults reach {h['defaults']['reached']}, "
              f"tuned reach {h['tuned']['reached']}")
    for warning in m.get("edge_warnings", []):
        print(f"tune: warning: {warning}", file=sys.stderr)
    print(f"outputs: {Path(args.out) / 'best.toml'} (run it: ntrailer run {Path(args.out) / 'best.toml'} --out DIR), "
          f"{Path(args.out) / 'trials.csv'}, figures in {args.out}")
    return 0


def cmd_fields(args: argparse.Namespace) -> int:
    from . import fields

    if args.maps is not None:  # maps drawn by others, with their start/target pairs (docs/maps.md)
        from .maps import benchmark
        if args.workers is not None and args.workers < 1:
            raise InputError("fields: --workers must be >= 1")
        result = benchmark.run_maps(Path(args.maps), output_folder(args.out), workers=args.workers,
                                    progress=not args.no_progress)
        print(result["table"])
        print(f"{result['scenes']} start/target pairs x 2 strategies in {result['seconds']:.0f} s; wrote {args.out}/"
              "rows.csv, summary.csv, summary.md, success_vs_density.png")
        return 0
    args.families = args.families or list(fields.STATIC_FAMILIES)
    args.trailers = args.trailers or list(fields.TRAILERS)
    unknown = sorted(set(args.families) - set(fields.FAMILIES))
    if unknown:
        raise InputError(f"fields: --families: unknown family {unknown[0]!r}; one of {', '.join(fields.FAMILIES)}")
    bad_n = sorted(set(args.trailers) - set(fields.TRAILERS))
    if bad_n:
        raise InputError(f"fields: --trailers: {bad_n[0]} is not one of {', '.join(map(str, fields.TRAILERS))}")
    if args.seeds < 1 or args.workers is not None and args.workers < 1:
        raise InputError("fields: --seeds and --workers must be >= 1")
    result = fields.run_benchmark(Path(args.out), families=args.families, trailers=args.trailers,
                                  seeds=range(args.first_seed, args.first_seed + args.seeds), workers=args.workers,
                                  progress=not args.no_progress, batched=not args.one_at_a_time)
    print(result["table"])
    print(f"{result['scenes']} scenes x 2 strategies in {result['seconds']:.0f} s; wrote {args.out}/rows.csv, "
          f"summary.csv, summary.md, success_vs_density.png")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    from .maps import importer

    imp = importer.build(args.map, args.robot, tuple(args.start), tuple(args.target), scale=args.scale,
                         tolerance=args.tolerance, bounds=tuple(args.bounds) if args.bounds else None)
    path = importer.write(imp, args.out)
    cx, cy = imp.frame.centre
    print(f"wrote {path}: {imp.segments} segments (from {imp.sides_before} polygon sides), obstacles grown by at "
          f"most {imp.tolerance:g}; workspace |X| <= {imp.workspace[0]:g}, |Y| <= {imp.workspace[1]:g}; "
          f"X = {args.scale:g} (x - {cx:g}), Y = {'-' if imp.frame.flip else ''}{args.scale:g} (y - {cy:g})")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .scenario import MAX_ELLIPSES, MAX_LINES, MAX_TRAILERS

    n_type = _count(MAX_TRAILERS, why=" (the supported maximum, see docs/bad_input.md)")
    q_type, m_type = _count(MAX_ELLIPSES), _count(MAX_LINES)
    parser = _Parser(
        prog="ntrailer",
        description="LbCS for a standard n-trailer robot: generate numba kernels from SymPy, run scenarios, "
                    "check the derivation, sweep parameters.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    gen = sub.add_parser("gen", help="generate the kernel module for a shape",
                         description="Generate lbcs_n{N}_q{Q}_m{M}_{MDT}.py from the SymPy model into --out, "
                                     "else $NTRAILER_GENERATED_DIR, else generated/ in a source checkout, else "
                                     "the per-user cache folder (--moving: lbcs_n{N}_q{Q}_m{M}_{MDT}_moving.py; "
                                     "--trains: lbcs_trains_n{N1}-{N2}-..._q{Q}_m{M}_{MDT}.py; both: "
                                     "lbcs_trains_..._moving.py). Byte-identical on an unchanged generator.")
    gen.add_argument("--n", type=n_type, help=f"number of trailers, one train (0..{MAX_TRAILERS})")
    gen.add_argument("--trains", type=_trains, metavar="N1,N2,...",
                     help="several trains with these trailer counts, obstacles shared (docs/trains.md)")
    gen.add_argument("--q", type=q_type, default=6, help=f"number of ellipses (default 6, at most {MAX_ELLIPSES})")
    gen.add_argument("--m", type=m_type, default=5, help=f"number of line segments (default 5, at most {MAX_LINES})")
    gen.add_argument("--mdt", choices=("exact", "paper"), default="exact",
                     help="ellipse side parameter: exact minimiser of W (default) or the paper's projection")
    gen.add_argument("--moving", action="store_true",
                     help="obstacles may move: time and the motion vector are kernel inputs (docs/moving_obstacles.md)")
    gen.add_argument("--out", help="output folder (default: $NTRAILER_GENERATED_DIR, else generated/ in a "
                                   "source checkout, else the per-user cache folder)")
    gen.set_defaults(func=cmd_gen)

    run = sub.add_parser("run", help="run a scenario",
                         description="Integrate a scenario with the guarded RK4 and write trajectory.npz and "
                                     "summary.json into --out. Prints one line with the outcome "
                                     "(converged, left-domain, stalled, timeout, no-route). Uses the escape "
                                     "strategy (the paper's direct run first, kept where it reaches the target; else "
                                     "routes, legs, and a lookahead search of up to [escape] "
                                     "search_rollouts simulated alternatives where the legs alone stall, then a "
                                     "train-aware path planned with every trailer simulated ([escape] "
                                     "path_expansions nodes per plan, 0: off) followed from the start, and, if "
                                     "[escape] search_legs > 0, a tree search of that many short legs) unless "
                                     "the file says [escape] enabled = false. "
                                     "Kernels for a shape with no generated module are generated on demand. "
                                     "Scenarios with moving obstacles use the time-dependent kernels "
                                     "(docs/moving_obstacles.md); a file with [[trains]] runs several trains "
                                     "(docs/trains.md).")
    run.add_argument("scenario", help="scenario TOML file (format: docs/scenario_format.md)")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--plot", action="store_true", help="write the figures (trajectory, v/w, sigma, L/L-dot)")
    run.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format (default png)")
    run.add_argument("--animate", action="store_true",
                     help="write an animation of the train (MP4 where ffmpeg exists, else GIF)")
    run.add_argument("--t-final", type=_number, help="override integration.t_final (s; same bounds as the file)")
    run.add_argument("--dt", type=_number, help="override integration.dt (s; same bounds as the file)")
    run.add_argument("--strict", action="store_true", help="exit 1 unless the outcome is converged")
    run.add_argument("-v", "--verbose", action="store_true", help="print the summary and written files")
    run.set_defaults(func=cmd_run)

    chk = sub.add_parser("check", help="check the derivation at random admissible states",
                         description="Compare the generated gradient with SymPy's own derivative of L and with "
                                     "central finite differences of the generated L, and check "
                                     "L-dot = -delta1 v^2 - delta2 omega^2 to 1e-9 max(1, |target|) under the "
                                     "generated controllers (with moving obstacles: plus dL/dt and its compensation; "
                                     "several trains: the sum over trains). Any shape: --n or --trains, with or "
                                     "without --moving. Prints the largest errors; exit 1 on failure.")
    chk.add_argument("--n", type=n_type, help=f"number of trailers, one train (0..{MAX_TRAILERS})")
    chk.add_argument("--trains", type=_trains, metavar="N1,N2,...",
                     help="several trains: joint L and gradient against SymPy per train plus the geometric "
                          "inter-train terms, L-dot identity (docs/trains.md)")
    chk.add_argument("--q", type=q_type, default=1, help=f"number of ellipses (default 1, at most {MAX_ELLIPSES})")
    chk.add_argument("--m", type=m_type, default=1, help=f"number of line segments (default 1, at most {MAX_LINES})")
    chk.add_argument("--mdt", choices=("exact", "paper"), default="exact", help="ellipse mode (default exact)")
    chk.add_argument("--moving", action="store_true",
                     help="obstacles move: L(x, t), grad_x L and dL/dt vs SymPy and finite differences in x "
                          "and t, L-dot vs its derived expression (docs/moving_obstacles.md)")
    chk.add_argument("--states", type=_count(MAX_CHECK_STATES, minimum=1), default=20,
                     help=f"random states (default 20, 1..{MAX_CHECK_STATES})")
    chk.add_argument("--seed", type=_count(2**63 - 1), default=0, help="random seed (default 0, >= 0)")
    chk.set_defaults(func=cmd_check)

    sw = sub.add_parser("sweep", help="parameter sweep (parallel, resumable)",
                        description="Run every combination of a sweep spec in parallel, appending one row per "
                                    "finished run to DIR/results.csv; rerunning resumes. --summary DIR prints "
                                    "counts per outcome and writes plots.")
    sw.add_argument("spec", nargs="?", help="sweep spec TOML")
    sw.add_argument("--out", help="results folder")
    sw.add_argument("--workers", type=int, help="parallel workers (default: all cores)")
    sw.add_argument("--executor", choices=("process", "dask"), default="process",
                    help="local processes (default) or a Dask cluster")
    sw.add_argument("--scheduler", help="Dask scheduler address (default: start a local cluster)")
    sw.add_argument("--no-progress", action="store_true", help="no progress bar")
    sw.add_argument("--one-at-a-time", action="store_true",
                    help="integrate every run alone (default: runs of one single-train static shape advance in "
                         "lockstep batches, same rows; also [run] batch = false in the spec)")
    sw.add_argument("--summary", metavar="DIR", help="summarise an existing sweep folder")
    sw.add_argument("--x-axis", help="summary: field on the x axis of the success map")
    sw.add_argument("--y-axis", help="summary: field on the y axis of the success map")
    sw.set_defaults(func=cmd_sweep)

    scn = sub.add_parser("scenarios", help="show or copy the bundled scenario files",
                         description="Print the folder holding the bundled scenario files (inside the installed "
                                     "package or the source checkout) and list them: the paper's three scenarios, "
                                     "Table 1 as printed, and the examples in maps/ (maps to import, with their "
                                     "robots and start/target pairs), moving/, sweeps/, trains/ and tune/. "
                                     "--copy DIR copies them all into DIR, keeping those sub-folders so that the "
                                     "specs' relative paths still work, and refuses to overwrite a file.")
    scn.add_argument("--copy", metavar="DIR", help="copy the bundled scenario files into DIR")
    scn.set_defaults(func=cmd_scenarios)

    tu = sub.add_parser("tune", help="tune scenario parameters with Optuna (resumable, parallel)",
                        description="Search the spec's parameters (TPE by default; CMA-ES, NSGA-II) for reaching "
                                    "the target on as many scenes as possible, then the shortest mean time. The "
                                    "study is kept in DIR/study.db (or --storage): rerunning continues it. Writes "
                                    "best.toml, trials.csv and figures into DIR.")
    tu.add_argument("spec", help="tune spec TOML (format: docs/tuning.md)")
    tu.add_argument("--out", required=True, help="output folder (holds the study unless --storage)")
    tu.add_argument("--trials", type=int, help="finished trials the study should hold (default: the spec's, else 50)")
    tu.add_argument("--workers", type=int, help="parallel worker processes on this machine (default 1)")
    tu.add_argument("--storage", help="where the study lives, shared by several processes: sqlite:///PATH (default "
                                      "sqlite:///DIR/study.db), journal:///PATH (Optuna's journal file), or a "
                                      "server, e.g. postgresql://user@host/db (pip install 'ntrailer_sym[postgres]'; "
                                      "docs/distributed.md)")
    tu.add_argument("--no-progress", action="store_true", help="no progress bar")
    tu.add_argument("--one-at-a-time", action="store_true",
                    help="integrate every scene of a trial alone (default: a trial's scenes of one single-train "
                         "static shape advance in lockstep batches, same rows; also [run] batch = false)")
    tu.set_defaults(func=cmd_tune)

    fl = sub.add_parser("fields", help="benchmark pure LbCS against the escape strategy on random scenes",
                        description="Seeded random scenes (ellipse fields of several densities, walls with gaps, "
                                    "line mazes, narrow corridors, bays; and Scenario 1 with its ellipses at random "
                                    "places) for n in {1, 4, 8, 12}; on request an ellipse crossing the route "
                                    "(crossing) and two trains passing through a gap (passing); each run with "
                                    "pure LbCS and with the escape "
                                    "strategy. Prints a table and writes rows.csv, summary.csv, summary.md and "
                                    "success_vs_density.png into --out.")
    fl.add_argument("--out", default="out/fields", help="output folder (default out/fields)")
    fl.add_argument("--families", nargs="+", metavar="FAMILY",
                    help="scene families (default: ellipses walls maze narrow bay s1-random; also crossing passing)")
    fl.add_argument("--trailers", nargs="+", type=int, metavar="N",
                    help="numbers of trailers (default 1 4 8 12; s1-random and passing are always 4)")
    fl.add_argument("--seeds", type=int, default=3, help="seeds per family, level and n (default 3)")
    fl.add_argument("--first-seed", type=int, default=0, help="first seed (default 0)")
    fl.add_argument("--workers", type=int, help="parallel processes (default: all cores)")
    fl.add_argument("--no-progress", action="store_true", help="no progress counter")
    fl.add_argument("--one-at-a-time", action="store_true",
                    help="integrate every run alone (default: the direct runs of scenes of one single-train static "
                         "shape advance in lockstep batches, same rows; several-train scenes always go one at a time)")
    fl.add_argument("--maps", metavar="DIR",
                    help="instead of random scenes: every map in DIR with its start/target pairs (a TOML per map "
                         "with map = FILE and [[pairs]]; docs/maps.md), e.g. the bundled scenarios/maps")
    fl.set_defaults(func=cmd_fields)

    im = sub.add_parser("import", help="turn a polygon or grid map into a scenario",
                        description="Read an SVG, GeoJSON (.geojson/.json), WKT, MovingAI .map or black-and-white "
                                    "PNG map and write a scenario: the map's obstacles as line segments, grown by "
                                    "at most --tolerance and simplified (never shrunk: they contain the map's "
                                    "obstacles), the workspace from the map's extent, the robot and every "
                                    "parameter from --robot, start and target in map coordinates (docs/maps.md).")
    im.add_argument("map", help="map file (.svg, .geojson, .json, .wkt, .map, .png)")
    im.add_argument("--robot", required=True, help="scenario TOML giving robot, limits, control, convergence, "
                                                   "integration (and escape); its obstacles are ignored")
    im.add_argument("--start", nargs=3, type=_number, required=True, metavar=("X", "Y", "HEADING_DEG"),
                    help="start of the tractor in map coordinates; heading counter-clockwise from the picture's "
                         "rightward direction (every trailer in line)")
    im.add_argument("--target", nargs=2, type=_number, required=True, metavar=("X", "Y"),
                    help="target in map coordinates")
    im.add_argument("--scale", type=_number, default=1.0, help="scenario units per map unit (default 1)")
    im.add_argument("--tolerance", type=_number,
                    help="largest growth of an obstacle, scenario units (default: one cell for grids, else 0.2%% "
                         "of the workspace diagonal; 0: exact sides)")
    im.add_argument("--bounds", nargs=4, type=_number, metavar=("XMIN", "YMIN", "XMAX", "YMAX"),
                    help="map extent in map coordinates (default: the SVG viewBox, the whole grid, the GeoJSON "
                         "bbox, else the obstacles' bounding box)")
    im.add_argument("--out", required=True, help="scenario TOML to write")
    im.set_defaults(func=cmd_import)
    return parser


def _one_line_errors() -> tuple[type[BaseException], ...]:
    """Exception types printed as one line. KernelError and SweepError can only have been
    raised if their modules were imported, so they are looked up, never imported: refusing
    bad input must not wait for SymPy's or numba's import."""
    from .scenario import ScenarioError

    found: tuple[type[BaseException], ...] = (ScenarioError, InputError)
    for module, name in (("ntrailer_sym.kernels", "KernelError"), ("ntrailer_sym.sweep", "SweepError")):
        error = getattr(sys.modules.get(module), name, None)
        if isinstance(error, type) and issubclass(error, BaseException):
            found += (error,)
    return found


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("ntrailer: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        if not isinstance(err, _one_line_errors()):
            raise
        print(f"ntrailer: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT


def entry() -> None:
    """The process's entry point (the ``ntrailer`` script, ``python -m ntrailer_sym.cli``).

    Once a command has returned, its outputs are in place; a Ctrl-C while the interpreter shuts
    down (numba's and matplotlib's exit hooks take a moment) must not turn a finished command into
    a death by SIGINT, so it is ignored from then on. One that lands just before is an interrupt
    like any other: exit 130."""
    import signal

    try:
        code = main()
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except KeyboardInterrupt:
        print("ntrailer: interrupted", file=sys.stderr)
        code = 130
    sys.exit(code)


if __name__ == "__main__":
    entry()
