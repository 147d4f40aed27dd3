"""`gridswarm attack run | audit`: the attacker process and an attacked run's audit (``attack ch2``: thesis.cli).

``gridswarm run`` starts ``attack run`` itself when the scenario lists ``[[attack]]`` tables; by hand it can join
any run on the same bus (``--scenario OUT/scenario.toml`` of that run).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

SetOpt = Annotated[list[str] | None, typer.Option("--set", help="override a scenario value: dotted.key=value")]


def _fail(exc: BaseException) -> None:
    typer.echo(f"error: {exc}", err=True)
    raise typer.Exit(1)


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
        index: Annotated[list[int] | None, typer.Option("--index", help="only this [[attack]] entry (0-based), "
                                                                         "repeatable")] = None,
        set_: SetOpt = None,
    ) -> None:
        """Inject the scenario's attacks until the run ends; print the counts."""
        from gridswarm.config.environ import load
        from gridswarm.coordinator.attack.attacker import run_attacker
        from gridswarm.errors import GridswarmError

        try:
            report = run_attacker(load(scenario, set_), out, index or None)
        except GridswarmError as exc:
            _fail(exc)
        typer.echo(json.dumps({k: report[k] for k in ("session", "injected")}))

    @attack.command()
    def audit(out: Annotated[Path, typer.Argument(help="an attacked run's output folder", file_okay=False)]) -> None:
        """Hold the attacker's log against the run's recording: every injection on record, who won each seq."""
        from gridswarm.coordinator.attack import audit as attack_audit

        typer.echo(json.dumps(attack_audit.audit(out / "run.mcap", attack_audit.read_log(out))))
