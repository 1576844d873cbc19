"""Symbolic model with moving obstacles: L(x, t), dL/dt, the controllers and L-dot (SymPy).

Each obstacle translates; over one linear piece of its motion its reference point is
c + u t (constant velocity u). Substituting that into the static L(x) of ``model.build_system``
gives L(x, t), with the ellipse centres and segment endpoints of the parameter vector read as
the positions c at t = 0 of the current piece and u as extra velocity symbols. Then

    L-dot = grad_x L . x' + dL/dt,

and with the paper's controllers (18) grad_x L . x' = -delta1 v^2 - delta2 omega^2, so
L-dot = -delta1 v^2 - delta2 omega^2 + dL/dt. dL/dt depends on x and t but not on the
controls, so sigma1, sigma2 can only offset it through L_v sigma1 + L_omega sigma2, with
L_v = v D1, L_omega = omega D2, D_i = 1 + alpha_i F / S_i^2. The compensation used here
(docs/moving_obstacles.md) adds

    -kappa max(dL/dt, 0) v / (D1 (v^2 + omega^2 + eps^2))    to sigma1,
    -kappa max(dL/dt, 0) omega / (D2 (v^2 + omega^2 + eps^2))  to sigma2,

which gives L-dot = -delta1 v^2 - delta2 omega^2 + dL/dt - kappa max(dL/dt, 0) (v^2 + omega^2)
/ (v^2 + omega^2 + eps^2). This module is used for the independent check (``moving_check``);
the generator derives the same quantities per barrier (``moving_codegen``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from . import model
from .layout import Shape


def compensation(Lt: sp.Expr, v: sp.Expr, w: sp.Expr, D1: sp.Expr, D2: sp.Expr, kappa: sp.Expr, eps: sp.Expr,
                 positive_part: Callable[[sp.Expr], sp.Expr]) -> tuple[sp.Expr, sp.Expr]:
    """The terms added to sigma1 and sigma2 (see the module doc)."""
    den = v**2 + w**2 + eps**2
    return -kappa * positive_part(Lt) * v / (D1 * den), -kappa * positive_part(Lt) * w / (D2 * den)


def derived_ldot(Lt: sp.Expr, v: sp.Expr, w: sp.Expr, delta1: sp.Expr, delta2: sp.Expr, kappa: sp.Expr,
                 eps: sp.Expr, positive_part: Callable[[sp.Expr], sp.Expr]) -> sp.Expr:
    """L-dot under the compensated controllers, as derived in the module doc."""
    speed2 = v**2 + w**2
    return -delta1 * v**2 - delta2 * w**2 + Lt - kappa * positive_part(Lt) * speed2 / (speed2 + eps**2)


@dataclass(frozen=True)
class MovingSystem:
    """L(x, t) with the symbols it is written in (``params`` as in the static system)."""

    static: model.SymbolicSystem
    time: sp.Symbol
    velocities: tuple[sp.Symbol, ...]  # u_x, u_y per obstacle (ellipses then segments)
    kappa: sp.Symbol
    eps: sp.Symbol
    lyapunov: sp.Expr

    @property
    def shape(self) -> Shape:
        return self.static.shape

    @property
    def state(self) -> tuple[sp.Symbol, ...]:
        return self.static.state

    @cached_property
    def gradient(self) -> tuple[sp.Expr, ...]:
        return tuple(sp.diff(self.lyapunov, s) for s in self.state)

    @cached_property
    def time_derivative(self) -> sp.Expr:
        """dL/dt at fixed x: SymPy's chain rule through every clamp (no envelope shortcut)."""
        return sp.diff(self.lyapunov, self.time)

    def controls(self, grad: tuple[sp.Expr, ...] | None = None,
                 Lt: sp.Expr | None = None) -> tuple[sp.Expr, sp.Expr]:
        """Paper's controllers (18) from grad_x L(x, t), plus the dL/dt compensation.

        ``grad`` and ``Lt`` default to the exact derivatives; pass symbols to get the
        controllers as a small formula in them (the check evaluates it with SymPy's values).
        """
        grad = self.gradient if grad is None else grad
        Lt = self.time_derivative if Lt is None else Lt
        sigma1, sigma2 = model._controls(self.static, grad)
        p = {s.name: s for s in self.static.params}
        v, w = self.state[-2], self.state[-1]
        F = model._auxiliary(self.state, p)
        D1 = 1 + p["alpha_0"] * F / (model.HALF * (p["limits_0"] ** 2 - v**2)) ** 2
        D2 = 1 + p["alpha_1"] * F / (model.HALF * (p["limits_1"] ** 2 - w**2)) ** 2
        c1, c2 = compensation(Lt, v, w, D1, D2, self.kappa, self.eps,
                              lambda e: sp.Max(e, 0))
        return sigma1 + c1, sigma2 + c2

    def closed_loop_rhs(self, grad: tuple[sp.Expr, ...] | None = None,
                        Lt: sp.Expr | None = None) -> tuple[sp.Expr, ...]:
        sigma1, sigma2 = self.controls(grad, Lt)
        v, w = self.state[-2], self.state[-1]
        a_field, b_field = self.static.rhs_fields
        return tuple(v * a + w * b for a, b in zip(a_field, b_field)) + (sigma1, sigma2)

    def arguments(self) -> tuple:
        return (self.state, self.time, self.static.params, self.velocities, self.kappa, self.eps)

    def lambdify(self, exprs) -> Callable:  # noqa: ANN001
        """f(x, t, p, u, kappa, eps) with NumPy; u holds (u_x, u_y) per obstacle."""
        return sp.lambdify(self.arguments(), exprs, modules=[model.NUMPY_FUNCTIONS, "numpy"], cse=True)


def build_moving_system(n: int, q: int, m: int, mdt: str = "exact") -> MovingSystem:
    """L(x, t): the static L with every obstacle at c + u t."""
    static = model.build_system(n, q, m, mdt)
    p = {s.name: s for s in static.params}
    t = sp.Symbol("t", real=True)
    u = []
    subs: dict[sp.Symbol, sp.Expr] = {}
    for l in range(q):
        ux, uy = sp.symbols(f"u_ellipse{l}_x u_ellipse{l}_y", real=True)
        u += [ux, uy]
        subs[p[f"ellipses_{4 * l}"]] = p[f"ellipses_{4 * l}"] + ux * t
        subs[p[f"ellipses_{4 * l + 1}"]] = p[f"ellipses_{4 * l + 1}"] + uy * t
    for k in range(m):
        ux, uy = sp.symbols(f"u_line{k}_x u_line{k}_y", real=True)
        u += [ux, uy]
        for c, vel in ((0, ux), (1, uy), (2, ux), (3, uy)):
            subs[p[f"lines_{4 * k + c}"]] = p[f"lines_{4 * k + c}"] + vel * t
    L = static.lyapunov.xreplace(subs)
    kappa, eps = sp.symbols("kappa eps", positive=True)
    return MovingSystem(static, t, tuple(u), kappa, eps, L)
