"""Code generation for several trains: modules ``lbcs_trains_n{N1}-{N2}-..._q{Q}_m{M}_{MDT}.py``.

The joint Lyapunov function is

    L = sum_a L_a(x_a) + sum_{a<b} (F_a + F_b) sum_{i in a, j in b} rho / D_ij,

with L_a each train's own L (eq. 15 with the errata; obstacles shared) and D_ij half the squared
exact distance between the protective rectangles of body i of train a and body j of train b.
For disjoint rectangles that distance is attained at a vertex of one against a side of the
other, so D_ij is the least of 32 vertex-side terms (1/2)|P - S(t*)|^2, each with its clamped
closest side parameter t*; SymPy derives one generic vertex-side term and its derivatives in
both poses (t* held fixed: it minimises the term, so by the envelope theorem this is exact);
at run time the least term is found by plain values and the SymPy kernel evaluates it.
Each train's controllers are eq. (18) applied to the joint
gradient with its own F_a, S1, S2, so L-dot = sum_a (-delta1_a v_a^2 - delta2_a omega_a^2).

The per-train parts are the static generator's own code (``codegen``), renamed per train; the
static generator's output is not changed.
"""

from __future__ import annotations

import hashlib
import re
from pathlib import Path

import sympy as sp

from . import codegen, layout, model, templates, templates_multi
from .codegen import JIT, TermKernel, cse_block
from .layout import Shape

GENERATOR = "ntrailer_sym.multi_codegen"
_SOURCES = ("multi_codegen.py", "templates_multi.py")
_HASH_AT_IMPORT = hashlib.sha256(
    (codegen.generator_hash() + "".join((Path(__file__).parent / name).read_text() for name in _SOURCES)).encode()
).hexdigest()[:16]
MAX_TRAINS = 8


def generator_hash() -> str:
    return _HASH_AT_IMPORT


def module_name(ns: tuple[int, ...], q: int, m: int, mdt: str) -> str:
    """Named by every train's n and the shared q, m; built from validated integers only."""
    if not 1 <= len(ns) <= MAX_TRAINS:
        raise ValueError(f"1 to {MAX_TRAINS} trains, got {len(ns)}")
    for n in ns:
        Shape(n, q, m)
    codegen.module_name(0, q, m, mdt)  # validates q, m, mdt
    return f"lbcs_trains_n{'-'.join(str(n) for n in ns)}_q{q}_m{m}_{mdt}"


def _vertex_side_kernel(kind: str) -> TermKernel:
    """(1/2)|vertex(lat, lon) of body 1 - closest point of side (kind, sgn) of body 2|^2 and its
    derivatives in (X1, Y1, TH1, X2, Y2, TH2)."""
    X1, Y1, TH1, X2, Y2, TH2 = sp.symbols("X1 Y1 TH1 X2 Y2 TH2", real=True)
    A1, B1, A2, B2 = sp.symbols("A1 B1 A2 B2", positive=True)
    lat, lon, sgn = sp.symbols("lat lon sgn", real=True)
    body1 = model.BodySymbols(X1, Y1, TH1, A1, B1, sp.Symbol("unused", real=True))
    body2 = model.BodySymbols(X2, Y2, TH2, A2, B2, sgn)
    px, py = model.corner_point(body1, lat, lon)
    s0x, s0y, dx, dy, dd = model._side(body2, kind)
    t = sp.Symbol("tt", real=True)
    core = model.HALF * ((px - s0x - t * dx) ** 2 + (py - s0y - t * dy) ** 2)
    param = model.clamp(((px - s0x) * dx + (py - s0y) * dy) / dd, -model.HALF, model.HALF)
    barrier = model.Barrier(core, ((t, param),), minimisers=True)
    c1, s1, c2, s2 = sp.symbols("c1 s1 c2 s2", real=True)
    trig = {sp.cos(TH1): c1, sp.sin(TH1): s1, sp.cos(TH2): c2, sp.sin(TH2): s2}
    outputs = [("v", barrier.expr.subs(trig))]
    for k, var in enumerate((X1, Y1, TH1, X2, Y2, TH2)):
        outputs.append((f"d{k}", model.Barrier(sp.diff(core, var), barrier.params, True).expr.subs(trig)))
    args = ("X1", "Y1", "c1", "s1", "A1", "B1", "X2", "Y2", "c2", "s2", "A2", "B2", "lat", "lon", "sgn")
    return TermKernel(f"_vs_{kind}", args, f"vertex (lat, lon) of body 1 vs {kind} side sgn of body 2", 1,
                      cse_block(outputs, "w"))


def _emit_vs(kernel: TermKernel) -> list[str]:
    out = ["", "", JIT[:-1] + ", inline='always')", f"def {kernel.name}({', '.join(kernel.args)}):",
           f'    """Half squared distance, {kernel.doc}, and d/d(X1, Y1, TH1, X2, Y2, TH2); {kernel.block.ops} ops."""']
    out += [f"    {line}" for line in kernel.block.lines]
    out.append("    return v, d0, d1, d2, d3, d4, d5")
    return out


def _rename(lines: list[str], old: str, new: str) -> list[str]:
    return [line.replace(f"def {old}(", f"def {new}(") for line in lines]


def generate(ns: tuple[int, ...], q: int, m: int, mdt: str = "exact") -> codegen.GeneratedModule:
    ns = tuple(int(n) for n in ns)
    name = module_name(ns, q, m, mdt)
    shapes = [Shape(n, q, m) for n in ns]
    kernels = codegen.term_kernels(mdt)
    vs = [_vertex_side_kernel("short"), _vertex_side_kernel("long")]
    ops = {k.name: k.block.ops for k in kernels} | {k.name: k.block.ops for k in vs}
    T = len(ns)
    xo = [0]
    po = [0]
    wo = [0]
    bo = [0]
    for sh in shapes:
        xo.append(xo[-1] + sh.state_size)
        po.append(po[-1] + layout.param_size(sh))
        wo.append(wo[-1] + 6 * sh.bodies)
        bo.append(bo[-1] + layout.barrier_count(sh))
    pair_work = wo[-1]  # per train: 6 nb more, pose gradients of the inter-train terms
    fs_work = pair_work + wo[-1]  # per train: F, S1, S2
    scratch = fs_work + 3 * T  # 40: the sides of one body pair (templates_multi._pair)
    work_size = scratch + 40
    pairs = [(a, b) for a in range(T) for b in range(a + 1, T)]
    pair_base = []
    count = bo[-1]
    for a, b in pairs:
        pair_base.append(count)
        count += shapes[a].bodies * shapes[b].bodies
    header = [
        f"# Generated by {GENERATOR} (generator source hash {generator_hash()}). DO NOT EDIT.",
        f"# Regenerate with: ntrailer gen --trains {','.join(map(str, ns))} --q {q} --m {m} --mdt {mdt}",
        f"# Inputs: {T} trains with n = {', '.join(map(str, ns))} trailers, q={q} ellipses, m={m} line segments "
        f"(shared), mdt={mdt}",
        "# Operation counts (SymPy count_ops after CSE):",
        *(f"#   {key}: {val}" for key, val in ops.items()),
    ]
    src = header + [
        '"""LbCS kernels for several standard n-trailer robots in one workspace (see header)."""',
        "",
        "import numpy as np",
        "from math import cos, sin, sqrt",
        "from numba import njit",
        "",
        f"TRAINS = {ns!r}",
        f"N_ELLIPSES = {q}",
        f"N_LINES = {m}",
        f"MDT = {mdt!r}",
        f"STATE_OFFSETS = {tuple(xo)!r}",
        f"PARAM_OFFSETS = {tuple(po)!r}",
        f"BARRIER_OFFSETS = {tuple(bo)!r}",
        f"PAIRS = {tuple(pairs)!r}",
        f"PAIR_BARRIER_OFFSETS = {tuple(pair_base)!r}",
        f"STATE_SIZE = {xo[-1]}",
        f"PARAM_SIZE = {po[-1] + 1}",
        f"N_BARRIERS = {count}",
        f"GENERATOR_HASH = {generator_hash()!r}",
        f"OP_COUNTS = {ops!r}",
        f"WORK_SIZE = {work_size}",
    ]
    src += templates.HELPERS.splitlines()
    for kernel in kernels:
        src += codegen._emit_term_kernel(kernel)
    for kernel in vs:
        src += _emit_vs(kernel)
    src += templates_multi.PAIR.splitlines()
    for a, sh in enumerate(shapes):
        blocks = {**codegen._state_code(sh), **codegen._coordinate_code(sh, "direct")}  # paper's state
        offs = {f.name: f.offset for f in layout.param_fields(sh)}
        src += _rename(codegen._emit_evaluate(sh, blocks, blocks, offs, ""), "_evaluate", f"_evaluate_t{a}")
        src += _emit_chain(a, sh, blocks)
        src += _emit_kin(a, sh, blocks)
    src += _emit_joint(shapes, xo, po, wo, bo, pairs, pair_base, pair_work, fs_work, scratch)
    src += templates_multi.PUBLIC_API.format(nx=xo[-1]).splitlines()
    src += templates.rk_loop(templates.TRAINS_LOOP).splitlines()
    text = "\n".join(src).rstrip() + "\n"
    text = re.sub(r"[ \t]+\n", "\n", text)
    return codegen.GeneratedModule(name, text, ops)


def _emit_chain(a: int, sh: Shape, blocks) -> list[str]:  # noqa: ANN001
    names = layout.state_names(sh.n)
    out = ["", "", JIT, f"def _chain_t{a}(x, p, work, scale, grad):",
           "    \"\"\"grad += scale * (chain rule of the pose gradients in work[3nb:6nb] to this train's state).\"\"\""]
    out += ["    " + line for line in codegen._state_unpack(sh, {})]
    out += ["    " + line for line in blocks["chain"].lines]
    for k, nm in enumerate(names[:-2]):
        out.append(f"    grad[{k}] += scale * dP_{nm}")
    return out


def _emit_kin(a: int, sh: Shape, blocks) -> list[str]:  # noqa: ANN001
    nx = sh.state_size
    out = ["", "", JIT, f"def _kin_t{a}(x, p, grad, F, S0, S1, dx):",
           "    \"\"\"Kinematics (1) and controllers (18) of this train from the joint gradient.\"\"\""]
    out += ["    " + line for line in codegen._state_unpack(sh, {})]
    out += ["    " + line for line in blocks["kinematics"].lines]
    out += [f"    dx[{nx - 2}] = sigma1", f"    dx[{nx - 1}] = sigma2", "    return sigma1, sigma2"]
    return out


def _emit_joint(shapes, xo, po, wo, bo, pairs, pair_base, pair_work, fs_work, scratch) -> list[str]:  # noqa: ANN001
    T = len(shapes)
    rho = f"p[{po[-1]}]"
    out = ["", "", JIT, "def _evaluate(x, p, grad, work, bar_out):",
           '    """Joint L, grad L (into grad), smallest barrier and its index (barriers into bar_out if sized)."""',
           "    store = bar_out.shape[0] > 0",
           "    minb = np.inf",
           "    argmin = -1",
           "    L = 0.0"]
    for a in range(len(shapes)):
        xs, ps, ws = f"{xo[a]}:{xo[a + 1]}", f"{po[a]}:{po[a + 1]}", f"{wo[a]}:{wo[a + 1]}"
        bslice = f"bar_out[{bo[a]}:{bo[a + 1]}] if store else bar_out[0:0]"
        out += [f"    La, Fa, S0a, S1a, mba, ama = _evaluate_t{a}(x[{xs}], p[{ps}], grad[{xs}], work[{ws}], {bslice})",
                "    L += La",
                f"    work[{fs_work + 3 * a}] = Fa",
                f"    work[{fs_work + 3 * a + 1}] = S0a",
                f"    work[{fs_work + 3 * a + 2}] = S1a",
                "    if mba < minb or mba != mba:",
                "        minb = mba",
                f"        argmin = {bo[a]} + ama",
                f"    for k in range({pair_work + wo[a]}, {pair_work + wo[a + 1]}):",
                "        work[k] = 0.0"]
    for (a, b), base in zip(pairs, pair_base):
        na, nb_ = shapes[a].bodies, shapes[b].bodies
        ha = layout.field(shapes[a], "half_length").offset + po[a]
        wa = layout.field(shapes[a], "half_width").offset + po[a]
        hb = layout.field(shapes[b], "half_length").offset + po[b]
        wb = layout.field(shapes[b], "half_width").offset + po[b]
        ta = layout.field(shapes[a], "target").offset + po[a]
        tb = layout.field(shapes[b], "target").offset + po[b]
        ga, gb = pair_work + wo[a], pair_work + wo[b]
        out += [f"    # trains {a} and {b}: (F_{a} + F_{b}) sum_ij rho / D_ij",
                "    Q = 0.0",
                f"    Fsum = work[{fs_work + 3 * a}] + work[{fs_work + 3 * b}]",
                f"    for i in range({na}):",
                f"        X1 = work[{wo[a]} + i]",
                f"        Y1 = work[{wo[a] + na} + i]",
                f"        c1 = cos(work[{wo[a] + 2 * na} + i])",
                f"        s1 = sin(work[{wo[a] + 2 * na} + i])",
                f"        A1 = p[{ha} + i]",
                f"        B1 = p[{wa} + i]",
                f"        for j in range({nb_}):",
                f"            X2 = work[{wo[b]} + j]",
                f"            Y2 = work[{wo[b] + nb_} + j]",
                f"            c2 = cos(work[{wo[b] + 2 * nb_} + j])",
                f"            s2 = sin(work[{wo[b] + 2 * nb_} + j])",
                f"            A2 = p[{hb} + j]",
                f"            B2 = p[{wb} + j]",
                f"            D, d0, d1, d2, d3, d4, d5 = _pair(X1, Y1, c1, s1, A1, B1, X2, Y2, c2, s2, A2, B2, "
                f"work[{scratch}:{scratch + 40}])",
                f"            bi = {base} + i * {nb_} + j",
                "            if D < minb or D != D:",
                "                minb = D",
                "                argmin = bi",
                "            if store:",
                "                bar_out[bi] = D",
                "            inv = 1.0 / D",
                f"            Q += {rho} * inv",
                f"            kk = Fsum * {rho} * inv * inv",
                f"            work[{ga + 3 * na} + i] -= kk * d0",
                f"            work[{ga + 4 * na} + i] -= kk * d1",
                f"            work[{ga + 5 * na} + i] -= kk * d2",
                f"            work[{gb + 3 * nb_} + j] -= kk * d3",
                f"            work[{gb + 4 * nb_} + j] -= kk * d4",
                f"            work[{gb + 5 * nb_} + j] -= kk * d5",
                "    L += Fsum * Q",
                f"    grad[{xo[a]}] += (x[{xo[a]}] - p[{ta}]) * Q",
                f"    grad[{xo[a] + 1}] += (x[{xo[a] + 1}] - p[{ta + 1}]) * Q",
                f"    grad[{xo[b]}] += (x[{xo[b]}] - p[{tb}]) * Q",
                f"    grad[{xo[b] + 1}] += (x[{xo[b] + 1}] - p[{tb + 1}]) * Q"]
    out.append("    # chain rule of the inter-train pose gradients to each train's state")
    for a in range(T):
        if T > 1:
            out.append(f"    _chain_t{a}(x[{xo[a]}:{xo[a + 1]}], p[{po[a]}:{po[a + 1]}], "
                       f"work[{pair_work + wo[a]}:{pair_work + wo[a + 1]}], 1.0, grad[{xo[a]}:{xo[a + 1]}])")
    out.append("    return L, minb, argmin")
    out += ["", "", JIT, "def _rhs(x, p, grad, work, dx, bar_out):",
            '    """Closed loop of every train into dx; returns L, L-dot, smallest barrier, its index."""',
            "    L, minb, argmin = _evaluate(x, p, grad, work, bar_out)"]
    for a in range(T):
        out.append(f"    _kin_t{a}(x[{xo[a]}:{xo[a + 1]}], p[{po[a]}:{po[a + 1]}], grad[{xo[a]}:{xo[a + 1]}], "
                   f"work[{fs_work + 3 * a}], work[{fs_work + 3 * a + 1}], work[{fs_work + 3 * a + 2}], "
                   f"dx[{xo[a]}:{xo[a + 1]}])")
    out += ["    ldot = 0.0", f"    for k in range({xo[-1]}):", "        ldot += grad[k] * dx[k]",
            "    return L, ldot, minb, argmin"]
    return out
