"""The coordinator's loss policy, in-process: what faults.on_agent_lost makes of a participant's token going —
abort (after a grace, revoked by a late closing report or the token coming back), continue, restart — and the
recorder's loss and failure."""

from __future__ import annotations

import threading
import time

import pytest
from support import SCENARIOS

from gridswarm.config.scenario import load_scenario
from gridswarm.coordinator.utility.intake import Intake
from gridswarm.coordinator.utility.losses import Losses
from gridswarm.coordinator.utility.restarts import Restarts
from gridswarm.errors import RunAborted
from gridswarm.family import family
from gridswarm.names import COORDINATOR, RECORDER
from gridswarm.plan import ProcessPlan

IDS = [f"kuramoto/{i}" for i in range(1, 5)]
REPORT = {"state": "done", "pid": 1, "host": "h", "published": 1, "received": 1, "dropped": {}, "overruns": 0,
          "steps": 400}
GRACE_S = 0.1


def parts(policy: str, notify=lambda: None) -> tuple[Losses, Restarts]:
    scenario = load_scenario(SCENARIOS / "kuramoto.toml", ["kuramoto.n=4", f"faults.on_agent_lost={policy}"])
    fam = family("kuramoto")
    pop = fam.population(scenario)
    plan = ProcessPlan.of(scenario, pop.ids)
    intake = Intake(pop.ids, fam.channels, plan.batches(), None)
    restarts = Restarts(scenario, fam, pop, plan, intake, "board")
    policy_ = Losses(policy, pop.ids, restarts, notify, GRACE_S)
    policy_.start()
    policy_.stepped(5)
    return policy_, restarts


def losses(policy: str, notify=lambda: None) -> Losses:
    return parts(policy, notify)[0]


def graces_over() -> None:
    """Until every grace timer started so far has fired."""
    for timer in [t for t in threading.enumerate() if isinstance(t, threading.Timer)]:
        timer.join(5)


def test_abort_after_the_grace() -> None:
    woken = []
    policy = losses("abort", lambda: woken.append(1))
    policy.on_leave("kuramoto/2", time.time_ns())
    policy.check()  # not yet: its closing report may be in flight
    assert policy.lost_ids() == ["kuramoto/2"] and len(woken) == 1
    graces_over()
    with pytest.raises(RunAborted, match="kuramoto/2 lost at step 5"):
        policy.check()
    assert len(woken) == 2  # the driver is woken for the abort
    policy.on_leave("kuramoto/3", time.time_ns())  # a later loss does not overwrite the reason
    with pytest.raises(RunAborted, match="kuramoto/2 lost"):
        policy.check()
    assert policy.lost_ids() == ["kuramoto/2"]


def test_a_late_closing_report_revokes_the_loss() -> None:
    policy = losses("abort")
    policy.on_leave("kuramoto/2", time.time_ns())
    policy.reported("kuramoto/2", REPORT)
    graces_over()
    policy.check()
    assert policy.lost_ids() == [] and policy.reports() == {"kuramoto/2": REPORT}
    assert policy.missing(IDS) == {"kuramoto/1", "kuramoto/3", "kuramoto/4"}


def test_a_token_back_within_the_grace_revokes_the_loss_as_an_outage() -> None:
    policy = losses("abort")
    policy.on_leave("kuramoto/2", time.time_ns())
    policy.on_join("kuramoto/2")
    graces_over()
    policy.check()
    (outage,) = policy.outages()
    assert outage["id"] == "kuramoto/2" and outage["back_ns"] >= outage["lost_ns"] and policy.lost_ids() == []


def test_continue_goes_on_without_the_agent() -> None:
    policy = losses("continue")
    policy.on_leave("kuramoto/3", 123)
    graces_over()
    policy.check()
    assert policy.lost() == {"kuramoto/3": {"detected_ns": 123, "step": 5}}
    assert policy.missing(IDS) == {"kuramoto/1", "kuramoto/2", "kuramoto/4"}  # the end does not wait for it


@pytest.mark.parametrize("policy", ["abort", "restart"])
def test_the_recorders_loss_aborts_at_once(policy: str) -> None:
    losses_ = losses(policy)
    losses_.on_leave(RECORDER, time.time_ns())
    with pytest.raises(RunAborted, match="recorder/0 lost at step 5"):
        losses_.check()


def test_with_continue_the_recorder_is_lost_like_an_agent() -> None:
    policy = losses("continue")
    policy.on_leave(RECORDER, 1)
    policy.check()
    assert policy.lost_ids() == [RECORDER]


def test_the_recorders_failure_gives_the_reason_even_after_its_loss() -> None:
    policy = losses("abort")
    policy.on_leave(RECORDER, time.time_ns())  # its token may go before its status arrives
    policy.recorder_failed("No space left on device")
    with pytest.raises(RunAborted, match="recorder failed: No space left on device"):
        policy.check()


def test_leaving_is_normal_before_the_run_after_its_last_step_or_report_and_for_the_coordinator() -> None:
    policy = losses("abort")
    policy.on_leave(COORDINATOR, 1)  # our own token seen gone: our link is down, not us
    policy.reported("kuramoto/1", REPORT)
    policy.on_leave("kuramoto/1", 1)
    policy.last_step_at(time.time())
    policy.on_leave("kuramoto/2", 1)
    graces_over()
    policy.check()
    assert policy.lost_ids() == []
    before = losses("abort")
    before.stop()
    before.on_leave("kuramoto/2", 1)
    assert before.lost_ids() == []


def test_restart_waits_for_the_process_instead() -> None:
    policy, restarts = parts("restart")
    policy.on_leave("kuramoto/2", 42)
    (pending,) = restarts.summary()
    assert pending["id"] == "kuramoto/2" and pending["lost_at_step"] == 5 and pending["resumed"] is False
    failed = {**REPORT, "state": "failed"}
    policy.reported("kuramoto/3", failed)  # mid-run, from a process that is restarted: no report but a loss
    graces_over()
    policy.check()
    assert policy.lost_ids() == [] and policy.reports() == {}
    policy.last_step_at(time.time())
    policy.reported("kuramoto/3", failed)  # after the last step, a failure is its report
    assert policy.reports() == {"kuramoto/3": failed}


def test_in_real_time_a_loss_is_dated_by_the_wall_clock() -> None:
    """Real time has no barrier count: the step is the one due on the wall clock (not always 0)."""
    policy = losses("continue")
    policy.paced(time.time() - 1.25, steps_per_s=100.0)  # 1.25 s into a run of 100 steps per s
    policy.on_leave("kuramoto/2", time.time_ns())
    step = policy.lost()["kuramoto/2"]["step"]
    assert 125 <= step < 135, step
