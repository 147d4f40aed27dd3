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
from gridswarm.coordinator.launch.children import (
    Child,
    gridswarm_command,
    signal_group,
    wait_all,
    wait_file,
    wait_listening,
)
from gridswarm.coordinator.launch.faults import Faults
from gridswarm.errors import GridswarmError, ProcessFailedError, RunAborted
from gridswarm.plan import ProcessPlan

if TYPE_CHECKING:
    from gridswarm.coordinator.net.plan import RealNetwork

GRACE_S = 5.0


def new_run_id(name: str) -> str:
    return f"{name}-{datetime.now(UTC):%Y%m%dT%H%M%S}-{secrets.token_hex(2)}"


def resolve(path: str | Path, mode: Mode | None, overrides: list[str] | None) -> Scenario:
    """The scenario as this run executes it: overrides, mode, unique run id, a free rendezvous port."""
    base = load_scenario(path, overrides)
    data = scenario_to_dict(base)
    if mode is not None:
        apply_override(data, f"run.mode={mode}")
    apply_override(data, f"run.name={new_run_id(base.run.name)}")
    if data["net"]["mode"] == "real" or data["security"]["transport"] != "none":
        # a router star: one TCP uplink per agent process, and one gate that checks logins and access
        data["bus"]["mode"] = "client"
    chose_endpoint = any(o.startswith("bus.rendezvous") for o in overrides or [])
    if base.bus.rendezvous == BusConfig().rendezvous and not chose_endpoint:
        data["bus"]["rendezvous"] = free_tcp_endpoint()  # several runs may share a machine
    text = tomli_w.dumps(_without_none(data))
    from gridswarm.config.scenario import scenario_from_dict

    return scenario_from_dict(data, source=str(path), text=text)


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
        (out / "logs").mkdir(parents=True, exist_ok=True)
        self.scenario_file = out / "scenario.toml"
        self.scenario_file.write_text(scenario.text)

    def spawn(self, name: str, *args: str, again: bool = False) -> Child:
        """Start a child; ``again``: it replaces a process of the same name, whose log it continues."""
        log_path = self.out / "logs" / f"{name.replace('/', '-')}.log"
        log = log_path.open("ab" if again else "wb")
        # GRIDSWARM_* are already in the resolved scenario file; applied again they would undo its unique run id.
        env = {**child_environ(), "PYTHONUNBUFFERED": "1"}
        # A new session: the launcher alone decides when and how its children are signalled.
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
            viewer = self.spawn("viewer", "view", "--scenario", scen, "--ready-file", str(ready), *self.view)
            wait_file(viewer, ready, sc.timing.join_timeout_s)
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
        """Until the coordinator, the recorder and every agent exit 0; the first bad exit fails the run. With
        ``faults.on_agent_lost = "continue"`` a failed agent is left behind, and once the coordinator and the
        recorder are done, agents that do not exit (a frozen one) are stopped by `stop`."""
        deadline = time.monotonic() + timeout_s
        waited = [c for c in self.children if c.name not in ("router", "viewer")]  # a viewer never fails a run
        tolerate = self.scenario.faults.on_agent_lost == "continue"
        core = [c for c in waited if c.name in ("coordinator", "recorder")]
        core_done_at: float | None = None
        while True:
            self.faults.poll()  # scheduled faults that are due
            if self.on_time is not None and (t := self.faults.now()) is not None:
                self.on_time(t)
            for child in list(waited):
                code = child.proc.poll()
                if code is not None and code != 0:
                    if child not in core and (again := self.faults.respawn(child, code)) is not None:
                        waited[waited.index(child)] = again  # on_agent_lost = "restart"
                        continue
                    if tolerate and child not in core:
                        print(f"{child.name} exited with code {code}; the run continues without it", file=sys.stderr)
                        waited.remove(child)
                        continue
                    raise ProcessFailedError(child.name, code, child.tail())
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

    def finish_viewer(self) -> None:
        """A viewer ends by itself once it has seen the run's end; it gets the end timeout to do so."""
        for c in self.children:
            if c.name == "viewer":
                with contextlib.suppress(subprocess.TimeoutExpired):
                    c.proc.wait(timeout=self.scenario.timing.end_timeout_s)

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


def merge_recorder_report(out: Path) -> dict[str, Any]:
    summary_path = out / "summary.json"
    if not summary_path.exists():
        raise GridswarmError(f"the coordinator wrote no {summary_path}")
    summary = json.loads(summary_path.read_text())
    rec_path = out / "recorder.json"
    if rec_path.exists():
        summary["recorder"] = json.loads(rec_path.read_text())
    summary_path.write_text(json.dumps(summary, indent=2))
    return summary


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
        finally:
            swarm.stop()
    summary = merge_recorder_report(out)
    if scenario.attack:  # the attacker's counts, the receivers' detections, the recording's audit
        from gridswarm.coordinator.launch.attacks import merge_attacks

        summary = merge_attacks(out, summary)
    summary["processes"] = {c.name: c.proc.pid for c in swarm.children}
    summary["faults"] = swarm.faults.report()  # respawned processes, scheduled faults as they fired
    if network is not None:
        summary["net"] = network.report  # plan, IP drops and TCP retransmissions per namespace, relay holds
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
