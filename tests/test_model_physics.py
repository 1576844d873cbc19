"""The model against physics and geometry, not against ``symbolic/``, for every kind of scene.

The derivation tests compare the generated kernels with SymPy's derivative of ``symbolic/``; a
mistake in the model itself passes them.  Here each property is one test, parametrised over the
kinds of scene (one train, static or among moving obstacles; several trains, static or among
moving obstacles), and checked against facts written in plain numpy from
``shared/paper/errata.md`` (tests/model_reference.py, no code shared with ``symbolic/`` or
``codegen/``) or against finite differences of a trajectory integrated here:

* no-slip kinematics (eq 1): at random states, each body's wheel-axle velocity by the chain rule
  on eq (2) is along its heading, the tractor's at speed v, its heading turning at omega, and the
  kernels' body positions (seen through the wall barriers) are eq (2)'s; along trajectories, the
  axle velocities by finite differences of the axle positions are along the headings too;
* every barrier by name (``layout.barrier_name``) equals the independent geometry (S1, S2, the
  hitch barriers, W and W* as the least elliptic value along the side, R and R* from
  ``geometry.segment_distance``, U and U* from the corners of eq 14), with each obstacle where
  ``scenario.motion.displacement`` puts it at time t, and each inter-train D_ij half the squared
  distance of the two rectangles (shapely); the kernels' smallest barrier is the minimum;
* the L-dot identity: dL/dt along a trajectory of the closed loop, by finite differences in time
  of the kernels' L, equals the kernels' L-dot and the derived value: -delta1 v^2 - delta2 omega^2
  summed over trains (<= 0, eq 18) for static scenes; among moving obstacles each train's own
  dL_a/dt (finite differences in t at fixed x) enters with its compensation (docs/trains.md).

The shapes are those the rest of the suite compiles: Scenarios 1 and 2 (n = 4 and 8) and the small
scenes of tests/data: moving_small (n = 1), trains_small and trains_moving_small (n = 0 and 1).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest
from model_reference import (
    NAME_PATTERNS,
    axle_points,
    axle_velocities,
    centres,
    corner,
    expected_barrier,
    normal,
    random_states,
    side_ends,
    side_samples_elliptic,
    unit,
    unpack,
)

from ntrailer_sym import layout, runner, scenario
from ntrailer_sym.kernels import PROJECT_ROOT
from ntrailer_sym.scenario import motion as moving

SCENARIOS = PROJECT_ROOT / "scenarios"
DATA = Path(__file__).parent / "data"
OBSTACLE_WEIGHTS = ("xi", "xi_star", "varsigma", "varsigma_star")  # weights of the W, W*, R, R* terms


KINDS = {
    "one-train": SCENARIOS / "scenario1.toml",
    "one-train-n8": SCENARIOS / "scenario2.toml",
    "one-train-moving": DATA / "moving_small.toml",
    "trains": DATA / "trains_small.toml",
    "trains-moving": DATA / "trains_moving_small.toml",
}
RUN_SECONDS = 30.0


@dataclass(frozen=True)
class Kind:
    """A scene, its module and a run of it (the states the trajectory tests start from)."""

    name: str
    sc: scenario.Scenario
    module: ModuleType
    run: object  # Trajectory

    @property
    def variant(self):  # noqa: ANN201
        return self.sc.variant

    @property
    def shapes(self) -> tuple[layout.Shape, ...]:
        return self.variant.shapes

    @property
    def xo(self) -> np.ndarray:
        return self.sc.state_offsets()

    @property
    def po(self) -> np.ndarray:
        return self.sc.param_offsets()

    @property
    def bo(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum([layout.barrier_count(sh) for sh in self.shapes])])

    def call(self, name: str, x: np.ndarray, t: float, p: np.ndarray, mo: np.ndarray):  # noqa: ANN201
        fn = getattr(self.module, name)
        return fn(x, t, p, mo) if self.variant.timed else fn(x, p)

    def train_params(self, p: np.ndarray, a: int) -> dict[str, np.ndarray]:
        sh = self.shapes[a]
        return unpack(sh, p[self.po[a]: self.po[a] + layout.param_size(sh)])


@pytest.fixture(scope="module", params=list(KINDS))
def kind(request) -> Kind:
    path = KINDS[request.param]
    doc = scenario.read_toml(path)
    doc.setdefault("integration", {}).update(t_final=RUN_SECONDS, record_every=1)
    doc["escape"] = {"enabled": False}  # one integration of the closed loop
    sc = scenario.parse(doc, path.name)
    module = runner.kernels_for(sc, quiet=True)
    assert sc.variant.timed == request.param.endswith("moving")
    assert sc.variant.several == request.param.startswith("trains")
    return Kind(request.param, sc, module, runner.run(sc, module=module).trajectory)


# ----------------------------------------------------------------------------- random scenes
def random_scene(kind: Kind, rng: np.random.Generator, own: bool = False):
    """(p, motions, mo, t): the scene's trains with their obstacles moved and resized at random
    (the same obstacles in every train's block), random constant velocities and a random time
    where the obstacles move.  ``own``: the scene's own obstacles and motions."""
    p, q, m = kind.sc.params().copy(), kind.variant.q, kind.variant.m
    if own:
        motions = tuple(kind.sc.motions) or (None,) * (q + m)
    else:
        ell = np.column_stack([rng.uniform(-40, 40, (q, 2)), rng.uniform(0.5, 6, (q, 2))]).ravel()
        lines = rng.uniform(-40, 40, (m, 4)).ravel()
        for a, sh in enumerate(kind.shapes):
            for name, values in (("ellipses", ell), ("lines", lines)):
                f = layout.field(sh, name)
                p[kind.po[a] + f.offset: kind.po[a] + f.offset + f.size] = values
        motions = tuple(moving.Motion.constant_velocity(*rng.uniform(-3, 3, 2)) for _ in range(q + m))
    if not kind.variant.timed:
        return p, (None,) * (q + m), np.zeros(0), 0.0
    return p, motions, moving.motion_vector(motions, kind.sc.motion_control), float(rng.uniform(0, 20))


def displaced(P: dict[str, np.ndarray], motions, t: float) -> dict[str, np.ndarray]:
    """The parameters by field with every obstacle where it is at time t (numpy.interp)."""
    q = len(P["ellipses"])
    shift = np.array([moving.displacement(mo_, t) for mo_ in motions]).reshape(-1, 2)
    return {**P, "ellipses": P["ellipses"] + np.hstack([shift[:q], np.zeros((q, 2))]),
            "lines": P["lines"] + np.hstack([shift[q:], shift[q:]])}


def random_state(kind: Kind, p: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    return np.concatenate([random_states(sh, kind.train_params(p, a), rng, 1)[0] for a, sh in enumerate(kind.shapes)])


def rk4(kind: Kind, x: np.ndarray, t: float, p: np.ndarray, mo: np.ndarray, h: float, steps: int):
    """The closed loop integrated here (classical RK4, fixed step h): (times, states)."""
    xs, ts = [x], [t]
    for _ in range(steps):
        k1 = kind.call("rhs", x, t, p, mo)
        k2 = kind.call("rhs", x + h / 2 * k1, t + h / 2, p, mo)
        k3 = kind.call("rhs", x + h / 2 * k2, t + h / 2, p, mo)
        k4 = kind.call("rhs", x + h * k3, t + h, p, mo)
        x, t = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + h
        xs.append(x)
        ts.append(t)
    return np.array(ts), np.array(xs)


def differences(series: list[np.ndarray], h: float, rtol: float = 1e-7):
    """Fourth-order central differences in time of each series (first axis: the steps h apart) at
    the points 4 .. len - 5, and where they are smooth: where the differences with step 2h agree
    to ``rtol`` of the largest value.  The closed loop is continuous but its derivative is not
    where a clamp switches or a barrier term turns on; such points get O(h) errors and are left out
    (a wrong model is just as smooth, so leaving them out hides nothing)."""
    out, ok = [], None
    for v in series:
        n = len(v)
        d1 = (-v[6:n - 2] + 8 * v[5:n - 3] - 8 * v[3:n - 5] + v[2:n - 6]) / (12 * h)
        d2 = (-v[8:] + 8 * v[6:n - 2] - 8 * v[2:n - 6] + v[:n - 8]) / (24 * h)
        gap = np.abs(d1 - d2).reshape(len(d1), -1).max(axis=1)
        good = gap <= rtol * (1.0 + np.abs(d1).max())
        ok = good if ok is None else ok & good
        out.append(d1)
    return out, ok


def windows(kind: Kind, count: int = 3):
    """(t, x) of records spread over the run, where the trains move: the trajectory tests start there."""
    traj = kind.run
    picks = [int(k) for k in np.linspace(0, len(traj.t) - 1, count + 2)[1:-1]]
    return [(float(traj.t[k]), traj.x[k].copy()) for k in picks]


# ----------------------------------------------------------------------------- no-slip kinematics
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


def assert_positions_match_kernel(bars: np.ndarray, shape: layout.Shape, x: np.ndarray,
                                  P: dict[str, np.ndarray]) -> None:
    """The kernels' body positions (seen through one train's wall barriers U, U* of every corner)
    are the positions of eq (2): (eta1^2 - 2 U_ij, eta2^2 - 2 U*_ij) = corner j squared."""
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


def test_no_slip_kinematics_at_random_states(kind):
    rng = np.random.default_rng(12)
    for _ in range(4):
        p, _, mo, t = random_scene(kind, rng)
        for _ in range(25):
            x = random_state(kind, p, rng)
            dx, bars = kind.call("rhs", x, t, p, mo), kind.call("barriers", x, t, p, mo)
            for a, sh in enumerate(kind.shapes):
                xa, dxa, P = x[kind.xo[a]: kind.xo[a + 1]], dx[kind.xo[a]: kind.xo[a + 1]], kind.train_params(p, a)
                assert np.all(np.isfinite(dxa[:-2])), x
                assert_kinematics(xa, dxa, P)
                assert_positions_match_kernel(bars[kind.bo[a]: kind.bo[a + 1]], sh, xa, P)


def test_no_slip_kinematics_along_trajectories(kind):
    """Every recorded state of a real run (the trains turning and bending) obeys eq (1), and along
    short trajectories integrated here each axle's velocity by central differences of its position
    is along its heading, the tractor's at speed v, its heading turning at omega."""
    traj, p, mo = kind.run, kind.sc.params(), kind.sc.motion_vector()
    h, moved, bent, smooth, points = 1e-3, 0.0, 0.0, 0, 0
    for t0, x0 in windows(kind):
        ts, xs = rk4(kind, x0, t0, p, mo, h, 48)
        for a in range(len(kind.shapes)):
            X, P = xs[:, kind.xo[a]: kind.xo[a + 1]], kind.train_params(p, a)
            nb = len(P["lengths"])
            axles = np.array([axle_points(x, P["lengths"]) for x in X])  # (steps, bodies, 2)
            (vel, thd), ok = differences([axles, X[:, 2: 2 + nb]], h)
            th, v, w = X[4:-4, 2: 2 + nb], X[4:-4, -2], X[4:-4, -1]
            scale = 1.0 + np.abs(v).max() + P["lengths"].sum() * (np.abs(w).max() + np.abs(thd).max())
            along = np.einsum("kbi,kbi->kb", vel, np.stack([np.cos(th), np.sin(th)], axis=-1))
            slip = np.einsum("kbi,kbi->kb", vel, np.stack([np.sin(th), -np.cos(th)], axis=-1))
            worst = np.abs(slip[ok]).max(initial=0.0)
            assert worst <= 1e-6 * scale, f"{kind.name}: lateral slip by differences {worst}"
            assert np.all(np.abs(along[ok, 0] - v[ok]) <= 1e-6 * scale), "the tractor's axle moves at speed v"
            assert np.all(np.abs(thd[ok, 0] - w[ok]) <= 1e-6 * scale), "the tractor's heading turns at omega"
            smooth, points = smooth + int(ok.sum()), points + len(ok)
            moved = max(moved, float(np.abs(v).max()))
            bent = max(bent, float(np.abs(np.diff(X[:, 2: 2 + nb], axis=1)).max()) if nb > 1 else bent)
    assert len(traj.t) > 500
    for x, t in zip(traj.x[::5], traj.t[::5]):
        dx = kind.call("rhs", x, float(t), p, mo)
        for a in range(len(kind.shapes)):
            assert_kinematics(x[kind.xo[a]: kind.xo[a + 1]], dx[kind.xo[a]: kind.xo[a + 1]], kind.train_params(p, a))
    assert smooth >= 0.7 * points, (smooth, points)
    assert moved > 0.3, "the trains should move in the windows, or the check is weak"
    assert bent > 0.05 or max(kind.variant.trains) == 0, "a train should bend, or the check is weak"


# ----------------------------------------------------------------------------- barriers by name
def test_every_barrier_by_name_matches_independent_geometry(kind):
    from shapely.geometry import Polygon

    rng = np.random.default_rng(3)
    clamped = sides = pairs = 0
    for scene in range(3):
        p, motions, mo, t = random_scene(kind, rng, own=scene == 0)
        for _ in range(8):
            x = random_state(kind, p, rng)
            bars = kind.call("barriers", x, t, p, mo)
            assert len(bars) == kind.module.N_BARRIERS
            rects = []
            for a, sh in enumerate(kind.shapes):
                xa, P = x[kind.xo[a]: kind.xo[a + 1]], displaced(kind.train_params(p, a), motions, t)
                names = [layout.barrier_name(sh, k) for k in range(layout.barrier_count(sh))]
                assert len(set(names)) == len(names)
                c = centres(xa, P["lengths"])
                got, want = bars[kind.bo[a]: kind.bo[a + 1]], np.array([expected_barrier(nm, xa, P, sh.n, c)
                                                                          for nm in names])
                bad = np.abs(got - want) > 1e-9 * (1 + np.abs(want))
                assert not bad.any(), [(names[k], got[k], want[k]) for k in np.nonzero(bad)[0][:5]]
                # W is the elliptic form at some point of the side: never above its value at any sampled point
                for k, name in enumerate(names):
                    mt = NAME_PATTERNS["ellipse"].match(name)
                    if not mt:
                        continue
                    body, obstacle, side, j = int(mt.group(1)), int(mt.group(3)) - 1, mt.group(5), int(mt.group(6))
                    s1, s2 = side_ends(c[body], xa[2 + body], P["half_length"][body], P["half_width"][body], side, j)
                    samples = side_samples_elliptic(s1, s2, P["ellipses"][obstacle])
                    assert got[k] <= samples.min() + 1e-9 * (1 + abs(samples.min())), (k, name)
                    clamped += int(np.argmin(samples) in (0, len(samples) - 1))
                    sides += 1
                rects.append([Polygon([corner(c[i], xa[2 + i], P["half_length"][i], P["half_width"][i], j)
                                       for j in (1, 3, 2, 4)]) for i in range(sh.bodies)])
                for i, r in enumerate(rects[-1]):  # a proper rectangle 2A x 2B, corners in order
                    assert r.area == pytest.approx(4 * P["half_length"][i] * P["half_width"][i], rel=1e-12)
            # every inter-train barrier D_ij: half the squared distance of two disjoint rectangles
            pair_offsets = getattr(kind.module, "PAIR_BARRIER_OFFSETS", ())
            for (a, b), base in zip(getattr(kind.module, "PAIRS", ()), pair_offsets):
                for i, ri in enumerate(rects[a]):
                    for j, rj in enumerate(rects[b]):
                        if not ri.intersects(rj):
                            assert bars[base + i * len(rects[b]) + j] == pytest.approx(0.5 * ri.distance(rj) ** 2,
                                                                                       rel=1e-9), (a, b, i, j)
                            pairs += 1
            # the smallest barrier and its index, as the integrator sees them
            out, cols = kind.call("evaluate", x, t, p, mo), kind.variant.record_columns
            assert out[cols.index("minb")] == bars.min() and int(out[cols.index("h")]) == int(np.argmin(bars))
    assert pairs > 20 or not kind.variant.several
    # sides whose least value is at an end point (the clamp active) and sides where it is inside
    assert 0.015 * sides < clamped < sides, (clamped, sides)


# ----------------------------------------------------------------------------- the L-dot identity
def train_time_derivative(kind: Kind, x: np.ndarray, t: float, p: np.ndarray, mo: np.ndarray, a: int,
                          e: float = 1e-3) -> float:
    """dL_a/dt of train a at fixed x by central differences in t of the kernels' L with every other
    train's obstacle weights 0 (the inter-train terms do not depend on t)."""
    pa = p.copy()
    for b, sh in enumerate(kind.shapes):
        if b != a:
            for name in OBSTACLE_WEIGHTS:
                f = layout.field(sh, name)
                pa[kind.po[b] + f.offset: kind.po[b] + f.offset + f.size] = 0.0
    L = [kind.call("lyapunov", x, t + k * e, pa, mo) for k in (-2, -1, 1, 2)]
    return (-L[3] + 8 * L[2] - 8 * L[1] + L[0]) / (12 * e)


def derived_ldot(kind: Kind, x: np.ndarray, t: float, p: np.ndarray, mo: np.ndarray) -> tuple[float, float]:
    """(the derived L-dot, the largest |dL_a/dt|): the sum over trains of -delta1 v^2 - delta2
    omega^2, plus among moving obstacles dL_a/dt - kappa max(dL_a/dt, 0) s_a / (s_a + eps^2),
    s_a = v_a^2 + omega_a^2 (docs/moving_obstacles.md, docs/trains.md)."""
    total, largest = 0.0, 0.0
    for a in range(len(kind.shapes)):
        c = kind.sc.train_scenario(a).control
        v, w = x[kind.xo[a + 1] - 2], x[kind.xo[a + 1] - 1]
        total += -c.delta1 * v**2 - c.delta2 * w**2
        if kind.variant.timed:
            lt, mc, s = train_time_derivative(kind, x, t, p, mo, a), kind.sc.motion_control, v**2 + w**2
            total += lt - mc.kappa * max(lt, 0.0) * s / (s + mc.eps**2)
            largest = max(largest, abs(lt))
    return total, largest


def test_ldot_identity_along_trajectories(kind):
    """dL/dt of the closed loop by differences in time of L along trajectories integrated here is
    the kernels' L-dot and the derived value (<= 0 where the obstacles are static, eq 18)."""
    p, mo, h = kind.sc.params(), kind.sc.motion_vector(), 2e-3
    checked = skipped = 0
    largest_lt = largest_ldot = 0.0
    for t0, x0 in windows(kind):
        ts, xs = rk4(kind, x0, t0, p, mo, h, 32)
        (fd,), ok = differences([np.array([kind.call("lyapunov", x, t, p, mo) for t, x in zip(ts, xs)])], h)
        ldot = np.array([kind.call("lyapunov_dot", x, t, p, mo) for t, x in zip(ts[4:-4], xs[4:-4])])
        scale = max(1.0, float(np.abs(ldot).max()))
        for k in np.nonzero(ok)[0]:
            x, t = xs[k + 4], float(ts[k + 4])
            target, lt = derived_ldot(kind, x, t, p, mo)
            assert abs(fd[k] - ldot[k]) <= 1e-6 * scale, (kind.name, t, fd[k], ldot[k])
            assert abs(target - ldot[k]) <= 1e-6 * scale, (kind.name, t, target, ldot[k])
            if not kind.variant.timed:
                assert fd[k] <= 1e-6 * scale and ldot[k] <= 1e-12 * scale, (kind.name, t, ldot[k])
            largest_lt = max(largest_lt, lt)
        checked, skipped = checked + int(ok.sum()), skipped + int((~ok).sum())
        largest_ldot = max(largest_ldot, float(np.abs(ldot).max()))
    assert checked >= 0.8 * (checked + skipped) and checked >= 30, (checked, skipped)
    assert largest_ldot > 1.0  # the trains move: L-dot is not trivially 0
    if kind.variant.timed:
        assert largest_lt > 1e-3, largest_lt  # the obstacles' motion enters L

