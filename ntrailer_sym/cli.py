"""The ``ntrailer`` command: gen, run, check, sweep."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from . import __version__

EXIT_BAD_INPUT = 2


class InputError(Exception):
    """One-line user-facing error; printed without a traceback, exit code 2."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def cmd_gen(args: argparse.Namespace) -> int:
    from . import codegen, kernels

    directory = Path(args.out) if args.out else kernels.generated_dir()
    start = time.perf_counter()
    if args.trains and args.moving:
        raise InputError("gen: --moving and --trains cannot be combined (docs/trains.md)")
    if args.trains:
        from . import multi_kernels
        directory = Path(args.out) if args.out else multi_kernels.trains_dir()
        path = multi_kernels.write_module(args.trains, args.q, args.m, args.mdt, directory)
    elif args.n is None:
        raise InputError("gen: give --n N (one train) or --trains N1,N2,...")
    elif args.moving:
        from . import moving_codegen, moving_kernels
        directory = Path(args.out) if args.out else moving_kernels.moving_dir()
        path = moving_codegen.write_module(args.n, args.q, args.m, args.mdt, directory)
    else:
        path = codegen.write_module(args.n, args.q, args.m, args.mdt, directory)
    print(f"wrote {path} ({path.stat().st_size} bytes) in {time.perf_counter() - start:.2f} s")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from . import multi, runner, scenario

    if multi.is_multi(scenario.read_toml(args.scenario)):  # several trains (docs/trains.md)
        return _run_trains(args)
    sc = scenario.load(args.scenario)
    if args.t_final is not None or args.dt is not None:
        from dataclasses import replace
        changes = {k: v for k, v in (("t_final", args.t_final), ("dt", args.dt)) if v is not None}
        try:
            sc = replace(sc, integration=replace(sc.integration, **changes))
        except ValueError as err:
            raise InputError(f"{args.scenario}: integration: {err}") from None
    result = runner.run(sc)
    out = Path(args.out)
    npz, js = runner.write_outputs(result, out)
    written = [npz, js]
    if args.plot or args.animate:
        from . import plots
        figures = plots
        if sc.is_moving:  # obstacles drawn where they are in time
            from . import moving_plots as figures
        if args.plot:
            written += figures.write_figures(sc, result.trajectory, out, fmt=args.format)
        if args.animate:
            written.append(figures.write_animation(sc, result.trajectory, out / plots.animation_filename()))
    print(runner.one_line(result.summary))
    if args.verbose:
        print(json.dumps(result.summary, indent=2))
        for path in written:
            print(f"wrote {path}")
    return 0 if result.summary["outcome"] == "converged" or not args.strict else 1


def _run_trains(args: argparse.Namespace) -> int:
    from dataclasses import replace

    from . import multi, multi_plots, multi_run, plots

    ms = multi.load_multi(args.scenario)
    options = ms.integration
    changes = {k: v for k, v in (("t_final", args.t_final), ("dt", args.dt)) if v is not None}
    if changes:
        try:
            options = replace(options, **changes)
        except ValueError as err:
            raise InputError(f"{args.scenario}: integration: {err}") from None
    result = multi_run.run(ms, options=options)
    out = Path(args.out)
    written = multi_run.write_outputs(result, out)
    if args.plot:
        written += multi_plots.write_figures(ms, result.trajectory, out, fmt=args.format)
    if args.animate:
        written.append(multi_plots.write_animation(ms, result.trajectory, out / plots.animation_filename()))
    print(multi_run.one_line(result.summary))
    if args.verbose:
        print(json.dumps(result.summary, indent=2))
        for path in written:
            print(f"wrote {path}")
    return 0 if result.summary["outcome"] == "converged" or not args.strict else 1


def _trains(text: str) -> tuple[int, ...]:
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be trailer counts separated by commas, got {text!r}") from None
    if not 1 <= len(values) <= 8 or min(values) < 0:
        raise argparse.ArgumentTypeError(f"1 to 8 non-negative trailer counts, got {text!r}")
    return values


def _check_trains(args: argparse.Namespace) -> int:
    from .multi_check import run_check

    r = run_check(args.trains, args.q, args.m, args.mdt, states=args.states, seed=args.seed)
    print(f"check --trains {','.join(map(str, r.trains))} q={r.q} m={r.m} mdt={r.mdt}: {r.states} random admissible "
          f"joint states, {r.seconds:.1f} s (smallest inter-train distance {r.smallest_pair_distance:.3g})")
    rows = [("L            generated vs SymPy L_a + geometric pair terms", r.max_rel_L, "1e-9"),
            ("D_ij         generated vs half squared geometric distance", r.max_rel_pair_barrier, "1e-9"),
            ("grad L       generated vs SymPy grad L_a + FD of pair terms", r.max_rel_grad_independent, "1e-5"),
            ("grad L       generated vs central FD of generated L", r.max_rel_grad_fd, "1e-5"),
            ("L-dot        vs sum_a (-d1 v_a^2 - d2 w_a^2)", r.max_rel_ldot, "1e-9")]
    for label, value, tol in rows:
        print(f"  {label:<62} max rel error {value:.2e}  (tol {tol})")
    ok = r.passed()
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


def cmd_check(args: argparse.Namespace) -> int:
    from .check import run_check

    if args.trains and args.moving:
        raise InputError("check: --moving and --trains cannot be combined (docs/trains.md)")
    if args.trains:
        return _check_trains(args)
    if args.n is None:
        raise InputError("check: give --n N (one train) or --trains N1,N2,...")
    if args.moving:
        return _check_moving(args)

    report = run_check(args.n, args.q, args.m, args.mdt, states=args.states, seed=args.seed)
    print(f"check n={args.n} q={args.q} m={args.m} mdt={args.mdt}: {report.states} random admissible states, "
          f"{report.seconds:.1f} s")
    print(f"  L            generated vs SymPy          max rel error {report.max_rel_L:.2e}  (tol 1e-9)")
    print(f"  grad L       generated vs SymPy diff     max rel error {report.max_rel_grad_sympy:.2e}  (tol 1e-9)")
    print(f"  closed loop  generated vs SymPy rhs      max rel error {report.max_rel_rhs_sympy:.2e}  (tol 1e-9)")
    print(f"  grad L       generated vs central FD     max rel error {report.max_rel_grad_fd:.2e}  (tol 1e-5)")
    print(f"  L-dot        vs -d1 v^2 - d2 w^2         max rel error {report.max_rel_ldot:.2e}  (tol 1e-9)")
    ok = report.passed()
    print("PASS" if ok else "FAIL")
    return 0 if ok else 1


def _check_moving(args: argparse.Namespace) -> int:
    from .moving_check import run_check

    r = run_check(args.n, args.q, args.m, args.mdt, states=args.states, seed=args.seed)
    print(f"check --moving n={args.n} q={args.q} m={args.m} mdt={args.mdt}: {r.states} random admissible states "
          f"and times, moving obstacles, {r.seconds:.1f} s")
    rows = [("L(x, t)      generated vs SymPy", r.max_rel_L, "1e-9"),
            ("grad_x L     generated vs SymPy diff", r.max_rel_grad_sympy, "1e-9"),
            ("dL/dt        generated vs SymPy diff", r.max_rel_Lt_sympy, "1e-9"),
            ("closed loop  generated vs SymPy rhs", r.max_rel_rhs_sympy, "1e-9"),
            ("grad_x L     generated vs central FD in x", r.max_rel_grad_fd, "1e-5"),
            ("dL/dt        generated vs central FD in t", r.max_rel_Lt_fd, "1e-5"),
            ("L-dot        vs derived expression", r.max_rel_ldot, "1e-9"),
            ("L-dot        vs SymPy grad L . x' + dL/dt", r.max_rel_ldot_sympy, "1e-9"),
            ("motion       kernel vs numpy.interp (abs)", r.max_abs_motion, "1e-9")]
    for label, value, tol in rows:
        print(f"  {label:<44} max error {value:.2e}  (tol {tol})")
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
                           scheduler=args.scheduler, progress=not args.no_progress)
    print(f"results: {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ntrailer",
        description="LbCS for a standard n-trailer robot: generate numba kernels from SymPy, run scenarios, "
                    "check the derivation, sweep parameters.")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    gen = sub.add_parser("gen", help="generate the kernel module for a shape",
                         description="Generate generated/lbcs_n{N}_q{Q}_m{M}_{MDT}.py from the SymPy model "
                                     "(--moving: generated/moving/lbcs_n{N}_q{Q}_m{M}_{MDT}_moving.py). "
                                     "Byte-identical on an unchanged generator.")
    gen.add_argument("--n", type=_positive_int, help="number of trailers (one train)")
    gen.add_argument("--trains", type=_trains, metavar="N1,N2,...",
                     help="several trains with these trailer counts, obstacles shared: "
                          "generated/trains/lbcs_trains_n{N1}-{N2}-..._q{Q}_m{M}_{MDT}.py (docs/trains.md)")
    gen.add_argument("--q", type=_positive_int, default=6, help="number of ellipses (default 6)")
    gen.add_argument("--m", type=_positive_int, default=5, help="number of line segments (default 5)")
    gen.add_argument("--mdt", choices=("exact", "paper"), default="exact",
                     help="ellipse side parameter: exact minimiser of W (default) or the paper's projection")
    gen.add_argument("--moving", action="store_true",
                     help="generate the moving-obstacle variant (time as a kernel input) into generated/moving/")
    gen.add_argument("--out", help="output folder (default: generated/ or $NTRAILER_GENERATED_DIR)")
    gen.set_defaults(func=cmd_gen)

    run = sub.add_parser("run", help="run a scenario",
                         description="Integrate a scenario with the guarded RK4 and write trajectory.npz and "
                                     "summary.json into --out. Prints one line with the outcome "
                                     "(converged, left-domain, stalled, timeout). Kernels for a shape with no "
                                     "generated module are generated on demand. Scenarios with moving obstacles use "
                                     "the time-dependent kernels (docs/moving_obstacles.md).")
    run.add_argument("scenario", help="scenario TOML file (schema in README)")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--plot", action="store_true", help="write the figures (trajectory, v/w, sigma, L/L-dot)")
    run.add_argument("--format", choices=("png", "svg", "pdf"), default="png", help="figure format (default png)")
    run.add_argument("--animate", action="store_true",
                     help="write an animation of the train (MP4 where ffmpeg exists, else GIF)")
    run.add_argument("--t-final", type=float, help="override integration.t_final (s)")
    run.add_argument("--dt", type=float, help="override integration.dt (s)")
    run.add_argument("--strict", action="store_true", help="exit 1 unless the outcome is converged")
    run.add_argument("-v", "--verbose", action="store_true", help="print the summary and written files")
    run.set_defaults(func=cmd_run)

    chk = sub.add_parser("check", help="check the derivation at random admissible states",
                         description="Compare the generated gradient with SymPy's own derivative of L and with "
                                     "central finite differences of the generated L, and check "
                                     "L-dot = -delta1 v^2 - delta2 omega^2 to relative 1e-9 under the generated "
                                     "controllers. Prints the largest errors; exit 1 on failure.")
    chk.add_argument("--n", type=_positive_int, help="number of trailers (one train)")
    chk.add_argument("--trains", type=_trains, metavar="N1,N2,...",
                     help="check the several-trains kernels: joint L and gradient against SymPy per train plus "
                          "the geometric inter-train terms, L-dot identity (docs/trains.md)")
    chk.add_argument("--q", type=_positive_int, default=1, help="number of ellipses (default 1)")
    chk.add_argument("--m", type=_positive_int, default=1, help="number of line segments (default 1)")
    chk.add_argument("--mdt", choices=("exact", "paper"), default="exact", help="ellipse mode (default exact)")
    chk.add_argument("--moving", action="store_true",
                     help="check the moving-obstacle kernels: L(x, t), grad_x L and dL/dt vs SymPy and finite "
                          "differences in x and t, L-dot vs its derived expression (docs/moving_obstacles.md)")
    chk.add_argument("--states", type=int, default=20, help="random states (default 20)")
    chk.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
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
    sw.add_argument("--summary", metavar="DIR", help="summarise an existing sweep folder")
    sw.add_argument("--x-axis", help="summary: field on the x axis of the success map")
    sw.add_argument("--y-axis", help="summary: field on the y axis of the success map")
    sw.set_defaults(func=cmd_sweep)
    return parser


def main(argv: list[str] | None = None) -> int:
    from .kernels import KernelError
    from .scenario import ScenarioError

    parser = build_parser()
    args = parser.parse_args(argv)
    handled: tuple[type[BaseException], ...] = (ScenarioError, InputError, KernelError)
    try:
        from .sweep import SweepError
        handled += (SweepError,)
    except ImportError:
        pass
    try:
        return args.func(args)
    except handled as err:
        print(f"ntrailer: error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("ntrailer: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
