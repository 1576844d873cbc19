"""Random scenes where the train meets something that moves: ``crossing`` and ``passing``.

Two families of ``ntrailer fields`` (docs/escape.md's benchmark), each a seeded scenario
document run through the ordinary loader:

* ``crossing``: one n-trailer train on a straight route (as the static families: start at
  x = -40, target at x = 85) and one ellipse that waits beside the route, crosses it at
  ``level * v_max`` and stops on the other side, timed to reach the route about when the train
  does (earlier or later by up to half of that time), at a random point of the route;
* ``passing``: ``scenarios/trains/swap.toml``'s two 4-trailer trains swapping sides through the
  gap (``level`` wide) of a wall at x = 0, with the gap's height, the start and target heights
  and the start headings drawn at random.

A draw whose start or target the loader refuses is drawn again (the same seed always gives the
same scene).
"""

from __future__ import annotations

import copy

import numpy as np

from .kernels import PROJECT_ROOT
from .scenario import ScenarioError, parse, read_toml

CROSSING_CONTROL = {"xi": 0.5, "xi_star": 0.5}  # ellipse barriers felt early enough to react (moving_small)
MOTION_CONTROL = {"compensation": 1.0, "eps": 0.5}  # as the bundled moving scenes (docs/moving_obstacles.md)
TYPICAL_SPEED = 0.6  # share of v_max: the train's mean speed on the way, for timing the crossing
ATTEMPTS = 200  # draws tried before a scene is reported as invalid


def crossing(doc: dict, rng: np.random.Generator, level: float) -> None:
    """Add the crossing ellipse to ``doc`` (a one-train document with its start and target)."""
    v_max = doc["limits"]["v_max"]
    speed = level * v_max
    s = np.array(doc["start"]["position"], float)
    t = np.array(doc["target"]["position"], float)
    along = (t - s) / np.linalg.norm(t - s)
    normal = np.array([-along[1], along[0]]) * (1.0 if rng.random() < 0.5 else -1.0)
    u = rng.uniform(0.3, 0.7)
    meet = s + u * (t - s)
    a, b = (round(float(rng.uniform(2.0, 4.0)), 2) for _ in range(2))
    before, after = (float(rng.uniform(15.0, 28.0)) for _ in range(2))
    t_meet = float(np.linalg.norm(meet - s)) / (TYPICAL_SPEED * v_max) * rng.uniform(0.5, 1.5)
    t_leave = max(t_meet - before / speed, 0.0)
    first = meet - normal * speed * (t_meet - t_leave) if t_leave == 0.0 else meet - normal * before
    points = ([[round(t_leave, 3), *map(float, np.round(first, 3))]] if t_leave > 0.0 else [])
    points += [[round(t_meet, 3), *map(float, np.round(meet, 3))],
               [round(t_meet + after / speed, 3), *map(float, np.round(meet + normal * after, 3))]]
    doc["ellipses"] = [{"centre": [round(float(first[0]), 3), round(float(first[1]), 3)], "semi_axes": [a, b],
                        "motion": {"waypoints": points}}]
    doc["control"].update(CROSSING_CONTROL)
    doc["moving"] = dict(MOTION_CONTROL)


def passing(rng: np.random.Generator, gap: float, name: str) -> dict:
    """swap.toml with the gap ``gap`` wide at a random height, random start and target heights and
    random start headings (every body of a train in line)."""
    base = read_toml(PROJECT_ROOT / "scenarios" / "trains" / "swap.toml")
    eta2 = base["workspace"]["eta2"]
    for _ in range(ATTEMPTS):
        doc = copy.deepcopy(base)
        centre = float(rng.uniform(-eta2 + gap / 2 + 8.0, eta2 - gap / 2 - 8.0))
        doc["lines"] = [{"from": [0.0, -eta2], "to": [0.0, round(centre - gap / 2, 2)]},
                        {"from": [0.0, round(centre + gap / 2, 2)], "to": [0.0, eta2]}]
        for train, forward in zip(doc["trains"], (0.0, 180.0)):
            n = train["robot"]["trailers"]
            heading = forward + float(rng.uniform(-30.0, 30.0))
            train["start"]["position"][1] = round(float(rng.uniform(-20.0, 20.0)), 2)
            train["start"]["angles_deg"] = [round(heading, 2)] * (n + 1)
            train["target"]["position"][1] = round(float(rng.uniform(-20.0, 20.0)), 2)
        doc["name"] = name
        try:
            parse(copy.deepcopy(doc), name)
        except ScenarioError:
            continue
        return doc
    raise ScenarioError(f"{name}: no admissible layout in {ATTEMPTS} draws")


def crossing_document(base: dict, rng: np.random.Generator, level: float, name: str) -> dict:
    """A one-train base document with a crossing ellipse the loader accepts."""
    for _ in range(ATTEMPTS):
        doc = copy.deepcopy(base)
        crossing(doc, rng, level)
        doc["name"] = name
        try:
            parse(copy.deepcopy(doc), name)
        except ScenarioError:
            continue
        return doc
    raise ScenarioError(f"{name}: no admissible crossing in {ATTEMPTS} draws")
