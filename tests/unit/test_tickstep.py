"""The board's in-callback stepping: order, repeated ticks, starved steps, errors and aborts reach the main thread."""

from __future__ import annotations

import threading
import time

import pytest

from gridswarm.errors import CoordinatorAborted, GridswarmError, RunAborted, StepTimeoutError
from gridswarm.runtime.clock import ABORT, LockstepClock, Tick
from gridswarm.runtime.tickstep import TickStepper


def stepper(steps: int, advance=None, timeout_s: float = 2.0) -> tuple[TickStepper, list[int]]:
    done: list[int] = []

    def step(tick: Tick) -> bool:
        done.append(tick.k)
        return True

    return TickStepper(LockstepClock(steps, timeout_s), advance or step, "coord/0"), done


def run_in_thread(s: TickStepper) -> tuple[threading.Thread, list[BaseException]]:
    raised: list[BaseException] = []

    def main() -> None:
        try:
            s.run()
        except BaseException as exc:
            raised.append(exc)

    t = threading.Thread(target=main)
    t.start()
    return t, raised


def wait_armed(s: TickStepper) -> None:
    deadline = time.monotonic() + 2
    while not s.armed and time.monotonic() < deadline:
        time.sleep(0.001)
    assert s.armed


def test_ticks_before_arming_are_queued_then_stepped_in_order() -> None:
    s, done = stepper(3)
    for k in (0, 1):
        assert not s.offer(Tick(k))  # not armed: the caller queues it on the clock
        s.clock.push(Tick(k))
    t, raised = run_in_thread(s)
    wait_armed(s)
    for k in (1, 2, 2, 3):  # a repeated tick (1, 2) is ignored
        assert s.offer(Tick(k))
    t.join(2)
    assert not t.is_alive() and not raised
    assert done == [0, 1, 2, 3]


def test_a_tick_ahead_of_the_expected_one_aborts() -> None:
    s, _ = stepper(5)
    s.clock.push(Tick(0))
    s.clock.push(Tick(2))
    with pytest.raises(RunAborted, match="tick 2 arrived while waiting for tick 1"):
        s.run()


def test_a_starved_step_times_out_naming_the_board_and_a_later_tick_can_feed_it() -> None:
    fed = {"ok": False}

    def advance(tick: Tick) -> bool:
        return tick.k == 0 or fed["ok"]

    s, _ = stepper(1, advance, timeout_s=0.3)
    s.clock.push(Tick(0))
    s.clock.push(Tick(1))  # its board was malformed: not stepped
    with pytest.raises(StepTimeoutError, match=r"step 0: .*coord/0 \(board\)"):
        s.run()

    s2, _ = stepper(1, advance, timeout_s=2.0)
    s2.clock.push(Tick(0))
    s2.clock.push(Tick(1))
    t, raised = run_in_thread(s2)
    wait_armed(s2)
    fed["ok"] = True
    s2.offer(Tick(1))  # the repeated tick, now with its inputs
    t.join(2)
    assert not t.is_alive() and not raised and s2.expected == 2


def test_no_tick_times_out_naming_the_tick() -> None:
    s, _ = stepper(3, timeout_s=0.2)
    s.clock.push(Tick(0))
    with pytest.raises(StepTimeoutError, match=r"step 1: .*coord/0 \(tick\)"):
        s.run()


def test_an_error_in_the_callback_is_raised_in_the_main_thread_and_stops_stepping() -> None:
    calls: list[int] = []

    def advance(tick: Tick) -> bool:
        calls.append(tick.k)
        if tick.k == 1:
            raise GridswarmError("state became non-finite at step 1")
        return True

    s, _ = stepper(3, advance)
    t, raised = run_in_thread(s)
    wait_armed(s)
    for k in (0, 1, 2):
        s.offer(Tick(k))
    t.join(2)
    assert [type(e) for e in raised] == [GridswarmError] and calls == [0, 1]


@pytest.mark.parametrize("how", ["abort()", "ABORT tick"])
def test_abort_wakes_the_main_thread(how: str) -> None:
    s, _ = stepper(100)
    t, raised = run_in_thread(s)
    wait_armed(s)
    s.offer(Tick(0))
    s.abort() if how == "abort()" else s.offer(ABORT)
    t.join(2)
    assert not t.is_alive() and [type(e) for e in raised] == [CoordinatorAborted]
