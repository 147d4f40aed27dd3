"""``gridswarm bridge arduino``: the LED board (a real Uno or the firmware in simavr) as agents of a run.

    gridswarm bridge arduino --scenario run/scenario.toml --port /dev/ttyACM0      # join a swarm run
    gridswarm bridge arduino --simavr --monitor --duration 10                     # just watch the board

Heavy imports stay inside the command: every agent process starts through this CLI.
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import Annotated

import typer

bridge_app = typer.Typer(help="Bridge hardware onto the bus: its devices become agents of a run.",
                         no_args_is_help=True)


@bridge_app.command()
def arduino(
    scenario: Annotated[Path | None, typer.Option("--scenario", "-s", help="scenario TOML of the run to join",
                                                  exists=True, dir_okay=False)] = None,
    port: Annotated[str | None, typer.Option(help="serial port of the board, e.g. /dev/ttyACM0")] = None,
    simavr: Annotated[bool, typer.Option("--simavr", help="run the firmware in simavr and use its pty")] = False,
    trace: Annotated[Path | None, typer.Option(help="with --simavr: write the LED pin trace here")] = None,
    id_: Annotated[list[str] | None, typer.Option("--id", metavar="ID", help="agent id per LED, in LED order (4; "
                                                  "default the family's first four, tcl/1 … tcl/4)")] = None,
    board_second: Annotated[float, typer.Option(help="simulated seconds one board second stands for")] = 3600.0,
    monitor: Annotated[bool, typer.Option("--monitor", help="no swarm: print the board's reports")] = False,
    duration: Annotated[float, typer.Option(help="--monitor: wall seconds to watch")] = 10.0,
    set_: Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE",
                                                   help="scenario override dotted.key=value")] = None,
) -> None:
    """Each LED of the board appears as a TCL agent with its own key and liveliness; references go down.

    \b
    Example:
      gridswarm bridge arduino --simavr --monitor --duration 10
      gridswarm bridge arduino --scenario run/scenario.toml --port /dev/ttyACM0
    """
    from gridswarm.errors import UsageError
    from gridswarm.hardware.bridge import monitor as watch
    from gridswarm.hardware.bridge import run_bridge
    from gridswarm.hardware.led_board import Board
    from gridswarm.hardware.simavr import SimBoard

    if (port is None) == (not simavr):
        raise UsageError("give exactly one of --port PATH or --simavr")
    if scenario is None and not monitor:
        raise UsageError("give --scenario (to join a run) or --monitor")
    with contextlib.ExitStack() as stack:
        if simavr:
            port = stack.enter_context(SimBoard(trace=trace)).pty
        board = stack.enter_context(Board(port))
        if monitor:
            result = watch(board, duration)
        else:
            from gridswarm.config.scenario import load_scenario
            from gridswarm.family import family

            sc = load_scenario(scenario, set_)
            ids = id_ or list(family(sc.run.family).population(sc).ids[:4])
            result = run_bridge(sc, board, ids, board_second)
    typer.echo(json.dumps(result))


def register(app: typer.Typer) -> None:
    app.add_typer(bridge_app, name="bridge")

    @app.command("hardware-figures")
    def hardware_figures(
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for the figures, the pin trace and "
                                                              "hardware.json")] = Path("gridswarm-hardware"),
    ) -> None:
        """The thesis's LED run (Figures 3.24–3.26) from the firmware in simavr: figures and the numbers.

        \b
        Example:
          gridswarm hardware-figures --out repro-ch3
        """
        from gridswarm.hardware.figures import led_run

        result = led_run(out)
        (out / "hardware.json").write_text(json.dumps(result, indent=2))
        typer.echo(json.dumps(result["phases"]))
