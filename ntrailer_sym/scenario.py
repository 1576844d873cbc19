"""Scenario files (TOML, parsed as data with tomllib) -> validated frozen dataclasses.

Every error is a ``ScenarioError`` whose message is one line naming the file, the field
and the reason; the CLI prints it and exits with status 2.  Angles in files are in
degrees (keys end in ``_deg``); inside the program they are radians.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import layout
from .integrate import METHODS, IntegrationOptions
from .layout import Shape
from .model import MDT_MODES
from .moving import Motion, MotionControl, MotionError, parse_control, parse_motion


class ScenarioError(ValueError):
    """Invalid scenario: ``str(err)`` is '<file>: <field>: <reason>'."""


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

    def line_array(self) -> np.ndarray:
        return np.array([(*s.start, *s.end) for s in self.lines], dtype=float).reshape(-1, 4)


# ----------------------------------------------------------------------------- schema
_TOP = {"name", "description", "mdt", "robot", "start", "target", "limits", "workspace",
        "ellipses", "lines", "control", "convergence", "integration", "moving"}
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
                                         "stall_time", "max_steps", "method"}),
    "ellipses": ({"centre", "semi_axes"}, {"note", "motion"}),
    "lines": ({"from", "to"}, {"note", "motion"}),
}


class _Reader:
    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, reason: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {reason}")

    def table(self, data: Any, where: str) -> dict:
        if not isinstance(data, dict):
            raise self.fail(where, f"must be a table, got {type(data).__name__}")
        required, optional = _TABLES[where.split("[")[0]]
        unknown = sorted(set(data) - required - optional)
        if unknown:
            raise self.fail(f"{where}.{unknown[0]}", "unknown key")
        missing = sorted(required - set(data))
        if missing:
            raise self.fail(f"{where}.{missing[0]}", "missing key")
        return data

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.fail(where, f"must be a number, got {type(value).__name__} {value!r}")
        value = float(value)
        if not math.isfinite(value):
            raise self.fail(where, "must be finite")
        if positive and value <= 0:
            raise self.fail(where, f"must be positive, got {value:g}")
        if nonneg and value < 0:
            raise self.fail(where, f"must be non-negative, got {value:g}")
        return value

    def integer(self, value: Any, where: str, *, minimum: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be an integer, got {type(value).__name__} {value!r}")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum}, got {value}")
        return value

    def vector(self, value: Any, where: str, length: int, **kw: bool) -> tuple[float, ...]:
        if not isinstance(value, list):
            raise self.fail(where, f"must be a list of {length} numbers, got {type(value).__name__}")
        if len(value) != length:
            raise self.fail(where, f"must have {length} entries, got {len(value)}")
        return tuple(self.number(v, f"{where}[{k}]", **kw) for k, v in enumerate(value))

    def weights(self, value: Any, where: str, shape: tuple[int, ...]) -> np.ndarray:
        """A positive scalar (same for every index) or a nested list of exactly ``shape``."""
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            return np.full(shape, self.number(value, where, positive=True))
        try:
            arr = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise self.fail(where, f"must be a positive number or a nested list of shape {shape}") from None
        if arr.shape != shape:
            raise self.fail(where, f"must be a number or have shape {shape} (one value per index), got {arr.shape}")
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise self.fail(where, "every value must be positive and finite")
        return arr


def parse(data: dict, source: str = "<scenario>", *, check: bool = True) -> Scenario:
    """Validate a TOML document (already parsed) and build a Scenario.

    ``check=False`` skips the start-pose test (``check_start``), for callers such as sweeps
    that check each distinct start once themselves.
    """
    r = _Reader(source)
    if not isinstance(data, dict):
        raise r.fail("(top level)", "must be a table")
    unknown = sorted(set(data) - _TOP)
    if unknown:
        raise r.fail(unknown[0], "unknown key")
    missing = sorted(_REQUIRED_TOP - set(data))
    if missing:
        raise r.fail(missing[0], "missing table")
    name = data.get("name", Path(source).stem)
    if not isinstance(name, str):
        raise r.fail("name", "must be a string")
    mdt = data.get("mdt", "exact")
    if mdt not in MDT_MODES:
        raise r.fail("mdt", f"must be one of {', '.join(MDT_MODES)}, got {mdt!r}")

    rb = r.table(data["robot"], "robot")
    n = r.integer(rb["trailers"], "robot.trailers")
    if isinstance(rb["trailer_lengths"], list):
        trailer_lengths = r.vector(rb["trailer_lengths"], "robot.trailer_lengths", n, positive=True)
    else:
        trailer_lengths = (r.number(rb["trailer_lengths"], "robot.trailer_lengths", positive=True),) * n
    robot = Robot(n, r.number(rb["tractor_length"], "robot.tractor_length", positive=True), trailer_lengths,
                  r.number(rb["width"], "robot.width", positive=True),
                  r.number(rb["clearance_length"], "robot.clearance_length", nonneg=True),
                  r.number(rb["clearance_width"], "robot.clearance_width", nonneg=True))

    st = r.table(data["start"], "start")
    start_position = r.vector(st["position"], "start.position", 2)
    angles = r.vector(st["angles_deg"], "start.angles_deg", n + 1)
    start_v = r.number(st.get("v", 0.0), "start.v")
    start_w = r.number(st.get("omega", 0.0), "start.omega")

    tg = r.table(data["target"], "target")
    target = r.vector(tg["position"], "target.position", 2)
    radius = r.number(tg["radius"], "target.radius", positive=True)

    lm = r.table(data["limits"], "limits")
    limits = Limits(r.number(lm["v_max"], "limits.v_max", positive=True),
                    math.radians(r.number(lm["phi_max_deg"], "limits.phi_max_deg", positive=True)),
                    math.radians(r.number(lm["theta_max_deg"], "limits.theta_max_deg", positive=True)))
    if limits.phi_max >= math.pi / 2:
        raise r.fail("limits.phi_max_deg", "must be below 90 degrees")

    ws = r.table(data["workspace"], "workspace")
    workspace = (r.number(ws["eta1"], "workspace.eta1", positive=True),
                 r.number(ws["eta2"], "workspace.eta2", positive=True))

    ellipses_raw = data.get("ellipses", [])
    if not isinstance(ellipses_raw, list):
        raise r.fail("ellipses", "must be an array of tables ([[ellipses]])")
    ellipses = []
    for k, e in enumerate(ellipses_raw):
        where = f"ellipses[{k}]"
        e = r.table(e, where)
        ellipses.append(Ellipse(r.vector(e["centre"], f"{where}.centre", 2),
                                r.vector(e["semi_axes"], f"{where}.semi_axes", 2, positive=True)))
    lines_raw = data.get("lines", [])
    if not isinstance(lines_raw, list):
        raise r.fail("lines", "must be an array of tables ([[lines]])")
    lines = []
    for k, seg in enumerate(lines_raw):
        where = f"lines[{k}]"
        seg = r.table(seg, where)
        a, b = r.vector(seg["from"], f"{where}.from", 2), r.vector(seg["to"], f"{where}.to", 2)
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
        delta1=r.number(cv["delta1"], "convergence.delta1", positive=True),
        delta2=r.number(cv["delta2"], "convergence.delta2", positive=True),
    )

    ig = r.table(data["integration"], "integration")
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
        if ig["method"] not in METHODS:
            raise r.fail("integration.method", f"must be one of {', '.join(sorted(METHODS))}")
        opts["method"] = ig["method"]
    try:
        integration = IntegrationOptions(**opts)
    except ValueError as err:
        raise r.fail("integration", str(err)) from None

    scenario = Scenario(name, source, mdt, robot, start_position, tuple(math.radians(a) for a in angles),
                        start_v, start_w, target, radius, limits, workspace, tuple(ellipses), tuple(lines),
                        control, integration, tuple(motions) if any(motions) else (), motion_control)
    if check:
        check_start(scenario)
    return scenario


def check_start(scenario: Scenario) -> None:
    """Refuse a start outside the admissible domain, naming what is violated.

    Uses the independent geometry (actual rectangles) for obstacles and walls, and the
    limits directly; the barrier functions are checked again when the run starts.
    """
    from . import geometry

    src = scenario.source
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
    # one vectorised pass over every (body, obstacle) pair; name the worst violation
    report = geometry.clearance_report(scenario.initial_state(), robot, scenario.ellipse_array(),
                                       scenario.line_array(), eta1, eta2)
    if report.clear:
        return
    who = layout.body_label(report.body)
    if report.kind == geometry.KIND_WORKSPACE:
        raise ScenarioError(f"{src}: start.position: {who} (with clearances) lies outside the workspace "
                            f"|x| < {eta1:g}, |y| < {eta2:g}")
    if report.kind == geometry.KIND_ELLIPSE:
        raise ScenarioError(f"{src}: start.position: {who} (with clearances) overlaps ellipses[{report.index}]")
    raise ScenarioError(f"{src}: start.position: {who} (with clearances) touches lines[{report.index}]")


def read_toml(path: str | Path, error: type[Exception] = ScenarioError) -> dict:
    """Parse a TOML file as data; failures become one-line ``error``s naming the file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as err:
        raise error(f"{path}: cannot read: {err.strerror or err}") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise error(f"{path}: not valid TOML: {err}") from None


def load(path: str | Path) -> Scenario:
    return parse(read_toml(path), str(path))
