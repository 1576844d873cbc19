"""LLVM's optimisation level while a generated module's run path compiles.

numba optimises every library at ``config.OPT`` (-O3 unless NUMBA_OPT says otherwise). For the
generated kernels -O2 computes the same bits (strict IEEE arithmetic: no level may change a
result) in the same step time, and saves about half a second of a cold compile
(bench/compile_bench.py, the o3 row). ``level(2)`` lowers it only inside the block and only from
numba's default; a level the user chose with NUMBA_OPT (0, 1, 2 or max) is kept.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator

_LOCK = threading.Lock()


@contextlib.contextmanager
def level(opt: int) -> Iterator[None]:
    """numba compiles at LLVM -O``opt`` within the block (nests; restored on error)."""
    from numba.core import config  # here, not at import: refusing a bad file must not load numba

    with _LOCK:
        before = config.OPT
        default = (hasattr(config, "_OptLevel") and int(before) == 3
                   and not getattr(before, "is_opt_max", False))  # another numba: its own level
        if default:
            config.OPT = config._OptLevel(opt)
    try:
        yield
    finally:
        if default:
            with _LOCK:
                config.OPT = before
