"""`gridswarm attack run | audit`: the attacker process and an attacked run's audit (``attack ch2``: thesis.cli).

``gridswarm run`` starts ``attack run`` itself when the scenario lists ``[[attack]]`` tables; by hand it can join
any run on the same bus (``--scenario OUT/scenario.toml`` of that run).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

SetOpt = Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE",
                                                  help="override a scenario value: dotted.key=value")]


# module-level: the ch. 2 experiment adds ``attack ch2`` to it (gridswarm.coordinator.thesis.cli)
attack_app = typer.Typer(help="Malicious data (thesis §2.4.3): an attacker process injecting false values.",
                         no_args_is_help=True)


def register(app: typer.Typer) -> None:
    attack = attack_app
    app.add_typer(attack, name="attack")

    @attack.command("run")
    def run_(
        scenario: Annotated[Path | None, typer.Option("--scenario", "-s", help="the run's scenario (resolved) file",
                                                      dir_okay=False)] = None,
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for attack.jsonl and attack.json")] = Path(
            "gridswarm-run"),
        index: Annotated[list[int] | None, typer.Option("--index", metavar="N", help="only the scenario's "
                                                        "[[attack]] entry N (0-based), repeatable")] = None,
        set_: SetOpt = None,
    ) -> None:
        """Inject the scenario's attacks until the run ends; print the counts.

        \b
        Example:
          gridswarm attack run --scenario runs/a1/scenario.toml --out runs/a1 --index 0
        """
        from gridswarm.config.environ import load
        from gridswarm.coordinator.attack.attacker import run_attacker

        report = run_attacker(load(scenario, set_), out, index or None)
        typer.echo(json.dumps({k: report[k] for k in ("session", "injected")}))

    @attack.command()
    def audit(out: Annotated[Path, typer.Argument(help="an attacked run's output folder", file_okay=False)]) -> None:
        """Hold the attacker's log against the run's recording: every injection on record, who won each seq.

        \b
        Example:
          gridswarm attack audit runs/a1
        """
        from gridswarm.coordinator.attack import audit as attack_audit

        typer.echo(json.dumps(attack_audit.audit(out / "run.mcap", attack_audit.read_log(out))))
