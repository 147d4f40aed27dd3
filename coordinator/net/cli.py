"""`gridswarm net up | down | status | clean`: a scenario's real network by hand, and cleaning up after a crash.

``gridswarm run --net real`` builds and removes its network itself; these commands are for looking at one
(``up`` prints the command line of every process, ready to paste), and for what a killed launcher leaves
behind: ``clean`` removes the namespaces (and the relays and nft tables inside them) of every run whose owner
process is gone — or of all runs with ``--all``.
"""

from __future__ import annotations

import json
import shlex
import sys
from pathlib import Path
from typing import Annotated, NoReturn

import typer

SetOpt = Annotated[list[str] | None, typer.Option("--set", metavar="KEY=VALUE",
                                                  help="override a scenario value: dotted.key=value")]


def _fail(exc: BaseException) -> NoReturn:
    """Hand the error to the command line's one error path (`gridswarm.coordinator.cli_errors`)."""
    raise exc


def _plan(scenario: Path, set_: list[str] | None):
    from gridswarm.config.scenario import load_scenario
    from gridswarm.coordinator.net.plan import plan

    # the real network is a router star: every process in client mode
    return plan(load_scenario(scenario, ["bus.mode=client", *(set_ or [])])), ["bus.mode=client", *(set_ or [])]


def register(app: typer.Typer) -> None:
    net = typer.Typer(help="Real network impairment: Linux namespaces, nftables loss, a delaying relay (root).",
                      no_args_is_help=True)
    app.add_typer(net, name="net")

    @net.command()
    def up(
        scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
        out: Annotated[Path, typer.Option("--out", "-o", help="folder for net/plan.json and the relay's log")] = Path(
            "gridswarm-net"),
        set_: SetOpt = None,
    ) -> None:
        """Build the scenario's namespaces, links and relay, and print how to start each process on them.

        \b
        Example:
          gridswarm net up scenarios/kuramoto.toml --set net.mode=real --out net1
        """
        from gridswarm.coordinator.net.plan import RealNetwork
        from gridswarm.errors import GridswarmError

        try:
            plan, sets = _plan(scenario, set_)
            network = RealNetwork(plan, out, owner=None)
            network.up()
        except GridswarmError as exc:
            _fail(exc)
        base = [sys.executable, "-m", "gridswarm"]
        opts = ["--scenario", str(scenario), *(a for s in sets for a in ("--set", s))]
        lines = [network.wrap([*base, "router", *opts]), network.wrap([*base, "coordinator", *opts, "--out", str(out)]),
                 network.wrap([*base, "record", *opts, "--out", str(out)])]
        lines += [network.wrap([*base, "agent", *opts, *(a for i in u.agents for a in ("--id", i))])
                  for u in plan.uplinks]
        typer.echo(f"run {plan.run}: tag {plan.tag}, hub {plan.hub}, {len(plan.uplinks)} uplinks; plan in "
                   f"{out / 'net' / 'plan.json'}")
        for u in plan.uplinks:
            typer.echo(f"  {u.ns}: {', '.join(u.agents)} → {u.endpoint}; up: {u.up.describe()}; "
                       f"down: {u.down.describe()}")
        typer.echo("start, in this order:\n" + "\n".join("  " + shlex.join(c) for c in lines))
        typer.echo(f"remove with: gridswarm net down {plan.tag}")

    @net.command()
    def down(target: Annotated[str, typer.Argument(help="a run's tag (see `net status`) or its scenario file")],
             set_: SetOpt = None) -> None:
        """Remove one run's network: its namespaces, with the relay, links and nft tables inside them.

        \b
        Example:
          gridswarm net down scenarios/kuramoto.toml
        """
        from gridswarm.coordinator.net.netns import tear_down
        from gridswarm.errors import GridswarmError

        try:
            tag = _plan(Path(target), set_)[0].tag if Path(target).is_file() else target
            gone = tear_down(tag)
        except GridswarmError as exc:
            _fail(exc)
        typer.echo(f"removed {len(gone)} namespaces of {tag}" + (f": {', '.join(gone)}" if gone else ""))

    @net.command()
    def status(as_json: Annotated[bool, typer.Option("--json", help="machine-readable")] = False) -> None:
        """Every run network on this machine: owner, namespaces, packets dropped so far.

        \b
        Example:
          gridswarm net status --json
        """
        from gridswarm.coordinator.net.netns import live_networks, loss_counters

        nets = live_networks()
        for n in nets:
            n["dropped"] = {ns: c for ns in n["namespaces"] if (c := loss_counters(ns))}
        if as_json:
            typer.echo(json.dumps(nets, indent=2))
            return
        if not nets:
            typer.echo("no gridswarm network namespaces")
        for n in nets:
            owner = "manual" if n["owner"] is None else ("none" if n["owner"] == -1 else f"pid {n['owner']}")
            typer.echo(f"{n['tag']}  run {n['run']}  owner {owner}{'  STALE' if n['stale'] else ''}  "
                       f"{len(n['namespaces'])} namespaces")
            for ns, c in n["dropped"].items():
                shown = ", ".join(f"{chain} {v['dropped']}/{v['packets']} dropped" for chain, v in c.items())
                typer.echo(f"  {ns}: {shown}")

    @net.command()
    def clean(all_: Annotated[bool, typer.Option("--all", help="also networks whose owner still runs")] = False,
              ) -> None:
        """Remove what crashed runs left behind (namespaces named gs-…, their relays and nft tables).

        \b
        Example:
          gridswarm net clean
        """
        from gridswarm.coordinator.net.netns import clean_stale, live_networks, tear_down

        removed = [ns for n in live_networks() for ns in tear_down(n["tag"])] if all_ else clean_stale()
        typer.echo(f"removed {len(removed)} namespaces" + (f": {', '.join(removed)}" if removed else ""))
