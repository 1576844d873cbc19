"""Facts of the model written out in plain numpy from ``shared/paper/errata.md``, sharing no code
with ``symbolic/`` or ``codegen/``: the body chain (eq 2), each wheel axle's position, the sides
and corners of the protective rectangles (eqs 6, 7, 9, 10, 14) and the value every barrier must
have by its name (``layout.barrier_name``).  tests/test_model_physics.py and
tests/test_failure_reports.py check the generated kernels against them."""

from __future__ import annotations

import math
import re

import numpy as np

from ntrailer_sym import geometry, layout


def unpack(shape: layout.Shape, p: np.ndarray) -> dict[str, np.ndarray]:
    """The parameter vector by field name (the layout is data, shared with the kernels)."""
    return {f.name: p[f.offset: f.offset + f.size].reshape(f.shape) for f in layout.param_fields(shape)}


def unit(th):
    return np.array([np.cos(th), np.sin(th)])


def normal(th):
    """Lateral direction m = (sin th, -cos th) (errata notation)."""
    return np.array([np.sin(th), -np.cos(th)])


def centres(x: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Body centres (n+1, 2) from eq (2) as corrected, written out as the explicit sum:
    x_i = x0 - (l0/2) cos th0 - sum_{k=1}^{i-1} l_k cos th_k - (l_i/2) cos th_i."""
    nb = len(lengths)
    th = x[2: 2 + nb]
    out = [np.array([x[0], x[1]])]
    for i in range(1, nb):
        c = np.array([x[0], x[1]]) - lengths[0] / 2 * unit(th[0]) - lengths[i] / 2 * unit(th[i])
        for k in range(1, i):
            c = c - lengths[k] * unit(th[k])
        out.append(c)
    return np.array(out)


def axle_velocities(x: np.ndarray, dx: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """d/dt of each body's wheel-axle point (n+1, 2), by the chain rule on the position formula.

    Tractor: the rear axle, P_0 = (x0, y0) - (l0/2) u_0 (the state point is the midpoint
    between the axles). Trailer i: its axle is l_i behind its hitch, P_i = P_{i-1} - l_i u_i
    (zero hitch offset). With d u_k / dt = th_k' (-sin th_k, cos th_k)."""
    nb = len(lengths)
    th, thd = x[2: 2 + nb], dx[2: 2 + nb]

    def du(k):
        return thd[k] * np.array([-np.sin(th[k]), np.cos(th[k])])

    vel = [np.array([dx[0], dx[1]]) - lengths[0] / 2 * du(0)]
    for i in range(1, nb):
        vel.append(vel[-1] - lengths[i] * du(i))
    return np.array(vel)


def axle_points(x: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Each body's wheel-axle point (n+1, 2): the tractor's rear axle P_0 = (x0, y0) - (l0/2) u_0,
    trailer i's axle l_i behind its hitch, P_i = P_{i-1} - l_i u_i (zero hitch offset)."""
    nb = len(lengths)
    th = x[2: 2 + nb]
    out = [np.array([x[0], x[1]]) - lengths[0] / 2 * unit(th[0])]
    for i in range(1, nb):
        out.append(out[-1] - lengths[i] * unit(th[i]))
    return np.array(out)


def side_ends(c: np.ndarray, th: float, A: float, B: float, kind: str, j: int):
    """Side j of a body's protective rectangle (eqs 6, 7, 9, 10 with the errata's exponent fix).

    Short side j: points C - (-1)^j A u + lambda 2B m; long side j: C + (-1)^j B m + lambda 2A u;
    lambda in [-1/2, 1/2]."""
    u, m, sg = unit(th), normal(th), (-1.0) ** j
    mid, half = (c - sg * A * u, B * m) if kind == "short" else (c + sg * B * m, A * u)
    return mid - half, mid + half


def side_min_elliptic(s1: np.ndarray, s2: np.ndarray, ell: np.ndarray) -> float:
    """min over the side of (1/2)((z1-o1)^2/a^2 + (z2-o2)^2/b^2 - 1): a quadratic in the side
    parameter, minimised in closed form over the side (what exact-mode W must equal)."""
    e = ell[2:]
    r0, d = (s1 - ell[:2]) / e, (s2 - s1) / e
    t = float(np.clip(-(r0 @ d) / (d @ d), 0.0, 1.0))
    r = r0 + t * d
    return 0.5 * (r @ r - 1.0)


def side_samples_elliptic(s1: np.ndarray, s2: np.ndarray, ell: np.ndarray, k: int = 257) -> np.ndarray:
    t = np.linspace(0.0, 1.0, k)[:, None]
    r = (s1 + t * (s2 - s1) - ell[:2]) / ell[2:]
    return 0.5 * (np.sum(r * r, axis=1) - 1.0)


def corner(c: np.ndarray, th: float, A: float, B: float, j: int) -> np.ndarray:
    """Corner j = 1..4 of eq (14) with floor(j/2) (errata):
    (x_i - (-1)^j B sin th + (-1)^floor(j/2) A cos th, y_i + (-1)^j B cos th + (-1)^floor(j/2) A sin th)."""
    s_lat, s_lon = (-1.0) ** j, (-1.0) ** (j // 2)
    return np.array([c[0] - s_lat * B * math.sin(th) + s_lon * A * math.cos(th),
                     c[1] + s_lat * B * math.cos(th) + s_lon * A * math.sin(th)])


BODY = r"body (\d+) \((tractor|trailer \d+)\)"
NAME_PATTERNS = {
    "S1": re.compile(r"S1: speed limit \|v\| < v_max$"),
    "S2": re.compile(r"S2: turn-rate limit \|omega\| < v_max tan\(phi_max\)/l0$"),
    "hitch": re.compile(r"S(\d+): bending angle of hitch (\d+) \(\|theta(\d+) - theta(\d+)\| < theta_max\)$"),
    "ellipse": re.compile(BODY + r" vs ellipse (\d+): (W\*?) \((short|long) side j=(\d)\)$"),
    "line": re.compile(BODY + r" vs line (\d+): (R\*?) \((short|long) side j=(\d)\)$"),
    "corner": re.compile(BODY + r" corner (\d) vs workspace: (U\*?) \(walls ([xy]) = \+-eta([12])\)$"),
}


def expected_barrier(name: str, x: np.ndarray, P: dict[str, np.ndarray], n: int,
                     body_centres: np.ndarray | None = None) -> float:
    """The value barrier ``name`` must have at state x, from the geometry of its name alone."""
    matches = {kind: pat.match(name) for kind, pat in NAME_PATTERNS.items()}
    hits = [(kind, mt) for kind, mt in matches.items() if mt]
    assert len(hits) == 1, f"barrier name not understood: {name!r}"
    kind, mt = hits[0]
    v, w = x[-2], x[-1]
    v_max, w_max, th_max = P["limits"]
    th = x[2: 3 + n]
    if kind == "S1":
        return 0.5 * (v_max**2 - v**2)
    if kind == "S2":
        return 0.5 * (w_max**2 - w**2)
    if kind == "hitch":
        s_index, i, a, b = (int(g) for g in mt.groups())
        assert (s_index, a, b) == (i + 2, i, i - 1), name   # S_{2+i} bends hitch i: theta_i - theta_{i-1}
        assert 1 <= i <= n, name
        return 0.5 * (th_max**2 - (th[i] - th[i - 1]) ** 2)
    body = int(mt.group(1))
    assert mt.group(2) == ("tractor" if body == 0 else f"trailer {body}"), name
    assert 0 <= body <= n, name
    c = (centres(x, P["lengths"]) if body_centres is None else body_centres)[body]
    A, B = P["half_length"][body], P["half_width"][body]
    if kind in ("ellipse", "line"):
        obstacle, symbol, side, j = int(mt.group(3)) - 1, mt.group(4), mt.group(5), int(mt.group(6))
        assert symbol.endswith("*") == (side == "long") and j in (1, 2), name
        s1, s2 = side_ends(c, th[body], A, B, side, j)
        if kind == "ellipse":
            return side_min_elliptic(s1, s2, P["ellipses"][obstacle])
        seg = P["lines"][obstacle]
        return 0.5 * geometry.segment_distance(s1, s2, seg[:2], seg[2:]) ** 2
    j, symbol, axis, eta = int(mt.group(3)), mt.group(4), mt.group(5), int(mt.group(6))
    assert (axis, eta) == (("x", 1) if symbol == "U" else ("y", 2)) and 1 <= j <= 4, name
    z = corner(c, th[body], A, B, j)
    eta1, eta2 = P["workspace"]
    return 0.5 * (eta1**2 - z[0] ** 2) if symbol == "U" else 0.5 * (eta2**2 - z[1] ** 2)


def random_states(shape: layout.Shape, P: dict[str, np.ndarray], rng: np.random.Generator, count: int) -> np.ndarray:
    """States with the train near an obstacle half of the time (clamps in every regime)."""
    v_max, w_max, th_max = P["limits"]
    spots = np.concatenate([P["ellipses"][:, :2], 0.5 * (P["lines"][:, :2] + P["lines"][:, 2:])])
    out = []
    for k in range(count):
        heading = rng.uniform(-np.pi, np.pi)
        thetas = heading + np.concatenate([[0.0], np.cumsum(rng.uniform(-0.9, 0.9, shape.n) * th_max)])
        near = spots[rng.integers(len(spots))] + rng.uniform(-8, 8, 2) if k % 2 else rng.uniform(-40, 40, 2)
        out.append(np.concatenate([near, thetas, [rng.uniform(-0.95, 0.95) * v_max, rng.uniform(-0.95, 0.95) * w_max]]))
    return np.array(out)
