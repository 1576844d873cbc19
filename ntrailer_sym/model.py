"""Symbolic model (SymPy) of the LbCS for the standard n-trailer robot.

Equations follow the paper with the corrections of ``shared/paper/errata.md``:
body positions (2) depend on every angle up to theta_i, S_2 uses omega squared (12),
corners use floor(j/2) (14), the controllers divide by 1 + alpha F / S^2 (18).

Two deliberate departures, both from the errata:

* line obstacles: R and R* are half the squared exact minimum distance between a side
  of the rectangle and the segment (nested clamps, Ericson's segment-segment method),
  not the paper's independently clamped parameters, which jump at parallel poses;
* ellipses: ``mdt="exact"`` takes the side parameter that minimises W itself, so W > 0
  on all four sides means no side of the rectangle meets the ellipse (and a motion that
  starts clear stays clear while they stay positive: an obstacle cannot enter without
  crossing a side); ``mdt="paper"`` keeps the paper's Euclidean projection of the centre.

Min/Max never appear: ``clamp`` is an unevaluated function with its own derivative
rule (1 strictly inside, 0 where the clamp is active), and ``guarded_div`` stands for
a division whose denominator may vanish (parallel side and segment), with value 0 there.
Every term is built from small local expressions in a body's pose (X, Y, TH), which the
generator differentiates once per term type; ``build_system`` assembles the full L(x)
for inspection and for the independent checks.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import sympy as sp

from .layout import Shape, param_fields, state_names

MdtMode = Literal["exact", "paper"]
MDT_MODES: tuple[str, ...] = ("exact", "paper")
HALF = sp.Rational(1, 2)


# ----------------------------------------------------------------------------- functions
class inside(sp.Function):
    """1 where lo < t < hi, else 0: the derivative of clamp(t, lo, hi) in t."""

    nargs = 3

    def fdiff(self, argindex: int = 1) -> sp.Expr:
        return sp.S.Zero


class at_or_below(sp.Function):
    """1 where a <= b, else 0 (derivative of clamp in its bounds)."""

    nargs = 2

    def fdiff(self, argindex: int = 1) -> sp.Expr:
        return sp.S.Zero


class clamp(sp.Function):
    """clamp(t, lo, hi) = min(max(t, lo), hi), kept unevaluated for symbolic arguments."""

    nargs = 3

    @classmethod
    def eval(cls, t, lo, hi):  # noqa: ANN001, ANN206 - SymPy protocol
        if t.is_Number and lo.is_Number and hi.is_Number:
            return sp.Min(sp.Max(t, lo), hi)
        return None

    def fdiff(self, argindex: int = 1) -> sp.Expr:
        t, lo, hi = self.args
        if argindex == 1:
            return inside(t, lo, hi)
        if argindex == 2:
            return at_or_below(t, lo)
        return at_or_below(hi, t)


class guarded_div(sp.Function):
    """num/den, and 0 where den is 0 (the parallel case of a supporting-line intersection)."""

    nargs = 2

    def fdiff(self, argindex: int = 1) -> sp.Expr:
        num, den = self.args
        if argindex == 1:
            return guarded_div(sp.S.One, den)
        return -guarded_div(num, den**2)


# ----------------------------------------------------------------------------- local terms
@dataclass(frozen=True)
class BodySymbols:
    """Pose and rectangle of one body, as seen by a single barrier term."""

    X: sp.Symbol
    Y: sp.Symbol
    TH: sp.Symbol
    A: sp.Symbol  # half length with clearance, (l_i + 2 eps1)/2
    B: sp.Symbol  # half width with clearance, (b + 2 eps2)/2
    sgn: sp.Symbol  # (-1)^j, picks side or corner j


def body_symbols() -> BodySymbols:
    X, Y, TH = sp.symbols("X Y TH", real=True)
    A, B = sp.symbols("A B", positive=True)
    sgn = sp.Symbol("sgn", real=True)
    return BodySymbols(X, Y, TH, A, B, sgn)


def _side(body: BodySymbols, kind: str) -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
    """Side j of the rectangle as S0 + t * d, t in [-1/2, 1/2]; returns S0x, S0y, dx, dy, |d|^2.

    Short side j (eqs 6, 9): centre C - (-1)^j A u, direction 2B m.
    Long side j (eqs 7, 10): centre C + (-1)^j B m, direction 2A u.
    u = (cos, sin) is the body axis, m = (sin, -cos) the lateral direction.
    """
    c, s = sp.cos(body.TH), sp.sin(body.TH)
    if kind == "short":
        return (body.X - body.sgn * body.A * c, body.Y - body.sgn * body.A * s,
                2 * body.B * s, -2 * body.B * c, 4 * body.B**2)
    if kind == "long":
        return (body.X + body.sgn * body.B * s, body.Y - body.sgn * body.B * c,
                2 * body.A * c, 2 * body.A * s, 4 * body.A**2)
    raise ValueError(kind)


@dataclass(frozen=True)
class Barrier:
    """A barrier as ``core`` with its clamp parameters still symbols, and their definitions.

    ``expr`` substitutes ``params`` (symbol, definition) in order. When ``minimisers`` is
    True the parameters minimise ``core`` over their box (exact-mode ellipse side point,
    segment-side closest pair), so by the envelope (Danskin) theorem d expr/dx equals
    d core/dx with the parameters held fixed: the same exact derivative, fewer operations.
    """

    core: sp.Expr
    params: tuple[tuple[sp.Symbol, sp.Expr], ...]
    minimisers: bool

    @property
    def expr(self) -> sp.Expr:
        out = self.core
        for sym, definition in self.params:
            out = out.subs(sym, definition)
        return out

    def subs(self, *args, **kwargs) -> Barrier:  # noqa: ANN002, ANN003
        return Barrier(self.core.subs(*args, **kwargs),
                       tuple((sym, d.subs(*args, **kwargs)) for sym, d in self.params), self.minimisers)


def ellipse_side_parts(body: BodySymbols, kind: str, mdt: str,
                       o1: sp.Expr, o2: sp.Expr, a: sp.Expr, b: sp.Expr) -> Barrier:
    """W_ijl (kind="short") or W*_ijl (kind="long") with its side parameter lambda."""
    s0x, s0y, dx, dy, dd = _side(body, kind)
    lam = sp.Symbol("lam", real=True)
    px, py = s0x + lam * dx, s0y + lam * dy
    w_of_lam = HALF * ((px - o1) ** 2 / a**2 + (py - o2) ** 2 / b**2 - 1)
    if mdt == "paper":
        # Euclidean projection of the centre onto the side (eqs 6-7 as corrected).
        raw = ((o1 - s0x) * dx + (o2 - s0y) * dy) / dd
    elif mdt == "exact":
        # W is quadratic in lam with positive leading coefficient: its own minimiser.
        poly = sp.Poly(sp.expand(w_of_lam), lam)
        raw = sp.together(-poly.coeff_monomial(lam) / (2 * poly.coeff_monomial(lam**2)))
    else:
        raise ValueError(f"mdt must be one of {MDT_MODES}, got {mdt!r}")
    return Barrier(w_of_lam, ((lam, clamp(raw, -HALF, HALF)),), minimisers=(mdt == "exact"))


def ellipse_side_barrier(body: BodySymbols, kind: str, mdt: str,
                         o1: sp.Expr, o2: sp.Expr, a: sp.Expr, b: sp.Expr) -> sp.Expr:
    """W_ijl (kind="short") or W*_ijl (kind="long") at the side parameter given by ``mdt``."""
    return ellipse_side_parts(body, kind, mdt, o1, o2, a, b).expr


def cross(ax: sp.Expr, ay: sp.Expr, bx: sp.Expr, by: sp.Expr) -> sp.Expr:
    return ax * by - ay * bx


def line_side_parts(body: BodySymbols, kind: str,
                    a1: sp.Expr, b1: sp.Expr, a2: sp.Expr, b2: sp.Expr) -> Barrier:
    """R_ijk (short) or R*_ijk (long): half the squared exact distance side <-> segment.

    beta0: the segment parameter where the two supporting lines meet (0 if parallel);
    gamma: the side parameter of the projection of that point, clamped;
    beta : the segment parameter of the projection of the side point, clamped.
    This is the nested-clamp form of Ericson's segment-segment closest points (errata 9-10);
    (gamma, beta) is a closest pair, i.e. a minimiser of the squared distance over the box.
    """
    s0x, s0y, dx, dy, dd = _side(body, kind)
    seg_x, seg_y = a2 - a1, b2 - b1
    gam, bet = sp.symbols("gam bet", real=True)
    beta0 = clamp(guarded_div(cross(s0x - a1, s0y - b1, dx, dy), cross(seg_x, seg_y, dx, dy)), 0, 1)
    qx0, qy0 = a1 + beta0 * seg_x, b1 + beta0 * seg_y
    gamma = clamp(((qx0 - s0x) * dx + (qy0 - s0y) * dy) / dd, -HALF, HALF)
    px, py = s0x + gam * dx, s0y + gam * dy
    beta = clamp(((px - a1) * seg_x + (py - b1) * seg_y) / (seg_x**2 + seg_y**2), 0, 1)
    qx, qy = a1 + bet * seg_x, b1 + bet * seg_y
    # beta is written in terms of gam, so it is substituted first.
    return Barrier(HALF * ((px - qx) ** 2 + (py - qy) ** 2), ((bet, beta), (gam, gamma)), minimisers=True)


def line_side_barrier(body: BodySymbols, kind: str,
                      a1: sp.Expr, b1: sp.Expr, a2: sp.Expr, b2: sp.Expr) -> sp.Expr:
    """R_ijk (short) or R*_ijk (long) as one expression (see ``line_side_parts``)."""
    return line_side_parts(body, kind, a1, b1, a2, b2).expr


def corner_point(body: BodySymbols, lateral: sp.Expr, longitudinal: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """Corner C + lateral*B*m + longitudinal*A*u of the protective rectangle."""
    c, s = sp.cos(body.TH), sp.sin(body.TH)
    return (body.X + lateral * body.B * s + longitudinal * body.A * c,
            body.Y - lateral * body.B * c + longitudinal * body.A * s)


def corner_signs(j: int) -> tuple[int, int]:
    """(lateral, longitudinal) signs of corner j = 1..4 from eq (14) with floor(j/2)."""
    return -((-1) ** j), (-1) ** (j // 2)


def wall_barriers(body: BodySymbols, lateral: sp.Expr, longitudinal: sp.Expr,
                  eta1: sp.Expr, eta2: sp.Expr) -> tuple[sp.Expr, sp.Expr]:
    """U_ij and U*_ij (eq 14): one corner against the walls x = +-eta1 and y = +-eta2."""
    cx, cy = corner_point(body, lateral, longitudinal)
    return HALF * (eta1**2 - cx**2), HALF * (eta2**2 - cy**2)


# ----------------------------------------------------------------------------- kinematics
def body_poses(n: int, x0: sp.Expr, y0: sp.Expr, thetas: list[sp.Expr],
               lengths: list[sp.Expr]) -> list[tuple[sp.Expr, sp.Expr, sp.Expr]]:
    """Centres (x_i, y_i) and headings of bodies 0..n, eq (2) as corrected.

    x_i = x0 - (l0/2) cos th0 - sum_{k=1}^{i-1} l_k cos th_k - (l_i/2) cos th_i.
    """
    poses = [(x0, y0, thetas[0])]
    hx = x0 - lengths[0] / 2 * sp.cos(thetas[0])
    hy = y0 - lengths[0] / 2 * sp.sin(thetas[0])
    for i in range(1, n + 1):
        c, s = sp.cos(thetas[i]), sp.sin(thetas[i])
        poses.append((hx - lengths[i] / 2 * c, hy - lengths[i] / 2 * s, thetas[i]))
        hx, hy = hx - lengths[i] * c, hy - lengths[i] * s
    return poses


def drift_recursion(n: int, thetas: list[sp.Expr], lengths: list[sp.Expr],
                    chains: list[sp.Expr]) -> tuple[list[sp.Expr], list[sp.Expr], list[sp.Expr]]:
    """Kinematics (1) as q' = v a(q) + omega b(q) over q = (x0, y0, theta0..thetan).

    ``chains[i]`` stands for prod_{k=1}^{i-1} cos(theta_{k-1} - theta_k); the returned
    ``chain_updates[i]`` gives chains[i] in terms of chains[i-1], so the product is built
    once (O(n)) rather than once per trailer.
    """
    l0 = lengths[0]
    a = [sp.cos(thetas[0]), sp.sin(thetas[0]), sp.S.Zero]
    b = [-l0 / 2 * sp.sin(thetas[0]), l0 / 2 * sp.cos(thetas[0]), sp.S.One]
    updates: list[sp.Expr] = [sp.S.One, sp.S.One]
    for i in range(1, n + 1):
        a.append(sp.sin(thetas[i - 1] - thetas[i]) * chains[i] / lengths[i])
        b.append(sp.S.Zero)
        if i >= 2:
            updates.append(chains[i - 1] * sp.cos(thetas[i - 2] - thetas[i - 1]))
    return a, b, updates


def drift_fields(n: int, thetas: list[sp.Expr], lengths: list[sp.Expr]) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """a(q), b(q) of ``drift_recursion`` with the cosine products written out."""
    chains = [sp.Symbol(f"chain_{i}") for i in range(n + 1)]
    a, b, updates = drift_recursion(n, thetas, lengths, chains)
    values: dict[sp.Symbol, sp.Expr] = {}
    for i in range(n + 1):
        values[chains[i]] = updates[i].subs(values) if i < len(updates) else sp.S.One
    return [expr.subs(values) for expr in a], b


# ----------------------------------------------------------------------------- full system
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
        return _controls(self, self.gradient if grad is None else grad)


def _param_symbols(shape: Shape) -> tuple[tuple[sp.Symbol, ...], dict[str, list]]:
    flat: list[sp.Symbol] = []
    by_name: dict[str, list] = {}
    for f in param_fields(shape):
        syms = [sp.Symbol(f"{f.name}_{k}", real=True) for k in range(f.size)]
        flat.extend(syms)
        by_name[f.name] = syms
    return tuple(flat), by_name


def _controls(system: SymbolicSystem, grad) -> tuple[sp.Expr, sp.Expr]:  # noqa: ANN001
    n = system.shape.n
    p = dict(zip([s.name for s in system.params], system.params))
    v, w = system.state[-2], system.state[-1]
    a_field, b_field = system.rhs_fields
    f1 = sum(g * a for g, a in zip(grad[: n + 3], a_field))
    f2 = sum(g * b for g, b in zip(grad[: n + 3], b_field))
    F = _auxiliary(system.state, p)
    S1 = HALF * (p["limits_0"] ** 2 - v**2)
    S2 = HALF * (p["limits_1"] ** 2 - w**2)
    sigma1 = -(p["delta_0"] * v + f1) / (1 + p["alpha_0"] * F / S1**2)
    sigma2 = -(p["delta_1"] * w + f2) / (1 + p["alpha_1"] * F / S2**2)
    return sigma1, sigma2


def _auxiliary(state, p) -> sp.Expr:  # noqa: ANN001
    return HALF * ((state[0] - p["target_0"]) ** 2 + (state[1] - p["target_1"]) ** 2)


def build_system(n: int, q: int, m: int, mdt: str = "exact") -> SymbolicSystem:
    """L(x) of eq (15) for n trailers, q ellipses and m segments, as one SymPy expression."""
    shape = Shape(n, q, m)
    if mdt not in MDT_MODES:
        raise ValueError(f"mdt must be one of {MDT_MODES}, got {mdt!r}")
    state = tuple(sp.Symbol(name, real=True) for name in state_names(n))
    params, P = _param_symbols(shape)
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


# ----------------------------------------------------------------------------- accurate coordinates
from .layout import STATE_COORDINATES  # noqa: E402,F401  (re-exported)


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


# numeric stand-ins for lambdify (NumPy semantics, scalar or array arguments)
def _np_clamp(t, lo, hi):  # noqa: ANN001, ANN202
    import numpy as np
    return np.minimum(np.maximum(t, lo), hi)


def _np_inside(t, lo, hi):  # noqa: ANN001, ANN202
    import numpy as np
    return np.where((t > lo) & (t < hi), 1.0, 0.0)


def _np_at_or_below(a, b):  # noqa: ANN001, ANN202
    import numpy as np
    return np.where(a <= b, 1.0, 0.0)


GUARDED_DIV_TINY = 1e-100  # same threshold as the generated _gdiv


def _np_guarded_div(num, den):  # noqa: ANN001, ANN202
    import numpy as np
    den = np.asarray(den, dtype=float)
    tiny = np.abs(den) < GUARDED_DIV_TINY
    return np.where(tiny, 0.0, num / np.where(tiny, 1.0, den))


NUMPY_FUNCTIONS = {"clamp": _np_clamp, "inside": _np_inside,
                   "at_or_below": _np_at_or_below, "guarded_div": _np_guarded_div}


def lambdify_system(system: SymbolicSystem, exprs) -> Callable:  # noqa: ANN001
    """f(state_vector, param_vector) evaluating ``exprs`` with NumPy (for checks)."""
    fn = sp.lambdify((system.state, system.params), exprs,
                     modules=[NUMPY_FUNCTIONS, "numpy"], cse=True)
    return fn
