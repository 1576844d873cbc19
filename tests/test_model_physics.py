"""The model against physics and geometry, not against ``symbolic/``.

The derivation tests compare the generated kernels with SymPy's derivative of ``symbolic/``;
a mistake in the model itself passes them.  This file checks the generated kernels against
facts written here from ``shared/paper/errata.md`` in plain numpy, sharing no code with
``symbolic/`` or ``codegen/``:

* kinematics (eq 1): each body's wheel axle moves along its heading (no lateral slip), the
  tractor's rear axle moves at speed v and its heading turns at omega; the bodies form one
  chain (the hitch point from the front body equals the one from the rear body, eq 2);
* every barrier value, looked up by its name in ``layout.barrier_name``, equals the value
  computed here from the independent geometry (S1, S2, the hitch barriers, W and W* as the
  least elliptic value along the side, R and R* from ``geometry.segment_distance``, U and
  U* from the corners of eq 14), and the kernels' smallest-barrier index is the argmin;
* the same for modules with moving obstacles (each obstacle where ``scenario.motion.displacement`` puts it)
  and several trains (each train's barriers, and every inter-train D_ij against shapely);
* the guarded integrator's failure reports: a real run into an ellipse names the body, the
  obstacle and the side; "L increased" and "non-finite" are produced and reported.

The kernels are the committed modules for Scenarios 1 and 2 (compiled once per session and
shared with the scenario tests).
"""

from __future__ import annotations

import copy
import math
import re
import tomllib
from dataclasses import replace

import numpy as np
import pytest

from ntrailer_sym import check, geometry, integrate, kernels, layout, runner, scenario
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.scenario import motion as moving
from ntrailer_sym.variant import Variant

SCENARIOS = PROJECT_ROOT / "scenarios"
GENERATED = PROJECT_ROOT / "generated"


def load_doc(name: str) -> dict:
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


@pytest.fixture(scope="module", params=["scenario1", "scenario2"])
def case(request):
    sc = scenario.load(SCENARIOS / f"{request.param}.toml")
    shape = sc.shape
    module = kernels.load(shape.n, shape.q, shape.m, sc.mdt, directory=GENERATED, quiet=True)
    return sc, module


def unpack(shape: layout.Shape, p: np.ndarray) -> dict[str, np.ndarray]:
    """The parameter vector by field name (the layout is data, shared with the kernels)."""
    return {f.name: p[f.offset: f.offset + f.size].reshape(f.shape) for f in layout.param_fields(shape)}


# ----------------------------------------------------------------------------- independent geometry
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


def random_scene(sc: scenario.Scenario, rng: np.random.Generator) -> np.ndarray:
    """The scenario's robot with its obstacles moved and resized at random (same shape)."""
    shape = sc.shape
    p = sc.params().copy()
    f_e, f_l = layout.field(shape, "ellipses"), layout.field(shape, "lines")
    p[f_e.offset: f_e.offset + f_e.size] = np.column_stack(
        [rng.uniform(-40, 40, (shape.q, 2)), rng.uniform(0.5, 6, (shape.q, 2))]).ravel()
    p[f_l.offset: f_l.offset + f_l.size] = rng.uniform(-40, 40, (shape.m, 4)).ravel()
    return p


# ----------------------------------------------------------------------------- kinematics (eq 1, 2)
def assert_kinematics(x: np.ndarray, dx: np.ndarray, P: dict[str, np.ndarray]) -> None:
    lengths = P["lengths"]
    nb = len(lengths)
    th = x[2: 2 + nb]
    v, w = x[-2], x[-1]
    scale = 1.0 + abs(v) + lengths.sum() * (abs(w) + np.abs(dx[2: 2 + nb]).max())
    assert dx[2] == pytest.approx(w, rel=1e-14, abs=1e-14), "tractor heading must turn at omega"
    vel = axle_velocities(x, dx, lengths)
    # the tractor's rear axle moves along its heading at speed v
    assert vel[0] @ unit(th[0]) == pytest.approx(v, rel=1e-12, abs=1e-13 * scale)
    # no lateral slip at any wheel axle: the axle velocity is along the body's heading
    slip = np.array([vel[i] @ normal(th[i]) for i in range(nb)])
    assert np.all(np.abs(slip) <= 1e-12 * scale), f"lateral slip per body {slip}"
    # the chain holds together: the hitch from the front body's rear end equals the rear body's front end
    c = centres(x, lengths)
    for i in range(1, nb):
        from_front = c[i - 1] - lengths[i - 1] / 2 * unit(th[i - 1])
        from_rear = c[i] + lengths[i] / 2 * unit(th[i])
        assert np.allclose(from_front, from_rear, rtol=0, atol=1e-12 * (1 + np.abs(c).max())), i


def assert_positions_match_kernel(module, x: np.ndarray, p: np.ndarray, P: dict[str, np.ndarray]) -> None:
    """The kernels' body positions (seen through the wall barriers U, U* of every corner) are
    the positions of eq (2): (eta1^2 - 2 U_ij, eta2^2 - 2 U*_ij) = corner j squared."""
    shape = layout.Shape(module.N_TRAILERS, module.N_ELLIPSES, module.N_LINES)
    bars = module.barriers(x, p)
    c = centres(x, P["lengths"])
    th = x[2: 3 + shape.n]
    eta1, eta2 = P["workspace"]
    per_body = layout.barriers_per_body(shape)
    for i in range(shape.bodies):
        base = 2 + shape.n + i * per_body + 4 * shape.q + 4 * shape.m
        for j in range(1, 5):
            z = corner(c[i], th[i], P["half_length"][i], P["half_width"][i], j)
            got = np.array([eta1**2 - 2 * bars[base + 2 * (j - 1)], eta2**2 - 2 * bars[base + 2 * (j - 1) + 1]])
            assert np.allclose(got, z**2, rtol=1e-12, atol=1e-12 * max(eta1, eta2) ** 2), (i, j, got, z**2)


def test_kinematics_no_slip_at_random_states(case):
    sc, module = case
    rng = np.random.default_rng(12)
    for _ in range(4):
        p = random_scene(sc, rng)
        P = unpack(sc.shape, p)
        for x in random_states(sc.shape, P, rng, 25):
            dx = module.rhs(x, p)
            assert np.all(np.isfinite(dx[:-2])), x
            assert_kinematics(x, dx, P)
            assert_positions_match_kernel(module, x, p, P)


def test_kinematics_no_slip_along_a_trajectory(case):
    """Every recorded state of a real run (the train turning and bending) obeys eq (1)."""
    sc, module = case
    sc = replace(sc, integration=replace(sc.integration, t_final=30.0, record_every=5))
    traj = runner.run(sc, module=module).trajectory
    assert traj.outcome == "timeout" and len(traj.t) > 500
    p = sc.params()
    P = unpack(sc.shape, p)
    bends = np.abs(np.diff(traj.x[:, 2: 3 + sc.shape.n], axis=1)).max()
    assert bends > 0.05, "the run should bend the train, or the check is weak"
    for x in traj.x:
        assert_kinematics(x, module.rhs(x, p), P)
    assert_positions_match_kernel(module, traj.x[len(traj.x) // 2], p, P)


# ----------------------------------------------------------------------------- barriers by name
def test_every_barrier_by_name_matches_independent_geometry(case):
    sc, module = case
    shape = sc.shape
    names = [layout.barrier_name(shape, k) for k in range(layout.barrier_count(shape))]
    assert len(set(names)) == len(names) == module.N_BARRIERS
    ellipse_sides = [(k, NAME_PATTERNS["ellipse"].match(name)) for k, name in enumerate(names)]
    ellipse_sides = [(k, int(mt.group(1)), int(mt.group(3)) - 1, mt.group(5), int(mt.group(6)))
                     for k, mt in ellipse_sides if mt]
    assert len(ellipse_sides) == 4 * shape.q * shape.bodies
    rng = np.random.default_rng(3)
    clamped = 0
    for scene in range(3):
        p = sc.params() if scene == 0 else random_scene(sc, rng)
        P = unpack(shape, p)
        for x in random_states(shape, P, rng, 8):
            bars = module.barriers(x, p)
            c = centres(x, P["lengths"])
            want = np.array([expected_barrier(name, x, P, shape.n, c) for name in names])
            bad = np.abs(bars - want) > 1e-9 * (1 + np.abs(want))
            assert not bad.any(), [(names[k], bars[k], want[k]) for k in np.nonzero(bad)[0][:5]]
            # W is the elliptic form at some point of the side: never above its value at any sampled point
            for k, body, obstacle, side, j in ellipse_sides:
                s1, s2 = side_ends(c[body], x[2 + body], P["half_length"][body], P["half_width"][body], side, j)
                samples = side_samples_elliptic(s1, s2, P["ellipses"][obstacle])
                assert bars[k] <= samples.min() + 1e-9 * (1 + abs(samples.min())), (k, names[k])
                clamped += int(np.argmin(samples) in (0, len(samples) - 1))
            # the smallest barrier and its index, as the integrator sees them
            out = module.evaluate(x, p)
            assert out[4] == bars.min() and int(out[5]) == int(np.argmin(bars)), (out[4:], bars.min())
    assert clamped > 50  # many sides whose least value is at an end point (the clamp active)


# ----------------------------------------------------------------------------- every kind of variant
# The same two properties for modules with moving obstacles and with several trains: each train's
# kinematics is eq (1) without slip, and every barrier by name is the independent geometry, with each
# obstacle where ``scenario.motion.displacement`` puts it at time t, and each inter-train barrier D_ij half
# the squared distance of the two rectangles (shapely). Shapes shared with test_derivation.
TIMED_VARIANTS = [Variant.single(1, 1, 1, timed=True), Variant((0, 1), 1, 1, timed=True)]


@pytest.fixture(scope="module", params=TIMED_VARIANTS, ids=["moving", "trains-moving"])
def timed_case(request):
    return request.param, kernels.load(request.param, quiet=True)


def timed_scene(variant: Variant, rng: np.random.Generator):
    """Every train's parameters (obstacles and walls shared), the obstacles' motion, a time."""
    ps = []
    for sh in variant.shapes:
        p = check.random_params(sh, rng)
        for name in ("ellipses", "lines", "workspace"):
            f0, f = layout.field(variant.shapes[0], name), layout.field(sh, name)
            p[f.offset: f.offset + f.size] = (ps[0] if ps else p)[f0.offset: f0.offset + f0.size]
        ps.append(p)
    motions = tuple(moving.Motion.constant_velocity(*rng.uniform(-3, 3, 2)) for _ in range(variant.q + variant.m))
    mo = moving.motion_vector(motions, moving.MotionControl())
    p = np.concatenate([*ps, [0.05]]) if variant.several else ps[0]
    return ps, p, motions, mo, float(rng.uniform(0, 20))


def displaced(shape: layout.Shape, p: np.ndarray, motions, t: float) -> dict[str, np.ndarray]:
    """The parameters by field with every obstacle where it is at time t."""
    P = unpack(shape, p)
    shift = np.array([moving.displacement(mo_, t) for mo_ in motions]).reshape(-1, 2)
    P["ellipses"] = P["ellipses"] + np.hstack([shift[: shape.q], np.zeros((shape.q, 2))])
    P["lines"] = P["lines"] + np.hstack([shift[shape.q:], shift[shape.q:]])
    return P


def train_states(variant: Variant, ps, rng: np.random.Generator) -> np.ndarray:
    parts = []
    for sh, p in zip(variant.shapes, ps):
        parts.append(random_states(sh, unpack(sh, p), rng, 1)[0])
    return np.concatenate(parts)


def rectangles(x: np.ndarray, P: dict[str, np.ndarray], n: int) -> list:
    from shapely.geometry import Polygon

    c = centres(x, P["lengths"])
    out = [Polygon([corner(c[i], x[2 + i], P["half_length"][i], P["half_width"][i], j) for j in (1, 3, 2, 4)])
           for i in range(n + 1)]
    for i, r in enumerate(out):  # a proper rectangle 2A x 2B, corners in order
        assert r.area == pytest.approx(4 * P["half_length"][i] * P["half_width"][i], rel=1e-12)
    return out


def test_every_kind_of_variant_moves_without_slip(timed_case):
    variant, module = timed_case
    rng = np.random.default_rng(21)
    xo = np.concatenate([[0], np.cumsum([sh.state_size for sh in variant.shapes])])
    for _ in range(20):
        ps, p, motions, mo, t = timed_scene(variant, rng)
        x = train_states(variant, ps, rng)
        dx = module.rhs(x, t, p, mo)
        for a, sh in enumerate(variant.shapes):
            assert np.all(np.isfinite(dx[xo[a]: xo[a + 1] - 2])), x
            assert_kinematics(x[xo[a]: xo[a + 1]], dx[xo[a]: xo[a + 1]], unpack(sh, ps[a]))


def test_every_kind_of_variants_barriers_by_name_match_independent_geometry(timed_case):
    variant, module = timed_case
    rng = np.random.default_rng(22)
    xo = np.concatenate([[0], np.cumsum([sh.state_size for sh in variant.shapes])])
    bo = np.concatenate([[0], np.cumsum([layout.barrier_count(sh) for sh in variant.shapes])])
    checked_pairs = 0
    for _ in range(12):
        ps, p, motions, mo, t = timed_scene(variant, rng)
        x = train_states(variant, ps, rng)
        bars = module.barriers(x, t, p, mo)
        assert len(bars) == module.N_BARRIERS
        for a, sh in enumerate(variant.shapes):
            P, xa = displaced(sh, ps[a], motions, t), x[xo[a]: xo[a + 1]]
            names = [layout.barrier_name(sh, k) for k in range(layout.barrier_count(sh))]
            want = np.array([expected_barrier(name, xa, P, sh.n) for name in names])
            got = bars[bo[a]: bo[a + 1]]
            bad = np.abs(got - want) > 1e-9 * (1 + np.abs(want))
            assert not bad.any(), [(names[k], got[k], want[k]) for k in np.nonzero(bad)[0][:5]]
        if variant.several:
            (a, b), base = module.PAIRS[0], module.PAIR_BARRIER_OFFSETS[0]
            Pa, Pb = unpack(variant.shapes[a], ps[a]), unpack(variant.shapes[b], ps[b])
            ra = rectangles(x[xo[a]: xo[a + 1]], Pa, variant.trains[a])
            rb = rectangles(x[xo[b]: xo[b + 1]], Pb, variant.trains[b])
            for i, ri in enumerate(ra):
                for j, rj in enumerate(rb):
                    if ri.intersects(rj):
                        continue  # D_ij is the distance only between disjoint rectangles
                    want = 0.5 * ri.distance(rj) ** 2
                    assert bars[base + i * len(rb) + j] == pytest.approx(want, rel=1e-9), (i, j)
                    checked_pairs += 1
        out = module.evaluate(x, t, p, mo)
        minb = out[2] if variant.several else out[4]
        assert minb == bars.min()
    assert checked_pairs > 0 or not variant.several


# ----------------------------------------------------------------------------- failure reports
def test_left_domain_run_names_body_obstacle_and_side():
    """Scenario 1 driving east into an ellipse across its path with negligible ellipse weights:
    the guard cannot keep the tractor out at dt_min = 1e-4 and reports which barrier went
    non-positive; independent geometry confirms that body, obstacle and side."""
    doc = load_doc("scenario1")
    doc["target"]["position"] = [50.0, 50.0]
    doc["ellipses"][2]["centre"] = [-5.0, 50.0]
    doc["ellipses"][2]["semi_axes"] = [3.0, 4.0]
    doc["control"]["xi"] = doc["control"]["xi_star"] = 1e-12
    doc["integration"].update(t_final=60.0, dt_min=1e-4)
    doc["escape"] = {"enabled": False}  # the guard's report of one integration, not a route around
    sc = scenario.parse(doc, "crash.toml")
    result = runner.run(sc)
    s = result.summary
    assert s["outcome"] == "left-domain", s
    assert s["failure"].startswith("barrier not positive at t="), s["failure"]
    assert s["failure"].endswith("body 0 (tractor) vs ellipse 3: W (short side j=1)"), s["failure"]
    # geometry: at the last accepted state the tractor's front side is what nearly touches ellipse 3
    x = result.trajectory.x[-1]
    g = geometry.RobotGeometry.of(sc.robot.lengths, sc.robot.half_lengths, sc.robot.half_width)
    rep = geometry.clearance_report(x, g, sc.ellipse_array(), sc.line_array(), *sc.workspace)
    assert (rep.body, rep.kind, rep.index) == (0, geometry.KIND_ELLIPSE, 2) and 0 < rep.minimum < 1e-2
    c, th = centres(x, np.array(sc.robot.lengths))[0], x[2]
    A, B = sc.robot.half_lengths[0], sc.robot.half_width
    ell = sc.ellipse_array()[2]
    sides = {(kind, j): side_min_elliptic(*side_ends(c, th, A, B, kind, j), ell)
             for kind in ("short", "long") for j in (1, 2)}
    assert min(sides, key=sides.get) == ("short", 1)
    # and the summary line printed by `ntrailer run` carries the same name
    assert "ellipse 3: W (short side j=1)" in runner.one_line(s)


def test_l_increase_is_produced_and_reported():
    """With no round-off allowance (l_rtol = l_atol = 0) the train stalled in front of a large
    ellipse makes L rise by round-off, and with dt_min = dt no refinement is allowed: the run
    ends as left-domain with the 'L increased' kind and the size of the rise."""
    doc = load_doc("scenario1")
    doc["ellipses"][2]["semi_axes"] = [7.0, 4.0]
    doc["integration"].update(t_final=40.0, l_rtol=0.0, l_atol=0.0, dt_min=doc["integration"]["dt"])
    doc["escape"] = {"enabled": False}  # the stall in front of the ellipse is the point here
    sc = scenario.parse(doc, "trap.toml")
    s = runner.run(sc).summary
    assert s["outcome"] == "left-domain", s
    mt = re.fullmatch(r"L increased beyond round-off at t=(\S+) with dt below (\S+): (.+) \(L rose by (\S+)\)",
                      s["failure"])
    assert mt, s["failure"]
    rise = float(mt.group(4))
    assert 0.0 < rise < 1e-9 * s["L_start"]  # a round-off rise, which the default allowance accepts
    assert mt.group(3) in {layout.barrier_name(sc.shape, k) for k in range(layout.barrier_count(sc.shape))}


def test_non_finite_start_is_reported_by_real_kernels():
    sc = scenario.load(SCENARIOS / "scenario1.toml")
    module = runner.kernels_for(sc, quiet=True)
    p = sc.params()
    p[layout.field(sc.shape, "delta").offset] = np.nan
    traj = integrate.integrate(module, sc.initial_state(), p, target=sc.target, target_radius=sc.target_radius,
                               options=replace(sc.integration, t_final=1.0))
    assert traj.outcome == "left-domain"
    assert traj.failure.startswith("non-finite value at t=0 "), traj.failure


def test_default_allowance_accepts_the_same_round_off():
    """The run of test_l_increase... with the default l_rtol, l_atol does not fail there."""
    doc = copy.deepcopy(load_doc("scenario1"))
    doc["ellipses"][2]["semi_axes"] = [7.0, 4.0]
    doc["integration"].update(t_final=40.0, dt_min=doc["integration"]["dt"])
    s = runner.run(scenario.parse(doc, "trap.toml")).summary
    assert s["outcome"] in ("timeout", "stalled"), s
