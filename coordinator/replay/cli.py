"""``gridswarm replay``: a recording into Rerun (batched) or back onto Zenoh in recorded time."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from gridswarm.coordinator.view.cli import (
    ConnectOpt,
    GrpcPortOpt,
    SaveOpt,
    SpawnOpt,
    WebOpt,
    WebPortOpt,
    rerun_target,
)

McapArg = Annotated[Path, typer.Argument(help="a recording (run.mcap)", exists=True, dir_okay=False)]
KeysOpt = Annotated[str | None, typer.Option("--keys", help="only keys this Zenoh key expression includes")]
StartOpt = Annotated[float | None, typer.Option("--start", help="offset from the first message, s")]
EndOpt = Annotated[float | None, typer.Option("--end", help="offset from the first message, s (exclusive)")]


def replay(
    mcap: McapArg,
    save: SaveOpt = None, web: WebOpt = False, connect: ConnectOpt = None, spawn: SpawnOpt = False,
    grpc_port: GrpcPortOpt = 9876, web_port: WebPortOpt = 9090,
    zenoh_: Annotated[bool, typer.Option("--zenoh", help="publish back onto Zenoh instead of Rerun")] = False,
    rate: Annotated[float, typer.Option(help="--zenoh: playback speed factor")] = 1.0,
    loop: Annotated[bool, typer.Option(help="--zenoh: start over at the end, until interrupted")] = False,
    start: StartOpt = None, end: EndOpt = None, keys: KeysOpt = None,
    listen: Annotated[str, typer.Option(help="--zenoh: endpoint to listen on")] = "tcp/127.0.0.1:7447",
    zenoh_connect: Annotated[str | None, typer.Option(help="--zenoh: connect here instead of listening")] = None,
    wait: Annotated[float, typer.Option(help="--zenoh: wait this long for subscribers, s")] = 5.0,
) -> None:
    """Replay a recording into Rerun (batched, the live viewer's conversion) or back onto Zenoh in time.

    \b
    Example:
      gridswarm replay runs/k1/run.mcap --save k1.rrd
      gridswarm replay runs/k1/run.mcap --zenoh --rate 2 --start 10 --end 20
    """
    from gridswarm.config.scenario import BusConfig
    from gridswarm.coordinator.outputs import writable_file
    from gridswarm.coordinator.progress import progress
    from gridswarm.coordinator.record.bulk import summary
    from gridswarm.coordinator.record.reader import checked_recording
    from gridswarm.coordinator.replay.play import describe, replay_to_rerun, replay_to_zenoh, window

    win = window(checked_recording(mcap), start, end, keys)
    if save is not None:
        writable_file(save, "--save")
    whole = summary(mcap) if (start, end, keys) == (None, None, None) and not loop else None
    total = whole.statistics.message_count if whole is not None and whole.statistics is not None else None
    with progress("replay → Zenoh" if zenoh_ else "replay → Rerun", total) as bar:
        if zenoh_:
            bus = BusConfig(rendezvous=zenoh_connect or listen)
            run = describe(mcap)
            typer.echo(f"watch with: gridswarm view --run {run.run_id} --family {run.family} "
                       f"--endpoint {zenoh_connect or listen}", err=True)
            out = replay_to_zenoh(mcap, bus, "member" if zenoh_connect else "rendezvous", win, rate, loop, wait,
                                  on_messages=bar.update)
        else:
            out = replay_to_rerun(mcap, rerun_target(save, web, connect, spawn, grpc_port, web_port), win,
                                  then=_serve_until_interrupted if web else None, on_messages=bar.update)
    typer.echo(json.dumps(out))


def _serve_until_interrupted(done: dict) -> None:
    import time

    typer.echo(f"web viewer: {done['web_url']} (Ctrl-C to stop)", err=True)
    while True:
        time.sleep(1.0)


def register(app: typer.Typer) -> None:
    app.command()(replay)
