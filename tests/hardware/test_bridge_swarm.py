"""The Arduino bridge inside swarm runs: `gridswarm bridge arduino` with the coordinator and the recorder as
separate processes, spawned through `launcher.Swarm` so each test controls the bridge's serial side (a full
``gridswarm run`` with ``[[launch.bridges]]`` is tests/hardware/test_bridge_shards.py).

1. The real firmware in simavr, started by the bridge (``--simavr``): the MCAP holds the four board agents'
   ``tcl.state`` messages; their switching states agree with the simulated pins at the board's own clock; the
   coordinator's timeline changes α on the board (the reported offsets and phase differences go from 0 to i·π/2).
2. The serial input fuzzed and unplugged: a stand-in board in this process holds the master side of a
   pseudo-terminal (``os.openpty``) behind a symlink, as udev's ``/dev/ttyACM0`` would be; the bridge opens the
   symlink with pyserial. The stand-in answers like the firmware (reports at 20 Hz) and, once the run starts,
   writes random bytes and corrupt frames between them; then it is unplugged (the pty closed) and re-plugged (a
   new pty behind the same name). The run completes; the bridge counted exactly the frames it skipped, by reason
   (its agents' closing reports carry them); while unplugged the four agents' liveliness tokens went away and
   came back and no states were published; after the re-plug the bridge configured the board again.
"""

from __future__ import annotations

import json
import math
import os
import random
import select
import socket
import threading
import time
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
import zenoh

from gridswarm.bus import open_session
from gridswarm.config.scenario import Scenario
from gridswarm.coordinator.launch.launcher import Swarm, merge_recorder_report, resolve
from gridswarm.coordinator.record.reader import iter_messages
from gridswarm.hardware import protocol as p
from gridswarm.hardware.bridge import SIM_PER_BOARD_S
from gridswarm.hardware.build import HERE, build
from gridswarm.hardware.simavr import read_trace
from gridswarm.names import alive_keys, ready_keys, token_agent

pytestmark = pytest.mark.timeout(180)
IDS = [f"tcl/{i}" for i in range(1, 5)]
ALPHA_AT_S = 7200.0  # the timeline's α change, s of simulated time (2 h: 2 wall s at speed 3600)


def leds_scenario(*overrides: str) -> Scenario:
    return resolve(HERE / "leds.toml", None, [
        "run.duration=18000", "refs.mode=2", "refs.alpha=0.0", "timing.join_timeout_s=60",
        f'timeline=[{{t = {ALPHA_AT_S}, name = "alpha", set = {{alpha = {math.pi / 2!r}}}}}]', *overrides,
    ])


def run_with_bridge(scenario: Scenario, out: Path, *board: str, timeout_s: float = 150) -> dict:
    """Coordinator, recorder and the bridge (``board``: its --port or --simavr options), supervised like a
    launched run."""
    swarm = Swarm(scenario, out)
    scen = str(swarm.scenario_file)
    try:
        swarm.spawn("coordinator", "coordinator", "--scenario", scen, "--out", str(out))
        swarm.spawn("recorder", "record", "--scenario", scen, "--out", str(out))
        swarm.spawn("bridge", "bridge", "arduino", "--scenario", scen, *board)
        swarm.supervise(timeout_s)
    finally:
        swarm.stop()
    summary = merge_recorder_report(out, scenario.run.name)
    summary["bridge"] = json.loads((out / "logs" / "bridge.log").read_text().strip().splitlines()[-1])
    return summary


def states(mcap: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per agent, the ``tcl.state`` body fields (plus seq and t_sim) in seq order."""
    rows: defaultdict[str, list[dict]] = defaultdict(list)
    for msg in iter_messages(mcap, topics="*/state"):
        env = msg.envelope
        assert env is not None and env.type == "tcl.state" and msg.topic.endswith(f"/{env.src}/state")
        rows[env.src].append({"seq": env.seq, "t_sim": env.t_sim, "offset": math.nan, **env.body})
    return {a: {k: np.array([r[k] for r in sorted(rs, key=lambda r: r["seq"])]) for k in rs[0]}
            for a, rs in rows.items()}


def test_board_agents_in_a_swarm_run(tmp_path: Path) -> None:
    build()  # before the run's clock starts
    scenario = leds_scenario()
    out = tmp_path / "run"
    trace = tmp_path / "pins.txt"
    summary = run_with_bridge(scenario, out, "--simavr", "--trace", str(trace))
    assert summary["state"] == "done" and summary["recorder"]["missing"] == {}
    assert [a["id"] for a in summary["agents"]] == IDS and {a["state"] for a in summary["agents"]} == {"done"}
    board_stats = summary["bridge"]["board"]
    assert board_stats["skipped_frames"] <= 1  # at most the frame the port opened in the middle of
    assert set(board_stats["acks"]) == {"OK"} and board_stats["sets_sent"] >= 5  # every SET in range
    assert board_stats["acks"]["OK"] >= board_stats["sets_sent"] - 2  # but the last ones may be in flight

    got = states(out / "run.mcap")
    assert sorted(got) == IDS
    pins = read_trace(trace)
    for i, a in enumerate(IDS):  # the reported switching state is the pin's level at the board's clock
        level = pins[i].level_at(got[a]["uptime_ms"] / 1000.0)
        assert (level == got[a]["s"]).mean() > 0.97, a
        assert len(np.unique(got[a]["board_seq"])) > 10  # fresh reports, not one repeated

    base = got[IDS[0]]
    for i, a in enumerate(IDS[1:], start=1):
        mine = got[a]
        assert np.array_equal(mine["t_sim"], base["t_sim"])  # one body per LED per step, all from one report
        new = np.isclose(mine["offset"], i * math.pi / 2, atol=1e-6)
        first = int(np.argmax(new))
        assert new.any() and new[first:].all() and np.allclose(mine["offset"][:first], 0.0)  # changed once
        # not before the coordinator's command, and within a wall second (the ref, a SET, a report, a step)
        assert ALPHA_AT_S <= mine["t_sim"][first] <= ALPHA_AT_S + 3600, mine["t_sim"][first]
        # Where the consensus has settled (the literal phase 2π f_i t drifts by 2π Δf t), the reported phases
        # differ by exactly the offsets: 0 first, then i·π/2.
        drift = 2 * np.pi * np.abs(mine["f"] - base["f"]) * SIM_PER_BOARD_S * mine["t_board"]
        settled = drift < 0.01
        assert settled[:first].sum() > 3 and settled[first:].sum() > 3
        error = np.angle(np.exp(1j * (mine["phase"] - base["phase"] - mine["offset"])))
        assert np.abs(error[settled]).max() < 0.05


class StandInBoard:
    """The firmware's serial behaviour, written from Python onto a pty: reports out, commands in."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.commands: list[list[p.Command]] = []  # per connection
        self.lock = threading.Lock()  # one whole frame or garbage piece at a time
        self.sending = threading.Event()
        self.stop = threading.Event()
        self.seq = 0
        self.plug()
        threading.Thread(target=self._run, daemon=True).start()

    def plug(self) -> None:
        self.master, self.slave = os.openpty()
        tmp = self.link.with_suffix(".new")
        tmp.unlink(missing_ok=True)
        tmp.symlink_to(os.ttyname(self.slave))
        tmp.replace(self.link)  # atomically: the bridge finds the new board under the old name
        self.decoder = p.StreamDecoder(p.decode_command)
        self.commands.append([])

    def unplug(self) -> None:
        self.sending.clear()
        time.sleep(0.3)  # the bridge drains what was sent, so nothing is cut mid-frame
        with self.lock:
            os.close(self.master)
            os.close(self.slave)
            self.master = -1

    def write(self, data: bytes) -> None:
        with self.lock:
            view = memoryview(data)
            while view and self.master >= 0:
                view = view[os.write(self.master, view):]

    def report(self) -> bytes:
        self.seq += 1
        t = self.seq * 0.05
        leds = tuple(p.Led(f=0.68, phase=(2 * np.pi * 0.68 * t + i * np.pi / 2) % (2 * np.pi), T=20.0,
                           s=int(np.sin(2 * np.pi * 0.68 * t + i * np.pi / 2) > 0.22)) for i in range(4))
        return p.encode_report(p.Report(self.seq & 0xFFFF, int(t * 1000), t, p.Mode.DESYNCHRONIZED,
                                        p.Mode.DESYNCHRONIZED, 0, np.pi / 2, 1.0, 1.0, 0.0, 0.429, 0, 0, leds))

    def _run(self) -> None:
        next_report = time.monotonic()
        while not self.stop.is_set():
            master = self.master
            if master < 0:
                time.sleep(0.02)
                continue
            try:
                ready, _, _ = select.select([master], [], [], 0.01)
                if ready:  # the host's SETs and QUERYs; the first QUERY means the port is open and raw
                    self.commands[-1] += self.decoder.feed(os.read(master, 4096))
                    if any(isinstance(c, p.Query) for c in self.commands[-1]) and not self.sending.is_set():
                        self.sending.set()
            except OSError:  # closed under us by unplug(), or no slave yet
                time.sleep(0.02)
                continue
            if self.sending.is_set() and time.monotonic() >= next_report:
                next_report += 0.05
                self.write(self.report())


def wait_listening(endpoint: str, timeout_s: float = 60) -> None:
    host, _, port = endpoint.removeprefix("tcp/").rpartition(":")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            socket.create_connection((host, int(port)), timeout=0.5).close()
            return
        except OSError:
            assert time.monotonic() < deadline, f"nothing listens on {endpoint}"
            time.sleep(0.05)


def garbage(rng: random.Random, good: bytes) -> list[bytes]:
    """Pieces that each end in a delimiter, so every one is skipped on its own whatever surrounds it."""
    body = p.cobs_decode(good[:-1])
    pieces = []
    for _ in range(5):  # a bit flipped in the payload: the checksum catches it
        bad = bytearray(body)
        bad[rng.randrange(2, len(bad) - 2)] ^= 1 << rng.randrange(8)
        pieces.append(p.cobs_encode(bytes(bad)) + b"\x00")
    pieces += [good[: rng.randrange(1, len(good) - 2)] + b"\x00" for _ in range(3)]  # truncated frames
    pieces += [bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 60))) + b"\x00" for _ in range(4)]
    pieces.append(bytes(rng.randrange(1, 256) for _ in range(300)) + b"\x00")  # longer than any frame
    pieces.append(b"\x00" + bytes(rng.randrange(256) for _ in range(500)) + b"\x00")  # random bytes
    return pieces


def test_fuzzed_and_unplugged_board(tmp_path: Path) -> None:
    # 6 h: 6 wall s for the unplug and the re-plug; the coordinator carries on without agents that went un-live
    scenario = leds_scenario("run.duration=21600", "faults.on_agent_lost=continue")
    link = tmp_path / "ttyACM0"
    board = StandInBoard(link)
    rng = random.Random(11)
    pieces = garbage(rng, board.report())
    expected = p.StreamDecoder()
    for piece in pieces:
        assert expected.feed(piece) == []  # none of them is a frame
    assert expected.skipped["bad_crc"] >= 5 and expected.skipped["oversize"] >= 1

    tokens: list[tuple[str, str, str]] = []  # (which, agent, PUT | DELETE)
    seen = threading.Condition()

    def on_token(which: str, sample: zenoh.Sample) -> None:
        with seen:
            kind = "PUT" if sample.kind == zenoh.SampleKind.PUT else "DELETE"
            tokens.append((which, token_agent(str(sample.key_expr)), kind))
            seen.notify_all()

    def wait_tokens(which: str, kind: str, count: int, timeout_s: float = 60) -> None:
        with seen:
            assert seen.wait_for(lambda: all(tokens.count((which, a, kind)) >= count for a in IDS), timeout_s), tokens

    out = tmp_path / "run"
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(run_with_bridge(scenario, out, "--port", str(link))),
                              daemon=True)
    runner.start()
    wait_listening(scenario.bus.rendezvous)  # the coordinator's: an observer that connects early may never join
    with open_session(scenario.bus) as session:
        subs = [session.liveliness().declare_subscriber(keys(scenario.run.name), lambda s, w=w: on_token(w, s),
                                                        history=True)
                for w, keys in (("alive", alive_keys), ("ready", ready_keys))]
        try:
            wait_tokens("ready", "PUT", 1)  # the handshake is done: the run starts now
            for piece in pieces:
                board.write(piece)
                board.write(board.report())
            time.sleep(1.0)
            board.unplug()
            wait_tokens("alive", "DELETE", 1, 10)
            time.sleep(0.5)
            board.plug()
            wait_tokens("alive", "PUT", 2, 10)
            runner.join(150)
        finally:
            board.stop.set()
            for sub in subs:
                sub.undeclare()
    assert result, "the run did not finish"

    # The coordinator keeps an agent it saw leave as lost even when it comes back (no rejoin yet), so its summary
    # may say "lost"; the bridge's own closing reports are what the recorder and this test read.
    assert result["state"] == "done" and {a["state"] for a in result["agents"]} <= {"done", "lost"}
    for status in result["bridge"]["agents"]:
        assert status["state"] == "done" and status["dropped"] == dict(expected.skipped)  # counted exactly
    bridge = result["bridge"]["board"]
    assert (bridge["connects"], bridge["losses"]) == (2, 1)
    assert bridge["skipped_bytes"] == expected.skipped_bytes

    again = {c.param for c in board.commands[1] if isinstance(c, p.SetCommand)}
    assert {p.Param.SCALE, p.Param.MODE, p.Param.ALPHA, p.Param.DUTY} <= again  # re-plugged, re-configured
    assert board.decoder.skipped == Counter()  # the bridge sent only well-formed frames

    got = states(out / "run.mcap")
    steps = scenario.run.steps + 1
    for a in IDS:
        gaps = np.diff(got[a]["seq"])
        assert gaps.max() >= 10 and len(got[a]["seq"]) < steps  # ≥ 0.5 s without states while unplugged
        assert got[a]["seq"][-1] > got[a]["seq"][np.argmax(gaps)] + 20  # and states again after the re-plug
    assert json.loads(json.dumps(result["bridge"]))  # the bridge's own report is plain JSON
