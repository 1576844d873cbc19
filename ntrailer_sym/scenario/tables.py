"""The tables of a scenario file, one parser each: the schema and its documented ranges.

A one-train file holds every table at the top level; a file with ``[[trains]]`` holds the
shared ones (workspace, obstacles, integration, escape, moving) at the top and the tables of
each train (robot, start, target, limits, control, convergence) under ``[[trains]]``. The
parsers take a ``Reader``, so the same parser names ``robot.width`` in one file and
``trains[1].robot.width`` in the other.
"""

from __future__ import annotations

import math
from typing import Any

from .. import variant
from ..integrate import METHODS, IntegrationOptions, OptionError
from ..layout import STATE_COORDINATES
from .model import Control, Ellipse, Limits, Robot, Segment
from .motion import Motion, MotionControl, parse_control, parse_motion
from .reader import (
    MAX_ANGLE_DEG,
    MAX_ELLIPSES,
    MAX_LENGTH,
    MAX_LINES,
    MAX_PHI_DEG,
    MAX_THETA_DEG,
    MAX_TRAILERS,
    MIN_LENGTH,
    Reader,
    show,
)

# = model.MDT_MODES (a test keeps them equal): not imported from model, so that loading and
# refusing a file never waits for SymPy's import (about a second, several under load)
MDT_MODES = variant.MDT_MODES

TABLES: dict[str, tuple[set[str], set[str]]] = {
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
INTERACTION_KEYS = {"weight"}  # [interaction], only in a file with [[trains]]
TRAIN_TABLES = {"robot", "start", "target", "limits", "control", "convergence"}  # one set per train
SHARED = {"name", "description", "mdt", "workspace", "ellipses", "lines", "integration", "escape", "moving"}
TOP = SHARED | TRAIN_TABLES  # a one-train file
REQUIRED_TOP = TRAIN_TABLES | {"workspace", "integration"}
TRAINS_TOP = SHARED | {"trains", "interaction"}  # a file with [[trains]]
REQUIRED_TRAINS_TOP = {"workspace", "integration", "trains"}


def table(r: Reader, data: Any, name: str, where: str | None = None) -> dict:
    required, optional = TABLES[name]
    return r.table(data, where or name, required, optional)


def robot(r: Reader, data: Any) -> Robot:
    rb = table(r, data, "robot")
    n = r.integer(rb["trailers"], "robot.trailers", maximum=MAX_TRAILERS,
                  why=" (the supported maximum: generation and numba's first compile grow with n)")
    if isinstance(rb["trailer_lengths"], list):
        trailer_lengths = r.vector(rb["trailer_lengths"], "robot.trailer_lengths", n, positive=True,
                                   low=MIN_LENGTH, high=MAX_LENGTH)
    else:
        trailer_lengths = (r.length(rb["trailer_lengths"], "robot.trailer_lengths"),) * n
    return Robot(n, r.length(rb["tractor_length"], "robot.tractor_length"), trailer_lengths,
                 r.length(rb["width"], "robot.width"),
                 r.number(rb["clearance_length"], "robot.clearance_length", nonneg=True, high=MAX_LENGTH),
                 r.number(rb["clearance_width"], "robot.clearance_width", nonneg=True, high=MAX_LENGTH))


def workspace(r: Reader, data: Any) -> tuple[float, float]:
    ws = table(r, data, "workspace")
    return r.length(ws["eta1"], "workspace.eta1"), r.length(ws["eta2"], "workspace.eta2")


def _inside(r: Reader, where: str, xy: tuple[float, ...], what: str, ws: tuple[float, float]) -> None:
    if abs(xy[0]) > ws[0] or abs(xy[1]) > ws[1]:
        raise r.fail(where, f"{what} ({xy[0]:g}, {xy[1]:g}) lies outside the workspace "
                            f"|x| <= {ws[0]:g}, |y| <= {ws[1]:g}")


def start(r: Reader, data: Any, n: int, ws: tuple[float, float]) -> tuple[tuple[float, ...], ...]:
    """(position, angles in radians, (v,), (omega,)) of the ``[start]`` table."""
    st = table(r, data, "start")
    position = r.vector(st["position"], "start.position", 2)
    _inside(r, "start.position", position, "the tractor centre", ws)
    angles = r.vector(st["angles_deg"], "start.angles_deg", n + 1, high=MAX_ANGLE_DEG)
    v = r.number(st.get("v", 0.0), "start.v", high=MAX_LENGTH)
    omega = r.number(st.get("omega", 0.0), "start.omega", high=MAX_LENGTH)
    return position, tuple(math.radians(a) for a in angles), (v,), (omega,)


def target(r: Reader, data: Any, ws: tuple[float, float]) -> tuple[tuple[float, ...], float]:
    tg = table(r, data, "target")
    position = r.vector(tg["position"], "target.position", 2)
    _inside(r, "target.position", position, "the target centre", ws)
    return position, r.length(tg["radius"], "target.radius")


def limits(r: Reader, data: Any) -> Limits:
    lm = table(r, data, "limits")
    phi_max_deg = r.number(lm["phi_max_deg"], "limits.phi_max_deg", positive=True)
    if phi_max_deg > MAX_PHI_DEG:  # omega_max = v_max tan(phi_max) / l0 must stay finite
        raise r.fail("limits.phi_max_deg", f"must be below 90 degrees (at most {MAX_PHI_DEG:g}), got {phi_max_deg:g}")
    v_max = r.length(lm["v_max"], "limits.v_max")
    theta_max_deg = r.number(lm["theta_max_deg"], "limits.theta_max_deg", positive=True)
    if theta_max_deg >= MAX_THETA_DEG:
        raise r.fail("limits.theta_max_deg",
                     f"must be below {MAX_THETA_DEG:g} degrees, got {theta_max_deg:g}: at {MAX_THETA_DEG:g} a trailer "
                     "lies folded back onto the body ahead of it (the paper takes theta_max < 90)")
    return Limits(v_max, math.radians(phi_max_deg), math.radians(theta_max_deg))


def obstacles(r: Reader, data: dict) -> tuple[tuple[Ellipse, ...], tuple[Segment, ...],
                                              tuple[Motion | None, ...], MotionControl]:
    """Ellipses, segments, their motions (() when none moves) and the ``[moving]`` table."""
    def rows(key: str, limit: int, array: str) -> list:
        raw = data.get(key, [])
        if not isinstance(raw, list):
            raise r.fail(key, f"must be an array of tables ({array})")
        if len(raw) > limit:
            raise r.fail(key, f"at most {limit} are supported, got {len(raw)}")
        return [table(r, row, key, f"{key}[{k}]") for k, row in enumerate(raw)]

    ellipses_raw = rows("ellipses", MAX_ELLIPSES, "[[ellipses]]")
    lines_raw = rows("lines", MAX_LINES, "[[lines]]")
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
    motions: list[Motion | None] = []
    for kind, raw, refs in (("ellipses", ellipses_raw, [e.centre for e in ellipses]),
                            ("lines", lines_raw, [s.start for s in lines])):
        for k, (obstacle, ref) in enumerate(zip(raw, refs)):
            motions.append(parse_motion(r, obstacle["motion"], f"{kind}[{k}].motion", ref)
                           if "motion" in obstacle else None)
    motion_control = parse_control(r, data["moving"]) if "moving" in data else MotionControl()
    return tuple(ellipses), tuple(lines), tuple(motions) if any(motions) else (), motion_control


def gains(r: Reader, control_table: Any, convergence_table: Any, n: int, q: int, m: int) -> Control:
    ct = table(r, control_table, "control")
    cv = table(r, convergence_table, "convergence")
    return Control(
        alpha=r.weights(ct["alpha"], "control.alpha", (n + 2,)),
        xi=r.weights(ct["xi"], "control.xi", (n + 1, 2, q)),
        xi_star=r.weights(ct["xi_star"], "control.xi_star", (n + 1, 2, q)),
        varsigma=r.weights(ct["varsigma"], "control.varsigma", (n + 1, 2, m)),
        varsigma_star=r.weights(ct["varsigma_star"], "control.varsigma_star", (n + 1, 2, m)),
        chi=r.weights(ct["chi"], "control.chi", (n + 1, 4)),
        chi_star=r.weights(ct["chi_star"], "control.chi_star", (n + 1, 4)),
        delta1=r.weight(cv["delta1"], "convergence.delta1"),
        delta2=r.weight(cv["delta2"], "convergence.delta2"),
    )


def interaction(r: Reader, data: Any, default: float) -> float:
    """rho of the ``[interaction]`` table: the weight of each inter-train barrier."""
    if data is None:
        return default
    it = r.table(data, "interaction", set(), INTERACTION_KEYS)
    return r.weight(it.get("weight", default), "interaction.weight")


def integration_options(data: Any, reader: Reader | str) -> IntegrationOptions:
    """The ``[integration]`` table -> IntegrationOptions; its bounds live in IntegrationOptions,
    so command-line overrides are held to exactly the same rules."""
    r = reader if isinstance(reader, Reader) else Reader(reader)
    ig = table(r, data, "integration")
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
            raise r.fail("integration.method", f"must be one of {', '.join(sorted(METHODS))}, got {show(method)}")
        opts["method"] = method
    if "coordinates" in ig:
        coordinates = ig["coordinates"]
        if not isinstance(coordinates, str) or coordinates not in STATE_COORDINATES:
            raise r.fail("integration.coordinates",
                         f"must be one of {', '.join(STATE_COORDINATES)}, got {show(coordinates)}")
        opts["coordinates"] = coordinates
    try:
        return IntegrationOptions(**opts)
    except OptionError as err:
        raise r.fail(f"integration.{err.field}", err.reason) from None
