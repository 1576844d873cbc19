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


def _scene(rng, n, q, m):  # noqa: ANN001, ANN202
    robot = geometry.RobotGeometry.of([5.0] + [4.0] * n, [2.8] + [2.3] * n, 1.7)
    ell = np.column_stack([rng.uniform(-30, 30, (q, 2)), rng.uniform(0.5, 6, (q, 2))])
    a = rng.uniform(-30, 30, (m, 2))
    return robot, ell, np.column_stack([a, a + rng.uniform(-15, 15, (m, 2))])


def _path(rng, n, T):  # noqa: ANN001, ANN202
    xy = np.cumsum(rng.uniform(-0.8, 0.8, (T, 2)), axis=0) + rng.uniform(-20, 20, 2)
    th = np.cumsum(rng.uniform(-0.05, 0.05, (T, n + 1)), axis=0) + rng.uniform(-np.pi, np.pi)
    return np.column_stack([xy, th, np.zeros((T, 2))])


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2), st.integers(0, 5), st.integers(0, 8), st.integers(0, 2**32 - 1),
       st.lists(st.integers(1, 90), min_size=1, max_size=6))
def test_runs_pruned_together_get_each_run_s_own_smallest_clearance(n, q, m, seed, lengths):
    """``min_trajectory_clearances``: runs of any lengths (blocks padded per run) among one set of
    obstacles, overlaps included, each get the number ``min_trajectory_clearance`` gives it alone
    (bit for bit) and the full table's minimum."""
    rng = np.random.default_rng(seed)
    robot, ell, seg = _scene(rng, n, q, m)
    Xs = [_path(rng, n, T) for T in lengths]
    together = clearance.min_trajectory_clearances(Xs, robot, ell, seg, 40.0, 40.0)
    alone = [clearance.min_trajectory_clearance(X, robot, ell, seg, 40.0, 40.0) for X in Xs]
    assert together == alone
    for X, value in zip(Xs, together):
        assert abs(value - geometry.trajectory_clearance(X, robot, ell, seg, 40.0, 40.0).minimum) <= 1e-9


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2), st.integers(0, 5), st.integers(0, 8), st.integers(0, 2**32 - 1), st.integers(16, 400))
def test_per_record_clearance_does_not_depend_on_the_records_evaluated_with_it(n, q, m, seed, chunk):
    """Records evaluated in any company (chunks of any size, with or without the narrowing step)
    get the same per-record clearance bit for bit: what lets a batch evaluate its runs together."""
    rng = np.random.default_rng(seed)
    robot, ell, seg = _scene(rng, n, q, m)
    X = np.concatenate([_path(rng, n, 40), _path(rng, n, 50)])
    alone = np.concatenate([clearance.trajectory_clearance(part, robot, ell, seg, 40.0, 40.0).per_record
                            for part in (X[:40], X[40:])])
    together = clearance.trajectory_clearance(X, robot, ell, seg, 40.0, 40.0, chunk=chunk, narrow=chunk % 2 == 0)
    np.testing.assert_array_equal(together.per_record, alone)


def test_runs_beyond_the_batch_bound_are_pruned_in_groups(monkeypatch):
    """A bound on the bounds held at once splits the runs into groups (a run alone past it): the
    same numbers as each run alone, whatever the grouping."""
    rng = np.random.default_rng(7)
    robot, ell, seg = _scene(rng, 2, 4, 6)
    Xs = [_path(rng, 2, T) for T in (80, 3, 200, 41, 17, 120)]
    alone = [clearance.min_trajectory_clearance(X, robot, ell, seg, 40.0, 40.0) for X in Xs]
    for bound in (1, 10 * 3 * 10, 10**9):
        monkeypatch.setattr(clearance, "BATCH_ITEMS", bound)
        assert clearance.min_trajectory_clearances(Xs, robot, ell, seg, 40.0, 40.0) == alone
