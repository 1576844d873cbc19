"""Independent CasADi (SX) implementation of the same L, for comparison.

Written from the equations (errata-corrected paper), not from the generated code: the
scalar expression graph of L is built with Python loops over bodies, sides and obstacles,
``casadi.gradient`` gives dL/dx (reverse mode on the SX graph), the closed loop and one
RK4 step are SX Functions, and ``step.mapaccum(N)`` runs N steps, evaluated by CasADi's
SX virtual machine (no C code generation / JIT).
"""

from __future__ import annotations


def available() -> tuple[bool, str]:
    try:
        import casadi  # noqa: F401
    except ImportError as err:
        return False, f"casadi not installed ({err}); install the bench extra: pip install -e '.[bench]'"
    return True, ""


def build(n: int, q: int, m: int):  # noqa: ANN201
    """CasADi Functions for shape (n, q, m): lyapunov, gradient, rhs, step(x, p, dt) and rk4(N)."""
    import casadi as ca

    from ntrailer_sym import layout

    shape = layout.Shape(n, q, m)
    nb = n + 1
    nx = shape.state_size
    x = ca.SX.sym("x", nx)
    p = ca.SX.sym("p", layout.param_size(shape))
    dt = ca.SX.sym("dt")
    fields = {f.name: f for f in layout.param_fields(shape)}

    def par(name, k=0):  # noqa: ANN001, ANN202
        return p[fields[name].offset + k]

    def clamp(t, lo, hi):  # noqa: ANN001, ANN202
        return ca.fmin(ca.fmax(t, lo), hi)

    def gdiv(num, den):  # noqa: ANN001, ANN202
        zero = den == 0
        return ca.if_else(zero, 0, num / ca.if_else(zero, 1, den))

    th = [x[2 + i] for i in range(nb)]
    v, w = x[nb + 2], x[nb + 3]
    cos_, sin_ = [ca.cos(t) for t in th], [ca.sin(t) for t in th]

    # body centres, eq (2): hitch recursion
    Xs, Ys = [x[0]], [x[1]]
    hx = x[0] - 0.5 * par("lengths", 0) * cos_[0]
    hy = x[1] - 0.5 * par("lengths", 0) * sin_[0]
    for i in range(1, nb):
        li = par("lengths", i)
        Xs.append(hx - 0.5 * li * cos_[i])
        Ys.append(hy - 0.5 * li * sin_[i])
        hx, hy = hx - li * cos_[i], hy - li * sin_[i]

    tau1, tau2 = par("target", 0), par("target", 1)
    F = 0.5 * ((x[0] - tau1) ** 2 + (x[1] - tau2) ** 2)
    V = F + 0.5 * (v * v + w * w)
    vmax, wmax, thmax = par("limits", 0), par("limits", 1), par("limits", 2)
    eta1, eta2 = par("workspace", 0), par("workspace", 1)

    terms = [par("alpha", 0) / (0.5 * (vmax * vmax - v * v)), par("alpha", 1) / (0.5 * (wmax * wmax - w * w))]
    for i in range(1, nb):
        terms.append(par("alpha", i + 1) / (0.5 * (thmax * thmax - (th[i] - th[i - 1]) ** 2)))

    for i in range(nb):
        X, Y, c, s = Xs[i], Ys[i], cos_[i], sin_[i]
        A, B = par("half_length", i), par("half_width", i)
        for j in (1, 2):
            g = (-1.0) ** j
            short = (X - g * A * c, Y - g * A * s, 2 * B * s, -2 * B * c)
            long = (X + g * B * s, Y - g * B * c, 2 * A * c, 2 * A * s)
            for kind, (sx, sy, dx, dy) in (("short", short), ("long", long)):
                wname = "xi" if kind == "short" else "xi_star"
                for l in range(q):
                    o1, o2 = par("ellipses", 4 * l), par("ellipses", 4 * l + 1)
                    a, b = par("ellipses", 4 * l + 2), par("ellipses", 4 * l + 3)
                    ia2, ib2 = 1 / (a * a), 1 / (b * b)
                    ex, ey = sx - o1, sy - o2
                    lam = clamp(-(ex * dx * ia2 + ey * dy * ib2) / (dx * dx * ia2 + dy * dy * ib2), -0.5, 0.5)
                    px, py = ex + lam * dx, ey + lam * dy
                    W = 0.5 * (px * px * ia2 + py * py * ib2 - 1)
                    terms.append(par(wname, (i * 2 + j - 1) * q + l) / W)
                sname = "varsigma" if kind == "short" else "varsigma_star"
                for k in range(m):
                    a1, b1 = par("lines", 4 * k), par("lines", 4 * k + 1)
                    a2, b2 = par("lines", 4 * k + 2), par("lines", 4 * k + 3)
                    ux, uy = a2 - a1, b2 - b1
                    beta0 = clamp(gdiv((sx - a1) * dy - (sy - b1) * dx, ux * dy - uy * dx), 0, 1)
                    qx0, qy0 = a1 + beta0 * ux, b1 + beta0 * uy
                    gamma = clamp(((qx0 - sx) * dx + (qy0 - sy) * dy) / (dx * dx + dy * dy), -0.5, 0.5)
                    px, py = sx + gamma * dx, sy + gamma * dy
                    beta = clamp(((px - a1) * ux + (py - b1) * uy) / (ux * ux + uy * uy), 0, 1)
                    rx, ry = px - (a1 + beta * ux), py - (b1 + beta * uy)
                    terms.append(par(sname, (i * 2 + j - 1) * m + k) / (0.5 * (rx * rx + ry * ry)))
        for j in range(1, 5):
            lat, lon = -((-1.0) ** j), (-1.0) ** (j // 2)
            cx = X + lat * B * s + lon * A * c
            cy = Y - lat * B * c + lon * A * s
            terms.append(par("chi", i * 4 + j - 1) / (0.5 * (eta1 * eta1 - cx * cx)))
            terms.append(par("chi_star", i * 4 + j - 1) / (0.5 * (eta2 * eta2 - cy * cy)))

    L = V + F * ca.sum1(ca.vertcat(*terms))
    grad = ca.gradient(L, x)

    # kinematics (1) and controllers (18)
    half_l0 = 0.5 * par("lengths", 0)
    a_tr, chain = [], 1
    for i in range(1, nb):
        if i >= 2:
            chain = chain * ca.cos(th[i - 2] - th[i - 1])
        a_tr.append(ca.sin(th[i - 1] - th[i]) * chain / par("lengths", i))
    f1 = grad[0] * cos_[0] + grad[1] * sin_[0] + sum(grad[2 + i] * a_tr[i - 1] for i in range(1, nb))
    f2 = -half_l0 * grad[0] * sin_[0] + half_l0 * grad[1] * cos_[0] + grad[2]
    S1 = 0.5 * (vmax * vmax - v * v)
    S2 = 0.5 * (wmax * wmax - w * w)
    sigma1 = -(par("delta", 0) * v + f1) / (1 + par("alpha", 0) * F / (S1 * S1))
    sigma2 = -(par("delta", 1) * w + f2) / (1 + par("alpha", 1) * F / (S2 * S2))
    dxs = [v * cos_[0] - w * half_l0 * sin_[0], v * sin_[0] + w * half_l0 * cos_[0], w,
           *(v * a for a in a_tr), sigma1, sigma2]
    rhs = ca.Function("rhs", [x, p], [ca.vertcat(*dxs)])
    k1 = rhs(x, p)
    k2 = rhs(x + 0.5 * dt * k1, p)
    k3 = rhs(x + 0.5 * dt * k2, p)
    k4 = rhs(x + dt * k3, p)
    step = ca.Function("rk4_step", [x, p, dt], [x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    cache: dict[int, ca.Function] = {}

    def rk4(nsteps: int) -> ca.Function:
        """Function(x0, p, dt) -> states after 1..nsteps steps (nx x nsteps)."""
        if nsteps not in cache:
            cache[nsteps] = step.mapaccum("rk4_steps", nsteps)
        return cache[nsteps]

    return {"lyapunov": ca.Function("L", [x, p], [L]), "gradient": ca.Function("grad", [x, p], [grad]),
            "rhs": rhs, "step": step, "rk4": rk4,
            "step_ops": int(step.n_instructions()), "rhs_ops": int(rhs.n_instructions())}
