"""A one-line progress indicator on stderr, for runs that take more than a few seconds."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["Progress"]


class Progress:
    """Callable progress line: ``ringsim: 42% (1.8 s, ~2.5 s left)``.

    Silent when the stream is not a terminal (unless ``force``) and during the first ``delay``
    seconds, so short runs print nothing.

    Parameters
    ----------
    label : str
        Prefix of the line.
    delay : float
        Seconds before the first update.
    stream : file, optional
        Default ``sys.stderr``.
    force : bool
        Print even when the stream is not a terminal.

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> p = Progress("run", delay=0.0, stream=buf, force=True)
    >>> p(0.5); p(1.0); p.close()
    >>> "100%" in buf.getvalue()
    True
    """

    def __init__(self, label: str = "ringsim", delay: float = 2.0, stream: TextIO | None = None,
                 force: bool = False) -> None:
        self.label = label
        self.delay = delay
        self.stream = sys.stderr if stream is None else stream
        isatty = getattr(self.stream, "isatty", lambda: False)
        self.enabled = force or bool(isatty())
        self.start = time.perf_counter()
        self.shown = False
        self._last = -1.0

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        elapsed = now - self.start
        if elapsed < self.delay or (now - self._last < 0.2 and fraction < 1.0):
            return
        self._last = now
        left = elapsed * (1.0 - fraction) / fraction if fraction > 0 else float("nan")
        self.stream.write(f"\r{self.label}: {100 * fraction:3.0f}% ({elapsed:.1f} s, ~{left:.1f} s left) ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        """End the line if anything was printed."""
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()
            self.shown = False
