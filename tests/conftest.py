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
