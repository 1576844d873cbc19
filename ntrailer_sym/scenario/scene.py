"""One scene: 1..8 trains in one bounded workspace among ellipses and segments, each static or
moving, and the one loader every scenario file goes through.

A file without ``[[trains]]`` is a scene with one train; ``Scenario`` then answers the
one-train questions (``robot``, ``start_position``, ``shape``, ...) directly. Every change
to a scene (``with_changes``) is re-parsed by the same loader as a file, so the library
refuses exactly what the command line refuses.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

import ntrailer_sym.scenario.tables as tables  # the module itself (its parsers are named by table)

from .. import layout
from ..escape.options import ESCAPE_KEYS, EscapeOptions, parse_options
from ..integrate import IntegrationOptions, OptionError
from ..layout import Shape
from ..variant import Variant
from .checks import check_scene
from .model import Control, Ellipse, Limits, Robot, Segment, Train, dotted_path, freeze, plain, set_path, thaw
from .motion import Motion, MotionControl, motion_vector
from .reader import (
    DEFAULT_INTERACTION,
    MAX_TRAINS,
    Reader,
    ScenarioError,
    display_path,
    read_toml,
    show,
    unknown_key_reason,
)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    source: str  # file it came from
    mdt: str
    workspace: tuple[float, float]  # eta1, eta2
    ellipses: tuple[Ellipse, ...]
    lines: tuple[Segment, ...]
    integration: IntegrationOptions
    escape: EscapeOptions = EscapeOptions()  # [escape]: route-following escape from local minima
    # moving obstacles (scenario/motion.py): one entry per ellipse then segment, None = static; () = none moves
    motions: tuple[Motion | None, ...] = ()
    motion_control: MotionControl = MotionControl()
    trains: tuple[Train, ...]
    interaction: float = DEFAULT_INTERACTION  # rho, weight of each inter-train barrier
    document: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}), compare=False, repr=False)

    # ------------------------------------------------------------------ one train
    def _train(self) -> Train:
        if len(self.trains) != 1:
            raise ValueError(f"{self.name}: a scene with {len(self.trains)} trains has no single robot, start "
                             "or target: use .trains[k] or .train_scenario(k)")
        return self.trains[0]

    robot = property(lambda self: self._train().robot)
    start_position = property(lambda self: self._train().start_position)
    start_angles = property(lambda self: self._train().start_angles)
    start_velocity = property(lambda self: self._train().start_velocity)
    start_omega = property(lambda self: self._train().start_omega)
    target = property(lambda self: self._train().target)
    target_radius = property(lambda self: self._train().target_radius)
    limits = property(lambda self: self._train().limits)
    control = property(lambda self: self._train().control)
    omega_max = property(lambda self: self._train().omega_max)

    @property
    def shape(self) -> Shape:
        return Shape(self._train().robot.trailers, len(self.ellipses), len(self.lines))

    # ------------------------------------------------------------------ the whole scene
    @property
    def is_moving(self) -> bool:
        return any(mo is not None for mo in self.motions)

    @property
    def variant(self) -> Variant:
        """What kernel module runs this scene."""
        return Variant(tuple(t.robot.trailers for t in self.trains), len(self.ellipses), len(self.lines),
                       self.mdt, timed=self.is_moving)

    def train_scenario(self, k: int) -> Scenario:
        """A one-train scene of train k with every shared part (workspace, obstacles, motions,
        integration, escape): for per-train planning and checks. The train's name is its name."""
        if len(self.trains) == 1 and k in (0, -1):
            return self
        train = self.trains[k]
        doc = {key: value for key, value in self.document.items() if key in tables.SHARED}
        tables_k = self.document.get("trains", ())[k] if "trains" in self.document else {}
        doc.update({key: value for key, value in tables_k.items() if key in tables.TRAIN_TABLES})
        doc["name"] = train.name
        return replace(self, name=train.name, trains=(train,), interaction=DEFAULT_INTERACTION,
                       document=MappingProxyType(doc))

    def state_offsets(self) -> np.ndarray:
        """Where each train's state starts in the joint state (and the total, last)."""
        return np.concatenate([[0], np.cumsum([t.state_size for t in self.trains])]).astype(np.int64)

    def param_offsets(self) -> np.ndarray:
        """Where each train's parameter block starts in ``params()`` (then rho, at the last)."""
        sizes = [layout.param_size(Shape(t.robot.trailers, len(self.ellipses), len(self.lines)))
                 for t in self.trains]
        return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)

    def initial_state(self) -> np.ndarray:
        """The joint start state: every train's (x0, y0, theta0..thetan, v, omega) in order."""
        return np.concatenate([t.initial_state() for t in self.trains])

    def params(self) -> np.ndarray:
        """The flat runtime parameter vector: for one train ``layout.param_fields``; for several,
        every train's own vector (the shared obstacles inside each) in order, then rho."""
        blocks = [self._train_params(t) for t in self.trains]
        return blocks[0] if len(blocks) == 1 else np.concatenate([*blocks, [self.interaction]])

    def _train_params(self, train: Train) -> np.ndarray:
        shape = Shape(train.robot.trailers, len(self.ellipses), len(self.lines))
        rb, ct = train.robot, train.control
        p = np.zeros(layout.param_size(shape))
        values: dict[str, Any] = {
            "lengths": rb.lengths,
            "half_length": rb.half_lengths,
            "half_width": np.full(shape.bodies, rb.half_width),
            "target": train.target,
            "limits": (train.limits.v_max, train.omega_max, train.limits.theta_max),
            "workspace": self.workspace,
            "ellipses": self.ellipse_array(),
            "lines": self.line_array(),
            "alpha": ct.alpha, "xi": ct.xi, "xi_star": ct.xi_star,
            "varsigma": ct.varsigma, "varsigma_star": ct.varsigma_star,
            "chi": ct.chi, "chi_star": ct.chi_star,
            "delta": (ct.delta1, ct.delta2),
        }
        for f in layout.param_fields(shape):
            arr = np.asarray(values[f.name], dtype=np.float64)
            assert arr.size == f.size, (f.name, arr.shape, f.shape)
            p[f.offset: f.offset + f.size] = arr.ravel()
        return p

    def motion_vector(self) -> np.ndarray:
        """The runtime motion vector of the timed kernels (``motion.motion_vector``)."""
        motions = self.motions or (None,) * (len(self.ellipses) + len(self.lines))
        return motion_vector(motions, self.motion_control)

    def ellipse_array(self) -> np.ndarray:
        return np.array([(*e.centre, *e.semi_axes) for e in self.ellipses], dtype=float).reshape(-1, 4)

    def line_array(self) -> np.ndarray:
        return np.array([(*s.start, *s.end) for s in self.lines], dtype=float).reshape(-1, 4)

    # ------------------------------------------------------------------ changes
    def with_changes(self, changes: Mapping[str, Any]) -> Scenario:
        """This scene with file fields changed, re-parsed and re-checked by the file loader.

        Keys are dotted paths into the file, e.g. ``{"start.position": [0.0, 20.0],
        "convergence.delta1": 10, "trains[1].target.position": [40, 0], "ellipses[0].centre":
        [5, 5]}``; tuples and numpy values are taken as lists and numbers. A change the command
        line would refuse for the same file raises the same one-line ``ScenarioError``.
        """
        doc = thaw(self.document)
        if not doc:
            raise ScenarioError(f"{display_path(self.source)}: with_changes: this scene was not built by the loader")
        for key, value in changes.items():
            path = dotted_path(key)
            if path is None:
                shown = key if isinstance(key, str) and key.isprintable() and len(key) <= 60 else show(key)
                raise ScenarioError(f"{display_path(self.source)}: {shown}: not a field path "
                                    "(e.g. start.position, trains[1].target.radius, ellipses[0].centre)")
            if len(self.trains) > 1 and path[0] in tables.TRAIN_TABLES:
                raise ScenarioError(f"{display_path(self.source)}: {key}: this scene has {len(self.trains)} trains: "
                                    f"name the train, e.g. trains[0].{key}")
            reason = set_path(doc, path, plain(value))
            if reason:
                raise ScenarioError(f"{display_path(self.source)}: {key}: {reason}")
        return parse(doc, self.source)


def parse(data: dict, source: str = "<scenario>", *, check: bool = True) -> Scenario:
    """Validate a TOML document (already parsed) and build a Scenario.

    Every size (trains, n, q, m) is checked against its limit before anything of that size is
    built, and every number against its documented range. ``check=False`` skips the start and
    target tests (``check_scene``), for callers such as sweeps that check each
    distinct start once themselves.
    """
    r = Reader(source)
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    several = "trains" in data
    valid, required = ((tables.TRAINS_TOP, tables.REQUIRED_TRAINS_TOP) if several
                       else (tables.TOP, tables.REQUIRED_TOP))
    for key in sorted(data, key=str):
        if key not in valid:
            raise r.fail(display_path(key), _unknown_top(key, valid, several))
    missing = sorted(required - set(data))
    if missing:
        raise r.fail(missing[0], "missing table")
    name = r.string(data.get("name", Path(source).stem), "name")
    if "description" in data:
        r.string(data["description"], "description")
    mdt = r.string(data.get("mdt", "exact"), "mdt")
    if mdt not in tables.MDT_MODES:
        raise r.fail("mdt", f"must be one of {', '.join(tables.MDT_MODES)}, got {show(mdt)}")

    parts = _train_tables(r, data) if several else [(r, data, name)]
    robots = [tables.robot(rk, doc["robot"]) for rk, doc, _ in parts]
    workspace = tables.workspace(r, data["workspace"])
    poses = []
    for (rk, doc, _), robot in zip(parts, robots):
        position, angles, (v,), (omega,) = tables.start(rk, doc["start"], robot.trailers, workspace)
        target, radius = tables.target(rk, doc["target"], workspace)
        poses.append((position, angles, v, omega, target, radius, tables.limits(rk, doc["limits"])))
    ellipses, lines, motions, motion_control = tables.obstacles(r, data)
    q, m = len(ellipses), len(lines)
    trains = []
    for (rk, doc, train_name), robot, (position, angles, v, omega, target, radius, limits) in zip(parts, robots, poses):
        control = tables.gains(rk, doc["control"], doc["convergence"], robot.trailers, q, m)
        trains.append(Train(train_name, robot, position, angles, v, omega, target, radius, limits, control))
    integration = tables.integration_options(data["integration"], r)
    if isinstance(data.get("escape"), dict):  # a mistyped key: the nearest valid one is named
        r.keys(data["escape"], "escape", set(), set(ESCAPE_KEYS))
    escape = parse_options(data.get("escape"), r.fail)
    rho = tables.interaction(r, data.get("interaction"), DEFAULT_INTERACTION)

    scenario = Scenario(name=name, source=source, mdt=mdt, workspace=workspace, ellipses=ellipses, lines=lines,
                        integration=integration, escape=escape, motions=motions, motion_control=motion_control,
                        trains=tuple(trains), interaction=rho, document=freeze(data))
    if check:
        check_scene(scenario)
    return scenario


def _unknown_top(key: Any, valid: set[str], several: bool) -> str:
    if several and key in tables.TRAIN_TABLES:
        return f"unknown key at the top of a file with [[trains]]: each train has its own [trains.{key}]"
    if not several and key == "interaction":
        return "unknown key: [interaction] (rho) belongs to a file with several trains ([[trains]])"
    return unknown_key_reason(key, valid)


def _train_tables(r: Reader, data: dict) -> list[tuple[Reader, dict, str]]:
    """(reader naming trains[k].FIELD, the train's tables, its name) of each ``[[trains]]`` entry."""
    raw = data["trains"]
    if not isinstance(raw, list) or not raw:
        raise r.fail("trains", "must be a non-empty array of tables ([[trains]])")
    if len(raw) > MAX_TRAINS:
        raise r.fail("trains", f"at most {MAX_TRAINS} trains are supported, got {len(raw)}")
    parts = []
    for k, doc in enumerate(raw):
        rk = r.train(k)
        if not isinstance(doc, dict):
            raise r.fail(f"trains[{k}]", f"must be a table, got {type(doc).__name__}")
        rk.keys(doc, "", tables.TRAIN_TABLES, {"name"}, missing="missing table")
        parts.append((rk, doc, rk.string(doc.get("name", f"train {k + 1}"), "name")))
    return parts


def load(path: str | Path) -> Scenario:
    """The scene of a scenario file (one train, several, static or moving obstacles)."""
    return parse(read_toml(path), str(path))


def override_integration(scenario: Scenario, flags: dict[str, str], **changes: float) -> Scenario:
    """``scenario`` with integration fields replaced (command-line overrides), validated by
    the same rules as the file; ``flags`` maps a field to the option that set it (for the error)."""
    try:
        integration = replace(scenario.integration, **changes)
    except OptionError as err:
        flag = flags.get(err.field)
        where = f"{flag} (integration.{err.field})" if flag else f"integration.{err.field}"
        raise ScenarioError(f"{display_path(scenario.source)}: {where}: {err.reason}") from None
    doc = thaw(scenario.document)
    if isinstance(doc.get("integration"), dict):  # later with_changes keep the override
        doc["integration"].update(changes)
    return replace(scenario, integration=integration, document=freeze(doc))


__all__ = ["Control", "Ellipse", "Limits", "Robot", "Scenario", "Segment", "Train", "load", "override_integration",
           "parse"]
