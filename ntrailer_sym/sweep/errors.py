"""The one error type of sweeps (and of the commands built on them, such as tune)."""

from __future__ import annotations


class SweepError(ValueError):
    """Malformed spec or unusable results folder, as one line: '<file>: <field>: <reason>'."""
