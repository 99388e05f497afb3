"""A tiny text progress bar for long runs (no dependency), shown only on a terminal."""
from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """``label [#########-----------]  45%  12 s`` redrawn in place on ``stream``.

    Disabled (every call a no-op) unless ``enabled`` is true; by default it is enabled exactly
    when ``stream`` is a terminal, so logs and pipes stay clean. Redraws at most every
    ``min_interval`` seconds of wall time, and always at 100 %.
    """

    def __init__(self, label: str, stream: TextIO | None = None, *, enabled: bool | None = None, width: int = 30, min_interval: float = 0.1) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self.width = width
        self.min_interval = min_interval
        self._start = time.monotonic()
        self._last_draw = -float("inf")
        self._fraction = 0.0
        self._closed = False

    def update(self, fraction: float, note: str = "") -> None:
        """Show ``fraction`` (clipped to [0, 1]) done, with an optional short ``note``."""
        if not self.enabled or self._closed:
            return
        self._fraction = min(max(float(fraction), 0.0), 1.0)
        now = time.monotonic()
        if self._fraction < 1.0 and now - self._last_draw < self.min_interval:
            return
        self._last_draw = now
        filled = int(round(self.width * self._fraction))
        bar = "#" * filled + "-" * (self.width - filled)
        text = f"\r{self.label} [{bar}] {100.0 * self._fraction:5.1f}%  {now - self._start:5.0f} s"
        if note:
            text += f"  {note}"
        self.stream.write(text.ljust(100)[:120])
        self.stream.flush()

    def __call__(self, fraction: float) -> None:
        self.update(fraction)

    def close(self) -> None:
        """Finish the line (once)."""
        if self.enabled and not self._closed:
            self.stream.write("\n")
            self.stream.flush()
        self._closed = True

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
