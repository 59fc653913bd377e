"""Progress bars: tqdm when it is installed, else a plain line on stderr."""
from __future__ import annotations

import sys
import time


class _PlainProgress:
    """A minimal progress line on stderr, redrawn at most twice a second."""

    def __init__(self, total: int, initial: int, unit: str, desc: str):
        self.total, self.done, self.unit, self.desc, self.last = total, initial, unit, desc, 0.0

    def update(self, n: int = 1) -> None:
        self.done += n
        now = time.perf_counter()
        if now - self.last > 0.5 or self.done >= self.total:
            self.last = now
            percent = 100.0 * self.done / max(self.total, 1)
            sys.stderr.write(f"\r{self.desc}: {self.done}/{self.total} {self.unit}s ({percent:.0f}%)")
            sys.stderr.flush()

    def close(self) -> None:
        sys.stderr.write("\n")


def progress_bar(total: int, *, initial: int = 0, unit: str, desc: str):
    """An object with update(n) and close()."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _PlainProgress(total, initial, unit, desc)
    return tqdm(total=total, initial=initial, unit=unit, desc=desc)
