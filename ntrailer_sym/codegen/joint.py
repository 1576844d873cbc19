"""The joint ``_evaluate`` and ``_rhs`` of a several-trains module (docs/trains.md).

    L = sum_a L_a(x_a, t) + sum_{a<b} (F_a + F_b) sum_{i in a, j in b} rho / D_ij

Each train's own L_a comes from its ``_evaluate_t{a}``; D_ij from ``_pair`` (the least of the 32
vertex-side terms, SymPy-derived kernels); the pose gradients of the inter-train terms go through
each train's ``_chain_t{a}``; each train's controllers from ``_kin_t{a}`` (with moving obstacles
compensating its own dL_a/dt, so L-dot is the sum of the one-train identities).
"""

from __future__ import annotations

from dataclasses import dataclass

from .. import layout
from ..layout import Shape
from .printer import JIT
from .train import evaluate_work


@dataclass(frozen=True)
class JointLayout:
    """Where each train's slices of x, p, work and the barriers are (``offsets``), and the pairs."""

    shapes: tuple[Shape, ...]
    timed: bool

    def _offsets(self, size) -> tuple[int, ...]:  # noqa: ANN001
        out = [0]
        for sh in self.shapes:
            out.append(out[-1] + size(sh))
        return tuple(out)

    @property
    def xo(self) -> tuple[int, ...]:
        return self._offsets(lambda sh: sh.state_size)

    @property
    def po(self) -> tuple[int, ...]:
        return self._offsets(layout.param_size)

    @property
    def wo(self) -> tuple[int, ...]:
        return self._offsets(lambda sh: evaluate_work(sh, self.timed)["size"])

    @property
    def bo(self) -> tuple[int, ...]:
        return self._offsets(layout.barrier_count)

    @property
    def pairs(self) -> tuple[tuple[int, int], ...]:
        T = len(self.shapes)
        return tuple((a, b) for a in range(T) for b in range(a + 1, T))

    @property
    def pair_base(self) -> tuple[int, ...]:
        out, count = [], self.bo[-1]
        for a, b in self.pairs:
            out.append(count)
            count += self.shapes[a].bodies * self.shapes[b].bodies
        return tuple(out)

    @property
    def barrier_count(self) -> int:
        return self.bo[-1] + sum(self.shapes[a].bodies * self.shapes[b].bodies for a, b in self.pairs)

    @property
    def pair_work(self) -> int:  # per train: 6 nb more, pose gradients of the inter-train terms
        return self.wo[-1]

    @property
    def fs_work(self) -> int:  # per train: F, S1, S2, dL_a/dt
        return self.pair_work + self.wo[-1]

    @property
    def scratch(self) -> int:  # 40: the sides of one body pair (templates._pair)
        return self.fs_work + 4 * len(self.shapes)

    @property
    def work_size(self) -> int:
        return self.scratch + 40


def emit_joint(jl: JointLayout) -> list[str]:
    shapes, xo, po, wo, bo = jl.shapes, jl.xo, jl.po, jl.wo, jl.bo
    pair_work, fs_work, scratch, timed = jl.pair_work, jl.fs_work, jl.scratch, jl.timed
    T = len(shapes)
    rho = f"p[{po[-1]}]"
    data = "x, t, p, mo" if timed else "x, p"
    out = ["", "", JIT, f"def _evaluate({data}, grad, work, bar_out):",
           '    """Joint L, grad L (into grad), smallest barrier and its index (barriers into bar_out if sized)'
           + ('; dL/dt = sum_a dL_a/dt."""' if timed else '."""'),
           "    store = bar_out.shape[0] > 0",
           "    minb = np.inf",
           "    argmin = -1",
           "    L = 0.0"] + (["    Lt = 0.0"] if timed else [])
    for a in range(T):
        xs, ps, ws = f"{xo[a]}:{xo[a + 1]}", f"{po[a]}:{po[a + 1]}", f"{wo[a]}:{wo[a + 1]}"
        bslice = f"bar_out[{bo[a]}:{bo[a + 1]}] if store else bar_out[0:0]"
        fs = fs_work + 4 * a
        if timed:
            out += [f"    La, Fa, S0a, S1a, mba, ama, Lta = _evaluate_t{a}(x[{xs}], t, p[{ps}], mo, grad[{xs}], "
                    f"work[{ws}], {bslice})", "    Lt += Lta", f"    work[{fs + 3}] = Lta"]
        else:
            out += [f"    La, Fa, S0a, S1a, mba, ama = _evaluate_t{a}(x[{xs}], p[{ps}], grad[{xs}], work[{ws}], "
                    f"{bslice})"]
        out += ["    L += La",
                f"    work[{fs}] = Fa",
                f"    work[{fs + 1}] = S0a",
                f"    work[{fs + 2}] = S1a",
                "    if mba < minb or mba != mba:",
                "        minb = mba",
                f"        argmin = {bo[a]} + ama",
                f"    for k in range({pair_work + wo[a]}, {pair_work + wo[a + 1]}):",
                "        work[k] = 0.0"]
    for (a, b), base in zip(jl.pairs, jl.pair_base):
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
                f"    Fsum = work[{fs_work + 4 * a}] + work[{fs_work + 4 * b}]",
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
    out.append("    return L, minb, argmin, Lt" if timed else "    return L, minb, argmin")
    out += ["", "", JIT, f"def _rhs({data}, grad, work, dx, bar_out):",
            '    """Closed loop of every train into dx; returns L, L-dot, smallest barrier, its index'
            + (', dL/dt."""' if timed else '."""')]
    out.append(f"    L, minb, argmin, Lt = _evaluate({data}, grad, work, bar_out)" if timed else
               f"    L, minb, argmin = _evaluate({data}, grad, work, bar_out)")
    for a in range(T):
        fs = fs_work + 4 * a
        extra = f"work[{fs + 3}], mo[0], mo[1], " if timed else ""
        out.append(f"    _kin_t{a}(x[{xo[a]}:{xo[a + 1]}], p[{po[a]}:{po[a + 1]}], grad[{xo[a]}:{xo[a + 1]}], "
                   f"work[{fs}], work[{fs + 1}], work[{fs + 2}], {extra}dx[{xo[a]}:{xo[a + 1]}])")
    out += ["    ldot = Lt" if timed else "    ldot = 0.0", f"    for k in range({xo[-1]}):",
            "        ldot += grad[k] * dx[k]",
            "    return L, ldot, minb, argmin, Lt" if timed else "    return L, ldot, minb, argmin"]
    return out
