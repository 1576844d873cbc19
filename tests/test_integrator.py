"""The guarded Runge-Kutta loop: convergence order, the guard, and every outcome.

The loop of ``codegen.loop.rk_loop`` (one train, static obstacles) is compiled here against small test systems
with known behaviour (same text as in every generated module, different ``_rhs``).
"""

from __future__ import annotations

import importlib.util
import sys

import numpy as np
import pytest
import scipy.linalg

from ntrailer_sym import integrate
from ntrailer_sym.codegen.loop import rk_loop
from ntrailer_sym.variant import Variant

# State layout the loop assumes: (x0, y0, ..., v, omega); position is x[0:2], speeds the last two.
TEST_RHS = '''
import numpy as np
from math import sqrt, exp
from numba import njit

WORK_SIZE = 1


@njit(cache=False, error_model='numpy')
def _rhs(x, p, grad, work, dx, bar_out):
    kind = int(p[0])
    if kind == 0:
        # linear: x' = A x with A given row-major in p[1:17]; L = |x|^2/2 decreases for A + A^T < 0
        for i in range(4):
            acc = 0.0
            for j in range(4):
                acc += p[1 + 4 * i + j] * x[j]
            dx[i] = acc
        L = 0.5 * (x[0] ** 2 + x[1] ** 2 + x[2] ** 2 + x[3] ** 2)
        minb = 1.0
    elif kind == 1:
        # domain x0 < 1 while x0' = 1: the exact solution leaves it at t = 1 - x0(0)
        dx[0] = 1.0
        dx[1] = 0.0
        dx[2] = 0.0
        dx[3] = 0.0
        L = 0.0
        minb = 1.0 - x[0]
    elif kind == 3:
        # x0' = 1, and every value turns NaN once x0 passes p[1]
        bad = x[0] > p[1]
        dx[0] = np.nan if bad else 1.0
        dx[1] = 0.0
        dx[2] = 0.0
        dx[3] = 0.0
        L = np.nan if bad else 1.0
        minb = 1.0
    else:
        # speeds decay, position frozen away from the origin: a stall
        dx[0] = 0.0
        dx[1] = 0.0
        dx[2] = -x[2]
        dx[3] = -x[3]
        L = 0.5 * (x[2] ** 2 + x[3] ** 2)
        minb = 1.0
    for i in range(4):
        grad[i] = x[i]
    return L, 0.0, 0.0, 0.0, minb, 7
'''


@pytest.fixture(scope="module")
def loop_module(tmp_path_factory):
    path = tmp_path_factory.mktemp("rk") / "rk_test_module.py"
    path.write_text(TEST_RHS + rk_loop(STATIC).replace("cache=True", "cache=False"))
    spec = importlib.util.spec_from_file_location("rk_test_module", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules["rk_test_module"] = mod
    spec.loader.exec_module(mod)
    return mod


def run_loop(mod, x0, p, *, dt, t_final, dt_min=1e-9, tableau=integrate.RK4, target_radius=1e-3,
             v_tol=1e-9, w_tol=1e-9, stall_time=1e9, l_rtol=1e-12, record_dt=None):
    a, b = tableau.arrays()
    record_dt = record_dt or dt
    cap = int(t_final / record_dt) + 3
    rec_t, rec_x, rec_s, counters = np.empty(cap), np.empty((cap, 4)), np.empty((cap, COLUMNS)), np.zeros(16)
    mod.integrate(np.asarray(x0, float), np.asarray(p, float), a, b, dt, t_final, dt_min, record_dt, l_rtol,
                  1e-15, 0.0, 0.0, target_radius, v_tol, w_tol, stall_time, 10**8, rec_t, rec_x, rec_s, counters)
    n = int(counters[2])
    return rec_t[:n], rec_x[:n], rec_s[:n], counters


STATIC = Variant.single(0, 0, 0)
COLUMNS = len(STATIC.record_columns)  # the static loop's record columns

A_DAMPED = np.array([[-0.1, 1.0, 0.0, 0.0], [-1.0, -0.1, 0.0, 0.0], [0.0, 0.0, -0.3, 2.0], [0.0, 0.0, -2.0, -0.3]])


def linear_params(A):
    return np.concatenate([[0.0], A.ravel()])


@pytest.mark.parametrize("tableau", [integrate.RK4, integrate.HEUN, integrate.EULER])
def test_convergence_order_on_linear_ode(loop_module, tableau):
    x0 = np.array([1.0, 0.0, 0.5, -0.5])
    exact = scipy.linalg.expm(A_DAMPED * 2.0) @ x0
    errors = []
    for dt in (0.1, 0.05, 0.025):
        t, x, _, counters = run_loop(loop_module, x0, linear_params(A_DAMPED), dt=dt, t_final=2.0, tableau=tableau)
        assert counters[3] == 3 and counters[1] == 0  # timeout at t_final, no rejections
        assert t[-1] == pytest.approx(2.0)
        errors.append(np.max(np.abs(x[-1] - exact)))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(np.abs(orders - tableau.order) < 0.25), orders


def test_guard_rejects_and_refines_a_step_that_raises_L(loop_module):
    # x' = -k x is stable, but RK4 at k dt = 4 > 2.785 amplifies: L would rise.
    k = 40.0
    A = -k * np.eye(4)
    x0 = np.array([1.0, 1.0, 1.0, 1.0])
    t, x, s, counters = run_loop(loop_module, x0, linear_params(A), dt=0.1, t_final=1.0)
    assert counters[1] > 0, "the unstable step must have been rejected"
    assert counters[3] == 3  # finished the interval
    assert np.all(np.diff(s[:, 0]) <= 1e-12 * np.abs(s[:-1, 0]) + 1e-15)
    assert np.max(np.abs(x[-1])) < 1e-6  # unguarded: |x| grows by 5 per step, to ~1e7
    assert np.min(s[:, 5]) < 0.1  # some recorded step was below nominal


def test_unguarded_step_would_have_raised_L(loop_module):
    # The premise of the previous test, on the same loop: with the L guard switched off
    # (l_rtol = inf) RK4 at k dt = 4 takes every step and |x| grows by R(-4) = 5 per step.
    A = -40.0 * np.eye(4)
    x0 = np.array([1.0, 1.0, 1.0, 1.0])
    t, x, s, counters = run_loop(loop_module, x0, linear_params(A), dt=0.1, t_final=1.0, l_rtol=np.inf)
    assert counters[1] == 0 and counters[3] == 3  # nothing rejected, ran to t_final
    assert np.all(np.diff(s[:, 0]) > 0)  # L rose at every step
    z = -4.0
    growth = 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24  # RK4's stability function R(z)
    assert np.max(np.abs(x[-1])) == pytest.approx(abs(growth) ** 10, rel=1e-9)


def test_left_domain_names_the_barrier_index(loop_module):
    t, x, s, counters = run_loop(loop_module, [0.0, 0.0, 0.0, 0.0], [1.0], dt=0.01, t_final=5.0, dt_min=1e-6)
    assert counters[3] == 1  # left-domain
    assert counters[4] == 7  # the index _rhs reported
    assert counters[6] == 0  # failure kind: barrier
    assert counters[5] == pytest.approx(1.0, abs=1e-5)  # stopped where the domain ends
    assert np.all(x[:, 0] < 1.0)  # never recorded outside


def test_non_finite_value_is_its_own_failure_kind(loop_module):
    t, x, s, counters = run_loop(loop_module, [0.0, 0.0, 0.0, 0.0], [3.0, 0.5], dt=0.01, t_final=5.0, dt_min=1e-6)
    assert counters[3] == 1 and counters[6] == 1  # left-domain, kind: non-finite
    assert counters[4] == -1  # no barrier to blame
    assert counters[5] == pytest.approx(0.5, abs=1e-5)  # where the values turn NaN
    assert np.all(x[:, 0] <= 0.5) and np.all(np.isfinite(s[:, 0]))  # nothing non-finite recorded


def test_converged_outcome(loop_module):
    x0 = np.array([0.5, 0.5, 0.2, 0.1])
    t, x, s, counters = run_loop(loop_module, x0, linear_params(A_DAMPED), dt=0.05, t_final=500.0,
                                 target_radius=1e-3, v_tol=1e-3, w_tol=1e-3)
    assert counters[3] == 0
    assert np.hypot(x[-1, 0], x[-1, 1]) <= 1e-3 and abs(x[-1, 2]) < 1e-3 and abs(x[-1, 3]) < 1e-3
    assert counters[5] < 500.0


def test_stalled_outcome(loop_module):
    x0 = np.array([3.0, 4.0, 1.0, 1.0])
    t, x, s, counters = run_loop(loop_module, x0, [2.0], dt=0.05, t_final=500.0, target_radius=1.0,
                                 v_tol=1e-3, w_tol=1e-3, stall_time=5.0)
    assert counters[3] == 2
    slow_from = np.log(1e3)  # |v| = e^-t drops below 1e-3 here
    assert counters[5] == pytest.approx(slow_from + 5.0, abs=0.1)


def test_timeout_outcome(loop_module):
    t, x, s, counters = run_loop(loop_module, [1.0, 0.0, 0.5, 0.5], linear_params(A_DAMPED), dt=0.05, t_final=1.0)
    assert counters[3] == 3 and counters[5] == pytest.approx(1.0)


def test_records_every_record_dt(loop_module):
    t, x, s, counters = run_loop(loop_module, [1.0, 0.0, 0.5, 0.5], linear_params(A_DAMPED), dt=0.01,
                                 t_final=1.0, record_dt=0.1)
    assert len(t) == 11
    np.testing.assert_allclose(np.diff(t), 0.1, atol=1e-9)


def test_tableau_validation():
    with pytest.raises(ValueError, match="lower triangular"):
        integrate.ButcherTableau("bad", a=((0.0, 1.0), (0.0, 0.0)), b=(0.5, 0.5), order=1)
    with pytest.raises(ValueError, match="sum to 1"):
        integrate.ButcherTableau("bad", a=((0.0,),), b=(0.9,), order=1)


def test_options_validation():
    with pytest.raises(ValueError, match="dt_min"):
        integrate.IntegrationOptions(dt=0.01, dt_min=0.1)
    with pytest.raises(ValueError, match="method"):
        integrate.IntegrationOptions(method="rk45")


def test_real_kernels_report_a_local_minimum_as_stalled():
    """Scenario 1 with a 7 x 4 ellipse at (0, 20), across the start-target line: the train stops
    in front of it (grad L normal to both admissible motions) and the run says so, quickly,
    without grinding the step down (the guard's round-off allowance at work)."""
    import copy
    import tomllib

    from ntrailer_sym import runner, scenario
    from ntrailer_sym.kernels import PROJECT_ROOT

    doc = tomllib.loads((PROJECT_ROOT / "scenarios" / "scenario1.toml").read_text())
    doc = copy.deepcopy(doc)
    doc["ellipses"][2]["semi_axes"] = [7.0, 4.0]
    doc["integration"]["t_final"] = 200.0
    doc["escape"] = {"enabled": False}  # the paper's pure LbCS (tests/test_escape.py: the escape gets out)
    result = runner.run(scenario.parse(doc, "trap.toml"))
    s = result.summary
    assert s["outcome"] == "stalled", s
    assert s["final_distance"] > 50.0
    assert s["time"] < 100.0
    assert s["steps_rejected"] <= 0.05 * s["steps_accepted"]
    assert abs(s["final_v"]) < 0.01 and abs(s["final_omega"]) < 0.01
