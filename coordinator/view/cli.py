"""``gridswarm view``: watch a run live in Rerun. Heavy imports stay inside the command.

The Rerun target options (--save, --web, --connect, --spawn, ports) are shared with ``gridswarm replay``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, NoReturn

import typer

from gridswarm.errors import GridswarmError

SaveOpt = Annotated[Path | None, typer.Option("--save", help="write a .rrd file (headless)")]
WebOpt = Annotated[bool, typer.Option("--web", help="serve the web viewer and print its URL")]
ConnectOpt = Annotated[str | None, typer.Option("--connect", help="a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy")]
SpawnOpt = Annotated[bool, typer.Option("--spawn", help="start the native viewer (the default if nothing else)")]
GrpcPortOpt = Annotated[int, typer.Option(help="Rerun gRPC port (--web, --spawn)")]
WebPortOpt = Annotated[int, typer.Option(help="HTTP port of the web viewer (--web)")]
BindOpt = Annotated[str, typer.Option("--bind", help="address the gRPC server listens on (--web); 0.0.0.0 in a "
                                                     "container, so a published port reaches it")]


def fail(exc: GridswarmError) -> NoReturn:
    """Hand the error to the command line's one error path (`gridswarm.coordinator.cli_errors`)."""
    raise exc


def rerun_target(save: Path | None, web: bool, connect: str | None, spawn: bool, grpc_port: int, web_port: int,
                 bind: str = "127.0.0.1"):
    from gridswarm.coordinator.view.rerun_sink import Target

    return Target(save=save, web=web, connect=connect, spawn=spawn, grpc_port=grpc_port, web_port=web_port,
                  bind=bind)


def view(
    scenario: Annotated[Path | None, typer.Option("--scenario", "-s", help="the run's scenario (OUT/scenario.toml)",
                                                  exists=True, dir_okay=False)] = None,
    run: Annotated[str | None, typer.Option(help="run id (default: the scenario's run.name)")] = None,
    family: Annotated[str | None, typer.Option(help="device family (default: the scenario's)")] = None,
    endpoint: Annotated[str | None, typer.Option(help="Zenoh endpoint to connect to (default: the rendezvous)")] = None,
    save: SaveOpt = None, web: WebOpt = False, connect: ConnectOpt = None, spawn: SpawnOpt = False,
    grpc_port: GrpcPortOpt = 9876, web_port: WebPortOpt = 9090, bind: BindOpt = "127.0.0.1",
    stay: Annotated[bool | None, typer.Option("--stay/--until-end", help="keep going after the run ends "
                                              "(default: stay with --web, end otherwise)")] = None,
    duration: Annotated[float | None, typer.Option(help="stop after this many wall seconds")] = None,
    flush_s: Annotated[float, typer.Option(help="send a batch to Rerun this often, s")] = 0.2,
    report: Annotated[Path | None, typer.Option(help="write the viewer's report (lag, backlog) as JSON")] = None,
    ready_file: Annotated[Path | None, typer.Option(help="written once subscribed, for whoever starts the run")] = None,
    wait_start: Annotated[float, typer.Option(help="give up on a run that shows no sign of life within this many "
                                                   "s (no coordinator, no recorder, no message)")] = 60.0,
) -> None:
    """Watch a run live: subscribe to gs/<run>/** and log to Rerun (native viewer, web viewer, or .rrd).
    Attached mid-run, it first shows the run so far (from the recorder), then goes live.

    \b
    Example:
      gridswarm view -s runs/k1/scenario.toml --web
    """
    from gridswarm.config.scenario import BusConfig, load_scenario
    from gridswarm.coordinator.view.convert import agent_order, family_fields
    from gridswarm.coordinator.view.live import run_viewer
    from gridswarm.coordinator.view.rerun_sink import Sink, ViewContext, blueprint
    from gridswarm.family import family as load_family

    try:
        sc = load_scenario(scenario) if scenario else None
        run_id = run or (sc.run.name if sc else None)
        fam = family or (sc.run.family if sc else None)
        if run_id is None or fam is None:
            raise GridswarmError("give --scenario, or both --run and --family")
        load_family(fam)  # registers its message types for decoding
        bus = sc.bus if sc else BusConfig()
        if endpoint:
            bus = bus.model_copy(update={"rendezvous": endpoint, "connect": [endpoint]})
        ids = sorted(load_family(fam).population(sc).ids, key=agent_order) if sc else []
        bp = blueprint(ViewContext(fam, ids, family_fields(fam)))
        with Sink(rerun_target(save, web, connect, spawn, grpc_port, web_port, bind), run_id, bp) as sink:
            if sink.web_url:
                typer.echo(f"web viewer: {sink.web_url}", err=True)
            out = run_viewer(bus, run_id, sink, until_end=not (web if stay is None else stay), duration_s=duration,
                             flush_s=flush_s, ready_file=ready_file, scenario=sc, wait_start_s=wait_start,
                             recording=scenario.parent / "run.mcap" if scenario else None)
    except GridswarmError as exc:
        fail(exc)
    text = json.dumps(out)
    if report:
        report.write_text(text)
    typer.echo(text)


def register(app: typer.Typer) -> None:
    app.command()(view)
