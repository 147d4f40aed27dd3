"""The live viewer: a real distributed run with `gridswarm view --save` attached as its own process.

The viewer is not a participant (no liveliness token), so the test starts it beside `launch` on the same run id
and rendezvous, as `gridswarm run --view` will. It may join after the first steps; what it does receive must be
exactly what was recorded, and its .rrd must hold the same entities as a replay of the run's MCAP.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from support import SCENARIOS, summary

from gridswarm.coordinator.launch.launcher import launch, resolve
from gridswarm.coordinator.record.reader import trajectories
from gridswarm.coordinator.replay.play import replay_to_rerun
from gridswarm.coordinator.report.metrics import metrics, read_recording
from gridswarm.coordinator.view.rerun_sink import Target, read_rrd

pytestmark = pytest.mark.timeout(150)


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("live")
    scenario = resolve(SCENARIOS / "kuramoto.toml", "lockstep", None)
    (out / "view.toml").write_text(scenario.text)
    viewer = subprocess.Popen(
        [sys.executable, "-m", "gridswarm", "view", "--scenario", str(out / "view.toml"),
         "--save", str(out / "live.rrd"), "--duration", "120", "--report", str(out / "viewer.json"),
         "--ready-file", str(out / "viewer.ready")],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / "viewer.ready").exists() and viewer.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        launch(scenario, out / "run", timeout_s=120)
        _, err = viewer.communicate(timeout=60)
    finally:
        if viewer.poll() is None:
            viewer.kill()
    assert viewer.returncode == 0, err
    return out


def test_viewer_follows_the_run_to_its_end(live: Path) -> None:
    report = json.loads((live / "viewer.json").read_text())
    assert report["ended"] and report["stopped_by"] == ""  # it saw the end; nobody had to stop it
    assert report["dropped"] == {} and report["received"] == report["converted"] > 0
    assert report["lag_ms"]["p50"] < 2000 and report["scalars"] > 0


def test_live_rrd_and_replayed_mcap_hold_the_same_entities(live: Path) -> None:
    replay_to_rerun(live / "run" / "run.mcap", Target(save=live / "replay.rrd"))
    seen, replayed = read_rrd(live / "live.rrd"), read_rrd(live / "replay.rrd")
    assert seen.entities == replayed.entities
    expected = {f"/kuramoto/{i}/state/{f}" for i in range(1, 9) for f in ("phase", "omega")}
    expected |= {"/coord/refs/K", "/swarm/kuramoto/phase/order_parameter", "/swarm/kuramoto/phase/circle",
                 "/network/graph", "/network/panel"}
    assert expected <= seen.entities
    # what the viewer heard equals the recording sample by sample (it may have joined a few steps late)
    phases = trajectories(live / "run" / "run.mcap", "kuramoto.state", "phase")
    for i in (1, 5, 8):
        t, v = seen.series[f"/kuramoto/{i}/state/phase"]
        rec = phases[f"kuramoto/{i}"]
        at = np.searchsorted(rec.t_sim, t - 1e-6)  # Rerun keeps sim_time as integer ns
        assert len(t) > len(rec) // 2 and np.allclose(rec.t_sim[at], t, atol=1e-9)
        assert np.array_equal(rec.value[at], v)
        assert np.array_equal(replayed.series[f"/kuramoto/{i}/state/phase"][1], rec.value)


def test_recorded_summary_and_viewer_agree_on_counts(live: Path) -> None:
    s = summary(live / "run")
    assert s["state"] == "done" and s["recorder"]["missing"] == {}
    report = json.loads((live / "viewer.json").read_text())
    assert report["received"] <= s["recorder"]["recorded"]


def test_report_on_the_recording_reproduces_the_run_summary(live: Path) -> None:
    """Counts the agents reported to the coordinator (summary.json) come back from the recording alone."""
    m = metrics(read_recording(live / "run" / "run.mcap"))
    recorded = {a["id"]: a for a in m["agents"]}
    for a in summary(live / "run")["agents"]:
        got = recorded[a["id"]]
        assert (got["published"], got["received"], got["dropped"], got["steps"]) == (
            a["published"], a["received"], a["dropped"], a["steps"])
    phase = m["fields"]["kuramoto.state.phase"]["order_parameter"]
    assert phase["final"] > 0.99 and phase["after_s"] == pytest.approx(2.0, abs=0.02)  # K raised at t = 2 s
