"""Scenario files -> one validated, frozen scene (docs/scenario_format.md).

``load(path)`` / ``parse(data, source)`` read every kind of file: one train or several
(``[[trains]]``), obstacles static or moving. Every refusal is one ``ScenarioError`` line
'<file>: <field>: <reason>'. Angles in files are in degrees (keys end in ``_deg``); inside
the program they are radians.

Modules: ``reader`` (bounded TOML reading, limits, the error format), ``tables`` (the schema,
one parser per table), ``motion`` (moving obstacles), ``model`` (the frozen parts),
``scene`` (the Scenario and the loader), ``checks`` (starts, targets, first step).
"""

from .checks import barrier_weights, check_first_step, check_scene, check_start, check_target
from .model import Control, Ellipse, Limits, Robot, Segment, Train
from .motion import MOTION_HEADER, Motion, MotionControl, displacement, motion_vector, obstacles_at, velocity
from .reader import MAX_ELLIPSES, MAX_LINES, MAX_TRAILERS, MAX_TRAINS, ScenarioError, display_path, read_toml
from .scene import Scenario, load, override_integration, parse
from .tables import MDT_MODES, TABLES, TOP, TRAINS_TOP

__all__ = [
    "Control", "Ellipse", "Limits", "MAX_ELLIPSES", "MAX_LINES", "MAX_TRAILERS", "MAX_TRAINS",
    "MDT_MODES", "MOTION_HEADER", "Motion", "MotionControl", "Robot", "Scenario", "ScenarioError", "Segment", "TABLES",
    "TOP", "TRAINS_TOP", "Train", "barrier_weights", "check_first_step", "check_scene", "check_start", "check_target",
    "display_path", "displacement", "load", "motion_vector", "obstacles_at", "override_integration", "parse",
    "read_toml", "velocity",
]
