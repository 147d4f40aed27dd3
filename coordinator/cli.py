"""The ``gridswarm`` command line (typer). Heavy imports stay inside commands so agent processes start fast."""

from __future__ import annotations

import contextlib
import json
import sys
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.errors import GridswarmError

app = typer.Typer(
    help="gridswarm: multi-agent networked control over Eclipse Zenoh — one OS process per device agent.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

ScenarioOpt = Annotated[
    Path | None,
    typer.Option("--scenario", "-s", help="scenario TOML file (default: $GRIDSWARM_SCENARIO)", dir_okay=False),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="override a scenario value: dotted.key=value (TOML syntax), repeatable"),
]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="output folder for run.mcap and summary.json (default: $GRIDSWARM_OUT)"),
]


def _fail(exc: BaseException, code: int = 1) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code)


@app.command()
def run(
    scenario: Annotated[
        Path | None, typer.Argument(help="scenario TOML file (default: $GRIDSWARM_SCENARIO)", dir_okay=False)
    ] = None,
    mode: Annotated[str | None, typer.Option(help="engine | lockstep | realtime (default: the scenario's)")] = None,
    out: OutOpt = None,
    set_: SetOpt = None,
    timeout: Annotated[float, typer.Option(help="fail a run that has not ended after this many wall seconds")] = 600,
    net: Annotated[str | None, typer.Option(help="none | emulated | real (default: the scenario's net.mode)")] = None,
    view: Annotated[bool, typer.Option("--view", help="watch the run live in the Rerun viewer (spawned)")] = False,
    save_rrd: Annotated[bool, typer.Option("--save-rrd", help="save the live view as OUT/run.rrd")] = False,
) -> None:
    """Run a scenario: every agent as its own OS process (or in-process with --mode engine)."""
    from gridswarm.config.environ import out_dir, scenario_args
    from gridswarm.coordinator.launch.launcher import launch, merge_recorder_report, resolve
    from gridswarm.coordinator.report.summary_table import print_summary

    if net is not None:
        set_ = [*(set_ or []), f"net.mode={net}"]
    try:
        out = out_dir(out, Path("gridswarm-run"))
        path, overrides = scenario_args(scenario, set_)
        resolved = resolve(path, mode, overrides)  # type: ignore[arg-type]
        sinks = (["--spawn"] if view else []) + (["--save", str(out / "run.rrd")] if save_rrd else [])
        summary = launch(resolved, out, timeout, view=sinks or None)
    except KeyboardInterrupt:
        with contextlib.suppress(GridswarmError):
            merge_recorder_report(out or Path("gridswarm-run"))
        typer.echo("interrupted; every process stopped", err=True)
        raise typer.Exit(130) from None
    except GridswarmError as exc:
        _fail(exc)
    print_summary(summary, out)


@app.command()
def demo(
    out: OutOpt = None,
    mode: Annotated[str, typer.Option(help="engine | lockstep | realtime")] = "lockstep",
    set_: SetOpt = None,
) -> None:
    """The main job on its embedded default: eight TCL agents following the utility's demand (thesis ch. 3), each its
    own process, Zenoh peer mode on loopback (no router)."""
    from gridswarm import scenarios
    from gridswarm.config.environ import out_dir

    demo_out = out_dir(out, Path("gridswarm-demo"))
    run(scenarios.path("ch3_load_following"), mode=mode, out=demo_out, set_=set_, timeout=300)


@app.command()
def agent(
    id_: Annotated[list[str], typer.Option(
        "--id", help="agent id, e.g. kuramoto/3, or kuramoto/auto to claim a free one from the coordinator; "
                     "repeat for a shard host")],
    scenario: ScenarioOpt = None,
    set_: SetOpt = None,
) -> None:
    """Run device agents in this process (normally started by `gridswarm run`): one, or several as a shard."""
    from gridswarm.claims import claimed_ids
    from gridswarm.config.environ import load
    from gridswarm.runtime.agent import run_agent

    try:
        sc = load(scenario, set_)
        with claimed_ids(sc, id_) as ids:  # leases held until the agents are done
            bodies = run_agent(sc, ids)
    except GridswarmError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None
    for agent_id, body in zip(ids, bodies, strict=True):
        typer.echo(json.dumps({"id": agent_id, **{k: body[k] for k in ("state", "published", "received", "overruns")}}))


@app.command()
def coordinator(
    scenario: ScenarioOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder for summary.json (default: $GRIDSWARM_OUT)")]
    = None,
    set_: SetOpt = None,
) -> None:
    """Run the coordinator: discover agents, announce, drive the clock, gather the summary."""
    from gridswarm.config.environ import load, out_dir
    from gridswarm.coordinator.utility.driver import run_coordinator

    try:
        run_coordinator(load(scenario, set_), out_dir(out, None))
    except GridswarmError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None


@app.command()
def record(scenario: ScenarioOpt = None, out: OutOpt = None, set_: SetOpt = None) -> None:
    """Record every message of a run into OUT/run.mcap (survives SIGINT/SIGTERM with a complete file)."""
    from gridswarm.config.environ import load, out_dir
    from gridswarm.coordinator.record.process import run_recorder

    try:
        report = run_recorder(load(scenario, set_), out_dir(out, Path("gridswarm-run")))
    except GridswarmError as exc:
        _fail(exc)
    typer.echo(json.dumps(report))


@app.command()
def router(
    scenario: Annotated[Path | None, typer.Option("--scenario", "-s", help="take bus settings from a scenario")] = None,
    listen: Annotated[list[str] | None, typer.Option(help="endpoint to listen on, repeatable")] = None,
    set_: SetOpt = None,
) -> None:
    """Run a Zenoh router (zenoh-python in router mode) for client-mode agents and many hosts."""
    from gridswarm.config.scenario import BusConfig, load_scenario
    from gridswarm.coordinator.router import run_router

    sc = load_scenario(scenario, set_) if scenario else None
    bus = sc.bus if sc else BusConfig()
    if listen:
        bus = bus.model_copy(update={"listen": listen})
    try:
        guard = None
        if sc is not None and sc.security.transport != "none":
            from gridswarm.security.auth import router_auth

            guard = router_auth(sc)  # the run's logins and its access control
        run_router(bus, guard=guard)
    except GridswarmError as exc:
        _fail(exc)


# Commands of the other parts register themselves: a module listed here defines ``register(app)`` and keeps
# its heavy imports inside its commands (every agent process starts through this CLI). Listed by name, so the
# coordinator does not import the hardware layer; a listed module that is missing is a broken install, said
# at once rather than a command that silently is not there.
COMMAND_MODULES = (
    "gridswarm.coordinator.thesis.cli",
    "gridswarm.coordinator.sweep.cli",
    "gridswarm.coordinator.record.cli",
    "gridswarm.coordinator.view.cli",
    "gridswarm.coordinator.replay.cli",
    "gridswarm.coordinator.report.cli",
    "gridswarm.coordinator.net.cli",
    "gridswarm.coordinator.compose.cli",
    "gridswarm.coordinator.attack.cli",
    "gridswarm.hardware.cli",
)


def _register_commands() -> None:
    import importlib

    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            raise SystemExit(f"gridswarm is installed without its command module {name} ({exc}); reinstall it") \
                from None
        module.register(app)


_register_commands()


def main() -> None:
    from gridswarm.extras import missing_extra

    try:
        app()
    except GridswarmError as exc:  # pragma: no cover - typer already routes most
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)
    except ModuleNotFoundError as exc:  # an optional dependency: say which extra brings it, in one line
        if (hint := missing_extra(exc)) is None:
            raise
        print(f"error: {hint}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
