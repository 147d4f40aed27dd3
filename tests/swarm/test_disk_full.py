"""A full disk stops the recording with a clear error, the run aborts with that reason, and the file keeps every
message of its complete chunks (`gridswarm recover` reads them). With the whole run folder on the full disk, the
summary is still written whole (elsewhere, said where) and names the disk, and `gridswarm recover` says where it
can write instead of leaving a 0-byte file.

The disk is real: a small tmpfs mounted for the test (root is needed; the test skips, saying so, without it).
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from support import gridswarm, processes_mentioning

from gridswarm.agents.kuramoto import STATE  # registers kuramoto.state
from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.record.mcap_writer import McapRecorder, RecorderWriteError
from gridswarm.coordinator.record.recover import recover
from gridswarm.errors import RunAborted
from gridswarm.wire import encode

pytestmark = pytest.mark.timeout(90)
DISK_BYTES = 64 * 1024
T0 = 1_700_000_000_000_000_000  # ns since the epoch


@contextlib.contextmanager
def _tmpfs(mount: Path, size: int) -> Iterator[Path]:
    """A tmpfs of ``size`` bytes mounted at ``mount``, unmounted afterwards."""
    mount.mkdir()
    made = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(mount)],
                          capture_output=True, text=True, check=False)
    if made.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs to fill (needs root or CAP_SYS_ADMIN): {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    with _tmpfs(tmp_path / "disk", DISK_BYTES) as mount:
        yield mount


def test_the_recorder_stops_at_a_full_disk_and_keeps_its_complete_chunks(small_disk: Path, tmp_path: Path) -> None:
    path = small_disk / "run.mcap"
    rng = np.random.default_rng(1)
    attempts = 0
    with McapRecorder(path, chunk_bytes=4096, flush_s=60.0) as rec, pytest.raises(RecorderWriteError) as caught:
        for seq in range(200_000):  # far more than fits: the loop ends by the error
            attempts += 1
            body = {"phase": float(rng.uniform(0, 6.28)), "omega": float(rng.normal())}
            rec.add(f"gs/r/kuramoto/{seq % 4}/state", encode(STATE.name, f"kuramoto/{seq % 4}", seq, 0.01 * seq, body),
                    T0 + seq)
    err = caught.value
    text = str(err)
    assert str(path) in text and "ENOSPC" in text and "No space left on device" in text, text
    assert f"keeps {err.kept_messages} messages" in text, text
    assert f"{err.lost_messages} received messages are lost" in text, text
    assert err.kept_messages > 100 and err.kept_messages + err.lost_messages == attempts
    assert 0 < err.kept_bytes <= path.stat().st_size <= DISK_BYTES
    assert not rec.add("gs/r/kuramoto/0/state", encode(STATE.name, "kuramoto/0", 0, 0.0, {"phase": 1.0, "omega": 1.0}),
                       T0)  # after the failure: dropped, counted, no second error
    assert rec.stats()["dropped"] == 1 and rec.stats()["state"] == "broken"
    counts = recover(path, tmp_path / "recovered.mcap")
    assert counts["was_complete"] == 0 and counts["messages"] == err.kept_messages  # every acknowledged message


def test_a_full_disk_aborts_the_run_and_says_why(small_disk: Path, tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    out.mkdir()
    (out / "run.mcap").symlink_to(small_disk / "run.mcap")  # the recording's volume fills; the rest has room
    scenario = resolve(kuramoto, "lockstep", ["kuramoto.n=4", "run.duration=6", "record.chunk_bytes=4096"])
    with pytest.raises(RunAborted, match="recorder failed"):  # the coordinator's reason, not the first process to exit
        launch(scenario, out, timeout_s=60)
    said = (out / "logs" / "recorder.log").read_text()
    assert f"recorder: {out / 'run.mcap'}: cannot write (ENOSPC: No space left on device)" in said, said
    summary = json.loads((out / "summary.json").read_text())
    assert summary["state"] == "failed" and "recorder failed" in summary["reason"], summary
    assert "No space left on device" in summary["reason"] and str(out / "run.mcap") in summary["reason"]
    assert summary["coordinator"]["ticks"] < scenario.run.steps  # stopped, not run to the end
    report = json.loads((out / "recorder.json").read_text())
    assert report["kept_messages"] > 0 and report["kept_messages"] + report["lost_messages"] <= report["recorded"]
    counts = recover(out / "run.mcap", tmp_path / "recovered.mcap")
    assert counts["messages"] == report["kept_messages"] and counts["attachments"] == 1  # the scenario survives
    assert processes_mentioning(str(out)) == []


def test_a_run_whose_folder_fills_keeps_a_whole_summary_that_names_the_disk(tmp_path: Path, kuramoto: Path) -> None:
    """The issue's case: the whole OUT on a 256 KiB tmpfs. The user sees one line naming the disk and where the
    summary went; the summary is whole and says why the run stopped; nothing of the run is left running."""
    with _tmpfs(tmp_path / "disk", 256 * 1024) as disk:
        out = disk / "run"
        proc = gridswarm("run", str(kuramoto), "--mode", "lockstep", "--out", str(out), "--set", "run.duration=20",
                         timeout=120, check=False)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
        said = proc.stderr.strip().splitlines()[-1]
        assert f"the tmpfs at {disk} (256 KiB, 0 B free) is full" in said, said
        where = re.search(r"the summary is in (\S+summary\.json)", said)
        assert where is not None, said
        summary = json.loads(Path(where.group(1)).read_text())
        assert summary["state"] == "failed" and "No space left on device" in summary["reason"], summary["reason"]
        assert f"on the tmpfs at {disk}" in summary["reason"], summary["reason"]
        assert not (out / "summary.json").exists()  # never a 0-byte one
        assert processes_mentioning(str(out)) == []

        again = gridswarm("recover", str(out / "run.mcap"), check=False)
        assert again.returncode == 1 and "Traceback" not in again.stderr, again.stderr
        assert f"on the tmpfs at {disk}" in again.stderr and "Give --out a folder with room" in again.stderr
        assert not (out / "run.recovered.mcap").exists()
        room = re.search(r"with room for about \d+ bytes: (\S+) \(", again.stderr)
        assert room is not None, again.stderr
        done = gridswarm("recover", str(out / "run.mcap"), "--out", str(tmp_path / "recovered.mcap"))
        assert json.loads(done.stdout)["messages"] > 0
    with contextlib.suppress(OSError):
        Path(where.group(1)).unlink()
