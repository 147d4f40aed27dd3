"""The Arduino bridge: the board's four LEDs as four TCL agents of a swarm (docs/architecture.md §1, ``arduino/1``).

Each LED is an agent of the scenario's TCL family with its own id (``tcl/1`` … by default), key
``gs/<run>/tcl/<id>/state``, liveliness token and message type (the family's ``tcl.state``), so the coordinator,
recorder and viewer treat the board like software TCLs. The bridge is a real-time participant built on
`gridswarm.runtime.agent.Agent`: the same declarations, handshake, clock and closing report; only the step differs —
instead of a model step it publishes the board's newest report (`tcl_bodies`) and sends the coordinator's
references down as SET commands (`board_values`).

Time: one board second stands for one hour of TCL time (``SIM_PER_BOARD_S``), so Table 3.1's 4.31 rad/h blinks
at 0.686 Hz; the board's time scale is set to ``speed / SIM_PER_BOARD_S`` so it keeps pace with the swarm.
While the port is down the LEDs' alive and ready tokens are withdrawn and nothing is published for them.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections.abc import Mapping, Sequence
from typing import Any

import zenoh

from gridswarm.agents.tcl.params import TclSettings
from gridswarm.config.scenario import Scenario
from gridswarm.errors import GridswarmError
from gridswarm.hardware.led_board import Board
from gridswarm.hardware.protocol import N_LED, Mode, Param, Report
from gridswarm.participants import Membership, SpeaksFor, expected_participants
from gridswarm.runtime.agent import Agent
from gridswarm.security.auth import transport_login

SIM_PER_BOARD_S = 3600.0  # simulated seconds per board second: a board second is a TCL hour
STALE_S = 0.5  # wall s: an older report is not published (a hung board publishes nothing)
TWO_PI = 2.0 * math.pi
STATE_FIELDS = ("T", "s", "phase", "f", "h")  # what the TCL family's ``state`` needs (agents/tcl/family.py)


def tcl_bodies(report: Report, sim_per_board_s: float = SIM_PER_BOARD_S) -> list[dict[str, float]]:
    """One board report → one TCL ``state`` body per LED, in the swarm's units.

    T °C, s ∈ {0, 1}, phase rad in [0, 2π) (the argument of sin in (3.15)), f Hz of simulated time (the board's
    Hz per board second over ``sim_per_board_s``), h = H(sin φ); plus where the sample came from on the board.
    """
    out = []
    for i, led in enumerate(report.leds):
        phase = led.phase % TWO_PI  # a float32 2π rounds above math's 2π
        body = {
            "T": led.T, "s": float(led.s), "phase": phase, "f": led.f / sim_per_board_s,
            "h": 1.0 if math.sin(phase) >= 0.0 else 0.0,
            "t_board": report.t_board, "uptime_ms": report.uptime_ms, "board_seq": report.seq,
            "mode": int(report.effective),
        }
        if math.isfinite(offset := report.offset(i)):
            body["offset"] = offset
        out.append(body)
    return out


def board_values(refs: Mapping[str, float], sim_per_board_s: float = SIM_PER_BOARD_S) -> dict[Param, float]:
    """The coordinator's references as board parameters: ``alpha`` rad, ``mode`` 0–3, ``W`` 1/s and ``f_mean``
    Hz of simulated time (the swarm's mean frequency, the board's consensus reference)."""
    out: dict[Param, float] = {}
    if "alpha" in refs:
        out[Param.ALPHA] = float(refs["alpha"])
    if "mode" in refs:
        out[Param.MODE] = float(refs["mode"])
    if "W" in refs:
        out[Param.W] = float(refs["W"]) * sim_per_board_s
    if refs.get("f_mean", 0.0) > 0.0:
        out[Param.F_REF] = float(refs["f_mean"]) * sim_per_board_s
    return out


class BoardMembership(Membership):
    """Membership whose tokens are withdrawn while the board is unplugged and declared again when it is back
    (one pair for the board when the plan has it as a bridge, else one per LED: every watcher sees all four go)."""

    def __init__(self, session: zenoh.Session, run: str, me: Sequence[str], expected: Sequence[str],
                 groups: SpeaksFor) -> None:
        super().__init__(session, run, me, expected, groups=groups)
        self._lock = threading.Lock()
        self._joined = False
        self._live = True

    def join(self, timeout_s: float) -> None:
        super().join(timeout_s)
        with self._lock:
            self._joined = True
            if not self._live:
                self.withdraw()

    def set_live(self, live: bool) -> None:
        with self._lock:
            if live == self._live:
                return
            self._live = live
            if not self._joined:
                return
            if live:
                self.restore()
            else:
                self.withdraw()


class BoardAgent(Agent):
    """The LEDs of one board as agents ``ids`` of the scenario (real-time mode only: the board keeps its own
    clock and cannot wait for a barrier)."""

    def __init__(self, session: zenoh.Session, scenario: Scenario, ids: Sequence[str], board: Board,
                 sim_per_board_s: float = SIM_PER_BOARD_S) -> None:
        if scenario.mode != "realtime":
            raise GridswarmError(f"the Arduino bridge runs in real time; run the scenario with --mode realtime "
                                 f"(it is {scenario.mode})")
        if len(ids) != N_LED:
            raise GridswarmError(f"the board has {N_LED} LEDs; give {N_LED} agent ids, not {len(ids)}")
        super().__init__(session, scenario, ids)
        state = self.family.channels.get("state")
        if state is None or any(f not in state.fields for f in STATE_FIELDS):
            raise GridswarmError(f"family {self.family.name!r} has no TCL state channel with {', '.join(STATE_FIELDS)}")
        self.state_type = state.name
        self.tables = {}  # the LEDs average among themselves on the board: no software neighbours
        self.board = board
        self.sim_per_board_s = sim_per_board_s
        self.stale_steps = 0
        board.set(self.initial_values())

    def initial_values(self) -> dict[Param, float]:
        """What the board holds before step 0: the swarm's pace, its phase reading and duty, its α, mode
        de-synchronized (consensus with offsets), then whatever the scenario's initial references say."""
        scale = self.scenario.run.speed / self.sim_per_board_s
        if not 0.01 <= scale <= 1000:
            raise GridswarmError(f"run.speed = {self.scenario.run.speed:g} makes the board's time scale {scale:g}; "
                                 f"it must lie in [0.01, 1000] (speed {0.01 * self.sim_per_board_s:g}"
                                 f"…{1000 * self.sim_per_board_s:g})")
        values = {Param.SCALE: scale, Param.MODE: float(Mode.DESYNCHRONIZED)}
        if "duty" in self.p:
            values[Param.DUTY] = float(self.p["duty"].mean())
        settings = self.pop.settings
        if isinstance(settings, TclSettings):
            values[Param.READING] = float(settings.integrated)
            values[Param.ALPHA] = settings.spacing
        return values | board_values(self.scenario.refs, self.sim_per_board_s)

    def __enter__(self) -> BoardAgent:
        super().__enter__()
        self.membership.close()  # the runtime's plain one: replaced by one that follows the port
        self.membership = BoardMembership(self.session, self.run, self.ids, expected_participants(self.scenario),
                                          self.speaks_for)
        self.membership.set_live(self.board.link.connected)
        self.board.link_listeners.append(self.membership.set_live)
        return self

    def __exit__(self, *exc: object) -> None:
        if self.membership.set_live in self.board.link_listeners:
            self.board.link_listeners.remove(self.membership.set_live)
        super().__exit__(*exc)

    def loop(self) -> None:
        """Per tick: references down to the board, the newest board report up as each LED's state."""
        dt = self.scenario.run.dt
        clock = self.clock
        assert clock is not None, "wait_for_run() first"
        for tick in clock:
            self.board.set(board_values(tick.refs, self.sim_per_board_s))
            report = self.board.latest(STALE_S)
            if report is None:
                self.stale_steps += 1
            else:
                for a, body in zip(self.ids, tcl_bodies(report, self.sim_per_board_s), strict=True):
                    self._put(a, "state", self.state_type, tick.k, tick.k * dt, body)
            self.steps_done = tick.k
            clock.done()

    def report(self, state: str) -> list[dict[str, Any]]:
        """The runtime's closing report, with the serial link's skipped frames among the dropped input."""
        self.drops.by_source["serial"].update(self.board.link.decoder.skipped)
        return super().report(state)


def run_bridge(scenario: Scenario, board: Board, ids: Sequence[str],
               sim_per_board_s: float = SIM_PER_BOARD_S) -> dict[str, Any]:
    """Program of the bridge in a swarm: wait for the board, join, run, report. Returns the board's stats and
    the agents' closing reports."""
    from gridswarm.bus import open_session

    if board.wait_report(scenario.timing.join_timeout_s) is None:
        raise GridswarmError(f"no report from the board on {board.link.port} within "
                             f"{scenario.timing.join_timeout_s:g} s ({board.link.last_error or 'port open, silent'})")
    login = transport_login(scenario, ids[0])  # the process's transport identity is its first agent's
    with (
        open_session(scenario.bus, login=login) as session,
        BoardAgent(session, scenario, ids, board, sim_per_board_s) as agent,
    ):
        statuses = agent.run_to_end()
        return {"board": board.stats(), "stale_steps": agent.stale_steps, "agents": statuses}


def monitor(board: Board, duration_s: float, every_s: float = 1.0) -> dict[str, Any]:
    """Without a swarm: print the board's newest report as a JSON line every ``every_s`` until ``duration_s``
    or SIGINT; returns its stats."""
    deadline = time.monotonic() + duration_s
    try:
        while time.monotonic() < deadline:
            time.sleep(min(every_s, max(0.0, deadline - time.monotonic())))
            report = board.latest(STALE_S)
            if report is not None:
                print(json.dumps({"seq": report.seq, "t_board": report.t_board, "mode": report.effective.name,
                                  "s": [led.s for led in report.leds], "f_hz": [led.f for led in report.leds],
                                  "T": [led.T for led in report.leds]}), flush=True)
    except KeyboardInterrupt:
        pass  # a clean stop: the stats still go out
    return board.stats()
