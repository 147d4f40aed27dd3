"""Rows of "the thesis says / we get", shared by every chapter's reproduction."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass

from rich.console import Console
from rich.table import Table


@dataclass(frozen=True)
class Row:
    """One thesis number beside ours. ``ours`` is None only when the quantity does not exist under a reading
    (e.g. no locked state) — ``note`` then says why; never a copied thesis value."""

    experiment: str
    quantity: str
    thesis: float | str | None
    ours: float | str | None
    reading: str
    unit: str
    note: str = ""

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


# One step of a chapter's reproduction, named as a progress bar shows it: (name, the function returning its rows).
Step = tuple[str, Callable[[], list["Row"]]]


def _fmt(v: float | str | None) -> str:
    if v is None:
        return "—"
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def print_rows(title: str, rows: list[Row], console: Console | None = None) -> None:
    table = Table(title=f"{title}: thesis vs gridswarm")
    for col in ("experiment", "quantity", "reading", "thesis", "ours", "unit", "note"):
        table.add_column(col, justify="right" if col in ("thesis", "ours") else "left", overflow="fold")
    for r in rows:
        table.add_row(r.experiment, r.quantity, r.reading, _fmt(r.thesis), _fmt(r.ours), r.unit, r.note)
    (console or Console()).print(table)
