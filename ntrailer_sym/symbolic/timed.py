"""L(x, t) of one train with its obstacles at c + u t, dL/dt, and the compensated controllers.

Each obstacle translates; over one linear piece of its motion its reference point is c + u t
(constant velocity u). Substituting that into the static L(x) of ``system.build_system`` gives
L(x, t), with the ellipse centres and segment endpoints of the parameter vector read as the
positions c at t = 0 of the current piece and u as extra velocity symbols. Then

    L-dot = grad_x L . x' + dL/dt,

and with the paper's controllers (18) grad_x L . x' = -delta1 v^2 - delta2 omega^2. dL/dt does
not depend on the controls, so sigma1, sigma2 can only offset it through L_v sigma1 + L_omega
sigma2, with L_v = v D1, L_omega = omega D2, D_i = 1 + alpha_i F / S_i^2. The compensation
(docs/moving_obstacles.md) adds

    -kappa max(dL/dt, 0) v / (D1 (v^2 + omega^2 + eps^2))    to sigma1,
    -kappa max(dL/dt, 0) omega / (D2 (v^2 + omega^2 + eps^2))  to sigma2,

so L-dot = -delta1 v^2 - delta2 omega^2 + dL/dt - kappa max(dL/dt, 0) (v^2 + omega^2)
/ (v^2 + omega^2 + eps^2) (``derived_ldot``). A static scene is the case u = 0 (``moving=False``:
no velocity symbols, dL/dt = 0, the paper's controllers), so one class serves every train.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import sympy as sp

from ..layout import Shape
from .numeric import lambdify as lambdify_exprs
from .system import SymbolicSystem, auxiliary, build_system, controls
from .terms import HALF


class positive_part(sp.Function):
    """max(a, 0), printed as the generated helper ``_pos``."""

    nargs = 1


def compensation(Lt: sp.Expr, v: sp.Expr, w: sp.Expr, D1: sp.Expr, D2: sp.Expr, kappa: sp.Expr, eps: sp.Expr,
                 pos: Callable[[sp.Expr], sp.Expr] = positive_part) -> tuple[sp.Expr, sp.Expr]:
    """The terms added to sigma1 and sigma2 (see the module doc)."""
    den = v**2 + w**2 + eps**2
    return -kappa * pos(Lt) * v / (D1 * den), -kappa * pos(Lt) * w / (D2 * den)


def derived_ldot(Lt, v, w, delta1, delta2, kappa, eps, pos: Callable = positive_part):  # noqa: ANN001, ANN201
    """L-dot of one train under the compensated controllers, as derived in the module doc (several
    trains: the sum over trains of this, each with its own dL_a/dt; docs/trains.md)."""
    speed2 = v**2 + w**2
    return -delta1 * v**2 - delta2 * w**2 + Lt - kappa * pos(Lt) * speed2 / (speed2 + eps**2)


@dataclass(frozen=True)
class TimedSystem:
    """L(x, t) of one train with the symbols it is written in (``params`` as in the static system)."""

    static: SymbolicSystem
    time: sp.Symbol
    velocities: tuple[sp.Symbol, ...]  # u_x, u_y per obstacle (ellipses then segments); () if static
    kappa: sp.Symbol
    eps: sp.Symbol
    lyapunov: sp.Expr

    @property
    def shape(self) -> Shape:
        return self.static.shape

    @property
    def state(self) -> tuple[sp.Symbol, ...]:
        return self.static.state

    @property
    def moving(self) -> bool:
        return bool(self.velocities)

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

        ``grad`` and ``Lt`` default to the exact derivatives; pass symbols to get the controllers as
        a small formula in them (the checks evaluate it with independent values; with several
        trains ``grad`` is this train's part of the joint gradient and ``Lt`` its own dL_a/dt).
        """
        grad = self.gradient if grad is None else grad
        Lt = self.time_derivative if Lt is None else Lt
        sigma1, sigma2 = controls(self.static, grad)
        p = {s.name: s for s in self.static.params}
        v, w = self.state[-2], self.state[-1]
        F = auxiliary(self.state, p)
        D1 = 1 + p["alpha_0"] * F / (HALF * (p["limits_0"] ** 2 - v**2)) ** 2
        D2 = 1 + p["alpha_1"] * F / (HALF * (p["limits_1"] ** 2 - w**2)) ** 2
        c1, c2 = compensation(Lt, v, w, D1, D2, self.kappa, self.eps)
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
        """f(x, t, p, u, kappa, eps) with NumPy; u holds (u_x, u_y) per obstacle (empty if static)."""
        return lambdify_exprs(self.arguments(), exprs)


def build_timed_system(n: int, q: int, m: int, mdt: str = "exact", *, moving: bool = True) -> TimedSystem:
    """L(x, t): the static L with every obstacle at c + u t (``moving=False``: the static L itself)."""
    static = build_system(n, q, m, mdt)
    p = {s.name: s for s in static.params}
    t = sp.Symbol("t", real=True)
    kappa, eps = sp.symbols("kappa eps", positive=True)
    if not moving:
        return TimedSystem(static, t, (), kappa, eps, static.lyapunov)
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
    return TimedSystem(static, t, tuple(u), kappa, eps, static.lyapunov.xreplace(subs))
