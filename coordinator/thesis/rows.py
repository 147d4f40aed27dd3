"""Rows of "the thesis says / we get", shared by every chapter's reproduction.

Every row says what it is (``kind``) and what produced it (``runner``), in the printed table and in the JSON:

- ``kind``: ``reproduction`` — a thesis number beside ours, computed from a run; ``check`` — a value that could
  only disagree through a bug (a rate against the rate the run was given, lockstep against the engine, two
  models equal by construction); ``extra`` — a number of ours the thesis does not give.
- ``runner``: ``engine`` (all agents in one process), ``lockstep`` / ``realtime`` (agent processes over Zenoh,
  through the launcher, metrics from the recording), ``numpy-direct`` (the agents' model functions called
  without a runner: sweeps and mean-field populations), ``closed-form`` (no simulation), ``andes`` (ANDES
  beside ours), ``simavr`` (the Arduino firmware in simavr) or ``cited`` (another paper's number; nothing ran).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Literal, NamedTuple, get_args

from rich.console import Console
from rich.table import Table

Kind = Literal["reproduction", "check", "extra"]
Runner = Literal["engine", "lockstep", "realtime", "numpy-direct", "closed-form", "andes", "simavr", "cited"]
KINDS, RUNNERS = get_args(Kind), get_args(Runner)


@dataclass(frozen=True)
class Row:
    """One thesis number beside ours. ``ours`` is None only when the quantity does not exist under a reading
    (e.g. no locked state) — ``note`` then says why; never a copied thesis value. ``kind`` left out is
    ``reproduction`` when the thesis gives a value, else ``extra``; ``runner`` left out is filled in by the step
    that produced the row (`Step.runner`)."""

    experiment: str
    quantity: str
    thesis: float | str | None
    ours: float | str | None
    reading: str
    unit: str
    note: str = ""
    kind: Kind | None = None
    runner: Runner | None = None

    def __post_init__(self) -> None:
        if self.kind is None:
            object.__setattr__(self, "kind", "extra" if self.thesis is None else "reproduction")
        if self.kind not in KINDS:
            raise ValueError(f"row {self.quantity!r}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if self.runner is not None and self.runner not in RUNNERS:
            raise ValueError(f"row {self.quantity!r}: runner {self.runner!r} is not one of {', '.join(RUNNERS)}")

    def as_dict(self) -> dict[str, object]:
        if self.runner is None:
            raise ValueError(f"row {self.experiment} / {self.quantity} says no runner")
        return asdict(self)


def check(experiment: str, quantity: str, ours: float | str | None, reading: str, unit: str, note: str,
          runner: Runner | None = None, expected: float | str | None = None) -> Row:
    """A row that can only fail through a bug; ``expected`` (what it must equal) goes in the note, never in the
    thesis column, since it is no thesis number."""
    said = "" if expected is None else f"must be {expected}; "
    return Row(experiment, quantity, None, ours, reading, unit, said + note, kind="check", runner=runner)


def beside_engine(experiment: str, mode: Runner, over: str, diff: float, unit: str, note: str) -> Row:
    """max |``mode`` − engine| over ``over`` for an experiment's runs: in lockstep a ``check`` (it must be 0: the
    same pure model, the same inputs); in real time an ``extra`` (what the real network did to the states)."""
    quantity = f"max |{mode} − engine| over {over}"
    if mode == "lockstep":
        return check(experiment, quantity, diff, "all", unit, note, runner=mode, expected=0)
    return Row(experiment, quantity, None, diff, "all", unit, f"real delay and loss; {note}", kind="extra",
               runner=mode)


class Step(NamedTuple):
    """One step of a chapter's reproduction, named as a progress bar shows it; ``runner`` is what produced the
    rows that do not name their own."""

    name: str
    run: Callable[[], list[Row]]
    runner: Runner = "engine"

    def rows(self) -> list[Row]:
        return with_runner(self.run(), self.runner)


def with_runner(rows: list[Row], runner: Runner) -> list[Row]:
    """``rows`` with ``runner`` where they name none."""
    return [r if r.runner is not None else dataclasses.replace(r, runner=runner) for r in rows]


def _fmt(v: float | str | None) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_rows(title: str, rows: list[Row], console: Console | None = None) -> None:
    table = Table(title=f"{title}: thesis vs gridswarm")
    for col in ("experiment", "quantity", "kind", "runner", "reading", "thesis", "ours", "unit", "note"):
        table.add_column(col, justify="right" if col in ("thesis", "ours") else "left", overflow="fold")
    for r in rows:
        table.add_row(r.experiment, r.quantity, r.kind, r.runner, r.reading, _fmt(r.thesis), _fmt(r.ours), r.unit,
                      r.note)
    (console or Console()).print(table)
