"""SymPy ``lambdify`` (NumPy) of the same L, its full SymPy gradient and the closed loop.

Run as a child process by ``run_all.py`` (it can take minutes, so it runs under a timeout):

    python3 bench/impl_lambdify.py --n 4 --q 8 --m 4 --data IN.npz --steps 10 --repeats 5

``symbolic.build_system`` gives the whole L as one expression (with the model's clamp and
guarded-division functions), ``sympy.diff`` differentiates it in every state variable, and
``symbolic.lambdify_system`` (``sympy.lambdify`` with ``cse=True``, NumPy semantics) turns
[L, grad L, x'] into one Python function.  A fixed-step RK4 in Python calls it four
times per step.  The generated kernels' fixed-step RK4 is timed in the same process,
interleaved, so the ratio comes from one run.  Prints one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import common  # noqa: E402
import numpy as np  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--q", type=int, required=True)
    ap.add_argument("--m", type=int, required=True)
    ap.add_argument("--data", required=True, help="npz with params, states, start, dt, gen_steps")
    ap.add_argument("--steps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    data = np.load(args.data)
    params, states, start = data["params"], data["states"], data["start"]
    dt, gen_steps = float(data["dt"]), int(data["gen_steps"])

    from ntrailer_sym import symbolic

    t0 = time.perf_counter()
    system = symbolic.build_system(args.n, args.q, args.m, "exact")
    t1 = time.perf_counter()
    grad = system.gradient
    t2 = time.perf_counter()
    rhs = symbolic.closed_loop_rhs(system)
    fn = symbolic.lambdify_system(system, [system.lyapunov, *grad, *rhs])
    t3 = time.perf_counter()
    nx = len(system.state)
    p_list = [float(v) for v in params]

    def evaluate(x):  # noqa: ANN001, ANN202
        return np.array(fn(list(x), p_list), dtype=float)

    values = np.array([evaluate(x) for x in states])
    f_rhs = lambda x: evaluate(x)[1 + nx:]  # noqa: E731

    mod = common.load_kernels(args.n, args.q, args.m)
    gen = common.fixed_rk4(mod)
    gen(start, params, dt, 2)  # compile
    lam_times, gen_times = [], []
    x_lam = common.numpy_rk4(f_rhs, start, dt, args.steps)  # warm-up and result
    for _ in range(args.repeats):
        a = time.perf_counter()
        common.numpy_rk4(f_rhs, start, dt, args.steps)
        lam_times.append(time.perf_counter() - a)
        a = time.perf_counter()
        gen(start, params, dt, gen_steps)
        gen_times.append(time.perf_counter() - a)
    x_gen = gen(start, params, dt, args.steps)
    print(json.dumps({
        "build_s": t1 - t0, "diff_s": t2 - t1, "lambdify_s": t3 - t2, "setup_s": t3 - t0,
        "L": values[:, 0].tolist(), "grad": values[:, 1:1 + nx].tolist(), "rhs": values[:, 1 + nx:].tolist(),
        "x_final": x_lam.tolist(), "x_final_gen": x_gen.tolist(), "steps": args.steps,
        "per_step": [t / args.steps for t in lam_times], "gen_per_step": [t / gen_steps for t in gen_times],
        "load": common.loadavg(),
    }))
    return 0


if __name__ == "__main__":
    sys.exit(main())
