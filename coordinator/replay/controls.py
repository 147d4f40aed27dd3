"""Keyboard control of a replay from its terminal, as in ``ros2 bag play``: space pauses and resumes, → plays the
next message while paused, + / − (or ↑ / ↓) change the rate. Only when stdin is a terminal; Ctrl-C still stops.

A thread reads keys in cbreak mode (no echo, no line buffering, signals kept) and queues commands; the playback
loop takes them between messages. Leaving the context restores the terminal however the replay ends.
"""

from __future__ import annotations

import contextlib
import os
import queue
import select
import sys
import threading
from collections.abc import Iterator

KEYS = {b" ": "toggle", b"\x1b[C": "step", b"+": "faster", b"=": "faster", b"\x1b[A": "faster",
        b"-": "slower", b"\x1b[B": "slower"}
HELP = "space pause/resume · → step · +/− rate · Ctrl-C stop"


class Keyboard:
    def __init__(self) -> None:
        self.commands: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._stop = threading.Event()

    def take(self) -> list[str]:
        out = []
        with contextlib.suppress(queue.Empty):
            while True:
                out.append(self.commands.get_nowait())
        return out

    def close(self) -> None:
        self._stop.set()

    def read(self, fd: int) -> None:
        """Until closed or stdin ends: keys → commands."""
        pending = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([fd], [], [], 0.1)
            if not ready:
                pending = b""  # a lone ESC that no sequence followed
                continue
            chunk = os.read(fd, 16)
            if not chunk:
                return
            pending += chunk
            while pending:
                key = next((k for k in KEYS if pending.startswith(k)), None)
                if key is not None:
                    self.commands.put(KEYS[key])
                    pending = pending[len(key):]
                elif pending.startswith(b"\x1b") and len(pending) < 3:
                    break  # the rest of an arrow key is on its way
                else:
                    pending = pending[1:]  # a key that means nothing here


@contextlib.contextmanager
def keyboard() -> Iterator[Keyboard | None]:
    """Keys from the terminal, or None when stdin is not one (a pipe, a service, a test without a pty)."""
    if not sys.stdin.isatty():
        yield None
        return
    import termios
    import tty

    fd = sys.stdin.fileno()
    saved = termios.tcgetattr(fd)
    keys = Keyboard()
    reader = threading.Thread(target=keys.read, args=(fd,), daemon=True)
    tty.setcbreak(fd)
    reader.start()
    try:
        yield keys
    finally:
        keys.close()
        reader.join(1.0)
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)
