"""faults.schedule: the launcher kills or freezes an agent's process, or restarts the router, at a simulated time
(or one drawn from run.seed in a window); what follows is the loss policy, and summary.json says what happened."""

from __future__ import annotations

import json
import time
import tomllib
from pathlib import Path

import msgpack
import pytest
import zenoh
from mcap.reader import make_reader
from support import assert_recorded_equals_engine, gridswarm, processes_mentioning, start_run, summary, wait_stepping

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.launch.engine import simulate
from gridswarm.coordinator.launch.faults import SimTime, planned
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
    _, engine = simulate(resolve(out / "scenario.toml", "engine", []))
    assert_recorded_equals_engine(tr, engine, killed="kuramoto/2", last_step=restart["last_step"])


def test_a_scheduled_freeze_is_detected_and_its_outage_reported(tmp_path: Path, kuramoto: Path) -> None:
    """Frozen for 2 s with a 1 s lease: lost after about a second, back once thawed (it reconnects)."""
    out = tmp_path / "run"
    s = _run(out, kuramoto, '[{t = 1.0, action = "freeze", target = "kuramoto/2", for_s = 2.0}]', "kuramoto.n=3",
             "run.mode=realtime", "run.duration=6", "bus.lease_ms=1000", "faults.on_agent_lost=continue",
             "faults.stale_after_s=0.2", "timing.end_timeout_s=3")
    assert s["state"] == "done" and s["lost"] == []
    (fired,) = s["faults"]["scheduled"]
    assert fired["action"] == "freeze" and 1.9 < (fired["thawed_ns"] - fired["at_ns"]) / 1e9 < 3
    assert s["faults"]["never_fired"] == []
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


def test_a_fault_the_run_ends_before_is_listed_as_never_fired(tmp_path: Path, kuramoto: Path) -> None:
    """The kill at t = 1 aborts the run: the freeze at t = 4 cannot happen, and the summary says so and why."""
    out = tmp_path / "run"
    schedule = ('[{t = 1.0, action = "kill", target = "kuramoto/2"}, '
                '{t = 4.0, action = "freeze", target = "kuramoto/1", for_s = 1.0}]')
    done = gridswarm("run", str(kuramoto), "--out", str(out), "--set", f"faults.schedule={schedule}", "--set",
                     "kuramoto.n=3", "--set", "run.mode=realtime", "--set", "run.duration=6", "--set",
                     "faults.on_agent_lost=abort", timeout=120, check=False)
    assert done.returncode != 0 and "kuramoto/2 exited with code -9" in done.stderr
    s = summary(out)
    assert [f["action"] for f in s["faults"]["scheduled"]] == ["kill"]
    (never,) = s["faults"]["never_fired"]
    assert never["action"] == "freeze" and never["target"] == "kuramoto/1" and never["t"] == 4.0
    assert never["why"].startswith("the run ended first (last heard at t = 1.")


def test_the_run_announcement_is_answered_to_whoever_asks_after_it(tmp_path: Path, kuramoto: Path) -> None:
    """In real time the launcher's clock has only the announcement's epoch: put once, it would be lost to an
    observer connected after it went out. The coordinator answers for it; plain zenoh-python and msgpack read the
    answer, and it is the announcement the recording holds. The launcher's own observer, opened late, learns the
    time from it."""
    out = tmp_path / "run"
    proc = start_run(out, kuramoto, "kuramoto.n=3", "run.mode=realtime", "run.duration=8")
    try:
        wait_stepping(out)
        time.sleep(1.0)  # well after the announcement
        scenario_file = out / "scenario.toml"
        cfg = tomllib.loads(scenario_file.read_text())
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([cfg["bus"]["rendezvous"]]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        answer = None
        with zenoh.open(conf) as session:
            for _ in range(30):  # a fresh session learns the coordinator's queryable a little after opening
                replies = [r.ok.payload.to_bytes() for r in session.get(f"gs/{cfg['run']['name']}/coord/run",
                                                                        timeout=5) if r.ok]
                if replies:
                    answer = msgpack.unpackb(replies[0])
                    break
                time.sleep(0.1)
        assert answer is not None, "the coordinator never answered for its announcement"
        late = SimTime(load_scenario(scenario_file))
        try:
            deadline = time.monotonic() + 5
            while (t := late.now()) is None and time.monotonic() < deadline:
                time.sleep(0.05)
            assert t is not None, "an observer opened after the announcement never learned the time"
            assert abs(t - (time.time_ns() - answer["body"]["epoch_ns"]) / 1e9) < 0.2
        finally:
            late.close()
        assert proc.wait(60) == 0, proc.stderr.read() if proc.stderr else ""
    finally:
        if proc.poll() is None:
            proc.kill()
    with (out / "run.mcap").open("rb") as f:
        (announced,) = [msgpack.unpackb(m.data) for _, c, m in make_reader(f).iter_messages()
                        if c.topic.endswith("/coord/run")]
    assert answer == announced and answer["type"] == "coord.run" and answer["body"]["mode"] == "realtime"
