"""The typing memo used while generated modules compile: numba's own answers, and only within the block."""

from __future__ import annotations

import math
import operator

import numpy as np
import pytest
from numba import njit, types
from numba.core.registry import cpu_target

from ntrailer_sym import typecache

F8, I8, A1 = types.float64, types.int64, types.Array(types.float64, 1, "C")
CALLS = [(operator.add, (F8, F8)), (operator.mul, (F8, I8)), (operator.truediv, (I8, I8)),
         (operator.lt, (F8, F8)), (operator.neg, (F8,)), (operator.getitem, (A1, I8)),
         (operator.setitem, (A1, I8, F8)), (math.cos, (F8,)), (math.sqrt, (I8,)), (max, (F8, F8)),
         (abs, (F8,)), (np.isfinite, (F8,)), (operator.add, (A1, A1)),
         (operator.mul, (I8, types.IntegerLiteral(244))), (operator.mul, (I8, types.IntegerLiteral(4))),
         (operator.getitem, (A1, types.IntegerLiteral(3))), (operator.not_, (types.BooleanLiteral(True),))]


def _resolve(function, args):  # noqa: ANN001, ANN202
    ctx = cpu_target.typing_context
    ctx.refresh()
    return ctx.resolve_value_type(function).get_call_type(ctx, args, {})


def test_memoised_signatures_are_numbas() -> None:
    plain = [_resolve(f, args) for f, args in CALLS]
    with typecache.memoised():
        for _ in range(2):  # the second round comes from the memo
            assert [_resolve(f, args) for f, args in CALLS] == plain
        assert len(typecache._memo) == len(CALLS)


def test_patch_only_within_the_block() -> None:
    original = types.Function.get_call_type
    with typecache.memoised():
        assert types.Function.get_call_type is not original
        with typecache.memoised():  # nests
            pass
        assert types.Function.get_call_type is not original
    assert types.Function.get_call_type is original
    with pytest.raises(RuntimeError), typecache.memoised():
        raise RuntimeError("a failed compile")
    assert types.Function.get_call_type is original and not typecache._memo


def _kernel(x, w):  # noqa: ANN001, ANN202
    """Float arithmetic, array reads and writes, math and a branch: what generated modules hold."""
    acc = 0.0
    for i in range(x.shape[0]):
        j = i * 2 + 1  # the same operators on integers (and literals) as on floats
        t = x[i] * 1.5 - w[j % 3] / (1.0 + abs(x[i]))
        w[i % 3] = t if t > 0.0 else math.cos(t) + math.sqrt(i)
        acc += max(t, -1.0) * w[i % 3]
    return acc, np.isfinite(acc)


def test_compiled_code_types_and_results_as_without_memo() -> None:
    plain, memo = njit(_kernel), njit(_kernel)
    rng = np.random.default_rng(3)
    x = rng.normal(size=50)
    out_plain = plain(x, np.ones(3))
    with typecache.memoised():
        out_memo = memo(x, np.ones(3))
        assert typecache._memo  # the operator calls were memoised
    assert out_memo == out_plain
    (cres_plain,), (cres_memo,) = plain.overloads.values(), memo.overloads.values()
    assert cres_memo.signature == cres_plain.signature
    assert {str(k): v for k, v in cres_memo.type_annotation.typemap.items()} == \
        {str(k): v for k, v in cres_plain.type_annotation.typemap.items()}
    assert sorted(map(str, cres_memo.type_annotation.calltypes.values())) == \
        sorted(map(str, cres_plain.type_annotation.calltypes.values()))
