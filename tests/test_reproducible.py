"""A run's result does not depend on the process that computes it.

numba links a callee shared by several cached functions (``_rhs_accurate`` in ``integrate_accurate``
and in ``rhs_accurate``) as a weak symbol: a process runs whichever copy it loaded first.  Copies
compiled in other contexts must therefore compute the same bits, which holds for strict IEEE
arithmetic and failed under FMA contraction (records differed from the third second of Scenario 1
on, by 1 ulp, then by up to 1e-1 relative on runs that end on round-off-sized L rises).
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

_RUN = r"""
import sys
import tomllib
from dataclasses import replace
import numpy as np
from ntrailer_sym import kernels, scenario
from ntrailer_sym.integrate import integrate
from ntrailer_sym.variant import Variant
order, out = sys.argv[1], sys.argv[2]
module = kernels.load(Variant.single(4, 8, 4))
doc = tomllib.loads(open("scenarios/scenario1.toml").read())
if order == "rhs-first":  # load rhs_accurate's library (its own copy of _rhs_accurate) before the loop
    module.rhs_accurate(np.zeros(9), scenario.parse(doc, "s1.toml").params())
rows = {}
for k, delta1 in enumerate((doc["convergence"]["delta1"], 10.0)):  # Scenario 1; delta1 = 10 ends below dt_min
    sc = scenario.parse({**doc, "convergence": {**doc["convergence"], "delta1": delta1}}, "s1.toml")
    options = replace(sc.integration, t_final=30.0, record_every=1, coordinates="accurate")
    tr = integrate(module, sc.initial_state(), sc.params(), target=tuple(sc.target), target_radius=sc.target_radius,
                   options=options)
    rows[f"x{k}"], rows[f"L{k}"], rows[f"ldot{k}"] = tr.x, tr.lyapunov, tr.lyapunov_dot
np.savez(out, **rows)
"""


def _run(order: str, out: Path) -> dict[str, np.ndarray]:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    env.pop("NTRAILER_GENERATED_DIR", None)
    proc = subprocess.run([sys.executable, "-c", _RUN, order, str(out)], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with np.load(out) as data:
        return dict(data)


def test_results_do_not_depend_on_which_kernels_a_process_loaded_first(tmp_path):
    """Three processes: the loop alone (compiling it if the cache is cold), rhs_accurate first,
    the loop alone again (from the cache either way)."""
    runs = [_run(order, tmp_path / f"{k}.npz") for k, order in enumerate(("loop-only", "rhs-first", "loop-only"))]
    assert runs[0]["x0"].shape[0] > 1000  # 30 s recorded at every step
    for other in runs[1:]:
        assert other.keys() == runs[0].keys()
        for name in runs[0]:
            np.testing.assert_array_equal(other[name], runs[0][name], err_msg=name)
