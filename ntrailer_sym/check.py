"""Derivation check of any variant: generated kernels vs SymPy, finite differences, the L-dot identity.

At random admissible states (every barrier > 0) of random but plausible scenes, obstacles moving
(constant velocity or random timed waypoints) where the variant is timed, several trains placed
close together where it has several, the generated module is compared with an independent build:

* each train's L_a(x_a, t) from SymPy (``symbolic.TimedSystem``: the static L with every obstacle
  at c + u t; u = 0 for a static scene), lambdified with its exact gradient and dL_a/dt. The
  obstacles' poses and velocities at t come from ``scenario.motion.displacement`` / ``velocity``
  (numpy.interp), not from the kernels' knot scan;
* the inter-train terms (F_a + F_b) rho / D_ij with D_ij = d_ij^2 / 2, d_ij the rectangle distance
  of ``geometry.rectangle_rectangle_clearance_many`` (separating axes and exact segment
  distances), their gradient by central differences (so the joint gradient is checked to 1e-5, the rest to 1e-9);
* central finite differences of the generated L in x (and in t);
* L-dot against the sum over trains of the one-train identity (``symbolic.derived_ldot``), with
  SymPy's dL_a/dt: -delta1 v^2 - delta2 omega^2 for a static scene.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from types import ModuleType

import numpy as np
import sympy as sp

from . import geometry, kernels, layout, symbolic
from .layout import Shape
from .scenario import motion as moving
from .variant import Variant

LDOT_TOL = 1e-9


def ldot_deviation(ldot, target):  # noqa: ANN001, ANN201 - scalars or arrays
    """|L-dot - target| / max(|target|, 1): the relative error where |target| >= 1 and the
    absolute error below (the target -delta1 v^2 - delta2 omega^2 is 0 at rest, where no
    relative error exists). ``ntrailer check`` and the run summaries both use this measure."""
    return np.abs(ldot - target) / np.maximum(np.abs(target), 1.0)


@dataclass(frozen=True)
class CheckRow:
    label: str
    value: float  # the largest error over the states
    tol: float
    relative: bool = True  # relative error (to the larger of the value and 1 where stated), else absolute


@dataclass(frozen=True)
class CheckReport:
    variant: Variant
    states: int
    rows: tuple[CheckRow, ...]
    seconds: float
    smallest_pair_distance: float = float("nan")  # several trains: how close they came

    def passed(self) -> bool:
        return self.states >= 1 and all(row.value <= row.tol for row in self.rows)  # NaN fails

    def value(self, label: str) -> float:
        """The error of the row whose label starts with ``label``."""
        return next(row.value for row in self.rows if row.label.startswith(label))


def random_params(shape: Shape, rng: np.random.Generator) -> np.ndarray:
    """A plausible scene: Table 1 robot, obstacles scattered in a 60 x 60 workspace."""
    n, q, m, nb = shape.n, shape.q, shape.m, shape.bodies
    lengths = np.array([5.0] + [4.0] * n)
    values = {
        "lengths": lengths, "half_length": (lengths + 0.6) / 2, "half_width": np.full(nb, 1.7),
        "target": rng.uniform(-30, 30, 2),
        "limits": (5.0, 5.0 * np.tan(7 * np.pi / 18) / 5.0, 8 * np.pi / 18),
        "workspace": (60.0 + 5 * n, 60.0 + 5 * n),
        "ellipses": np.column_stack([rng.uniform(-40, 40, q), rng.uniform(-40, 40, q),
                                     rng.uniform(1, 5, q), rng.uniform(1, 5, q)]),
        "lines": rng.uniform(-40, 40, (m, 4)),
        "delta": rng.uniform(1, 20, 2),
    }
    p = np.zeros(layout.param_size(shape))
    for f in layout.param_fields(shape):
        vals = values.get(f.name)
        p[f.offset: f.offset + f.size] = (rng.uniform(0.005, 0.2, f.size) if vals is None
                                          else np.ravel(np.asarray(vals, dtype=float)))
    return p


def random_train_state(shape: Shape, p: np.ndarray, centre: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lim = layout.field(shape, "limits")
    v_max, w_max, th_max = p[lim.offset: lim.offset + 3]
    heading = rng.uniform(-np.pi, np.pi)
    thetas = heading + np.concatenate([[0.0], np.cumsum(rng.uniform(-0.8, 0.8, shape.n) * th_max)])
    return np.concatenate([centre, thetas, [rng.uniform(-0.9, 0.9) * v_max, rng.uniform(-0.9, 0.9) * w_max]])


def random_motion(rng: np.random.Generator, reference: tuple[float, float]) -> moving.Motion | None:
    kind = rng.integers(3)
    if kind == 0:
        return None
    if kind == 1:
        return moving.Motion.constant_velocity(*rng.uniform(-3, 3, 2))
    times = np.cumsum(rng.uniform(1.0, 6.0, rng.integers(1, 5)))
    points = [(float(t), reference[0] + float(dx), reference[1] + float(dy))
              for t, (dx, dy) in zip(times, rng.uniform(-10, 10, (len(times), 2)))]
    return moving.Motion.through(reference, points)


def _away_from_knots(motions, rng: np.random.Generator, gap: float = 1e-3) -> float:  # noqa: ANN001
    knots = np.concatenate([np.asarray(mo.times) for mo in motions if mo is not None] or [np.zeros(1)])
    for _ in range(1000):
        t = float(rng.uniform(0.0, 30.0))
        if np.min(np.abs(knots - t)) > gap:
            return t
    raise RuntimeError("no time away from the knots")


def _rel(a, b) -> float:  # noqa: ANN001
    a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


class _Scene:
    """One random scene of a variant: every train's parameters (obstacles and walls shared), the
    obstacles' motion and a time, and the numeric inputs of the SymPy build at that time."""

    def __init__(self, variant: Variant, rng: np.random.Generator) -> None:
        self.variant = variant
        self.shapes = variant.shapes
        self.ps = []
        for sh in self.shapes:
            p = random_params(sh, rng)
            for name in ("ellipses", "lines", "workspace"):  # shared by every train
                f0, f = layout.field(self.shapes[0], name), layout.field(sh, name)
                p[f.offset: f.offset + f.size] = (self.ps[0] if self.ps else p)[f0.offset: f0.offset + f0.size]
            self.ps.append(p)
        self.rho = float(rng.uniform(0.005, 0.2))
        self.xo = np.concatenate([[0], np.cumsum([sh.state_size for sh in self.shapes])]).astype(int)
        q, m = variant.q, variant.m
        sh0, p0 = self.shapes[0], self.ps[0]
        fe, fl = layout.field(sh0, "ellipses"), layout.field(sh0, "lines")
        self.t, self.kappa, self.eps = 0.0, 0.0, 1.0
        self.disp, self.vel = np.zeros((q + m, 2)), np.zeros((q + m, 2))
        if variant.timed:
            refs = [tuple(p0[fe.offset + 4 * l: fe.offset + 4 * l + 2]) for l in range(q)]
            refs += [tuple(p0[fl.offset + 4 * k: fl.offset + 4 * k + 2]) for k in range(m)]
            self.motions = tuple(random_motion(rng, ref) for ref in refs)
            control = moving.MotionControl(kappa=float(rng.choice([0.0, 1.0, rng.uniform(0, 1)])),
                                           eps=float(rng.uniform(0.05, 2.0)))
            self.kappa, self.eps = control.kappa, control.eps
            self.mo = moving.motion_vector(self.motions, control)
            self.t = _away_from_knots(self.motions, rng)
            # the obstacles at t, by numpy: position c + u t of the current piece, velocity u
            self.disp = np.array([moving.displacement(mo_, self.t) for mo_ in self.motions]).reshape(-1, 2)
            self.vel = np.array([moving.velocity(mo_, self.t) for mo_ in self.motions]).reshape(-1, 2)

    @property
    def p(self) -> np.ndarray:
        return np.concatenate([*self.ps, [self.rho]]) if self.variant.several else self.ps[0]

    def call(self, fn, x: np.ndarray, t: float | None = None):  # noqa: ANN001, ANN201
        """A module function at x (and time t, default the scene's) with this scene's data."""
        if self.variant.timed:
            return fn(x, self.t if t is None else t, self.p, self.mo)
        return fn(x, self.p)

    def sympy_args(self, a: int) -> tuple:
        """(p, u, kappa, eps) of train a for ``TimedSystem.lambdify``: positions of the current pieces."""
        q, m, sh = self.variant.q, self.variant.m, self.shapes[a]
        p = self.ps[a].copy()
        fe, fl = layout.field(sh, "ellipses"), layout.field(sh, "lines")
        shift = self.disp - self.vel * self.t
        for l in range(q):
            p[fe.offset + 4 * l: fe.offset + 4 * l + 2] += shift[l]
        for k in range(m):
            p[fl.offset + 4 * k: fl.offset + 4 * k + 2] += shift[q + k]
            p[fl.offset + 4 * k + 2: fl.offset + 4 * k + 4] += shift[q + k]
        u = self.vel.ravel() if self.variant.timed else np.zeros(0)
        return p, u, self.kappa, self.eps

    def part(self, x: np.ndarray, a: int) -> np.ndarray:
        return x[self.xo[a]: self.xo[a + 1]]

    def _corners(self, x: np.ndarray, a: int) -> np.ndarray:
        sh, p = self.shapes[a], self.ps[a]
        f = lambda name: p[layout.field(sh, name).offset:][: layout.field(sh, name).size]  # noqa: E731
        return geometry.body_rectangles(self.part(x, a), f("lengths"), f("half_length"), f("half_width"))

    def F(self, x: np.ndarray, a: int) -> float:
        tf = layout.field(self.shapes[a], "target")
        xa = self.part(x, a)
        return 0.5 * ((xa[0] - self.ps[a][tf.offset]) ** 2 + (xa[1] - self.ps[a][tf.offset + 1]) ** 2)

    def pair_distances(self, x: np.ndarray, a: int, b: int) -> np.ndarray:
        return geometry.rectangle_rectangle_clearance_many(self._corners(x, a)[:, None],
                                                                 self._corners(x, b)[None])

    def pair_part(self, x: np.ndarray) -> float:
        total = 0.0
        for a in range(len(self.shapes)):
            for b in range(a + 1, len(self.shapes)):
                d = self.pair_distances(x, a, b)
                total += (self.F(x, a) + self.F(x, b)) * float(np.sum(self.rho / (0.5 * d**2)))
        return total

    def admissible_state(self, module: ModuleType, rng: np.random.Generator, tries: int = 20_000) -> np.ndarray:
        minb = 2 if self.variant.several else 4  # where evaluate returns the smallest barrier
        for _ in range(tries):
            anchor = rng.uniform(-30, 30, 2)
            spread = 12.0 if self.variant.several else 5.0  # trains close together: the pair terms matter
            x = np.concatenate([random_train_state(sh, self.ps[a], anchor + rng.uniform(-spread, spread, 2), rng)
                                for a, sh in enumerate(self.shapes)])
            apart = all(np.min(self.pair_distances(x, a, b)) > 0.0
                        for a in range(len(self.shapes)) for b in range(a + 1, len(self.shapes)))
            if apart and self.call(module.evaluate, x)[minb] > 1e-3:
                return x
        raise RuntimeError("no admissible state found")


def _central(f, x: np.ndarray, k: int) -> float:  # noqa: ANN001
    h = 1e-6 * max(1.0, abs(x[k]))
    xp, xm = x.copy(), x.copy()
    xp[k] += h
    xm[k] -= h
    return (f(xp) - f(xm)) / (2 * h)


def run_check(variant: Variant | int, q: int | None = None, m: int | None = None, mdt: str = "exact", *,
              states: int = 20, seed: int = 0, directory=None,  # noqa: ANN001
              progress: Callable[[str], None] | None = None) -> CheckReport:
    """Check the module of ``variant`` (``run_check(n, q, m, mdt)``: the single-train static one).

    ``progress``: called with a short line before each stage that can take a while (the CLI prints
    them), so a long wait says what it is doing."""
    say = progress or (lambda _line: None)
    if isinstance(states, bool) or not isinstance(states, int) or states < 1:
        raise ValueError(f"states must be an integer >= 1 (a check of no states checks nothing), got {states!r}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    if not isinstance(variant, Variant):
        variant = Variant.single(variant, q, m, mdt)
    start = time.perf_counter()
    module = kernels.load(variant, directory=directory)
    say(f"building SymPy's L and its exact derivatives for {variant.describe()} ...")
    joint = symbolic.build_joint_system(variant.trains, variant.q, variant.m, variant.mdt, moving=variant.timed)
    say("lambdifying SymPy's L, gradient and closed loop, independent of the generated code "
        "(the slow part: tens of seconds at n=2 on a 2-core machine, longer as n grows) ...")
    lam, rhs_formula = {}, {}
    for system in joint.trains:  # one derivation per distinct trailer count
        n = system.shape.n
        if n in lam:
            continue
        lam[n] = system.lambdify([system.lyapunov, *system.gradient, system.time_derivative])
        # the closed loop as SymPy's formula in placeholders for grad L and dL/dt, evaluated with
        # independent values of those (lambdifying the composed expression takes minutes)
        g = sp.symbols(f"g0:{system.shape.state_size}", real=True)
        lt = sp.Symbol("Lt_value", real=True)
        rhs_formula[n] = symbolic.lambdify((*system.arguments(), g, lt), list(system.closed_loop_rhs(g, lt)))
    say(f"comparing at {states} random admissible states (the first call compiles the kernels if not cached) ...")
    rng = np.random.default_rng(seed)
    worst: dict[str, float] = {}
    smallest = np.inf

    def keep(key: str, value: float) -> None:
        worst[key] = max(worst.get(key, 0.0), value)

    for _ in range(states):
        scene = _Scene(variant, rng)
        x = scene.admissible_state(module, rng)
        L, grad = scene.call(module.lyapunov, x), scene.call(module.gradient, x)
        parts = [np.array(lam[sh.n](scene.part(x, a), scene.t, *scene.sympy_args(a)), dtype=float)
                 for a, sh in enumerate(scene.shapes)]
        keep("L", _rel(L, sum(part[0] for part in parts) + scene.pair_part(x)))
        grad_ind = np.concatenate([part[1:-1] for part in parts])
        Lt_parts = [part[-1] for part in parts]
        fd = np.array([_central(partial(scene.call, module.lyapunov), x, k) for k in range(len(x))])
        if variant.several:
            grad_ind += np.array([_central(scene.pair_part, x, k) for k in range(len(x))])
            bars = scene.call(module.barriers, x)
            for (a, b), base in zip(module.PAIRS, module.PAIR_BARRIER_OFFSETS):
                d = scene.pair_distances(x, a, b).ravel()
                smallest = min(smallest, float(d.min()))
                keep("D", float(np.max(np.abs(bars[base: base + d.size] - 0.5 * d**2) / (0.5 * d**2))))
        scale = max(float(np.max(np.abs(grad_ind))), 1e-300)
        keep("grad", float(np.max(np.abs(grad - grad_ind))) / scale)
        keep("fd", float(np.max(np.abs(grad - fd))) / scale)
        # the closed loop: SymPy's controllers at SymPy's gradient (one train) or at the generated
        # joint gradient (several: the independent one holds finite differences)
        at = grad_ind if not variant.several else grad
        rhs_sym = np.concatenate([
            np.array(rhs_formula[sh.n](scene.part(x, a), scene.t, *scene.sympy_args(a), scene.part(at, a),
                                       Lt_parts[a]), dtype=float) for a, sh in enumerate(scene.shapes)])
        keep("rhs", _rel(scene.call(module.rhs, x), rhs_sym))
        ldot = scene.call(module.evaluate, x)[1]
        target = 0.0
        for a, sh in enumerate(scene.shapes):
            dl, xa = layout.field(sh, "delta"), scene.part(x, a)
            target += symbolic.derived_ldot(Lt_parts[a], xa[-2], xa[-1], scene.ps[a][dl.offset],
                                            scene.ps[a][dl.offset + 1], scene.kappa, scene.eps,
                                            lambda e: max(e, 0.0))
        ldot_scale = max(abs(target), sum(abs(v) for v in Lt_parts), 1.0)
        keep("ldot", abs(ldot - target) / ldot_scale)
        if not variant.several:
            keep("ldot_sym", abs(ldot - (grad_ind @ rhs_sym + Lt_parts[0])) / ldot_scale)
        if variant.timed:
            Lt = scene.call(module.lyapunov_t, x)
            keep("Lt", abs(Lt - sum(Lt_parts)) / max(abs(sum(Lt_parts)), 1.0))
            h = 1e-6 * max(1.0, scene.t)
            fdt = (scene.call(module.lyapunov, x, scene.t + h) - scene.call(module.lyapunov, x, scene.t - h)) / (2 * h)
            keep("fdt", abs(fdt - Lt) / max(abs(Lt), abs(L) * 1e-6, 1.0))
            keep("motion", float(np.max(np.abs(module.motion(scene.t, scene.mo) - np.hstack([scene.disp, scene.vel])),
                                        initial=0.0)))
    return CheckReport(variant, states, _rows(variant, worst), time.perf_counter() - start,
                       smallest if variant.several else float("nan"))


def _rows(variant: Variant, worst: dict[str, float]) -> tuple[CheckRow, ...]:
    several, timed = variant.several, variant.timed
    L_of = "L(x, t)" if timed else "L"
    rows = [(f"{L_of:<12} generated vs SymPy" + (" L_a + geometric pair terms" if several else ""), "L", 1e-9)]
    if several:
        rows.append(("D_ij         generated vs half squared geometric distance", "D", 1e-9))
        rows.append(("grad_x L     generated vs SymPy grad L_a + FD of pair terms", "grad", 1e-5))
    else:
        rows.append(("grad_x L     generated vs SymPy diff", "grad", 1e-9))
    if timed:
        rows.append(("dL/dt        generated vs SymPy diff" + (" (sum_a dL_a/dt)" if several else ""), "Lt", 1e-9))
    rows.append(("closed loop  generated vs SymPy controllers at the generated gradient" if several else
                 "closed loop  generated vs SymPy rhs", "rhs", 1e-9))
    rows.append(("grad_x L     generated vs central FD in x", "fd", 1e-5))
    if timed:
        rows.append(("dL/dt        generated vs central FD in t", "fdt", 1e-5))
    identity = {(False, False): "-d1 v^2 - d2 w^2", (True, False): "derived expression",
                (False, True): "sum_a (-d1 v_a^2 - d2 w_a^2)", (True, True): "sum_a of the one-train identity"}
    rows.append((f"L-dot        vs {identity[timed, several]}", "ldot", LDOT_TOL))
    if not several:
        rows.append(("L-dot        vs SymPy grad L . x'" + (" + dL/dt" if timed else ""), "ldot_sym", 1e-9))
    if timed:
        rows.append(("motion       kernel vs numpy.interp", "motion", 1e-9))
    return tuple(CheckRow(label, worst.get(key, float("nan")), tol, key != "motion") for label, key, tol in rows)
