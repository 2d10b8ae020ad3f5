"""Progress output of long experiments: tqdm bars on a terminal, periodic plain lines
elsewhere, and messages and table rows either way.

On a terminal each run (ticks) and each fit (epochs) gets a tqdm bar that disappears when
it is done or when the next message prints, so only the messages and the table stay on
screen. When the output is not a terminal (a pipe, a log file under nohup), work that
lasts longer than `every_s` prints one plain line every `every_s` seconds and, for a run,
one when it is done (a fit's end is the message printed after it: its length is not known
in advance), so a five-minute babble leaves a readable trace without control characters.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TextIO

#: Seconds between plain progress lines when the output is not a terminal.
PLAIN_EVERY_S = 10.0


@dataclass
class _Plain:
    """Work in progress shown as plain lines: what, since when, last line printed when."""

    label: str
    started: float
    last: float
    printed: bool = False


class Reporter:
    """Writes to `out` (stderr by default); `quiet` silences everything."""

    def __init__(self, out: TextIO | None = None, *, quiet: bool = False,
                 every_s: float = PLAIN_EVERY_S) -> None:
        self.out = out or sys.stderr
        self.quiet = quiet
        self.every_s = every_s
        self.terminal = self.out.isatty()
        self._bar: Any = None  # the open tqdm bar, if any
        self._bar_label = ""
        self._plain: _Plain | None = None
        self._tables: set[str] = set()

    # -- work of known length: a run's ticks --------------------------------------------

    def bar(self, label: str, done: int, total: int) -> None:
        """Show `done` of `total` ticks of the work `label`."""
        if self.quiet:
            return
        if self.terminal:
            bar = self._open(label, total=total, unit="tick")
            bar.update(done - bar.n)
            if done >= total:
                self._close()
        else:
            pct = 100.0 * done / total if total else 100.0
            self._periodic(label, f"{done:,} of {total:,} ticks ({pct:.0f} %)", done >= total)

    # -- work of unknown length: training epochs ---------------------------------------

    def training(self, label: str) -> Callable[[int, float], None]:
        """An `on_epoch(epoch, val_mse)` callback for InverseMap.fit/refine showing the epochs."""
        def on_epoch(epoch: int, val_mse: float) -> None:
            if self.quiet:
                return
            text = f"epoch {epoch}, validation MSE {val_mse:.5f}"
            if self.terminal:
                bar = self._open(label, total=None, unit="epoch")
                bar.update(epoch - bar.n)
                bar.set_postfix_str(f"validation MSE {val_mse:.5f}", refresh=False)
            else:
                self._periodic(label, text, finished=False)
        return on_epoch

    # -- lines that stay ---------------------------------------------------------------

    def line(self, text: str) -> None:
        """Print one message (any bar in progress is cleared first)."""
        if not self.quiet:
            self.notice(text)

    def notice(self, text: str) -> None:
        """Print one message even when quiet (what the host did to the rig, such as an
        abort on Ctrl-C), on a line of its own: any bar in progress is cleared first."""
        self._close()
        self._plain = None
        self._write_plain(text)

    def table_row(self, name: str, header: Sequence[str], row: str) -> None:
        """Print `row` of the table `name`, preceded the first time by its `header` lines."""
        if name not in self._tables:
            self._tables.add(name)
            for text in header:
                self.line(text)
        self.line(row)

    # -- internals ---------------------------------------------------------------------

    def _open(self, label: str, *, total: int | None, unit: str) -> Any:
        if self._bar is not None and (self._bar_label != label or self._bar.total != total):
            self._close()
        if self._bar is None:
            from tqdm import tqdm

            self._bar = tqdm(total=total, desc=label, unit=unit, leave=False, file=self.out,
                             dynamic_ncols=True, mininterval=0.1)
            self._bar_label = label
        return self._bar

    def _close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def _periodic(self, label: str, text: str, finished: bool) -> None:
        now = time.monotonic()
        if self._plain is None or self._plain.label != label:
            self._plain = _Plain(label, now, now)
        plain = self._plain
        if finished:
            if plain.printed:
                self._write_plain(f"{label}: done, {text}, {now - plain.started:.0f} s")
            self._plain = None
        elif now - plain.last >= self.every_s:
            plain.last, plain.printed = now, True
            self._write_plain(f"{label}: {text}, {now - plain.started:.0f} s")

    def _write_plain(self, text: str) -> None:
        self.out.write(text + "\n")
        self.out.flush()
