"""Terminal output of long experiments: progress bars and one line per attempt.

Bars redraw in place on a terminal and print nothing elsewhere (CI logs stay
readable); attempt lines and messages always print.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO


class Reporter:
    """Writes to `out` (stderr by default); `quiet` silences bars and messages."""

    def __init__(self, out: TextIO | None = None, *, quiet: bool = False) -> None:
        self.out = out or sys.stderr
        self.quiet = quiet
        self._bar_open = False
        self._last_draw = 0.0

    def bar(self, label: str, done: int, total: int) -> None:
        """Draw a progress bar (at most ~20 redraws a second)."""
        if self.quiet or not self.out.isatty():
            return
        now = time.monotonic()
        if done < total and now - self._last_draw < 0.05:
            return
        self._last_draw = now
        width = 30
        filled = int(width * done / total) if total else width
        pct = 100.0 * done / total if total else 100.0
        self.out.write(f"\r{label:<14} [{'#' * filled}{'.' * (width - filled)}] {pct:5.1f}%")
        self._bar_open = done < total
        if not self._bar_open:
            self.out.write("\n")
        self.out.flush()

    def status(self, label: str, text: str) -> None:
        """Redraw one status line (for work of unknown length, e.g. training epochs)."""
        if self.quiet or not self.out.isatty():
            return
        now = time.monotonic()
        if now - self._last_draw < 0.05:
            return
        self._last_draw = now
        self.out.write(f"\r{label:<14} {text}\033[K")
        self.out.flush()
        self._bar_open = True

    def training(self, label: str) -> Callable[[int, float], None]:
        """An `on_epoch` callback for InverseMap.fit/refine that shows the epochs."""
        return lambda epoch, val_mse: self.status(label, f"epoch {epoch}, validation MSE "
                                                         f"{val_mse:.5f}")

    def line(self, text: str) -> None:
        if self.quiet:
            return
        if self._bar_open:
            self.out.write("\n")
            self._bar_open = False
        self.out.write(text + "\n")
        self.out.flush()
