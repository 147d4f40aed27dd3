"""Replay back onto Zenoh: recorded timing scaled by --rate, every message in order, windows and key filters.

The recording is written with exact log times (2.0 s of them), a subscriber runs as its own process, and the
replay is the real CLI. Tolerance on the duration: 0.15 s + 10 % of the expected time. Each message leaves at its
scheduled instant (absolute, so lateness does not accumulate), so the error is the wake-up lateness of the first
and last put plus the publish cost of a step's burst — milliseconds normally, more on a loaded machine.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from support import gridswarm

from gridswarm.agents.kuramoto import STATE
from gridswarm.bus import free_tcp_endpoint
from gridswarm.coordinator.record.mcap_writer import McapRecorder
from gridswarm.coordinator.record.reader import REJECTED_SUFFIX, iter_messages
from gridswarm.messages import TICK
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(120)

T0 = 1_700_000_000_000_000_000
STEP_NS = 20_000_000  # 20 ms of recorded time between steps
STEPS = 101  # → a 2.0 s recording
RUN = "replay-test"

SUBSCRIBER = r"""
import json, sys, time
from gridswarm.bus import open_session
from gridswarm.config.scenario import BusConfig
endpoint, expected, idle = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
got = []
with open_session(BusConfig(rendezvous=endpoint)) as session:
    sub = session.declare_subscriber("gs/RUN/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes().hex(),
                                                                        time.monotonic())))
    print("ready", flush=True)
    last, deadline = 0, time.monotonic() + 60
    while len(got) < expected and time.monotonic() < deadline:
        time.sleep(idle)
        if got and len(got) == last:  # idle: nothing more is coming
            break
        last = len(got)
    sub.undeclare()
print(json.dumps({"messages": [(k, p) for k, p, _ in got], "span_s": got[-1][2] - got[0][2] if got else 0}))
""".replace("RUN", RUN)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    with McapRecorder(path, metadata={"gridswarm.run": {"run_id": RUN, "family": "kuramoto"}}) as rec:
        for k in range(STEPS):
            t = T0 + k * STEP_NS
            rec.add(f"gs/{RUN}/coord/tick", encode(TICK.name, "coord/0", k, 0.02 * k, {"k": k, "refs": {}}, t), t)
            for i in range(1, 5):
                body = {"phase": 0.01 * k + i, "omega": 1.0}
                rec.add(f"gs/{RUN}/kuramoto/{i}/state", encode(STATE.name, f"kuramoto/{i}", k, 0.02 * k, body, t),
                        t + i * 1000)
            if k == 50:  # bad input the recorder kept verbatim: a replay puts it back on the bus as it was
                assert not rec.add(f"gs/{RUN}/kuramoto/1/state", b"\xc1 not msgpack", t + 5000)
    return path


def _replay(recording: Path, *args: str, expected: int) -> tuple[dict, dict]:
    endpoint = free_tcp_endpoint()
    sub = subprocess.Popen([sys.executable, "-c", SUBSCRIBER, endpoint, str(expected), "1.0"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert sub.stdout is not None and sub.stdout.readline().strip() == "ready"
        played = json.loads(gridswarm("replay", str(recording), "--zenoh", "--listen", endpoint, "--wait", "20",
                                      *args, timeout=90).stdout)
        out, err = sub.communicate(timeout=60)
    finally:
        if sub.poll() is None:
            sub.kill()
    assert sub.returncode == 0, err
    return played, json.loads(out)


def test_rate_two_takes_half_the_recorded_time_and_delivers_everything_in_order(recording: Path) -> None:
    recorded = [(m.topic.removesuffix(REJECTED_SUFFIX), m.raw.hex()) for m in iter_messages(recording)]
    played, heard = _replay(recording, "--rate", "2", expected=len(recorded))
    assert [tuple(m) for m in heard["messages"]] == recorded  # every message, in recorded order, bad one too
    expected_s = (STEPS - 1) * STEP_NS / 1e9 / 2 + 4_000 / 1e9 / 2
    tolerance = 0.15 + 0.1 * expected_s
    assert abs(played["elapsed_s"] - expected_s) <= tolerance, played
    assert abs(heard["span_s"] - expected_s) <= tolerance, heard["span_s"]


def test_start_end_and_keys_select_what_is_replayed(recording: Path) -> None:
    key = f"gs/{RUN}/kuramoto/2/state"
    lo, hi = T0 + 500_000_000, T0 + 1_500_000_000  # --start 0.5 --end 1.5 from the first message at T0
    wanted = [(m.topic, m.raw.hex()) for m in iter_messages(recording)
              if m.topic == key and lo <= m.log_time_ns < hi]
    played, heard = _replay(recording, "--rate", "4", "--start", "0.5", "--end", "1.5",
                            "--keys", f"gs/{RUN}/kuramoto/2/**", expected=len(wanted))
    assert [tuple(m) for m in heard["messages"]] == wanted and played["sent"] == len(wanted) == 50
