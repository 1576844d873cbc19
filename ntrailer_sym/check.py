"""Derivation check: generated kernels vs SymPy, finite differences, and the L-dot identity.

At random admissible states (every barrier > 0) of random but plausible scenes:
1. the generated gradient against SymPy's own exact derivative of the full L(x),
   lambdified and evaluated independently of the generated code;
2. the generated gradient against central finite differences of the generated L;
3. L-dot = grad L . x' under the generated controllers against -delta1 v^2 - delta2 omega^2,
   measured by ``ldot_deviation`` (tolerance 1e-9).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import kernels, layout, model
from .layout import Shape

LDOT_TOL = 1e-9


def ldot_deviation(ldot, target):  # noqa: ANN001, ANN201 - scalars or arrays
    """|L-dot - target| / max(|target|, 1): the relative error where |target| >= 1 and the
    absolute error below (the target -delta1 v^2 - delta2 omega^2 is 0 at rest, where no
    relative error exists). ``ntrailer check`` and the run summaries both use this measure."""
    return np.abs(ldot - target) / np.maximum(np.abs(target), 1.0)


@dataclass(frozen=True)
class CheckReport:
    shape: Shape
    mdt: str
    states: int
    max_rel_L: float
    max_rel_grad_sympy: float
    max_rel_rhs_sympy: float
    max_rel_grad_fd: float
    max_rel_ldot: float
    seconds: float

    def passed(self, tol_sympy: float = 1e-9, tol_fd: float = 1e-5, tol_ldot: float = LDOT_TOL) -> bool:
        return (self.states >= 1 and self.max_rel_L <= tol_sympy and self.max_rel_grad_sympy <= tol_sympy
                and self.max_rel_rhs_sympy <= tol_sympy and self.max_rel_grad_fd <= tol_fd
                and self.max_rel_ldot <= tol_ldot)


def random_params(shape: Shape, rng: np.random.Generator) -> np.ndarray:
    """A plausible scene: Table 1 robot, obstacles scattered in a 60 x 60 workspace."""
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    lengths = np.array([5.0] + [4.0] * n)
    values = {
        "lengths": lengths, "half_length": (lengths + 0.6) / 2, "half_width": np.full(nb, 1.7),
        "target": rng.uniform(-30, 30, 2),
        "limits": (5.0, 5.0 * np.tan(7 * np.pi / 18) / 5.0, 8 * np.pi / 18),
        "workspace": (60.0 + 5 * n, 60.0 + 5 * n),
        "ellipses": np.column_stack([rng.uniform(-40, 40, q), rng.uniform(-40, 40, q),
                                     rng.uniform(1, 5, q), rng.uniform(1, 5, q)]),
        "lines": rng.uniform(-40, 40, (m, 4)),
        "delta": rng.uniform(1, 20, 2),
    }
    p = np.zeros(layout.param_size(shape))
    for f in layout.param_fields(shape):
        vals = values.get(f.name)
        p[f.offset: f.offset + f.size] = (rng.uniform(0.005, 0.2, f.size) if vals is None
                                          else np.ravel(np.asarray(vals, dtype=float)))
    return p


def random_admissible_state(module, p: np.ndarray, shape: Shape, rng: np.random.Generator,
                            tries: int = 10_000) -> np.ndarray:
    lim = layout.field(shape, "limits")
    v_max, w_max, th_max = p[lim.offset: lim.offset + 3]
    for _ in range(tries):
        heading = rng.uniform(-np.pi, np.pi)
        bends = rng.uniform(-0.8, 0.8, shape.n) * th_max
        thetas = heading + np.concatenate([[0.0], np.cumsum(bends)])
        x = np.concatenate([rng.uniform(-35, 35, 2), thetas,
                            [rng.uniform(-0.9, 0.9) * v_max, rng.uniform(-0.9, 0.9) * w_max]])
        if module.evaluate(x, p)[4] > 1e-3:
            return x
    raise RuntimeError("no admissible state found")


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    a, b = np.atleast_1d(a), np.atleast_1d(b)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def run_check(n: int, q: int, m: int, mdt: str = "exact", *, states: int = 20, seed: int = 0,
              directory: Path | None = None, progress: Callable[[str], None] | None = None) -> CheckReport:
    """``progress``: called with a short line before each stage that can take a while (the CLI
    prints them), so a long wait says what it is doing."""
    say = progress or (lambda _line: None)
    if isinstance(states, bool) or not isinstance(states, int) or states < 1:
        raise ValueError(f"states must be an integer >= 1 (a check of no states checks nothing), got {states!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    start = time.perf_counter()
    shape = Shape(n, q, m)
    module = kernels.load(n, q, m, mdt, directory=directory)
    say(f"building SymPy's L(x) and its exact derivative for n={n} q={q} m={m} ...")
    system = model.build_system(n, q, m, mdt)
    say("lambdifying SymPy's L, gradient and closed loop, independent of the generated code "
        "(the slow part: tens of seconds at n=2 on a 2-core machine, longer as n grows) ...")
    sym_lg = model.lambdify_system(system, [system.lyapunov, *system.gradient])
    sym_rhs = model.lambdify_system(system, list(model.closed_loop_rhs(system)))
    say(f"comparing at {states} random admissible states (the first call compiles the kernels if not cached) ...")
    rng = np.random.default_rng(seed)
    worst = dict(L=0.0, grad=0.0, rhs=0.0, fd=0.0, ldot=0.0)
    dl = layout.field(shape, "delta")
    for _ in range(states):
        p = random_params(shape, rng)
        x = random_admissible_state(module, p, shape, rng)
        L = module.lyapunov(x, p)
        grad = module.gradient(x, p)
        out = sym_lg(x, p)
        worst["L"] = max(worst["L"], _rel(L, out[0]))
        worst["grad"] = max(worst["grad"], _rel(grad, np.array(out[1:], dtype=float)))
        worst["rhs"] = max(worst["rhs"], _rel(module.rhs(x, p), np.array(sym_rhs(x, p), dtype=float)))
        fd = np.empty_like(grad)
        for k in range(len(x)):
            h = 1e-6 * max(1.0, abs(x[k]))
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            fd[k] = (module.lyapunov(xp, p) - module.lyapunov(xm, p)) / (2 * h)
        worst["fd"] = max(worst["fd"], _rel(fd, grad))
        ldot = module.evaluate(x, p)[1]
        d1, d2 = p[dl.offset], p[dl.offset + 1]
        target = -d1 * x[-2] ** 2 - d2 * x[-1] ** 2
        worst["ldot"] = max(worst["ldot"], float(ldot_deviation(ldot, target)))
    return CheckReport(shape, mdt, states, worst["L"], worst["grad"], worst["rhs"], worst["fd"],
                       worst["ldot"], time.perf_counter() - start)
