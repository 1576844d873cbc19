"""The symbolic LbCS (SymPy) for any variant: one train's L(x) term by term (``terms``,
``kinematics``), the whole L(x) with the controllers (``system``), L(x, t) with obstacles at c + u t
and the dL/dt compensation (``timed``), and the joint L of several trains (``joint``).

The generator (``ntrailer_sym.codegen``) differentiates the local terms; the checks lambdify the
whole systems (``numeric``) to compare the generated code against.
"""

from .joint import JointSystem, build_joint_system
from .kinematics import body_poses, drift_fields, drift_recursion
from .numeric import NUMPY_FUNCTIONS, lambdify, lambdify_system
from .system import (
                     AccurateSystem,
                     SymbolicSystem,
                     accurate_system,
                     auxiliary,
                     build_system,
                     closed_loop_rhs,
                     controls,
                     tanh_speed,
)
from .terms import (
                     HALF,
                     MDT_MODES,
                     Barrier,
                     BodySymbols,
                     at_or_below,
                     body_symbols,
                     clamp,
                     corner_point,
                     corner_signs,
                     ellipse_side_barrier,
                     ellipse_side_parts,
                     guarded_div,
                     inside,
                     line_side_barrier,
                     line_side_parts,
                     side,
                     vertex_side_parts,
                     wall_barriers,
)
from .timed import TimedSystem, build_timed_system, compensation, derived_ldot, positive_part

__all__ = [
    "HALF", "MDT_MODES", "AccurateSystem", "Barrier", "BodySymbols", "JointSystem", "NUMPY_FUNCTIONS",
    "SymbolicSystem", "TimedSystem", "accurate_system", "at_or_below", "auxiliary", "body_poses", "body_symbols",
    "build_joint_system", "build_system", "build_timed_system", "clamp", "closed_loop_rhs", "compensation",
    "controls", "corner_point", "corner_signs", "derived_ldot", "drift_fields", "drift_recursion",
    "ellipse_side_barrier", "ellipse_side_parts", "guarded_div", "inside", "lambdify", "lambdify_system",
    "line_side_barrier", "line_side_parts", "positive_part", "side", "tanh_speed", "vertex_side_parts",
    "wall_barriers",
]
