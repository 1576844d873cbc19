"""Derivation check for several trains (``ntrailer check --trains N1,N2,...``).

At random admissible joint states of random scenes (obstacles shared, trains often placed close
together), the generated module is compared with an independent composition of the joint L:
each train's L_a from SymPy (``model.build_system``, lambdified) plus the inter-train terms
(F_a + F_b) rho / D_ij with D_ij = d_ij^2 / 2 and d_ij the true rectangle distance from
``geometry.rectangle_rectangle_clearance_many`` (numpy, shapely-checked in the tests). Checked:
L (1e-9), every inter-train barrier D_ij (1e-9), the gradient against SymPy's per-train gradients
plus central differences of the geometric inter-train part (1e-5), the gradient against central differences of the
generated L (1e-5), and L-dot = sum_a (-delta1_a v_a^2 - delta2_a omega_a^2) (1e-9).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import check, geometry, kernels, layout, model
from .layout import Shape
from .variant import Variant


@dataclass(frozen=True)
class MultiCheckReport:
    trains: tuple[int, ...]
    q: int
    m: int
    mdt: str
    states: int
    max_rel_L: float
    max_rel_pair_barrier: float
    max_rel_grad_independent: float
    max_rel_grad_fd: float
    max_rel_ldot: float
    smallest_pair_distance: float
    seconds: float

    def passed(self, tol: float = 1e-9, tol_fd: float = 1e-5) -> bool:
        return (self.max_rel_L <= tol and self.max_rel_pair_barrier <= tol and self.max_rel_ldot <= tol
                and self.max_rel_grad_independent <= tol_fd and self.max_rel_grad_fd <= tol_fd)


class _Scene:
    def __init__(self, ns: tuple[int, ...], q: int, m: int, rng: np.random.Generator, rho: float) -> None:
        self.shapes = [Shape(n, q, m) for n in ns]
        first = check.random_params(self.shapes[0], rng)
        self.ps = []
        for sh in self.shapes:
            p = check.random_params(sh, rng)
            for name in ("ellipses", "lines", "workspace"):  # shared by every train
                f0, f = layout.field(self.shapes[0], name), layout.field(sh, name)
                p[f.offset: f.offset + f.size] = first[f0.offset: f0.offset + f0.size]
            self.ps.append(p)
        self.rho = rho
        sizes = [sh.state_size for sh in self.shapes]
        self.xo = np.concatenate([[0], np.cumsum(sizes)]).astype(int)

    @property
    def p(self) -> np.ndarray:
        return np.concatenate([*self.ps, [self.rho]])

    def part(self, x: np.ndarray, a: int) -> np.ndarray:
        return x[self.xo[a]: self.xo[a + 1]]

    def corners(self, x: np.ndarray, a: int) -> np.ndarray:
        sh, p = self.shapes[a], self.ps[a]
        f = lambda name: p[layout.field(sh, name).offset:][: layout.field(sh, name).size]  # noqa: E731
        return geometry.body_rectangles(self.part(x, a), f("lengths"), f("half_length"), f("half_width"))

    def F(self, x: np.ndarray, a: int) -> float:
        tf = layout.field(self.shapes[a], "target")
        tx, ty = self.ps[a][tf.offset: tf.offset + 2]
        xa = self.part(x, a)
        return 0.5 * ((xa[0] - tx) ** 2 + (xa[1] - ty) ** 2)

    def pair_distances(self, x: np.ndarray, a: int, b: int) -> np.ndarray:
        return geometry.rectangle_rectangle_clearance_many(self.corners(x, a)[:, None], self.corners(x, b)[None])

    def pair_part(self, x: np.ndarray) -> float:
        total = 0.0
        for a in range(len(self.shapes)):
            for b in range(a + 1, len(self.shapes)):
                d = self.pair_distances(x, a, b)
                total += (self.F(x, a) + self.F(x, b)) * float(np.sum(self.rho / (0.5 * d**2)))
        return total


def run_check(ns: tuple[int, ...], q: int, m: int, mdt: str = "exact", *, states: int = 10, seed: int = 0,
              directory: Path | None = None) -> MultiCheckReport:
    start = time.perf_counter()
    ns = tuple(ns)
    module = kernels.load(Variant(ns, q, m, mdt), directory=directory)
    systems = {n: model.build_system(n, q, m, mdt) for n in set(ns)}
    lam = {n: model.lambdify_system(s, [s.lyapunov, *s.gradient]) for n, s in systems.items()}
    rng = np.random.default_rng(seed)
    worst = dict(L=0.0, D=0.0, gi=0.0, fd=0.0, ldot=0.0)
    smallest = np.inf
    for _ in range(states):
        scene = _Scene(ns, q, m, rng, rho=float(rng.uniform(0.005, 0.2)))
        p = scene.p
        x = _admissible(module, scene, p, rng)
        L, grad = module.lyapunov(x, p), module.gradient(x, p)
        parts = [np.array(lam[sh.n](scene.part(x, a), scene.ps[a]), dtype=float) for a, sh in enumerate(scene.shapes)]
        L_ind = sum(part[0] for part in parts) + scene.pair_part(x)
        worst["L"] = max(worst["L"], abs(L - L_ind) / abs(L_ind))
        bars = module.barriers(x, p)
        for (a, b), base in zip(module.PAIRS, module.PAIR_BARRIER_OFFSETS):
            d = scene.pair_distances(x, a, b).ravel()
            smallest = min(smallest, float(d.min()))
            D = bars[base: base + d.size]
            worst["D"] = max(worst["D"], float(np.max(np.abs(D - 0.5 * d**2) / (0.5 * d**2))))
        grad_ind = np.concatenate([part[1:] for part in parts])
        fd_gen = np.empty_like(grad)
        for k in range(len(x)):
            h = 1e-6 * max(1.0, abs(x[k]))
            xp, xm = x.copy(), x.copy()
            xp[k] += h
            xm[k] -= h
            grad_ind[k] += (scene.pair_part(xp) - scene.pair_part(xm)) / (2 * h)
            fd_gen[k] = (module.lyapunov(xp, p) - module.lyapunov(xm, p)) / (2 * h)
        scale = max(float(np.max(np.abs(grad_ind))), 1e-300)
        worst["gi"] = max(worst["gi"], float(np.max(np.abs(grad - grad_ind))) / scale)
        worst["fd"] = max(worst["fd"], float(np.max(np.abs(grad - fd_gen))) / scale)
        ldot = module.evaluate(x, p)[1]
        target = 0.0
        for a, sh in enumerate(scene.shapes):
            dl = layout.field(sh, "delta")
            xa = scene.part(x, a)
            target += -scene.ps[a][dl.offset] * xa[-2] ** 2 - scene.ps[a][dl.offset + 1] * xa[-1] ** 2
        worst["ldot"] = max(worst["ldot"], abs(ldot - target) / max(abs(target), 1.0))
    return MultiCheckReport(ns, q, m, mdt, states, worst["L"], worst["D"], worst["gi"], worst["fd"], worst["ldot"],
                            smallest, time.perf_counter() - start)


def _admissible(module, scene: _Scene, p: np.ndarray, rng: np.random.Generator, tries: int = 20_000) -> np.ndarray:  # noqa: ANN001
    for _ in range(tries):
        parts = []
        anchor = rng.uniform(-30, 30, 2)
        for a, sh in enumerate(scene.shapes):
            lim = layout.field(sh, "limits")
            v_max, w_max, th_max = scene.ps[a][lim.offset: lim.offset + 3]
            heading = rng.uniform(-np.pi, np.pi)
            thetas = heading + np.concatenate([[0.0], np.cumsum(rng.uniform(-0.8, 0.8, sh.n) * th_max)])
            centre = anchor + rng.uniform(-12, 12, 2)  # trains close together: the pair terms matter
            parts.append(np.concatenate([centre, thetas, [rng.uniform(-0.9, 0.9) * v_max,
                                                          rng.uniform(-0.9, 0.9) * w_max]]))
        x = np.concatenate(parts)
        apart = all(np.min(scene.pair_distances(x, a, b)) > 0.0
                    for a in range(len(parts)) for b in range(a + 1, len(parts)))
        if apart and module.evaluate(x, p)[2] > 1e-3:
            return x
    raise RuntimeError("no admissible joint state found")
