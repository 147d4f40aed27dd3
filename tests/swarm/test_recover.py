"""`gridswarm recover`: a recorder killed with SIGKILL leaves chunks that recovery turns into a complete file."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from conftest import gridswarm
from test_recording import _child, _seqs

from gridswarm.coordinator.record.reader import is_complete, iter_messages

pytestmark = pytest.mark.timeout(60)


def test_recovery_keeps_every_message_of_every_whole_chunk(tmp_path: Path) -> None:
    killed = tmp_path / "killed.mcap"
    proc, _ = _child(killed, "flag")
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=10)
    readable = _seqs(killed)
    assert not is_complete(killed) and len(readable) > 100
    out = tmp_path / "recovered.mcap"
    proc = gridswarm("recover", str(killed), "--out", str(out))
    assert f'"messages": {len(readable)}' in proc.stdout
    assert is_complete(out)
    assert _seqs(out) == readable  # every message of the whole chunks, in order
    original = [(m.topic, m.log_time_ns, m.publish_time_ns, m.raw) for m in iter_messages(killed)]
    assert [(m.topic, m.log_time_ns, m.publish_time_ns, m.raw) for m in iter_messages(out)] == original
