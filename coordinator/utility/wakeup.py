"""What the coordinator's driver sleeps on: any part may say that something it waits for has changed.

The driver takes a `mark`, reads the parts (each under its own lock), and — if it must wait on — waits for a
`notify` after that mark. A notify between the reading and the wait is not lost (the generation moved on), so
the driver never holds a lock while it reads the parts, and a part never holds its own while it notifies.
"""

from __future__ import annotations

import threading


class Wakeup:
    """A generation counter under a condition. `notify` from any thread; `mark` and `wait` from the driver's."""

    def __init__(self) -> None:
        self._cond = threading.Condition(threading.Lock())
        self._generation = 0

    def notify(self) -> None:
        with self._cond:
            self._generation += 1
            self._cond.notify_all()

    def mark(self) -> int:
        with self._cond:
            return self._generation

    def wait(self, mark: int, timeout_s: float) -> bool:
        """Until a `notify` after ``mark`` (True) or ``timeout_s`` (False)."""
        with self._cond:
            return self._cond.wait_for(lambda: self._generation != mark, timeout_s)
