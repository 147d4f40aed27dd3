"""A delaying TCP relay: the delay and jitter of a real-impairment run where the kernel has no ``netem``.

Each `RelayLink` listens on one address; every connection it accepts gets its own upstream connection, and
bytes are forwarded both ways. Each chunk read is held until its release time

    release_k = max(release_{k−1}, arrival_k + delay + jitter_k)

(jitter from a seeded generator, the distributions of `gridswarm.impair`), so order within a direction is kept
and a chunk never overtakes its predecessor — what a FIFO delay line does. The sockets are real TCP, so loss
below (nftables on the veth) turns into retransmission delay, and a full hold queue (``max_queued`` bytes)
stops reading, which backs pressure up to the sender as a real queue would.

Run it as a thread (`Relay` as a context manager) or as a process
(``python -m gridswarm.coordinator.net.relay SPEC.json``,
stopped by SIGINT/SIGTERM; it prints ``ready`` once listening and writes its statistics on exit).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from gridswarm.config.scenario import LinkRule
from gridswarm.impair import jitter  # one definition of the jitter distributions for emulated and real links
from gridswarm.lifeline import follow_launcher, outlived, record_stops, until_stopped
from gridswarm.runtime.links import LinkStats

CHUNK = 65536
Jitter = Literal["none", "uniform", "exponential", "normal"]


@dataclass(frozen=True)
class Hold:
    """What one direction of a link adds: ``delay_s`` (s) plus jitter of kind ``jitter`` and scale ``jitter_s``
    (s; uniform: width, exponential: mean, normal: σ — as in `gridswarm.config.scenario.LinkRule`)."""

    delay_s: float = 0.0
    jitter: Jitter = "none"
    jitter_s: float = 0.0

    def sampler(self, rng: np.random.Generator):
        rule = LinkRule(delay_s=self.delay_s, jitter=self.jitter, jitter_s=self.jitter_s)
        return lambda: self.delay_s + float(jitter(rule, lambda _draw: rng.random()))


@dataclass(frozen=True)
class RelayLink:
    """``listen`` (host, port; port 0 picks one) → ``upstream``; ``up`` holds bytes going upstream, ``down``
    bytes coming back; ``seed`` seeds the jitter (each connection and direction its own stream)."""

    name: str
    listen: tuple[str, int]
    upstream: tuple[str, int]
    up: Hold = Hold()
    down: Hold = Hold()
    seed: int = 0
    max_queued: int = 4 * 1024 * 1024

    @staticmethod
    def from_dict(d: dict[str, Any]) -> RelayLink:
        return RelayLink(d["name"], tuple(d["listen"]), tuple(d["upstream"]), Hold(**d.get("up", {})),
                         Hold(**d.get("down", {})), d.get("seed", 0), d.get("max_queued", 4 * 1024 * 1024))

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class DirectionStats:
    """Measured on one direction of a link: chunks and bytes forwarded, and the hold actually applied
    (write time − arrival, ms) — configured delay plus jitter plus this process's scheduling lateness."""

    chunks: int = 0
    bytes: int = 0
    holds: LinkStats = field(default_factory=LinkStats)

    def report(self) -> dict[str, float]:
        p50, p99, worst = self.holds.percentiles()
        return {"chunks": self.chunks, "bytes": self.bytes, "hold_p50_ms": p50, "hold_p99_ms": p99,
                "hold_max_ms": worst}


class _LinkState:
    def __init__(self, link: RelayLink) -> None:
        self.link = link
        self.connections = 0
        self.up, self.down = DirectionStats(), DirectionStats()


async def _read(reader: asyncio.StreamReader) -> bytes:
    try:
        return await reader.read(CHUNK)
    except OSError:
        return b""  # a reset peer ends this direction like an EOF


async def _pump(reader: asyncio.StreamReader, writer: asyncio.StreamWriter, sample, stats: DirectionStats,
                max_queued: int) -> None:
    """Forward one direction: a reading task stamps and schedules chunks, this task releases them in order."""
    loop = asyncio.get_running_loop()
    queue: asyncio.Queue[tuple[float, float, bytes] | None] = asyncio.Queue()
    room = asyncio.Event()
    room.set()
    queued = 0

    async def read() -> None:
        nonlocal queued
        last = 0.0
        try:
            while data := await _read(reader):
                arrival = loop.time()
                last = max(last, arrival + sample())
                queued += len(data)
                queue.put_nowait((last, arrival, data))
                if queued >= max_queued:
                    room.clear()
                    await room.wait()
        finally:
            queue.put_nowait(None)

    reading = asyncio.create_task(read())
    try:
        while (item := await queue.get()) is not None:
            release, arrival, data = item
            if (wait := release - loop.time()) > 0:
                await asyncio.sleep(wait)
            writer.write(data)
            await writer.drain()
            queued -= len(data)
            room.set()
            stats.chunks += 1
            stats.bytes += len(data)
            stats.holds.observe(stats.chunks, 1e3 * (loop.time() - arrival))
        if writer.can_write_eof():
            writer.write_eof()  # half-close travels on, after the last held byte
    except OSError:
        pass  # the destination is gone: this direction ends; the other still delivers what it holds
    finally:
        reading.cancel()


def _nodelay(writer: asyncio.StreamWriter) -> None:
    sock = writer.get_extra_info("socket")
    if sock is not None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # the relay's hold is the only delay


class Relay:
    """Serves `RelayLink`s from an asyncio loop on a background thread. ``with Relay(links) as r:`` listens on
    entry (``r.ports`` then holds the bound ports), stops and closes every connection on exit."""

    def __init__(self, links: Sequence[RelayLink]) -> None:
        self.states = [_LinkState(link) for link in links]
        self.ports: list[int] = []
        self._loop = asyncio.new_event_loop()
        self._thread = threading.Thread(target=self._loop.run_forever, name="relay", daemon=True)
        self._servers: list[asyncio.Server] = []
        self._tasks: set[asyncio.Task[None]] = set()

    def __enter__(self) -> Relay:
        self._thread.start()
        self._servers = asyncio.run_coroutine_threadsafe(self._listen(), self._loop).result(timeout=10)
        self.ports = [s.sockets[0].getsockname()[1] for s in self._servers]
        return self

    def __exit__(self, *exc: object) -> None:
        with contextlib.suppress(TimeoutError):
            asyncio.run_coroutine_threadsafe(self._close(), self._loop).result(timeout=10)
        self._loop.call_soon_threadsafe(self._loop.stop)
        self._thread.join(timeout=10)
        self._loop.close()

    async def _listen(self) -> list[asyncio.Server]:
        servers = []
        for st in self.states:
            host, port = st.link.listen
            servers.append(await asyncio.start_server(lambda r, w, st=st: self._serve(st, r, w), host, port))
        return servers

    async def _close(self) -> None:
        for s in self._servers:
            s.close()
        for t in list(self._tasks):
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)

    async def _serve(self, st: _LinkState, down_r: asyncio.StreamReader, down_w: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._tasks.add(task)
        st.connections += 1
        link, n = st.link, st.connections
        up_w = None
        try:
            up_r, up_w = await asyncio.open_connection(*link.upstream)
            _nodelay(down_w)
            _nodelay(up_w)
            rng_up, rng_down = (np.random.default_rng([link.seed, n, d]) for d in (0, 1))
            # Each direction ends on its own: bytes in flight towards a live peer arrive even after the other
            # peer has gone (as over one long TCP path, where its FIN travels behind its last data).
            await asyncio.gather(
                _pump(down_r, up_w, link.up.sampler(rng_up), st.up, link.max_queued),
                _pump(up_r, down_w, link.down.sampler(rng_down), st.down, link.max_queued),
            )
        except OSError:
            pass  # upstream refused: the accepted side is closed below
        finally:
            for w in (down_w, up_w):
                if w is not None:
                    w.close()
            self._tasks.discard(task)

    def stats(self) -> dict[str, Any]:
        """Per link: connections accepted and each direction's measured statistics."""
        return {st.link.name: {"connections": st.connections, "up": st.up.report(), "down": st.down.report()}
                for st in self.states}


def main(argv: Sequence[str]) -> None:
    """``python -m gridswarm.coordinator.net.relay SPEC.json [STATS.json]``: SPEC holds
    ``{"links": [RelayLink, …]}``."""
    launcher = follow_launcher()  # it stops with the launcher that started it
    # the launcher's mount and network namespaces, held from now on: should it die by SIGKILL, `net clean` runs
    # from there (the relay's own namespace is one of those to delete)
    home = {ns: os.open(f"/proc/{launcher}/ns/{ns}", os.O_RDONLY) for ns in ("mnt", "net")} if launcher else {}
    spec = json.loads(Path(argv[0]).read_text())
    # SIGINT is the launcher's stop (it takes the network down itself); SIGTERM the kernel's, as the launcher dies
    signals = record_stops()
    with Relay([RelayLink.from_dict(d) for d in spec["links"]]) as relay:
        print("ready", *relay.ports, flush=True)
        until_stopped(signals)
        stats = relay.stats()
    if len(argv) > 1:
        Path(argv[1]).write_text(json.dumps(stats, indent=2))
    # SIGKILLed, the launcher cannot take the network down: `net clean`'s work does, from the launcher's side —
    # run without the command line's imports, which under load cost seconds of the little time a swarm has to go
    if outlived(launcher, grace_s=3.0 if signal.SIGTERM in signals else 0.0):
        with (Path(argv[0]).parent / "clean.log").open("wb") as log:
            subprocess.Popen(["nsenter", f"--mount=/proc/self/fd/{home['mnt']}", f"--net=/proc/self/fd/{home['net']}",
                              sys.executable, "-m", "gridswarm.coordinator.net.netns"],
                             pass_fds=tuple(home.values()), start_new_session=True, stdin=subprocess.DEVNULL,
                             stdout=log, stderr=subprocess.STDOUT)


if __name__ == "__main__":
    main(sys.argv[1:])
