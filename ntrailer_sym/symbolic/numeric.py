"""NumPy stand-ins for the symbolic clamp functions, for lambdified checks."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import sympy as sp


def _np_clamp(t, lo, hi):  # noqa: ANN001, ANN202
    return np.minimum(np.maximum(t, lo), hi)


def _np_inside(t, lo, hi):  # noqa: ANN001, ANN202
    return np.where((t > lo) & (t < hi), 1.0, 0.0)


def _np_at_or_below(a, b):  # noqa: ANN001, ANN202
    return np.where(a <= b, 1.0, 0.0)


GUARDED_DIV_TINY = 1e-100  # same threshold as the generated _gdiv


def _np_guarded_div(num, den):  # noqa: ANN001, ANN202
    den = np.asarray(den, dtype=float)
    tiny = np.abs(den) < GUARDED_DIV_TINY
    return np.where(tiny, 0.0, num / np.where(tiny, 1.0, den))


def _np_positive_part(a):  # noqa: ANN001, ANN202
    return np.maximum(a, 0.0)


NUMPY_FUNCTIONS = {"clamp": _np_clamp, "inside": _np_inside, "at_or_below": _np_at_or_below,
                   "guarded_div": _np_guarded_div, "positive_part": _np_positive_part}


def lambdify(arguments, exprs) -> Callable:  # noqa: ANN001
    """sympy.lambdify with NumPy semantics for the clamp functions (cse=True)."""
    return sp.lambdify(arguments, exprs, modules=[NUMPY_FUNCTIONS, "numpy"], cse=True)


def lambdify_system(system, exprs) -> Callable:  # noqa: ANN001
    """f(state_vector, param_vector) evaluating ``exprs`` of a ``SymbolicSystem`` (for checks)."""
    return lambdify((system.state, system.params), exprs)
