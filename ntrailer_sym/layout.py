"""Runtime data layout shared by the generator, the kernels and the Python side.

Every number a kernel needs (geometry, obstacles, limits, control and convergence
parameters) lives in one flat float64 vector ``p``.  Its layout depends only on the
shape (n, q, m), so one compiled module serves every scenario and sweep of that shape.
The barrier list has a fixed order too, so a failing barrier index can be named.
"""

from __future__ import annotations

from dataclasses import dataclass
from math import prod

#: Largest trailer count any input may ask for: sizes are checked against it before anything
#: of size n is built (SymPy generation and numba compilation grow quickly with n).
MAX_TRAILERS = 64


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple[int, ...]
    offset: int
    doc: str

    @property
    def size(self) -> int:
        return prod(self.shape)


@dataclass(frozen=True)
class Shape:
    """Problem shape: n trailers, q ellipses, m line segments."""

    n: int
    q: int
    m: int

    def __post_init__(self) -> None:
        for label, value in (("n", self.n), ("q", self.q), ("m", self.m)):
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"shape {label} must be a non-negative integer, got {value!r}")

    @property
    def bodies(self) -> int:
        return self.n + 1

    @property
    def state_size(self) -> int:
        return self.n + 5


def state_names(n: int) -> tuple[str, ...]:
    """State order x = (x0, y0, theta0..thetan, v, omega)."""
    return ("x0", "y0", *(f"theta{i}" for i in range(n + 1)), "v", "omega")


def param_fields(shape: Shape) -> tuple[Field, ...]:
    nb, q, m = shape.bodies, shape.q, shape.m
    spec: list[tuple[str, tuple[int, ...], str]] = [
        ("lengths", (nb,), "l_0..l_n, axle-to-hitch lengths used by the kinematics (1) and positions (2)"),
        ("half_length", (nb,), "A_i = (l_i + 2 eps1)/2, half length of body i's protective rectangle"),
        ("half_width", (nb,), "B = (b + 2 eps2)/2, half width of body i's protective rectangle"),
        ("target", (2,), "tau1, tau2"),
        ("limits", (3,), "v_max, omega_max = v_max tan(phi_max)/l_0, theta_max"),
        ("workspace", (2,), "eta1, eta2"),
        ("ellipses", (q, 4), "per ellipse: centre o1, o2, semi-axes a, b"),
        ("lines", (m, 4), "per segment: a1, b1, a2, b2 (endpoints)"),
        ("alpha", (nb + 1,), "alpha_1..alpha_{n+2}, weights of S_1..S_{n+2}"),
        ("xi", (nb, 2, q), "xi_ijl, weight of W_ijl (short side j of body i vs ellipse l)"),
        ("xi_star", (nb, 2, q), "xi*_ijl, weight of W*_ijl (long side j)"),
        ("varsigma", (nb, 2, m), "varsigma_ijk, weight of R_ijk (short side j vs segment k)"),
        ("varsigma_star", (nb, 2, m), "varsigma*_ijk, weight of R*_ijk (long side j)"),
        ("chi", (nb, 4), "chi_ij, weight of U_ij (corner j vs walls x = +-eta1)"),
        ("chi_star", (nb, 4), "chi*_ij, weight of U*_ij (corner j vs walls y = +-eta2)"),
        ("delta", (2,), "delta1, delta2, convergence parameters"),
    ]
    fields = []
    offset = 0
    for name, fshape, doc in spec:
        field = Field(name, fshape, offset, doc)
        fields.append(field)
        offset += field.size
    return tuple(fields)


def param_size(shape: Shape) -> int:
    last = param_fields(shape)[-1]
    return last.offset + last.size


def field(shape: Shape, name: str) -> Field:
    for f in param_fields(shape):
        if f.name == name:
            return f
    raise KeyError(name)


# ----------------------------------------------------------------------------- barriers
def barriers_per_body(shape: Shape) -> int:
    return 4 * shape.q + 4 * shape.m + 8


def barrier_count(shape: Shape) -> int:
    return 2 + shape.n + shape.bodies * barriers_per_body(shape)


def body_label(i: int) -> str:
    return "tractor" if i == 0 else f"trailer {i}"


def barrier_name(shape: Shape, index: int) -> str:
    """Human-readable name of barrier ``index`` in the kernels' fixed order.

    Order: S1 (speed), S2 (turn rate), S_{2+i} (hitch i); then per body i:
    for each ellipse l: W_i1l, W_i2l, W*_i1l, W*_i2l; for each segment k: R_i1k, R_i2k,
    R*_i1k, R*_i2k; then corners j = 1..4: U_ij, U*_ij.
    """
    if not 0 <= index < barrier_count(shape):
        raise IndexError(index)
    if index == 0:
        return "S1: speed limit |v| < v_max"
    if index == 1:
        return "S2: turn-rate limit |omega| < v_max tan(phi_max)/l0"
    if index < 2 + shape.n:
        i = index - 1
        return f"S{index + 1}: bending angle of hitch {i} (|theta{i} - theta{i - 1}| < theta_max)"
    rest = index - 2 - shape.n
    body, local = divmod(rest, barriers_per_body(shape))
    who = f"body {body} ({body_label(body)})"
    if local < 4 * shape.q:
        ell, k = divmod(local, 4)
        kind = "W (short side" if k < 2 else "W* (long side"
        return f"{who} vs ellipse {ell + 1}: {kind} j={k % 2 + 1})"
    local -= 4 * shape.q
    if local < 4 * shape.m:
        seg, k = divmod(local, 4)
        kind = "R (short side" if k < 2 else "R* (long side"
        return f"{who} vs line {seg + 1}: {kind} j={k % 2 + 1})"
    local -= 4 * shape.m
    corner, k = divmod(local, 2)
    wall = "U (walls x = +-eta1)" if k == 0 else "U* (walls y = +-eta2)"
    return f"{who} corner {corner + 1} vs workspace: {wall}"


# Coordinates of the integrator's state: "accurate" (target offset, v = v_max tanh u,
# omega = omega_max tanh r) or "direct" (x as the paper writes it). Here, not in symbolic/, so
# that loading a scenario never imports SymPy.
STATE_COORDINATES: tuple[str, ...] = ("accurate", "direct")
