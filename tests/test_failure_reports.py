"""The guarded integrator's failure reports, produced by real runs of the real kernels: a run
into an ellipse names the body, the obstacle and the side (confirmed by independent geometry,
tests/model_reference.py); "L increased" and "non-finite" are produced and reported."""

from __future__ import annotations

import copy
import re
import tomllib
from dataclasses import replace

import numpy as np
from model_reference import centres, side_ends, side_min_elliptic

from ntrailer_sym import geometry, integrate, layout, runner, scenario
from ntrailer_sym.kernels import PROJECT_ROOT

SCENARIOS = PROJECT_ROOT / "scenarios"


def load_doc(name: str) -> dict:
    return tomllib.loads((SCENARIOS / f"{name}.toml").read_text())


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
