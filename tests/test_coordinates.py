"""The integrator's accurate state coordinates against SymPy and against the paper's variables.

z = (x0 - tau1, y0 - tau2, theta0..thetan, u, r), v = v_max tanh u, omega = omega_max tanh r
(``symbolic.accurate_system``, ``integrate.AccurateFrame``). Protected here:

* the rewriting is exact (SymPy): the sech^2 barrier forms equal (bound^2 - v^2)/2, and
  d/dt L(z(t)) = grad_x L . x' under the transformed closed loop;
* the generated ``*_accurate`` kernels agree with SymPy's own derivation in z (lambdified,
  independent of the generated code; with obstacles under -m slow) and with the direct kernels at
  the same state where both are accurate (L, barriers, gradient by the chain rule, x' mapped back),
  beside obstacles too;
* deep in the speed gap (S1 ~ 1e-21, where v rounds to v_max) they still agree with SymPy
  evaluated at 50 digits, while the direct kernels cannot represent the state;
* integration in both coordinates gives the same trajectory, reported in the original variables.
"""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import sympy as sp

from ntrailer_sym import check, integrate, kernels, layout, runner, scenario, symbolic

SCENARIO1 = Path(__file__).resolve().parent.parent / "scenarios" / "scenario1.toml"
REL = 1e-9


def _close(actual, expected, rel: float) -> bool:
    """Componentwise error relative to the largest component (as in test_derivation)."""
    actual, expected = np.atleast_1d(actual), np.atleast_1d(expected)
    return bool(np.all(np.abs(actual - expected) <= rel * np.max(np.abs(expected))))


def _admissible(module, shape: layout.Shape, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    lim = layout.field(shape, "limits")
    v_max, w_max, th_max = p[lim.offset: lim.offset + 3]
    for _ in range(20000):
        bends = np.cumsum(rng.uniform(-0.8, 0.8, shape.n) * th_max)
        thetas = rng.uniform(-np.pi, np.pi) + np.concatenate([[0.0], bends])
        x = np.concatenate([rng.uniform(-35, 35, 2), thetas,
                            [rng.uniform(-0.95, 0.95) * v_max, rng.uniform(-0.95, 0.95) * w_max]])
        if module.evaluate(x, p)[4] > 1e-2:
            return x
    raise RuntimeError("no admissible state found")


# ----------------------------------------------------------------------------- exact rewriting
def test_sech_forms_are_exactly_the_barriers_and_their_derivative():
    u = sp.Symbol("u", real=True)
    bound = sp.Symbol("bound", positive=True)
    v, barrier, dv_du = symbolic.tanh_speed(u, bound)
    assert sp.simplify(barrier - (bound**2 - v**2) / 2) == 0
    assert sp.simplify(sp.diff(v, u) - dv_du) == 0


def test_lyapunov_derivative_carries_over_exactly(symbolic_system):
    """sum dL/dz_k z'_k == (grad_x L . x') at x = x(z), as an identity (n = 0, no obstacles: ~10 s).

    tanh, cosh, sinh of u and r become algebraic symbols T, C = 1/sqrt(1 - T^2), C T (and R, D for r),
    so the difference is a rational function of them, which SymPy cancels to 0 exactly.
    """
    system = symbolic_system(0, 0, 0)
    acc = symbolic.accurate_system(system)
    u, r = acc.state[-2], acc.state[-1]
    T, C, R, D = sp.symbols("T C R D", positive=True)
    algebraic = {sp.tanh(u): T, sp.cosh(u): C, sp.sinh(u): C * T, sp.tanh(r): R, sp.cosh(r): D, sp.sinh(r): D * R}
    ldot_x = sum(g * f for g, f in zip(system.gradient, symbolic.closed_loop_rhs(system)))
    ldot_x = ldot_x.xreplace(dict(zip(system.state, acc.original)))
    ldot_z = sum(g * f for g, f in zip(acc.gradient, acc.rhs))
    difference = (ldot_z - ldot_x).xreplace(algebraic)
    assert not difference.has(u, r)
    difference = difference.subs({C: 1 / sp.sqrt(1 - T**2), D: 1 / sp.sqrt(1 - R**2)})
    assert sp.cancel(sp.together(difference)) == 0


# ----------------------------------------------------------------------------- kernels vs SymPy
def assert_accurate_matches_direct(module, frame: integrate.AccurateFrame, x: np.ndarray, z: np.ndarray,
                                   p: np.ndarray) -> None:
    """The same point in the paper's variables: equal L and barriers; chain rule for the gradient,
    x' mapped back for the rhs (both kernels are accurate at |v| <= 0.95 v_max)."""
    dv_du, dw_dr = frame.bounds[0] / np.cosh(z[-2]) ** 2, frame.bounds[1] / np.cosh(z[-1]) ** 2
    assert module.lyapunov_accurate(z, p) == pytest.approx(module.lyapunov(x, p), rel=1e-12)
    assert np.allclose(module.barriers_accurate(z, p), module.barriers(x, p), rtol=1e-12, atol=0)
    grad_x = module.gradient(x, p)
    chain = np.concatenate([grad_x[:-2], grad_x[-2:] * [dv_du, dw_dr]])
    assert _close(module.gradient_accurate(z, p), chain, 1e-12)
    dz = module.rhs_accurate(z, p)
    assert _close(np.concatenate([dz[:-2], dz[-2:] * [dv_du, dw_dr]]), module.rhs(x, p), 1e-12)
    ev_z, ev_x = module.evaluate_accurate(z, p), module.evaluate(x, p)
    assert ev_z[1] == pytest.approx(ev_x[1], rel=1e-9, abs=1e-9)  # L-dot
    assert ev_z[2:4] == pytest.approx(ev_x[2:4], rel=1e-12)  # sigma1, sigma2 are v', omega' in both


# SymPy's derivation in z: n = 1 without obstacles by default (the speed and origin change touch only
# the state, and the obstacle terms are the direct kernels', checked against SymPy in test_derivation
# and against the direct kernels below); with obstacles under -m slow (~40 s of SymPy each).
@pytest.mark.parametrize("shape_mdt", [  # on the worker of the deep-gap test / test_derivation's shape
    pytest.param((1, 0, 0, "exact"), marks=pytest.mark.xdist_group("sympy-n1_q0_m0_exact")),
    pytest.param((0, 1, 1, "exact"), marks=[pytest.mark.slow, pytest.mark.xdist_group("sympy-n0_q1_m1_exact")]),
    pytest.param((1, 2, 1, "exact"), marks=[pytest.mark.slow, pytest.mark.xdist_group("sympy-n1_q2_m1_exact")])],
    ids=lambda s: "n{}_q{}_m{}".format(*s))
def test_accurate_kernels_match_sympy_and_the_direct_kernels(shape_mdt, kernel_dir, symbolic_system):
    n, q, m, mdt = shape_mdt
    shape = layout.Shape(n, q, m)
    module = kernels.load(n, q, m, mdt, directory=kernel_dir, quiet=True)
    acc = symbolic.accurate_system(symbolic_system(n, q, m, mdt))
    reference = sp.lambdify((acc.state, acc.system.params), [acc.lyapunov, *acc.gradient, *acc.rhs],
                           modules=[symbolic.NUMPY_FUNCTIONS, "numpy"], cse=True)
    rng = np.random.default_rng(7 + n)
    nx = shape.state_size
    for _ in range(5):
        p = check.random_params(shape, rng)
        x = _admissible(module, shape, p, rng)
        frame = integrate.AccurateFrame.of(module, p)
        z = frame.to_internal(x)
        out = reference(z, p)
        L_sym, grad_sym, rhs_sym = float(out[0]), np.array(out[1: 1 + nx], float), np.array(out[1 + nx:], float)
        assert module.lyapunov_accurate(z, p) == pytest.approx(L_sym, rel=REL)
        assert _close(module.gradient_accurate(z, p), grad_sym, REL)
        assert _close(module.rhs_accurate(z, p), rhs_sym, REL)
        assert_accurate_matches_direct(module, frame, x, z, p)


def test_accurate_kernels_match_the_direct_kernels_beside_obstacles(kernel_dir):
    """An ellipse and a segment (n = 0, q = m = 1): the accurate kernels at z(x) are the direct ones at x."""
    shape = layout.Shape(0, 1, 1)
    module = kernels.load(0, 1, 1, "exact", directory=kernel_dir, quiet=True)
    rng = np.random.default_rng(7)
    for _ in range(8):
        p = check.random_params(shape, rng)
        x = _admissible(module, shape, p, rng)
        frame = integrate.AccurateFrame.of(module, p)
        assert_accurate_matches_direct(module, frame, x, frame.to_internal(x), p)


@pytest.mark.xdist_group("sympy-n1_q0_m0_exact")
def test_accurate_kernels_deep_in_the_speed_gap(kernel_dir, symbolic_system):
    """u = 25, r = 15: S1 ~ 1e-20, S2 ~ 7e-13. Reference: SymPy in z at 50 digits (no clamps for n=1, q=m=0)."""
    n, q, m = 1, 0, 0
    shape = layout.Shape(n, q, m)
    module = kernels.load(n, q, m, "exact", directory=kernel_dir, quiet=True)
    acc = symbolic.accurate_system(symbolic_system(n, q, m, "exact"))
    rng = np.random.default_rng(3)
    p = check.random_params(shape, rng)
    x = _admissible(module, shape, p, rng)
    frame = integrate.AccurateFrame.of(module, p)
    z = frame.to_internal(x)
    z[-2], z[-1] = 25.0, -15.0  # |v| and |omega| at their bounds to float64 ...
    # ... and the tractor near the target, where a trajectory gets there: F alpha1 / S1 ~ 1e3
    alpha1 = p[layout.field(shape, "alpha").offset]
    s1 = frame.bounds[0] ** 2 / (2 * np.cosh(25.0) ** 2)
    z[0], z[1] = 0.6 * np.sqrt(2e3 * s1 / alpha1), -0.8 * np.sqrt(2e3 * s1 / alpha1)
    values = {s: sp.Float(float(val), 50) for s, val in zip(acc.state + acc.system.params, np.concatenate([z, p]))}
    exact = [sp.N(e.xreplace(values), 30) for e in (acc.lyapunov, *acc.gradient, *acc.rhs)]
    exact = np.array([float(e) for e in exact])
    nx = shape.state_size
    assert module.lyapunov_accurate(z, p) == pytest.approx(exact[0], rel=REL)
    assert _close(module.gradient_accurate(z, p), exact[1: 1 + nx], REL)
    assert _close(module.rhs_accurate(z, p), exact[1 + nx:], REL)
    s1 = module.barriers_accurate(z, p)[0]
    assert s1 == pytest.approx(float(sp.N(frame.bounds[0] ** 2 / (2 * sp.cosh(sp.Float(25, 50)) ** 2), 30)), rel=1e-13)
    assert 0 < s1 < 1e-19
    # L-dot identity at that state
    ev = module.evaluate_accurate(z, p)
    d = layout.field(shape, "delta")
    v, w = frame.to_original(z)[-2:]
    target = -p[d.offset] * v * v - p[d.offset + 1] * w * w
    terms = np.abs(module.gradient_accurate(z, p) * module.rhs_accurate(z, p)).sum()
    assert abs(ev[1] - target) <= REL * max(abs(target), 1e-4 * terms)  # the rule of test_derivation
    # the paper's variables cannot hold this state: v rounds to v_max, and S1 with it to 0
    x_back = frame.to_original(z)
    assert abs(x_back[-2]) == frame.bounds[0]
    assert not module.evaluate(x_back, p)[4] > 0


# ----------------------------------------------------------------------------- frame and options
def test_frame_round_trip_and_speed_tolerance():
    frame = integrate.AccurateFrame(origin=(50.0, -50.0), bounds=(5.0, 2.75))
    x = np.array([[-30.0, 50.0, 0.3, -0.2, 4.9, -2.7], [49.0, -49.5, 1.0, 1.1, -1.0, 0.5]])
    assert np.allclose(frame.to_original(frame.to_internal(x)), x, rtol=1e-14, atol=1e-13)
    tol = frame.speed_tolerance(0.01, 0)
    for v in (0.00999, 0.01001, -0.00999, 3.0):
        assert (abs(frame.to_internal(np.array([0, 0, 0, v, 0.0]))[-2]) < tol) == (abs(v) < 0.01)
    assert frame.speed_tolerance(6.0, 0) == np.inf  # every |v| < v_max is below a tolerance >= v_max
    with pytest.raises(ValueError, match="coordinates"):
        integrate.IntegrationOptions(coordinates="polar")


def _small_scenario(t_final: float) -> scenario.Scenario:
    """Scenario 1 with the tractor alone, its first ellipse and first segment (shape n=0, q=1, m=1)."""
    data = tomllib.loads(SCENARIO1.read_text())
    data["robot"]["trailers"] = 0
    data["start"]["angles_deg"] = [0.0]
    data["ellipses"], data["lines"] = data["ellipses"][:1], data["lines"][:1]
    data["integration"]["t_final"] = t_final
    data["escape"] = {"enabled": False}  # one integration in each coordinate system, compared record by record
    return scenario.parse(data, "small")


def test_integration_in_both_coordinates_gives_the_same_trajectory(kernel_dir):
    sc = _small_scenario(40.0)
    module = kernels.load(0, 1, 1, "exact", directory=kernel_dir, quiet=True)
    runs = {c: runner.run(sc, module=module, options=dataclasses.replace(sc.integration, coordinates=c))
            for c in ("direct", "accurate")}
    a, b = runs["direct"].trajectory, runs["accurate"].trajectory
    assert a.outcome == b.outcome and a.steps_accepted == b.steps_accepted and a.steps_rejected == b.steps_rejected
    assert np.array_equal(a.t, b.t)
    # the same solution; RK4's truncation error is not coordinate-free, so the two differ by about
    # as much as each differs from the exact solution: bounded by the direct run's own error estimate
    # (against dt / 2), measured at the same records
    fine_opts = dataclasses.replace(sc.integration, coordinates="direct", dt=sc.integration.dt / 2, record_every=2)
    fine = runner.run(sc, module=module, options=fine_opts).trajectory
    assert np.allclose(fine.t, a.t)
    error_estimate = np.max(np.abs(fine.x - a.x), axis=0)
    difference = np.max(np.abs(a.x - b.x), axis=0)
    assert np.all(difference <= 2 * error_estimate + 1e-12), (error_estimate, difference)
    assert np.allclose(a.lyapunov, b.lyapunov, rtol=1e-7)
    assert b.state_names == tuple(module.STATE)  # records are in the original variables
    assert np.all(np.abs(b.x[:, -2]) < sc.limits.v_max)


def test_default_coordinates_are_accurate():
    assert integrate.IntegrationOptions().coordinates == "accurate"
    assert scenario.load(SCENARIO1).integration.coordinates == "accurate"


def test_scenario_key_selects_the_coordinates():
    data = tomllib.loads(SCENARIO1.read_text())
    data["integration"]["coordinates"] = "direct"
    assert scenario.parse(data, "s.toml").integration.coordinates == "direct"
    for bad in ("polar", 1, ["direct"]):
        data["integration"]["coordinates"] = bad
        with pytest.raises(scenario.ScenarioError, match=r"s\.toml: integration\.coordinates: must be one of"):
            scenario.parse(data, "s.toml")
