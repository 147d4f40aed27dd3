"""The one module that calls Rerun (docs/style.md §7): sinks, sending converted batches, blueprints, reading .rrd back.

`rerun_convert` turns messages into numpy columns; `Sink.send` logs them. Scalars and phase-circle frames go
out with ``send_columns`` (one call per entity per batch, whatever the number of rows); the rare rest (graph,
notes) with ``log`` at the row's times. Every row carries the two timelines ``sim_time`` (duration) and
``wall_time`` (timestamp); Rerun's own ``log_time``/``log_tick`` are switched off so a live view and a replay of
the same run hold the same timelines.
"""

from __future__ import annotations

import math
import shutil
import sys
import urllib.parse
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from gridswarm.coordinator.view.convert import (
    ANGLE_FIELDS,
    EVENTS,
    NETWORK,
    REFS,
    SUM_FIELDS,
    Batch,
    Graph,
    field_path,
    swarm_path,
)
from gridswarm.coordinator.view.display import require_display
from gridswarm.errors import GridswarmError


class ViewerGoneError(GridswarmError):
    def __init__(self, target: Target, exc: BaseException) -> None:
        where = target.connect or f"rerun+http://127.0.0.1:{target.grpc_port}/proxy"
        super().__init__(f"the Rerun viewer at {where} did not take the data ({str(exc).splitlines()[0]}); "
                         "was its window closed?")


APP_ID = "gridswarm"
SIM, WALL = "sim_time", "wall_time"
MAX_PLOTTED = 48  # agents listed per time-series view; the swarm views cover the whole population
MAX_LINK_LINES = 2000  # lines of the link map (the slowest links when there are more)
_PALETTE = np.array([0x1F77B4, 0xFF7F0E, 0x2CA02C, 0xD62728, 0x9467BD, 0x8C564B, 0xE377C2, 0x7F7F7F, 0xBCBD22,
                     0x17BECF], dtype=np.uint32) << 8 | 0xFF
_FAST, _SLOW = np.array([0x2C, 0xA0, 0x2C]), np.array([0xD6, 0x27, 0x28])  # link colours: low → high delay


@dataclass(frozen=True)
class Target:
    """Where the data goes; several at once are fine. Nothing chosen means: spawn the native viewer."""

    save: Path | None = None
    web: bool = False
    connect: str | None = None  # a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy
    spawn: bool = False
    grpc_port: int = 9876
    web_port: int = 9090
    bind: str = "127.0.0.1"  # the gRPC server's address (--web); 0.0.0.0 to be reached from outside a container

    def __post_init__(self) -> None:
        if self.spawn and self.web:
            raise GridswarmError("the native viewer and --web would both listen on the gRPC port: choose one")

    @property
    def native(self) -> bool:
        """The native viewer: asked for, or the default when no other sink is."""
        return self.spawn or not (self.save is not None or self.web or self.connect)


@dataclass(frozen=True)
class ViewContext:
    """What a blueprint needs to know: the family, its agents, and its numeric fields per channel."""

    family: str
    ids: Sequence[str]
    fields: Mapping[str, Sequence[str]]


class Sink:
    """One Rerun recording stream and its sinks; use as a context manager (flushes and disconnects)."""

    def __init__(self, target: Target, recording_id: str, blueprint: rrb.Blueprint | None = None) -> None:
        self.target = target
        self.rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        self.rec.set_log_time_enabled(False)
        self.rec.set_log_tick_enabled(False)
        self.web_url: str | None = None
        self._static: set[str] = set()
        self._topology = (0, 0)
        sinks: list[rr.FileSink | rr.GrpcServerSink | rr.GrpcSink] = []
        if target.save is not None:
            sinks.append(rr.FileSink(str(target.save)))
        if target.web:
            sinks.append(rr.GrpcServerSink(bind_ip=target.bind, port=target.grpc_port))
        if target.connect:
            sinks.append(rr.GrpcSink(target.connect))
        if target.native:
            require_display()
            self._spawn(target.grpc_port)
            sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{target.grpc_port}/proxy"))
        self.rec.set_sinks(*sinks, default_blueprint=blueprint)
        if target.web:
            grpc = f"rerun+http://127.0.0.1:{target.grpc_port}/proxy"
            rr.serve_web_viewer(web_port=target.web_port, open_browser=False, connect_to=grpc)
            self.web_url = f"http://127.0.0.1:{target.web_port}/?url={urllib.parse.quote(grpc, safe='')}"

    def _spawn(self, port: int) -> None:
        """The native viewer, on this stream (the global one was never initialised: spawn would be skipped as
        "disabled"). The executable is found on PATH or beside this Python (a venv that is not activated)."""
        exe = shutil.which("rerun") or shutil.which("rerun", path=str(Path(sys.executable).parent))
        if exe is None:
            raise GridswarmError("the Rerun viewer `rerun` is neither on PATH nor beside this Python; it comes with "
                                 "rerun-sdk (pip install 'rerun-sdk==0.41.*'), or use --web")
        try:
            rr.spawn(port=port, connect=False, recording=self.rec, executable_path=exe)
        except RuntimeError as exc:
            raise GridswarmError(f"the native Rerun viewer did not start: {str(exc).strip().splitlines()[0]}") \
                from None

    def __enter__(self) -> Sink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def flush(self) -> None:
        """Block until everything sent so far has reached the sinks."""
        try:
            self.rec.flush()
        except RuntimeError as exc:  # a gRPC sink whose viewer went away (closed, or never came up)
            raise ViewerGoneError(self.target, exc) from None

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self.rec.disconnect()

    def send(self, batch: Batch) -> None:
        for cols in batch.scalars:
            times = _times(cols.t_sim, cols.wall_ns)
            for path, values in cols.values.items():
                if path.startswith(f"{REFS}/"):
                    self._held_lines(path)
                self.rec.send_columns(path, indexes=times, columns=rr.Scalars.columns(scalars=values))
        for fr in batch.frames:
            self._unit_circle(fr.path)
            n_frames, n = fr.positions.shape[:2]
            colors = np.tile(_PALETTE[np.arange(n) % len(_PALETTE)], n_frames)
            columns = rr.Points2D.columns(positions=fr.positions.reshape(-1, 2), colors=colors,
                                          radii=np.full(n_frames * n, 0.05, dtype=np.float32))
            self.rec.send_columns(fr.path, indexes=_times(fr.t_sim, fr.wall_ns),
                                  columns=columns.partition(np.full(n_frames, n)))
        for note in batch.notes:
            self._at(note.t_sim, note.wall_ns)
            if note.markdown:
                self.rec.log(note.path, rr.TextDocument(note.text, media_type=rr.MediaType.MARKDOWN))
            else:
                self.rec.log(note.path, rr.TextLog(note.text, level="INFO"))
        if batch.graph is not None:
            self._graph(batch.graph)

    def _at(self, t_sim: float, wall_ns: int) -> None:
        self.rec.set_time(SIM, duration=t_sim)
        self.rec.set_time(WALL, timestamp=np.datetime64(int(wall_ns), "ns"))

    def _held_lines(self, path: str) -> None:
        """A reference holds until its next value (real time sends it only when it changes): drawn as steps."""
        if path not in self._static:
            self._static.add(path)
            self.rec.log(path, rr.SeriesLines(interpolation_mode="StepAfter"), static=True)

    def _unit_circle(self, path: str) -> None:
        if path not in self._static:
            self._static.add(path)
            a = np.linspace(0, 2 * math.pi, 129)
            self.rec.log(f"{path}/unit", rr.LineStrips2D([np.c_[np.cos(a), np.sin(a)]], colors=[0x888888FF]),
                         static=True)

    def _graph(self, g: Graph) -> None:
        """The communication graph (its topology, logged when it changes) and a link map whose lines are
        coloured by p99 delay (green → red over the links shown) and thickened by loss."""
        self._at(g.t_sim, g.wall_ns)
        pairs = list(g.links)
        if (len(g.nodes), len(pairs)) != self._topology:
            self._topology = (len(g.nodes), len(pairs))
            self.rec.log(f"{NETWORK}/graph", rr.GraphNodes(g.nodes, labels=g.nodes,
                                                            colors=_PALETTE[np.arange(len(g.nodes)) % len(_PALETTE)]),
                         rr.GraphEdges(np.array(pairs, dtype=str).reshape(-1, 2), graph_type="directed"))
        angle = 2 * math.pi * np.arange(len(g.nodes)) / max(len(g.nodes), 1)
        xy = np.c_[np.cos(angle), np.sin(angle)]
        self.rec.log(f"{NETWORK}/map/nodes", rr.Points2D(xy, labels=g.nodes if len(g.nodes) <= 100 else None,
                                                         radii=0.03))
        if not pairs:
            return
        p99 = np.array([g.links[p].delay_p99_ms for p in pairs])
        shown = np.argsort(-p99, kind="stable")[:MAX_LINK_LINES]  # the slowest, if there are more
        loss = np.array([g.links[pairs[i]].loss for i in shown])
        x = np.clip(p99[shown] / max(float(p99.max()), 1e-9), 0, 1)[:, None]
        rgb = (_FAST * (1 - x) + _SLOW * x).astype(np.uint32)
        index = {a: i for i, a in enumerate(g.nodes)}
        ends = np.array([[index[pairs[i][0]], index[pairs[i][1]]] for i in shown])
        labels = [f"{pairs[i][0]}→{pairs[i][1]} p99 {p99[i]:.1f} ms" for i in shown] if len(shown) <= 100 else None
        self.rec.log(f"{NETWORK}/map/links", rr.LineStrips2D(
            xy[ends], colors=rgb[:, 0] << 24 | rgb[:, 1] << 16 | rgb[:, 2] << 8 | 0xFF,
            radii=(0.004 + 0.02 * loss).astype(np.float32), labels=labels))


def _times(t_sim: np.ndarray, wall_ns: np.ndarray) -> list[rr.TimeColumn]:
    return [rr.TimeColumn(SIM, duration=t_sim), rr.TimeColumn(WALL, timestamp=wall_ns.astype("datetime64[ns]"))]


# -- blueprints: one function per device family, a generic fallback -------------------------------------------
Panel = tuple[str, str, str]  # (channel, field, title)


def _series(ctx: ViewContext, channel: str, name: str, title: str) -> rrb.TimeSeriesView:
    """One field of the first MAX_PLOTTED agents (entity filters have no mid-path wildcard, so they are listed);
    without the agent list, everything of the family."""
    contents = [field_path(a, channel, name) for a in ctx.ids[:MAX_PLOTTED]] or [f"/{ctx.family}/**"]
    return rrb.TimeSeriesView(name=title, contents=contents)


def _layout(ctx: ViewContext, panels: Sequence[Panel]) -> rrb.Blueprint:
    """Time series on the left; circle, aggregates, graph and network panel on the right."""
    known = {(ch, f) for ch, fs in ctx.fields.items() for f in fs}
    chosen = [p for p in panels if not known or (p[0], p[1]) in known]
    chosen += [(ch, f, f"{ch}.{f}") for ch, f in sorted(known) if (ch, f) not in {(p[0], p[1]) for p in chosen}]
    names = {f for _, f, _ in chosen}
    swarm: list[rrb.View] = []
    for f in (a for a in ANGLE_FIELDS if a in names):
        swarm.append(rrb.TimeSeriesView(name=f"order parameter R ({f})",
                                        contents=[swarm_path(ctx.family, f, "order_parameter")]))
    for f in (s for s in SUM_FIELDS if s in names):
        swarm.append(rrb.TimeSeriesView(name=f"Σ {f} against the reference",
                                        contents=[swarm_path(ctx.family, f, "sum"), f"{REFS}/**"]))
    swarm.append(rrb.TimeSeriesView(name="references", origin=REFS))
    circles = [rrb.Spatial2DView(name=f"{f} circle", origin=swarm_path(ctx.family, f, "circle"))
               for f in ANGLE_FIELDS if f in names]
    links = [field_path(a, "links", m) for a in ctx.ids[:MAX_PLOTTED] for m in ("delay_p99_ms", "loss")] or [
        f"/{ctx.family}/**"]
    network = rrb.Tabs(
        rrb.GraphView(name="communication graph", origin=f"{NETWORK}/graph"),
        rrb.Spatial2DView(name="links by p99 delay", origin=f"{NETWORK}/map"),
        rrb.TextDocumentView(name="network", origin=f"{NETWORK}/panel"),
        rrb.TimeSeriesView(name="delay and loss per agent", contents=links),
        rrb.TimeSeriesView(name="drops per reason", origin=f"{NETWORK}/drops"),
        rrb.TextLogView(name="events", origin=EVENTS),
    )
    series = [rrb.Tabs(*[_series(ctx, *p) for p in chosen])] if chosen else []
    left = rrb.Vertical(*series, *swarm, row_shares=[3] * len(series) + [2] * (len(swarm) - 1) + [1])
    right = rrb.Vertical(*circles, network)
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]), rrb.TimePanel(timeline=SIM),
                         collapse_panels=False)


def kuramoto_blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return _layout(ctx, [("state", "phase", "phase φ_i (rad)"), ("state", "omega", "natural frequency ω_i (rad/s)")])


def tcl_blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return _layout(ctx, [("state", "T", "temperature T_i (°C)"), ("state", "s", "switch s_i"),
                         ("state", "phase", "phase φ_i (rad)"), ("state", "f", "frequency f_i")])


def inverter_blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return _layout(ctx, [("phys", "omega", "frequency ω_i (rad/s)"), ("cyber", "Omega", "secondary Ω_i"),
                         ("phys", "P", "power sharing P_i"), ("cyber", "c", "coupling gains c_i"),
                         ("phys", "theta", "angle θ_i (rad)")])


def generator_blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return _layout(ctx, [("phys", "delta", "rotor angle δ_i (rad)"), ("phys", "omega", "speed ω_i = δ̇_i")])


def generic_blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return _layout(ctx, [])


BLUEPRINTS: dict[str, Callable[[ViewContext], rrb.Blueprint]] = {
    "kuramoto": kuramoto_blueprint, "tcl": tcl_blueprint, "inverter": inverter_blueprint,
    "generator": generator_blueprint,
}


def blueprint(ctx: ViewContext) -> rrb.Blueprint:
    return BLUEPRINTS.get(ctx.family, generic_blueprint)(ctx)


def write_columns(path: str | Path, columns: Mapping[str, tuple[np.ndarray, np.ndarray, np.ndarray]]) -> None:
    """Rerun alone: ready numpy columns (entity → sim time s, wall ns, values) → ``send_columns`` → .rrd.
    The floor any replay is measured against (benchmarks/replay_rrd.py)."""
    rec = rr.RecordingStream(APP_ID, recording_id="floor")
    rec.save(str(path))
    for entity, (t_sim, wall_ns, values) in columns.items():
        rec.send_columns(entity, indexes=_times(t_sim, wall_ns), columns=rr.Scalars.columns(scalars=values))
    rec.flush()
    rec.disconnect()


# -- reading a .rrd back ----------------------------------------------------------------------------------------
@dataclass
class RrdScalars:
    """Every scalar series of one recording in a .rrd: entity path → (sim time s, values), sorted by time."""

    series: dict[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    entities: set[str] = field(default_factory=set)


def read_rrd(path: str | Path) -> RrdScalars:
    from rerun.chunk import RrdReader

    out = RrdScalars()
    parts: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {}
    for chunk in RrdReader(path).stream():
        if chunk.entity_path.startswith("/__"):
            continue  # Rerun's own properties
        out.entities.add(chunk.entity_path)
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names or SIM not in batch.schema.names:
            continue
        t = batch.column(SIM).cast("int64").to_numpy() / 1e9
        v = batch.column("Scalars:scalars").flatten().to_numpy()
        parts.setdefault(chunk.entity_path, []).append((t, v))
    for entity, pieces in parts.items():
        t = np.concatenate([p[0] for p in pieces])
        v = np.concatenate([p[1] for p in pieces])
        order = np.argsort(t, kind="stable")
        out.series[entity] = (t[order], v[order])
    return out
