"""What one generated kernel module is for: the generator's config and the runtime's description.

A scene of 1..8 trains among ellipses and segments, static or moving, needs one module; the
module is fixed by the trains' trailer counts, the obstacle counts, the mdt mode and whether
obstacles move (``timed``: the kernels then take the time t and the motion vector ``mo``).
The generator reads a Variant to decide what to emit; the runtime reads the same Variant to
know how to call the module and what its record columns are.
"""

from __future__ import annotations

from dataclasses import dataclass

from .layout import MAX_TRAILERS, Shape

MAX_TRAINS = 8
MDT_MODES = ("exact", "paper")


@dataclass(frozen=True)
class Variant:
    trains: tuple[int, ...]  # trailer count n of each train, in the scene's order
    q: int  # ellipses (shared by every train)
    m: int  # line segments (shared by every train)
    mdt: str = "exact"
    timed: bool = False  # some obstacle moves: kernels take t and the motion vector

    def __post_init__(self) -> None:
        if not isinstance(self.trains, tuple) or not 1 <= len(self.trains) <= MAX_TRAINS:
            raise ValueError(f"a variant has 1 to {MAX_TRAINS} trains, got {self.trains!r}")
        for n in self.trains:
            if not isinstance(n, int) or isinstance(n, bool) or not 0 <= n <= MAX_TRAILERS:
                raise ValueError(f"trailer counts must be integers 0..{MAX_TRAILERS}, got {self.trains!r}")
        Shape(self.trains[0], self.q, self.m)  # checks q and m
        if self.mdt not in MDT_MODES:
            raise ValueError(f"mdt must be one of {MDT_MODES}, got {self.mdt!r}")

    @classmethod
    def single(cls, n: int, q: int, m: int, mdt: str = "exact", *, timed: bool = False) -> Variant:
        return cls((n,), q, m, mdt, timed)

    @property
    def several(self) -> bool:
        """More than one train: the joint L with inter-train barriers."""
        return len(self.trains) > 1

    @property
    def shapes(self) -> tuple[Shape, ...]:
        return tuple(Shape(n, self.q, self.m) for n in self.trains)

    @property
    def state_size(self) -> int:
        return sum(s.state_size for s in self.shapes)

    @property
    def coordinates(self) -> tuple[str, ...]:
        """State coordinates the module evaluates in ("accurate": z = (x0 - tau1, ..., u, r))."""
        return ("direct",) if (self.timed or self.several) else ("direct", "accurate")

    @property
    def record_columns(self) -> tuple[str, ...]:
        """Columns of the RK loop's rec_s, in order (h: the step used)."""
        base = ("L", "ldot", "minb", "h") if self.several else ("L", "ldot", "s1", "s2", "minb", "h")
        return (*base, "lt") if self.timed else base

    def describe(self) -> str:
        """The variant as a user reads it: ``n=4, q=8, m=4, mdt=exact`` (``trains n=4,4``, ``moving obstacles``)."""
        trains = f"trains n={','.join(map(str, self.trains))}" if self.several else f"n={self.trains[0]}"
        return f"{trains}, q={self.q}, m={self.m}, mdt={self.mdt}{', moving obstacles' if self.timed else ''}"

    def gen_command(self) -> str:
        """The ``ntrailer gen`` command line that writes this variant's module."""
        shape = f"--trains {','.join(map(str, self.trains))}" if self.several else f"--n {self.trains[0]}"
        return f"ntrailer gen {shape} --q {self.q} --m {self.m} --mdt {self.mdt}{' --moving' if self.timed else ''}"

    @property
    def module_name(self) -> str:
        """File stem of the module: lbcs_n4_q8_m4_exact, lbcs_trains_n4-4_q0_m2_exact, ..._moving.
        Built from validated integers only."""
        if self.several:
            stem = f"lbcs_trains_n{'-'.join(map(str, self.trains))}_q{self.q}_m{self.m}_{self.mdt}"
        else:
            stem = f"lbcs_n{self.trains[0]}_q{self.q}_m{self.m}_{self.mdt}"
        return stem + ("_moving" if self.timed else "")
