"""Progress of API calls where the person is: a rich bar on a terminal, a tqdm widget in a notebook, or nothing.

``"auto"`` picks the terminal's bar when stderr is one (the command line's own, `gridswarm.coordinator.progress`,
which ``--quiet`` silences), else tqdm's notebook widget inside a Jupyter kernel, else none — so a script whose
output is piped to a file gets only its results.
"""

from __future__ import annotations

import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Literal, Protocol

from gridswarm.coordinator import progress as terminal

Display = Literal["auto", "terminal", "notebook", "none"]
DISPLAYS: tuple[Display, ...] = ("auto", "terminal", "notebook", "none")


class Bar(Protocol):
    def update(self, done: float | None = None, *, detail: str | None = None) -> None: ...


class _Silent:
    def update(self, done: float | None = None, *, detail: str | None = None) -> None:
        return None


class _Notebook:
    """tqdm.auto's bar (a widget in Jupyter), moved to an absolute position."""

    def __init__(self, bar: object) -> None:
        self._bar = bar

    def update(self, done: float | None = None, *, detail: str | None = None) -> None:
        if done is not None:
            self._bar.n = done  # type: ignore[attr-defined]
        if detail is not None:
            self._bar.set_postfix_str(detail, refresh=False)  # type: ignore[attr-defined]
        self._bar.refresh()  # type: ignore[attr-defined]


def in_notebook() -> bool:
    """Whether this code runs in a Jupyter kernel (IPython loaded with a kernel app)."""
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None  # type: ignore[attr-defined]
    return shell is not None and "IPKernelApp" in getattr(shell, "config", {})


def chosen(display: Display) -> Display:
    """What ``display`` means here: ``auto`` becomes terminal, notebook or none."""
    if display not in DISPLAYS:
        from gridswarm.errors import UsageError

        raise UsageError(f"progress_display={display!r}: expected one of {', '.join(DISPLAYS)}")
    if display != "auto":
        return display
    if terminal.shown():
        return "terminal"
    return "notebook" if in_notebook() else "none"


@contextmanager
def progress(description: str, total: float | None, display: Display = "auto") -> Iterator[Bar]:
    """A bar for ``total`` units of work, shown as ``display`` says and gone (terminal) or left full (notebook)
    when the work ends."""
    how = chosen(display)
    if how == "terminal":
        with terminal.progress(description, total) as tracker:
            yield tracker
    elif how == "notebook":
        from tqdm.auto import tqdm

        with tqdm(total=total, desc=description, leave=True) as bar:
            yield _Notebook(bar)
    else:
        yield _Silent()
