"""Segment barriers R, R* are exactly 0 where a rectangle side meets a segment (issue 8, section 4).

Checked against an exact rational orientation test written here (fractions.Fraction), on the
floating-point side endpoints the kernel defines (``_side_end``), at hypothesis-generated
near-crossings: segments through a point of the side, nearly parallel to it, ending on it,
or shifted off it by a few ulps; for the kernel alone and through the module's evaluation.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ntrailer_sym import geometry, kernels, layout, scenario
from ntrailer_sym.kernels import PROJECT_ROOT


@pytest.fixture(scope="module")
def mod():
    return kernels.load(4, 8, 4, "exact", quiet=True)  # Scenario 1's committed module


def orient(a, b, c) -> Fraction:
    return ((Fraction(b[0]) - Fraction(a[0])) * (Fraction(c[1]) - Fraction(a[1]))
            - (Fraction(b[1]) - Fraction(a[1])) * (Fraction(c[0]) - Fraction(a[0])))


def meet_exactly(p, q, a, b) -> bool:
    """Closed segments pq and ab share a point, in exact rational arithmetic."""
    d1, d2, d3, d4 = orient(a, b, p), orient(a, b, q), orient(p, q, a), orient(p, q, b)
    if d1 == d2 == d3 == d4 == 0:  # collinear: overlap of the projections
        return all(max(p[i], q[i]) >= min(a[i], b[i]) and max(a[i], b[i]) >= min(p[i], q[i]) for i in (0, 1))
    return d1 * d2 <= 0 and d3 * d4 <= 0


def side_end(X, Y, c, s, A, B, k, end):  # noqa: ANN001, ANN201
    """The kernel's definition of side k's endpoints, in plain IEEE arithmetic (same order)."""
    sgn = -1.0 if k % 2 == 0 else 1.0
    if k < 2:
        cx, cy, hx, hy = X - sgn * (A * c), Y - sgn * (A * s), B * s, -(B * c)
    else:
        cx, cy, hx, hy = X + sgn * (B * s), Y - sgn * (B * c), A * c, A * s
    return cx + end * hx, cy + end * hy


ulps = st.integers(-4, 4)


@st.composite
def near_crossings(draw):  # noqa: ANN001, ANN202
    X, Y = draw(st.floats(-100, 100)), draw(st.floats(-100, 100))
    th = draw(st.floats(-math.pi, math.pi))
    c, s = math.cos(th), math.sin(th)
    A, B = draw(st.floats(0.5, 5.0)), draw(st.floats(0.3, 3.0))
    k = draw(st.integers(0, 3))
    p, q = side_end(X, Y, c, s, A, B, k, 1.0), side_end(X, Y, c, s, A, B, k, -1.0)
    u = draw(st.sampled_from([0.0, 1.0, draw(st.floats(-0.2, 1.2))]))  # where along the side
    m = (p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1]))
    side_angle = math.atan2(q[1] - p[1], q[0] - p[0])
    angle = draw(st.one_of(st.floats(0, math.pi), st.floats(-1e-9, 1e-9).map(lambda e: side_angle + e)))
    before, after = draw(st.floats(0, 5)), draw(st.floats(1e-3, 5))
    a = (m[0] - before * math.cos(angle), m[1] - before * math.sin(angle))
    b = (m[0] + after * math.cos(angle), m[1] + after * math.sin(angle))
    # nudge the ends by a few ulps, so that the exact answer is decided by the last bits
    a = tuple(v + n * math.ulp(v) for v, n in zip(a, (draw(ulps), draw(ulps))))
    b = tuple(v + n * math.ulp(v) for v, n in zip(b, (draw(ulps), draw(ulps))))
    if draw(st.booleans()) and draw(st.booleans()):
        a = p  # the segment starts exactly at a corner
    return X, Y, c, s, A, B, k, a, b


@settings(max_examples=400, deadline=None)
@given(near_crossings())
def test_R_is_zero_exactly_where_the_side_meets_the_segment(mod, case):
    X, Y, c, s, A, B, k, a, b = case
    if a == b:
        return
    p, q = side_end(X, Y, c, s, A, B, k, 1.0), side_end(X, Y, c, s, A, B, k, -1.0)
    assert mod._side_end(X, Y, c, s, A, B, k, 1.0) == p and mod._side_end(X, Y, c, s, A, B, k, -1.0) == q
    values = mod._line(X, Y, c, s, A, B, a[0], a[1], b[0], b[1])[0::4]
    meets = meet_exactly(p, q, a, b)
    assert mod._segments_meet(*p, *q, *a, *b) == meets
    if meets:
        assert values[k] == 0.0
    else:
        # apart: positive, or 0 only where the true distance is below round-off (a conservative 0 that
        # rejects the step; the guarantee is that no positive value stands where they meet)
        assert values[k] > 0.0 or geometry.segment_distance(np.array(p), np.array(q), np.array(a),
                                                            np.array(b)) < 1e-12


def test_orientation_sign_is_exact_on_a_near_degenerate_grid(mod):
    """Shewchuk's classic test: points a few ulps around a line through (0.5, 0.5) and (12, 12)."""
    base = 0.5
    wrong = 0
    for i in range(32):
        for j in range(32):
            a = (base + i * math.ulp(base), base + j * math.ulp(base))
            for b, c in (((12.0, 12.0), (24.0, 24.0)), ((24.0, 24.0), (12.0, 12.0))):
                exact = orient(a, b, c)
                want = (exact > 0) - (exact < 0)
                wrong += mod._orient(*a, *b, *c) != want
    assert wrong == 0


def test_a_state_with_a_side_across_a_segment_has_a_zero_barrier(mod):
    """Through the public API: a segment across the tractor's rear side gives R = 0 and a
    smallest barrier of 0, where the closest-pair formula alone rounds to about 1e-32."""
    sc = scenario.load(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    p = sc.params()
    x = sc.initial_state()
    x[2:7] = 0.3  # every body heading 0.3 rad: the sides are not axis-aligned
    A, B = sc.robot.half_lengths[0], sc.robot.half_width
    c, s = math.cos(0.3), math.sin(0.3)
    rear = side_end(x[0], x[1], c, s, A, B, 1, 1.0), side_end(x[0], x[1], c, s, A, B, 1, -1.0)
    assert rear[0] != rear[1]
    mid = ((rear[0][0] + rear[1][0]) / 2, (rear[0][1] + rear[1][1]) / 2)
    lines = layout.field(sc.shape, "lines")
    p[lines.offset: lines.offset + 4] = (mid[0] - 3 * c, mid[1] - 3 * s, mid[0] + 3 * c, mid[1] + 3 * s)
    values = mod.barriers(x, p)
    zero = [layout.barrier_name(sc.shape, i) for i in np.flatnonzero(values == 0.0)]
    assert zero and all("vs line 1" in name for name in zero), zero
    assert any("tractor" in name and "R (short side j=2)" in name for name in zero), zero
    assert mod.evaluate(x, p)[4] == 0.0


@pytest.fixture(scope="module")
def scene1():
    return scenario.load(PROJECT_ROOT / "scenarios" / "scenario1.toml")


@st.composite
def tractor_crossings(draw):  # noqa: ANN001, ANN202
    X, Y = draw(st.floats(-60, 60)), draw(st.floats(-60, 60))
    th = draw(st.floats(-math.pi, math.pi))
    k = draw(st.integers(0, 3))
    u = draw(st.sampled_from([0.0, 1.0, draw(st.floats(-0.2, 1.2))]))  # where along the side
    angle = draw(st.floats(0, math.pi))
    parallel = draw(st.booleans())
    before, after = draw(st.floats(0, 5)), draw(st.floats(1e-3, 5))
    nudges = [draw(ulps) for _ in range(4)]
    return X, Y, th, k, u, angle, parallel, before, after, nudges


def segment_through(X, Y, c, s, A, B, k, u, angle, parallel, before, after, nudges):  # noqa: ANN001, ANN201
    p, q = side_end(X, Y, c, s, A, B, k, 1.0), side_end(X, Y, c, s, A, B, k, -1.0)
    m = (p[0] + u * (q[0] - p[0]), p[1] + u * (q[1] - p[1]))
    if parallel:
        angle = math.atan2(q[1] - p[1], q[0] - p[0]) + 1e-10 * (angle - 1.5)
    a = (m[0] - before * math.cos(angle), m[1] - before * math.sin(angle))
    b = (m[0] + after * math.cos(angle), m[1] + after * math.sin(angle))
    a = tuple(v + n * math.ulp(v) for v, n in zip(a, nudges[:2]))
    b = tuple(v + n * math.ulp(v) for v, n in zip(b, nudges[2:]))
    return p, q, a, b


@settings(max_examples=300, deadline=None)
@given(tractor_crossings(), st.booleans())
def test_through_evaluate_a_segment_barrier_is_zero_exactly_where_a_side_meets_the_segment(mod, scene1, case,
                                                                                          accurate):
    """Through ``_evaluate``'s two obstacle passes (a branch-free one with a bounding-box flag,
    then the ordered one that runs the exact test only where the flag is set), in both state
    coordinates: the tractor's sides near segment 1 of Scenario 1's shape."""
    sc = scene1
    X, Y, th, k, *rest = case
    p = sc.params()
    shape = sc.shape
    A = p[layout.field(shape, "half_length").offset]
    B = p[layout.field(shape, "half_width").offset]
    tau = layout.field(shape, "target").offset
    x = sc.initial_state()
    x[0], x[1] = X, Y
    x[2:7] = th
    x[7:] = 0.0
    if accurate:  # the state holds the offset from the target; the body centre is computed from it
        xa = x.copy()
        xa[0], xa[1] = X - p[tau], Y - p[tau + 1]
        X, Y = xa[0] + p[tau], xa[1] + p[tau + 1]
    c, s = math.cos(th), math.sin(th)
    end1, end2, a, b = segment_through(X, Y, c, s, A, B, k, *rest)
    if a == b:
        return
    lines = layout.field(shape, "lines").offset
    p[lines: lines + 4] = (*a, *b)
    values = mod.barriers_accurate(xa, p) if accurate else mod.barriers(x, p)
    index = 2 + shape.n + 4 * shape.q + k  # body 0 (the tractor), segment 1, side k
    assert "tractor" in layout.barrier_name(shape, index) and "line 1" in layout.barrier_name(shape, index)
    if meet_exactly(end1, end2, a, b):
        assert values[index] == 0.0
    else:
        assert values[index] > 0.0 or geometry.segment_distance(np.array(end1), np.array(end2), np.array(a),
                                                                np.array(b)) < 1e-12
