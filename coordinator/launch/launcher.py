"""The launcher: one scenario, every agent its own OS process, plus the coordinator and the recorder.

``launch`` resolves the scenario (overrides, mode, a unique run id, a free loopback rendezvous), writes it to
``OUT/scenario.toml`` for the children, starts them, and supervises: a child that exits badly fails the run
with its stderr tail; SIGINT stops everyone — agents and coordinator first, the recorder last so the file
holds the tail — and no process is left behind.
"""

from __future__ import annotations

import contextlib
import json
import secrets
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import tomli_w

from gridswarm.bus import free_tcp_endpoint
from gridswarm.config.environ import EnvConfig, child_environ
from gridswarm.config.scenario import BusConfig, Mode, Scenario, apply_override, load_scenario, scenario_to_dict
from gridswarm.coordinator.disk import disk_of, find, free_bytes
from gridswarm.coordinator.launch.capacity import check as check_capacity
from gridswarm.coordinator.launch.children import (
    Child,
    gridswarm_command,
    signal_group,
    wait_all,
    wait_file,
    wait_listening,
)
from gridswarm.coordinator.launch.faults import Faults
from gridswarm.coordinator.utility.summary import save_summary
from gridswarm.errors import CoordinatorAborted, GridswarmError, ProcessFailedError, RunAborted
from gridswarm.lifeline import launched_environ
from gridswarm.plan import ProcessPlan

if TYPE_CHECKING:
    from gridswarm.coordinator.net.plan import RealNetwork

GRACE_S = 5.0
COORDINATOR_END_S = 10.0  # at most this long for the coordinator to end a run by itself once a child failed
FULL_DISK_BYTES = 64 * 1024  # less free than this on the run's disk, and a child's failure is put down to it


def new_run_id(name: str) -> str:
    return f"{name}-{datetime.now(UTC):%Y%m%dT%H%M%S}-{secrets.token_hex(2)}"


def resolve(path: str | Path, mode: Mode | None, overrides: list[str] | None) -> Scenario:
    """The scenario as this run executes it: overrides, mode, unique run id, a free rendezvous port."""
    chose_endpoint = any(o.startswith("bus.rendezvous") for o in overrides or [])
    return resolve_loaded(load_scenario(path, overrides), mode, chose_endpoint)


def resolve_loaded(base: Scenario, mode: Mode | None, chose_endpoint: bool = False) -> Scenario:
    """`resolve` of a scenario already loaded; ``chose_endpoint``: its overrides set ``bus.rendezvous``."""
    data = scenario_to_dict(base)
    if mode is not None:
        apply_override(data, f"run.mode={mode}")
    apply_override(data, f"run.name={new_run_id(base.run.name)}")
    if data["net"]["mode"] == "real" or data["security"]["transport"] != "none":
        # a router star: one TCP uplink per agent process, and one gate that checks logins and access
        data["bus"]["mode"] = "client"
    if base.bus.rendezvous == BusConfig().rendezvous and not chose_endpoint:
        data["bus"]["rendezvous"] = free_tcp_endpoint()  # several runs may share a machine
    text = tomli_w.dumps(_without_none(data))
    from gridswarm.config.scenario import scenario_from_dict

    return scenario_from_dict(data, source=base.source, text=text)


def _without_none(node: Any) -> Any:
    if isinstance(node, dict):
        return {k: _without_none(v) for k, v in node.items() if v is not None}
    if isinstance(node, list):
        return [_without_none(v) for v in node]
    return node


class Swarm:
    """The children of one distributed run."""

    def __init__(self, scenario: Scenario, out: Path, net: RealNetwork | None = None,
                 view: list[str] | None = None, on_time: Callable[[float], None] | None = None) -> None:
        self.scenario = scenario
        self.out = out
        self.net = net  # --net real: every child runs in its network namespace
        self.view = view  # `gridswarm view` sink arguments (--spawn, --save FILE …); None: no live viewer
        self.on_time = on_time  # told the simulated time from the supervision loop (progress); None: nobody asks
        self.children: list[Child] = []
        self.faults = Faults(self)  # respawns (on_agent_lost = "restart") and faults.schedule
        self.failed: dict[str, int] = {}  # children that exited badly and were not respawned: their exit codes
        (out / "logs").mkdir(parents=True, exist_ok=True)
        self.scenario_file = out / "scenario.toml"
        self.scenario_file.write_text(scenario.text)

    def spawn(self, name: str, *args: str, again: bool = False) -> Child:
        """Start a child; ``again``: it replaces a process of the same name, whose log it continues."""
        log_path = self.out / "logs" / f"{name.replace('/', '-')}.log"
        log = log_path.open("ab" if again else "wb")
        # GRIDSWARM_* are already in the resolved scenario file; applied again they would undo its unique run id.
        env = {**launched_environ(child_environ()), "PYTHONUNBUFFERED": "1"}
        # A new session: the launcher alone decides when and how its children are signalled; should it die
        # without doing so, each child leaves by itself (gridswarm.lifeline).
        command = gridswarm_command(*args) if self.net is None else self.net.wrap(gridswarm_command(*args))
        proc = subprocess.Popen(
            command, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
            start_new_session=True,
        )
        child = Child(name, proc, log_path, log, args)
        self.children.append(child)
        return child

    def start(self) -> None:
        sc, scen = self.scenario, str(self.scenario_file)
        if sc.bus.mode == "client" and EnvConfig.from_environ().router is None:  # else GRIDSWARM_ROUTER runs one
            router = self.spawn("router", "router", "--scenario", scen)
            probe = self.net.probe if self.net is not None else None  # the router listens inside the hub namespace
            wait_listening(router, sc.bus.rendezvous, sc.timing.join_timeout_s, probe)  # clients fail without it
        if self.view is not None:  # first, so it hears step 0; no participant: the run never waits for it
            ready = self.out / "viewer.ready"
            ready.unlink(missing_ok=True)  # left by an earlier run into the same folder
            viewer = self.spawn("viewer", "view", "--scenario", scen, "--ready-file", str(ready), "--until-end",
                                *self.view)
            wait_file(viewer, ready, sc.timing.join_timeout_s)
            if url := json.loads(ready.read_text()).get("web_url"):
                print(f"web viewer: {url} (until the run ends; `gridswarm replay OUT/run.mcap --web` after)",
                      file=sys.stderr, flush=True)
        self.faults.start(watch=self.on_time is not None)  # its observer hears the coordinator from the start
        self.spawn("coordinator", "coordinator", "--scenario", scen, "--out", str(self.out))
        if sc.record.enabled:
            self.spawn("recorder", "record", "--scenario", scen, "--out", str(self.out))
        if sc.attack:  # before the agents, so the attacker hears the run from its start
            from gridswarm.coordinator.launch.attacks import start_attackers

            start_attackers(self)
        for process in ProcessPlan.of(sc).processes:
            ids = [arg for a in process.ids for arg in ("--id", a)]
            if process.bridge is not None:
                command = sc.launch.bridges[process.bridge].command
                self.spawn(f"bridge-{process.bridge + 1}", *command, "--scenario", scen, *ids)
            else:
                self.spawn(process.name, "agent", "--scenario", scen, *ids)

    def supervise(self, timeout_s: float) -> None:
        """Until the coordinator, the recorder and every agent exit 0; the first bad exit fails the run — once
        the coordinator, which sees the loss too, has ended the run and written its summary. With
        ``faults.on_agent_lost = "continue"`` a failed agent, or the recorder, is left behind (the coordinator
        goes on without it), and once the coordinator and the recorder are done, agents that do not exit (a
        frozen one) are stopped by `stop`."""
        deadline = time.monotonic() + timeout_s
        waited = [c for c in self.children if c.name not in ("router", "viewer")]  # a viewer never fails a run
        tolerate = self.scenario.faults.on_agent_lost == "continue"
        core = [c for c in waited if c.name in ("coordinator", "recorder")]
        core_done_at: float | None = None
        while True:
            self.faults.poll()  # scheduled faults that are due
            if self.on_time is not None and (t := self.faults.now()) is not None:
                self.on_time(t)
            if (pace := self.faults.pace()) is not None:
                print(pace_line(pace), file=sys.stderr, flush=True)
            for child in list(waited):
                code = child.proc.poll()
                if code is not None and code != 0:
                    if child not in core and (again := self.faults.respawn(child, code)) is not None:
                        waited[waited.index(child)] = again  # on_agent_lost = "restart"
                        continue
                    self.failed[child.name] = code
                    if tolerate and child.name != "coordinator":
                        without = "recording" if child.name == "recorder" else "it"
                        print(f"{child.name} exited with code {code}; the run continues without {without}",
                              file=sys.stderr)
                        waited.remove(child)
                        core = [c for c in core if c is not child]
                        continue
                    self._let_coordinator_end()
                    run_id = self.scenario.run.name
                    raise (failed_on_full_disk(child.name, code, self.out, run_id)
                           or coordinator_abort(child.name, code, self.out, run_id)
                           or ProcessFailedError(child.name, code, child.tail()))
            if all(c.proc.poll() == 0 for c in waited):
                return
            if all(c.proc.poll() == 0 for c in core):
                core_done_at = core_done_at or time.monotonic()
                if time.monotonic() - core_done_at > GRACE_S:
                    stuck = [c.name for c in waited if c.proc.poll() is None]
                    if tolerate or self.faults.restart:  # frozen, or respawned too late for the run
                        print(f"stopping agents that did not exit: {', '.join(stuck)}", file=sys.stderr)
                        return
                    raise RunAborted(f"the run ended but these did not exit: {', '.join(stuck)}")
            if time.monotonic() > deadline:
                raise RunAborted(f"the run did not end within {timeout_s:g} s")
            time.sleep(0.05)

    def _let_coordinator_end(self) -> None:
        """A child failed: the coordinator sees its loss too, aborts, gathers the agents' last reports and writes
        the summary with the real reason — given the time for it, before `stop` would interrupt it."""
        for c in self.children:
            if c.name == "coordinator":
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(timeout=min(COORDINATOR_END_S, self.scenario.timing.end_timeout_s))

    def finish_viewer(self) -> None:
        """A viewer ends by itself once it has seen the run's end; it gets the end timeout to do so."""
        for c in self.children:
            if c.name == "viewer":
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(timeout=self.scenario.timing.end_timeout_s)
                if c.proc.returncode:  # it never fails the run, but it is not silent either
                    print(f"the viewer exited with code {c.proc.returncode}: {c.tail().strip()[-300:]}",
                          file=sys.stderr, flush=True)

    def stop(self) -> None:
        """SIGINT to agents and coordinator, then the recorder, the viewer, the router; SIGKILL whatever lingers."""
        self.faults.close()  # a frozen process takes no SIGINT
        order = [
            [c for c in self.children if c.name not in ("recorder", "router", "viewer")],
            [c for c in self.children if c.name == "recorder"],
            [c for c in self.children if c.name == "viewer"],
            [c for c in self.children if c.name == "router"],
        ]
        for group in order:
            alive = [c for c in group if c.proc.poll() is None]
            for c in alive:
                signal_group(c.proc, signal.SIGINT)
            wait_all(alive, GRACE_S)
            for c in alive:
                if c.proc.poll() is None:
                    signal_group(c.proc, signal.SIGKILL)
            wait_all(alive, GRACE_S)
        for c in self.children:
            c.log.close()


def pace_line(pace: dict[str, Any]) -> str:
    """One line, live, on how a real-time swarm keeps its schedule (a ``coord.pace`` body)."""
    if not pace["late"]:
        return "real time caught up: every agent publishes on schedule again"
    return (f"real time is slipping: {pace['late']} of {pace['agents']} agents publish more than a step late, the "
            f"worst {pace['worst_lag_s']:.2f} s (the run stops at timing.max_lag_s = {pace['max_lag_s']:g} s)")


def with_new_credentials(scenario: Scenario, path: Path) -> Scenario:
    """Generate this run's keys (one per agent and for the coordinator) and point the scenario at them."""
    from gridswarm.config.scenario import scenario_from_dict
    from gridswarm.participants import expected_participants
    from gridswarm.security.auth import Credentials

    Credentials.generate(expected_participants(scenario)).save(path)
    if scenario.security.transport == "tls":
        from gridswarm.security.tls import issue_for_run

        issue_for_run(scenario, path)  # a CA and a certificate per session, beside the credentials
    data = scenario_to_dict(scenario)
    data["security"]["credentials"] = str(path.resolve())
    return scenario_from_dict(data, source=scenario.source, text=tomli_w.dumps(_without_none(data)))


def merge_recorder_report(out: Path, run_id: str, swarm: Swarm | None = None) -> dict[str, Any]:
    """The coordinator's summary with the recorder's report in it, wherever each was written (a full disk sends
    them elsewhere, `gridswarm.coordinator.disk`), and with what only the launcher knows (``swarm``): its
    processes, faults, a recorder it lost, and a lost agent's pid and states on record; saved back whole."""
    summary_path = find(out / "summary.json", run_id)
    if summary_path is None:
        raise GridswarmError(f"the coordinator wrote no {out / 'summary.json'}")
    summary = json.loads(summary_path.read_text())
    if (rec_path := find(out / "recorder.json", run_id)) is not None:
        summary["recorder"] = json.loads(rec_path.read_text())
    if swarm is not None:
        summary["processes"] = {c.name: c.proc.pid for c in swarm.children}
        summary["faults"] = swarm.faults.report()  # respawned processes, scheduled faults as they fired
        if "recorder" in swarm.failed:  # killed: it wrote no report, and the recording stops where it died
            summary["recorder"] = {**summary.get("recorder", {}), "state": "lost",
                                   "exit_code": swarm.failed["recorder"]}
        _without_reports(summary, swarm)
    save_summary(out, summary)
    return summary


def _without_reports(summary: dict[str, Any], swarm: Swarm) -> None:
    """Agents that sent no closing report (lost, missing): their process's pid, and the states the recording
    holds from them (``published_from``: "recording") in place of the report's counts."""
    heard = summary.get("recorder", {}).get("by_source", {})
    pids = {c.args[i + 1]: c.proc.pid for c in swarm.children for i, arg in enumerate(c.args[:-1]) if arg == "--id"}
    for row in summary["agents"]:
        if row["state"] in ("lost", "missing"):
            row["pid"] = row["pid"] or pids.get(row["id"])
            if row["id"] in heard:
                row["published"], row["published_from"] = heard[row["id"]], "recording"


def coordinator_abort(name: str, code: int | None, out: Path, run_id: str) -> RunAborted | None:
    """The coordinator aborted the run — it exited badly, an agent stopped for its abort (`CoordinatorAborted`'s
    exit code), or the recorder failed and told the coordinator why (a killed one did not: its exit is the
    error): the error is the coordinator's reason from its summary, one line — else None."""
    if name not in ("coordinator", "recorder") and code != CoordinatorAborted.exit_code:
        return None
    where = find(out / "summary.json", run_id)
    with contextlib.suppress(OSError, ValueError):
        if where is not None and (reason := json.loads(where.read_text()).get("reason")):
            reason = reason.removeprefix("run aborted: ")
            if name != "recorder" or reason.startswith("recorder failed:"):
                return RunAborted(f"{reason} (summary: {where})")
    return None


def failed_on_full_disk(name: str, code: int | None, out: Path, run_id: str) -> RunAborted | None:
    """A child that exits badly while the run's disk is full most likely died of it (a log line it could not
    write, a file): the error says so, and where the summary went — else None."""
    try:
        if free_bytes(out) >= FULL_DISK_BYTES:
            return None
    except OSError:
        return None
    where = find(out / "summary.json", run_id)
    return RunAborted(f"{name} exited with code {code} while {disk_of(out)} is full: the run's logs and files "
                      "need room there; " + (f"the summary is in {where}" if where else "no summary was written"))


def launch(scenario: Scenario, out: Path, timeout_s: float = 600.0, view: list[str] | None = None,
           on_time: Callable[[float], None] | None = None) -> dict[str, Any]:
    """Run a resolved scenario in its mode; returns the summary (also in ``out/summary.json``). ``on_time`` is told
    the simulated time (s) as the run advances, for a progress bar.

    ``view``: `gridswarm view` sink arguments (``--spawn``, ``--save FILE`` …) to watch the run live. An engine
    run has no bus to watch, so its recording is replayed into the same sinks once it is written.
    """
    out.mkdir(parents=True, exist_ok=True)
    if scenario.attack:
        from gridswarm.coordinator.launch.attacks import check_attacks

        check_attacks(scenario)
    secured = scenario.security.hmac or scenario.security.transport != "none"
    if secured and scenario.security.credentials is None:
        scenario = with_new_credentials(scenario, out / "credentials.json")
    if scenario.mode == "engine":
        if scenario.net.mode == "real":
            raise GridswarmError("--net real needs agent processes: use --mode lockstep or realtime")
        from gridswarm.coordinator.launch.engine import run_engine

        (out / "scenario.toml").write_text(scenario.text)
        summary = run_engine(scenario, out, on_time)
        if view is not None:
            subprocess.run(gridswarm_command("replay", str(out / "run.mcap"), *view), check=False)
        return summary
    check_capacity(scenario, out)  # before any process starts: a swarm too large is refused, not left to fail
    net: contextlib.AbstractContextManager[RealNetwork | None] = contextlib.nullcontext()
    if scenario.net.mode == "real":
        from gridswarm.coordinator.net.plan import real_network

        net = real_network(scenario, out)  # torn down on every exit, SIGINT included
    with net as network:
        swarm = Swarm(scenario, out, network, view, on_time)
        try:
            swarm.start()
            swarm.supervise(timeout_s)
            swarm.finish_viewer()
        except BaseException:
            swarm.stop()
            with contextlib.suppress(GridswarmError, OSError, ValueError):  # a failed run's summary, completed
                merge_recorder_report(out, scenario.run.name, swarm)
            raise
        swarm.stop()
    summary = merge_recorder_report(out, scenario.run.name, swarm)
    if scenario.attack:  # the attacker's counts, the receivers' detections, the recording's audit
        from gridswarm.coordinator.launch.attacks import merge_attacks

        summary = merge_attacks(out, summary)
    if network is not None:
        summary["net"] = network.report  # plan, IP drops and TCP retransmissions per namespace, relay holds
    save_summary(out, summary)
    return summary
