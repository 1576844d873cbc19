"""Write a corpus of hostile scenario files and command lines (test data for test_hostile_inputs.py).

Run as a script to write the corpus somewhere to look at it:
    python tests/hostile/make_corpus.py DIR

Every case is something the loader or the command line must refuse with one line
``ntrailer: error: FILE: FIELD: REASON`` and exit status 2, before any work.  Each case
says which text the error line must contain (``expect``: the field, or for whole-file
problems the kind of problem).  The corpus covers every field of the scenario schema
(wrong type, bool where a number belongs, non-finite, out of range, extreme magnitudes)
and the classes of issue 8: encoding, nesting, huge integers, sizes, time and steps,
values at 1e308, unreachable targets, and bad command lines.
"""

from __future__ import annotations

import copy
import datetime as _dt
import math
import sys
import tomllib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

HERE = Path(__file__).resolve().parent
BASE = HERE.parent.parent / "scenarios" / "scenario1.toml"


@dataclass(frozen=True)
class FileCase:
    name: str  # file name in the corpus folder
    expect: str  # text the error line must contain (the field, or the kind of file problem)


@dataclass(frozen=True)
class CommandCase:
    name: str
    argv: tuple[str, ...]  # "{scenario}", "{out}", "{file}" are filled in by the test
    expect: str


# ----------------------------------------------------------------------------- a tiny TOML writer
def _key(k: str) -> str:
    return k if k.replace("_", "").replace("-", "").isalnum() and k.isascii() else _string(k)


def _string(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ord(ch) < 0x20 or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04x}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def _value(v: object) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return _string(v)
    if isinstance(v, (_dt.datetime, _dt.date, _dt.time)):
        return v.isoformat()
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def dumps(doc: dict) -> str:
    """TOML text for a parsed scenario document (tables and arrays of tables at the top)."""
    lines = []
    for k, v in doc.items():
        if not isinstance(v, dict) and not (isinstance(v, list) and v and all(isinstance(x, dict) for x in v)):
            lines.append(f"{_key(k)} = {_value(v)}")
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"\n[{_key(k)}]")
            lines += [f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for row in v:
                lines.append(f"\n[[{_key(k)}]]")
                lines += [f"{_key(kk)} = {_value(vv)}" for kk, vv in row.items()]
    return "\n".join(lines) + "\n"


def base_doc() -> dict:
    return tomllib.loads(BASE.read_text())


# ----------------------------------------------------------------------------- mutations
Mutation = Callable[[dict], None]


def _set(path: str, value: object) -> Mutation:
    """Set a dotted path like 'robot.width' or 'ellipses.0.centre' (a list index as a number)."""
    def apply(doc: dict) -> None:
        *parents, last = path.split(".")
        node: object = doc
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]  # type: ignore[index]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value  # type: ignore[index]
    return apply


def _delete(path: str) -> Mutation:
    def apply(doc: dict) -> None:
        *parents, last = path.split(".")
        node: object = doc
        for part in parents:
            node = node[int(part)] if isinstance(node, list) else node[part]  # type: ignore[index]
        del node[last]  # type: ignore[arg-type]
    return apply


def _all(*mutations: Mutation) -> Mutation:
    def apply(doc: dict) -> None:
        for m in mutations:
            m(doc)
    return apply


WHEN = _dt.datetime(1979, 5, 27, 7, 32)
NOT_A_NUMBER = [("str", "1.0"), ("bool", True), ("list", [1.0]), ("table", {"x": 1.0}), ("date", WHEN)]
NOT_FINITE = [("inf", math.inf), ("ninf", -math.inf), ("nan", math.nan), ("hugeint", 10**400)]

# (field path in the file, how it reads in the error, kind of number)
NUMBER_FIELDS = [
    ("robot.tractor_length", "robot.tractor_length", "length"),
    ("robot.trailer_lengths", "robot.trailer_lengths", "length"),
    ("robot.width", "robot.width", "length"),
    ("robot.clearance_length", "robot.clearance_length", "nonneg"),
    ("robot.clearance_width", "robot.clearance_width", "nonneg"),
    ("start.v", "start.v", "any"),
    ("start.omega", "start.omega", "any"),
    ("target.radius", "target.radius", "length"),
    ("limits.v_max", "limits.v_max", "length"),
    ("limits.phi_max_deg", "limits.phi_max_deg", "positive"),
    ("limits.theta_max_deg", "limits.theta_max_deg", "positive"),
    ("workspace.eta1", "workspace.eta1", "length"),
    ("workspace.eta2", "workspace.eta2", "length"),
    ("control.alpha", "control.alpha", "weight"),
    ("control.xi", "control.xi", "weight"),
    ("control.xi_star", "control.xi_star", "weight"),
    ("control.varsigma", "control.varsigma", "weight"),
    ("control.varsigma_star", "control.varsigma_star", "weight"),
    ("control.chi", "control.chi", "weight"),
    ("control.chi_star", "control.chi_star", "weight"),
    ("convergence.delta1", "convergence.delta1", "weight"),
    ("convergence.delta2", "convergence.delta2", "weight"),
    ("integration.dt", "integration.dt", "positive"),
    ("integration.t_final", "integration.t_final", "positive"),
    ("integration.dt_min", "integration.dt_min", "positive"),
    ("integration.l_rtol", "integration.l_rtol", "nonneg"),
    ("integration.l_atol", "integration.l_atol", "nonneg"),
    ("integration.v_tol", "integration.v_tol", "positive"),
    ("integration.w_tol", "integration.w_tol", "positive"),
    ("integration.stall_time", "integration.stall_time", "positive"),
]
VECTOR_FIELDS = [  # two-number lists
    ("start.position", "start.position"),
    ("target.position", "target.position"),
    ("ellipses.0.centre", "ellipses[0].centre"),
    ("ellipses.0.semi_axes", "ellipses[0].semi_axes"),
    ("lines.0.from", "lines[0].from"),
    ("lines.0.to", "lines[0].to"),
]
INT_FIELDS = [("robot.trailers", "robot.trailers"), ("integration.record_every", "integration.record_every"),
              ("integration.max_steps", "integration.max_steps")]
STRING_FIELDS = [("name", "name"), ("description", "description"), ("mdt", "mdt"),
                 ("integration.method", "integration.method"), ("integration.coordinates", "integration.coordinates"),
                 ("ellipses.0.note", "ellipses[0].note"),
                 ("lines.0.note", "lines[0].note")]
TABLES = ["robot", "start", "target", "limits", "workspace", "control", "convergence", "integration"]
REQUIRED = {"robot": "width", "start": "position", "target": "radius", "limits": "v_max", "workspace": "eta1",
            "control": "chi", "convergence": "delta2", "integration": "dt"}


def mutation_cases() -> list[tuple[str, Mutation, str]]:
    """(name, mutation of the base document, expected text in the error)."""
    cases: list[tuple[str, Mutation, str]] = []
    n = base_doc()["robot"]["trailers"]
    for path, shown, kind in NUMBER_FIELDS:
        for label, value in NOT_A_NUMBER + NOT_FINITE:
            cases.append((f"{shown}-{label}", _set(path, value), shown))
        if kind in ("length", "positive", "weight"):
            cases.append((f"{shown}-zero", _set(path, 0.0), shown))
            cases.append((f"{shown}-negative", _set(path, -1.0), shown))
        if kind == "nonneg":
            cases.append((f"{shown}-negative", _set(path, -0.5), shown))
        cases.append((f"{shown}-1e308", _set(path, 1e308), shown))
        if kind in ("length", "weight"):
            cases.append((f"{shown}-subnormal", _set(path, 5e-324), shown))
    for path, shown in VECTOR_FIELDS:
        for label, bad in (("short", [1.0]), ("scalar", 1.0), ("bool", [True, 0.0]), ("nested", [[1.0], 2.0]),
                           ("1e308", [1e308, 1e308]), ("nan", [math.nan, 0.0])):
            cases.append((f"{shown}-{label}", _set(path, bad), shown))
    for path, shown in INT_FIELDS:
        cases += [(f"{shown}-float", _set(path, 2.5), shown), (f"{shown}-bool", _set(path, True), shown),
                  (f"{shown}-str", _set(path, "4"), shown), (f"{shown}-negative", _set(path, -3), shown),
                  (f"{shown}-2pow70", _set(path, 2**70), shown), (f"{shown}-huge", _set(path, 10**4000), shown)]
    for path, shown in STRING_FIELDS:
        cases += [(f"{shown}-int", _set(path, 5), shown), (f"{shown}-list", _set(path, ["rk4"]), shown),
                  (f"{shown}-table", _set(path, {"a": 1}), shown), (f"{shown}-bool", _set(path, False), shown)]
    for table in TABLES:
        cases += [(f"{table}-unknown-key", _set(f"{table}.colour", 1.0), f"{table}.colour"),
                  (f"{table}-missing-key", _delete(f"{table}.{REQUIRED[table]}"), f"{table}.{REQUIRED[table]}"),
                  (f"{table}-not-a-table", _set(table, [1, 2]), table),
                  (f"{table}-missing", _delete(table), table)]
    cases += [
        ("top-unknown-key", _set("colour", "red"), "colour"),
        ("ellipses-not-array", _set("ellipses", 5), "ellipses"),
        ("ellipses-row-not-table", _set("ellipses", [1, 2]), "ellipses[0]"),
        ("ellipses-unknown-key", _set("ellipses.0.colour", 1), "ellipses[0].colour"),
        ("ellipses-missing-key", _delete("ellipses.0.semi_axes"), "ellipses[0].semi_axes"),
        ("lines-missing-key", _delete("lines.0.to"), "lines[0].to"),
        ("lines-zero-length", _set("lines.0.to", [-10.0, -20.0]), "lines[0]"),
        # types: bools and junk inside number lists
        ("alpha-bools", _set("control.alpha", [True] * (n + 2)), "control.alpha[0]"),
        ("alpha-one-bool", _set("control.alpha", [0.01] * (n + 1) + [False]), f"control.alpha[{n + 1}]"),
        ("alpha-nested-junk", _set("control.alpha", [[0.01]] * (n + 2)), "control.alpha[0]"),
        ("alpha-short", _set("control.alpha", [0.01, 0.01]), "control.alpha"),
        ("chi-bool-deep", _set("control.chi", [[0.1, 0.1, True, 0.1]] * (n + 1)), "control.chi[0][2]"),
        ("xi-ragged", _set("control.xi", [[[0.01] * 8, [0.01] * 7]] * (n + 1)), "control.xi[0][1]"),
        ("xi-string-deep", _set("control.xi", [[[0.01] * 7 + ["x"], [0.01] * 8]] * (n + 1)), "control.xi[0][0][7]"),
        ("trailer-lengths-bool", _set("robot.trailer_lengths", [4.0, True, 4.0, 4.0]), "robot.trailer_lengths[1]"),
        ("angles-bool", _set("start.angles_deg", [0.0, 0.0, True, 0.0, 0.0]), "start.angles_deg[2]"),
        ("angles-short", _set("start.angles_deg", [0.0]), "start.angles_deg"),
        ("angles-huge", _set("start.angles_deg", [1e308] * (n + 1)), "start.angles_deg[0]"),
        # sizes that cannot work: refused before anything of that size is built
        ("trailers-1e9", _set("robot.trailers", 10**9), "robot.trailers"),
        ("trailers-2pow70", _set("robot.trailers", 2**70), "robot.trailers"),
        ("trailers-1000-consistent", _all(_set("robot.trailers", 1000), _set("start.angles_deg", [0.0] * 1001)),
         "robot.trailers"),
        ("trailers-1e6", _set("robot.trailers", 10**6), "robot.trailers"),
        ("trailers-65", _all(_set("robot.trailers", 65), _set("start.angles_deg", [0.0] * 66)), "robot.trailers"),
        # the most obstacles allowed, the culprit last: the start and target tests stay bounded
        ("start-on-ellipse-999-of-1000", _set("ellipses", [{"centre": [55.0, 55.0 - 0.01 * k], "semi_axes": [0.1, 0.1]}
                                                         for k in range(999)]
                                           + [{"centre": [-32.0, 50.0], "semi_axes": [1.0, 1.0]}]), "ellipses[999]"),
        ("target-on-line-999-of-1000", _set("lines", [{"from": [-55.0, -55.0 + 0.01 * k], "to": [-54.0, -55.0]}
                                                       for k in range(999)]
                                            + [{"from": [48.0, -50.0], "to": [52.0, -50.0]}]), "lines[999]"),
        ("ellipses-1001", _set("ellipses", [{"centre": [55.0, 55.0], "semi_axes": [0.1, 0.1]}] * 1001), "ellipses"),
        ("lines-1001", _set("lines", [{"from": [55.0, 55.0], "to": [56.0, 56.0]}] * 1001), "lines"),
        # time and steps
        ("t-final-1e9", _set("integration.t_final", 1e9), "integration.t_final"),
        ("t-final-1e308", _set("integration.t_final", 1e308), "integration.t_final"),
        ("dt-5e-324", _set("integration.dt", 5e-324), "integration.dt"),
        ("dt-and-dt-min-5e-324", _all(_set("integration.dt", 5e-324), _set("integration.dt_min", 5e-324)),
         "integration.dt_min"),
        ("dt-min-above-dt", _set("integration.dt_min", 0.1), "integration.dt_min"),
        ("max-steps-1e30", _set("integration.max_steps", 10**30), "integration.max_steps"),
        ("max-steps-zero", _set("integration.max_steps", 0), "integration.max_steps"),
        ("steps-1e10", _all(_set("integration.t_final", 1e6), _set("integration.dt", 1e-4),
                            _set("integration.dt_min", 1e-8)), "integration.dt"),
        ("records-too-many", _all(_set("integration.t_final", 1e6), _set("integration.record_every", 1)),
         "integration.record_every"),
        ("stall-time-1e300", _set("integration.stall_time", 1e300), "integration.stall_time"),
        ("method-rk45", _set("integration.method", "rk45"), "integration.method"),
        ("coordinates-polar", _set("integration.coordinates", "polar"), "integration.coordinates"),
        # moving obstacles: motion tables and the [moving] table
        ("moving-not-table", _set("moving", 3), "moving"),
        ("ellipse-motion-not-table", _set("ellipses.0.motion", "east"), "ellipses[0].motion"),
        ("ellipse-motion-velocity-1e308", _set("ellipses.0.motion", {"velocity": [1e308, 0.0]}),
         "ellipses[0].motion.velocity[0]"),
        ("line-motion-both", _set("lines.0.motion", {"velocity": [1.0, 0.0], "waypoints": [[1.0, 0.0, 0.0]]}),
         "lines[0].motion"),
        ("line-motion-waypoint-time-back", _set("lines.0.motion", {"waypoints": [[2.0, 0.0, 0.0], [1.0, 0.0, 0.0]]}),
         "lines[0].motion.waypoints[1][0]"),
        # the optional [escape] table
        ("escape-not-table", _set("escape", 3), "escape"),
        ("escape-unknown-key", _set("escape", {"enable": False}), "escape.enable"),
        ("escape-enabled-int", _set("escape", {"enabled": 1}), "escape.enabled"),
        ("escape-margin-negative", _set("escape", {"margin": -1.0}), "escape.margin"),
        ("escape-margin-1e308", _set("escape", {"margin": 1e308}), "escape.margin"),
        ("escape-switch-radius-zero", _set("escape", {"switch_radius": 0.0}), "escape.switch_radius"),
        ("escape-lookahead-bool", _set("escape", {"lookahead": True}), "escape.lookahead"),
        ("escape-stall-time-1e300", _set("escape", {"stall_time": 1e300}), "escape.stall_time"),
        ("escape-replans-huge", _set("escape", {"max_replans": 10**30}), "escape.max_replans"),
        ("mdt-fuzzy", _set("mdt", "fuzzy"), "mdt"),
        ("phi-max-90", _set("limits.phi_max_deg", 90.0), "limits.phi_max_deg"),
        ("phi-max-89.95", _set("limits.phi_max_deg", 89.95), "limits.phi_max_deg"),
        ("theta-max-200", _set("limits.theta_max_deg", 200.0), "limits.theta_max_deg"),
        # values at 1e308: the right reason, and no overflow warning before it
        ("start-1e308", _set("start.position", [1e308, 1e308]), "outside the workspace"),
        ("start-minus-1e308", _set("start.position", [-1e308, 0.0]), "outside the workspace"),
        ("target-1e308", _set("target.position", [1e308, -1e308]), "outside the workspace"),
        ("everything-1e308", _all(_set("start.position", [1e308, 1e308]), _set("target.position", [1e308, 1e308]),
                                  _set("ellipses.0.centre", [1e308, 1e308])), "start.position"),
        ("workspace-1e308", _set("workspace.eta1", 1e308), "workspace.eta1"),
        ("eta-tiny", _set("workspace.eta2", 1e-300), "workspace.eta2"),
        # starts outside the admissible domain
        ("start-on-ellipse", _set("ellipses.0.centre", [-32.0, 50.0]), "start.position"),
        ("start-on-line", _all(_set("lines.0.from", [-60.0, 50.0]), _set("lines.0.to", [-40.0, 50.0])),
         "start.position"),
        ("start-hitch-bent", _set("start.angles_deg", [0.0, 0.0, 80.0, 80.0, 80.0]), "start.angles_deg[2]"),
        ("start-v-at-vmax", _set("start.v", 5.0), "start.v"),
        ("start-omega-too-fast", _set("start.omega", 100.0), "start.omega"),
        # targets the tractor cannot reach
        ("target-outside", _set("target.position", [70.0, 0.0]), "target.position"),
        ("target-in-ellipse", _set("target.position", [0.0, -50.0]), "target.position"),
        ("target-at-wall", _set("target.position", [59.0, -59.0]), "target.position"),
        ("target-in-narrow-slot", _all(
            _set("target.position", [50.0, -50.0]),
            _set("lines", [{"from": [40.0, -51.0], "to": [58.0, -51.0]}, {"from": [40.0, -49.0], "to": [58.0, -49.0]},
                           {"from": [49.0, -40.0], "to": [49.0, -58.0]},
                           {"from": [51.0, -40.0], "to": [51.0, -58.0]}])),
         "target.position"),
    ]
    return cases


TRAINS_BASE = HERE.parent.parent / "scenarios" / "trains" / "crossing_moving.toml"  # several trains, moving


def trains_mutation_cases() -> list[tuple[str, Mutation, str]]:
    """(name, mutation of the several-trains base, expected text): the same one line for every kind of file."""
    def nine(doc: dict) -> None:
        doc["trains"] = [copy.deepcopy(doc["trains"][0]) for _ in range(9)]

    def second_on_first(doc: dict) -> None:
        doc["trains"][1]["start"] = copy.deepcopy(doc["trains"][0]["start"])

    def same_targets(doc: dict) -> None:
        doc["trains"][1]["target"] = copy.deepcopy(doc["trains"][0]["target"])

    return [
        ("trains-9", nine, "trains: at most 8 trains"),
        ("trains-empty", _set("trains", []), "trains: must be a non-empty array"),
        ("trains-row-not-table", _set("trains.1", 5), "trains[1]: must be a table"),
        ("trains-missing-table", _delete("trains.0.convergence"), "trains[0].convergence: missing table"),
        ("trains-unknown-key", _set("trains.1.colour", 1), "trains[1].colour: unknown key"),
        ("trains-typo", _set("trains.1.convergence.detla1", 1.0), 'trains[1].convergence.detla1: unknown key (did you'),
        ("trains-name-int", _set("trains.0.name", 3), "trains[0].name: must be a string"),
        ("trains-robot-n-1e9", _set("trains.1.robot.trailers", 10**9), "trains[1].robot.trailers"),
        ("trains-angles-short", _set("trains.0.start.angles_deg", [0.0]), "trains[0].start.angles_deg"),
        ("trains-xi-ragged", _set("trains.0.control.xi", [[[0.5]], [[0.5]]]), "trains[0].control.xi"),
        ("trains-theta-180", _set("trains.1.limits.theta_max_deg", 180.0), "trains[1].limits.theta_max_deg"),
        ("trains-starts-overlap", second_on_first, "trains[1].start.position"),
        ("trains-targets-together", same_targets, "trains[1].target.position: unreachable together"),
        ("trains-target-on-parked-ellipse", _set("trains.1.target.position", [5.0, -23.0]),
         "trains[1].target.position: unreachable"),
        ("trains-robot-at-top", _set("robot", {"trailers": 1}), "robot: unknown key at the top"),
        ("trains-interaction-inf", _set("interaction.weight", math.inf), "interaction.weight"),
        ("trains-interaction-typo", _set("interaction", {"wieght": 0.1}), 'interaction.wieght: unknown key (did'),
        ("trains-motion-1e308", _set("ellipses.0.motion", {"velocity": [1e308, 0.0]}),
         "ellipses[0].motion.velocity[0]"),
        ("trains-moving-typo", _set("moving.esp", 0.5), 'moving.esp: unknown key (did you mean "eps"?)'),
        ("trains-workspace-missing", _delete("workspace"), "workspace: missing table"),
    ]


def raw_cases() -> list[tuple[str, bytes, str]]:
    """(file name, raw bytes, expected text) for encoding and parser classes."""
    text = BASE.read_text()
    nested = "x = " + "[" * 5000 + "]" * 5000 + "\n"
    return [
        ("latin1.toml", text.replace('name = "scenario1"', 'name = "sc\u00e9nario"').encode("latin-1"), "not UTF-8"),
        ("utf16.toml", text.encode("utf-16"), "not UTF-8"),
        ("utf16-be.toml", text.encode("utf-16-be"), "not valid TOML"),
        ("utf32.toml", text.encode("utf-32"), "not UTF-8"),
        ("binary-junk.toml", bytes((i * 37 + 11) % 256 for i in range(4096)), "not UTF-8"),
        ("nul-bytes.toml", b"\x00" * 64, "not valid TOML"),
        ("png-header.toml", b"\x89PNG\r\n\x1a\n" + b"\x00" * 32, "not UTF-8"),
        ("nested-arrays.toml", nested.encode(), "nested too deeply"),
        ("nested-tables.toml", ("x = " + "{a = " * 3000 + "1" + "}" * 3000 + "\n").encode(), "not valid TOML"),
        ("int-5000-digits.toml", (text + "\n[extra]\nbig = " + "9" * 5000 + "\n").encode(), "not valid TOML"),
        ("int-4000-digits-width.toml", text.replace("width = 3.0", "width = " + "9" * 4000).encode(),
         "robot.width"),
        ("syntax-error.toml", b"[robot\ntrailers = 1\n", "not valid TOML"),
        ("duplicate-key.toml", (text + "\n[robot]\ntrailers = 2\n").encode(), "not valid TOML"),
        ("empty.toml", b"", "missing table"),
        ("only-comments.toml", b"# nothing here\n", "missing table"),
        ("too-large.toml", (text + "#" + "x" * (300 * 1024) + "\n").encode(), "too large"),
        ("stray-control-char.toml", text.replace("trailers = 4", "trailers = 4\x07").encode(), "not valid TOML"),
        ("bom-utf8-then-junk.toml", b"\xef\xbb\xbf" + b"\xff\xfe", "not UTF-8"),
    ]


def command_cases() -> list[CommandCase]:
    return [
        CommandCase("out-is-a-file", ("run", "{scenario}", "--out", "{file}"), "--out"),
        CommandCase("out-under-a-file", ("run", "{scenario}", "--out", "{file}/sub"), "--out"),
        CommandCase("out-empty", ("run", "{scenario}", "--out", ""), "--out"),
        CommandCase("out-blank", ("run", "{scenario}", "--out", "   "), "--out"),
        CommandCase("dt-inf", ("run", "{scenario}", "--out", "{out}", "--dt", "inf"), "--dt"),
        CommandCase("dt-nan", ("run", "{scenario}", "--out", "{out}", "--dt", "nan"), "--dt"),
        CommandCase("dt-negative", ("run", "{scenario}", "--out", "{out}", "--dt", "-0.01"), "--dt"),
        CommandCase("dt-zero", ("run", "{scenario}", "--out", "{out}", "--dt", "0"), "--dt"),
        CommandCase("dt-word", ("run", "{scenario}", "--out", "{out}", "--dt", "fast"), "--dt"),
        CommandCase("dt-5e-324", ("run", "{scenario}", "--out", "{out}", "--dt", "5e-324"), "integration.dt"),
        CommandCase("t-final-inf", ("run", "{scenario}", "--out", "{out}", "--t-final", "inf"), "--t-final"),
        CommandCase("t-final-1e12", ("run", "{scenario}", "--out", "{out}", "--t-final", "1e12"), "--t-final"),
        CommandCase("t-final-1e9", ("run", "{scenario}", "--out", "{out}", "--t-final", "1e9"), "--t-final"),
        CommandCase("t-final-negative", ("run", "{scenario}", "--out", "{out}", "--t-final", "-5"), "--t-final"),
        CommandCase("run-missing-file", ("run", "{out}/nope.toml", "--out", "{out}"), "cannot read"),
        CommandCase("run-folder-as-file", ("run", "{folder}", "--out", "{out}"), "cannot read"),
        CommandCase("run-no-out", ("run", "{scenario}"), "--out"),
        CommandCase("run-bad-format", ("run", "{scenario}", "--out", "{out}", "--format", "bmp"), "--format"),
        CommandCase("gen-n-1e6", ("gen", "--n", "1000000"), "--n"),
        CommandCase("gen-n-1e9", ("gen", "--n", "1000000000"), "--n"),
        CommandCase("gen-n-2pow70", ("gen", "--n", str(2**70)), "--n"),
        CommandCase("gen-n-65", ("gen", "--n", "65"), "--n"),
        CommandCase("gen-n-negative", ("gen", "--n", "-3"), "--n"),
        CommandCase("gen-n-word", ("gen", "--n", "four"), "--n"),
        CommandCase("gen-q-huge", ("gen", "--n", "2", "--q", "1000000"), "--q"),
        CommandCase("gen-m-huge", ("gen", "--n", "2", "--m", "10000000000"), "--m"),
        CommandCase("gen-out-is-a-file", ("gen", "--n", "2", "--out", "{file}"), "--out"),
        CommandCase("gen-out-empty", ("gen", "--n", "2", "--out", ""), "--out"),
        CommandCase("check-states-negative", ("check", "--n", "2", "--states", "-5"), "--states"),
        CommandCase("check-states-zero", ("check", "--n", "2", "--states", "0"), "--states"),
        CommandCase("check-states-huge", ("check", "--n", "2", "--states", "1000000000"), "--states"),
        CommandCase("check-n-1000", ("check", "--n", "1000"), "--n"),
        CommandCase("check-q-huge", ("check", "--n", "1", "--q", "100000"), "--q"),
        CommandCase("check-seed-negative", ("check", "--n", "1", "--seed", "-1"), "--seed"),
        CommandCase("unknown-command", ("fly",), "command"),
        CommandCase("unknown-option", ("run", "{scenario}", "--out", "{out}", "--warp", "9"), "--warp"),
    ]


def file_cases() -> list[tuple[str, bytes, str]]:
    """Every hostile scenario file as (file name, bytes, expected text in the error line)."""
    cases: list[tuple[str, bytes, str]] = []
    for k, (name, mutate, expect) in enumerate(mutation_cases()):
        doc = copy.deepcopy(base_doc())
        mutate(doc)
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in name)
        cases.append((f"m{k:03d}-{safe}.toml", dumps(doc).encode("utf-8"), expect))
    for k, (name, mutate, expect) in enumerate(trains_mutation_cases()):
        doc = tomllib.loads(TRAINS_BASE.read_text())
        mutate(doc)
        cases.append((f"t{k:03d}-{name}.toml", dumps(doc).encode("utf-8"), expect))
    return cases + raw_cases()


def write_corpus(directory: Path) -> list[FileCase]:
    """Write every hostile scenario file into ``directory``; returns the cases."""
    directory.mkdir(parents=True, exist_ok=True)
    cases = []
    for name, raw, expect in file_cases():
        (directory / name).write_bytes(raw)
        cases.append(FileCase(name, expect))
    return cases


if __name__ == "__main__":
    out = Path(sys.argv[1] if len(sys.argv) > 1 else "hostile_corpus")
    written = write_corpus(out)
    print(f"wrote {len(written)} files into {out}; {len(command_cases())} command lines")
