"""The unrolled O(n) parts of one train: body poses (2), the chain rule from body poses to the state,
the hitch and speed barriers, L = V + F P, the kinematics (1) and the controllers (18), with the
dL/dt compensation where obstacles move (``symbolic.timed``).
"""

from __future__ import annotations

from collections.abc import Callable

import sympy as sp

from .. import layout, symbolic
from ..layout import Shape
from ..symbolic import HALF
from .printer import Block, cse_block, pyexpr

# Coordinates of the integrator's state (layout.STATE_COORDINATES): "direct" is x itself, the
# paper's variables; "accurate" holds the tractor's offset from the target (ex, ey) = (x0 - tau1,
# y0 - tau2) and u, r with v = v_max tanh u, omega = omega_max tanh r, so that F and S1, S2
# (= v_max^2 / (2 cosh^2 u)) keep full relative precision however close the tractor gets to the
# target and |v| to v_max. The kernels of both are emitted; names of "accurate" end in "_accurate".
COORDINATE_SUFFIX = {"direct": "", "accurate": "_accurate"}


def state_symbols(shape: Shape) -> tuple[dict[str, sp.Symbol], list[sp.Symbol], list[sp.Symbol], Callable]:
    names = layout.state_names(shape.n)
    st = {name: sp.Symbol(f"s_{name}", real=True) for name in names}
    offs = {f.name: f.offset for f in layout.param_fields(shape)}
    thetas = [st[f"theta{i}"] for i in range(shape.bodies)]
    lengths = [sp.Symbol(f"p[{offs['lengths'] + i}]") for i in range(shape.bodies)]
    pname = lambda fname, k=0: sp.Symbol(f"p[{offs[fname] + k}]")  # noqa: E731
    return st, thetas, lengths, pname


def state_code(shape: Shape) -> dict[str, Block]:
    """Unrolled O(n) blocks shared by both speed coordinates: poses, chain rule."""
    n, nb = shape.n, shape.bodies
    st, thetas, lengths, _ = state_symbols(shape)
    x0, y0 = st["x0"], st["y0"]

    blocks: dict[str, Block] = {}
    poses = symbolic.body_poses(n, x0, y0, thetas, lengths)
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


def coordinate_code(shape: Shape, coordinates: str) -> dict[str, Block]:
    """Unrolled O(n) blocks that depend on the state coordinates: S terms, V/F, kinematics, controllers.

    In "accurate" coordinates the state holds ex, ey, u, r; block "speeds" gives v, omega and dv/du,
    d omega/dr (``symbolic.tanh_speed``); S1, S2 take their cancellation-free forms and F is written in
    ex, ey; everything else is written in x0, y0, v, omega as in "direct", with the chain rule
    dL/dex = dL/dx0, dL/du = dL/dv dv/du (gradient) and ex' = x0', u' = sigma1 / (dv/du) (rhs), so
    grad L . z' = grad_x L . x' term by term.
    """
    if coordinates not in COORDINATE_SUFFIX:
        raise ValueError(f"coordinates must be one of {tuple(COORDINATE_SUFFIX)}, got {coordinates!r}")
    accurate = coordinates == "accurate"
    n, nb = shape.n, shape.bodies
    names = layout.state_names(n)
    st, thetas, lengths, pname = state_symbols(shape)
    x0, y0, v, w = st["x0"], st["y0"], st["v"], st["omega"]
    blocks: dict[str, Block] = {}

    # Hitch barriers S_{2+i}, speed and turn-rate barriers S1, S2, with their gradients.
    v_max, w_max, th_max = pname("limits", 0), pname("limits", 1), pname("limits", 2)
    s_terms: list[tuple[sp.Expr, sp.Expr]] = [(pname("alpha", 0), HALF * (v_max**2 - v**2)),
                                              (pname("alpha", 1), HALF * (w_max**2 - w**2))]
    for i in range(1, nb):
        s_terms.append((pname("alpha", i + 1), HALF * (th_max**2 - (thetas[i] - thetas[i - 1]) ** 2)))
    s_lines: list[str] = []
    s_ops = 0
    chain_to_z: dict[str, sp.Symbol] = {}  # state name -> d(original)/d(state) factor
    if accurate:
        u, r = sp.Symbol("s_u", real=True), sp.Symbol("s_r", real=True)
        dv_du, dw_dr = sp.Symbol("dv_du", real=True), sp.Symbol("dw_dr", real=True)
        v_of_u, s_of_u, dvdu = symbolic.tanh_speed(u, v_max)
        w_of_r, s_of_r, dwdr = symbolic.tanh_speed(r, w_max)
        ch_u, ch_r = sp.Symbol("ch_u", positive=True), sp.Symbol("ch_r", positive=True)
        blocks["speeds"] = cse_block([("s_v", v_of_u), ("s_omega", w_of_r), ("ch_u", sp.cosh(u)), ("ch_r", sp.cosh(r)),
                                      ("dv_du", dvdu.subs(sp.cosh(u), ch_u)), ("dw_dr", dwdr.subs(sp.cosh(r), ch_r))],
                                     "h")
        # S = bound dv/du / 2 exactly (both are bound^2 sech^2 / 2), so the cosh is not evaluated twice
        accurate = {0: (s_of_u, HALF * v_max * dv_du, dvdu), 1: (s_of_r, HALF * w_max * dw_dr, dwdr)}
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
    F = HALF * (position["x0"] ** 2 + position["y0"] ** 2)
    V = F + HALF * (v**2 + w**2)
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
    a_field, b_field, updates = symbolic.drift_recursion(n, thetas, lengths, chains)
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


def state_unpack(shape: Shape, coordinate_blocks: dict[str, Block]) -> list[str]:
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


def compensation_block() -> Block:
    """sigma1c, sigma2c: sigma1, sigma2 plus the dL/dt compensation (``symbolic.compensation``)."""
    v, w, F, S0, S1, Lt, kappa, eps, alpha1, alpha2, sigma1, sigma2 = sp.symbols(
        "s_v s_omega F S0 S1 Lt kappa eps alpha1 alpha2 sigma1 sigma2", real=True)
    c1, c2 = symbolic.compensation(Lt, v, w, 1 + alpha1 * F / S0**2, 1 + alpha2 * F / S1**2, kappa, eps)
    return cse_block([("sigma1c", sigma1 + c1), ("sigma2c", sigma2 + c2)], "m")
