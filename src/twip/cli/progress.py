"""A progress bar of simulated time for ``twip run`` and ``twip compare-plants``."""

from __future__ import annotations

import sys
from typing import Any, TextIO


class ProgressBar:
    """A progress bar of simulated time on a terminal (tqdm), redrawn at most every percent.

    It draws nothing when the stream is not a terminal (a log file, a pipe).

    Args:
        label: Text before the bar.
        stream: Where to draw (stderr by default).
        width: Number of characters of the bar.
    """

    def __init__(self, label: str, stream: TextIO | None = None, width: int = 30) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self._last = -1
        self.enabled = bool(getattr(self.stream, "isatty", lambda: False)())
        self._bar: Any = None

    def __call__(self, elapsed: float, total: float) -> None:
        """Redraw for ``elapsed`` of ``total`` simulated seconds."""
        if not self.enabled:
            return
        fraction = min(1.0, max(0.0, elapsed / total)) if total > 0 else 1.0
        percent = int(100 * fraction)
        if percent == self._last:
            return
        self._last = percent
        if self._bar is None:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=round(total, 6), desc=self.label, unit="s", file=self.stream,
                             ncols=len(self.label) + self.width + 40,
                             bar_format="{desc} |{bar}| {percentage:3.0f}%  "
                                        "t = {n:.1f}/{total:.1f} s  [{elapsed}<{remaining}]")
        self._bar.n = round(min(elapsed, total), 6)
        self._bar.refresh()

    def close(self) -> None:
        """End the bar's line."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
