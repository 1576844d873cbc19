"""A progress bar for many tasks (tqdm when installed, else a plain line on stderr)."""

from __future__ import annotations

import math
import sys
import time
from collections import Counter


class Progress:
    """Counts finished tasks by label (e.g. outcome) and shows them with rate and ETA.

    ``update(label, note=...)``: one more task; ``note`` replaces the label counts in the
    bar's postfix (tune: the best value so far).  No monitor thread: worker processes may
    be forked after the bar exists.
    """

    def __init__(self, total: int, initial: int, enabled: bool, *, desc: str = "sweep", unit: str = "run") -> None:
        self.total, self.count, self.enabled = total, initial, enabled
        self.initial = initial
        self.desc, self.unit = desc, unit
        self.counts: Counter[str] = Counter()
        self.bar = None
        self.start = time.monotonic()
        self.last = 0.0
        if not enabled:
            return
        try:
            from tqdm import tqdm
        except ImportError:
            return

        class _Bar(tqdm):  # no monitor thread (it would be running across fork and at exit)
            monitor_interval = 0

        self.bar = _Bar(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr,
                        dynamic_ncols=True, smoothing=0.05)

    def update(self, label: str, note: str | None = None) -> None:
        self.count += 1
        self.counts[label] += 1
        if not self.enabled:
            return
        if self.bar is not None:
            text = note if note is not None else " ".join(f"{k}={v}" for k, v in sorted(self.counts.items()))
            self.bar.set_postfix_str(text, refresh=False)
            self.bar.update(1)
            return
        now = time.monotonic()
        if now - self.last >= 1.0 or self.count == self.total:
            self.last = now
            rate = (self.count - self.initial) / max(now - self.start, 1e-9)
            eta = (self.total - self.count) / rate if rate > 0 else float("inf")
            eta_s = time.strftime("%H:%M:%S", time.gmtime(eta)) if math.isfinite(eta) and eta < 8.6e6 else "?"
            extra = f", {note}" if note else ""
            print(f"\r{self.desc}: {self.count}/{self.total} {self.unit}s "
                  f"({100 * self.count / max(self.total, 1):.0f}%), {rate:.2f} {self.unit}s/s, ETA {eta_s}{extra}",
                  end="", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        elif self.enabled and self.count > self.initial:
            print(file=sys.stderr)
