"""Kinematics of the standard n-trailer robot (eqs 1-2 as corrected), symbolic."""

from __future__ import annotations

import sympy as sp


def body_poses(n: int, x0: sp.Expr, y0: sp.Expr, thetas: list[sp.Expr],
               lengths: list[sp.Expr]) -> list[tuple[sp.Expr, sp.Expr, sp.Expr]]:
    """Centres (x_i, y_i) and headings of bodies 0..n, eq (2) as corrected.

    x_i = x0 - (l0/2) cos th0 - sum_{k=1}^{i-1} l_k cos th_k - (l_i/2) cos th_i.
    """
    poses = [(x0, y0, thetas[0])]
    hx = x0 - lengths[0] / 2 * sp.cos(thetas[0])
    hy = y0 - lengths[0] / 2 * sp.sin(thetas[0])
    for i in range(1, n + 1):
        c, s = sp.cos(thetas[i]), sp.sin(thetas[i])
        poses.append((hx - lengths[i] / 2 * c, hy - lengths[i] / 2 * s, thetas[i]))
        hx, hy = hx - lengths[i] * c, hy - lengths[i] * s
    return poses


def drift_recursion(n: int, thetas: list[sp.Expr], lengths: list[sp.Expr],
                    chains: list[sp.Expr]) -> tuple[list[sp.Expr], list[sp.Expr], list[sp.Expr]]:
    """Kinematics (1) as q' = v a(q) + omega b(q) over q = (x0, y0, theta0..thetan).

    ``chains[i]`` stands for prod_{k=1}^{i-1} cos(theta_{k-1} - theta_k); the returned
    ``chain_updates[i]`` gives chains[i] in terms of chains[i-1], so the product is built
    once (O(n)) rather than once per trailer.
    """
    l0 = lengths[0]
    a = [sp.cos(thetas[0]), sp.sin(thetas[0]), sp.S.Zero]
    b = [-l0 / 2 * sp.sin(thetas[0]), l0 / 2 * sp.cos(thetas[0]), sp.S.One]
    updates: list[sp.Expr] = [sp.S.One, sp.S.One]
    for i in range(1, n + 1):
        a.append(sp.sin(thetas[i - 1] - thetas[i]) * chains[i] / lengths[i])
        b.append(sp.S.Zero)
        if i >= 2:
            updates.append(chains[i - 1] * sp.cos(thetas[i - 2] - thetas[i - 1]))
    return a, b, updates


def drift_fields(n: int, thetas: list[sp.Expr], lengths: list[sp.Expr]) -> tuple[list[sp.Expr], list[sp.Expr]]:
    """a(q), b(q) of ``drift_recursion`` with the cosine products written out."""
    chains = [sp.Symbol(f"chain_{i}") for i in range(n + 1)]
    a, b, updates = drift_recursion(n, thetas, lengths, chains)
    values: dict[sp.Symbol, sp.Expr] = {}
    for i in range(n + 1):
        values[chains[i]] = updates[i].subs(values) if i < len(updates) else sp.S.One
    return [expr.subs(values) for expr in a], b

