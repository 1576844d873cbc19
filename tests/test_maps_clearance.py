"""The pruned per-record clearance equals geometry's full evaluation, overlaps included."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ntrailer_sym import clearance, geometry


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2), st.integers(0, 6), st.integers(0, 12), st.integers(0, 2**32 - 1))
def test_pruned_clearance_equals_the_full_table(n, q, m, seed):
    rng = np.random.default_rng(seed)
    robot = geometry.RobotGeometry.of([5.0] + [4.0] * n, [2.8] + [2.3] * n, 1.7)
    ell = np.column_stack([rng.uniform(-30, 30, (q, 2)), rng.uniform(0.5, 6, (q, 2))])
    a = rng.uniform(-30, 30, (m, 2))
    seg = np.column_stack([a, a + rng.uniform(-15, 15, (m, 2))])
    T = 60
    X = np.column_stack([rng.uniform(-30, 30, (T, 2)), rng.uniform(-np.pi, np.pi, (T, 1))
                         + rng.uniform(-0.6, 0.6, (T, n + 1)), np.zeros((T, 2))])
    full = geometry.trajectory_clearance(X, robot, ell, seg, 40.0, 40.0)
    fast = clearance.trajectory_clearance(X, robot, ell, seg, 40.0, 40.0, chunk=16)
    np.testing.assert_allclose(fast.per_record, full.per_record, rtol=0, atol=1e-12)
    assert fast.minimum == full.minimum and fast.record == full.record
    assert (fast.kind, fast.index, fast.body) == (full.kind, full.index, full.body)


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2), st.integers(0, 6), st.integers(0, 12), st.integers(0, 2**32 - 1), st.booleans())
def test_smallest_clearance_alone_equals_the_full_tables_minimum(n, q, m, seed, smooth):
    """``min_trajectory_clearance`` prunes with lower bounds over blocks of records; a path
    (``smooth``) or unrelated random states, overlaps included, give the full table's minimum."""
    rng = np.random.default_rng(seed)
    robot = geometry.RobotGeometry.of([5.0] + [4.0] * n, [2.8] + [2.3] * n, 1.7)
    ell = np.column_stack([rng.uniform(-30, 30, (q, 2)), rng.uniform(0.5, 6, (q, 2))])
    a = rng.uniform(-30, 30, (m, 2))
    seg = np.column_stack([a, a + rng.uniform(-15, 15, (m, 2))])
    T = 70
    if smooth:
        xy = np.cumsum(rng.uniform(-0.8, 0.8, (T, 2)), axis=0) + rng.uniform(-20, 20, 2)
        th = np.cumsum(rng.uniform(-0.05, 0.05, (T, n + 1)), axis=0)
    else:
        xy, th = rng.uniform(-30, 30, (T, 2)), rng.uniform(-np.pi, np.pi, (T, 1)) + rng.uniform(-0.6, 0.6, (T, n + 1))
    X = np.column_stack([xy, th, np.zeros((T, 2))])
    full = geometry.trajectory_clearance(X, robot, ell, seg, 40.0, 40.0)
    assert abs(clearance.min_trajectory_clearance(X, robot, ell, seg, 40.0, 40.0) - full.minimum) <= 1e-9
