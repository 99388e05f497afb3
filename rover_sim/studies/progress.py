"""The progress bar of long runs: tqdm, fed the fraction done, shown only on a terminal."""
from __future__ import annotations

import sys
from typing import TextIO

from tqdm import tqdm


class _Tqdm(tqdm):
    monitor_interval = 0  # no monitor thread (it only tunes miniters, fixed at 0 here), none to fork with


class ProgressBar:
    """``label [#########-----------]  45.0%  00:12<00:15, 3/7 runs`` redrawn in place on
    ``stream`` by tqdm (elapsed < remaining wall time).

    Disabled (every call a no-op, nothing written) unless ``enabled`` is true; by default it is
    enabled exactly when ``stream`` (default stderr) is a terminal, so logs and pipes stay
    clean. Fed fractions done, not tqdm's increments; redraws at most every ``min_interval``
    seconds of wall time, and always at 100 %.
    """

    def __init__(self, label: str, stream: TextIO | None = None, *, enabled: bool | None = None, width: int = 30, min_interval: float = 0.1) -> None:
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else bool(enabled)
        self._bar = _Tqdm(total=1.0, desc=label, file=self.stream, disable=not self.enabled, leave=True,
                          mininterval=min_interval, miniters=0, ascii="-#",
                          bar_format=f"{{desc}} [{{bar:{width}}}] {{percentage:5.1f}}%  {{elapsed}}<{{remaining}}{{postfix}}")
        self._closed = False

    def update(self, fraction: float, note: str = "") -> None:
        """Show ``fraction`` (clipped to [0, 1]) done, with an optional short ``note``."""
        if not self.enabled or self._closed:
            return
        fraction = min(max(float(fraction), 0.0), 1.0)
        self._bar.set_postfix_str(note, refresh=False)
        if fraction >= 1.0:
            self._bar.n = 1.0
            self._bar.refresh()
        else:
            self._bar.update(fraction - self._bar.n)  # tqdm counts increments; it rate-limits the redraw

    def __call__(self, fraction: float) -> None:
        self.update(fraction)

    def close(self) -> None:
        """Finish the line (once)."""
        if not self._closed:
            self._bar.close()
        self._closed = True

    def __enter__(self) -> ProgressBar:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()
