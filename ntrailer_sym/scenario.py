"""Scenario files (TOML, parsed as data with tomllib) -> validated frozen dataclasses.

Every error is a ``ScenarioError`` whose message is one line naming the file, the field
and the reason; the CLI prints it and exits with status 2.  Angles in files are in
degrees (keys end in ``_deg``); inside the program they are radians.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import layout
from .escape import EscapeOptions, parse_options
from .integrate import METHODS, IntegrationOptions, OptionError
from .layout import STATE_COORDINATES, Shape
from .moving import Motion, MotionControl, MotionError, parse_control, parse_motion

# = model.MDT_MODES (a test keeps them equal): not imported from model, so that loading and
# refusing a file never waits for SymPy's import (about a second, several under load)
MDT_MODES = ("exact", "paper")


class ScenarioError(ValueError):
    """Invalid scenario: ``str(err)`` is '<file>: <field>: <reason>'."""


# ----------------------------------------------------------------------------- documented limits
# Sizes are checked before anything of that size is built (README, "Bad input").
MAX_TRAILERS = layout.MAX_TRAILERS  # generation + numba's first compile of a new shape stay under ~1 min (README)
MAX_ELLIPSES = 1000  # obstacles are runtime data: the cost per step grows as (n+1)(q+m)
MAX_LINES = 1000
MAX_FILE_BYTES = 256 * 1024  # tomllib parses ~0.7 MiB/s here (less under load): refused within a second
MAX_LENGTH = 1e6  # |coordinates|, lengths, semi-axes, workspace half sizes, speeds
MIN_LENGTH = 1e-6  # smallest positive length, semi-axis, width, workspace half size, radius, v_max
MAX_WEIGHT = 1e9  # control weights alpha, xi, varsigma, chi and delta1, delta2 ...
MIN_WEIGHT = 1e-12  # ... lie in [MIN_WEIGHT, MAX_WEIGHT]
MAX_ANGLE_DEG = 3600.0  # |start.angles_deg|
MAX_TOL = 1e6  # v_tol, w_tol, l_rtol, l_atol
TARGET_HEADINGS = 180  # target test: the tractor's rectangle at headings k * 1 deg, k < 180 (symmetric)


def _show(value: Any, limit: int = 40) -> str:
    """repr of a value, cut short: an error line must stay one short line."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def display_path(path: str | Path) -> str:
    """A path as it goes into an error line: repr'd if it holds control characters."""
    text = str(path)
    return text if text.isprintable() else repr(text)


# ----------------------------------------------------------------------------- dataclasses
@dataclass(frozen=True)
class Robot:
    trailers: int
    tractor_length: float  # l0
    trailer_lengths: tuple[float, ...]  # l1..ln
    width: float  # b
    clearance_length: float  # eps1, added at both ends of each body
    clearance_width: float  # eps2, added at both sides

    @property
    def lengths(self) -> tuple[float, ...]:
        return (self.tractor_length, *self.trailer_lengths)

    @property
    def half_lengths(self) -> np.ndarray:
        return (np.array(self.lengths) + 2 * self.clearance_length) / 2

    @property
    def half_width(self) -> float:
        return (self.width + 2 * self.clearance_width) / 2


@dataclass(frozen=True)
class Ellipse:
    centre: tuple[float, float]
    semi_axes: tuple[float, float]


@dataclass(frozen=True)
class Segment:
    start: tuple[float, float]
    end: tuple[float, float]


@dataclass(frozen=True)
class Limits:
    v_max: float
    phi_max: float  # radians
    theta_max: float  # radians


@dataclass(frozen=True)
class Control:
    alpha: np.ndarray  # (n+2,)
    xi: np.ndarray  # (n+1, 2, q)
    xi_star: np.ndarray
    varsigma: np.ndarray  # (n+1, 2, m)
    varsigma_star: np.ndarray
    chi: np.ndarray  # (n+1, 4)
    chi_star: np.ndarray
    delta1: float
    delta2: float


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str  # file it came from
    mdt: str
    robot: Robot
    start_position: tuple[float, float]
    start_angles: tuple[float, ...]  # radians, theta0..thetan
    start_velocity: float
    start_omega: float
    target: tuple[float, float]
    target_radius: float
    limits: Limits
    workspace: tuple[float, float]  # eta1, eta2
    ellipses: tuple[Ellipse, ...]
    lines: tuple[Segment, ...]
    control: Control
    integration: IntegrationOptions
    escape: EscapeOptions = EscapeOptions()  # [escape]: route-following escape from local minima (escape.py)
    # moving obstacles (ntrailer_sym/moving.py): one entry per ellipse then segment, None = static
    motions: tuple[Motion | None, ...] = ()
    motion_control: MotionControl = MotionControl()

    @property
    def is_moving(self) -> bool:
        return any(mo is not None for mo in self.motions)

    @property
    def shape(self) -> Shape:
        return Shape(self.robot.trailers, len(self.ellipses), len(self.lines))

    @property
    def omega_max(self) -> float:
        return self.limits.v_max * math.tan(self.limits.phi_max) / self.robot.tractor_length

    def initial_state(self) -> np.ndarray:
        return np.array([*self.start_position, *self.start_angles, self.start_velocity, self.start_omega])

    def params(self) -> np.ndarray:
        """The flat runtime parameter vector of ``layout.param_fields``."""
        shape = self.shape
        p = np.zeros(layout.param_size(shape))
        values: dict[str, Any] = {
            "lengths": self.robot.lengths,
            "half_length": self.robot.half_lengths,
            "half_width": np.full(shape.bodies, self.robot.half_width),
            "target": self.target,
            "limits": (self.limits.v_max, self.omega_max, self.limits.theta_max),
            "workspace": self.workspace,
            "ellipses": [(*e.centre, *e.semi_axes) for e in self.ellipses] or np.zeros((0, 4)),
            "lines": [(*s.start, *s.end) for s in self.lines] or np.zeros((0, 4)),
            "alpha": self.control.alpha, "xi": self.control.xi, "xi_star": self.control.xi_star,
            "varsigma": self.control.varsigma, "varsigma_star": self.control.varsigma_star,
            "chi": self.control.chi, "chi_star": self.control.chi_star,
            "delta": (self.control.delta1, self.control.delta2),
        }
        for f in layout.param_fields(shape):
            arr = np.asarray(values[f.name], dtype=np.float64)
            assert arr.size == f.size, (f.name, arr.shape, f.shape)
            p[f.offset: f.offset + f.size] = arr.ravel()
        return p

    def ellipse_array(self) -> np.ndarray:
        return np.array([(*e.centre, *e.semi_axes) for e in self.ellipses], dtype=float).reshape(-1, 4)

    # the scene interface (a scene of one train): what the runtime reads of any scene
    @property
    def trains(self) -> tuple[Scenario, ...]:
        return (self,)

    def train_scenario(self, k: int) -> Scenario:
        if k != 0:
            raise IndexError(f"a one-train scenario has no train {k}")
        return self

    @property
    def variant(self):  # noqa: ANN201
        from .variant import Variant
        return Variant.single(self.robot.trailers, len(self.ellipses), len(self.lines), self.mdt,
                              timed=self.is_moving)

    def state_offsets(self) -> np.ndarray:
        return np.array([0, self.shape.state_size], dtype=np.int64)

    def motion_vector(self) -> np.ndarray:
        from .moving import motion_vector
        return motion_vector(self.motions or (None,) * (len(self.ellipses) + len(self.lines)), self.motion_control)

    def line_array(self) -> np.ndarray:
        return np.array([(*s.start, *s.end) for s in self.lines], dtype=float).reshape(-1, 4)


# ----------------------------------------------------------------------------- schema
_TOP = {"name", "description", "mdt", "robot", "start", "target", "limits", "workspace",
        "ellipses", "lines", "control", "convergence", "integration", "escape", "moving"}
_REQUIRED_TOP = {"robot", "start", "target", "limits", "workspace", "control", "convergence", "integration"}
_TABLES: dict[str, tuple[set[str], set[str]]] = {
    # table: (required keys, optional keys)
    "robot": ({"trailers", "tractor_length", "trailer_lengths", "width", "clearance_length",
               "clearance_width"}, set()),
    "start": ({"position", "angles_deg"}, {"v", "omega"}),
    "target": ({"position", "radius"}, set()),
    "limits": ({"v_max", "phi_max_deg", "theta_max_deg"}, set()),
    "workspace": ({"eta1", "eta2"}, set()),
    "control": ({"alpha", "xi", "xi_star", "varsigma", "varsigma_star", "chi", "chi_star"}, set()),
    "convergence": ({"delta1", "delta2"}, set()),
    "integration": ({"dt", "t_final"}, {"record_every", "dt_min", "l_rtol", "l_atol", "v_tol", "w_tol",
                                         "stall_time", "max_steps", "method", "coordinates"}),
    "ellipses": ({"centre", "semi_axes"}, {"note", "motion"}),
    "lines": ({"from", "to"}, {"note", "motion"}),
}


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = display_path(source)

    def fail(self, where: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {reason}")

    def table(self, data: Any, where: str) -> dict:
        if not isinstance(data, dict):
            raise self.fail(where, f"must be a table, got {type(data).__name__}")
        required, optional = _TABLES[where.split("[")[0]]
        unknown = sorted(set(data) - required - optional)
        if unknown:
            raise self.fail(f"{where}.{display_path(unknown[0])}", "unknown key")
        missing = sorted(required - set(data))
        if missing:
            raise self.fail(f"{where}.{missing[0]}", "missing key")
        return data

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False,
               low: float | None = None, high: float | None = None) -> float:
        """A finite number (bools refused); ``positive``/``nonneg`` and the range [low, high]:
        ``low`` applies to positive values, ``high`` to the magnitude."""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {type(value).__name__} {_show(value)}")
        try:
            value = float(value)
        except OverflowError:
            raise self.fail(where, "must be finite (an integer too large for a float)") from None
        if not math.isfinite(value):
            raise self.fail(where, "must be finite")
        if positive and value <= 0:
            raise self.fail(where, f"must be positive, got {value:g}")
        if nonneg and value < 0:
            raise self.fail(where, f"must be non-negative, got {value:g}")
        if high is not None and abs(value) > high:
            raise self.fail(where, f"must be at most {high:g} in magnitude, got {value:g}")
        if low is not None and 0 < value < low:
            raise self.fail(where, f"must be at least {low:g}, got {value:g}")
        return value

    def length(self, value: Any, where: str) -> float:
        return self.number(value, where, positive=True, low=MIN_LENGTH, high=MAX_LENGTH)

    def integer(self, value: Any, where: str, *, minimum: int = 0, maximum: int | None = None,
                why: str = "") -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {type(value).__name__} {_show(value)}")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {_show(value)}")
        if maximum is not None and value > maximum:
            raise self.fail(where, f"must be at most {maximum}{why}, got {_show(value)}")
        return value

    def string(self, value: Any, where: str) -> str:
        if not isinstance(value, str):
            raise self.fail(where, f"must be a string, got {type(value).__name__} {_show(value)}")
        return value

    def vector(self, value: Any, where: str, length: int, **kw: Any) -> tuple[float, ...]:
        if not isinstance(value, list):
            raise self.fail(where, f"must be a list of {length} numbers, got {type(value).__name__}")
        if len(value) != length:
            raise self.fail(where, f"must have {length} entries, got {len(value)}")
        return tuple(self.number(v, f"{where}[{k}]", **kw) for k, v in enumerate(value))

    def weights(self, value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
        """A positive scalar (same for every index) or a nested list of exactly ``shape``,
        checked element by element (a bool or a list where a number belongs is refused)."""
        bounds = dict(positive=True, low=MIN_WEIGHT, high=MAX_WEIGHT)
        if not isinstance(value, list):
            return np.full(shape, self.number(value, where, **bounds))
        flat: list[float] = []

        def walk(item: Any, depth: int, path: str) -> None:
            if depth == len(shape):
                flat.append(self.number(item, path, **bounds))
                return
            if not isinstance(item, list):
                raise self.fail(path, f"must be a list of {shape[depth]} (shape {shape}, one value per index), "
                                      f"got {type(item).__name__}")
            if len(item) != shape[depth]:
                raise self.fail(path, f"must be a number or have shape {shape} (one value per index): "
                                      f"{shape[depth]} entries here, got {len(item)}")
            for k, sub in enumerate(item):
                walk(sub, depth + 1, f"{path}[{k}]")

        walk(value, 0, where)
        return np.array(flat, dtype=float).reshape(shape)


def parse(data: dict, source: str = "<scenario>", *, check: bool = True) -> Scenario:
    """Validate a TOML document (already parsed) and build a Scenario.

    Every size (n, q, m) is checked against its limit before anything of that size is
    built, and every number against its documented range.  ``check=False`` skips the
    start-pose and target tests (``check_start``, ``check_target``), for callers such as
    sweeps that check each distinct start once themselves.
    """
    r = _Reader(source)
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise r.fail(display_path(unknown[0]), "unknown key")
    missing = sorted(_REQUIRED_TOP - set(data))
    if missing:
        raise r.fail(missing[0], "missing table")
    name = r.string(data.get("name", Path(source).stem), "name")
    if "description" in data:
        r.string(data["description"], "description")
    mdt = r.string(data.get("mdt", "exact"), "mdt")
    if mdt not in MDT_MODES:
        raise r.fail("mdt", f"must be one of {', '.join(MDT_MODES)}, got {_show(mdt)}")

    rb = r.table(data["robot"], "robot")
    n = r.integer(rb["trailers"], "robot.trailers", maximum=MAX_TRAILERS,
                  why=" (the supported maximum: generation and numba's first compile grow with n)")
    if isinstance(rb["trailer_lengths"], list):
        trailer_lengths = r.vector(rb["trailer_lengths"], "robot.trailer_lengths", n, positive=True,
                                   low=MIN_LENGTH, high=MAX_LENGTH)
    else:
        trailer_lengths = (r.length(rb["trailer_lengths"], "robot.trailer_lengths"),) * n
    robot = Robot(n, r.length(rb["tractor_length"], "robot.tractor_length"), trailer_lengths,
                  r.length(rb["width"], "robot.width"),
                  r.number(rb["clearance_length"], "robot.clearance_length", nonneg=True, high=MAX_LENGTH),
                  r.number(rb["clearance_width"], "robot.clearance_width", nonneg=True, high=MAX_LENGTH))

    ws = r.table(data["workspace"], "workspace")
    workspace = (r.length(ws["eta1"], "workspace.eta1"), r.length(ws["eta2"], "workspace.eta2"))

    def inside_workspace(where: str, xy: tuple[float, ...], what: str) -> None:
        if abs(xy[0]) > workspace[0] or abs(xy[1]) > workspace[1]:
            raise r.fail(where, f"{what} ({xy[0]:g}, {xy[1]:g}) lies outside the workspace "
                                f"|x| <= {workspace[0]:g}, |y| <= {workspace[1]:g}")

    st = r.table(data["start"], "start")
    start_position = r.vector(st["position"], "start.position", 2)
    inside_workspace("start.position", start_position, "the tractor centre")
    angles = r.vector(st["angles_deg"], "start.angles_deg", n + 1, high=MAX_ANGLE_DEG)
    start_v = r.number(st.get("v", 0.0), "start.v", high=MAX_LENGTH)
    start_w = r.number(st.get("omega", 0.0), "start.omega", high=MAX_LENGTH)

    tg = r.table(data["target"], "target")
    target = r.vector(tg["position"], "target.position", 2)
    inside_workspace("target.position", target, "the target centre")
    radius = r.length(tg["radius"], "target.radius")

    lm = r.table(data["limits"], "limits")
    phi_max_deg = r.number(lm["phi_max_deg"], "limits.phi_max_deg", positive=True)
    if phi_max_deg > 89.9:  # omega_max = v_max tan(phi_max) / l0 must stay finite
        raise r.fail("limits.phi_max_deg", f"must be below 90 degrees (at most 89.9), got {phi_max_deg:g}")
    limits = Limits(r.length(lm["v_max"], "limits.v_max"), math.radians(phi_max_deg),
                    math.radians(r.number(lm["theta_max_deg"], "limits.theta_max_deg", positive=True,
                                          high=180.0)))

    def obstacle_rows(key: str, limit: int, table: str) -> list:
        raw = data.get(key, [])
        if not isinstance(raw, list):
            raise r.fail(key, f"must be an array of tables ({table})")
        if len(raw) > limit:
            raise r.fail(key, f"at most {limit} are supported, got {len(raw)}")
        return [r.table(row, f"{key}[{k}]") for k, row in enumerate(raw)]

    ellipses_raw = obstacle_rows("ellipses", MAX_ELLIPSES, "[[ellipses]]")
    lines_raw = obstacle_rows("lines", MAX_LINES, "[[lines]]")
    ellipses = []
    for k, e in enumerate(ellipses_raw):
        where = f"ellipses[{k}]"
        if "note" in e:
            r.string(e["note"], f"{where}.note")
        ellipses.append(Ellipse(r.vector(e["centre"], f"{where}.centre", 2, high=MAX_LENGTH),
                                r.vector(e["semi_axes"], f"{where}.semi_axes", 2, positive=True,
                                         low=MIN_LENGTH, high=MAX_LENGTH)))
    lines = []
    for k, seg in enumerate(lines_raw):
        where = f"lines[{k}]"
        if "note" in seg:
            r.string(seg["note"], f"{where}.note")
        a = r.vector(seg["from"], f"{where}.from", 2, high=MAX_LENGTH)
        b = r.vector(seg["to"], f"{where}.to", 2, high=MAX_LENGTH)
        if a == b:
            raise r.fail(where, "segment has zero length (from == to)")
        lines.append(Segment(a, b))
    q, m = len(ellipses), len(lines)
    motions: list[Motion | None] = []
    try:
        for kind, raw, refs in (("ellipses", ellipses_raw, [e.centre for e in ellipses]),
                                ("lines", lines_raw, [s.start for s in lines])):
            for k, (obstacle, ref) in enumerate(zip(raw, refs)):
                motions.append(parse_motion(obstacle["motion"], f"{kind}[{k}].motion", ref)
                               if "motion" in obstacle else None)
        motion_control = parse_control(data["moving"]) if "moving" in data else MotionControl()
    except MotionError as err:
        raise r.fail(err.where, err.reason) from None

    ct = r.table(data["control"], "control")
    cv = r.table(data["convergence"], "convergence")
    control = Control(
        alpha=r.weights(ct["alpha"], "control.alpha", (n + 2,)),
        xi=r.weights(ct["xi"], "control.xi", (n + 1, 2, q)),
        xi_star=r.weights(ct["xi_star"], "control.xi_star", (n + 1, 2, q)),
        varsigma=r.weights(ct["varsigma"], "control.varsigma", (n + 1, 2, m)),
        varsigma_star=r.weights(ct["varsigma_star"], "control.varsigma_star", (n + 1, 2, m)),
        chi=r.weights(ct["chi"], "control.chi", (n + 1, 4)),
        chi_star=r.weights(ct["chi_star"], "control.chi_star", (n + 1, 4)),
        delta1=r.number(cv["delta1"], "convergence.delta1", positive=True, low=MIN_WEIGHT, high=MAX_WEIGHT),
        delta2=r.number(cv["delta2"], "convergence.delta2", positive=True, low=MIN_WEIGHT, high=MAX_WEIGHT),
    )

    integration = integration_options(data["integration"], r)

    scenario = Scenario(name, source, mdt, robot, start_position, tuple(math.radians(a) for a in angles),
                        start_v, start_w, target, radius, limits, workspace, tuple(ellipses), tuple(lines),
                        control, integration, parse_options(data.get("escape"), r.fail),
                        tuple(motions) if any(motions) else (), motion_control)
    if check:
        check_start(scenario)
        check_target(scenario)
    return scenario


def integration_options(table: Any, reader: _Reader | str) -> IntegrationOptions:
    """The ``[integration]`` table -> IntegrationOptions; its bounds live in IntegrationOptions,
    so command-line overrides are held to exactly the same rules."""
    r = reader if isinstance(reader, _Reader) else _Reader(reader)
    ig = r.table(table, "integration")
    opts: dict[str, Any] = {}
    for key in ("dt", "t_final", "dt_min", "v_tol", "w_tol", "stall_time"):
        if key in ig:
            opts[key] = r.number(ig[key], f"integration.{key}", positive=True)
    for key in ("l_rtol", "l_atol"):
        if key in ig:
            opts[key] = r.number(ig[key], f"integration.{key}", nonneg=True)
    for key in ("record_every", "max_steps"):
        if key in ig:
            opts[key] = r.integer(ig[key], f"integration.{key}", minimum=1)
    if "method" in ig:
        method = ig["method"]
        if not isinstance(method, str) or method not in METHODS:
            raise r.fail("integration.method", f"must be one of {', '.join(sorted(METHODS))}, got {_show(method)}")
        opts["method"] = method
    if "coordinates" in ig:
        coordinates = ig["coordinates"]
        if not isinstance(coordinates, str) or coordinates not in STATE_COORDINATES:
            raise r.fail("integration.coordinates",
                         f"must be one of {', '.join(STATE_COORDINATES)}, got {_show(coordinates)}")
        opts["coordinates"] = coordinates
    try:
        return IntegrationOptions(**opts)
    except OptionError as err:
        raise r.fail(f"integration.{err.field}", err.reason) from None


def override_integration(scenario: Scenario, flags: dict[str, str], **changes: float) -> Scenario:
    """``scenario`` with integration fields replaced (command-line overrides), validated by
    the same rules as the file; ``flags`` maps a field to the option that set it (for the error)."""
    if hasattr(scenario, "train_names"):  # several trains (multi.MultiScenario): every train's copy
        return replace(scenario, trains=tuple(override_integration(t, flags, **changes) for t in scenario.trains))
    try:
        return replace(scenario, integration=replace(scenario.integration, **changes))
    except OptionError as err:
        flag = flags.get(err.field)
        where = f"{flag} (integration.{err.field})" if flag else f"integration.{err.field}"
        raise ScenarioError(f"{display_path(scenario.source)}: {where}: {err.reason}") from None


def check_start(scenario: Scenario) -> None:
    """Refuse a start outside the admissible domain, naming what is violated.

    Uses the independent geometry (actual rectangles) for obstacles and walls, and the
    limits directly; the barrier functions are checked again when the run starts.
    """
    from . import geometry

    src = display_path(scenario.source)
    lim = scenario.limits
    if abs(scenario.start_velocity) >= lim.v_max:
        raise ScenarioError(f"{src}: start.v: |v| = {abs(scenario.start_velocity):g} "
                            f"must be below v_max = {lim.v_max:g}")
    if abs(scenario.start_omega) >= scenario.omega_max:
        raise ScenarioError(f"{src}: start.omega: |omega| must be below v_max tan(phi_max)/l0 = {scenario.omega_max:g}")
    angles = scenario.start_angles
    for i in range(1, len(angles)):
        if abs(angles[i] - angles[i - 1]) >= lim.theta_max:
            raise ScenarioError(
                f"{src}: start.angles_deg[{i}]: hitch {i} bends {math.degrees(abs(angles[i] - angles[i - 1])):g} deg, "
                f"at or beyond theta_max = {math.degrees(lim.theta_max):g} deg")
    rb = scenario.robot
    robot = geometry.RobotGeometry.of(rb.lengths, rb.half_lengths, rb.half_width)
    eta1, eta2 = scenario.workspace
    x0 = scenario.initial_state()
    # Only obstacles whose bounding box meets some body's bounding box can touch it (the
    # others are at a positive distance), so the exact clearances are computed for those
    # alone: bounded time with up to MAX_ELLIPSES + MAX_LINES obstacles.
    cx, cy, th = geometry.body_centres(x0, rb.lengths)
    ac, as_ = np.abs(np.cos(th)), np.abs(np.sin(th))
    ex = rb.half_lengths * ac + rb.half_width * as_
    ey = rb.half_lengths * as_ + rb.half_width * ac
    ell_keep, lin_keep = _obstacles_near(scenario, np.column_stack([cx - ex, cx + ex, cy - ey, cy + ey]))
    report = geometry.clearance_report(x0, robot, scenario.ellipse_array()[ell_keep],
                                       scenario.line_array()[lin_keep], eta1, eta2)
    if report.clear:
        return
    if report.kind == geometry.KIND_ELLIPSE:
        report = replace(report, index=int(ell_keep[report.index]))
    elif report.kind == geometry.KIND_LINE:
        report = replace(report, index=int(lin_keep[report.index]))
    who = layout.body_label(report.body)
    if report.kind == geometry.KIND_WORKSPACE:
        raise ScenarioError(f"{src}: start.position: {who} (with clearances) lies outside the workspace "
                            f"|x| < {eta1:g}, |y| < {eta2:g}")
    if report.kind == geometry.KIND_ELLIPSE:
        raise ScenarioError(f"{src}: start.position: {who} (with clearances) overlaps ellipses[{report.index}]")
    raise ScenarioError(f"{src}: start.position: {who} (with clearances) touches lines[{report.index}]")


def _obstacles_near(scenario: Scenario, boxes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the ellipses and segments whose bounding boxes meet any of ``boxes``
    (rows xmin, xmax, ymin, ymax); every other obstacle is at a positive distance from them."""
    def near(obstacle_boxes: np.ndarray) -> np.ndarray:
        if obstacle_boxes.shape[0] == 0:
            return np.zeros(0, dtype=int)
        o, b = obstacle_boxes[:, None, :], boxes[None, :, :]
        meets = ((o[..., 0] <= b[..., 1]) & (b[..., 0] <= o[..., 1])
                 & (o[..., 2] <= b[..., 3]) & (b[..., 2] <= o[..., 3]))
        return np.flatnonzero(meets.any(axis=1))

    ell, lin = scenario.ellipse_array(), scenario.line_array()
    ell_boxes = np.column_stack([ell[:, 0] - ell[:, 2], ell[:, 0] + ell[:, 2], ell[:, 1] - ell[:, 3],
                                 ell[:, 1] + ell[:, 3]])
    lin_boxes = np.column_stack([np.minimum(lin[:, 0], lin[:, 2]), np.maximum(lin[:, 0], lin[:, 2]),
                                 np.minimum(lin[:, 1], lin[:, 3]), np.maximum(lin[:, 1], lin[:, 3])])
    return near(ell_boxes), near(lin_boxes)


def check_target(scenario: Scenario) -> None:
    """Refuse a target the tractor cannot reach collision-free.

    Rule (README): the tractor's protective rectangle, centred at the target centre, must be
    clear of every ellipse, every segment and the walls (true clearance > 0, independent
    geometry) for at least one heading among k * 1 deg, k = 0..179 (a rectangle is symmetric
    under a half turn, so these cover every heading at 1 deg spacing).  Otherwise the run
    could only stall or leave the domain.  The reason names what blocks the best heading.
    """
    from . import geometry

    rb = scenario.robot
    tractor = geometry.RobotGeometry.of(rb.lengths[:1], rb.half_lengths[:1], rb.half_width)
    headings = np.arange(TARGET_HEADINGS) * (math.pi / TARGET_HEADINGS)
    states = np.zeros((TARGET_HEADINGS, 5))
    states[:, 0], states[:, 1], states[:, 2] = scenario.target[0], scenario.target[1], headings
    eta1, eta2 = scenario.workspace
    # at any heading the rectangle lies in the disk of radius hypot(A, B) around the target:
    # obstacles whose bounding box misses that disk's box cannot touch it
    reach = math.hypot(rb.half_lengths[0], rb.half_width)
    tx, ty = scenario.target
    ell_keep, lin_keep = _obstacles_near(scenario, np.array([[tx - reach, tx + reach, ty - reach, ty + reach]]))
    ell, lin = scenario.ellipse_array()[ell_keep], scenario.line_array()[lin_keep]
    per_heading = geometry.trajectory_clearance(states, tractor, ell, lin, eta1, eta2).per_record
    best = int(np.argmax(per_heading))
    if per_heading[best] > 0.0:
        return
    report = geometry.clearance_report(states[best], tractor, ell, lin, eta1, eta2)
    if report.kind in (geometry.KIND_ELLIPSE, geometry.KIND_LINE):
        keep = ell_keep if report.kind == geometry.KIND_ELLIPSE else lin_keep
        report = replace(report, index=int(keep[report.index]))
    what = {geometry.KIND_WORKSPACE: "crosses the workspace boundary",
            geometry.KIND_ELLIPSE: f"overlaps ellipses[{report.index}]",
            geometry.KIND_LINE: f"touches lines[{report.index}]"}[report.kind]
    raise ScenarioError(
        f"{display_path(scenario.source)}: target.position: unreachable: the tractor's rectangle (with clearances) "
        f"centred at the target {what} at every heading (tested every {180 / TARGET_HEADINGS:g} deg)")


def barrier_weights(scenario: Scenario) -> np.ndarray:
    """The weight of every barrier term in the kernels' order (``layout.barrier_name``)."""
    ct, shape = scenario.control, scenario.shape
    per_body = []
    for i in range(shape.bodies):
        for l in range(shape.q):
            per_body += [ct.xi[i, 0, l], ct.xi[i, 1, l], ct.xi_star[i, 0, l], ct.xi_star[i, 1, l]]
        for k in range(shape.m):
            per_body += [ct.varsigma[i, 0, k], ct.varsigma[i, 1, k], ct.varsigma_star[i, 0, k],
                         ct.varsigma_star[i, 1, k]]
        for j in range(4):
            per_body += [ct.chi[i, j], ct.chi_star[i, j]]
    return np.array([*ct.alpha, *per_body], dtype=float)


def _barrier_cause(shape: Shape, index: int) -> tuple[str, str]:
    """(scenario field, what) a barrier index stands for, in the file's own terms."""
    if index == 0:
        return "start.v", "the speed limit v_max"
    if index == 1:
        return "start.omega", "the turn-rate limit v_max tan(phi_max)/l0"
    if index < 2 + shape.n:
        return f"start.angles_deg[{index - 1}]", f"the bending limit theta_max of hitch {index - 1}"
    body, local = divmod(index - 2 - shape.n, layout.barriers_per_body(shape))
    who = layout.body_label(body)
    if local < 4 * shape.q:
        return "start.position", f"the {who} is too close to ellipses[{local // 4}]"
    local -= 4 * shape.q
    if local < 4 * shape.m:
        return "start.position", f"the {who} is too close to lines[{local // 4}]"
    return "start.position", f"the {who} is too close to the workspace walls"


def check_first_step(scenario: Scenario, module: Any) -> None:
    """Refuse a start from which the guarded integrator cannot take a single step.

    A start that is clear but very close to an obstacle (say 1e-6) has a tiny barrier there,
    so its term w / barrier dominates L and the controllers' first accelerations are enormous
    (|sigma1| ~ 1e14 at 1e-6 from an ellipse in Scenario 1): every step down to dt_min then
    overshoots the speed or turn-rate limit, and the run would end ``left-domain`` at t = 0
    blaming S1 or S2.  The real cause is the barrier whose term w / value dominates L at the
    start; it is named, with the field to change.
    """

    from .integrate import integrate

    opts = replace(scenario.integration, t_final=scenario.integration.dt, max_steps=256)
    x0, p = scenario.initial_state(), scenario.params()
    traj = integrate(module, x0, p, target=scenario.target, target_radius=scenario.target_radius, options=opts)
    if traj.outcome != "left-domain" or traj.steps_accepted > 0:
        return
    values = np.asarray(module.barriers(x0, p), dtype=float)
    with np.errstate(all="ignore"):
        share = np.where(values > 0.0, barrier_weights(scenario) / values, np.inf)
    index = int(np.argmax(np.nan_to_num(share, nan=np.inf)))
    field, what = _barrier_cause(scenario.shape, index)
    _, _, sigma1, sigma2, _, _ = module.evaluate(x0, p)
    raise ScenarioError(
        f"{display_path(scenario.source)}: {field}: the run cannot leave the start: {what} (its barrier is "
        f"{values[index]:.3g}, so its term dominates L and the first accelerations |sigma1| = {abs(sigma1):.3g}, "
        f"|sigma2| = {abs(sigma2):.3g} fail every step down to "
        f"dt_min = {scenario.integration.dt_min:g})")


def read_toml(path: str | Path, error: type[Exception] = ScenarioError) -> dict:
    """Parse a TOML file as data; every failure becomes one one-line ``error`` naming the file.

    Bounded: files above ``MAX_FILE_BYTES`` are refused unread; the bytes must be UTF-8
    (a UTF-8 byte-order mark is allowed); whatever the parser raises (a syntax error,
    nesting too deep for the recursive parser, an integer beyond Python's 4,300-digit
    conversion limit, ...) is reported as the file not being valid TOML.
    """
    path = Path(path)
    shown = display_path(path)
    try:
        if path.exists() and not path.is_file():  # a folder, FIFO or device: never block on it
            raise error(f"{shown}: cannot read: not a regular file")
        with path.open("rb") as handle:
            raw = handle.read(MAX_FILE_BYTES + 1)
    except OSError as err:
        raise error(f"{shown}: cannot read: {err.strerror or err}") from None
    if len(raw) > MAX_FILE_BYTES:
        raise error(f"{shown}: too large: more than {MAX_FILE_BYTES // 1024} KiB, the supported maximum")
    bom = 3 if raw.startswith(b"\xef\xbb\xbf") else 0  # a UTF-8 byte-order mark is allowed
    try:
        text = raw[bom:].decode("utf-8")
    except UnicodeDecodeError as err:
        at = bom + err.start
        raise error(f"{shown}: not UTF-8 text: byte 0x{raw[at]:02x} at offset {at}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{shown}: not valid TOML: {_one_line(str(err))}") from None
    except RecursionError:
        raise error(f"{shown}: not valid TOML: arrays or tables nested too deeply") from None
    except ValueError as err:  # not a TOMLDecodeError: Python's limit on integer digits
        reason = "an integer with more than 4,300 digits" if "digits" in str(err) else _one_line(str(err))
        raise error(f"{shown}: not valid TOML: {reason}") from None
    except Exception as err:  # noqa: BLE001 - whatever else the parser may raise is still bad input
        raise error(f"{shown}: not valid TOML: {_one_line(str(err)) or type(err).__name__}") from None


def _one_line(text: str, limit: int = 160) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def load(path: str | Path) -> Scenario:
    """A scene file: one train, or several (a ``[[trains]]`` array, ``multi.parse_multi``)."""
    data = read_toml(path)
    if isinstance(data, dict) and "trains" in data:
        from .multi import parse_multi
        return parse_multi(data, str(path))  # type: ignore[return-value]
    return parse(data, str(path))
