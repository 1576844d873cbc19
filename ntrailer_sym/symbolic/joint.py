"""The joint L of several trains: each train's L_a(x_a, t) plus the inter-train barriers.

    L = sum_a L_a(x_a, t) + sum_{a<b} (F_a + F_b) sum_{i in a, j in b} rho / D_ij,

D_ij half the squared distance between the protective rectangles of body i of train a and body j
of train b (the generator writes it as the least of 32 vertex-side terms, ``terms.vertex_side_parts``;
the checks take it from independent geometry). The D_ij do not depend on t, so dL/dt = sum_a dL_a/dt.
Train a's controllers are its own (``TimedSystem.controls``) applied to its part of the joint
gradient with its own F_a, S1, S2 and dL_a/dt: L_{v_a} = v_a D1_a because no inter-train term
depends on v_a, and

    L-dot = sum_a (-delta1_a v_a^2 - delta2_a omega_a^2 + dL_a/dt
                   - kappa max(dL_a/dt, 0) s_a / (s_a + eps^2)),   s_a = v_a^2 + omega_a^2,

the sum over trains of the one-train identity (``timed.derived_ldot``; static: dL_a/dt = 0).
"""

from __future__ import annotations

from dataclasses import dataclass

import sympy as sp

from .timed import TimedSystem, build_timed_system, derived_ldot


@dataclass(frozen=True)
class JointSystem:
    """Several trains sharing the obstacles, their time and their motion (one ``TimedSystem`` each)."""

    trains: tuple[TimedSystem, ...]
    rho: sp.Symbol

    @staticmethod
    def ldot(parts) -> sp.Expr:  # noqa: ANN001 - (Lt, v, w, delta1, delta2, kappa, eps) per train
        """L-dot of the joint closed loop: the sum of each train's one-train identity."""
        return sp.Add(*[derived_ldot(*part) for part in parts])


def build_joint_system(trains: tuple[int, ...], q: int, m: int, mdt: str = "exact", *,
                       moving: bool = False) -> JointSystem:
    """One ``TimedSystem`` per distinct trailer count (trains of equal n share theirs: the symbols
    are the same, the values differ per train)."""
    built = {n: build_timed_system(n, q, m, mdt, moving=moving) for n in sorted(set(trains))}
    return JointSystem(tuple(built[n] for n in trains), sp.Symbol("rho", positive=True))
