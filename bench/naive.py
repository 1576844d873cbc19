"""The naive route, for comparison with the generator's design: one SymPy expression for the
whole L with ``Min``/``Max`` clamps and a ``Piecewise`` guarded division, ``sympy.diff`` of
that expression in every state variable, then CSE of [L, grad L] as a code generator would.

Run as a child process under a timeout by ``run_all.py``:

    python3 bench/naive.py --n 1 --q 1 --m 1

Prints one JSON line after each phase (so a run cut off by the timeout still tells how far
it got): build, diff, cse.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--q", type=int, required=True)
    ap.add_argument("--m", type=int, required=True)
    args = ap.parse_args()
    import sympy as sp

    from ntrailer_sym import symbolic

    def emit(**kw: object) -> None:
        print(json.dumps(kw), flush=True)

    t0 = time.perf_counter()
    system = symbolic.build_system(args.n, args.q, args.m, "exact")
    L = system.lyapunov.replace(symbolic.clamp, lambda t, lo, hi: sp.Min(sp.Max(t, lo), hi))
    L = L.replace(symbolic.guarded_div, lambda num, den: sp.Piecewise((0, sp.Eq(den, 0)), (num / den, True)))
    t1 = time.perf_counter()
    emit(phase="build", build_s=t1 - t0, L_ops=int(sp.count_ops(L)))
    grad = [sp.diff(L, s) for s in system.state]
    t2 = time.perf_counter()
    emit(phase="diff", build_s=t1 - t0, diff_s=t2 - t1)
    replacements, reduced = sp.cse([L, *grad], order="canonical")
    ops = sum(sp.count_ops(v) for _, v in replacements) + sum(sp.count_ops(v) for v in reduced)
    t3 = time.perf_counter()
    emit(phase="cse", build_s=t1 - t0, diff_s=t2 - t1, cse_s=t3 - t2, total_s=t3 - t0, ops=int(ops))
    return 0


if __name__ == "__main__":
    sys.exit(main())
