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

ScenarioOpt = Annotated[Path, typer.Option("--scenario", "-s", help="scenario TOML file", exists=True, dir_okay=False)]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", help="override a scenario value: dotted.key=value (TOML syntax), repeatable"),
]
OutOpt = Annotated[Path, typer.Option("--out", "-o", help="output folder for run.mcap and summary.json")]


def _fail(exc: BaseException, code: int = 1) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(code)


@app.command()
def run(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
    mode: Annotated[str | None, typer.Option(help="engine | lockstep | realtime (default: the scenario's)")] = None,
    out: OutOpt = Path("gridswarm-run"),
    set_: SetOpt = None,
    timeout: Annotated[float, typer.Option(help="fail a run that has not ended after this many wall seconds")] = 600,
) -> None:
    """Run a scenario: every agent as its own OS process (or in-process with --mode engine)."""
    from gridswarm.coordinator.launcher import launch, merge_recorder_report, resolve
    from gridswarm.coordinator.report import print_summary

    try:
        resolved = resolve(scenario, mode, set_)  # type: ignore[arg-type]
        summary = launch(resolved, out, timeout)
    except KeyboardInterrupt:
        with contextlib.suppress(GridswarmError):
            merge_recorder_report(out)
        typer.echo("interrupted; every process stopped", err=True)
        raise typer.Exit(130) from None
    except GridswarmError as exc:
        _fail(exc)
    print_summary(summary, out)


@app.command()
def demo(
    out: OutOpt = Path("gridswarm-demo"),
    mode: Annotated[str, typer.Option(help="engine | lockstep | realtime")] = "lockstep",
    set_: SetOpt = None,
) -> None:
    """The main job on its embedded default: a multi-process swarm on loopback (Zenoh peer mode, no router)."""
    from gridswarm import scenarios

    run(scenarios.path("demo"), mode=mode, out=out, set_=set_, timeout=300)


@app.command()
def agent(
    scenario: ScenarioOpt,
    id_: Annotated[list[str], typer.Option("--id", help="agent id, e.g. kuramoto/3; repeat for a shard host")],
    set_: SetOpt = None,
) -> None:
    """Run device agents in this process (normally started by `gridswarm run`): one, or several as a shard."""
    from gridswarm.config import load_scenario
    from gridswarm.runtime import run_agent

    try:
        bodies = run_agent(load_scenario(scenario, set_), id_)
    except GridswarmError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None
    for agent_id, body in zip(id_, bodies, strict=True):
        typer.echo(json.dumps({"id": agent_id, **{k: body[k] for k in ("state", "published", "received", "overruns")}}))


@app.command()
def coordinator(
    scenario: ScenarioOpt,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder for summary.json")] = None,
    set_: SetOpt = None,
) -> None:
    """Run the coordinator: discover agents, announce, drive the clock, gather the summary."""
    from gridswarm.config import load_scenario
    from gridswarm.coordinator.coordinator import run_coordinator

    try:
        run_coordinator(load_scenario(scenario, set_), out)
    except GridswarmError as exc:
        _fail(exc)
    except KeyboardInterrupt:
        raise typer.Exit(130) from None


@app.command()
def record(scenario: ScenarioOpt, out: OutOpt = Path("gridswarm-run"), set_: SetOpt = None) -> None:
    """Record every message of a run into OUT/run.mcap (survives SIGINT/SIGTERM with a complete file)."""
    from gridswarm.config import load_scenario
    from gridswarm.coordinator.record_node import run_recorder

    try:
        report = run_recorder(load_scenario(scenario, set_), out)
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
    from gridswarm.config import BusConfig, load_scenario
    from gridswarm.coordinator.router import run_router

    bus = load_scenario(scenario, set_).bus if scenario else BusConfig()
    if listen:
        bus = bus.model_copy(update={"listen": listen})
    try:
        run_router(bus)
    except GridswarmError as exc:
        _fail(exc)


# Commands of other parts register themselves: a module listed here defines ``register(app)`` and keeps its
# heavy imports inside its commands (every agent process starts through this CLI).
_PLUGINS = (
    "gridswarm.coordinator.cli_reproduce",
    "gridswarm.coordinator.cli_sweep",
    "gridswarm.coordinator.cli_tools",
    "gridswarm.coordinator.cli_view",
    "gridswarm.coordinator.cli_net",
    "gridswarm.coordinator.cli_compose",
    "gridswarm.hardware.cli_bridge",
)


def _register_plugins() -> None:
    import importlib
    import importlib.util

    for name in _PLUGINS:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(app)


_register_plugins()


def main() -> None:
    try:
        app()
    except GridswarmError as exc:  # pragma: no cover - typer already routes most
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()
