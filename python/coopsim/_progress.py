"""Progress bars: tqdm's (``tqdm.auto``: a widget in Jupyter, text in a terminal) when it
is installed, else a plain one-line bar on stderr."""

from __future__ import annotations

import sys
import time


class _TextBar:
    def __init__(self, total, desc, unit):
        self.total, self.desc, self.unit = total, desc, unit
        self.n = 0
        self.t0 = time.monotonic()
        self._last = 0.0

    def update_to(self, n):
        self.n = n
        now = time.monotonic()
        if now - self._last < 0.1 and n < self.total:
            return
        self._last = now
        frac = 0.0 if not self.total else min(1.0, n / self.total)
        width = 30
        bar = "#" * int(frac * width) + "-" * (width - int(frac * width))
        total = f"{self.total:g}" if isinstance(self.total, float) else f"{self.total}"
        done = f"{n:.3g}" if isinstance(n, float) else f"{n}"
        sys.stderr.write(f"\r{self.desc} [{bar}] {done}/{total} {self.unit} {now - self.t0:.1f} s")
        sys.stderr.flush()

    def close(self):
        sys.stderr.write("\n")
        sys.stderr.flush()


class _TqdmBar:
    def __init__(self, tqdm, total, desc, unit):
        self.bar = tqdm(total=total, desc=desc, unit=unit, leave=True)

    def update_to(self, n):
        self.bar.n = n
        self.bar.refresh()

    def close(self):
        self.bar.close()


def bar(total, desc, unit):
    """A bar with ``update_to(n)`` and ``close()``."""
    try:
        from tqdm.auto import tqdm
    except ImportError:
        return _TextBar(total, desc, unit)
    return _TqdmBar(tqdm, total, desc, unit)


def callback(progress, total, desc, unit):
    """``(callback(done, total), close())`` for a ``progress`` argument: True (a bar),
    False/None (nothing) or a callable ``f(done, total)``."""
    if progress is None or progress is False:
        return None, lambda: None
    if callable(progress):
        return progress, lambda: None
    b = bar(total, desc, unit)
    return (lambda done, _total: b.update_to(done)), b.close
