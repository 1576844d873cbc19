"""L(x) of one train (eq 15 with the errata) as one SymPy expression, its controllers (18) and the
accurate state coordinates; for inspection and the independent checks (the generator works per term).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import sympy as sp

from ..layout import Shape, param_fields, state_names
from .kinematics import body_poses, drift_fields
from .terms import HALF, MDT_MODES, body_symbols, corner_signs, ellipse_side_barrier, line_side_barrier, wall_barriers


@dataclass(frozen=True)
class SymbolicSystem:
    """L(x) for one shape, with the state and parameter symbols it is written in.

    ``params`` lists one symbol per entry of the flat runtime parameter vector, in the
    order of ``layout.param_fields``, so a numeric parameter vector maps onto it directly.
    """

    shape: Shape
    mdt: str
    state: tuple[sp.Symbol, ...]
    params: tuple[sp.Symbol, ...]
    lyapunov: sp.Expr
    barriers: tuple[sp.Expr, ...]
    rhs_fields: tuple[tuple[sp.Expr, ...], tuple[sp.Expr, ...]] = field(repr=False)

    @cached_property
    def gradient(self) -> tuple[sp.Expr, ...]:
        """Exact partial derivatives dL/dx_k (clamps contribute 0 where active)."""
        return tuple(sp.diff(self.lyapunov, s) for s in self.state)

    def controls(self, grad: tuple[sp.Expr, ...] | None = None) -> tuple[sp.Expr, sp.Expr]:
        """sigma1, sigma2 of eq (18), corrected denominators; ``grad`` defaults to the exact one."""
        return controls(self, self.gradient if grad is None else grad)


def param_symbols(shape: Shape) -> tuple[tuple[sp.Symbol, ...], dict[str, list]]:
    flat: list[sp.Symbol] = []
    by_name: dict[str, list] = {}
    for f in param_fields(shape):
        syms = [sp.Symbol(f"{f.name}_{k}", real=True) for k in range(f.size)]
        flat.extend(syms)
        by_name[f.name] = syms
    return tuple(flat), by_name


def controls(system: SymbolicSystem, grad) -> tuple[sp.Expr, sp.Expr]:  # noqa: ANN001
    n = system.shape.n
    p = dict(zip([s.name for s in system.params], system.params))
    v, w = system.state[-2], system.state[-1]
    a_field, b_field = system.rhs_fields
    f1 = sum(g * a for g, a in zip(grad[: n + 3], a_field))
    f2 = sum(g * b for g, b in zip(grad[: n + 3], b_field))
    F = auxiliary(system.state, p)
    S1 = HALF * (p["limits_0"] ** 2 - v**2)
    S2 = HALF * (p["limits_1"] ** 2 - w**2)
    sigma1 = -(p["delta_0"] * v + f1) / (1 + p["alpha_0"] * F / S1**2)
    sigma2 = -(p["delta_1"] * w + f2) / (1 + p["alpha_1"] * F / S2**2)
    return sigma1, sigma2


def auxiliary(state, p) -> sp.Expr:  # noqa: ANN001
    return HALF * ((state[0] - p["target_0"]) ** 2 + (state[1] - p["target_1"]) ** 2)


def build_system(n: int, q: int, m: int, mdt: str = "exact") -> SymbolicSystem:
    """L(x) of eq (15) for n trailers, q ellipses and m segments, as one SymPy expression."""
    shape = Shape(n, q, m)
    if mdt not in MDT_MODES:
        raise ValueError(f"mdt must be one of {MDT_MODES}, got {mdt!r}")
    state = tuple(sp.Symbol(name, real=True) for name in state_names(n))
    params, P = param_symbols(shape)
    x0, y0 = state[0], state[1]
    thetas = list(state[2: n + 3])
    v, w = state[-2], state[-1]
    nb = n + 1

    V = HALF * ((x0 - P["target"][0]) ** 2 + (y0 - P["target"][1]) ** 2 + v**2 + w**2)
    F = HALF * ((x0 - P["target"][0]) ** 2 + (y0 - P["target"][1]) ** 2)
    v_max, w_max, th_max = P["limits"]
    eta1, eta2 = P["workspace"]

    barriers: list[sp.Expr] = [HALF * (v_max**2 - v**2), HALF * (w_max**2 - w**2)]
    weights: list[sp.Expr] = [P["alpha"][0], P["alpha"][1]]
    for i in range(1, n + 1):
        barriers.append(HALF * (th_max**2 - (thetas[i] - thetas[i - 1]) ** 2))
        weights.append(P["alpha"][i + 1])

    local = body_symbols()
    poses = body_poses(n, x0, y0, thetas, P["lengths"])
    for i, (xi_, yi_, thi) in enumerate(poses):
        subs = {local.X: xi_, local.Y: yi_, local.TH: thi,
                local.A: P["half_length"][i], local.B: P["half_width"][i]}
        for l in range(q):
            o1, o2, a, b = P["ellipses"][4 * l: 4 * l + 4]
            for kind, wname in (("short", "xi"), ("long", "xi_star")):
                expr = ellipse_side_barrier(local, kind, mdt, o1, o2, a, b)
                for j in (1, 2):
                    barriers.append(expr.subs({**subs, local.sgn: (-1) ** j}))
                    weights.append(P[wname][(i * 2 + j - 1) * q + l])
        for k in range(m):
            a1, b1, a2, b2 = P["lines"][4 * k: 4 * k + 4]
            for kind, wname in (("short", "varsigma"), ("long", "varsigma_star")):
                expr = line_side_barrier(local, kind, a1, b1, a2, b2)
                for j in (1, 2):
                    barriers.append(expr.subs({**subs, local.sgn: (-1) ** j}))
                    weights.append(P[wname][(i * 2 + j - 1) * m + k])
        for j in range(1, 5):
            lat, lon = corner_signs(j)
            U, Ustar = wall_barriers(local, lat, lon, eta1, eta2)
            barriers.append(U.subs(subs))
            weights.append(P["chi"][i * 4 + j - 1])
            barriers.append(Ustar.subs(subs))
            weights.append(P["chi_star"][i * 4 + j - 1])
    assert len(barriers) == 2 + n + nb * (4 * q + 4 * m + 8)

    L = V + F * sp.Add(*[wgt / bar for wgt, bar in zip(weights, barriers)])
    fields = drift_fields(n, thetas, P["lengths"])
    return SymbolicSystem(shape, mdt, state, params, L, tuple(barriers),
                          rhs_fields=(tuple(fields[0]), tuple(fields[1])))


def closed_loop_rhs(system: SymbolicSystem) -> tuple[sp.Expr, ...]:
    """x' of eq (1) with sigma1, sigma2 of eq (18) (uses the exact symbolic gradient)."""
    sigma1, sigma2 = system.controls()
    v, w = system.state[-2], system.state[-1]
    a_field, b_field = system.rhs_fields
    return tuple(v * a + w * b for a, b in zip(a_field, b_field)) + (sigma1, sigma2)


def tanh_speed(u: sp.Expr, bound: sp.Expr) -> tuple[sp.Expr, sp.Expr, sp.Expr]:
    """v = bound tanh(u), its barrier (bound^2 - v^2)/2 and dv/du, written without cancellation.

    (bound^2 - v^2)/2 = bound^2 / (2 cosh^2 u) and dv/du = bound / cosh^2 u. As |v| -> bound the
    difference form loses every digit (v cannot get closer to bound than one ulp, so the barrier
    cannot fall below ~1e-15 bound^2 without rounding to 0), while these keep full relative
    precision for |u| up to ~350.
    """
    sech2 = 1 / sp.cosh(u) ** 2
    return bound * sp.tanh(u), HALF * bound**2 * sech2, bound * sech2


@dataclass(frozen=True)
class AccurateSystem:
    """L and the closed loop in the state z = (ex, ey, theta0..thetan, u, r).

    x0 = tau1 + ex, y0 = tau2 + ey (the tractor's offset from the target, so F = (ex^2 + ey^2)/2),
    v = v_max tanh(u), omega = omega_max tanh(r) (every z is admissible for S1, S2, written as in
    ``tanh_speed``). The kinematics and controllers are those of the original system; the last two
    equations become u' = sigma1 / (dv/du), r' = sigma2 / (d omega/dr), so d/dt L(z(t)) =
    grad_x L . x' = -delta1 v^2 - delta2 omega^2.
    """

    system: SymbolicSystem
    state: tuple[sp.Symbol, ...]
    lyapunov: sp.Expr
    rhs: tuple[sp.Expr, ...]
    original: tuple[sp.Expr, ...]  # x as functions of z

    @cached_property
    def gradient(self) -> tuple[sp.Expr, ...]:
        """Exact dL/dz_k (SymPy's own derivative in the new variables)."""
        return tuple(sp.diff(self.lyapunov, s) for s in self.state)


def accurate_system(system: SymbolicSystem) -> AccurateSystem:
    """``system`` in the accurate coordinates (see ``AccurateSystem``)."""
    p = dict(zip([s.name for s in system.params], system.params))
    x0, y0, v, w = system.state[0], system.state[1], system.state[-2], system.state[-1]
    ex, ey, u, r = (sp.Symbol(name, real=True) for name in ("ex", "ey", "u", "r"))
    v_of_u, s1, dv_du = tanh_speed(u, p["limits_0"])
    w_of_r, s2, dw_dr = tanh_speed(r, p["limits_1"])
    # S1, S2 by node (their sech^2 forms), then x0, y0, v, omega everywhere else
    barrier_forms = {system.barriers[0]: s1, system.barriers[1]: s2}
    original = {x0: p["target_0"] + ex, y0: p["target_1"] + ey, v: v_of_u, w: w_of_r}

    def to_z(expr: sp.Expr) -> sp.Expr:
        out = expr.xreplace(barrier_forms).xreplace(original)
        assert not out.has(x0, y0, v, w)
        return out

    x_rhs = closed_loop_rhs(system)
    rhs = tuple(to_z(e) for e in x_rhs[:-2]) + (to_z(x_rhs[-2]) / dv_du, to_z(x_rhs[-1]) / dw_dr)
    state = (ex, ey) + system.state[2:-2] + (u, r)
    return AccurateSystem(system, state, to_z(system.lyapunov), rhs,
                          tuple(original.get(s, s) for s in system.state))


