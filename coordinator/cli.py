"""The ``gridswarm`` command line (typer). Heavy imports stay inside commands so agent processes start fast.

Errors end a command through `gridswarm.coordinator.cli_errors` (one line, exit 2 or 1); long work shows progress
through `gridswarm.coordinator.progress`. Help is plain text (no markup), so ``[[attack]]`` prints as written.
"""

from __future__ import annotations

import json
import sys
from importlib.metadata import version
from pathlib import Path
from typing import Annotated

import typer
from typer.core import TyperGroup

from gridswarm.coordinator import cli_errors
from gridswarm.coordinator.cli_options import OutOpt, ScenarioOpt, SetOpt
from gridswarm.coordinator.progress import SETTINGS as PROGRESS

CONTEXT = {"help_option_names": ["-h", "--help"]}
PROCESS_COMMANDS = ("agent", "coordinator", "record", "router")  # what `run` starts; a user seldom types them


class UserFirst(TyperGroup):
    """``--help`` lists what users run (demo, run, …) before the processes a run starts."""

    def list_commands(self, ctx: typer.Context) -> list[str]:
        names = super().list_commands(ctx)
        return [n for n in names if n not in PROCESS_COMMANDS] + [n for n in names if n in PROCESS_COMMANDS]


app = typer.Typer(
    cls=UserFirst,
    help="gridswarm: multi-agent networked control over Eclipse Zenoh — one OS process per device agent.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
    rich_markup_mode=None,
    context_settings=CONTEXT,
)
_DEBUG = {"on": False}  # set by the root --debug before any command runs; read when a command fails

def _version(value: bool) -> None:
    if value:
        typer.echo(f"gridswarm {version('gridswarm')}")
        raise typer.Exit()


@app.callback()
def root(
    _version_: Annotated[bool, typer.Option("--version", callback=_version, is_eager=True,
                                            help="print the version and exit")] = False,
    debug: Annotated[bool, typer.Option("--debug", help="show the traceback of an error")] = False,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="no progress bars")] = False,
) -> None:
    """gridswarm: multi-agent networked control over Eclipse Zenoh — one OS process per device agent.

    \b
    Example:
      gridswarm demo --out gridswarm-demo        # eight TCL agents follow the utility's demand
      gridswarm run scenarios/kuramoto.toml --mode engine --out runs/k1
    """
    _DEBUG["on"] = debug
    PROGRESS.quiet = quiet


@app.command()
def agent(
    id_: Annotated[list[str], typer.Option(
        "--id", metavar="ID", help="agent id, e.g. kuramoto/3, or kuramoto/auto to claim a free one from the "
                                   "coordinator; repeat for a shard host")],
    scenario: ScenarioOpt = None,
    set_: SetOpt = None,
) -> None:
    """Run device agents in this process (normally started by `gridswarm run`): one, or several as a shard.

    \b
    Example:
      gridswarm agent --scenario runs/k1/scenario.toml --id kuramoto/3
    """
    from gridswarm.claims import claimed_ids
    from gridswarm.config.environ import load
    from gridswarm.runtime.agent import run_agent

    sc = load(scenario, set_)
    with claimed_ids(sc, id_) as ids:  # leases held until the agents are done
        bodies = run_agent(sc, ids)
    for agent_id, body in zip(ids, bodies, strict=True):
        typer.echo(json.dumps({"id": agent_id, **{k: body[k] for k in ("state", "published", "received", "overruns")}}))


@app.command()
def coordinator(
    scenario: ScenarioOpt = None,
    out: Annotated[Path | None, typer.Option("--out", "-o", help="folder for summary.json (default: $GRIDSWARM_OUT)")]
    = None,
    set_: SetOpt = None,
) -> None:
    """Run the coordinator: discover agents, announce, drive the clock, gather the summary.

    \b
    Example:
      gridswarm coordinator --scenario runs/k1/scenario.toml --out runs/k1
    """
    from gridswarm.config.environ import load, out_dir
    from gridswarm.coordinator.utility.driver import run_coordinator

    run_coordinator(load(scenario, set_), out_dir(out, None))


@app.command()
def record(scenario: ScenarioOpt = None, out: OutOpt = None, set_: SetOpt = None) -> None:
    """Record every message of a run into OUT/run.mcap (survives SIGINT/SIGTERM with a complete file).

    \b
    Example:
      gridswarm record --scenario runs/k1/scenario.toml --out runs/k1
    """
    from gridswarm.config.environ import load, out_dir
    from gridswarm.coordinator.record.process import run_recorder

    report = run_recorder(load(scenario, set_), out_dir(out, Path("gridswarm-run")))
    typer.echo(json.dumps(report))


@app.command()
def router(
    scenario: Annotated[Path | None, typer.Option("--scenario", "-s", help="take bus settings from a scenario")] = None,
    listen: Annotated[list[str] | None, typer.Option(metavar="ENDPOINT", help="endpoint to listen on, repeatable")]
    = None,
    set_: SetOpt = None,
) -> None:
    """Run a Zenoh router (zenoh-python in router mode) for client-mode agents and many hosts.

    \b
    Example:
      gridswarm router --listen tcp/0.0.0.0:7447
    """
    from gridswarm.config.scenario import BusConfig, load_scenario
    from gridswarm.coordinator.router import run_router

    sc = load_scenario(scenario, set_) if scenario else None
    bus = sc.bus if sc else BusConfig()
    if listen:
        bus = bus.model_copy(update={"listen": listen})
    guard = None
    if sc is not None and sc.security.transport != "none":
        from gridswarm.security.auth import router_auth

        guard = router_auth(sc)  # the run's logins and its access control
    run_router(bus, guard=guard, exit_at_stop=True)


# Commands of the other parts register themselves: a module listed here defines ``register(app)`` and keeps
# its heavy imports inside its commands (every agent process starts through this CLI). Listed by name, so the
# coordinator does not import the API or the hardware layer; a listed module that is missing is a broken install,
# said at once rather than a command that silently is not there.
COMMAND_MODULES = (
    "gridswarm.api.cli",  # run, demo, sweep, report, info: the Python API's commands
    "gridswarm.coordinator.thesis.cli",
    "gridswarm.coordinator.record.cli",
    "gridswarm.coordinator.view.cli",
    "gridswarm.coordinator.replay.cli",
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
    from gridswarm.lifeline import follow_launcher

    follow_launcher()  # a child of `gridswarm run` leaves when the launcher dies
    sys.exit(cli_errors.run(app, lambda: _DEBUG["on"]))


if __name__ == "__main__":
    main()
