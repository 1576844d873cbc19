"""One line on stderr when numba really compiles (not when it loads its cache): a shape's first
run on a machine compiles for seconds, and a silent wait looks like a hang."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager

from numba.core import event


class _FirstCompile(event.Listener):
    def __init__(self, what: str) -> None:
        self.what, self.said = what, False

    def on_start(self, ev: event.Event) -> None:
        if not self.said:
            self.said = True
            print(f"ntrailer: compiling {self.what} (first use of this shape on this machine; "
                  "cached for later runs)", file=sys.stderr, flush=True)

    def on_end(self, ev: event.Event) -> None:
        pass


@contextmanager
def announce_compile(what: str) -> Iterator[None]:
    """Within the block, the first numba compile prints one line naming ``what``."""
    listener = _FirstCompile(what)
    with event.install_listener("numba:compile", listener):
        yield
