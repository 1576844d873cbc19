"""Memoised typing of numba's built-in operators while a generated module compiles.

numba's type inference resolves every call site from scratch, and again in every round of
its fixed-point iteration: a generated evaluation holds thousands of float operations
(``a * b``, ``work[k]``, ``cos(t)``) that all resolve to the same few dozen signatures, and
resolving them is about a fifth of a cold compile (bench/compile_bench.py, the ``typecache``
row). Inside ``memoised()``, the signature numba found for a built-in operator, ``math``
function, builtin or NumPy ufunc on scalar (literal integers included) and array argument types is
kept and handed back for the same argument types; everything else goes through numba
unchanged. The machine code is the same: only numba's search for a signature it has already
found is skipped (tests/test_typecache.py compares the signatures and a compiled run).
"""

from __future__ import annotations

import builtins
import contextlib
import math
import operator
import threading
from collections.abc import Iterator

import numpy as np

_SIMPLE: tuple = ()  # numba's Float, Integer, Boolean, Array (literals included), set on first use
# the functions whose signatures are memoised (with NumPy's ufuncs): hashable builtins all
_KEYS = frozenset(f for m in (operator, math) for f in vars(m).values() if callable(f)) | {
    builtins.min, builtins.max, builtins.abs, builtins.float, builtins.int, builtins.bool}
_LOCK = threading.Lock()
_depth = 0
_original = None
_memo: dict[tuple, object] = {}


def _memoisable(function, args: tuple, kws: dict) -> bool:  # noqa: ANN001 (a numba Function type)
    if kws or not all(isinstance(a, _SIMPLE) for a in args):
        return False
    key = function.typing_key
    try:
        return key in _KEYS or isinstance(key, np.ufunc)
    except TypeError:  # an unhashable key: not one of ours
        return False


def _get_call_type(self, context, args, kws):  # noqa: ANN001, ANN202  (numba's own signature)
    if not _memoisable(self, args, kws):
        return _original(self, context, args, kws)
    key = (self, id(context), args)
    sig = _memo.get(key)
    if sig is not None and sig.args in self._impl_keys:
        return sig
    sig = _original(self, context, args, kws)
    if sig is not None:
        _memo[key] = sig
    return sig


@contextlib.contextmanager
def memoised() -> Iterator[None]:
    """Within the block, numba types repeated built-in operator calls from the memo (nests)."""
    global _depth, _original, _SIMPLE
    from numba.core import types  # here, not at import: refusing a bad file must not load numba

    _SIMPLE = (types.Float, types.Integer, types.Boolean, types.Array)
    if not hasattr(types.Function, "get_call_type"):  # another numba: compile as numba does
        yield
        return
    with _LOCK:
        if _depth == 0:
            _original = types.Function.get_call_type
            types.Function.get_call_type = _get_call_type
        _depth += 1
    try:
        yield
    finally:
        with _LOCK:
            _depth -= 1
            if _depth == 0:
                types.Function.get_call_type = _original
                _memo.clear()
