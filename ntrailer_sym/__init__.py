"""ntrailer_sym: symbolic-to-numba code generation for the LbCS of a standard n-trailer robot.

The public API (docs/api.md)::

    import ntrailer_sym
    sc = ntrailer_sym.load("scenarios/scenario1.toml")   # a validated, frozen Scenario
    result = ntrailer_sym.run(sc)                        # RunResult: .trajectory, .summary
    result.trajectory.t, result.trajectory.x             # ntrailer_sym.Trajectory

``import ntrailer_sym`` stays cheap: SymPy, numba and numpy are imported only when a function
below is called or a class is first looked up.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.1.0"
__all__ = ["load", "run", "Scenario", "Trajectory", "RunResult", "ScenarioError"]


def load(path: str) -> Any:
    """Read and validate a scenario file: ``scenario.load``. Bad input raises ``ScenarioError``
    whose message is the CLI's one line ``FILE: FIELD: REASON``."""
    import importlib

    return importlib.import_module(".scenario", __name__).load(path)


def run(scenario: Any, **kwargs: Any) -> Any:
    """Run a scenario as ``ntrailer run`` does (escape strategy unless ``[escape] enabled = false``):
    ``runner.run``. Keyword arguments: ``options`` (an ``IntegrationOptions``), ``module``
    (a kernel module from ``runner.kernels_for``). Kernels for a new shape are generated on demand."""
    import importlib

    return importlib.import_module(".runner", __name__).run(scenario, **kwargs)


_LAZY = {"Scenario": "scenario", "ScenarioError": "scenario", "Trajectory": "trajectory", "RunResult": "runner"}


def __getattr__(name: str) -> Any:
    """The classes of ``__all__``, imported on first use (PEP 562)."""
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
