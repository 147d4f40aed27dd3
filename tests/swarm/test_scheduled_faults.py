"""faults.schedule: the launcher kills or freezes an agent's process, or restarts the router, at a simulated time
(or one drawn from run.seed in a window); what follows is the loss policy, and summary.json says what happened."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import gridswarm, processes_mentioning, summary

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.faults import planned
from gridswarm.coordinator.launch.launcher import resolve
from gridswarm.coordinator.record.reader import trajectories
from gridswarm.errors import ConfigError

pytestmark = pytest.mark.timeout(150)


def _run(out: Path, kuramoto: Path, schedule: str, *sets: str) -> dict:
    args = ["run", str(kuramoto), "--out", str(out), "--timeout", "110", "--set", f"faults.schedule={schedule}"]
    for s in sets:
        args += ["--set", s]
    gridswarm(*args, timeout=120)
    assert processes_mentioning(str(out)) == []
    return summary(out)


def test_the_window_draws_t_from_the_seed(kuramoto: Path) -> None:
    entry = ('[{t_window = [30, 60], action = "kill", target = "kuramoto/2"}, '
             '{t = 5, action = "freeze", target = "kuramoto/1"}]')
    sets = [f"faults.schedule={entry}", "run.duration=90"]
    a = planned(load_scenario(kuramoto, [*sets, "run.seed=7"]))
    b = planned(load_scenario(kuramoto, [*sets, "run.seed=7"]))
    c = planned(load_scenario(kuramoto, [*sets, "run.seed=8"]))
    assert [p.t for p in a] == [p.t for p in b]  # reproducible
    assert a[0].t == 5 and 30 <= a[1].t <= 60 and a[1].action == "kill"  # in time order
    assert a[1].t != c[1].t


@pytest.mark.parametrize(("entry", "says"), [
    ('[{t = 1, action = "kill", target = "kuramoto/9"}]', "no agent 'kuramoto/9'"),
    ('[{t = 1, action = "router_restart"}]', "bus.mode = 'client'"),
    ('[{t = 9, action = "kill", target = "kuramoto/1"}]', "after the run's end"),
])
def test_a_schedule_that_cannot_happen_is_refused(kuramoto: Path, entry: str, says: str) -> None:
    with pytest.raises(ConfigError, match=r"faults\.schedule") as err:
        planned(load_scenario(kuramoto, [f"faults.schedule={entry}"]))
    assert says in str(err.value)


def test_a_scheduled_kill_with_restart_completes_exactly(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    s = _run(out, kuramoto, '[{t = 2.0, action = "kill", target = "kuramoto/2"}]', "kuramoto.n=4",
             "run.duration=6", "faults.on_agent_lost=restart")
    assert s["state"] == "done"
    (fired,) = s["faults"]["scheduled"]
    assert fired["action"] == "kill" and fired["target"] == "kuramoto/2" and 2.0 <= fired["at_t"] < 6
    (respawn,) = s["faults"]["respawns"]
    assert respawn["process"] == "kuramoto/2" and respawn["exit_code"] == -9
    (restart,) = s["restarts"]
    assert restart["id"] == "kuramoto/2" and restart["stale_steps"] == 0
    assert restart["lost_at_step"] >= 200  # not before t = 2 s
    tr = trajectories(out / "run.mcap", "kuramoto.state", "phase")
    recorded = np.stack([tr[f"kuramoto/{i}"].value for i in range(1, 5)], axis=1)
    _, engine = simulate(resolve(out / "scenario.toml", "engine", []))
    assert np.array_equal(recorded, engine)


def test_a_scheduled_freeze_is_detected_and_its_outage_reported(tmp_path: Path, kuramoto: Path) -> None:
    """Frozen for 2 s with a 1 s lease: lost after about a second, back once thawed (it reconnects)."""
    out = tmp_path / "run"
    s = _run(out, kuramoto, '[{t = 1.0, action = "freeze", target = "kuramoto/2", for_s = 2.0}]', "kuramoto.n=3",
             "run.mode=realtime", "run.duration=6", "bus.lease_ms=1000", "faults.on_agent_lost=continue",
             "faults.stale_after_s=0.2", "timing.end_timeout_s=3")
    assert s["state"] == "done" and s["lost"] == []
    (fired,) = s["faults"]["scheduled"]
    assert fired["action"] == "freeze" and 1.9 < (fired["thawed_ns"] - fired["at_ns"]) / 1e9 < 3
    (outage,) = s["outages"]
    assert outage["id"] == "kuramoto/2"
    assert 0.5 < (outage["lost_ns"] - fired["at_ns"]) / 1e9 < 1.5  # the lease ran out
    assert 0.3 < outage["gap_s"] < 5 and outage["back_ns"] >= fired["thawed_ns"]


def test_a_scheduled_router_restart_is_survived_and_measured(tmp_path: Path, kuramoto: Path) -> None:
    out = tmp_path / "run"
    # the clients retry every ≤ 4 s (Zenoh's default) and a router takes seconds to start on a loaded machine:
    # the run is long enough for them to be back before its end
    s = _run(out, kuramoto, '[{t = 1.5, action = "router_restart", for_s = 0.5}]', "kuramoto.n=3",
             "run.mode=realtime", "run.duration=15", "bus.mode=client", "faults.on_agent_lost=continue",
             "timing.end_timeout_s=3")
    assert s["state"] == "done" and s["lost"] == []
    (fired,) = s["faults"]["scheduled"]
    assert fired["action"] == "router_restart" and fired["down_s"] >= 0.5  # down for_s, plus its start-up
    back = {o["id"]: o["gap_s"] for o in s["outages"]}
    assert {"kuramoto/1", "kuramoto/2", "kuramoto/3", "recorder/0"} <= set(back), s["outages"]
    assert all(0.3 < gap < 30 for gap in back.values()), back
    assert all(a["state"] == "done" and a["steps"] == 1500 for a in s["agents"])
