"""Fixtures shared by test files."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
TINY = Path(__file__).parent / "data" / "sweep_tiny.toml"  # n = 1, q = 1, m = 1


@pytest.fixture(scope="session")
def cli_first_run(tmp_path_factory) -> tuple[subprocess.CompletedProcess, Path, Path]:
    """`ntrailer run` of the tiny scenario into an empty kernel folder (NTRAILER_GENERATED_DIR):
    its kernels are generated on demand.  Returns (process, output folder, kernel folder).

    The CLI promise tests run their `ntrailer` subprocesses against the same kernel folder,
    so the tiny shape is generated and compiled once per session, not once per file."""
    gen_dir = tmp_path_factory.mktemp("cli_generated")
    out = tmp_path_factory.mktemp("cli_first_run") / "out"
    env = dict(os.environ, NTRAILER_GENERATED_DIR=str(gen_dir),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    proc = subprocess.run([sys.executable, "-m", "ntrailer_sym.cli", "run", str(TINY), "--out", str(out)],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=900)
    return proc, out, gen_dir


@pytest.fixture(scope="session")
def cli_kernel_dir(cli_first_run) -> Path:
    """The kernel folder of ``cli_first_run``, holding the compiled tiny shape."""
    return cli_first_run[2]


@pytest.fixture(scope="session")
def kernel_dir(tmp_path_factory) -> Path:
    """One folder of on-demand kernels for the session: a small shape that several test files load
    (the derivation, coordinate and geometry checks) is generated and compiled once, not per file."""
    return tmp_path_factory.mktemp("kernels")


@pytest.fixture(scope="session")
def symbolic_system():
    """``symbolic.build_system`` memoised for the session: SymPy's L and its exact gradient (a cached
    property of the system) are derived once per shape for every file that checks against them."""
    import functools

    from ntrailer_sym import symbolic

    return functools.cache(symbolic.build_system)
