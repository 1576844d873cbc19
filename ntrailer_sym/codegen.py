"""Code generation: SymPy terms -> a numba module per shape (n, q, m, mdt).

The generated module is built from small pieces, because one monolithic expression
for L and its gradient does not scale (DEVELOPERS.md):

* one kernel per barrier type (ellipse short/long side, segment short/long side,
  corner vs walls), each a function of a single body's pose, differentiated by SymPy
  with respect to (X, Y, TH) and reduced by CSE;
* runtime loops over bodies and obstacles that call those kernels and accumulate the
  body-local gradients;
* the n-specific parts, unrolled and O(n): body positions (2), the chain rule from body
  poses to the state (suffix sums, coefficients taken from SymPy's derivative of (2)),
  the hitch barriers S_{2+i}, the kinematics (1) and the controllers (18);
* the guarded explicit Runge-Kutta loop (``templates.RK_LOOP``), so one ``cache=True``
  module holds everything the integrator calls.

Obstacle data and every control parameter stay in the runtime vector ``p``
(``layout.param_fields``), so a module serves every scenario of its shape.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from . import layout, model, templates
from .layout import Shape

GENERATOR = "ntrailer_sym.codegen"
_SOURCES = ("model.py", "codegen.py", "layout.py", "templates.py")


def _source_hash(here: Path) -> str:
    digest = hashlib.sha256()
    for name in _SOURCES:
        digest.update(name.encode())
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:16]


# Taken once, at import: the hash must describe the code that is running, not files that
# may have been edited on disk since (which would stamp old output with a new hash).
_HASH_AT_IMPORT = _source_hash(Path(__file__).parent)


def generator_hash() -> str:
    """Hash of the generator's own source: it changes exactly when the output may."""
    return _HASH_AT_IMPORT


def module_name(n: int, q: int, m: int, mdt: str) -> str:
    """File stem of the module for a shape; built from validated integers only."""
    shape = Shape(n, q, m)
    if mdt not in model.MDT_MODES:
        raise ValueError(f"mdt must be one of {model.MDT_MODES}, got {mdt!r}")
    return f"lbcs_n{shape.n}_q{shape.q}_m{shape.m}_{mdt}"


# ----------------------------------------------------------------------------- printing
class KernelPrinter(PythonCodePrinter):
    """Plain-math Python for numba: helpers for clamp and friends, floats for rationals."""

    _helpers = {"clamp": "_clamp", "inside": "_inside", "at_or_below": "_at_or_below",
                "guarded_div": "_gdiv"}

    def _print_Function(self, expr: sp.Function) -> str:
        name = type(expr).__name__
        if name in self._helpers:
            return f"{self._helpers[name]}({', '.join(self._print(a) for a in expr.args)})"
        if name in ("sin", "cos", "sqrt", "tan", "tanh", "cosh"):
            return f"{name}({self._print(expr.args[0])})"
        return super()._print_Function(expr)

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return f"{int(expr)}.0"

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exp = expr.args
        b = self.parenthesize(base, 100)
        if exp == 2:
            return f"({b}*{b})"
        if exp == -1:
            return f"1.0/{b}"
        if exp == -2:
            return f"1.0/({b}*{b})"
        if exp == sp.Rational(1, 2):
            return f"sqrt({self._print(base)})"
        return super()._print_Pow(expr, rational)

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        return expr.name


_PRINTER = KernelPrinter({"fully_qualified_modules": False, "standard": "python3"})


def pyexpr(expr: sp.Expr) -> str:
    return _PRINTER.doprint(expr)


@dataclass(frozen=True)
class Block:
    """Straight-line code for some outputs, after CSE, with its operation count."""

    lines: tuple[str, ...]
    ops: int


def cse_block(outputs: list[tuple[str, sp.Expr]], prefix: str) -> Block:
    names = [name for name, _ in outputs]
    exprs = [expr for _, expr in outputs]
    symbols = sp.numbered_symbols(prefix)
    replacements, reduced = sp.cse(exprs, symbols=symbols, order="canonical")
    lines = [f"{sym.name} = {pyexpr(val)}" for sym, val in replacements]
    lines += [f"{name} = {pyexpr(val)}" for name, val in zip(names, reduced)]
    ops = sum(sp.count_ops(val) for _, val in replacements) + sum(sp.count_ops(v) for v in reduced)
    return Block(tuple(lines), int(ops))


# ----------------------------------------------------------------------------- term kernels
JIT = "@njit(cache=True, nogil=True, error_model='numpy', fastmath={'contract'})"


@dataclass(frozen=True)
class TermKernel:
    """All barriers of one body against one obstacle (or the walls), with d/d(X, Y, TH).

    Sides j = 1, 2 and both side kinds share most subexpressions, so they are derived
    and CSE'd together: ``count`` barrier values come back, each with its 3 derivatives.
    """

    name: str
    args: tuple[str, ...]
    doc: str
    count: int
    block: Block
    post: tuple[str, ...] = ()  # lines run after the values are computed (exact overrides)


def _local_kernel(name: str, doc: str, barriers: list[model.Barrier | sp.Expr], body: model.BodySymbols,
                  extra_args: list[sp.Symbol]) -> TermKernel:
    """Values and d/d(X, Y, TH) of ``barriers``, CSE'd together.

    A barrier whose clamp parameters are minimisers is differentiated with them held
    fixed (envelope theorem, exact); otherwise the chain rule runs through every clamp.
    The derivation check compares both against SymPy's full chain rule.
    """
    c, s = sp.symbols("c s", real=True)
    trig = {sp.cos(body.TH): c, sp.sin(body.TH): s}
    outputs: list[tuple[str, sp.Expr]] = []
    for k, barrier in enumerate(barriers):
        if not isinstance(barrier, model.Barrier):
            barrier = model.Barrier(barrier, (), minimisers=False)
        value = barrier.expr
        if barrier.minimisers:
            derivs = [model.Barrier(sp.diff(barrier.core, var), barrier.params, True).expr
                      for var in (body.X, body.Y, body.TH)]
        else:
            derivs = [sp.diff(value, var) for var in (body.X, body.Y, body.TH)]
        outputs.append((f"v{k}", value.subs(trig)))
        for label, deriv in zip("xyt", derivs):
            outputs.append((f"d{label}{k}", deriv.subs(trig)))
    args = ("X", "Y", "c", "s", "A", "B", *(a.name for a in extra_args))
    return TermKernel(name, args, doc, len(barriers), cse_block(outputs, "t"))


def _both_sides(barrier: model.Barrier, body: model.BodySymbols) -> list[model.Barrier]:
    """Side j = 1 and j = 2: sgn = (-1)^j."""
    return [barrier.subs(body.sgn, -1), barrier.subs(body.sgn, 1)]


def term_kernels(mdt: str) -> list[TermKernel]:
    body = model.body_symbols()
    o1, o2, a, b = sp.symbols("o1 o2 a b", real=True)
    a1, b1, a2, b2 = sp.symbols("a1 b1 a2 b2", real=True)
    eta1, eta2 = sp.symbols("eta1 eta2", positive=True)
    ellipse = [*_both_sides(model.ellipse_side_parts(body, "short", mdt, o1, o2, a, b), body),
               *_both_sides(model.ellipse_side_parts(body, "long", mdt, o1, o2, a, b), body)]
    line = [*_both_sides(model.line_side_parts(body, "short", a1, b1, a2, b2), body),
            *_both_sides(model.line_side_parts(body, "long", a1, b1, a2, b2), body)]
    walls: list[sp.Expr] = []
    for j in range(1, 5):
        walls.extend(model.wall_barriers(body, *model.corner_signs(j), eta1, eta2))
    return [
        _local_kernel("_ellipse", f"W_i1l, W_i2l, W*_i1l, W*_i2l of one body vs ellipse l (eqs 6-7), mdt={mdt}",
                      ellipse, body, [o1, o2, a, b]),
        _with_crossing_test(_local_kernel(
            "_line", "R_i1k, R_i2k, R*_i1k, R*_i2k: half squared exact distance of each side to segment k "
            "(eqs 9-10 corrected); exactly 0 where a side meets the segment", line, body, [a1, b1, a2, b2])),
        _local_kernel("_walls", "U_ij, U*_ij for corners j = 1..4 (eq 14, floor(j/2))", walls, body, [eta1, eta2]),
    ]


def _with_crossing_test(kernel: TermKernel) -> TermKernel:
    """Set R = 0 where side k meets the segment, decided exactly (templates: _side_meets_segment).

    Where a side properly crosses a segment the distance is 0 but the rounded closest-pair
    formula can return a tiny positive value; only the value is overridden (the gradient
    there is never used: a step with a zero barrier is rejected).
    """
    post = ("if _may_meet(X, Y, c, s, A, B, a1, b1, a2, b2):",) + tuple(
        line for k in range(kernel.count) for line in (
            f"    if _side_meets_segment(X, Y, c, s, A, B, {k}, a1, b1, a2, b2):", f"        v{k} = 0.0"))
    return TermKernel(kernel.name, kernel.args, kernel.doc, kernel.count, kernel.block, post)


def _emit_term_kernel(kernel: TermKernel) -> list[str]:
    returns = ", ".join(f"v{k}, dx{k}, dy{k}, dt{k}" for k in range(kernel.count))
    # inline at numba level: the kernel's 16 results then stay in registers (measured ~10% faster)
    out = ["", "", JIT[:-1] + ", inline='always')",
           f"def {kernel.name}({', '.join(kernel.args)}):",
           f'    """{kernel.doc}.',
           "",
           f"    Returns (value, d/dX, d/dY, d/dTH) for each of the {kernel.count} barriers; "
           f"{kernel.block.ops} ops.",
           '    """']
    out += [f"    {line}" for line in kernel.block.lines]
    out += [f"    {line}" for line in kernel.post]
    out.append(f"    return ({returns})")
    return out


# ----------------------------------------------------------------------------- state-level code
# Coordinates of the integrator's state (model.STATE_COORDINATES): "direct" is x itself, the
# paper's variables; "accurate" holds the tractor's offset from the target (ex, ey) = (x0 - tau1,
# y0 - tau2) and u, r with v = v_max tanh u, omega = omega_max tanh r, so that F and S1, S2
# (= v_max^2 / (2 cosh^2 u)) keep full relative precision however close the tractor gets to the
# target and |v| to v_max. The kernels of both are emitted; names of "accurate" end in "_accurate".
COORDINATE_SUFFIX = {"direct": "", "accurate": "_accurate"}


def _state_symbols(shape: Shape) -> tuple[dict[str, sp.Symbol], list[sp.Symbol], list[sp.Symbol], Callable]:
    names = layout.state_names(shape.n)
    st = {name: sp.Symbol(f"s_{name}", real=True) for name in names}
    offs = {f.name: f.offset for f in layout.param_fields(shape)}
    thetas = [st[f"theta{i}"] for i in range(shape.bodies)]
    lengths = [sp.Symbol(f"p[{offs['lengths'] + i}]") for i in range(shape.bodies)]
    pname = lambda fname, k=0: sp.Symbol(f"p[{offs[fname] + k}]")  # noqa: E731
    return st, thetas, lengths, pname


def _state_code(shape: Shape) -> dict[str, Block]:
    """Unrolled O(n) blocks shared by both speed coordinates: poses, chain rule."""
    n, nb = shape.n, shape.bodies
    st, thetas, lengths, _ = _state_symbols(shape)
    x0, y0 = st["x0"], st["y0"]

    blocks: dict[str, Block] = {}
    poses = model.body_poses(n, x0, y0, thetas, lengths)
    # Poses via hitch recursion: CSE on the explicit (2) recovers the prefix sums.
    pose_out = []
    for i, (px, py, _) in enumerate(poses):
        pose_out += [(f"work[{i}]", px), (f"work[{nb + i}]", py)]
    blocks["poses"] = cse_block(pose_out, "q")

    # Chain rule: dP/dq_k = sum_i GX_i dx_i/dq_k + GY_i dy_i/dq_k (+ GT_k for theta_k).
    # SymPy gives each derivative; they are turned into suffix sums so the code stays O(n).
    GX = [sp.Symbol(f"work[{3 * nb + i}]") for i in range(nb)]
    GY = [sp.Symbol(f"work[{4 * nb + i}]") for i in range(nb)]
    GT = [sp.Symbol(f"work[{5 * nb + i}]") for i in range(nb)]
    SX = [sp.Symbol(f"sx{i}") for i in range(nb + 1)]
    SY = [sp.Symbol(f"sy{i}") for i in range(nb + 1)]
    lines = [f"sx{nb} = 0.0", f"sy{nb} = 0.0"]
    for i in reversed(range(nb)):
        lines += [f"sx{i} = sx{i + 1} + {GX[i].name}", f"sy{i} = sy{i + 1} + {GY[i].name}"]
    for px, py, _ in poses:
        assert sp.diff(px, x0) == 1 and sp.diff(py, y0) == 1 and sp.diff(px, y0) == 0
    chain = [("dP_x0", SX[0]), ("dP_y0", SY[0])]  # dx_i/dx0 = dy_i/dy0 = 1
    # For fixed k, d(x_i, y_i)/d theta_k is the same for every later body i > k (the hitch
    # chain passes theta_k's term on unchanged); it is taken from body k+1 and checked
    # against the last body, so SymPy's work stays O(n^2) in expression size, not O(n^3).
    for k in range(nb):
        self_x, self_y = sp.diff(poses[k][0], thetas[k]), sp.diff(poses[k][1], thetas[k])
        later = [(sp.diff(poses[i][0], thetas[k]), sp.diff(poses[i][1], thetas[k])) for i in sorted({k + 1, nb - 1})
                 if k < i < nb]
        assert all(d == later[0] for d in later)
        assert k == 0 or (sp.diff(poses[k - 1][0], thetas[k]) == 0 and sp.diff(poses[k - 1][1], thetas[k]) == 0)
        pass_x, pass_y = later[0] if later else (sp.S.Zero, sp.S.Zero)
        chain.append((f"dP_theta{k}", GT[k] + GX[k] * self_x + GY[k] * self_y
                      + SX[k + 1] * pass_x + SY[k + 1] * pass_y))
    cb = cse_block(chain, "r")
    blocks["chain"] = Block(tuple(lines) + cb.lines, cb.ops + 2 * nb)
    return blocks


def _coordinate_code(shape: Shape, coordinates: str) -> dict[str, Block]:
    """Unrolled O(n) blocks that depend on the state coordinates: S terms, V/F, kinematics, controllers.

    In "accurate" coordinates the state holds ex, ey, u, r; block "speeds" gives v, omega and dv/du,
    d omega/dr (``model.tanh_speed``); S1, S2 take their cancellation-free forms and F is written in
    ex, ey; everything else is written in x0, y0, v, omega as in "direct", with the chain rule
    dL/dex = dL/dx0, dL/du = dL/dv dv/du (gradient) and ex' = x0', u' = sigma1 / (dv/du) (rhs), so
    grad L . z' = grad_x L . x' term by term.
    """
    if coordinates not in COORDINATE_SUFFIX:
        raise ValueError(f"coordinates must be one of {tuple(COORDINATE_SUFFIX)}, got {coordinates!r}")
    accurate = coordinates == "accurate"
    n, nb = shape.n, shape.bodies
    names = layout.state_names(n)
    st, thetas, lengths, pname = _state_symbols(shape)
    x0, y0, v, w = st["x0"], st["y0"], st["v"], st["omega"]
    blocks: dict[str, Block] = {}

    # Hitch barriers S_{2+i}, speed and turn-rate barriers S1, S2, with their gradients.
    v_max, w_max, th_max = pname("limits", 0), pname("limits", 1), pname("limits", 2)
    s_terms: list[tuple[sp.Expr, sp.Expr]] = [(pname("alpha", 0), model.HALF * (v_max**2 - v**2)),
                                              (pname("alpha", 1), model.HALF * (w_max**2 - w**2))]
    for i in range(1, nb):
        s_terms.append((pname("alpha", i + 1), model.HALF * (th_max**2 - (thetas[i] - thetas[i - 1]) ** 2)))
    s_lines: list[str] = []
    s_ops = 0
    chain_to_z: dict[str, sp.Symbol] = {}  # state name -> d(original)/d(state) factor
    if accurate:
        u, r = sp.Symbol("s_u", real=True), sp.Symbol("s_r", real=True)
        dv_du, dw_dr = sp.Symbol("dv_du", real=True), sp.Symbol("dw_dr", real=True)
        v_of_u, s_of_u, dvdu = model.tanh_speed(u, v_max)
        w_of_r, s_of_r, dwdr = model.tanh_speed(r, w_max)
        ch_u, ch_r = sp.Symbol("ch_u", positive=True), sp.Symbol("ch_r", positive=True)
        blocks["speeds"] = cse_block([("s_v", v_of_u), ("s_omega", w_of_r), ("ch_u", sp.cosh(u)), ("ch_r", sp.cosh(r)),
                                      ("dv_du", dvdu.subs(sp.cosh(u), ch_u)), ("dw_dr", dwdr.subs(sp.cosh(r), ch_r))],
                                     "h")
        # S = bound dv/du / 2 exactly (both are bound^2 sech^2 / 2), so the cosh is not evaluated twice
        accurate = {0: (s_of_u, model.HALF * v_max * dv_du, dvdu), 1: (s_of_r, model.HALF * w_max * dw_dr, dwdr)}
        for idx, (form, short, deriv) in accurate.items():
            assert sp.simplify(form - short.subs(dv_du if idx == 0 else dw_dr, deriv)) == 0
            assert sp.simplify(form - s_terms[idx][1].subs(v if idx == 0 else w, (v_of_u, w_of_r)[idx])) == 0
        chain_to_z = {"v": dv_du, "omega": dw_dr}
    for idx, (weight, S) in enumerate(s_terms):
        vars_ = sorted(S.free_symbols & set(st.values()), key=lambda s: s.name)
        outs = [(f"dS{idx}_{var.name}", sp.diff(S, var)) for var in vars_]
        if accurate and idx < 2:
            # the value from the cancellation-free form; the derivative in v (or omega), -v, is exact as is
            blk = cse_block(outs, f"u{idx}_")
            blk = Block((f"S{idx} = {pyexpr(accurate[idx][1])}",) + blk.lines, blk.ops + 2)
        else:
            blk = cse_block([(f"S{idx}", S)] + outs, f"u{idx}_")
        s_lines += list(blk.lines)
        s_lines += [f"if S{idx} < minb or S{idx} != S{idx}:", f"    minb = S{idx}", f"    argmin = {idx}",
                    "if store:", f"    bar_out[{idx}] = S{idx}",
                    f"inv = 1.0 / S{idx}", f"P += {pyexpr(weight)} * inv",
                    f"kk = {pyexpr(weight)} * inv * inv"]
        for var in vars_:
            s_lines.append(f"dP_{var.name[2:]} -= kk * dS{idx}_{var.name}")
        s_ops += blk.ops + 4 + 2 * len(vars_)
    blocks["s_terms"] = Block(tuple(s_lines), s_ops)

    # L = V + F P and its gradient.
    tau1, tau2 = pname("target", 0), pname("target", 1)
    position = {"x0": x0 - tau1, "y0": y0 - tau2}
    if accurate:
        # the state holds the tractor's offset from the target: F keeps its relative precision near it
        position = {"x0": sp.Symbol("s_ex", real=True), "y0": sp.Symbol("s_ey", real=True)}
    F = model.HALF * (position["x0"] ** 2 + position["y0"] ** 2)
    V = F + model.HALF * (v**2 + w**2)
    P = sp.Symbol("P")
    state_dp = [sp.Symbol(f"dP_{name}") for name in names]
    grad_out = [("F", F), ("L", V + F * P)]
    for k, name in enumerate(names):
        var = position[name] if accurate and name in position else st[name]
        dL = sp.diff(V, var) + P * sp.diff(F, var) + F * state_dp[k]
        grad_out.append((f"grad[{k}]", dL * chain_to_z.get(name, sp.S.One)))
    blocks["assemble"] = cse_block(grad_out, "g")

    # Kinematics (1) and controllers (18): q' = v a + omega b.
    chains = [sp.Symbol(f"chain{i}") for i in range(nb)]
    a_field, b_field, updates = model.drift_recursion(n, thetas, lengths, chains)
    grad_syms = [sp.Symbol(f"grad[{k}]") for k in range(len(names))]
    kin_lines = [f"chain{i} = {pyexpr(updates[i])}" for i in range(1, nb)]
    kin_out = [("f1", sum(g * a for g, a in zip(grad_syms, a_field))),
               ("f2", sum(g * b for g, b in zip(grad_syms, b_field)))]
    Fs = sp.Symbol("F")
    delta1, delta2 = pname("delta", 0), pname("delta", 1)
    alpha1, alpha2 = pname("alpha", 0), pname("alpha", 1)
    S1, S2 = sp.Symbol("S0"), sp.Symbol("S1")
    f1, f2 = sp.Symbol("f1"), sp.Symbol("f2")
    ctrl_out = [("sigma1", -(delta1 * v + f1) / (1 + alpha1 * Fs / S1**2)),
                ("sigma2", -(delta2 * w + f2) / (1 + alpha2 * Fs / S2**2))]
    rhs_out = [(f"dx[{k}]", v * a + w * b) for k, (a, b) in enumerate(zip(a_field, b_field))]
    kb = cse_block(kin_out + ctrl_out + rhs_out, "k")
    blocks["kinematics"] = Block(tuple(kin_lines) + kb.lines, kb.ops + 2 * n)
    return blocks


def _state_unpack(shape: Shape, coordinate_blocks: dict[str, Block]) -> list[str]:
    """Local names for the state; in accurate coordinates ex, ey, u, r and then x0, y0, v, omega, dv/du, ..."""
    if "speeds" not in coordinate_blocks:
        return [f"s_{name} = x[{k}]" for k, name in enumerate(layout.state_names(shape.n))]
    tau = layout.field(shape, "target").offset
    return ([f"s_{name} = x[{k}]" for k, name in enumerate(state_names(shape.n, "accurate"))]
            + [f"s_x0 = s_ex + p[{tau}]", f"s_y0 = s_ey + p[{tau + 1}]"] + list(coordinate_blocks["speeds"].lines))


def state_names(n: int, coordinates: str) -> tuple[str, ...]:
    """The integrator's state in the given coordinates: for "accurate", ex, ey in place of x0, y0
    and u, r in place of v, omega."""
    names = layout.state_names(n)
    return names if coordinates == "direct" else ("ex", "ey") + names[2:-2] + ("u", "r")


def rk_loop(coordinates: str) -> str:
    """``templates.RK_LOOP`` for the given state coordinates: the loop is the same text; for
    "accurate" every function it defines and the kernels it calls get the suffix "_accurate"."""
    suffix = COORDINATE_SUFFIX[coordinates]
    if not suffix:
        return templates.RK_LOOP
    names = re.findall(r"^def (\w+)\(", templates.RK_LOOP, flags=re.M) + ["_rhs", "_evaluate"]
    pattern = re.compile(r"(?<![\w.])(" + "|".join(map(re.escape, names)) + r")\(")
    return pattern.sub(lambda match: f"{match.group(1)}{suffix}(", templates.RK_LOOP)


# ----------------------------------------------------------------------------- module
@dataclass(frozen=True)
class GeneratedModule:
    name: str
    source: str
    op_counts: dict[str, int]


def generate(n: int, q: int, m: int, mdt: str = "exact") -> GeneratedModule:
    shape = Shape(n, q, m)
    name = module_name(n, q, m, mdt)
    kernels = term_kernels(mdt)
    blocks = _state_code(shape)
    per_coords = {coords: _coordinate_code(shape, coords) for coords in COORDINATE_SUFFIX}
    nb = shape.bodies
    offs = {f.name: f.offset for f in layout.param_fields(shape)}
    ops = {k.name: k.block.ops for k in kernels}
    ops.update({f"state:{k}": v.ops for k, v in {**blocks, **per_coords["direct"]}.items()})
    ops.update({f"state_accurate:{k}": v.ops for k, v in per_coords["accurate"].items()})
    names = layout.state_names(n)
    per_step = 4 * _ops_per_evaluation(shape, ops)

    header = [
        f"# Generated by {GENERATOR} (generator source hash {generator_hash()}). DO NOT EDIT.",
        f"# Regenerate with: ntrailer gen --n {n} --q {q} --m {m} --mdt {mdt}",
        f"# Inputs: n={n} trailers, q={q} ellipses, m={m} line segments, mdt={mdt}",
        "# Operation counts (SymPy count_ops after CSE):",
        *(f"#   {key}: {val}" for key, val in ops.items()),
        f"#   one evaluation of L, grad L and the rhs: {_ops_per_evaluation(shape, ops)}",
        f"#   one RK4 step (4 evaluations): {per_step}",
    ]
    src: list[str] = header + [
        '"""LbCS kernels for the standard n-trailer robot, one shape (see header)."""',
        "",
        "import numpy as np",
        "from math import cos, cosh, sin, sqrt, tanh",
        "from numba import njit",
        "",
        f"N_TRAILERS = {n}",
        f"N_ELLIPSES = {q}",
        f"N_LINES = {m}",
        f"MDT = {mdt!r}",
        f"STATE = {names!r}",
        f"STATE_ACCURATE = {state_names(n, 'accurate')!r}",
        f"PARAM_SIZE = {layout.param_size(shape)}",
        f"N_BARRIERS = {layout.barrier_count(shape)}",
        f"GENERATOR_HASH = {generator_hash()!r}",
        f"OP_COUNTS = {ops!r}",
        f"WORK_SIZE = {6 * nb}",
        f"TARGET_OFFSET = {offs['target']}",
        f"LIMITS_OFFSET = {offs['limits']}",
    ]
    src += templates.HELPERS.splitlines()
    for kernel in kernels:
        src += _emit_term_kernel(kernel)
    for coords, suffix in COORDINATE_SUFFIX.items():
        src += _emit_evaluate(shape, blocks, per_coords[coords], offs, suffix)
        src += _emit_rhs(shape, per_coords[coords], suffix)
        src += templates.PUBLIC_API.format(state_doc=", ".join(state_names(n, coords)), nx=len(names),
                                           suffix=suffix, coordinates=coords).splitlines()
    for coords in COORDINATE_SUFFIX:
        src += rk_loop(coords).splitlines()
    text = "\n".join(src).rstrip() + "\n"
    text = re.sub(r"[ \t]+\n", "\n", text)
    return GeneratedModule(name, text, ops)


def _ops_per_evaluation(shape: Shape, ops: dict[str, int]) -> int:
    nb, q, m = shape.bodies, shape.q, shape.m
    accumulate = 10  # per barrier: reciprocal, weight, 3 gradient updates
    per_body = q * (ops["_ellipse"] + 4 * accumulate) + m * (ops["_line"] + 4 * accumulate)
    per_body += ops["_walls"] + 8 * accumulate
    state = sum(v for k, v in ops.items() if k.startswith("state:"))  # direct coordinates
    return nb * per_body + state


def _emit_evaluate(shape: Shape, blocks: dict[str, Block], coord_blocks: dict[str, Block], offs: dict[str, int],
                   suffix: str) -> list[str]:
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    bpb = layout.barriers_per_body(shape)
    ind = "    "
    out = ["", "", JIT,
           f"def _evaluate{suffix}(x, p, grad, work, bar_out):",
           '    """L, grad L (into grad), smallest barrier and its index; barriers into bar_out if sized."""',
           "    store = bar_out.shape[0] > 0",
           "    minb = np.inf",
           "    argmin = -1"]
    out += [ind + line for line in _state_unpack(shape, coord_blocks)]
    out += [ind + "# body centres, eq (2)"] + [ind + line for line in blocks["poses"].lines]
    for i in range(nb):
        out.append(f"{ind}work[{2 * nb + i}] = s_theta{i}")
    out += [
        "    P = 0.0",
        f"    for i in range({nb}):",
        "        X = work[i]",
        f"        Y = work[{nb} + i]",
        f"        c = cos(work[{2 * nb} + i])",
        f"        s = sin(work[{2 * nb} + i])",
        f"        A = p[{offs['half_length']} + i]",
        f"        B = p[{offs['half_width']} + i]",
        "        gX = 0.0",
        "        gY = 0.0",
        "        gT = 0.0",
        f"        base = {2 + n} + i * {bpb}",
    ]

    def accumulate(k: int, idx: str, weight: str, pad: str) -> list[str]:
        return [f"{pad}bi = {idx}",
                f"{pad}if v{k} < minb or v{k} != v{k}:",
                f"{pad}    minb = v{k}",
                f"{pad}    argmin = bi",
                f"{pad}if store:",
                f"{pad}    bar_out[bi] = v{k}",
                f"{pad}wgt = {weight}",
                f"{pad}inv = 1.0 / v{k}",
                f"{pad}P += wgt * inv",
                f"{pad}kk = wgt * inv * inv",
                f"{pad}gX -= kk * dx{k}",
                f"{pad}gY -= kk * dy{k}",
                f"{pad}gT -= kk * dt{k}"]

    def unpack(kernel: str, count: int, call_args: str, pad: str) -> list[str]:
        names = ", ".join(f"v{k}, dx{k}, dy{k}, dt{k}" for k in range(count))
        return [f"{pad}({names}) = {kernel}({call_args})"]

    def obstacle_loop(var: str, count: int, field: str, names: tuple[str, ...], kernel: str, first: int,
                      weights: tuple[str, str]) -> list[str]:
        """Loop over one obstacle kind: its 4 barriers (sides j = 1, 2 short, then long) per row."""
        if not count:
            return []
        pad = " " * 12
        lines = [f"        for {var} in range({count}):"]
        lines += [f"{pad}{name} = p[{offs[field]} + 4 * {var}{f' + {c}' if c else ''}]" for c, name in enumerate(names)]
        lines += unpack(kernel, 4, f"X, Y, c, s, A, B, {', '.join(names)}", pad)
        for k in range(4):
            wname, j = (weights[0], k) if k < 2 else (weights[1], k - 2)
            offset = f"{first} + " if first else ""
            lines += accumulate(k, f"base + {offset}4 * {var} + {k}",
                                f"p[{offs[wname]} + (i * 2 + {j}) * {count} + {var}]", pad)
        return lines

    out += obstacle_loop("l", q, "ellipses", ("o1", "o2", "ea", "eb"), "_ellipse", 0, ("xi", "xi_star"))
    out += obstacle_loop("k", m, "lines", ("a1", "b1", "a2", "b2"), "_line", 4 * q, ("varsigma", "varsigma_star"))
    eta1, eta2 = f"p[{offs['workspace']}]", f"p[{offs['workspace'] + 1}]"
    out += unpack("_walls", 8, f"X, Y, c, s, A, B, {eta1}, {eta2}", "        ")
    for k in range(8):
        corner, star = divmod(k, 2)
        wname = "chi_star" if star else "chi"
        out += accumulate(k, f"base + {4 * q + 4 * m + k}", f"p[{offs[wname]} + i * 4 + {corner}]", "        ")
    out += [f"        work[{3 * nb} + i] = gX",
            f"        work[{4 * nb} + i] = gY",
            f"        work[{5 * nb} + i] = gT",
            "    # chain rule from body poses to the state (suffix sums over later bodies)"]
    out += [ind + line for line in blocks["chain"].lines]
    out += ["    dP_v = 0.0", "    dP_omega = 0.0",
            "    # artificial obstacles S1, S2, S_{2+i} (eqs 11-12)"]
    out += [ind + line for line in coord_blocks["s_terms"].lines]
    out += ["    # L = V + F P (eq 15) and its gradient"]
    out += [ind + line for line in coord_blocks["assemble"].lines]
    out += ["    return L, F, S0, S1, minb, argmin"]
    return out


def _emit_rhs(shape: Shape, blocks: dict[str, Block], suffix: str) -> list[str]:
    accurate = "speeds" in blocks
    names = state_names(shape.n, "accurate" if accurate else "direct")
    out = ["", "", JIT,
           f"def _rhs{suffix}(x, p, grad, work, dx, bar_out):",
           f'    """Closed loop x\' (eq 1 with 18) into dx; state order ({", ".join(names)}).',
           "",
           "    Returns L, L-dot, sigma1, sigma2 (v' and omega'), smallest barrier, its index.",
           '    """',
           f"    L, F, S0, S1, minb, argmin = _evaluate{suffix}(x, p, grad, work, bar_out)"]
    out += ["    " + line for line in _state_unpack(shape, blocks)]
    out += ["    " + line for line in blocks["kinematics"].lines]
    nx = len(names)
    if accurate:
        out += [f"    dx[{nx - 2}] = sigma1 / dv_du", f"    dx[{nx - 1}] = sigma2 / dw_dr"]
    else:
        out += [f"    dx[{nx - 2}] = sigma1", f"    dx[{nx - 1}] = sigma2"]
    out += ["    ldot = 0.0",
            f"    for k in range({nx}):",
            "        ldot += grad[k] * dx[k]",
            "    return L, ldot, sigma1, sigma2, minb, argmin"]
    return out


def write_source(name: str, source: str, directory: Path) -> Path:
    """Write a generated module's source as ``directory/name.py`` unless it is already there
    unchanged (static, moving-obstacle and several-train modules alike); returns its path."""
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"{name}.py"
    if not path.exists() or path.read_text() != source:
        tmp = path.with_suffix(".py.tmp")
        tmp.write_text(source)
        tmp.replace(path)  # atomic: a reader never sees half a module
    return path


def write_module(n: int, q: int, m: int, mdt: str, directory: Path) -> Path:
    """Write the module for a shape into ``directory``; returns its path."""
    gm = generate(n, q, m, mdt)
    return write_source(gm.name, gm.source, directory)
