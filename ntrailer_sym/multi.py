"""Scenarios with several trains in one workspace (TOML, parsed as data) -> frozen dataclasses.

A file with a ``[[trains]]`` array holds the shared parts at the top level (``name``,
``description``, ``mdt``, ``workspace``, ``ellipses``, ``lines``, ``integration``) and, per
train, the tables of a single-train scenario (``robot``, ``start``, ``target``, ``limits``,
``control``, ``convergence``) with an optional ``name``. ``[interaction]`` holds ``weight``,
rho: the weight of each inter-train barrier (F_a + F_b) rho / D_ij. Each train is validated by
the single-train loader (errors name ``trains[k].FIELD``); the starts must keep every pair of
bodies of different trains apart (independent geometry).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import geometry, layout, multi_geometry
from .integrate import IntegrationOptions
from .scenario import Scenario, ScenarioError, parse, read_toml

SHARED = ("name", "description", "mdt", "workspace", "ellipses", "lines", "integration")
TRAIN_TABLES = {"name", "robot", "start", "target", "limits", "control", "convergence"}
TOP = set(SHARED) | {"trains", "interaction"}
MAX_TRAINS = 8


@dataclass(frozen=True)
class MultiScenario:
    name: str
    source: str
    trains: tuple[Scenario, ...]  # each with the shared workspace, obstacles and integration
    train_names: tuple[str, ...]
    weight: float  # rho, weight of the inter-train barriers

    @property
    def mdt(self) -> str:
        return self.trains[0].mdt

    @property
    def integration(self) -> IntegrationOptions:
        return self.trains[0].integration

    @property
    def shapes(self) -> tuple[int, ...]:
        return tuple(t.robot.trailers for t in self.trains)

    @property
    def q(self) -> int:
        return len(self.trains[0].ellipses)

    @property
    def m(self) -> int:
        return len(self.trains[0].lines)

    # the scene interface: what the runtime reads of any scene (shared parts from the first train)
    def train_scenario(self, k: int) -> Scenario:
        return self.trains[k]

    @property
    def variant(self):  # noqa: ANN201
        from .variant import Variant
        return Variant(self.shapes, self.q, self.m, self.mdt)

    def __getattr__(self, name: str):  # noqa: ANN204
        if name in ("workspace", "ellipses", "lines", "motions", "motion_control", "escape", "is_moving",
                    "ellipse_array", "line_array", "description"):
            return getattr(self.trains[0], name)
        raise AttributeError(name)

    def state_offsets(self) -> np.ndarray:
        sizes = [t.shape.state_size for t in self.trains]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def param_offsets(self) -> np.ndarray:
        sizes = [layout.param_size(t.shape) for t in self.trains]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def initial_state(self) -> np.ndarray:
        return np.concatenate([t.initial_state() for t in self.trains])

    def params(self) -> np.ndarray:
        """Every train's own parameter vector in order, then rho."""
        return np.concatenate([*(t.params() for t in self.trains), [self.weight]])


def is_multi(data: Any) -> bool:
    return isinstance(data, dict) and "trains" in data


def _fail(source: str, where: str, reason: str) -> ScenarioError:
    return ScenarioError(f"{source}: {where}: {reason}")


def parse_multi(data: dict, source: str = "<scenario>") -> MultiScenario:
    unknown = sorted(set(data) - TOP)
    if unknown:
        raise _fail(source, unknown[0], "unknown key")
    trains_raw = data["trains"]
    if not isinstance(trains_raw, list) or not trains_raw:
        raise _fail(source, "trains", "must be a non-empty array of tables ([[trains]])")
    if len(trains_raw) > MAX_TRAINS:
        raise _fail(source, "trains", f"at most {MAX_TRAINS} trains, got {len(trains_raw)}")
    inter = data.get("interaction", {})
    if not isinstance(inter, dict):
        raise _fail(source, "interaction", "must be a table")
    if sorted(set(inter) - {"weight"}):
        raise _fail(source, f"interaction.{sorted(set(inter) - {'weight'})[0]}", "unknown key")
    weight = inter.get("weight", 0.01)
    if isinstance(weight, bool) or not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight <= 0:
        raise _fail(source, "interaction.weight", f"must be a positive number, got {weight!r}")
    shared = {k: data[k] for k in SHARED if k in data and k != "name"}
    trains, names = [], []
    for k, raw in enumerate(trains_raw):
        where = f"trains[{k}]"
        if not isinstance(raw, dict):
            raise _fail(source, where, "must be a table")
        bad = sorted(set(raw) - TRAIN_TABLES)
        if bad:
            raise _fail(source, f"{where}.{bad[0]}", "unknown key")
        tname = raw.get("name", f"train {k + 1}")
        if not isinstance(tname, str):
            raise _fail(source, f"{where}.name", "must be a string")
        doc = {**shared, **{key: val for key, val in raw.items() if key != "name"}, "name": tname}
        try:
            train = parse(doc, source)
        except ScenarioError as err:
            text = str(err)
            prefix = f"{source}: "
            body = text[len(prefix):] if text.startswith(prefix) else text
            field = body.split(":", 1)[0].split(".")[0].split("[")[0]
            if field in TRAIN_TABLES:
                body = f"{where}.{body}"
            raise ScenarioError(prefix + body) from None
        if train.is_moving:
            raise _fail(source, "ellipses", "moving obstacles are not supported with several trains")
        trains.append(train)
        names.append(tname)
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise _fail(source, "name", "must be a string")
    scenario = MultiScenario(name, source, tuple(trains), tuple(names), float(weight))
    check_starts_apart(scenario)
    return scenario


def rectangles(train: Scenario, x: np.ndarray) -> np.ndarray:
    rb = train.robot
    return geometry.body_rectangles(x, np.array(rb.lengths), rb.half_lengths, np.full(rb.trailers + 1, rb.half_width))


def check_starts_apart(scenario: MultiScenario) -> None:
    rects = [rectangles(t, t.initial_state()) for t in scenario.trains]
    for a in range(len(rects)):
        for b in range(a + 1, len(rects)):
            c = multi_geometry.rectangle_rectangle_clearance_many(rects[a][:, None], rects[b][None, :])
            if np.min(c) <= 0.0:
                i, j = np.unravel_index(int(np.argmin(c)), c.shape)
                raise _fail(scenario.source, f"trains[{b}].start.position",
                            f"{layout.body_label(int(j))} (with clearances) overlaps {layout.body_label(int(i))} "
                            f"of trains[{a}]")


def load_multi(path: str | Path) -> MultiScenario:
    return parse_multi(read_toml(path), str(path))
