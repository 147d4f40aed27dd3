"""The delaying TCP relay: bytes arrive intact and in order both ways, held for the configured delay (never
less), with seeded jitter; as a process it stops on SIGINT and writes its statistics."""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

from gridswarm.coordinator.net.relay import Hold, Relay, RelayLink

pytestmark = pytest.mark.timeout(60)


@contextmanager
def _upstream(handler) -> Iterator[int]:
    """A one-connection TCP server on loopback running ``handler(conn)`` in a thread; yields its port."""
    server = socket.create_server(("127.0.0.1", 0))

    def serve() -> None:
        conn, _ = server.accept()
        with conn:
            handler(conn)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield server.getsockname()[1]
    finally:
        thread.join(timeout=20)
        server.close()


def _echo(conn: socket.socket) -> None:
    while data := conn.recv(65536):
        conn.sendall(data)


def test_bytes_arrive_intact_and_in_order_both_ways_with_jitter_and_a_small_queue() -> None:
    """Jitter wider than the send interval would reorder packets on a network; the relay's FIFO release keeps
    the stream's order. A 64 KiB hold queue makes the 3 MB transfer wait on back-pressure."""
    jitter = Hold(0.002, "uniform", 0.02)
    with _upstream(_echo) as port:
        link = RelayLink("t", ("127.0.0.1", 0), ("127.0.0.1", port), jitter, jitter, seed=1, max_queued=65536)
        with Relay([link]) as relay:
            blob = os.urandom(3_000_000)
            client = socket.create_connection(("127.0.0.1", relay.ports[0]))
            sender = threading.Thread(target=lambda: (client.sendall(blob), client.shutdown(socket.SHUT_WR)))
            sender.start()
            got = bytearray()
            while data := client.recv(1 << 20):  # ends when the echo's close comes back through the relay
                got += data
            sender.join()
            client.close()
            time.sleep(0.1)
            stats = relay.stats()["t"]
    assert bytes(got) == blob
    assert stats["connections"] == 1 and stats["up"]["bytes"] == stats["down"]["bytes"] == len(blob)


def test_added_delay_is_the_configured_delay_never_less() -> None:
    """150 ms upstream, nothing back: one-way delay of small timestamped messages, measured by the receiver.
    The hold is a floor (a chunk is never released early); above it only scheduling lateness adds — a few ms,
    more when the machine is loaded, hence the 20 ms allowance on the median."""
    received: list[float] = []

    def record(conn: socket.socket) -> None:
        buf = b""
        while data := conn.recv(65536):
            buf += data
            while len(buf) >= 8:
                received.append(time.time() - struct.unpack("d", buf[:8])[0])
                buf = buf[8:]

    with _upstream(record) as port:
        link = RelayLink("d", ("127.0.0.1", 0), ("127.0.0.1", port), up=Hold(0.150))
        with Relay([link]) as relay:
            client = socket.create_connection(("127.0.0.1", relay.ports[0]))
            client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            for _ in range(100):
                client.sendall(struct.pack("d", time.time()))
                time.sleep(0.01)
            client.close()
            deadline = time.monotonic() + 10
            while len(received) < 100 and time.monotonic() < deadline:
                time.sleep(0.05)
            held = relay.stats()["d"]["up"]
    delays_ms = 1e3 * np.array(received)
    assert len(delays_ms) == 100
    assert delays_ms.min() >= 149.0, delays_ms.min()  # 1 ms: the two clocks read (time.time vs loop time)
    assert 150.0 <= np.median(delays_ms) <= 170.0, np.median(delays_ms)
    assert 150.0 <= held["hold_p50_ms"] <= 170.0, held


def test_jitter_is_seeded_and_bounded() -> None:
    def draws(seed: int, hold: Hold) -> np.ndarray:
        sample = hold.sampler(np.random.default_rng(seed))
        return np.array([sample() for _ in range(2000)])

    uniform = Hold(0.1, "uniform", 0.05)
    a, b = draws(3, uniform), draws(3, uniform)
    assert np.array_equal(a, b) and not np.array_equal(a, draws(4, uniform))
    assert a.min() >= 0.1 and a.max() < 0.15 and 0.12 < a.mean() < 0.13
    normal = draws(3, Hold(0.02, "normal", 0.01))
    assert normal.min() >= 0.0 and abs(normal.std() - 0.01) < 0.002  # clipped at zero total delay
    assert np.all(draws(3, Hold(0.05)) == 0.05)


def test_relay_process_serves_until_sigint_and_writes_statistics(tmp_path: Path) -> None:
    with _upstream(_echo) as port:
        spec = tmp_path / "spec.json"
        link = RelayLink("p", ("127.0.0.1", 0), ("127.0.0.1", port), Hold(0.02), Hold(0.02))
        spec.write_text(json.dumps({"links": [link.to_dict()]}))
        stats_path = tmp_path / "stats.json"
        proc = subprocess.Popen([sys.executable, "-m", "gridswarm.coordinator.net.relay", str(spec), str(stats_path)],
                                stdout=subprocess.PIPE, text=True)
        try:
            ready = proc.stdout.readline().split()
            assert ready[0] == "ready", ready
            with socket.create_connection(("127.0.0.1", int(ready[1]))) as client:
                t0 = time.monotonic()
                client.sendall(b"ping")
                assert client.recv(16) == b"ping"
                rtt = time.monotonic() - t0
        finally:
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=20) == 0
    assert rtt >= 0.04  # 20 ms each way
    stats = json.loads(stats_path.read_text())["p"]
    assert stats["connections"] == 1 and stats["up"]["bytes"] == 4 and stats["down"]["bytes"] == 4
