"""Forgeries from an outsider process (`outsider.py`: its own Zenoh session, plain zenoh-python and msgpack, no
project code) against whole runs, read back with the official mcap reader and the `gridswarm report` command:

* a signed run takes none of the coordinator's messages of every kind, nor forged states: it runs to its end, and
  its recording's states and its report equal the unattacked run's;
* an unsigned run's recorder keeps only the plan's keys at genuine sizes: a flood of 60 KB payloads on invented
  keys leaves no channel and no bytes in ``run.mcap``, only counts;
* an unsigned run with one forged state whose seq is 10**6 ahead: counted as ``seq_jump``, and the physics is
  the unattacked run's all the same.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import msgpack
import pytest
from mcap.reader import make_reader
from support import SCENARIOS, gridswarm, processes_mentioning, start_run

pytestmark = pytest.mark.timeout(240)
OUTSIDER = Path(__file__).with_name("outsider.py")
SETS = ("kuramoto.n=4", "run.duration=6", "run.mode=lockstep")


def _attacked(out: Path, kuramoto: Path, kind: str, *sets: str) -> tuple[dict[str, Any], dict[str, Any]]:
    """A run under the outsider's ``kind`` of attack: (its summary, what the outsider sent)."""
    proc = start_run(out, kuramoto, *SETS, *sets)
    deadline = time.monotonic() + 60
    while not (out / "scenario.toml").exists():
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    outsider = subprocess.Popen([sys.executable, str(OUTSIDER), str(out), kind], stdout=subprocess.PIPE, text=True)
    try:
        assert outsider.stdout is not None and outsider.stdout.readline().strip() == "connected"
        _, err = proc.communicate(timeout=180)
        assert proc.returncode == 0, err
    finally:
        (out / "outsider.stop").touch()
        said, _ = outsider.communicate(timeout=30)
    assert processes_mentioning(str(out)) == []
    return json.loads((out / "summary.json").read_text()), json.loads(said.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def unattacked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same run with nobody attacking it: the recording the attacked ones must equal."""
    out = tmp_path_factory.mktemp("unattacked") / "run"
    gridswarm("run", str(SCENARIOS / "kuramoto.toml"), "--out", str(out), *[a for s in SETS for a in ("--set", s)])
    return out / "run.mcap"


def _states(path: Path) -> dict[tuple[str, int], dict[str, Any]]:
    """Every agent state on record: (src, seq) → body."""
    with path.open("rb") as f:
        return {(m["src"], m["seq"]): m["body"] for m in (
            msgpack.unpackb(message.data) for _, channel, message in make_reader(f).iter_messages()
            if channel.topic.endswith("/state"))}


def _report(path: Path, out: Path) -> dict[str, Any]:
    """What `gridswarm report` computes from a recording: the fields' metrics and the references in force."""
    report = json.loads(gridswarm("report", str(path), "--out", str(out), "--json").stdout)
    return {k: report[k] for k in ("fields", "references")}


def test_a_signed_run_takes_no_forged_message_and_records_what_the_agents_used(
        tmp_path: Path, kuramoto: Path, unattacked: Path) -> None:
    out = tmp_path / "signed"
    summary, sent = _attacked(out, kuramoto, "coord", "security.hmac=true")
    assert {"coord/status", "coord/tick", "coord/ref", "coord/event", "coord/run", "coord/resume", "states"} <= set(
        sent["sent"]), sent
    assert min(sent["sent"].values()) > 20, sent  # the whole run long, not a token few
    assert summary["state"] == "done", summary["reason"]
    assert all(a["state"] == "done" and a["steps"] == summary["steps"] for a in summary["agents"])
    assert summary["recorder"]["end"] == "end" and summary["recorder"]["rejected"]["bad_mac"] > 100, summary["recorder"]
    assert summary["coordinator"]["dropped"].get("bad_mac", 0) > 0  # it hears the forged states too
    recorded, genuine = _states(out / "run.mcap"), _states(unattacked)
    assert len(recorded) == len(genuine) and recorded == genuine  # no forged state among the agents' own
    with (out / "run.mcap").open("rb") as f:
        rejected = [channel.topic for _, channel, _ in make_reader(f).iter_messages() if "#rejected" in channel.topic]
    assert rejected and all("#rejected" in t for t in rejected)  # the forgeries, kept apart with their reason
    assert _report(out / "run.mcap", tmp_path / "r1") == _report(unattacked, tmp_path / "r2")


def test_an_unsigned_recorder_keeps_only_the_plans_keys_and_sizes(tmp_path: Path, kuramoto: Path,
                                                                   unattacked: Path) -> None:
    out = tmp_path / "flood"
    summary, sent = _attacked(out, kuramoto, "flood")
    assert sent["sent"]["flood"] > 300, sent  # > 18 MB offered
    rec = summary["recorder"]
    assert rec["rejected"].get("unknown_key", 0) > 100 and rec["rejected"].get("oversize", 0) > 50, rec
    with (out / "run.mcap").open("rb") as f:
        topics = {channel.topic for _, channel, _ in make_reader(f).iter_messages()}
    assert not [t for t in topics if "/invented/" in t or re.search(r"/kuramoto/1\d{3}/", t)], sorted(topics)
    assert {t.split("/")[3] for t in topics if t.split("/")[2] == "kuramoto"} == {"1", "2", "3", "4"}
    assert (out / "run.mcap").stat().st_size < 2_000_000  # the genuine run's size, not the flood's
    assert _states(out / "run.mcap") == _states(unattacked)


def test_one_far_ahead_seq_does_not_mute_an_unsigned_agent(tmp_path: Path, kuramoto: Path,
                                                            unattacked: Path) -> None:
    out = tmp_path / "jump"
    summary, sent = _attacked(out, kuramoto, "seqjump", "launch.exchange=mesh")
    assert sent["sent"] == {"seqjump": 1}, sent
    jumped = [a["dropped"].get("seq_jump", 0) for a in summary["agents"] if a["id"] != "kuramoto/2"]
    assert sum(jumped) >= 1 and not any(a["dropped"].get("replay") for a in summary["agents"]), summary["agents"]
    assert summary["state"] == "done"
    assert _report(out / "run.mcap", tmp_path / "r1") == _report(unattacked, tmp_path / "r2")
