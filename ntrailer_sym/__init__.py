"""ntrailer_sym: symbolic-to-numba code generation for the LbCS of a standard n-trailer robot."""

__version__ = "0.1.0"
