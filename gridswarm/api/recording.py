"""`Run`: one recorded run — ``run.mcap`` and the ``summary.json`` beside it — read as arrays and tables.

Everything comes from the recording alone, through the readers the reports use (`coordinator.record.series` for
the family's published fields, `coordinator.report.metrics` for links, drops and counts, `coordinator.report
.outcome` for the family's metrics), so a notebook, ``gridswarm report`` and a sweep see the same numbers. Reads
are done once per `Run` and kept.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gridswarm.api.scenario import Scenario
from gridswarm.api.tables import pandas
from gridswarm.coordinator.record.reader import NotARecordingError, attachments, checked_recording
from gridswarm.errors import UsageError
from gridswarm.family import Family, family

if TYPE_CHECKING:
    import pandas as pd
    from matplotlib.axes import Axes

    from gridswarm.coordinator.report.metrics import Recorded
    from gridswarm.series import Series

RECORDING = "run.mcap"
SUMMARY = "summary.json"


class UnknownSeriesError(UsageError):
    """A series, family or field the run did not record was asked for; the message names what it did record."""


@dataclass(frozen=True)
class FieldSeries:
    """One published field of every agent: ``values[k, j]`` is agent ``ids[j]`` at simulated time ``t[k]`` (s);
    an array field is (T, N, k). ``doc`` says what it is and its unit, as its message type declares it."""

    name: str
    t: np.ndarray
    ids: tuple[str, ...]
    values: np.ndarray
    doc: str = ""

    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray:
        return self.values if dtype is None else self.values.astype(dtype)


class Run:
    """A recorded run. Open one with `gridswarm.open`, or get it from `gridswarm.run`; ``folder`` holds
    ``run.mcap`` (and ``summary.json``, ``scenario.toml``, ``logs/`` when the launcher wrote it)."""

    def __init__(self, mcap: Path, keep: tempfile.TemporaryDirectory[str] | None = None) -> None:
        self.mcap = mcap
        self.folder = mcap.parent
        self._temporary = keep  # a run into no folder lives in a temporary one as long as this Run does

    def __repr__(self) -> str:
        return f"Run({str(self.mcap)!r}, family={self.family!r}, agents={len(self.agents)})"

    @cached_property
    def summary(self) -> dict[str, Any]:
        """The run's ``summary.json`` (agents, counts, duration, metrics); empty when the recording has none beside
        it (a file copied on its own)."""
        path = self.folder / SUMMARY
        return json.loads(path.read_text()) if path.is_file() else {}

    @cached_property
    def scenario(self) -> Scenario:
        """The scenario as the run executed it (the recording's ``scenario.toml`` attachment), to vary and run
        again. It is the resolved one: its ``run.mode`` is the mode that ran, its ``bus.rendezvous`` the port
        that run used (another run of it reuses that port, so two at once need ``.set("bus.rendezvous", …)``)."""
        text = attachments(self.mcap).get("scenario.toml")
        if text is None:
            raise NotARecordingError(self.mcap, "holds no scenario.toml attachment: not a gridswarm recording")
        return Scenario.from_text(text.decode(), f"{self.mcap}:scenario.toml")

    @property
    def family(self) -> str:
        """The device family that ran (``run.family``): the first argument of `series`, `frame` and `plot`."""
        return self.scenario.family

    @cached_property
    def agents(self) -> tuple[str, ...]:
        """Every agent of the run, in population order (the columns of `series`)."""
        model = self.scenario.model
        return family(model.run.family).population(model).ids

    @cached_property
    def population_series(self) -> Series:
        """Every numeric field the family publishes, on the steps every agent has on record (`gridswarm.series`)."""
        from gridswarm.coordinator.record.series import read_series

        model = self.scenario.model
        fam = family(model.run.family)
        return read_series(self.mcap, fam, fam.population(model), model)

    @cached_property
    def recorded(self) -> Recorded:
        """What one pass over the file holds: counts, closing reports, link measurements, references."""
        from gridswarm.coordinator.report.metrics import read_recording

        return read_recording(self.mcap)

    def _family(self, name: str) -> Family:
        if name != self.family:
            raise UnknownSeriesError(f"{self.mcap}: family {name!r} did not run here; this run is of {self.family!r}")
        return family(name)

    def _channel_of(self, fam: Family, name: str) -> tuple[str, str]:
        """(channel, field) of ``"field"`` or ``"channel.field"``."""
        recorded = self.population_series.values
        channel, _, field = name.rpartition(".")
        found = [(ch, field) for ch in recorded if field in recorded[ch] and channel in ("", ch)]
        if len(found) == 1:
            return found[0]
        have = ", ".join(f"{ch}.{f}" for ch, fields in recorded.items() for f in fields)
        if found:
            raise UnknownSeriesError(f"{self.mcap}: {fam.name} field {name!r} is on several channels: say which "
                                     f"({have})")
        raise UnknownSeriesError(f"{self.mcap}: {fam.name} recorded no field {name!r}; it has {have}")

    def series(self, family: str, field: str) -> FieldSeries:
        """``field`` (or ``"channel.field"``) of every agent of ``family`` over the run, as numpy arrays."""
        from gridswarm.coordinator.report.write import field_doc

        fam = self._family(family)
        channel, name = self._channel_of(fam, field)
        s = self.population_series
        return FieldSeries(f"{channel}.{name}", s.t, s.ids, s(channel, name), field_doc(fam.name, channel, name))

    def frame(self, family: str, fields: list[str] | None = None) -> pd.DataFrame:
        """A pandas DataFrame indexed by (simulated time ``t``, ``agent``), one column per field (default: every
        scalar field the family publishes); an array field becomes columns ``name[0]``, ``name[1]`` …"""
        pd = pandas()
        fam = self._family(family)
        s = self.population_series
        names = fields if fields is not None else [f for fs in s.values.values() for f, v in fs.items()
                                                   if v.ndim == 2]
        index = pd.MultiIndex.from_arrays([np.repeat(s.t, s.n), np.tile(np.array(s.ids), len(s.t))],
                                          names=["t", "agent"])
        columns: dict[str, np.ndarray] = {}
        for name in names:
            values = self.series(fam.name, name).values
            flat = values.reshape(len(s.t) * s.n, -1)
            if values.ndim == 2:
                columns[name] = flat[:, 0]
            else:
                columns |= {f"{name}[{i}]": flat[:, i] for i in range(flat.shape[1])}
        return pd.DataFrame(columns, index=index)

    def links(self) -> pd.DataFrame:
        """Every link as its receiver last measured it: one row per (src, dst) — received, lost, duplicated,
        reordered, loss, delay p50 / p99 / max (ms)."""
        pd = pandas()
        rows = [{"src": src, "dst": dst, **values} for (src, dst), values in sorted(self.recorded.links.items())]
        return pd.DataFrame(rows, columns=["src", "dst", "received", "lost", "duplicated", "reordered", "loss",
                                           "delay_p50_ms", "delay_p99_ms", "delay_max_ms"]).set_index(["src", "dst"])

    def drops(self) -> pd.DataFrame:
        """Messages each agent refused, by reason (its closing report): one row per agent, one column per reason."""
        pd = pandas()
        rows = {agent: dict(status.get("dropped", {})) for agent, status in self.recorded.status.items()}
        table = pd.DataFrame.from_dict(rows, orient="index").fillna(0).astype(int)
        table.index.name = "agent"
        return table.reindex([a for a in self.agents if a in rows])

    def metrics(self) -> dict[str, Any]:
        """The family's metrics of the run (settling times, tracking errors, lock times …), from the recording."""
        from gridswarm.coordinator.report.outcome import metrics_of

        model = self.scenario.model
        return metrics_of(family(model.run.family), model, self.mcap)

    def info(self) -> dict[str, Any]:
        """What the recording holds: agents, channels, counts, time span, scenario (``gridswarm info``)."""
        from gridswarm.coordinator.report.info import recording_info

        return recording_info(self.mcap)

    def report(self, out: str | Path) -> dict[str, Any]:
        """Write report.md, report.json and the figures into ``out`` (``gridswarm report``); returns the metrics."""
        from gridswarm.coordinator.outputs import writable_dir
        from gridswarm.coordinator.report.write import write_report

        return write_report(self.mcap, writable_dir(Path(out), "out="))

    def plot(self, family: str, field: str, ax: Axes | None = None, agents: list[str] | None = None) -> Axes:
        """``field`` of every agent (or of ``agents``) over simulated time, on ``ax`` or a new figure's axes."""
        import matplotlib.pyplot as plt

        from gridswarm.coordinator.view.convert import ANGLE_FIELDS

        s = self.series(family, field)
        unknown = sorted(set(agents or ()) - set(s.ids))
        if unknown:
            raise UnknownSeriesError(f"no agent {', '.join(unknown)} in this run; it has {s.ids[0]} … {s.ids[-1]}")
        if ax is None:
            ax = plt.subplots(figsize=(7, 3.5), layout="constrained")[1]
        values = s.values.astype(float)
        if s.name.rpartition(".")[2] in ANGLE_FIELDS:  # a wrapped angle: a gap at each wrap, not a vertical line
            values[1:][np.abs(np.diff(values, axis=0)) > np.pi] = np.nan
        for j, agent in enumerate(s.ids):
            if agents is None or agent in agents:
                ax.plot(s.t, values[:, j], lw=1, label=agent)
        ax.set_xlabel("simulated time, s")
        ax.set_ylabel(s.doc or s.name)
        ax.set_title(f"{self.family} {s.name} · {self.scenario.model.run.mode}")
        if len(s.ids) <= 10 or agents:
            ax.legend(fontsize="small", ncol=2)
        return ax

    def to_rerun(self, save: str | Path | None = None, spawn: bool = False, connect: str | None = None) -> Path | None:
        """The recording into Rerun, converted as the live viewer does: into an .rrd file (``save``; default
        ``run.rrd`` beside the recording when nothing else is asked), the native viewer (``spawn``) or a running
        one (``connect``). Returns the .rrd written, if any."""
        from gridswarm.coordinator.replay.play import replay_to_rerun
        from gridswarm.coordinator.view.rerun_sink import Target

        path = Path(save) if save is not None else None if spawn or connect else self.folder / "run.rrd"
        replay_to_rerun(self.mcap, Target(save=path, spawn=spawn, connect=connect))
        return path


def open_run(path: str | Path, keep: tempfile.TemporaryDirectory[str] | None = None) -> Run:
    """A recording (``RUN.mcap``) or a run folder holding one, checked to be an MCAP file with messages."""
    path = Path(path)
    mcap = path / RECORDING if path.is_dir() else path
    if not mcap.is_file():
        what = f"holds no {RECORDING}" if path.is_dir() else "no such file"
        raise NotARecordingError(path, f"{what}; expected a recording (RUN.mcap) or a run folder")
    return Run(checked_recording(mcap), keep)
