"""`gridswarm replay --zenoh` as `ros2 bag play` users use it, heard by a plain zenoh-python subscriber (no gridswarm
code): pacing by simulated or receive time over --rate, --start-paused and the terminal keys (space, →, +), --clock,
--exclude, and a clear error when nothing matches.

The recording's simulated time runs at twice its receive time (10 ms of t_sim per step, steps received 20 ms
apart), so the two paces differ by a factor of two. Tolerances, as in test_replay_zenoh: the span within
0.15 s + 10 % of the expected time (each message leaves at its own scheduled instant, so lateness does not add
up; what is left is wake-up lateness on a loaded machine), the median gap between steps within 25 % + 2 ms.
"""

from __future__ import annotations

import json
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import gridswarm

from gridswarm.agents.kuramoto import STATE
from gridswarm.bus import free_tcp_endpoint
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)

T0 = 1_700_000_000_000_000_000
STEP_NS, STEP_SIM = 20_000_000, 0.01  # receive time and simulated time between steps
STEPS, AGENTS = 101, 4
RUN = "play-test"

SUBSCRIBER = r"""
import json, sys, time, msgpack, zenoh
endpoint, out = sys.argv[1], sys.argv[2]
conf = zenoh.Config()
conf.insert_json5("mode", '"peer"')
conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
conf.insert_json5("scouting/multicast/enabled", "false")
with zenoh.open(conf) as session, open(out, "w", buffering=1) as f:
    def heard(s):
        m = msgpack.unpackb(s.payload.to_bytes())
        f.write(json.dumps([str(s.key_expr), m["type"], m["t_sim"], time.monotonic()]) + "\n")
    sub = session.declare_subscriber("gs/RUN/**", heard)
    print("ready", flush=True)
    sys.stdin.read()  # until the test closes our stdin
""".replace("RUN", RUN)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with McapRecorder(path, metadata={"gridswarm.run": {"run_id": RUN, "family": "kuramoto"}}) as rec:
        for k in range(STEPS):
            for i in range(1, AGENTS + 1):
                t = T0 + k * STEP_NS + i * 1000
                body = {"phase": 0.01 * k + i, "omega": 1.0}
                rec.add(f"gs/{RUN}/kuramoto/{i}/state", encode(STATE.name, f"kuramoto/{i}", k, STEP_SIM * k, body, t),
                        t)
    return path


class Listener:
    """The plain subscriber as its own process; `heard()` reads what it has written so far."""

    def __init__(self, tmp: Path) -> None:
        self.endpoint, self.out = free_tcp_endpoint(), tmp / "heard.jsonl"
        self.proc = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, self.endpoint, str(self.out)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None and self.proc.stdout.readline().strip() == "ready"

    def heard(self) -> list[list]:
        return [json.loads(line) for line in self.out.read_text().splitlines() if line.endswith("]")]

    def close(self) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.close()
        self.proc.wait(20)


@pytest.fixture
def listener(tmp_path: Path):
    lst = Listener(tmp_path)
    yield lst
    lst.close()


def _play(recording: Path, listener: Listener, *args: str) -> dict:
    return json.loads(gridswarm("replay", str(recording), "--zenoh", "--listen", listener.endpoint, "--wait", "20",
                                *args, timeout=90).stdout)


def _step_times(heard: list[list]) -> np.ndarray:
    """Arrival time of each step's first message."""
    firsts: dict[float, float] = {}
    for _, kind, t_sim, at in heard:
        if kind == STATE.name:
            firsts.setdefault(t_sim, at)
    return np.array(sorted(firsts.values()))


@pytest.mark.parametrize(("pace", "rate", "step_s"), [("sim", 1.0, STEP_SIM), ("sim", 0.5, 2 * STEP_SIM),
                                                      ("recv", 2.0, STEP_NS / 1e9 / 2)])
def test_spacing_follows_recorded_time_over_rate(recording: Path, listener: Listener, pace: str, rate: float,
                                                 step_s: float) -> None:
    played = _play(recording, listener, "--pace", pace, "--rate", str(rate))
    time.sleep(0.3)
    heard = listener.heard()
    assert played["sent"] == len(heard) == STEPS * AGENTS and played["pace"] == pace
    times = _step_times(heard)
    expected = (STEPS - 1) * step_s
    assert abs((times[-1] - times[0]) - expected) <= 0.15 + 0.1 * expected, (times[-1] - times[0], expected)
    gap = float(np.median(np.diff(times)))
    assert abs(gap - step_s) <= 0.25 * step_s + 0.002, (gap, step_s)


def test_start_paused_pause_step_and_rate_from_the_terminal(recording: Path, listener: Listener) -> None:
    master, slave = pty.openpty()  # a terminal, as a user's: the keys arrive on stdin, the progress on stderr
    proc = subprocess.Popen([sys.executable, "-m", "gridswarm", "replay", str(recording), "--zenoh", "--listen",
                             listener.endpoint, "--wait", "20", "--start-paused", "--rate", "0.5"],
                            stdin=slave, stdout=slave, stderr=slave, close_fds=True)
    os.close(slave)
    screen = b""

    def read_for(seconds: float) -> None:
        nonlocal screen
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if select.select([master], [], [], 0.05)[0]:
                try:
                    screen += os.read(master, 4096)
                except OSError:  # the replay ended and closed the terminal
                    return

    def key(k: bytes, then_s: float) -> int:
        os.write(master, k)
        read_for(then_s)
        return len(listener.heard())

    try:
        for _ in range(60):  # up to 30 s for the progress line: starting Python is slow on a loaded machine
            if b"[paused ]" in screen:
                break
            read_for(0.5)
        read_for(1.0)
        assert len(listener.heard()) == 0 and b"[paused ]" in screen  # nothing until space
        assert key(b"\x1b[C", 0.8) == 1  # → while paused: exactly one message
        playing = key(b" ", 1.0)
        assert playing > 20  # resumed: 0.5 × 10 ms per step → ~50 steps/s, 4 messages each
        paused = key(b" ", 0.5)
        assert key(b"", 1.5) == paused  # paused: nothing more for 1.5 s
        assert key(b"+++ ", 4.0) == STEPS * AGENTS  # three times faster by 10 %, then resumed to the end
        read_for(5.0)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)
    out = json.loads(next(line for line in screen.decode(errors="replace").splitlines()[::-1]
                          if line.startswith("{")))
    assert proc.returncode == 0 and out["sent"] == STEPS * AGENTS
    assert out["final_rate"] == pytest.approx(0.5 * 1.1**3)
    assert b"rate 0.67" in screen  # the progress line showed the new rate


def test_clock_publishes_simulated_time(recording: Path, listener: Listener) -> None:
    played = _play(recording, listener, "--clock", "--clock-hz", "40")
    time.sleep(0.3)
    ticks = [(key, t_sim) for key, kind, t_sim, _ in listener.heard() if kind == "coord.clock"]
    assert {key for key, _ in ticks} == {f"gs/{RUN}/coord/clock"}
    t_sim = np.array([t for _, t in ticks])
    assert np.all(np.diff(t_sim) >= 0) and t_sim[-1] == pytest.approx((STEPS - 1) * STEP_SIM, abs=0.05)
    assert 0.5 * 40 <= played["clock_messages"] <= 1.5 * 40 + 2  # 1.0 s of playback at 40 Hz, on a loaded machine
    assert played["sent"] == STEPS * AGENTS  # the clock adds to, and takes nothing from, the recording


def test_exclude_leaves_keys_out_and_a_selection_of_nothing_is_an_error(recording: Path, listener: Listener) -> None:
    played = _play(recording, listener, "--exclude", f"gs/{RUN}/kuramoto/1/**", "--rate", "10")
    time.sleep(0.3)
    keys = {k for k, *_ in listener.heard()}
    assert played["sent"] == (AGENTS - 1) * STEPS and f"gs/{RUN}/kuramoto/1/state" not in keys and len(keys) == 3
    proc = gridswarm("replay", str(recording), "--zenoh", "--keys", "gs/other-run/**", check=False)
    assert proc.returncode == 2 and proc.stderr.startswith("error: no key of the recording matches --keys")  # usage
    assert proc.stderr.strip().count("\n") == 0
