"""One kernel per barrier type, each a function of a single body's pose, differentiated by SymPy.

The obstacle kernels give every barrier with its d/d(X, Y, TH) and, for obstacles that move with
velocity (u1, u2), its rate dB/dt (the obstacle at o + u tau differentiated in tau at 0); the
walls kernel never moves; the vertex-side kernels give the inter-train term in both poses.
A barrier whose clamp parameters are minimisers is differentiated with them held fixed
(envelope theorem, exact); otherwise the chain rule runs through every clamp. The derivation
check compares both against SymPy's full chain rule.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import sympy as sp

from .. import symbolic
from ..symbolic import Barrier, BodySymbols
from .inline import inline_calls
from .printer import JIT, Block, cse_block


@dataclass(frozen=True)
class TermKernel:
    """All barriers of one body against one obstacle (or the walls), with d/d(X, Y, TH) (and d/dt).

    Sides j = 1, 2 and both side kinds share most subexpressions, so they are derived
    and CSE'd together: ``count`` barrier values come back, each with its derivatives.
    """

    name: str
    args: tuple[str, ...]
    doc: str
    count: int
    block: Block
    post: tuple[str, ...] = ()  # lines run after the values are computed (exact overrides)
    timed: bool = False  # each barrier also returns its rate dB/dt ("dw{k}")


def local_kernel(name: str, doc: str, barriers: list[Barrier | sp.Expr], body: BodySymbols,
                 extra_args: list[sp.Symbol], moves: dict[sp.Symbol, sp.Expr] | None = None) -> TermKernel:
    """Values and d/d(X, Y, TH) of ``barriers``, CSE'd together; with ``moves`` (each obstacle
    coordinate -> its velocity symbol) also d/dt as the coordinates move by velocity * tau."""
    c, s = sp.symbols("c s", real=True)
    tau = sp.Symbol("tau", real=True)
    trig = {sp.cos(body.TH): c, sp.sin(body.TH): s}
    outputs: list[tuple[str, sp.Expr]] = []
    for k, barrier in enumerate(barriers):
        if not isinstance(barrier, Barrier):
            barrier = Barrier(barrier, (), minimisers=False)
        value = barrier.expr
        if barrier.minimisers:
            derivs = [Barrier(sp.diff(barrier.core, var), barrier.params, True).expr
                      for var in (body.X, body.Y, body.TH)]
        else:
            derivs = [sp.diff(value, var) for var in (body.X, body.Y, body.TH)]
        outputs.append((f"v{k}", value.subs(trig)))
        for label, deriv in zip("xyt", derivs):
            outputs.append((f"d{label}{k}", deriv.subs(trig)))
        if moves is not None:
            moved = barrier.subs({sym: sym + vel * tau for sym, vel in moves.items()})
            if barrier.minimisers:
                rate = Barrier(sp.diff(moved.core, tau).subs(tau, 0), barrier.params, True).expr
            else:
                rate = sp.diff(moved.expr, tau).subs(tau, 0)
            outputs.append((f"dw{k}", rate.subs(trig)))
    args = ("X", "Y", "c", "s", "A", "B", *(a.name for a in extra_args))
    return TermKernel(name, args, doc, len(barriers), cse_block(outputs, "t"), timed=moves is not None)


def _both_sides(barrier: Barrier, body: BodySymbols) -> list[Barrier]:
    """Side j = 1 and j = 2: sgn = (-1)^j."""
    return [barrier.subs(body.sgn, -1), barrier.subs(body.sgn, 1)]


def term_kernels(mdt: str, timed: bool = False) -> list[TermKernel]:
    """The ellipse, segment and walls kernels; ``timed``: the obstacle kernels take the velocity."""
    body = symbolic.body_symbols()
    o1, o2, a, b = sp.symbols("o1 o2 a b", real=True)
    a1, b1, a2, b2 = sp.symbols("a1 b1 a2 b2", real=True)
    u1, u2 = sp.symbols("u1 u2", real=True)
    eta1, eta2 = sp.symbols("eta1 eta2", positive=True)
    ellipse = [*_both_sides(symbolic.ellipse_side_parts(body, "short", mdt, o1, o2, a, b), body),
               *_both_sides(symbolic.ellipse_side_parts(body, "long", mdt, o1, o2, a, b), body)]
    line = [*_both_sides(symbolic.line_side_parts(body, "short", a1, b1, a2, b2), body),
            *_both_sides(symbolic.line_side_parts(body, "long", a1, b1, a2, b2), body)]
    walls: list[sp.Expr] = []
    for j in range(1, 5):
        walls.extend(symbolic.wall_barriers(body, *symbolic.corner_signs(j), eta1, eta2))
    walls_kernel = local_kernel("_walls", "U_ij, U*_ij for corners j = 1..4 (eq 14, floor(j/2))", walls, body,
                                [eta1, eta2])
    if timed:
        return [
            local_kernel("_ellipse_t", f"W_i1l, W_i2l, W*_i1l, W*_i2l of one body vs ellipse l moving with velocity "
                         f"(u1, u2), mdt={mdt}", ellipse, body, [o1, o2, a, b, u1, u2], {o1: u1, o2: u2}),
            _with_crossing_test(local_kernel(
                "_line_t", "R_i1k, R_i2k, R*_i1k, R*_i2k of one body vs segment k translating with velocity "
                "(u1, u2); exactly 0 where a side meets the segment", line, body, [a1, b1, a2, b2, u1, u2],
                {a1: u1, b1: u2, a2: u1, b2: u2})),
            walls_kernel,
        ]
    return [
        local_kernel("_ellipse", f"W_i1l, W_i2l, W*_i1l, W*_i2l of one body vs ellipse l (eqs 6-7), mdt={mdt}",
                     ellipse, body, [o1, o2, a, b]),
        _with_crossing_test(local_kernel(
            "_line", "R_i1k, R_i2k, R*_i1k, R*_i2k: half squared exact distance of each side to segment k "
            "(eqs 9-10 corrected); exactly 0 where a side meets the segment", line, body, [a1, b1, a2, b2])),
        walls_kernel,
    ]


def _with_crossing_test(kernel: TermKernel) -> TermKernel:
    """Set R = 0 where side k meets the segment, decided exactly (templates: _side_meets_segment).

    Where a side properly crosses a segment the distance is 0 but the rounded closest-pair
    formula can return a tiny positive value; only the value is overridden (the gradient
    there is never used: a step with a zero barrier is rejected).  The side number is passed as
    a float: numba compiles a callee once per integer literal it is called with (four compiles
    of the exact test and its helpers instead of one).
    """
    post = ("if _may_meet(X, Y, c, s, A, B, a1, b1, a2, b2):",) + tuple(
        line for k in range(kernel.count) for line in (
            f"    if _side_meets_segment(X, Y, c, s, A, B, {k}.0, a1, b1, a2, b2):", f"        v{k} = 0.0"))
    return TermKernel(kernel.name, kernel.args, kernel.doc, kernel.count, kernel.block, post, kernel.timed)


# the kernels term_kernels emits; their call sites are written in place (codegen.inline)
TERM_KERNEL_NAMES = ("_ellipse", "_line", "_walls")


def outputs_of(kernel: TermKernel, k: int) -> str:
    """The names one barrier's results are unpacked into."""
    return f"v{k}, dx{k}, dy{k}, dt{k}" + (f", dw{k}" if kernel.timed else "")


def emit_term_kernel(kernel: TermKernel) -> list[str]:
    returns = ", ".join(outputs_of(kernel, k) for k in range(kernel.count))
    what = "(value, d/dX, d/dY, d/dTH, d/dt)" if kernel.timed else "(value, d/dX, d/dY, d/dTH)"
    # inline at numba level: the kernel's 16 results then stay in registers (measured ~10% faster)
    out = ["", "", JIT[:-1] + ", inline='always')",
           f"def {kernel.name}({', '.join(kernel.args)}):",
           f'    """{kernel.doc}.',
           "",
           f"    Returns {what} for each of the {kernel.count} barriers; {kernel.block.ops} ops.",
           '    """']
    out += [f"    {line}" for line in kernel.block.lines]
    out += [f"    {line}" for line in kernel.post]
    out.append(f"    return ({returns})")
    return out


def written_in(kernel: TermKernel, args: str, pad: str) -> list[str]:
    """The kernel's statements written in place of a call with ``args`` (indented by ``pad``), its
    results in ``v{k}, dx{k}, dy{k}, dt{k}`` (and ``dw{k}``); without the post lines (the exact
    crossing test), which a caller that vectorises the kernel runs apart."""
    targets = ", ".join(outputs_of(kernel, k) for k in range(kernel.count))
    text = inline_calls(f"{chr(10).join(emit_term_kernel(replace(kernel, post=())))}\n\n"
                        f"def _caller():\n{pad}({targets}) = {kernel.name}({args})\n", [kernel.name])
    return [line for line in text.split("def _caller():\n", 1)[1].split("\n") if line.strip()]


def vertex_side_kernel(kind: str) -> TermKernel:
    """(1/2)|vertex(lat, lon) of body 1 - closest point of side (kind, sgn) of body 2|^2 and its
    derivatives in (X1, Y1, TH1, X2, Y2, TH2) (``symbolic.vertex_side_parts``)."""
    X1, Y1, TH1, X2, Y2, TH2 = sp.symbols("X1 Y1 TH1 X2 Y2 TH2", real=True)
    A1, B1, A2, B2 = sp.symbols("A1 B1 A2 B2", positive=True)
    lat, lon, sgn = sp.symbols("lat lon sgn", real=True)
    body1 = BodySymbols(X1, Y1, TH1, A1, B1, sp.Symbol("unused", real=True))
    body2 = BodySymbols(X2, Y2, TH2, A2, B2, sgn)
    barrier = symbolic.vertex_side_parts(body1, body2, kind, lat, lon)
    c1, s1, c2, s2 = sp.symbols("c1 s1 c2 s2", real=True)
    trig = {sp.cos(TH1): c1, sp.sin(TH1): s1, sp.cos(TH2): c2, sp.sin(TH2): s2}
    outputs = [("v", barrier.expr.subs(trig))]
    for k, var in enumerate((X1, Y1, TH1, X2, Y2, TH2)):
        outputs.append((f"d{k}", Barrier(sp.diff(barrier.core, var), barrier.params, True).expr.subs(trig)))
    args = ("X1", "Y1", "c1", "s1", "A1", "B1", "X2", "Y2", "c2", "s2", "A2", "B2", "lat", "lon", "sgn")
    return TermKernel(f"_vs_{kind}", args, f"vertex (lat, lon) of body 1 vs {kind} side sgn of body 2", 1,
                      cse_block(outputs, "w"))


def emit_vertex_side(kernel: TermKernel) -> list[str]:
    out = ["", "", JIT[:-1] + ", inline='always')", f"def {kernel.name}({', '.join(kernel.args)}):",
           f'    """Half squared distance, {kernel.doc}, and d/d(X1, Y1, TH1, X2, Y2, TH2); {kernel.block.ops} ops."""']
    out += [f"    {line}" for line in kernel.block.lines]
    out.append("    return v, d0, d1, d2, d3, d4, d5")
    return out
