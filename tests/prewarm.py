"""Compile, once per test session, the kernel modules the default suite loads.

numba compiles a kernel the first time a process calls it and caches the machine code in
``__pycache__`` beside the module; the cache is shared by every process once written.  Two
pytest-xdist workers that start on the same shape at the same time would both compile it
(15-30 s of one core per module), so ``conftest.py`` runs this script in as many processes as
there are workers before the workers start (``python tests/prewarm.py CLAIMS K``: each process
takes the next job no other has claimed), and the workers and their subprocesses then load
cached code.  It only saves time: a test that calls
something not warmed here compiles it itself, as it would without this script.

The modules are the committed ones in ``generated/`` and the on-demand ones in the user cache
(``kernels.load`` with no folder), where the tests load them.
"""

from __future__ import annotations

import os
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
DATA = ROOT / "tests" / "data"
SCENARIOS = ROOT / "scenarios"

# (what, calls): what is a scene file (its variant's module, one short run of its integrator) or
# a variant given as (trains, q, m, mdt, timed); calls are the wrappers the tests call on it, and
# "direct" / "accurate" a zero-length integration in those coordinates.
DIRECT = ("evaluate", "lyapunov", "gradient", "rhs", "barriers")
ACCURATE = ("evaluate_accurate", "lyapunov_accurate", "gradient_accurate", "rhs_accurate", "barriers_accurate")
TIMED = ("lyapunov_t", "motion")
# largest first, so that the processes finish at about the same time; "lyapunov_dot" where
# tests/test_model_physics.py calls it
JOBS: list[tuple[object, tuple[str, ...]]] = [
    (SCENARIOS / "scenario3.toml", ("evaluate", "barriers")),
    (SCENARIOS / "scenario2.toml", (*DIRECT, "lyapunov_dot")),
    (SCENARIOS / "scenario1.toml", (*DIRECT, "lyapunov_dot")),
    (DATA / "trains_moving_small.toml", (*DIRECT, *TIMED, "lyapunov_dot")),
    (DATA / "trains_small.toml", (*DIRECT, "lyapunov_dot")),
    (DATA / "moving_small.toml", (*DIRECT, *TIMED, "lyapunov_dot")),
    (DATA / "sweep_tiny.toml", DIRECT),
    (((0,), 1, 1, "exact", False), (*DIRECT, *ACCURATE, "direct", "accurate")),
    (((1,), 1, 1, "paper", False), DIRECT),
    (((2,), 1, 0, "exact", False), DIRECT),
    (((1,), 2, 0, "paper", False), DIRECT),
    (((0,), 0, 2, "exact", False), DIRECT),
    (((1,), 0, 0, "exact", False), ("evaluate", *ACCURATE)),
]

def _arguments(module, variant, x: np.ndarray, p: np.ndarray, motion: np.ndarray | None):  # noqa: ANN001, ANN202
    return (x, 0.0, p, motion) if variant.timed else (x, p)


def warm(job: tuple[object, tuple[str, ...]]) -> None:
    from ntrailer_sym import check, integrate, kernels, runner, scenario
    from ntrailer_sym.variant import Variant

    what, calls = job
    motion = None
    if isinstance(what, Path):
        sc = scenario.load(what)
        module = runner.kernels_for(sc, quiet=True)
        variant = sc.variant
        sc = replace(sc, integration=replace(sc.integration, t_final=sc.integration.dt),
                     escape=replace(sc.escape, enabled=False))
        runner.run(sc, module=module)  # compiles the integrator the scene's runs use
        x, p = sc.initial_state(), sc.params()
        motion = sc.motion_vector() if variant.timed else None
    else:
        trains, q, m, mdt, timed = what
        variant = Variant(trains, q, m, mdt, timed)
        module = kernels.load(variant, quiet=True)
        rng = np.random.default_rng(0)
        p = np.concatenate([check.random_params(s, rng) for s in variant.shapes])
        p = np.concatenate([p, np.zeros(module.PARAM_SIZE - len(p))])
        x = np.zeros(variant.state_size)
        if timed:
            motions = (scenario.Motion.constant_velocity(0.0, 0.0),) * (q + m)
            motion = scenario.motion_vector(motions, scenario.MotionControl())
    for name in calls:
        if name in ("direct", "accurate"):
            opts = integrate.IntegrationOptions(coordinates=name, t_final=0.01)
            integrate.integrate(module, x, p, target=(0.0, 0.0), target_radius=1.0, options=opts)
        elif name.endswith("_accurate"):
            getattr(module, name)(x, p)
        elif name == "motion":
            module.motion(0.0, motion)
        else:
            getattr(module, name)(*_arguments(module, variant, x, p, motion))


def _label(what: object) -> str:
    return what.stem if isinstance(what, Path) else "trains={} q={} m={} {}{}".format(
        ",".join(map(str, what[0])), *what[1:4], " moving" if what[4] else "")


def _claim(claims: Path, index: int) -> bool:
    """True for the one process that creates claims/<index> first (O_EXCL: atomic)."""
    try:
        os.close(os.open(claims / str(index), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


def main(argv: list[str]) -> int:
    """``prewarm.py CLAIMS K``: take the jobs in order, each one not yet claimed in the folder
    CLAIMS by another process (so the processes stay busy until the list is done, whatever each
    job costs); K names this process in the one line it prints.  ``prewarm.py``: every job."""
    claims = Path(argv[1]) if len(argv) > 1 else None
    me = argv[2] if len(argv) > 2 else "0"
    start, cpu = time.perf_counter(), time.process_time()
    failed, done = 0, []
    for index, job in enumerate(JOBS):
        if claims is not None and not _claim(claims, index):
            continue
        began, began_cpu = time.perf_counter(), time.process_time()
        try:
            warm(job)
        except Exception as err:  # noqa: BLE001 - the test that loads this module reports it properly
            failed += 1
            print(f"prewarm: {job[0]}: {type(err).__name__}: {err}", file=sys.stderr)
        wall, used = time.perf_counter() - began, time.process_time() - began_cpu
        done.append(f"{_label(job[0])} {wall:.0f} s ({used:.0f} s CPU)")
    print(f"prewarm {me}: {len(done)} modules in {time.perf_counter() - start:.0f} s "
          f"({time.process_time() - cpu:.0f} s CPU): {'; '.join(done)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
