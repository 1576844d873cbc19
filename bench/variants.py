"""Experimental variants of the generated module, to measure what costs speed in it.

Each variant is the generator's own output with one change, written to a folder of the
benchmark's and imported under its own name; the project's files are not touched:

* ``frozen``: every clamp is differentiated as a constant (its derivative is 0 instead
  of ``inside(...)`` times the derivative of its argument).  For the exact-mode ellipse
  parameter and the nested segment clamps this is exact (envelope / Danskin theorem,
  errata "Differentiation"), and it removes the derivative of every clamp argument from
  the kernels.  Made by subclassing ``symbolic.terms.clamp`` in the generating child process.
* ``fastmath``: numba ``fastmath={'contract', 'arcp', 'reassoc', 'nsz', 'afn'}`` on every
  function (no ``nnan``/``ninf``, so the NaN guards survive) instead of the generator's
  flags.
* ``inline``: ``inline='always'`` on the body-obstacle kernels (numba inlines them into
  ``_evaluate`` at the IR level instead of leaving it to LLVM).

A variant whose source is identical to the generated module is reported as such, not timed.

A variant is timed only if its closed loop agrees with the generated one to 1e-9.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import time
from pathlib import Path

import common
import numpy as np

FASTMATH = "fastmath={'contract', 'arcp', 'reassoc', 'nsz', 'afn'}"

_GEN = r"""
import sys
from pathlib import Path
import sympy as sp
from ntrailer_sym import codegen
from ntrailer_sym.symbolic import terms
from ntrailer_sym.variant import Variant
kind, n, q, m, out = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4]), Path(sys.argv[5])
if "frozen" in kind:
    base = terms.clamp
    class clamp(base):  # same name, so the printer still writes _clamp(...)
        def fdiff(self, argindex=1):
            return sp.S.Zero
    terms.clamp = clamp
src = codegen.generate(Variant.single(n, q, m)).source
out.write_text(src)
print("{}")
"""


def _apply_fastmath(src: str) -> str:
    def fix(match: re.Match) -> str:
        inner = re.sub(r",\s*fastmath=\{[^}]*\}", "", match.group(1))
        return f"@njit({inner}, {FASTMATH})"
    return re.sub(r"@njit\((.*)\)", fix, src)


def _apply_inline(src: str) -> str:
    kernels = re.findall(r"^#   (_\w+): \d+$", src, flags=re.M)  # the header's op-count lines
    for name in kernels:
        src = re.sub(r"@njit\((.*)\)\n(def " + re.escape(name) + r"\()",
                     lambda mt: (f"@njit({mt.group(1)}, inline='always')\n{mt.group(2)}"
                                 if "inline=" not in mt.group(1) else mt.group(0)), src)
    return src


def make(kind: str, n: int, q: int, m: int, directory: Path) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"variant_{kind.replace('+', '_')}_n{n}_q{q}_m{m}.py"
    common.run_python(_GEN, args=[kind, str(n), str(q), str(m), str(path)], timeout=600)
    if "fastmath" in kind:
        path.write_text(_apply_fastmath(path.read_text()))
    if "inline" in kind:
        path.write_text(_apply_inline(path.read_text()))
    return path


def _body(src: str) -> str:
    return "\n".join(line for line in src.splitlines() if not line.startswith("#"))


def load(path: Path):  # noqa: ANN201
    name = f"ntrailer_bench_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def compare(case: common.Case, kinds: tuple[str, ...], *, repeats: int, steps: int, directory: Path) -> dict:
    """Per-step time of plain fixed-step RK4 for the generated module and each variant, interleaved."""
    base = common.load_kernels(case.n, case.q, case.m)
    mods = {"generated": base}
    info: dict[str, dict] = {"generated": {}}
    ref = np.array([base.rhs(x, case.params) for x in case.states])
    for kind in kinds:
        try:
            path = make(kind, case.n, case.q, case.m, directory)
            if _body(path.read_text()) == _body(Path(base.__file__).read_text()):
                info[kind] = {"identical": True,
                              "skipped": "identical to the generated module (the generator already does this)"}
                continue
            mod = load(path)
            t0 = time.perf_counter()
            got = np.array([mod.rhs(x, case.params) for x in case.states])
            compile_s = time.perf_counter() - t0
            err = common.rel_error(got, ref)
            ops = re.search(r"one evaluation[^:\n]*: (\d+)", path.read_text())
            info[kind] = {"rel_error": err, "compile_rhs_s": compile_s, "ops_eval": int(ops.group(1)) if ops else None}
            if err <= common.RTOL:
                mods[kind] = mod
            else:
                info[kind]["skipped"] = f"closed loop differs from the generated one by {err:.1e}"
        except Exception as exc:  # noqa: BLE001 - an experiment must not sink the benchmark
            info[kind] = {"skipped": f"{type(exc).__name__}: {str(exc)[:300]}"}
    ops = re.search(r"one evaluation[^:\n]*: (\d+)", Path(base.__file__).read_text())
    info["generated"]["ops_eval"] = int(ops.group(1)) if ops else None
    runners = {k: common.fixed_rk4(m) for k, m in mods.items()}
    for r in runners.values():
        r(case.start, case.params, common_dt(), 2)
    times: dict[str, list[float]] = {k: [] for k in runners}
    cpu: dict[str, list[float]] = {k: [] for k in runners}
    for _ in range(repeats):
        for k, r in runners.items():
            c0 = time.process_time()
            t0 = time.perf_counter()
            r(case.start, case.params, common_dt(), steps)
            times[k].append((time.perf_counter() - t0) / steps)
            cpu[k].append((time.process_time() - c0) / steps)
    for k in runners:
        info[k]["per_step"] = common.median(times[k])
        info[k]["min"] = min(times[k])
        info[k]["cpu"] = common.median(cpu[k])
    return {"label": case.label, "steps": steps, "repeats": repeats, "variants": info, "load": common.loadavg()}


def common_dt() -> float:
    return 0.001
