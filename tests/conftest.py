"""Fixtures shared by test files."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FIRST_RUN_SCENE = Path(__file__).parent / "data" / "first_run_tiny.toml"  # n = 0, q = 0, m = 0: the quickest compile


def pytest_configure(config: pytest.Config) -> None:
    """Before pytest-xdist starts its workers, compile the kernels the default suite uses, in as
    many processes as there are workers, each taking the next job not yet taken (tests/prewarm.py;
    numba's cache is then shared by all).

    Only for a distributed run of the whole default suite (no file or node given, not -m slow):
    a run of one file compiles what it uses itself.  NTRAILER_TEST_PREWARM=0 turns it off."""
    workers = getattr(config.option, "numprocesses", None) or 0
    whole_suite = [str(config.rootpath / a) for a in config.args] in ([], [str(Path(__file__).parent)])
    if (hasattr(config, "workerinput") or not isinstance(workers, int) or workers < 2 or not whole_suite
            or config.option.collectonly or os.environ.get("NTRAILER_TEST_PREWARM", "1") == "0"
            or config.option.markexpr != "not slow"):
        return
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("NTRAILER_GENERATED_DIR", None)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="ntrailer-prewarm-") as claims:  # which process takes which job
        procs = [subprocess.Popen([sys.executable, str(Path(__file__).parent / "prewarm.py"), claims, str(k)],
                                  env=env, cwd=ROOT) for k in range(workers)]
        codes = [p.wait() for p in procs]
    print(f"conftest: kernels compiled before the workers start in {time.perf_counter() - started:.0f} s"
          f"{'' if not any(codes) else f' (a prewarm process exited with {codes})'}", file=sys.stderr)


@pytest.fixture(scope="session")
def cli_first_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path, Path]:
    """`ntrailer run` of the smallest scene (tests/data/first_run_tiny.toml) into an empty kernel
    folder (NTRAILER_GENERATED_DIR): its kernels are generated on demand.  Returns (process,
    output folder, kernel folder).

    Only the on-demand promise needs the empty folder; other ``ntrailer`` subprocesses use
    ``cli_kernel_dir``, where the shapes the tests use are already compiled."""
    gen_dir = tmp_path_factory.mktemp("cli_generated")
    out = tmp_path_factory.mktemp("cli_first_run") / "out"
    env = dict(os.environ, NTRAILER_GENERATED_DIR=str(gen_dir),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", "run", str(FIRST_RUN_SCENE), "--out", str(out)],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    return proc, out, gen_dir


@pytest.fixture(scope="session")
def kernel_dir() -> Path:
    """The on-demand kernel folder of the user cache (``resources.user_cache_dir``; CI points
    XDG_CACHE_HOME at an empty one): one folder for every test file, xdist worker and ``ntrailer``
    subprocess, so a shape is generated and compiled once per machine, not once per file or worker
    (numba caches beside the module).  Modules written by another generator version are never used."""
    from ntrailer_sym import resources

    return resources.user_cache_dir()


@pytest.fixture(scope="session")
def cli_kernel_dir(kernel_dir) -> Path:
    """The kernel folder for ``ntrailer`` subprocesses (NTRAILER_GENERATED_DIR): ``kernel_dir``."""
    return kernel_dir


@pytest.fixture(scope="session")
def symbolic_system():
    """``symbolic.build_system`` memoised for the session: SymPy's L and its exact gradient (a cached
    property of the system) are derived once per shape for every file that checks against them."""
    import functools

    from ntrailer_sym import symbolic

    return functools.cache(symbolic.build_system)
