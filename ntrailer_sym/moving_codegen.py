"""Code generation for moving obstacles: modules ``lbcs_n{N}_q{Q}_m{M}_{MDT}_moving.py``.

Same structure as ``codegen`` (whose output for static shapes this module never changes),
with time as a kernel input:

* the obstacle kernels return, besides each barrier and its d/d(X, Y, TH), its rate of
  change dB/dt when the obstacle translates with velocity (u1, u2): SymPy differentiates
  the barrier with the obstacle at o + u tau with respect to tau at tau = 0 (for minimiser
  clamp parameters with the parameters held fixed: envelope theorem, as for the gradient);
* ``_evaluate(x, t, p, mo, ...)`` places every obstacle at its written pose plus its
  displacement at t (``templates_moving._motion`` reads the knots in ``mo``) and returns
  dL/dt = F sum_k -w_k (dB_k/dt) / B_k^2 with L;
* ``_rhs`` adds the dL/dt compensation to the paper's controllers (``moving_model``) and
  returns L-dot = grad_x L . x' + dL/dt;
* the guarded RK loop evaluates every stage at its own time (``templates.rk_loop(templates.MOVING_LOOP)``).

Modules go to ``generated/moving/`` (``moving_kernels``).
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import sympy as sp

from . import codegen, layout, model, moving_model, templates, templates_moving
from .codegen import JIT, Block, TermKernel, cse_block
from .layout import Shape

GENERATOR = "ntrailer_sym.moving_codegen"
_SOURCES = ("moving_codegen.py", "moving_model.py", "templates_moving.py")
_HASH_AT_IMPORT = hashlib.sha256(
    (codegen.generator_hash() + "".join((Path(__file__).parent / name).read_text() for name in _SOURCES)).encode()
).hexdigest()[:16]


def generator_hash() -> str:
    """Hash of the static generator's hash and this generator's own sources."""
    return _HASH_AT_IMPORT


def module_name(n: int, q: int, m: int, mdt: str) -> str:
    return codegen.module_name(n, q, m, mdt) + "_moving"


class _PositivePart(sp.Function):
    """max(a, 0), printed as the helper ``_pos``."""

    nargs = 1


class _MovingPrinter(codegen.KernelPrinter):
    def _print_Function(self, expr: sp.Function) -> str:
        if isinstance(expr, _PositivePart):
            return f"_pos({self._print(expr.args[0])})"
        return super()._print_Function(expr)


_PRINTER = _MovingPrinter({"fully_qualified_modules": False, "standard": "python3"})


# ----------------------------------------------------------------------------- term kernels
def _local_kernel_t(name: str, doc: str, barriers: list[model.Barrier], body: model.BodySymbols,
                    extra_args: list[sp.Symbol], moves: dict[sp.Symbol, sp.Expr]) -> TermKernel:
    """Values, d/d(X, Y, TH) and d/dt of ``barriers``; ``moves`` maps each obstacle
    coordinate to its velocity symbol (the coordinate moves as coordinate + velocity tau)."""
    c, s = sp.symbols("c s", real=True)
    tau = sp.Symbol("tau", real=True)
    trig = {sp.cos(body.TH): c, sp.sin(body.TH): s}
    shift = {sym: sym + vel * tau for sym, vel in moves.items()}
    outputs: list[tuple[str, sp.Expr]] = []
    for k, barrier in enumerate(barriers):
        moved = barrier.subs(shift)
        if barrier.minimisers:
            derivs = [model.Barrier(sp.diff(barrier.core, var), barrier.params, True).expr
                      for var in (body.X, body.Y, body.TH)]
            rate = model.Barrier(sp.diff(moved.core, tau).subs(tau, 0), barrier.params, True).expr
        else:
            derivs = [sp.diff(barrier.expr, var) for var in (body.X, body.Y, body.TH)]
            rate = sp.diff(moved.expr, tau).subs(tau, 0)
        outputs.append((f"v{k}", barrier.expr.subs(trig)))
        for label, deriv in zip("xyt", derivs):
            outputs.append((f"d{label}{k}", deriv.subs(trig)))
        outputs.append((f"dw{k}", rate.subs(trig)))
    args = ("X", "Y", "c", "s", "A", "B", *(a.name for a in extra_args))
    return TermKernel(name, args, doc, len(barriers), cse_block(outputs, "t"))


def term_kernels(mdt: str) -> list[TermKernel]:
    body = model.body_symbols()
    o1, o2, a, b = sp.symbols("o1 o2 a b", real=True)
    a1, b1, a2, b2 = sp.symbols("a1 b1 a2 b2", real=True)
    u1, u2 = sp.symbols("u1 u2", real=True)
    both = codegen._both_sides
    ellipse = [*both(model.ellipse_side_parts(body, "short", mdt, o1, o2, a, b), body),
               *both(model.ellipse_side_parts(body, "long", mdt, o1, o2, a, b), body)]
    line = [*both(model.line_side_parts(body, "short", a1, b1, a2, b2), body),
            *both(model.line_side_parts(body, "long", a1, b1, a2, b2), body)]
    return [
        _local_kernel_t("_ellipse_t", f"W_i1l, W_i2l, W*_i1l, W*_i2l of one body vs ellipse l moving with velocity "
                        f"(u1, u2), mdt={mdt}", ellipse, body, [o1, o2, a, b, u1, u2], {o1: u1, o2: u2}),
        _local_kernel_t("_line_t", "R_i1k, R_i2k, R*_i1k, R*_i2k of one body vs segment k translating with "
                        "velocity (u1, u2)", line, body, [a1, b1, a2, b2, u1, u2],
                        {a1: u1, b1: u2, a2: u1, b2: u2}),
    ]


def _walls_kernel() -> TermKernel:
    """The static walls kernel (the workspace does not move)."""
    body = model.body_symbols()
    eta1, eta2 = sp.symbols("eta1 eta2", positive=True)
    walls: list[sp.Expr] = []
    for j in range(1, 5):
        walls.extend(model.wall_barriers(body, *model.corner_signs(j), eta1, eta2))
    return codegen._local_kernel("_walls", "U_ij, U*_ij for corners j = 1..4 (eq 14, floor(j/2))", walls, body,
                                 [eta1, eta2])


def _emit_term_kernel(kernel: TermKernel) -> list[str]:
    returns = ", ".join(f"v{k}, dx{k}, dy{k}, dt{k}, dw{k}" for k in range(kernel.count))
    out = ["", "", JIT[:-1] + ", inline='always')",
           f"def {kernel.name}({', '.join(kernel.args)}):",
           f'    """{kernel.doc}.',
           "",
           f"    Returns (value, d/dX, d/dY, d/dTH, d/dt) for each of the {kernel.count} barriers; "
           f"{kernel.block.ops} ops.",
           '    """']
    out += [f"    {line}" for line in kernel.block.lines]
    out.append(f"    return ({returns})")
    return out


def _compensation_block() -> Block:
    """sigma1, sigma2 plus the dL/dt compensation (moving_model.compensation), from SymPy."""
    v, w, F, S0, S1, Lt, kappa, eps, alpha1, alpha2, sigma1, sigma2 = sp.symbols(
        "s_v s_omega F S0 S1 Lt kappa eps alpha1 alpha2 sigma1 sigma2", real=True)
    D1 = 1 + alpha1 * F / S0**2
    D2 = 1 + alpha2 * F / S1**2
    c1, c2 = moving_model.compensation(Lt, v, w, D1, D2, kappa, eps, _PositivePart)
    names, exprs = ["sigma1c", "sigma2c"], [sigma1 + c1, sigma2 + c2]
    replacements, reduced = sp.cse(exprs, symbols=sp.numbered_symbols("m"), order="canonical")
    lines = [f"{sym.name} = {_PRINTER.doprint(val)}" for sym, val in replacements]
    lines += [f"{name} = {_PRINTER.doprint(val)}" for name, val in zip(names, reduced)]
    ops = sum(sp.count_ops(val) for _, val in replacements) + sum(sp.count_ops(e) for e in reduced)
    return Block(tuple(lines), int(ops))


# ----------------------------------------------------------------------------- module
def generate(n: int, q: int, m: int, mdt: str = "exact") -> codegen.GeneratedModule:
    shape = Shape(n, q, m)
    name = module_name(n, q, m, mdt)
    kernels = [*term_kernels(mdt), _walls_kernel()]
    blocks = {**codegen._state_code(shape), **codegen._coordinate_code(shape, "direct")}  # paper's state
    comp = _compensation_block()
    nb = shape.bodies
    offs = {f.name: f.offset for f in layout.param_fields(shape)}
    ops = {k.name: k.block.ops for k in kernels}
    ops.update({f"state:{k}": v.ops for k, v in blocks.items()})
    ops["state:compensation"] = comp.ops
    names = layout.state_names(n)
    header = [
        f"# Generated by {GENERATOR} (generator source hash {generator_hash()}). DO NOT EDIT.",
        f"# Regenerate with: ntrailer gen --moving --n {n} --q {q} --m {m} --mdt {mdt}",
        f"# Inputs: n={n} trailers, q={q} ellipses, m={m} line segments, mdt={mdt}, moving obstacles "
        "(time and the motion vector are kernel inputs)",
        "# Operation counts (SymPy count_ops after CSE):",
        *(f"#   {key}: {val}" for key, val in ops.items()),
    ]
    src: list[str] = header + [
        '"""LbCS kernels for the standard n-trailer robot among moving obstacles, one shape (see header)."""',
        "",
        "import numpy as np",
        "from math import cos, sin, sqrt",
        "from numba import njit",
        "",
        f"N_TRAILERS = {n}",
        f"N_ELLIPSES = {q}",
        f"N_LINES = {m}",
        f"MDT = {mdt!r}",
        "MOVING = True",
        f"STATE = {names!r}",
        f"PARAM_SIZE = {layout.param_size(shape)}",
        f"N_BARRIERS = {layout.barrier_count(shape)}",
        f"GENERATOR_HASH = {generator_hash()!r}",
        f"OP_COUNTS = {ops!r}",
        f"MOTION_BASE = {6 * nb}",
        f"WORK_SIZE = {6 * nb + 4 * (q + m)}",
    ]
    src += templates.HELPERS.splitlines()
    src += templates_moving.MOTION.splitlines()
    for kernel in kernels:
        src += _emit_term_kernel(kernel) if kernel.name != "_walls" else codegen._emit_term_kernel(kernel)
    src += _emit_evaluate(shape, blocks, offs)
    src += _emit_rhs(shape, blocks, comp, offs)
    src += templates_moving.PUBLIC_API.format(state_doc=", ".join(names), nx=len(names)).splitlines()
    src += templates.rk_loop(templates.MOVING_LOOP).splitlines()
    text = "\n".join(src).rstrip() + "\n"
    text = re.sub(r"[ \t]+\n", "\n", text)
    return codegen.GeneratedModule(name, text, ops)


def _emit_evaluate(shape: Shape, blocks: dict[str, Block], offs: dict[str, int]) -> list[str]:
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    bpb = layout.barriers_per_body(shape)
    ind = "    "
    out = ["", "", JIT,
           "def _evaluate(x, t, p, mo, grad, work, bar_out):",
           '    """L, grad L (into grad), smallest barrier and its index, dL/dt, with the obstacles at time t."""',
           "    store = bar_out.shape[0] > 0",
           "    minb = np.inf",
           "    argmin = -1",
           f"    _motion(t, mo, {q + m}, work, MOTION_BASE)"]
    out += [ind + line for line in codegen._state_unpack(shape, {})]
    out += [ind + "# body centres, eq (2)"] + [ind + line for line in blocks["poses"].lines]
    for i in range(nb):
        out.append(f"{ind}work[{2 * nb + i}] = s_theta{i}")
    out += [
        "    P = 0.0",
        "    Pt = 0.0",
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

    def accumulate(k: int, idx: str, weight: str, pad: str, timed: bool) -> list[str]:
        lines = [f"{pad}bi = {idx}",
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
        if timed:
            lines.append(f"{pad}Pt -= kk * dw{k}")
        return lines

    def obstacle_loop(var: str, count: int, field: str, first_obstacle: int, kernel: str, first: int,
                      weights: tuple[str, str]) -> list[str]:
        if not count:
            return []
        pad = " " * 12
        mot = f"MOTION_BASE + 4 * ({first_obstacle} + {var})" if first_obstacle else f"MOTION_BASE + 4 * {var}"
        lines = [f"        for {var} in range({count}):",
                 f"{pad}ox = work[{mot}]",
                 f"{pad}oy = work[{mot} + 1]",
                 f"{pad}u1 = work[{mot} + 2]",
                 f"{pad}u2 = work[{mot} + 3]"]
        row = f"p[{offs[field]} + 4 * {var}"
        if field == "ellipses":
            lines += [f"{pad}o1 = {row}] + ox", f"{pad}o2 = {row} + 1] + oy",
                      f"{pad}ea = {row} + 2]", f"{pad}eb = {row} + 3]"]
            call = "X, Y, c, s, A, B, o1, o2, ea, eb, u1, u2"
        else:
            lines += [f"{pad}a1 = {row}] + ox", f"{pad}b1 = {row} + 1] + oy",
                      f"{pad}a2 = {row} + 2] + ox", f"{pad}b2 = {row} + 3] + oy"]
            call = "X, Y, c, s, A, B, a1, b1, a2, b2, u1, u2"
        lines.append(f"{pad}({', '.join(f'v{k}, dx{k}, dy{k}, dt{k}, dw{k}' for k in range(4))}) = {kernel}({call})")
        for k in range(4):
            wname, j = (weights[0], k) if k < 2 else (weights[1], k - 2)
            offset = f"{first} + " if first else ""
            lines += accumulate(k, f"base + {offset}4 * {var} + {k}",
                                f"p[{offs[wname]} + (i * 2 + {j}) * {count} + {var}]", pad, True)
        return lines

    out += obstacle_loop("l", q, "ellipses", 0, "_ellipse_t", 0, ("xi", "xi_star"))
    out += obstacle_loop("k", m, "lines", q, "_line_t", 4 * q, ("varsigma", "varsigma_star"))
    eta1, eta2 = f"p[{offs['workspace']}]", f"p[{offs['workspace'] + 1}]"
    out.append(f"        ({', '.join(f'v{k}, dx{k}, dy{k}, dt{k}' for k in range(8))}) = "
               f"_walls(X, Y, c, s, A, B, {eta1}, {eta2})")
    for k in range(8):
        corner, star = divmod(k, 2)
        wname = "chi_star" if star else "chi"
        out += accumulate(k, f"base + {4 * q + 4 * m + k}", f"p[{offs[wname]} + i * 4 + {corner}]", "        ",
                          False)
    out += [f"        work[{3 * nb} + i] = gX",
            f"        work[{4 * nb} + i] = gY",
            f"        work[{5 * nb} + i] = gT",
            "    # chain rule from body poses to the state (suffix sums over later bodies)"]
    out += [ind + line for line in blocks["chain"].lines]
    out += ["    dP_v = 0.0", "    dP_omega = 0.0",
            "    # artificial obstacles S1, S2, S_{2+i} (eqs 11-12): no time dependence"]
    out += [ind + line for line in blocks["s_terms"].lines]
    out += ["    # L = V + F P (eq 15) and its gradient; dL/dt = F dP/dt (V and F do not depend on t)"]
    out += [ind + line for line in blocks["assemble"].lines]
    out += ["    return L, F, S0, S1, minb, argmin, F * Pt"]
    return out


def _emit_rhs(shape: Shape, blocks: dict[str, Block], comp: Block, offs: dict[str, int]) -> list[str]:
    names = layout.state_names(shape.n)
    nx = len(names)
    out = ["", "", JIT,
           "def _rhs(x, t, p, mo, grad, work, dx, bar_out):",
           f'    """Closed loop x\' at time t into dx; state order ({", ".join(names)}).',
           "",
           "    Returns L, L-dot = grad L . x' + dL/dt, sigma1, sigma2, smallest barrier, its index, dL/dt.",
           '    """',
           "    L, F, S0, S1, minb, argmin, Lt = _evaluate(x, t, p, mo, grad, work, bar_out)"]
    out += ["    " + line for line in codegen._state_unpack(shape, {})]
    out += ["    " + line for line in blocks["kinematics"].lines]
    out += ["    # dL/dt compensation (moving_model.compensation; kappa = 0: the paper's controllers)",
            "    kappa = mo[0]",
            "    eps = mo[1]",
            f"    alpha1 = p[{offs['alpha']}]",
            f"    alpha2 = p[{offs['alpha'] + 1}]"]
    out += ["    " + line for line in comp.lines]
    out += [f"    dx[{nx - 2}] = sigma1c", f"    dx[{nx - 1}] = sigma2c",
            "    ldot = Lt",
            f"    for k in range({nx}):",
            "        ldot += grad[k] * dx[k]",
            "    return L, ldot, sigma1c, sigma2c, minb, argmin, Lt"]
    return out


def write_module(n: int, q: int, m: int, mdt: str, directory: Path) -> Path:
    gm = generate(n, q, m, mdt)
    return codegen.write_source(gm.name, gm.source, directory)

