"""The real firmware (avr-g++ build of hardware/firmware/tcl_leds) in simavr: the three phases of the thesis's
LED run read off the pin traces (Figures 3.24–3.26), and the serial commands it obeys.

Tolerances: random phase — the four frequencies spread by more than 15 % of their mean (the firmware draws them
±20 % around 0.686 Hz, one per quarter band); synchronized — frequencies within 0.5 % of each other and within 1 %
of the random phase's mean (consensus (3.14) keeps the mean), phase leads within 0.05 rad of 0; de-synchronized —
LED i leads LED 0 by i·π/2 within 0.05 rad. 0.05 rad is 12 ms at 0.68 Hz: three of the firmware's 4 ms steps.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from gridswarm.hardware.build import Artifacts, build, firmware_size
from gridswarm.hardware.led_board import Board
from gridswarm.hardware.protocol import AckStatus, Mode, Param, encode_set
from gridswarm.hardware.simavr import SimBoard, phase_lead, read_trace

pytestmark = pytest.mark.timeout(120)
TOL_RAD = 0.05


def circular_gap(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


@pytest.fixture(scope="module")
def artifacts() -> Artifacts:
    return build()


def test_firmware_fits_an_uno(artifacts: Artifacts) -> None:
    size = firmware_size(artifacts.elf)
    assert size["flash"] < 32256 and size["ram"] < 2048 - 512  # the bootloader's limit; room left for the stack
    assert artifacts.hex.read_text().startswith(":")


def test_pin_traces_show_random_synchronized_desynchronized(artifacts: Artifacts, tmp_path) -> None:
    trace = tmp_path / "pins.txt"
    with SimBoard(trace=trace, duration=18.0, fast=True, artifacts=artifacts) as board:
        assert board.wait(90) == pytest.approx(18.0, abs=1e-3)
    pins = read_trace(trace)

    random_f = np.array([p.frequency(0.3, 6.25) for p in pins])  # the thesis's timeline: random until 6.25 s
    assert np.ptp(random_f) / random_f.mean() > 0.15, random_f

    sync_f = np.array([p.frequency(8.5, 12.0) for p in pins])  # synchronized from 6.25 s; settled by 8.5 s
    assert np.ptp(sync_f) / sync_f.mean() < 0.005, sync_f
    assert sync_f.mean() == pytest.approx(random_f.mean(), rel=0.01)
    for p in pins[1:]:
        assert circular_gap(phase_lead(pins[0], p, 8.5, 12.0), 0.0) < TOL_RAD

    for i, p in enumerate(pins[1:], start=1):  # de-synchronized from 12 s with α = π/2
        assert circular_gap(phase_lead(pins[0], p, 12.5, 18.0), i * math.pi / 2) < TOL_RAD, i

    duty = [p.duty(p.rising(12.5)[0], p.rising(12.5)[-1]) for p in pins]  # whole cycles
    assert duty == pytest.approx([0.429] * 4, abs=0.03)  # Table 3.1's 42.9 % through the bias s0 of (3.15)


def wait_uptime(board: Board, after_ms: int, deadline: float):
    """The first report at least ``after_ms`` of board uptime later than now."""
    start = board.wait_report(10)
    assert start is not None
    while time.monotonic() < deadline:
        last = board.latest(1.0)
        if last is not None and last.uptime_ms - start.uptime_ms >= after_ms:
            return start, last
        time.sleep(0.05)
    raise AssertionError("the board stopped reporting")


def test_commands_change_the_board(artifacts: Artifacts) -> None:
    with SimBoard(artifacts=artifacts) as sim, Board(sim.pty) as board:
        assert board.wait_report(20) is not None and board.hello is not None
        assert board.hello.pins == (8, 9, 10, 11) and len(board.hello.f_natural) == 4
        board.set({Param.ALPHA: 1.0, Param.MODE: float(Mode.DESYNCHRONIZED), Param.SCALE: 4.0})
        board.set({Param.ALPHA: 100.0})  # out of range: refused, α stays 1.0
        board.link.send(encode_set(1, 99, 1.0))  # type: ignore[arg-type]  # an unknown parameter
        board.link.send(b"\x05\x01\x02\x03\x04\x00")  # a frame with a wrong checksum
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(board.acks.values()) < 5:
            time.sleep(0.05)
        assert board.acks == {AckStatus.OK.name: 3, AckStatus.RANGE.name: 1, AckStatus.UNKNOWN.name: 1}
        assert board.desired[Param.ALPHA] == pytest.approx(1.0)  # the refused value is not asked for again
        first, last = wait_uptime(board, 1000, deadline)
        assert last.alpha == pytest.approx(1.0) and last.effective == Mode.DESYNCHRONIZED and last.rx_bad >= 1
        rate = (last.t_board - first.t_board) / ((last.uptime_ms - first.uptime_ms) / 1000)
        assert rate == pytest.approx(4.0, rel=0.02)  # board seconds per (simulated) wall second
        f = np.array([led.f for led in last.leds])
        phase = np.array([led.phase for led in last.leds])
        assert f == pytest.approx(np.full(4, f.mean()), rel=1e-4)  # 4 board s of consensus at W·N = 4/s
        for i in range(1, 4):  # the literal reading: LED i leads LED 0 by i·α
            assert circular_gap(phase[i] - phase[0], i * 1.0) < 0.02

        board.set({Param.READING: 1.0, Param.MODE: float(Mode.SYNCHRONIZED)})  # the integrated reading
        _, last = wait_uptime(board, 500, deadline)
        phase = np.array([led.phase for led in last.leds])
        assert last.reading == 1 and last.effective == Mode.SYNCHRONIZED
        # locked frequencies keep the phase offsets they had: synchronized in frequency, not in phase
        assert max(circular_gap(phase[i], phase[0]) for i in range(1, 4)) > 0.1
