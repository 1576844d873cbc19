"""Through ``_evaluate``'s two obstacle passes (a branch-free one with a bounding-box flag, then
the ordered one that runs the exact crossing test only where the flag is set), a segment barrier
is 0 exactly where the side meets the segment, in both state coordinates.

Checked against an exact rational orientation test written here (fractions.Fraction), on the
floating-point side endpoints the kernels define, at hypothesis-generated near-crossings of the
tractor's sides with segment 1 of Scenario 1's shape (the other obstacles stay where they are).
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
def setup():
    mod = kernels.load(4, 8, 4, "exact", quiet=True)  # Scenario 1's committed module
    sc = scenario.load(PROJECT_ROOT / "scenarios" / "scenario1.toml")
    return mod, sc


def orient(a, b, c) -> Fraction:  # noqa: ANN001
    return ((Fraction(b[0]) - Fraction(a[0])) * (Fraction(c[1]) - Fraction(a[1]))
            - (Fraction(b[1]) - Fraction(a[1])) * (Fraction(c[0]) - Fraction(a[0])))


def meet_exactly(p, q, a, b) -> bool:  # noqa: ANN001
    """Closed segments pq and ab share a point, in exact rational arithmetic."""
    d1, d2, d3, d4 = orient(a, b, p), orient(a, b, q), orient(p, q, a), orient(p, q, b)
    if d1 == d2 == d3 == d4 == 0:
        return all(max(p[i], q[i]) >= min(a[i], b[i]) and max(a[i], b[i]) >= min(p[i], q[i]) for i in (0, 1))
    return d1 * d2 <= 0 and d3 * d4 <= 0


def side_end(X, Y, c, s, A, B, k, end):  # noqa: ANN001, ANN201
    """Endpoint of side k of a body's rectangle, in plain IEEE arithmetic (the kernels' order)."""
    sgn = -1.0 if k % 2 == 0 else 1.0
    if k < 2:
        cx, cy, hx, hy = X - sgn * (A * c), Y - sgn * (A * s), B * s, -(B * c)
    else:
        cx, cy, hx, hy = X + sgn * (B * s), Y - sgn * (B * c), A * c, A * s
    return cx + end * hx, cy + end * hy


ulps = st.integers(-4, 4)


@st.composite
def near_crossings(draw):  # noqa: ANN001, ANN202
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
@given(near_crossings(), st.booleans())
def test_a_segment_barrier_is_zero_exactly_where_a_side_meets_the_segment(setup, case, accurate):
    mod, sc = setup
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
