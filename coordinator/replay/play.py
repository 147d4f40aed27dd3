"""Replaying a recording: into Rerun with the live viewer's conversion (batched), or back onto Zenoh in time.

The Zenoh replay follows rosbag2 ``play``: ``rate`` scales time, ``loop`` repeats, ``start``/``end`` are offsets
in seconds from the first recorded message, ``keys`` keeps the keys a Zenoh key expression includes. Each
message leaves at its recorded log (receive) time, scaled, in file (= receive) order, on a publisher with
congestion control *block*, so a subscriber that keeps up gets every message in order. Rejected payloads are
replayed too, verbatim on their key, as the bus carried them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from gridswarm.config.scenario import BusConfig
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
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, iter_messages, metadata
from gridswarm.coordinator.view.convert import Converter, agent_order, family_fields
from gridswarm.errors import GridswarmError, UsageError
from gridswarm.names import family_of, split_key

if TYPE_CHECKING:
    from gridswarm.coordinator.view.rerun_sink import Target


PROGRESS_EVERY = 500  # messages between progress reports of a Zenoh replay: a bar need not hear of each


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
           keys: str | None = None) -> Window:
    """Offsets (s from the first recorded message) → log-time bounds; a window that holds nothing is refused."""
    if start_s is None and end_s is None:
        return Window(keys)
    first, last = time_bounds(path)
    span = (last - first) / 1e9
    if start_s is not None and not 0 <= start_s < span:
        raise UsageError(f"--start {start_s:g}: expected an offset in [0, {span:.3g}) s, the span of {path}")
    if end_s is not None and end_s <= (start_s or 0.0):
        raise UsageError(f"--end {end_s:g}: expected an offset after --start ({start_s or 0.0:g} s)")
    return Window(keys, None if start_s is None else first + round(start_s * 1e9),
                  None if end_s is None else first + round(end_s * 1e9))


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


def replay_to_zenoh(path: str | Path, bus: BusConfig, role: str = "rendezvous", win: Window = EVERYTHING,
                    rate: float = 1.0, loop: bool = False, wait_s: float = 5.0,
                    stop: Callable[[], bool] = lambda: False,
                    on_messages: Callable[[int], None] | None = None) -> dict[str, Any]:
    """Publish the recording on its own keys at ``rate`` × recorded speed; returns counts and timing;
    ``on_messages`` is told the messages sent so far, every ``PROGRESS_EVERY`` (progress).

    Waits up to ``wait_s`` for every key to have a subscriber before the first message (a Zenoh put reaches
    only subscribers already known, like a late rosbag2 subscriber).
    """
    import zenoh

    from gridswarm.bus import open_session

    if not rate > 0:
        raise GridswarmError(f"--rate must be positive, got {rate}")
    keys = sorted({t.removesuffix(REJECTED_SUFFIX) for t in channel_topics(path, rejected=True) if win.wants_topic(t)})
    first = win.start_ns if win.start_ns is not None else time_bounds(path)[0]
    sent, lateness, elapsed = 0, 0.0, 0.0
    with open_session(bus, role) as session:  # type: ignore[arg-type]
        pubs = {k: session.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK) for k in keys}
        try:
            deadline = time.monotonic() + wait_s
            while time.monotonic() < deadline and not all(p.matching_status.matching for p in pubs.values()):
                time.sleep(0.02)
            while True:
                t0 = time.monotonic()
                t_first = t_last = None
                for m in iter_messages(path):
                    if stop():
                        break
                    key = m.topic.removesuffix(REJECTED_SUFFIX)
                    if key not in pubs or not win.wants_time(m.log_time_ns):
                        continue
                    due = t0 + (m.log_time_ns - first) / 1e9 / rate
                    wait = due - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                    else:
                        lateness = max(lateness, -wait)
                    pubs[key].put(m.raw)
                    t_last = time.monotonic()
                    t_first = t_first or t_last
                    sent += 1
                    if on_messages is not None and sent % PROGRESS_EVERY == 0:
                        on_messages(sent)
                if t_first is not None and t_last is not None:
                    elapsed += t_last - t_first
                if not loop or stop():
                    break
        finally:
            for p in pubs.values():
                p.undeclare()
    return {"sent": sent, "keys": len(keys), "rate": rate, "elapsed_s": elapsed, "max_late_s": lateness}
