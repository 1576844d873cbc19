"""Compile, once per test session, the kernel modules the default suite loads.

numba compiles a kernel the first time a process calls it and caches the machine code in
``__pycache__`` beside the module; the cache is shared by every process once written.  Two
pytest-xdist workers that start on the same shape at the same time would both compile it
(15-30 s of one core per module), so ``conftest.py`` runs this script in two processes before the
workers start (``python tests/prewarm.py K 2`` takes every second job from the K-th), and the
workers and their subprocesses then load cached code.  It only saves time: a test that calls
something not warmed here compiles it itself, as it would without this script.

The modules are the committed ones in ``generated/`` and the on-demand ones in the user cache
(``kernels.load`` with no folder), where the tests load them.
"""

from __future__ import annotations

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
# ordered by cost, largest first, so that the two processes get about the same work
JOBS: list[tuple[object, tuple[str, ...]]] = [
    (SCENARIOS / "scenario3.toml", ("evaluate", "barriers")),
    (SCENARIOS / "scenario2.toml", DIRECT),
    (SCENARIOS / "trains" / "crossing_moving.toml", DIRECT),
    (SCENARIOS / "scenario1.toml", DIRECT),
    (((0, 1), 1, 1, "exact", True), (*DIRECT, "lyapunov_t")),
    (DATA / "trains_small.toml", DIRECT),
    (DATA / "moving_small.toml", (*DIRECT, "lyapunov_t")),
    (DATA / "sweep_tiny.toml", DIRECT),
    (((1,), 1, 1, "paper", False), DIRECT),
    (((0,), 1, 1, "exact", False), (*DIRECT, *ACCURATE, "direct", "accurate")),
    (((2,), 1, 0, "exact", False), DIRECT),
    (((0,), 0, 2, "exact", False), DIRECT),
    (((1,), 2, 0, "paper", False), DIRECT),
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
        else:
            getattr(module, name)(*_arguments(module, variant, x, p, motion))


def main(argv: list[str]) -> int:
    first, step = (int(a) for a in argv[1:3]) if len(argv) >= 3 else (0, 1)
    start = time.perf_counter()
    failed = 0
    for job in JOBS[first::step]:
        try:
            warm(job)
        except Exception as err:  # noqa: BLE001 - the test that loads this module reports it properly
            failed += 1
            print(f"prewarm: {job[0]}: {type(err).__name__}: {err}", file=sys.stderr)
    print(f"prewarm {first}/{step}: {len(JOBS[first::step])} modules in {time.perf_counter() - start:.0f} s",
          file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
