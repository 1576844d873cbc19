"""Local barrier terms of one body, in its pose (X, Y, TH), and the clamp functions they use.

Equations follow the paper with the corrections of ``shared/paper/errata.md`` (body positions
(2), S_2 with omega squared (12), corners with floor(j/2) (14), controllers over 1 + alpha F / S^2
(18)). Two deliberate departures, both from the errata:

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
Every term is a small local expression in a body's pose, which the generator differentiates
once per term type; ``system`` assembles the full L(x) for inspection and the checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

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


def side(body: BodySymbols, kind: str) -> tuple[sp.Expr, sp.Expr, sp.Expr, sp.Expr, sp.Expr]:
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
    s0x, s0y, dx, dy, dd = side(body, kind)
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
    s0x, s0y, dx, dy, dd = side(body, kind)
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



def vertex_side_parts(body1: BodySymbols, body2: BodySymbols, kind: str, lateral: sp.Expr,
                      longitudinal: sp.Expr) -> Barrier:
    """(1/2)|vertex (lateral, longitudinal) of body 1 - closest point of side (kind, body2.sgn) of body 2|^2.

    The inter-train barrier D_ij is the least of these over the 32 vertex-side pairs of two
    rectangles (docs/trains.md); the closest side parameter minimises the term (envelope theorem).
    """
    px, py = corner_point(body1, lateral, longitudinal)
    s0x, s0y, dx, dy, dd = side(body2, kind)
    t = sp.Symbol("tt", real=True)
    core = HALF * ((px - s0x - t * dx) ** 2 + (py - s0y - t * dy) ** 2)
    param = clamp(((px - s0x) * dx + (py - s0y) * dy) / dd, -HALF, HALF)
    return Barrier(core, ((t, param),), minimisers=True)
