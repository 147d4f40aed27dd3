"""`gridswarm.run`: one scenario through the launcher the command line uses, into a folder, back as a `Run`.

``gridswarm run`` and ``gridswarm demo`` are this function with a terminal's table printed after it; the launcher
(`coordinator.launch.launcher.launch`) starts every agent as its own OS process (or steps them in-process for
``mode="engine"``), writes ``run.mcap`` and ``summary.json``, and the family's metrics read back from the
recording are added to the summary.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from gridswarm.api.display import Display, progress
from gridswarm.api.recording import RECORDING, Run, open_run
from gridswarm.api.scenario import Scenario
from gridswarm.config.scenario import Mode


def as_scenario(scenario: Scenario | str | Path) -> Scenario:
    """A `Scenario` as given, or loaded from a path or a shipped name."""
    return scenario if isinstance(scenario, Scenario) else Scenario.load(scenario)


def run(
    scenario: Scenario | str | Path,
    mode: Mode | None = "lockstep",
    out: str | Path | None = None,
    view: bool = False,
    *,
    web: bool = False,
    save_rrd: bool = False,
    force: bool = False,
    timeout_s: float = 600.0,
    progress_display: Display = "auto",
) -> Run:
    """Run ``scenario`` (a `Scenario`, a file, or a shipped name) in ``mode`` (None: the scenario's own).

    ``out``: the folder for run.mcap, summary.json, scenario.toml and logs/ — an existing run there is replaced
    only with ``force``; None runs into a temporary folder that lives as long as the returned `Run`.
    ``view`` / ``web`` watch the run live in the native / web Rerun viewer, ``save_rrd`` keeps the view as
    OUT/run.rrd. ``progress_display``: ``auto`` (a bar on a terminal, a widget in a notebook), ``terminal``,
    ``notebook`` or ``none``. A run that fails raises the launcher's error (`gridswarm.errors.GridswarmError`);
    Ctrl-C stops every process and raises KeyboardInterrupt.
    """
    from gridswarm.coordinator.launch.launcher import launch, resolve_loaded
    from gridswarm.coordinator.outputs import run_folder
    from gridswarm.coordinator.report.outcome import results
    from gridswarm.coordinator.utility.summary import save_summary
    from gridswarm.coordinator.view.display import require_display

    sc = as_scenario(scenario)
    if view:
        require_display()  # before anything starts: a headless machine gets one line
    chose_endpoint = any(o.startswith("bus.rendezvous") for o in sc.overrides)
    resolved = resolve_loaded(sc.model, mode, chose_endpoint)
    keep = tempfile.TemporaryDirectory(prefix="gridswarm-run-") if out is None else None
    folder = Path(keep.name if keep is not None else out)  # type: ignore[arg-type]
    run_folder(folder, "out=", force)
    sinks = (["--spawn"] if view else []) + (["--web"] if web else []) + (
        ["--save", str(folder / "run.rrd")] if save_rrd else [])
    dt, steps = resolved.run.dt, resolved.run.steps
    # lockstep and engine report the step done; real time only its wall-clock schedule (late steps are counted
    # by the agents and appear in the summary's overruns)
    when = " on the wall-clock schedule" if resolved.mode == "realtime" else ""
    end = resolved.run.duration  # the schedule runs on after the last step while the run closes
    with progress(f"{resolved.run.family} · {resolved.mode}", steps, progress_display) as bar:
        summary: dict[str, Any] = launch(resolved, folder, timeout_s, view=sinks or None, on_time=lambda t: bar.update(
            min(round(t / dt), steps), detail=f"t = {min(t, end):.4g} s{when}"))
    summary |= results(resolved, folder)
    save_summary(folder, summary)
    if not resolved.record.enabled:  # nothing was recorded: the summary is the whole result
        return Run(folder / RECORDING, keep)
    return open_run(folder, keep)
