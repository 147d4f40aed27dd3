"""Replaying a recording into Rerun with the live viewer's conversion (batched), and what every replay shares:
the run a recording describes and the selection of messages (``start``/``end`` offsets in seconds from the first
recorded message, ``keys`` and ``exclude`` Zenoh key expressions). Back onto Zenoh: `zenoh_play`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import zenoh

from gridswarm.coordinator.record.bulk import (
    EVERYTHING,
    TopicBatch,
    Window,
    channel_topics,
    decode_all,
    iter_batches,
    time_bounds,
)
from gridswarm.coordinator.record.columns import state_columns
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, metadata
from gridswarm.coordinator.view.convert import Converter, agent_order, family_fields
from gridswarm.errors import UsageError
from gridswarm.names import family_of, split_key

if TYPE_CHECKING:
    from gridswarm.coordinator.view.rerun_sink import Target




@dataclass(frozen=True)
class Described:
    """What a recording says about its run: id, family, the family's agents (index order), time span in ns."""

    run_id: str
    family: str
    ids: list[str]
    first_ns: int
    last_ns: int


def describe(path: str | Path) -> Described:
    run = metadata(path).get("gridswarm.run", {})
    topics = channel_topics(path)
    parsed = [p for p in map(split_key, topics) if p is not None]
    run_id = run.get("run_id") or (parsed[0][0] if parsed else Path(path).stem)
    fam = run.get("family") or next((family_of(a) for _, a, _ in parsed if family_of(a) != "coord"), "")
    ids = sorted({a for _, a, _ in parsed if family_of(a) == fam}, key=agent_order)
    first, last = time_bounds(path)
    return Described(run_id, fam, ids, first, last)


def window(path: str | Path, start_s: float | None = None, end_s: float | None = None,
           keys: str | None = None, exclude: Sequence[str] = ()) -> Window:
    """Offsets (s from the first recorded message) → log-time bounds; a window that holds nothing, or a selection
    that matches no key, is refused."""
    for expr in [keys, *exclude]:
        if expr is not None:
            try:
                zenoh.KeyExpr(expr)
            except zenoh.ZError as exc:
                raise UsageError(f"{expr!r} is no Zenoh key expression: {str(exc).split(' at /')[0]}") from None
    win = Window(keys, exclude=tuple(exclude))
    if start_s is not None or end_s is not None:
        first, last = time_bounds(path)
        span = (last - first) / 1e9
        if start_s is not None and not 0 <= start_s < span:
            raise UsageError(f"--start {start_s:g}: expected an offset in [0, {span:.3g}) s, the span of {path}")
        if end_s is not None and end_s <= (start_s or 0.0):
            raise UsageError(f"--end {end_s:g}: expected an offset after --start ({start_s or 0.0:g} s)")
        win = Window(keys, None if start_s is None else first + round(start_s * 1e9),
                     None if end_s is None else first + round(end_s * 1e9), tuple(exclude))
    selected_keys(path, win)
    return win


def selected_keys(path: str | Path, win: Window) -> list[str]:
    """The keys a replay takes (rejected payloads' keys too); an error naming what the recording has if none."""
    topics = channel_topics(path, rejected=True)
    keys = sorted({t.removesuffix(REJECTED_SUFFIX) for t in topics if win.wants_topic(t)})
    if not keys:
        shown = sorted({t.removesuffix(REJECTED_SUFFIX) for t in topics})
        asked = " ".join([*([f"--keys {win.keys}"] if win.keys else []), *(f"--exclude {x}" for x in win.exclude)])
        raise UsageError(f"no key of the recording matches {asked or 'the selection'}; it has {len(shown)} "
                         f"keys, e.g. {', '.join(shown[:3])}")
    return keys


def replay_to_rerun(path: str | Path, target: Target, win: Window = EVERYTHING, group: int = 200_000,
                    recording_id: str | None = None,
                    then: Callable[[dict[str, Any]], None] | None = None,
                    on_messages: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Convert and log the whole recording (or its window); returns counts and the wall time it took.

    ``then`` runs with those counts while the sinks are still open (a web viewer serves until it returns);
    ``on_messages`` is told the messages converted so far after every batch (progress).
    """
    from gridswarm.coordinator.view.rerun_sink import Sink, ViewContext, blueprint

    t0 = time.perf_counter()
    run = describe(path)
    bp = blueprint(ViewContext(run.family, run.ids, family_fields(run.family)))
    conv = Converter()
    scalars = 0
    with Sink(target, recording_id or f"{run.run_id}-replay", bp) as sink:
        for batches in iter_batches(path, win, group):
            for b in batches:
                convert(conv, b)
            batch = conv.take()
            scalars += batch.n_scalars()
            sink.send(batch)
            if on_messages is not None:
                on_messages(conv.converted)
        batch = conv.take(final=True)
        scalars += batch.n_scalars()
        sink.send(batch)
        sink.flush()
        out = {"run_id": run.run_id, "messages": conv.converted, "scalars": scalars,
               "seconds": time.perf_counter() - t0, "save": str(target.save) if target.save else None,
               "web_url": sink.web_url}
        if then is not None:
            then(out)
    return out


def convert(conv: Converter, batch: TopicBatch) -> None:
    """One topic's batch into the converter: as columns when its messages are uniform state messages (fast,
    checked by `replay_decode`), else message by message."""
    cols = state_columns(batch, validate=False)  # the recorder validated every message it stored as msgpack
    if cols is not None:
        conv.add_columns(batch.topic, cols.t_sim, cols.fields, batch.log_ns)
    else:
        conv.add(batch.topic, decode_all(batch), batch.log_ns.tolist())
