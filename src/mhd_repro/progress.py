"""A tiny progress reporter for long stages: one line on stderr every few seconds.

Lines go to stderr so that a rule's ``> {log} 2>&1`` keeps them while JSON on stdout
stays clean. No dependencies and no terminal tricks: logs are files.
"""

from __future__ import annotations

import sys
import time
from typing import Callable, Iterable, Iterator, TextIO, TypeVar

T = TypeVar("T")


class Progress:
    """Iterate over ``iterable``, reporting ``label: i/total (p%) t s status``.

    A line is written after the first item, whenever ``every`` seconds have passed, and
    after the last item. Set ``status`` (free text, e.g. ``"step 3, exit Mach 1.52"``)
    inside the loop; the next line shows it.
    """

    def __init__(self, iterable: Iterable[T], total: int | None = None, label: str = "",
                 every: float = 5.0, stream: TextIO | None = None,
                 clock: Callable[[], float] = time.monotonic):
        self.iterable, self.label, self.every = iterable, label, every
        self.total = total if total is not None else getattr(iterable, "__len__", lambda: None)()
        self.stream, self.clock = stream, clock
        self.status = ""
        self._start: float | None = None
        self._last = 0.0

    def __iter__(self) -> Iterator[T]:
        self._start = self._last = self.clock()
        for done, item in enumerate(self.iterable, 1):
            yield item
            self.update(done)

    def update(self, done: int, status: str | None = None) -> None:
        """Count ``done`` items (and set the status); report if a line is due.

        For loops that are not one iterable, e.g. the on-line phase's nested periods."""
        now = self.clock()
        if self._start is None:
            self._start = self._last = now
        if status is not None:
            self.status = status
        if done == 1 or done == self.total or now - self._last >= self.every:
            self.report(done, now - self._start)
            self._last = now

    def report(self, done: int, elapsed: float) -> None:
        """Write one progress line now."""
        count = (f"{done}/{self.total} ({100 * done / self.total:.0f}%)" if self.total
                 else str(done))
        status = f" {self.status}" if self.status else ""
        stream = self.stream if self.stream is not None else sys.stderr
        print(f"{self.label}: {count} {elapsed:.1f} s{status}", file=stream, flush=True)


def log(message: str) -> None:
    """One line on stderr, now (the workflow's log; stdout stays free for results)."""
    print(message, file=sys.stderr, flush=True)


def progress(iterable: Iterable[T], total: int | None = None, label: str = "",
             every: float = 5.0) -> Progress:
    """Wrap ``iterable`` in a :class:`Progress`; set ``.status`` on it while looping."""
    return Progress(iterable, total, label, every)
