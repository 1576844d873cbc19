"""docs/api.md: its examples run, it names every field and summary key, and the package imports
cheaply (no SymPy, numba or numpy until a function is called)."""

from __future__ import annotations

import dataclasses
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
API = (ROOT / "docs" / "api.md").read_text()
EXAMPLES = re.findall(r"^```python\n(.*?)^```", API, flags=re.S | re.M)


def test_import_is_cheap_and_the_public_names_resolve():
    code = ("import sys, ntrailer_sym; heavy = [m for m in ('numpy', 'sympy', 'numba') if m in sys.modules]; "
            "print(heavy); import ntrailer_sym.integrate as i, ntrailer_sym.scenario as s; "
            "print(ntrailer_sym.Trajectory is i.Trajectory, ntrailer_sym.Scenario is s.Scenario)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines() == ["[]", "True True"]


@pytest.mark.parametrize("index", range(len(EXAMPLES)))
def test_the_examples_run(index):
    code = EXAMPLES[index]
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    if index == 0:
        lines = proc.stdout.splitlines()
        assert lines[0] == "converged 172.12"
        assert lines[1].startswith("no/such/file.toml: ")  # the one-line error


def test_every_trajectory_field_and_summary_key_is_documented():
    import ntrailer_sym
    from ntrailer_sym import runner

    for field in dataclasses.fields(ntrailer_sym.Trajectory):
        assert f"`{field.name}`" in API, field.name
    sc = ntrailer_sym.load(str(ROOT / "scenarios" / "scenario1.toml"))
    result = runner.run(sc, options=replace(sc.integration, t_final=0.5))
    for key in result.summary:
        assert f"`{key}`" in API, key
