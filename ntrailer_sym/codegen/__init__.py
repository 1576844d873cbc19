"""Code generation: a Variant -> one numba module (``generate``, ``write_module``, ``module_name``).

The generated module is built from small pieces, because one monolithic expression
for L and its gradient does not scale (DEVELOPERS.md):

* one kernel per barrier type (``barriers``: ellipse, segment, walls; vertex-side for several
  trains), each a function of a single body's pose, differentiated by SymPy and reduced by CSE;
* runtime loops over bodies and obstacles that call those kernels and accumulate the
  body-local gradients (``train``), and over the body pairs of different trains (``joint``);
* the n-specific parts, unrolled and O(n) (``state``): body positions (2), the chain rule
  from body poses to the state, the hitch barriers, the kinematics (1), the controllers (18)
  and, where obstacles move, the dL/dt compensation;
* the public functions (``api``) and the guarded explicit Runge-Kutta loop (``loop``), so one
  ``cache=True`` module holds everything the integrator calls;
* for a single train among static obstacles, the same closed loop and loop over BATCH_LANES runs
  at once (``batch``: ``_rhs_batch``, ``integrate_batch``; one run per SIMD lane), which numba
  compiles only where a batch runs (sweeps, tune, fields).

Obstacle data and every control parameter stay in the runtime vector ``p``
(``layout.param_fields``; several trains: every train's vector, then rho), the obstacles'
motion in ``mo`` (``Scenario.motion_vector``), so a module serves every scene of its variant.
"""

from __future__ import annotations

from pathlib import Path

from .. import resources
from ..variant import Variant
from .batch import BATCH_LANES
from .identity import GENERATOR, generator_hash, source_hash
from .module import GeneratedModule, generate


def module_name(variant: Variant) -> str:
    """File stem of the module of ``variant`` (``Variant.module_name``)."""
    return variant.module_name


def write_module(variant: Variant, directory: Path) -> Path:
    """Write the module of ``variant`` as ``directory/<module_name>.py`` unless it is there unchanged,
    through a temporary file unique to this process; returns its path."""
    path = directory / f"{variant.module_name}.py"
    data = generate(variant).source.encode()
    if not (path.exists() and path.read_bytes() == data):
        resources.write_atomic(path, data)
    return path


__all__ = ["BATCH_LANES", "GENERATOR", "GeneratedModule", "generate", "generator_hash", "module_name", "source_hash",
           "write_module"]
