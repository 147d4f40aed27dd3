"""Options several commands share, as typer annotations: the scenario, ``--set``, ``--out``, ``--mode``, ``--force``.

Their own module, so a command module registered by name (`gridswarm.coordinator.cli.COMMAND_MODULES`) can use
them without importing the command line that imports it.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from gridswarm.config.scenario import Mode

ScenarioOpt = Annotated[
    Path | None,
    typer.Option("--scenario", "-s", help="scenario TOML file (default: $GRIDSWARM_SCENARIO)", dir_okay=False),
]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", metavar="KEY=VALUE", help="override a scenario value: dotted.key=value (TOML syntax), "
                                                    "repeatable"),
]
OutOpt = Annotated[
    Path | None,
    typer.Option("--out", "-o", help="output folder for run.mcap and summary.json (default: $GRIDSWARM_OUT)"),
]
ModeOpt = Annotated[Mode | None, typer.Option(help="engine | lockstep | realtime (default: the scenario's)")]
ForceOpt = Annotated[bool, typer.Option("--force", help="replace the run already in the output folder")]
