"""SymPy expressions -> straight-line numba-ready Python: the printer and CSE'd blocks."""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

# Strict IEEE arithmetic, no fastmath flags (not even FMA contraction): LLVM then computes every
# copy of a function to the same bits, however it is inlined or specialised, so a result does
# not depend on which cached library a process loaded first (numba links shared callees as weak
# symbols), and a batch lane, doing the same operations in the same order, equals its one-run
# twin bit for bit (tests/test_batch.py, tests/test_reproducible.py).  Fused multiply-adds are
# written out instead (``_fma``, one rounding, templates.HELPERS): the same in every copy.
JIT = "@njit(cache=True, nogil=True, error_model='numpy')"


class KernelPrinter(PythonCodePrinter):
    """Plain-math Python for numba: helpers for clamp and friends, floats for rationals."""

    _helpers = {"clamp": "_clamp", "inside": "_inside", "at_or_below": "_at_or_below",
                "guarded_div": "_gdiv", "positive_part": "_pos"}

    def _print_Function(self, expr: sp.Function) -> str:
        name = type(expr).__name__
        if name in self._helpers:
            return f"{self._helpers[name]}({', '.join(self._print(a) for a in expr.args)})"
        if name in ("sin", "cos", "sqrt", "tan", "tanh", "cosh"):
            return f"{name}({self._print(expr.args[0])})"
        return super()._print_Function(expr)

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return f"{int(expr)}.0"

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exp = expr.args
        b = self.parenthesize(base, 100)
        if exp == 2:
            return f"({b}*{b})"
        if exp == -1:
            return f"1.0/{b}"
        if exp == -2:
            return f"1.0/({b}*{b})"
        if exp == sp.Rational(1, 2):
            return f"sqrt({self._print(base)})"
        return super()._print_Pow(expr, rational)

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        return expr.name

    def _print_Add(self, expr: sp.Add, order: str | None = None) -> str:
        """A sum with a product among its terms as ``_fma(head, last, rest)``: the last such term
        (printing order) fused with the sum of the others, which is printed the same way."""
        terms = list(self._as_ordered_terms(expr, order=order))
        for k in range(len(terms) - 1, -1, -1):
            split = _product(terms[k])
            if split is not None:
                rest = sp.Add(*(terms[:k] + terms[k + 1:]))
                return f"_fma({self._print(split[0])}, {self._print(split[1])}, {self._print(rest)})"
        return super()._print_Add(expr, order)


def _product(term: sp.Expr) -> tuple[sp.Expr, sp.Expr] | None:
    """(head, last) with head * last == term, for a term that is a product of two or more
    factors without a division (x**2 included); None for anything else (a plain negation too)."""
    if isinstance(term, sp.Pow) and term.exp == 2:
        return term.base, term.base
    if not isinstance(term, sp.Mul):
        return None
    coeff, factors = term.as_coeff_mul()
    if any(isinstance(f, sp.Pow) and f.exp.is_negative for f in factors):
        return None
    if len(factors) == 1:
        return None if abs(coeff) == 1 else (coeff, factors[0])
    return sp.Mul(coeff, *factors[:-1]), factors[-1]


_PRINTER = KernelPrinter({"fully_qualified_modules": False, "standard": "python3"})


def pyexpr(expr: sp.Expr) -> str:
    return _PRINTER.doprint(expr)


@dataclass(frozen=True)
class Block:
    """Straight-line code for some outputs, after CSE, with its operation count."""

    lines: tuple[str, ...]
    ops: int


def cse_block(outputs: list[tuple[str, sp.Expr]], prefix: str) -> Block:
    names = [name for name, _ in outputs]
    exprs = [expr for _, expr in outputs]
    symbols = sp.numbered_symbols(prefix)
    replacements, reduced = sp.cse(exprs, symbols=symbols, order="canonical")
    lines = [f"{sym.name} = {pyexpr(val)}" for sym, val in replacements]
    lines += [f"{name} = {pyexpr(val)}" for name, val in zip(names, reduced)]
    ops = sum(sp.count_ops(val) for _, val in replacements) + sum(sp.count_ops(v) for v in reduced)
    return Block(tuple(lines), int(ops))
