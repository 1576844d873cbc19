"""The generated kernels against SymPy's own derivation of L (eq 15, errata).

For a few small shapes, SymPy builds the full L(x), differentiates it exactly and the result is
lambdified (``symbolic.lambdify_system``), independently of the generated code; the generated L,
grad L and closed-loop rhs must agree with it, the generated gradient with central finite
differences of the generated L, and L-dot with -delta1 v^2 - delta2 omega^2 (eq 18 is built so
that this holds). States are random and admissible (every barrier > 0), half of them placed
near an obstacle, where the barrier terms dominate L.

Budget: SymPy's full gradient is the slow part (~10 s for n = 2, 3), so the shapes are small.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
import sympy as sp

from ntrailer_sym import check, kernels, layout, symbolic
from ntrailer_sym.variant import Variant


# (n, q, m, mdt): every n in 0..3, both ellipse modes for the smallest shape, and shapes with no
# ellipses or no segments; two obstacles of a kind where q or m is 2 (the obstacle loops are runtime
# loops, so larger counts run the same code). (0, 1, 1) and (1, 2, 1) are shared with
# test_coordinates (session fixtures: one SymPy derivation and one compiled module per shape).
# The default suite keeps four small shapes that between them have n = 0, 1 and the chain (n = 2),
# an exact ellipse beside a segment, two segments and two ellipses in the paper mode; -m slow adds
# n = 3, an ellipse beside a segment for n = 1 and 2 (two exact ellipses for n = 1), two segments
# for n = 1 and the paper mode of the smallest shape: per-obstacle and per-body code that the
# default shapes run already. SymPy's exact gradient grows with bodies x obstacles (~30 s of a core
# for n = 1 with three obstacles, more with segments).
# Each shape's tests share one xdist worker (--dist loadgroup), so it is derived and compiled once.
def _shape(n: int, q: int, m: int, mdt: str, *marks):  # noqa: ANN202
    return pytest.param((n, q, m, mdt), marks=[pytest.mark.xdist_group(f"sympy-n{n}_q{q}_m{m}_{mdt}"), *marks])


SHAPES = [_shape(0, 1, 1, "exact"), _shape(2, 1, 0, "exact"), _shape(0, 0, 2, "exact"), _shape(1, 2, 0, "paper"),
          _shape(0, 1, 1, "paper", pytest.mark.slow), _shape(1, 2, 1, "exact", pytest.mark.slow),
          _shape(2, 1, 1, "exact", pytest.mark.slow), _shape(3, 1, 1, "exact", pytest.mark.slow),
          _shape(1, 0, 2, "exact", pytest.mark.slow)]
STATES = 6
MIN_BARRIER = 1e-2  # admissible, and not so close to the boundary that L-dot is ill-conditioned
REL_SYMPY = 1e-9
REL_FD = 1e-5


@dataclass(frozen=True)
class Case:
    shape: layout.Shape
    mdt: str
    module: ModuleType
    system: symbolic.SymbolicSystem
    reference: Callable  # (x, p) -> [L, *grad L, *x'], lambdified from SymPy
    samples: tuple[tuple[np.ndarray, np.ndarray], ...]  # (x, p)


def _obstacle_points(shape: layout.Shape, p: np.ndarray) -> np.ndarray:
    """Ellipse centres and segment midpoints of the scene, (q + m, 2)."""
    f_e, f_l = layout.field(shape, "ellipses"), layout.field(shape, "lines")
    ell = p[f_e.offset: f_e.offset + f_e.size].reshape(-1, 4)
    lines = p[f_l.offset: f_l.offset + f_l.size].reshape(-1, 4)
    return np.concatenate([ell[:, :2], 0.5 * (lines[:, :2] + lines[:, 2:])])


def _admissible_state(module: ModuleType, shape: layout.Shape, p: np.ndarray, rng: np.random.Generator,
                      near: np.ndarray | None) -> np.ndarray:
    lim = layout.field(shape, "limits")
    v_max, w_max, th_max = p[lim.offset: lim.offset + 3]
    for _ in range(20000):
        heading = rng.uniform(-np.pi, np.pi)
        thetas = heading + np.concatenate([[0.0], np.cumsum(rng.uniform(-0.8, 0.8, shape.n) * th_max)])
        centre = rng.uniform(-35, 35, 2) if near is None else near + rng.uniform(-9, 9, 2)
        x = np.concatenate([centre, thetas, [rng.uniform(-0.9, 0.9) * v_max, rng.uniform(-0.9, 0.9) * w_max]])
        if module.evaluate(x, p)[4] > MIN_BARRIER:
            return x
    raise RuntimeError("no admissible state found")


@pytest.fixture(scope="module", params=SHAPES, ids=lambda s: "n{}_q{}_m{}_{}".format(*s))
def case(request, kernel_dir, symbolic_system) -> Case:
    n, q, m, mdt = request.param
    shape = layout.Shape(n, q, m)
    module = kernels.load(n, q, m, mdt, directory=kernel_dir, quiet=True)
    system = symbolic_system(n, q, m, mdt)
    # one lambdify for all three: the rhs contains the gradient, so CSE shares it (faster)
    reference = symbolic.lambdify_system(system, [system.lyapunov, *system.gradient, *symbolic.closed_loop_rhs(system)])
    rng = np.random.default_rng(1000 * n + 100 * q + 10 * m + (mdt == "paper"))
    samples = []
    for k in range(STATES):
        p = check.random_params(shape, rng)
        pts = _obstacle_points(shape, p)
        near = pts[rng.integers(len(pts))] if k % 2 else None
        samples.append((_admissible_state(module, shape, p, rng, near), p))
    return Case(shape, mdt, module, system, reference, tuple(samples))


def _close(actual: np.ndarray, expected: np.ndarray, rel: float) -> bool:
    """Componentwise relative error, measured against the largest component (a gradient's
    components differ by orders of magnitude, and a tiny one carries only absolute accuracy)."""
    actual, expected = np.atleast_1d(actual), np.atleast_1d(expected)
    return bool(np.all(np.abs(actual - expected) <= rel * np.max(np.abs(expected))))


def test_lyapunov_and_gradient_match_sympy(case: Case) -> None:
    for x, p in case.samples:
        out = case.reference(x, p)
        L_sym, grad_sym = float(out[0]), np.array(out[1: 1 + len(x)], dtype=float)
        assert case.module.lyapunov(x, p) == pytest.approx(L_sym, rel=REL_SYMPY)
        grad = case.module.gradient(x, p)
        assert _close(grad, grad_sym, REL_SYMPY), (x, grad, grad_sym)


def test_rhs_matches_sympy(case: Case) -> None:
    for x, p in case.samples:
        expected = np.array(case.reference(x, p)[1 + len(x):], dtype=float)
        assert _close(case.module.rhs(x, p), expected, REL_SYMPY), (x, case.module.rhs(x, p), expected)


def _central_difference(f: Callable[[np.ndarray], float], x: np.ndarray, h: np.ndarray) -> np.ndarray:
    out = np.empty_like(x)
    for k in range(len(x)):
        e = np.zeros_like(x)
        e[k] = h[k]
        out[k] = (f(x + e) - f(x - e)) / (2 * h[k])
    return out


def test_gradient_matches_finite_differences(case: Case) -> None:
    checked = 0
    for x, p in case.samples:
        def lyap(y: np.ndarray, p: np.ndarray = p) -> float:
            return float(case.module.lyapunov(y, p))

        h = 1e-5 * np.maximum(1.0, np.abs(x))
        fd, fd_half = _central_difference(lyap, x, h), _central_difference(lyap, x, h / 2)
        # a clamp switching inside [x - h, x + h] (where L may have a kink) makes the two step
        # sizes disagree; a wrong gradient does not, so such states can be skipped safely
        if not _close(fd_half, fd, 1e-6):
            continue
        checked += 1
        grad = case.module.gradient(x, p)
        assert _close(grad, fd_half, REL_FD), (x, grad, fd_half)
    assert checked >= STATES - 1


def test_ldot_identity(case: Case) -> None:
    d = layout.field(case.shape, "delta")
    for x, p in case.samples:
        out = case.module.evaluate(x, p)
        ldot, v, w = out[1], x[-2], x[-1]
        target = -p[d.offset] * v * v - p[d.offset + 1] * w * w
        # L-dot is a cancellation of terms of size sum |dL/dx_k x'_k|; relative 1e-9 to the
        # target unless that sum exceeds 1e4 |target| (then the rounding floor decides)
        terms = np.abs(case.module.gradient(x, p) * case.module.rhs(x, p)).sum()
        assert abs(ldot - target) <= REL_SYMPY * max(abs(target), 1e-4 * terms), (x, ldot, target)
        # evaluate's L-dot is grad L . x' of the same kernels
        assert ldot == pytest.approx(float(case.module.gradient(x, p) @ case.module.rhs(x, p)), rel=1e-12, abs=1e-12)


def test_symbolic_lyapunov_has_no_min_max(case: Case) -> None:
    for banned in (sp.Min, sp.Max, sp.Piecewise, sp.Abs, sp.Heaviside):
        assert not case.system.lyapunov.has(banned), banned
        assert not any(g.has(banned) for g in case.system.gradient), banned
    # the clamps are there, as the unevaluated function with its own derivative rule
    assert case.system.lyapunov.has(symbolic.clamp)
    assert len(case.system.barriers) == layout.barrier_count(case.shape)


# ----------------------------------------------------------------------------- every kind of variant
# The single-train static module is checked above state by state; the other kinds through the one
# check of ``ntrailer check`` (SymPy's L_a(x_a, t) per train, the geometric inter-train terms, finite
# differences in x and t, the L-dot identity summed over trains). The same property for every kind:
# the generated L, its gradient, dL/dt and the closed loop are SymPy's, and L-dot is the identity.
# The default suite checks two trains among moving obstacles (a bare tractor and a one-trailer train
# with a moving ellipse and a moving segment: the one-train moving L_a(x, t) of n = 1 is part of it);
# -m slow adds the one-train moving module (~40 s of SymPy, the same L_a), the static trains and a
# static train, which the state-by-state tests above cover.
VARIANTS = [
    pytest.param(Variant.single(1, 1, 1, timed=True), 4, id="moving", marks=pytest.mark.slow),
    pytest.param(Variant((0, 1), 1, 1, timed=True), 3, id="trains-moving"),
    pytest.param(Variant((0, 1), 1, 1), 4, id="trains", marks=pytest.mark.slow),
    pytest.param(Variant.single(0, 1, 1), 4, id="one-train", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("variant, states", VARIANTS)
def test_every_kind_of_variant_matches_sympy_fd_and_its_ldot_identity(variant, states):
    report = check.run_check(variant, states=states, seed=5)
    assert report.passed(), report.rows
    labels = [row.label for row in report.rows]
    assert any(label.startswith("L-dot") for label in labels)
    assert any("FD in t" in label for label in labels) == variant.timed
    assert any(label.startswith("D_ij") for label in labels) == variant.several
    if variant.several:
        assert report.smallest_pair_distance < 10.0  # the trains were close: the pair terms mattered
    if variant.timed:  # the obstacles moved: dL/dt was not zero everywhere
        assert report.value("dL/dt        generated vs SymPy") <= 1e-9


@pytest.mark.slow  # compiles a tampered copy of the module
def test_a_wrong_inter_train_sign_fails_the_check(tmp_path):
    """The check can fail: the joint module with the inter-train gradient's sign flipped."""
    variant = Variant((0, 1), 1, 1, timed=True)
    good = kernels.load(variant, quiet=True)
    source = Path(good.__file__).read_text()
    assert source.count("-= kk * d3") == 1
    (tmp_path / Path(good.__file__).name).write_text(source.replace("-= kk * d3", "+= kk * d3"))
    report = check.run_check(variant, states=2, seed=5, directory=tmp_path)
    assert not report.passed() and report.value("grad_x L     generated vs SymPy") > 1e-5
