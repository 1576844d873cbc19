"""Independent JAX implementation of the same L, for comparison (float64, CPU).

Written from the equations (errata-corrected paper), not from the generated code:
vectorised over bodies x sides x obstacles, gradient by ``jax.grad``, RK4 loop in
``lax.scan``, everything under ``jax.jit``.

* body centres, eq (2) as corrected: X_i = x0 + l0 c0/2 - cumsum(l c)_i + l_i c_i/2;
* ellipse sides: W at the exact minimiser of W along the side (clamped to [-1/2, 1/2]);
* line segments: half squared side-segment distance, nested clamps (Ericson);
* corners eq (14) with floor(j/2), S_1, S_2 (omega squared), S_{2+i};
* L = V + F sum(weight / barrier); controllers eq (18) with 1 + alpha F / S^2.
"""

from __future__ import annotations

import os
from functools import partial

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")


def available() -> tuple[bool, str]:
    try:
        import jax  # noqa: F401
        import jaxlib  # noqa: F401
    except ImportError as err:
        return False, f"jax not installed ({err}); install the bench extra: pip install -e '.[bench]'"
    return True, ""


def build(n: int, q: int, m: int):  # noqa: ANN201
    """Jitted functions for shape (n, q, m): lyapunov(x,p), gradient(x,p), rhs(x,p), rk4(x,p,dt,nsteps)."""
    import jax
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_platforms", "cpu")
    import jax.numpy as jnp
    from jax import lax

    from ntrailer_sym import layout

    shape = layout.Shape(n, q, m)
    fields = {f.name: f for f in layout.param_fields(shape)}
    nb = n + 1

    def get(p, name):  # noqa: ANN001, ANN202
        f = fields[name]
        return p[f.offset:f.offset + f.size].reshape(f.shape)

    sgn2 = jnp.array([-1.0, 1.0])  # (-1)^j, j = 1, 2
    corner_j = [1, 2, 3, 4]
    lat4 = jnp.array([-((-1.0) ** j) for j in corner_j])  # lateral sign of corner j
    lon4 = jnp.array([(-1.0) ** (j // 2) for j in corner_j])  # longitudinal sign, floor(j/2)

    def gdiv(num, den):  # noqa: ANN001, ANN202
        zero = den == 0.0
        return jnp.where(zero, 0.0, num / jnp.where(zero, 1.0, den))

    def poses(x, lengths):  # noqa: ANN001, ANN202
        th = x[2:nb + 2]
        c, s = jnp.cos(th), jnp.sin(th)
        lx, ly = lengths * c, lengths * s
        X = x[0] + 0.5 * lx[0] - jnp.cumsum(lx) + 0.5 * lx
        Y = x[1] + 0.5 * ly[0] - jnp.cumsum(ly) + 0.5 * ly
        return X, Y, c, s

    def sides(X, Y, c, s, A, B):  # noqa: ANN001, ANN202
        """Short and long sides as S0 + t d, t in [-1/2, 1/2]; arrays (nb, 2)."""
        X, Y, c, s, A, B = (v[:, None] for v in (X, Y, c, s, A, B))
        g = sgn2[None, :]
        short = (X - g * A * c, Y - g * A * s, jnp.broadcast_to(2 * B * s, (nb, 2)),
                 jnp.broadcast_to(-2 * B * c, (nb, 2)))
        long = (X + g * B * s, Y - g * B * c, jnp.broadcast_to(2 * A * c, (nb, 2)),
                jnp.broadcast_to(2 * A * s, (nb, 2)))
        return short, long

    def ellipse_W(side, ell):  # noqa: ANN001, ANN202
        sx, sy, dx, dy = (v[:, :, None] for v in side)  # (nb, 2, 1)
        o1, o2, a, b = (ell[:, k][None, None, :] for k in range(4))  # (1, 1, q)
        ia2, ib2 = 1.0 / (a * a), 1.0 / (b * b)
        ex, ey = sx - o1, sy - o2
        lam = -(ex * dx * ia2 + ey * dy * ib2) / (dx * dx * ia2 + dy * dy * ib2)
        lam = jnp.clip(lam, -0.5, 0.5)
        px, py = ex + lam * dx, ey + lam * dy
        return 0.5 * (px * px * ia2 + py * py * ib2 - 1.0)  # (nb, 2, q)

    def line_R(side, seg):  # noqa: ANN001, ANN202
        sx, sy, dx, dy = (v[:, :, None] for v in side)
        a1, b1, a2, b2 = (seg[:, k][None, None, :] for k in range(4))
        ux, uy = a2 - a1, b2 - b1
        beta0 = jnp.clip(gdiv((sx - a1) * dy - (sy - b1) * dx, ux * dy - uy * dx), 0.0, 1.0)
        qx0, qy0 = a1 + beta0 * ux, b1 + beta0 * uy
        gamma = jnp.clip(((qx0 - sx) * dx + (qy0 - sy) * dy) / (dx * dx + dy * dy), -0.5, 0.5)
        px, py = sx + gamma * dx, sy + gamma * dy
        beta = jnp.clip(((px - a1) * ux + (py - b1) * uy) / (ux * ux + uy * uy), 0.0, 1.0)
        rx, ry = px - (a1 + beta * ux), py - (b1 + beta * uy)
        return 0.5 * (rx * rx + ry * ry)

    def lyapunov(x, p):  # noqa: ANN001, ANN202
        lengths, A = get(p, "lengths"), get(p, "half_length")
        B = get(p, "half_width")
        tau = get(p, "target")
        vmax, wmax, thmax = get(p, "limits")
        eta1, eta2 = get(p, "workspace")
        alpha = get(p, "alpha")
        th = x[2:nb + 2]
        v, w = x[nb + 2], x[nb + 3]
        F = 0.5 * ((x[0] - tau[0]) ** 2 + (x[1] - tau[1]) ** 2)
        V = F + 0.5 * (v * v + w * w)
        S = jnp.concatenate([jnp.stack([0.5 * (vmax * vmax - v * v), 0.5 * (wmax * wmax - w * w)]),
                             0.5 * (thmax * thmax - (th[1:] - th[:-1]) ** 2)])
        total = jnp.sum(alpha / S)
        X, Y, c, s = poses(x, lengths)
        short, long = sides(X, Y, c, s, A, B)
        if q:
            ell = get(p, "ellipses")
            total += jnp.sum(get(p, "xi") / ellipse_W(short, ell))
            total += jnp.sum(get(p, "xi_star") / ellipse_W(long, ell))
        if m:
            seg = get(p, "lines")
            total += jnp.sum(get(p, "varsigma") / line_R(short, seg))
            total += jnp.sum(get(p, "varsigma_star") / line_R(long, seg))
        cx = X[:, None] + lat4[None, :] * B[:, None] * s[:, None] + lon4[None, :] * A[:, None] * c[:, None]
        cy = Y[:, None] - lat4[None, :] * B[:, None] * c[:, None] + lon4[None, :] * A[:, None] * s[:, None]
        total += jnp.sum(get(p, "chi") / (0.5 * (eta1 * eta1 - cx * cx)))
        total += jnp.sum(get(p, "chi_star") / (0.5 * (eta2 * eta2 - cy * cy)))
        return V + F * total

    grad_L = jax.grad(lyapunov, argnums=0)

    def rhs(x, p):  # noqa: ANN001, ANN202
        g = grad_L(x, p)
        lengths = get(p, "lengths")
        tau = get(p, "target")
        vmax, wmax, _ = get(p, "limits")
        alpha = get(p, "alpha")
        d1, d2 = get(p, "delta")
        th = x[2:nb + 2]
        v, w = x[nb + 2], x[nb + 3]
        half_l0 = 0.5 * lengths[0]
        c0, s0 = jnp.cos(th[0]), jnp.sin(th[0])
        dth = th[:-1] - th[1:]  # theta_{i-1} - theta_i, i = 1..n
        chain = jnp.concatenate([jnp.ones(1), jnp.cumprod(jnp.cos(dth))[:-1]])[:n]
        a_tr = jnp.sin(dth) * chain / lengths[1:]  # theta_i' = v a_tr_i
        f1 = g[0] * c0 + g[1] * s0 + jnp.sum(g[3:nb + 2] * a_tr)
        f2 = -half_l0 * g[0] * s0 + half_l0 * g[1] * c0 + g[2]
        F = 0.5 * ((x[0] - tau[0]) ** 2 + (x[1] - tau[1]) ** 2)
        S1 = 0.5 * (vmax * vmax - v * v)
        S2 = 0.5 * (wmax * wmax - w * w)
        sigma1 = -(d1 * v + f1) / (1.0 + alpha[0] * F / (S1 * S1))
        sigma2 = -(d2 * w + f2) / (1.0 + alpha[1] * F / (S2 * S2))
        return jnp.concatenate([jnp.stack([v * c0 - w * half_l0 * s0, v * s0 + w * half_l0 * c0, w]),
                                v * a_tr, jnp.stack([sigma1, sigma2])])

    @partial(jax.jit, static_argnums=(3,))
    def rk4(x0, p, dt, nsteps):  # noqa: ANN001, ANN202
        def step(x, _):  # noqa: ANN001, ANN202
            k1 = rhs(x, p)
            k2 = rhs(x + 0.5 * dt * k1, p)
            k3 = rhs(x + 0.5 * dt * k2, p)
            k4 = rhs(x + dt * k3, p)
            return x + dt / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4), None

        x, _ = lax.scan(step, x0, None, length=nsteps)
        return x

    return {"lyapunov": jax.jit(lyapunov), "gradient": jax.jit(grad_L), "rhs": jax.jit(rhs), "rk4": rk4,
            "block": lambda out: out.block_until_ready(), "jnp": jnp}


def main() -> int:
    """Child-process mode (run_all.py): confined to one core before JAX starts, time the RK4 loop
    interleaved with the generated plain RK4, print one JSON object."""
    import argparse
    import json
    import sys
    import time
    from pathlib import Path

    ap = argparse.ArgumentParser()
    for name in ("--n", "--q", "--m", "--repeats"):
        ap.add_argument(name, type=int, required=True)
    ap.add_argument("--data", required=True)
    args = ap.parse_args()
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})  # before any thread exists: XLA then sees one core
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import common
    import numpy as np

    d = np.load(args.data)
    p, x0, dt = d["params"], d["start"], float(d["dt"])
    gen_steps, jax_steps = int(d["gen_steps"]), int(d["jax_steps"])
    J = build(args.n, args.q, args.m)
    gen = common.fixed_rk4(common.load_kernels(args.n, args.q, args.m))
    gen(x0, p, dt, 2)
    x_final = np.asarray(J["rk4"](x0, p, dt, jax_steps))
    out = {"per_step": [], "cpu_per_step": [], "gen_per_step": []}
    for _ in range(args.repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        J["rk4"](x0, p, dt, jax_steps).block_until_ready()
        out["per_step"].append((time.perf_counter() - t0) / jax_steps)
        out["cpu_per_step"].append((time.process_time() - c0) / jax_steps)
        t0 = time.perf_counter()
        gen(x0, p, dt, gen_steps)
        out["gen_per_step"].append((time.perf_counter() - t0) / gen_steps)
    print(json.dumps({**out, "x_final": x_final.tolist(), "cpu_set": sorted(os.sched_getaffinity(0)),
                      "load": common.loadavg()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
