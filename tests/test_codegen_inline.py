"""Kernel calls written in place (codegen.inline): the caller computes exactly what the call did."""

import math
import re

from hypothesis import given
from hypothesis import strategies as st

from ntrailer_sym.codegen.inline import inline_calls

# a caller whose own names collide with the kernel's parameters and temporaries
SOURCE = '''
def _k(X, Y, a, b):
    """Toy kernel."""
    t0 = X * a
    t1 = Y - b
    v0 = t0 + t1 * t1
    dx0 = a
    if t1 > 0.0:
        v0 = -v0
    return (v0, dx0)


def caller(X, Y, p):
    t0 = 7.0
    a = 3.0
    out = 0.0
    for l in range(2):
        ea = p[2 * l]
        (v0, dx0) = _k(X, Y, ea, p[1])
        out += v0 * t0 + dx0 * a
    return out, t0, a
'''

floats = st.floats(-1e3, 1e3, allow_nan=False)


def _run(text: str, X: float, Y: float, p: list[float]) -> tuple:
    scope: dict = {}
    exec(compile(text, "<generated>", "exec"), scope)  # noqa: S102 - the test's own source
    return scope["caller"](X, Y, p)


def test_every_call_is_replaced_and_the_definition_kept():
    out = inline_calls(SOURCE, ("_k",))
    assert "= _k(" not in out
    assert re.search(r"^def _k\(", out, flags=re.M)
    assert "k_t0 = X * ea" in out and "k_t1 = Y - p[1]" in out


@given(floats, floats, st.lists(floats, min_size=4, max_size=4))
def test_the_written_in_body_computes_what_the_call_did(X, Y, p):
    called, inlined = _run(SOURCE, X, Y, p), _run(inline_calls(SOURCE, ("_k",)), X, Y, p)
    assert all(a == b or (math.isnan(a) and math.isnan(b)) for a, b in zip(called, inlined))


def test_a_call_with_an_expression_argument_is_left_alone():
    text = SOURCE.replace("_k(X, Y, ea, p[1])", "_k(X, Y, ea + 1.0, p[1])")
    assert inline_calls(text, ("_k",)) == text
