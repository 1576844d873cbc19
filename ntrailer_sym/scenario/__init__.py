"""Scenario files -> one validated, frozen scene (docs/scenario_format.md).

``load(path)`` / ``parse(data, source)`` read every kind of file: one train or several
(``[[trains]]``), obstacles static or moving. Every refusal is one ``ScenarioError`` line
'<file>: <field>: <reason>'. Angles in files are in degrees (keys end in ``_deg``); inside
the program they are radians.

Modules: ``reader`` (bounded TOML reading, limits, the error format), ``tables`` (the schema,
one parser per table), ``motion`` (moving obstacles), ``model`` (the frozen parts),
``scene`` (the Scenario and the loader), ``checks`` (starts, targets, first step).
"""

from .checks import (
                     TARGET_HEADINGS,
                     barrier_cause,
                     barrier_weights,
                     check_first_step,
                     check_scene,
                     check_start,
                     check_starts_apart,
                     check_target,
)
from .model import Control, Ellipse, Limits, Robot, Segment, Train
from .motion import (
                     MAX_WAYPOINTS,
                     MOTION_HEADER,
                     Motion,
                     MotionControl,
                     displacement,
                     motion_vector,
                     obstacles_at,
                     velocity,
)
from .reader import (
                     DEFAULT_INTERACTION,
                     MAX_ANGLE_DEG,
                     MAX_ELLIPSES,
                     MAX_FILE_BYTES,
                     MAX_LENGTH,
                     MAX_LINES,
                     MAX_PHI_DEG,
                     MAX_THETA_DEG,
                     MAX_TOL,
                     MAX_TRAILERS,
                     MAX_TRAINS,
                     MAX_WEIGHT,
                     MIN_LENGTH,
                     MIN_WEIGHT,
                     ScenarioError,
                     display_path,
                     read_toml,
)
from .scene import Scenario, load, override_integration, parse
from .tables import (
                     MDT_MODES,
                     REQUIRED_TOP,
                     REQUIRED_TRAINS_TOP,
                     SHARED,
                     TABLES,
                     TOP,
                     TRAIN_TABLES,
                     TRAINS_TOP,
                     integration_options,
)

__all__ = [
    "Control", "DEFAULT_INTERACTION", "Ellipse", "Limits", "MAX_ANGLE_DEG", "MAX_ELLIPSES", "MAX_FILE_BYTES",
    "MAX_LENGTH", "MAX_LINES", "MAX_PHI_DEG", "MAX_THETA_DEG", "MAX_TOL", "MAX_TRAILERS", "MAX_TRAINS",
    "MAX_WAYPOINTS", "MAX_WEIGHT", "MDT_MODES", "MIN_LENGTH", "MIN_WEIGHT", "MOTION_HEADER", "Motion",
    "MotionControl", "REQUIRED_TOP", "REQUIRED_TRAINS_TOP", "Robot", "SHARED", "Scenario", "ScenarioError",
    "Segment", "TABLES", "TARGET_HEADINGS", "TOP", "TRAINS_TOP", "TRAIN_TABLES", "Train", "barrier_cause",
    "barrier_weights", "check_first_step", "check_scene", "check_start", "check_starts_apart", "check_target",
    "displacement", "display_path", "integration_options", "load", "motion_vector", "obstacles_at",
    "override_integration", "parse", "read_toml", "velocity",
]
