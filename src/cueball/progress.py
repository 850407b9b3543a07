"""Progress that shows in a terminal and in a batch job's log alike.

On a terminal (stderr a TTY) long work draws a tqdm bar. Piped to a file, tqdm draws nothing until
the end, so there :func:`progress_bar` prints a plain line instead every ``every`` seconds
(default 30, ``CUEBALL_PROGRESS_EVERY`` to change) and at the end: what, done / total, the rate,
the time left, and the latest postfix (e.g. the training loss).
"""

from __future__ import annotations

import os
import sys
import time
from typing import TYPE_CHECKING, Any, TextIO

if TYPE_CHECKING:
    from tqdm import tqdm

__all__ = ["LineProgress", "progress_bar"]


def progress_bar(total: int | float, desc: str, unit: str = "it", enabled: bool = True,
                 initial: int | float = 0, stream: TextIO | None = None,
                 every: float | None = None, **tqdm_kw: Any) -> tqdm | LineProgress:
    """A tqdm bar on a terminal, a :class:`LineProgress` elsewhere, or a silent one when not
    ``enabled``; all three take ``update``, ``set_postfix`` and ``close`` and are context
    managers (silent under ``cueball --quiet``)."""
    from cueball.logs import quiet

    stream = sys.stderr if stream is None else stream
    enabled = enabled and not quiet()  # cueball --quiet
    if enabled and not _isatty(stream):
        if every is None:
            every = float(os.environ.get("CUEBALL_PROGRESS_EVERY", "30"))
        return LineProgress(total, desc, unit, initial=initial, stream=stream, every=every)
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, initial=initial, disable=not enabled,
                file=stream, **tqdm_kw)


def _isatty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class LineProgress:
    """Plain progress lines for logs: ``desc: 120/4000 step (3 %), 7.1 step/s, 9 min 06 s
    left; loss=0.41`` every ``every`` seconds of work and once at the end."""

    def __init__(self, total: int | float, desc: str, unit: str = "it", initial: int | float = 0,
                 stream: TextIO | None = None, every: float = 30.0) -> None:
        self.total, self.desc, self.unit = total, desc, unit
        self.n = initial
        self.stream = sys.stderr if stream is None else stream
        self.every = float(every)
        self.postfix = ""
        self._start_n, self._t0 = initial, time.monotonic()
        self._last = self._t0
        self._closed = False

    def update(self, n: int | float = 1) -> None:
        self.n += n
        now = time.monotonic()
        if now - self._last >= self.every:
            self._last = now
            self._print(now)

    def set_postfix(self, **values: object) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._print(time.monotonic(), done=True)

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def line(self, now: float, done: bool = False) -> str:
        """The line printed at time ``now`` (monotonic seconds)."""
        elapsed = max(now - self._t0, 1e-9)
        rate = (self.n - self._start_n) / elapsed
        n = f"{self.n:.0f}" if float(self.n).is_integer() else f"{self.n:.1f}"
        parts = [f"{self.desc}: {n}/{self.total} {self.unit}"]
        if self.total:
            parts[0] += f" ({100 * self.n / self.total:.0f} %)"
        parts.append(f"{rate:.3g} {self.unit}/s")
        if done:
            parts.append(f"done in {_clock(elapsed)}")
        elif rate > 0 and self.total:
            parts.append(f"{_clock((self.total - self.n) / rate)} left")
        text = ", ".join(parts)
        return text + (f"; {self.postfix}" if self.postfix else "")

    def _print(self, now: float, done: bool = False) -> None:
        print(self.line(now, done), file=self.stream, flush=True)


def _clock(seconds: float) -> str:
    m, s = divmod(max(0, round(seconds)), 60)
    h, m = divmod(m, 60)
    return f"{h} h {m:02d} min" if h else (f"{m} min {s:02d} s" if m else f"{s} s")
