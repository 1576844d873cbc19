"""Derivation check with moving obstacles (``ntrailer check --moving``).

At random admissible states x and times t of random scenes whose obstacles move (constant
velocity or random timed waypoints), compare the generated moving module with:

1. SymPy's L(x, t) (``moving_model``), lambdified, independent of the generated code: L,
   grad_x L, dL/dt and the closed loop x' (compensated controllers). The obstacles' poses and
   velocities at t, which the SymPy model takes as c + u t, come from ``displacement``
   and ``velocity`` (numpy.interp), not from the kernels' knot scan;
2. central finite differences of the generated L in x and in t;
3. L-dot against its derived expression
   -delta1 v^2 - delta2 omega^2 + dL/dt - kappa max(dL/dt, 0) (v^2 + omega^2)/(v^2 + omega^2 + eps^2),
   evaluated with SymPy's dL/dt, and against grad L . x' + dL/dt from SymPy's quantities;
4. the kernels' obstacle displacement and velocity against the loader's numpy evaluation (``scenario.motion``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import sympy as sp

from . import check, kernels, layout, model, moving_model
from .layout import Shape
from .scenario import Motion, MotionControl, displacement, motion_vector, velocity
from .variant import Variant


@dataclass(frozen=True)
class MovingCheckReport:
    shape: Shape
    mdt: str
    states: int
    max_rel_L: float
    max_rel_grad_sympy: float
    max_rel_Lt_sympy: float
    max_rel_rhs_sympy: float
    max_rel_grad_fd: float
    max_rel_Lt_fd: float
    max_rel_ldot: float
    max_rel_ldot_sympy: float
    max_abs_motion: float
    seconds: float

    def passed(self, tol: float = 1e-9, tol_fd: float = 1e-5) -> bool:
        exact = (self.max_rel_L, self.max_rel_grad_sympy, self.max_rel_Lt_sympy, self.max_rel_rhs_sympy,
                 self.max_rel_ldot, self.max_rel_ldot_sympy, self.max_abs_motion)
        return all(v <= tol for v in exact) and self.max_rel_grad_fd <= tol_fd and self.max_rel_Lt_fd <= tol_fd


def random_motion(rng: np.random.Generator, reference: tuple[float, float]) -> Motion | None:
    kind = rng.integers(3)
    if kind == 0:
        return None
    if kind == 1:
        return Motion.constant_velocity(*rng.uniform(-3, 3, 2))
    times = np.cumsum(rng.uniform(1.0, 6.0, rng.integers(1, 5)))
    points = [(float(t), reference[0] + float(dx), reference[1] + float(dy))
              for t, (dx, dy) in zip(times, rng.uniform(-10, 10, (len(times), 2)))]
    return Motion.through(reference, points)


def _away_from_knots(motions, rng: np.random.Generator, gap: float = 1e-3) -> float:
    knots = np.concatenate([np.asarray(mo.times) for mo in motions if mo is not None] or [np.zeros(1)])
    for _ in range(1000):
        t = float(rng.uniform(0.0, 30.0))
        if np.min(np.abs(knots - t)) > gap:
            return t
    raise RuntimeError("no time away from the knots")


def _rel(a, b) -> float:  # noqa: ANN001
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def run_check(n: int, q: int, m: int, mdt: str = "exact", *, states: int = 20, seed: int = 0,
              directory: Path | None = None) -> MovingCheckReport:
    start = time.perf_counter()
    shape = Shape(n, q, m)
    module = kernels.load(Variant.single(n, q, m, mdt, timed=True), directory=directory)
    system = moving_model.build_moving_system(n, q, m, mdt)
    sym_all = system.lambdify([system.lyapunov, *system.gradient, system.time_derivative])
    # the closed loop as SymPy's formula in placeholders for grad L and dL/dt, evaluated with
    # SymPy's own values of those (lambdifying the composed expression takes minutes)
    g_syms = sp.symbols(f"g0:{shape.state_size}", real=True)
    lt_sym = sp.Symbol("Lt_value", real=True)
    rhs_formula = sp.lambdify((*system.arguments(), g_syms, lt_sym), list(system.closed_loop_rhs(g_syms, lt_sym)),
                              modules=[model.NUMPY_FUNCTIONS, "numpy"])
    rng = np.random.default_rng(seed)
    worst = dict(L=0.0, grad=0.0, Lt=0.0, rhs=0.0, fd=0.0, fdt=0.0, ldot=0.0, ldot_sym=0.0, motion=0.0)
    dl = layout.field(shape, "delta")
    fe, fl = layout.field(shape, "ellipses"), layout.field(shape, "lines")
    for _ in range(states):
        p = check.random_params(shape, rng)
        refs = [tuple(p[fe.offset + 4 * l: fe.offset + 4 * l + 2]) for l in range(q)]
        refs += [tuple(p[fl.offset + 4 * k: fl.offset + 4 * k + 2]) for k in range(m)]
        motions = tuple(random_motion(rng, ref) for ref in refs)
        control = MotionControl(kappa=float(rng.choice([0.0, 1.0, rng.uniform(0, 1)])),
                                       eps=float(rng.uniform(0.05, 2.0)))
        mo = motion_vector(motions, control)
        t = _away_from_knots(motions, rng)
        # the obstacles at t, by numpy: position c + u t of the current piece, velocity u
        disp = np.array([displacement(mo_, t) for mo_ in motions]).reshape(-1, 2)
        vel = np.array([velocity(mo_, t) for mo_ in motions]).reshape(-1, 2)
        worst["motion"] = max(worst["motion"], float(np.max(np.abs(module.motion(t, mo) - np.hstack([disp, vel])),
                                                              initial=0.0)))
        p_sym = p.copy()
        for l in range(q):
            p_sym[fe.offset + 4 * l: fe.offset + 4 * l + 2] += disp[l] - vel[l] * t
        for k in range(m):
            shift = disp[q + k] - vel[q + k] * t
            p_sym[fl.offset + 4 * k: fl.offset + 4 * k + 2] += shift
            p_sym[fl.offset + 4 * k + 2: fl.offset + 4 * k + 4] += shift
        args = (p_sym, vel.ravel(), control.kappa, control.eps)
        static_like = _StaticAt(module, t, mo)
        x = check.random_admissible_state(static_like, p, shape, rng)
        L, grad, Lt = module.lyapunov(x, t, p, mo), module.gradient(x, t, p, mo), module.lyapunov_t(x, t, p, mo)
        out = np.array(sym_all(x, t, *args), dtype=float)
        worst["L"] = max(worst["L"], _rel(L, out[0]))
        worst["grad"] = max(worst["grad"], _rel(grad, out[1:-1]))
        worst["Lt"] = max(worst["Lt"], abs(Lt - out[-1]) / max(abs(out[-1]), 1.0))
        rhs_sym = np.array(rhs_formula(x, t, *args, out[1:-1], out[-1]), dtype=float)
        worst["rhs"] = max(worst["rhs"], _rel(module.rhs(x, t, p, mo), rhs_sym))
        fd = np.empty_like(grad)
        for k in range(len(x)):
            h = 1e-6 * max(1.0, abs(x[k]))
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            fd[k] = (module.lyapunov(xp, t, p, mo) - module.lyapunov(xm, t, p, mo)) / (2 * h)
        worst["fd"] = max(worst["fd"], _rel(fd, grad))
        h = 1e-6 * max(1.0, t)
        fdt = (module.lyapunov(x, t + h, p, mo) - module.lyapunov(x, t - h, p, mo)) / (2 * h)
        worst["fdt"] = max(worst["fdt"], abs(fdt - Lt) / max(abs(Lt), abs(L) * 1e-6, 1.0))
        ldot = module.evaluate(x, t, p, mo)[1]
        d1, d2 = p[dl.offset], p[dl.offset + 1]
        v, w, Lt_sym = x[-2], x[-1], out[-1]
        derived = (-d1 * v**2 - d2 * w**2 + Lt_sym
                   - control.kappa * max(Lt_sym, 0.0) * (v**2 + w**2) / (v**2 + w**2 + control.eps**2))
        scale = max(abs(derived), abs(Lt_sym), 1.0)
        worst["ldot"] = max(worst["ldot"], abs(ldot - derived) / scale)
        worst["ldot_sym"] = max(worst["ldot_sym"], abs(ldot - (out[1:-1] @ rhs_sym + Lt_sym)) / scale)
    return MovingCheckReport(shape, mdt, states, worst["L"], worst["grad"], worst["Lt"], worst["rhs"], worst["fd"],
                             worst["fdt"], worst["ldot"], worst["ldot_sym"], worst["motion"],
                             time.perf_counter() - start)


class _StaticAt:
    """Adapter giving ``check.random_admissible_state`` a static ``evaluate(x, p)`` at fixed t."""

    def __init__(self, module, t: float, mo: np.ndarray) -> None:  # noqa: ANN001
        self.module, self.t, self.mo = module, t, mo

    def evaluate(self, x: np.ndarray, p: np.ndarray):  # noqa: ANN201
        return self.module.evaluate(x, self.t, p, self.mo)
