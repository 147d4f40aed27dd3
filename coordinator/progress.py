"""Progress of long work on stderr — one helper (rich) for run, demo, reproduce, replay and sweep.

A bar shows only where a person watches: never with ``gridswarm --quiet``, nor when stderr is not a terminal (a
pipe, a log file, a test), so what a program reads stays the result alone. Callers report what they know — done
of total, and a short line of detail (simulated time, the current experiment) — and nothing else changes.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any


@dataclass
class _Settings:
    quiet: bool = False  # set once by the root command's --quiet, before any command runs


SETTINGS = _Settings()


def shown() -> bool:
    """Whether bars are drawn: not quiet, and stderr a terminal."""
    return not SETTINGS.quiet and sys.stderr.isatty()


class Tracker:
    """What a caller moves; every method is a no-op when no bar is shown. Called from the caller's own thread."""

    def __init__(self, bar: Any = None, task: Any = None) -> None:
        self._bar, self._task = bar, task

    def update(self, done: float | None = None, *, total: float | None = None, detail: str | None = None,
               description: str | None = None) -> None:
        if self._bar is None:
            return
        fields: dict[str, Any] = {}
        if detail is not None:
            fields["detail"] = detail
        self._bar.update(self._task, completed=done, total=total, description=description, **fields)

    def advance(self, by: float = 1.0, detail: str | None = None) -> None:
        if self._bar is not None:
            self._bar.update(self._task, advance=by, **({} if detail is None else {"detail": detail}))


@contextmanager
def progress(description: str, total: float | None) -> Iterator[Tracker]:
    """A bar for ``total`` units of work (None: not known yet), gone when the work ends."""
    if not shown():
        yield Tracker()
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn("{task.fields[detail]}"))
    with Progress(*columns, console=Console(stderr=True), transient=True) as bar:
        yield Tracker(bar, bar.add_task(description, total=total, detail=""))
