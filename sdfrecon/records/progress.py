"""Progress bars that suit where they are written.

On a terminal, tqdm's live bar. Where the stream is not one (``make run > log``, CI, a Ray
worker's captured output) tqdm would still write every refresh as a carriage return — some 70 kB
for the demo — so :class:`LineProgress` writes a whole line only when the count passes another
``every`` share of the total (and when the bar closes): about a dozen lines for a run. A bar
without a total writes a line at most every ``min_seconds``.
"""
from __future__ import annotations

import math
import sys
import time
from typing import IO, Any, Iterable

from tqdm import tqdm

#: the share of the total between two lines of a bar written to a log
LOG_EVERY = 0.1
#: the shortest time between two lines of a bar without a total, seconds
LOG_MIN_SECONDS = 30.0


def is_terminal(stream: Any) -> bool:
    """Whether ``stream`` is an interactive terminal (False for files, pipes and closed streams)."""
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class LineProgress(tqdm):
    """tqdm that writes one whole line (no carriage return) each time its count passes another
    ``every`` share of ``total``, or at most every ``min_seconds`` without a total, and a last
    line when it closes."""

    def __init__(self, *args: Any, every: float = LOG_EVERY, min_seconds: float = LOG_MIN_SECONDS,
                 **kwargs: Any) -> None:
        self._every = float(every)
        self._min_seconds = float(min_seconds)
        self._next_share = 0.0
        self._last_line = -math.inf
        self._closing = False
        super().__init__(*args, **kwargs)

    def display(self, msg: str | None = None, pos: int | None = None) -> bool:
        if msg == "":  # tqdm clearing its line: there is nothing to clear in a log
            return False
        if not self._closing:
            if self.total:
                share = self.n / self.total
                if share + 1e-12 < self._next_share:
                    return True
                self._next_share = (math.floor(share / self._every + 1e-9) + 1) * self._every
            else:
                now = time.monotonic()
                if now - self._last_line < self._min_seconds:
                    return True
                self._last_line = now
        line = (self.__str__() if msg is None else msg).strip("\r\n")
        # at close tqdm writes the newline itself
        self.fp.write(line if self._closing else line + "\n")
        self.fp.flush()
        return True

    def close(self) -> None:
        self._closing = True
        super().close()


def progress(iterable: Iterable | None = None, *, desc: str, total: int | None = None, disable: bool = False,
             unit: str = "it", initial: int = 0, file: IO[str] | None = None, **kwargs: Any) -> tqdm:
    """A progress bar over ``iterable`` (or updated by hand up to ``total``) on ``file`` (default
    stderr): tqdm's live bar where that is a terminal, else a :class:`LineProgress`."""
    stream = sys.stderr if file is None else file
    cls = tqdm if is_terminal(stream) else LineProgress
    return cls(iterable, desc=desc, total=total, disable=disable, unit=unit, initial=initial, file=stream,
               **kwargs)
