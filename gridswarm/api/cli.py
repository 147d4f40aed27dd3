"""The commands that are the API with a terminal around it — ``run``, ``demo``, ``sweep``, ``report``, ``info`` —
registered by name from `gridswarm.coordinator.cli` (the coordinator layer does not import the API above it).

Each parses its flags, calls the one `gridswarm.api` function that does the work, and prints the result; the
terminal's progress bar is the command line's (`gridswarm.coordinator.progress`: ``--quiet`` or a pipe hide it).
Heavy imports stay inside the commands, since every agent process starts through this command line.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import typer

from gridswarm.config.scenario import Mode
from gridswarm.coordinator.cli_options import ForceOpt, ModeOpt, OutOpt, SetOpt

if TYPE_CHECKING:
    from gridswarm.api.recording import Run
    from gridswarm.api.scenario import Scenario

McapArg = Annotated[Path, typer.Argument(help="a recording (run.mcap)", exists=True, dir_okay=False)]


def scenario_of(path: Path | None, sets: list[str] | None) -> Scenario:
    """The scenario a command runs: the argument (or GRIDSWARM_SCENARIO), the environment's overrides, then --set."""
    from gridswarm.api.scenario import Scenario
    from gridswarm.config.environ import scenario_args

    path, overrides = scenario_args(path, sets)
    return Scenario.load(path).overridden(overrides)


def run_and_print(scenario: Scenario, mode: Mode | None, out: Path, timeout: float, view: bool, web: bool,
                  save_rrd: bool, force: bool) -> Run:
    """`gridswarm.run` as ``run`` and ``demo`` make it: the terminal's bar, then the summary table and the family's
    results phase by phase; Ctrl-C, SIGTERM and SIGHUP stop the swarm and exit 130."""
    from rich.console import Console

    from gridswarm.api.runs import run
    from gridswarm.coordinator.outputs import run_folder
    from gridswarm.coordinator.report.outcome import phase_table
    from gridswarm.coordinator.report.summary_table import print_summary
    from gridswarm.errors import GridswarmError
    from gridswarm.lifeline import stopped_by

    run_folder(out, "--out", force)  # refused in the flag's own words before anything runs
    try:
        with stopped_by() as signals:  # SIGTERM and SIGHUP stop the swarm as Ctrl-C does
            result = run(scenario, mode, out, view, web=web, save_rrd=save_rrd, force=force, timeout_s=timeout,
                         progress_display="terminal")
    except KeyboardInterrupt:
        typer.echo(f"interrupted by {signals[0] if signals else 'SIGINT'}; every process stopped", err=True)
        raise typer.Exit(130) from None
    except GridswarmError:
        print_stopped(out)
        raise
    summary = result.summary
    console = Console()
    print_summary(summary, result.folder, console)
    if "metrics_error" in summary:
        console.print(f"no metrics: {summary['metrics_error']}")
    if phases := summary.get("metrics", {}).get("phases"):
        table, notes = phase_table(phases, f"{scenario.family}: the run phase by phase (from run.mcap)")
        console.print(table)
        for note in notes:
            console.print(note, highlight=False)
    return result


def print_stopped(out: Path) -> None:
    """A run that failed after its processes started: the summary table of what each agent did until then, from
    the ``summary.json`` its coordinator wrote as it stopped (``run_folder`` removed any older one). A refused
    run started nothing: its summary has no agents, and the error line says it all."""
    from rich.console import Console

    from gridswarm.coordinator.report.summary_table import print_summary

    path = out / "summary.json"
    try:
        summary = json.loads(path.read_text())
    except (OSError, ValueError):  # none, or cut short: the run's own error, raised next, is what matters
        return
    if summary.get("agents"):
        print_summary(summary, out, Console())


def run_command(
    scenario: Annotated[
        Path | None, typer.Argument(help="scenario TOML file (default: $GRIDSWARM_SCENARIO)", dir_okay=False)
    ] = None,
    mode: ModeOpt = None,
    out: OutOpt = None,
    set_: SetOpt = None,
    timeout: Annotated[float, typer.Option(help="fail a run that has not ended after this many wall seconds")] = 600,
    net: Annotated[Literal["none", "emulated", "real"] | None,
                   typer.Option(help="none | emulated | real (default: the scenario's net.mode)")] = None,
    view: Annotated[bool, typer.Option("--view", help="watch the run live in the native Rerun viewer")] = False,
    web: Annotated[bool, typer.Option("--web", help="watch the run live in the web viewer (prints its URL)")] = False,
    save_rrd: Annotated[bool, typer.Option("--save-rrd", help="save the live view as OUT/run.rrd")] = False,
    force: ForceOpt = False,
) -> None:
    """Run a scenario: every agent as its own OS process (or in-process with --mode engine).

    \b
    Example:
      gridswarm run scenarios/kuramoto.toml --mode lockstep --out runs/k1
      gridswarm run scenarios/kuramoto.toml --set kuramoto.n=16 --out runs/k16 --force
    """
    from gridswarm.config.environ import out_dir

    if view:
        from gridswarm.coordinator.view.display import require_display

        require_display()  # before the scenario is even read: a headless machine gets one line and exit 2
    sets = [*(set_ or []), *([f"net.mode={net}"] if net is not None else [])]
    sc = scenario_of(scenario, sets)
    run_and_print(sc, mode, out_dir(out, Path("gridswarm-run")), timeout, view, web, save_rrd, force)


def demo(
    out: OutOpt = None,
    mode: Annotated[Mode, typer.Option(help="engine | lockstep | realtime")] = "lockstep",
    set_: SetOpt = None,
    force: ForceOpt = False,
) -> None:
    """The main job on its embedded default (scenarios/ch3_load_following.toml): eight TCL agents, each its own
    process over Zenoh peer mode on loopback, follow the utility's demand — 100 % → 50 % → 75 % of the synchronized
    peak, then the utility's signal is lost (thesis ch. 3). Ends with the result phase by phase.

    \b
    Example:
      gridswarm demo --out gridswarm-demo
      gridswarm demo --mode engine --out demo-engine --force
    """
    from gridswarm import scenarios
    from gridswarm.config.environ import out_dir

    sc = scenario_of(scenarios.path("ch3_load_following"), set_)
    run_and_print(sc, mode, out_dir(out, Path("gridswarm-demo")), 300, False, False, False, force)


def sweep(
    scenario: Annotated[Path, typer.Argument(help="scenario TOML file", exists=True, dir_okay=False)],
    grid: Annotated[list[str], typer.Option(metavar="NAME=V1,V2,…",
                                            help="axis name=v1,v2,… (delay, loss, jitter, or a dotted key)")],
    metric: Annotated[str, typer.Option(help="the family's metric to map (default: the family's own)")] = "",
    mode: Annotated[Mode, typer.Option(help="engine | lockstep | realtime")] = "engine",
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for the runs, sweep.json, sweep.png")] = Path(
        "gridswarm-sweep"
    ),
    set_: SetOpt = None,
) -> None:
    """Run the grid (with a progress bar); write sweep.json, a table and a heat map of the metric.

    \b
    Example:
      gridswarm sweep scenarios/kuramoto.toml --grid delay=0,100ms,250ms --grid loss=0,10% --out sweep1
    """
    from rich.console import Console
    from rich.table import Table

    from gridswarm.api.sweeps import sweep_grid
    from gridswarm.coordinator.sweep.grid import heat_map, parse_axis

    axes = [parse_axis(g) for g in grid]
    result = sweep_grid(scenario_of(scenario, set_), axes, mode, out, metric, progress_display="terminal",
                        out_flag="--out")
    chosen = result["metric"]
    (out / "sweep.json").write_text(json.dumps(result, indent=2))
    heat_map(result, out / "sweep.png")
    table = Table(title=f"{chosen} ({mode})")
    for a in axes:
        table.add_column(a.name)
    table.add_column(chosen, justify="right")
    for p in result["points"]:
        table.add_row(*(f"{p['point'][a.name]:g}" for a in axes), f"{p['metrics'][chosen]:.4g}")
    Console().print(table)
    typer.echo(f"→ {out / 'sweep.json'}, {out / 'sweep.png'}")


def report(
    mcap: McapArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="folder for report.md, report.json and the plots")],
    json_: Annotated[bool, typer.Option("--json", help="print the metrics as JSON")] = False,
) -> None:
    """Metrics, tables and plots computed from the recording alone: the family's result (phase by phase where
    it has phases, e.g. demand against delivered power for TCLs), one quantity per figure with its unit.

    \b
    Example:
      gridswarm report gridswarm-demo/run.mcap -o gridswarm-demo/report
    """
    from gridswarm.api.recording import open_run
    from gridswarm.coordinator.outputs import writable_dir

    recording = open_run(mcap)
    metrics = recording.report(writable_dir(out, "--out"))  # refused in the flag's own words
    typer.echo(json.dumps(metrics, indent=2) if json_ else f"{out / 'report.md'}")


def info(
    mcap: McapArg,
    json_: Annotated[bool, typer.Option("--json", help="print as JSON")] = False,
) -> None:
    """Agents, channels, counts, duration and scenario of a recording.

    \b
    Example:
      gridswarm info gridswarm-demo/run.mcap
    """
    from gridswarm.api.recording import open_run
    from gridswarm.coordinator.report.info import format_info

    data: dict[str, Any] = open_run(mcap).info()
    typer.echo(json.dumps(data, indent=2) if json_ else format_info(data))


def register(app: typer.Typer) -> None:
    app.command("run")(run_command)
    app.command()(demo)
    app.command()(sweep)
    app.command()(report)
    app.command()(info)
